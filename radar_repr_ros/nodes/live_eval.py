"""The evaluator node's core (pure numpy, no rclpy): per-bag accumulation of estimates and MOCAP
poses, ground truth with :func:`radar_repr_ros.tasks.ground_truth.ground_truth` at every frame
stamp, and Table II statistics / report with the very functions ``radar-repr evaluate`` uses
(:func:`~radar_repr_ros.tasks.evaluate.combine`,
:func:`~radar_repr_ros.tasks.evaluate.write_report`),
so the live numbers equal the offline ones on the same bag.

A bag that is done (ended, every frame complete, every pose in) is evaluated once and frozen: its
poses are dropped, its per-frame estimate dicts packed into one array (:meth:`LiveEvaluation.
estimates_of` gives them back), and its evaluation kept.  A replay that loops for hours then
costs ~20 kB per 100-frame bag played instead of ~0.7 MB.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..outputs import atomic_output
from ..tasks.ground_truth import TASKS, ground_truth
from .core import describe_faults


@dataclass
class BagSegment:
    """What the evaluator has received of one replayed bag."""

    index: int
    path: str
    expected_frames: int | None = None
    expected_poses: int | None = None
    ended: bool = False
    scene: dict | None = None
    config: Any = None
    announced_poses: int | None = None  # the bag_start's pose count
    stamps: frozenset | None = None  # frame stamps the replay played (bag_end)
    poses: list = field(default_factory=list)  # (stamp_ns, x, y, z, qx, qy, qz, qw)
    estimates: dict = field(default_factory=dict)  # stamp -> {(method, task): value}
    complete: int = 0  # frames with every (method, task)
    values: int = 0  # estimates stored (with the poses, scene and config: the cache key)
    #: once done: (evaluation, pose-gap frames) and the pose count; poses and estimates emptied
    frozen: tuple | None = None
    frozen_poses: int = 0
    #: once done: the estimates packed, (stamps (F,) int64, values (F, K) float64 in the order
    #: of LiveEvaluation.key_order, NaN where none came)
    frozen_estimates: tuple | None = None

    @property
    def pose_count(self) -> int:
        """MOCAP poses received (also once frozen)."""
        return self.frozen_poses if self.frozen is not None else len(self.poses)


class LiveEvaluation:
    """Accumulates estimates of ``methods`` (Table II row names) for every task, per bag.

    Feed it with :meth:`start_bag`, :meth:`add_pose`, :meth:`add_estimate`, :meth:`end_bag`;
    read :meth:`complete`, :meth:`evaluations`, :meth:`results`, :meth:`write`.
    """

    def __init__(self, methods: Iterable[str], tasks: Iterable[str] = TASKS) -> None:
        self.methods = tuple(methods)
        self.tasks = tuple(tasks)
        self.key_order = tuple((m, t) for m in self.methods for t in self.tasks)
        self.keys = frozenset(self.key_order)
        self.bags: list[BagSegment] = []
        self.scene: dict | None = None
        self.config = None
        self._pending = BagSegment(
            -1, ""
        )  # what arrives after a bag is done, before the next starts
        self._evaluated: dict[int, tuple] = {}  # id(bag) -> (cache key, evaluation result)

    @property
    def current(self) -> BagSegment:
        """The bag receiving data: the last one started, or a holding area once it is done."""
        if not self.bags:
            self.start_bag(0, "live")
        return self._pending if self.bag_done(self.bags[-1]) else self.bags[-1]

    def start_bag(
        self,
        index: int,
        path: str,
        frames: int | None = None,
        *,
        scene: dict | None = None,
        config=None,
        poses: int | None = None,
    ) -> None:
        """A new bag (``scene`` / ``config`` as the replay announced them; default: the last seen;
        ``poses``: the number of MOCAP poses it holds, more are refused as ``extra_poses``)."""
        self.scene = scene if scene is not None else self.scene
        self.config = config if config is not None else self.config
        if self.bags and self.bags[-1].index == index:
            bag = self.bags[-1]
        else:
            bag = BagSegment(int(index), str(path))
            self.bags.append(bag)
            held, self._pending = self._pending, BagSegment(-1, "")
            bag.poses += held.poses
            for stamp, slot in held.estimates.items():
                for (m, t), v in slot.items():
                    self.add_estimate(m, t, stamp, v)
        bag.path, bag.expected_frames, bag.scene, bag.config = (
            str(path),
            frames,
            self.scene,
            self.config,
        )
        bag.announced_poses = None if poses is None else int(poses)

    def end_bag(self, index: int, frames: int, poses: int | None = None, stamps=None) -> int:
        """The replay finished bag ``index``: ``frames`` frames and ``poses`` poses published, with
        frame ``stamps`` (ns).  Estimates of any other stamp are removed from the bag (they came
        from no frame of it); returns how many such estimates were removed."""
        removed = 0
        for bag in self.bags:
            if bag.index == index:
                bag.ended, bag.expected_frames, bag.expected_poses = True, int(frames), poses
                if stamps is not None:
                    bag.stamps = frozenset(int(s) for s in stamps)
                    foreign = [s for s in bag.estimates if s not in bag.stamps]
                    for s in foreign:
                        removed += len(bag.estimates.pop(s))
                    bag.complete = sum(
                        1 for slot in bag.estimates.values() if self.keys <= slot.keys()
                    )
                self._freeze_if_done(bag)
        return removed

    def set_scene(self, scene: dict) -> None:
        """A live ``/scene`` (no replay events): applies to the bag being received."""
        self.scene = scene
        if self.current.index >= 0 and self.current.scene is None:
            self.current.scene = scene

    def set_config(self, config) -> None:
        self.config = config
        if self.current.index >= 0 and self.current.config is None:
            self.current.config = config

    def add_pose(self, stamp_ns: int, position, quat_xyzw) -> str:
        """Record one MOCAP pose: ``"ok"``, or (the pose is not recorded) ``"bad_pose"`` (a
        non-finite value or a quaternion that is not unit length), ``"pose_order"`` (its stamp
        repeats or goes back), ``"extra_poses"`` (the bag already has every pose it announced)."""
        bag = self.current
        pose = (int(stamp_ns), *map(float, position), *map(float, quat_xyzw))
        if not np.all(np.isfinite(pose[1:])) or abs(float(np.linalg.norm(pose[4:])) - 1.0) > 1e-2:
            return "bad_pose"
        if bag.poses and pose[0] <= bag.poses[-1][0]:
            return "pose_order"
        if bag.announced_poses is not None and len(bag.poses) >= bag.announced_poses:
            return "extra_poses"
        bag.poses.append(pose)
        self._freeze_if_done(bag)
        return "ok"

    def add_estimate(self, method: str, task: str, stamp_ns: int, value: float) -> str:
        """Record one estimate: ``"duplicate"`` (the same value again, ignored), ``"conflict"``
        (another value for a (method, task) the frame has: kept out, the first stays),
        ``"unexpected"`` (the stamp of no frame of the ended bag, ignored), ``"complete"`` (the
        frame now has every method and task), ``"new_frame"`` (the first estimate of a frame) or
        ``"added"``."""
        bag = self.current
        if bag.stamps is not None and int(stamp_ns) not in bag.stamps:
            return "unexpected"
        new = int(stamp_ns) not in bag.estimates
        slot = bag.estimates.setdefault(int(stamp_ns), {})
        if (method, task) in slot:
            old = slot[(method, task)]
            same = old == float(value) or (np.isnan(old) and np.isnan(float(value)))
            return "duplicate" if same else "conflict"
        slot[(method, task)] = float(value)
        bag.values += 1
        if (method, task) in self.keys and self.keys <= slot.keys():
            bag.complete += 1
            self._freeze_if_done(bag)
            return "complete"
        return "new_frame" if new else "added"

    def bag_done(self, bag: BagSegment) -> bool:
        """Ended, with every frame complete and every announced pose received."""
        return bag.frozen is not None or (
            bag.ended
            and bag.expected_frames is not None
            and bag.complete >= bag.expected_frames
            and len(bag.poses) >= (bag.expected_poses or 0)
        )

    def _freeze_if_done(self, bag: BagSegment) -> None:
        """Evaluate a bag that just became done, keep that, and drop its raw data (nothing can
        reach a done bag any more: what arrives next waits for the next bag)."""
        if bag.frozen is not None or bag.index < 0 or not self.bag_done(bag):
            return
        bag.frozen = self._evaluate(bag)
        bag.frozen_poses = len(bag.poses)
        stamps = sorted(bag.estimates)
        values = np.array(
            [[bag.estimates[s].get(k, np.nan) for k in self.key_order] for s in stamps], np.float64
        ).reshape(len(stamps), len(self.key_order))
        bag.frozen_estimates = (np.array(stamps, np.int64), values)
        bag.poses, bag.estimates = [], {}
        self._evaluated.pop(id(bag), None)

    def estimates_of(self, bag: BagSegment) -> dict[int, dict[tuple[str, str], float]]:
        """``{stamp: {(method, task): value}}`` that ``bag`` received (of a frozen bag: the
        packed values, every (method, task) of this evaluation, NaN where none came)."""
        if bag.frozen_estimates is None:
            return bag.estimates
        stamps, values = bag.frozen_estimates
        return {
            int(s): dict(zip(self.key_order, map(float, row), strict=True))
            for s, row in zip(stamps.tolist(), values, strict=True)
        }

    # --- evaluation ----------------------------------------------------------------------
    def evaluation(self, bag: BagSegment):
        """A :class:`~radar_repr_ros.tasks.evaluate.BagEvaluation` of one bag, and the number of
        frames excluded for a MOCAP gap; None when the bag cannot be evaluated (no task scene,
        fewer than 2 poses or no frame).  Cached until the bag receives anything new: the
        running metrics re-evaluate only the bag still arriving, not every bag so far."""
        if bag.frozen is not None:
            return bag.frozen
        key = (id(bag.scene), id(bag.config), len(bag.poses), bag.values)
        cached = self._evaluated.get(id(bag))  # bags stay in self.bags: ids stay unique
        if cached is not None and cached[0] == key:
            return cached[1]
        result = self._evaluate(bag)
        self._evaluated[id(bag)] = (key, result)
        return result

    def _evaluate(self, bag: BagSegment):
        from ..tasks.evaluate import BagEvaluation, bag_tasks

        tasks = bag_tasks(bag.scene)
        if not tasks or len(bag.poses) < 2 or not bag.estimates:
            return None, 0
        stamps = np.array(sorted(bag.estimates), np.int64)
        poses = np.array(sorted(bag.poses), dtype=np.float64)
        pose_ns = np.array(sorted(p[0] for p in bag.poses), np.int64)  # exact int64, not via float
        gt = ground_truth(pose_ns, poses[:, 1:4], poses[:, 4:8], stamps, bag.scene, bag.config)
        estimates = {
            m: {
                t: np.array([bag.estimates[s].get((m, t), np.nan) for s in stamps.tolist()])
                for t in tasks
            }
            for m in self.methods
        }
        ev = BagEvaluation(
            path=bag.path,
            scenario=str(bag.scene.get("name", "?")),
            tasks=tasks,
            times_s=(stamps - stamps[0]) / 1e9,
            truth={t: gt[t] for t in tasks},
            valid={t: gt[f"{t}_valid"] for t in tasks},
            estimates=estimates,
            config=bag.config,
        )
        return ev, int(np.count_nonzero(~gt["pose_valid"]))

    def evaluations(self, settled_gaps: bool = False) -> tuple[list, int]:
        """Every evaluable bag's BagEvaluation, and the frames excluded for pose gaps in all
        (``settled_gaps``: only in bags that are done; in a bag still arriving, the frames after
        its last pose so far are not a gap yet, the replay may be holding those poses back)."""
        out, gaps = [], 0
        for bag in self.bags:
            ev, g = self.evaluation(bag)
            if ev is not None:
                out.append(ev)
                gaps += g if (self.bag_done(bag) or not settled_gaps) else 0
        return out, gaps

    def strays(self) -> tuple[int, int]:
        """(estimates, poses) received after the last bag was done: of no bag."""
        return sum(len(slot) for slot in self._pending.estimates.values()), len(
            self._pending.poses
        )

    def results(self) -> dict:
        from ..tasks.evaluate import combine

        evs, _ = self.evaluations()
        return combine(evs) if evs else {}

    def write(
        self,
        out_dir: str | Path,
        *,
        partial: bool,
        stages: dict[str, dict[str, int]],
        integrity_faults: dict[str, int] | None = None,
    ) -> list[Path]:
        """The ``radar-repr evaluate --out`` report (results.json, Table II text/Markdown, PNGs)
        plus ``live.json`` (partial flag, frames seen/processed/dropped per stage, pose gaps).
        ``results.json`` gains ``"partial"`` and ``"stages"`` keys; its other keys are
        unchanged."""
        from ..tasks.evaluate import combine, write_report

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        evs, gaps = self.evaluations()
        written = write_report(evs, combine(evs) if evs else {}, out)
        payload = json.loads((out / "results.json").read_text(encoding="utf-8"))
        payload.update(
            partial=bool(partial),
            stages=stages,
            pose_gap_frames=gaps,
            integrity_faults=dict(integrity_faults or {}),
            files=sorted(set(payload.get("files", [])) | {"live.json"}),  # the next run removes it
            expected_frames={b.path: b.expected_frames for b in self.bags},
        )
        if partial:
            for name in ("table2.txt", "table2.md"):
                p = out / name
                why = (
                    "foreign or forged input: " + describe_faults(integrity_faults)
                    if integrity_faults
                    else "interrupted before the end of the bag"
                )
                with atomic_output(p) as tmp:
                    tmp.write_text(
                        f"PARTIAL ({why})\n\n" + p.read_text(encoding="utf-8"), encoding="utf-8"
                    )
        with atomic_output(out / "live.json") as tmp:
            tmp.write_text(
                json.dumps(
                    {"partial": bool(partial), "stages": stages, "pose_gap_frames": gaps},
                    indent=2,
                ),
                encoding="utf-8",
            )
        # results.json last (as write_report writes it), atomically: never half a file
        with atomic_output(out / "results.json") as tmp:
            tmp.write_text(json.dumps(payload, indent=2, allow_nan=False), encoding="utf-8")
        return written + [out / "live.json"]
