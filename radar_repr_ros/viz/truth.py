"""Ground truth while the graph runs, for the viewer's traces of estimate against truth.

Pure numpy (no rclpy).  :class:`TruthTracker` keeps the last seconds of MOCAP poses and the
frame stamps it has seen, and hands out the truth of a frame once it can be computed the way
the evaluator computes it: :func:`radar_repr_ros.tasks.ground_truth.ground_truth` on the
frame and its two neighbours (the velocity task is a central difference over frames), with
the poses covering the next frame's evaluation time.  So the truth trails the estimates by one
frame (200 ms at 5 Hz), and a frame the viewer never received shifts its neighbours' velocity
truth (the evaluator, which loses nothing, is the reference for figures; this is a view).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from ..tasks.evaluate import bag_tasks
from ..tasks.ground_truth import TASKS, ground_truth

#: a stamp this far behind the last one starts over (a new bag, a loop of the replay)
RESET_BACK_NS = 1_000_000_000


class TruthTracker:
    """Rolling ground truth.  Feed :meth:`add_pose` and :meth:`add_frame` (any order, stamps in
    ns), set :attr:`scene` (the ``/scene`` dict) and :attr:`config` (a RadarConfig), then call
    :meth:`ready` for the frames whose truth is now known."""

    def __init__(self, keep_s: float = 10.0, max_pending: int = 50) -> None:
        self.keep_ns = int(keep_s * 1e9)
        self.scene: dict | None = None
        self.config: Any = None
        self.poses: deque[tuple] = deque()  # (stamp_ns, x, y, z, qx, qy, qz, qw)
        self.frames: deque[int] = deque(maxlen=max_pending)  # frames not yet handed out (+1 back)
        self.resets = 0
        self._done_upto: int | None = None  # the last stamp handed out

    def reset(self) -> None:
        self.poses.clear()
        self.frames.clear()
        self._done_upto = None
        self.resets += 1

    def add_pose(self, stamp_ns: int, position, quat_xyzw) -> bool:
        """Keep one pose (False, not kept: non-finite, not unit length, or not after the last)."""
        pose = (int(stamp_ns), *map(float, position), *map(float, quat_xyzw))
        if not np.all(np.isfinite(pose[1:])) or abs(float(np.linalg.norm(pose[4:])) - 1.0) > 1e-2:
            return False
        if self.poses and pose[0] <= self.poses[-1][0]:
            if self.poses[-1][0] - pose[0] < RESET_BACK_NS:
                return False
            self.reset()
        self.poses.append(pose)
        while self.poses and self.poses[0][0] < pose[0] - self.keep_ns:
            self.poses.popleft()
        return True

    def add_frame(self, stamp_ns: int) -> None:
        """A frame stamp (from a map, a latent or an estimate; repeats are ignored)."""
        stamp = int(stamp_ns)
        if self.frames and stamp <= self.frames[-1]:
            if stamp == self.frames[-1] or self.frames[-1] - stamp < RESET_BACK_NS:
                return  # seen, or a late arrival of an older frame: its truth is gone
            self.reset()
        if self._done_upto is not None and stamp <= self._done_upto:
            return
        self.frames.append(stamp)

    def ready(self) -> list[tuple[int, dict[str, float | None]]]:
        """``[(stamp_ns, {task: value or None})]`` for every frame whose next frame has arrived
        and whose poses reach the next frame's evaluation time; None where the truth is invalid
        (a MOCAP gap, no wall ahead) or the scene has no such task."""
        tasks = tuple(bag_tasks(self.scene))
        if not tasks or self.config is None or len(self.poses) < 2 or len(self.frames) < 2:
            return []
        offset_ns = int(round(self.config.active_frame_time_s / 2.0 * 1e9))
        last_pose = self.poses[-1][0]
        out = []
        frames = list(self.frames)
        poses = np.array(self.poses, dtype=np.float64)  # once per call, not once per frame
        pose_ns = np.array([p[0] for p in self.poses], np.int64)  # exact, not via float
        start = 0 if self._done_upto is None else 1  # frames[0] is the one handed out last
        for k in range(start, len(frames) - 1):
            if frames[k + 1] + offset_ns > last_pose:
                break
            window = frames[max(0, k - 1) : k + 2]
            out.append(
                (frames[k], self._truth(pose_ns, poses, window, window.index(frames[k]), tasks))
            )
        if out:
            done = out[-1][0]
            self._done_upto = done
            while len(self.frames) > 1 and self.frames[0] < done:
                self.frames.popleft()  # keep the last one handed out: the next one's k - 1
        return out

    def _truth(
        self, pose_ns: np.ndarray, poses: np.ndarray, stamps: list[int], k: int, tasks
    ) -> dict[str, float | None]:
        assert self.scene is not None  # ready() hands out nothing without a scene
        gt = ground_truth(
            pose_ns,
            poses[:, 1:4],
            poses[:, 4:8],
            np.array(stamps, np.int64),
            self.scene,
            self.config,
        )
        values: dict[str, float | None] = {}
        for task in TASKS:
            ok = task in tasks and bool(gt[f"{task}_valid"][k])
            values[task] = float(gt[task][k]) if ok else None
        return values
