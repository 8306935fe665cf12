"""recorder_node: the live ``radar/adc``, ``radar/config``, ``/mocap/pose`` and
``/tf_static`` -> one rosbag2 MCAP bag, written by the package's own
:class:`~radar_repr_ros.bag.writer.RadarBagWriter` (docs/capture.md, "Recording on the drone").

The bag is what ``radar-repr simulate`` writes, so ``radar-repr train`` / ``fit-heads`` /
``evaluate`` and the replay take the user's own flights:

* frames in strictly increasing stamp order (a duplicate, older or time-reset frame is counted
  and dropped), stored bit-exact (int16 I/Q as received) with the config's frame id
  (``frame_prefix``, the live frames' prefix, is stripped: the replay adds its own);
* the latched config (``/radar/config`` or ``config_file``), the ``scene_file`` (optional JSON
  scene) and the radar mount: the ``/tf_static`` transform of the radar frame seen before the
  first frame, else the scene's ``radar_mount``, else none;
* ``/mocap/pose`` interleaved in stamp order (poses are held until the frame after them is
  written, at most :data:`POSE_BACKLOG`; older ones are written anyway, never dropped once the
  bag is open).

Atomic: the bag is built in a hidden ``.NAME.*.partial`` sibling and renamed to ``out`` only
when it is complete: on ``max_frames`` / ``max_duration_s`` (the node then exits 0), on Ctrl-C
or SIGTERM, or when the node is destroyed.  A process killed outright leaves only the partial
sibling (the next writer of ``out`` removes it).  A run that recorded no frame writes no bag.

Memory is bounded: the writer streams to disk (one ~1 MiB MCAP chunk in memory), the frames
that wait for the config are capped (``ConfigListener``), and so are the held poses.
"""

from __future__ import annotations

import math
import os
import sys
import time
import warnings
from collections import deque
from pathlib import Path

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import Image

from .. import interfaces as itf
from ..codec import CodecError, adc_from_msg
from ._ros import ConfigListener, Diagnostics, declare, main_loop, qos, stamp_ns
from .core import StampGate

#: poses held for interleaving (100 Hz mocap: 20 s); beyond it the oldest is written at once,
#: or, before the bag is open (no frame yet), dropped and counted (``early_poses_dropped``)
POSE_BACKLOG = 2000
#: frame ids of /tf_static remembered before the first frame (a bound on a flood of frames)
MAX_TF_FRAMES = 256
#: the reliable /radar/adc subscription (a deeper queue than a processing node's)
ADC_RECORD = itf.QosSpec("reliable", "volatile", 10)
_FLOW = ("frames_written", "poses_written", "late_poses")


def default_out(now: float | None = None) -> str:
    """``recording_YYYYmmdd_HHMMSS`` (local time) in the current directory: ``out`` ''."""
    return time.strftime("recording_%Y%m%d_%H%M%S", time.localtime(now))


class RecorderNode(Node):
    """Record the radar topics into a bag (see the module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("recorder_node", **kwargs)
        from ..bag.errors import BagError
        from ..bag.writer import RadarBagWriter
        from ..config.radar_config import RadarConfig

        out = declare(
            self,
            "out",
            "",
            "the bag directory to write ('' = recording_<local date_time> in the current"
            " directory); it appears only once complete",
        )
        self.out = out or default_out()
        self.overwrite = declare(
            self, "overwrite", False, "replace an existing bag at out (never another directory)"
        )
        scene_file = declare(
            self,
            "scene_file",
            "",
            "a JSON scene stored as /scene (the scene schema; its radar_mount is the mount"
            " when /tf_static has none); '' = no scene",
        )
        self.max_frames = declare(
            self,
            "max_frames",
            0,
            "stop and finish the bag after this many frames (0 = until Ctrl-C)",
            minimum=0,
        )
        self.max_duration_s = declare(
            self,
            "max_duration_s",
            0.0,
            "stop and finish the bag at the first frame this many seconds (frame stamps) after"
            " the first one (0 = until Ctrl-C)",
            minimum=0.0,
        )
        self.frame_prefix = declare(
            self,
            "frame_prefix",
            "",
            "prefix of the live frame ids, e.g. 'drone1/' (stripped in the bag; frames of"
            " another frame id are dropped)",
        )
        try:
            itf.check_frame_prefix(self.frame_prefix)
        except ValueError as exc:
            raise SystemExit(
                f"recorder_node: parameter frame_prefix={self.frame_prefix!r} {exc}"
            ) from None
        adc_qos = declare(
            self,
            "adc_qos",
            "reliable",
            "QoS of the /radar/adc subscription: reliable (default) or sensor_data (for a"
            " best-effort driver)",
            choices=itf.ADC_QOS_CHOICES,
        )
        self.scene = None
        if scene_file:
            from ..jsonio import JSONInputError, load_json_file
            from ..sim.scene import check_scene_dict

            try:  # the reader's own check: a scene it would refuse never goes into the bag
                self.scene = load_json_file(scene_file, check=check_scene_dict)
            except (JSONInputError, OSError) as exc:
                raise SystemExit(
                    f"recorder_node: parameter scene_file={scene_file!r}: {exc}"
                ) from None
        where = f"recorder_node: parameter out={self.out!r}"
        if not self.overwrite and os.path.lexists(self.out):
            raise SystemExit(f"{where} exists (overwrite:=true replaces a bag there)")
        try:  # out is no bag, or holds the cwd: one line now, not after the flight
            RadarBagWriter(self.out, RadarConfig(), overwrite=self.overwrite)
        except BagError as exc:
            raise SystemExit(f"{where}: {exc}") from None
        parent = Path(os.path.abspath(self.out)).parent
        if parent.is_dir() and not os.access(parent, os.W_OK | os.X_OK):
            raise SystemExit(f"{where}: {parent} is not writable")

        self.writer = None
        self.finished = False
        self.exit_when_finished = True
        self.exit_code = 0
        self._first_stamp: int | None = None
        self._last_stamp: int | None = None
        self._held: tuple[int, object] | None = None  # the last frame, not yet written
        self.frames_accepted = 0
        self._last_written: int | None = None
        self._poses: deque = deque()
        self._tf: dict[str, object] = {}  # child frame id -> TransformStamped (before the bag)
        self.gate = StampGate()
        self.diag = Diagnostics(self, inputs=(itf.TOPIC_ADC,), flow=_FLOW)
        self.diag.extra["out"] = str(self.out)
        self.config = ConfigListener(self, self.diag, file_parameter=True)
        self.create_subscription(
            Image,
            itf.node_topic(itf.TOPIC_ADC),
            self._on_adc,
            # reliable: a queue of 10 frames (2 s at 5 Hz), the recorder never drops for a burst
            qos(itf.SENSOR_DATA if adc_qos == "sensor_data" else ADC_RECORD),
        )
        self.create_subscription(
            PoseStamped,
            itf.node_topic(itf.TOPIC_POSE),
            self._on_pose,
            qos(itf.QosSpec("reliable", "volatile", 100)),
        )
        try:
            from tf2_msgs.msg import TFMessage  # real Jazzy installs only; the PyPI wheels lack it
        except ImportError:
            self.diag.extra["tf_static"] = "not recorded (no tf2_msgs in this install)"
        else:
            self.create_subscription(
                TFMessage, itf.TOPIC_TF_STATIC, self._on_tf, qos(itf.LATCHED_READER)
            )
        self.get_logger().info(f"recording into {self.out} (written when complete)")

    # --- inputs ----------------------------------------------------------------------------
    def _on_tf(self, msg) -> None:
        if self.writer is not None:
            return  # the mount is latched at the bag's first stamp
        for t in msg.transforms:
            if t.child_frame_id in self._tf or len(self._tf) < MAX_TF_FRAMES:
                self._tf[t.child_frame_id] = t

    def _on_pose(self, msg: PoseStamped) -> None:
        if self.finished:
            return
        p, q = msg.pose.position, msg.pose.orientation
        xyz, xyzw = (p.x, p.y, p.z), (q.x, q.y, q.z, q.w)
        if not all(math.isfinite(v) for v in xyz + xyzw) or not any(xyzw):
            return self.diag.fault("bad_pose", "pose with NaN/inf or a zero quaternion dropped")
        self._poses.append((stamp_ns(msg.header), xyz, xyzw))
        if self._last_written is not None and self._poses[-1][0] < self._last_written:
            self.diag.count("late_poses")  # written anyway: MCAP readers sort by log time
        if len(self._poses) > POSE_BACKLOG:
            oldest = self._poses.popleft()
            if self.writer is None:
                self.diag.fault(
                    "early_poses_dropped",
                    f"more than {POSE_BACKLOG} poses before the first frame: the oldest dropped",
                )
            else:
                self._write_poses([oldest])

    def _on_adc(self, msg: Image) -> None:
        self.diag.count("seen")
        if self.finished:  # max_frames / max_duration_s reached: the node is ending
            return
        if self.config.hold(self._on_adc_with_config, msg):
            return
        self._on_adc_with_config(msg)

    def _on_adc_with_config(self, msg: Image) -> None:
        if self.finished:
            return
        cfg = self.config.config
        want = itf.frame(cfg.frame_id, self.frame_prefix)
        if msg.header.frame_id != want:
            return self.diag.fault(
                "foreign_frame",
                f"ADC frame of frame id {msg.header.frame_id!r}, not {want!r}: dropped",
            )
        try:
            iq = adc_from_msg(msg, cfg)
        except CodecError as exc:
            return self.diag.fault("bad_frame", f"bad ADC frame dropped: {exc}")
        stamp = stamp_ns(msg.header)
        if self._last_stamp is not None and stamp < self._last_stamp:  # the bag stays in order
            return self.diag.fault(
                "out_of_order",
                f"ADC frame at {stamp} ns is older than the last one recorded: dropped",
            )
        if not self.diag.admit(self.gate, msg.header, "ADC frame", msg.data):
            return  # a duplicate or a conflicting second frame of a stamp
        if (
            self.max_duration_s > 0
            and self._first_stamp is not None
            and stamp - self._first_stamp >= self.max_duration_s * 1e9
        ):
            return self.finish("max_duration_s reached")
        try:
            if self.writer is None:
                self._open(cfg, stamp)
            self._write_held()
        except Exception as exc:  # disk full, unwritable: the bag cannot be finished
            return self._fail(exc)
        # held until the next frame (or the end): the poses up to its stamp, which the executor
        # may hand over after it, still go in before it
        self._held = (stamp, iq)
        if self._first_stamp is None:
            self._first_stamp = stamp
        self._last_stamp = stamp
        self.frames_accepted += 1
        self.diag.count("processed")
        if self.max_frames and self.frames_accepted >= self.max_frames:
            self.finish("max_frames reached")

    # --- the bag ---------------------------------------------------------------------------
    def _open(self, cfg, stamp: int) -> None:
        from ..bag.writer import RadarBagWriter

        mount = self._mount(cfg)
        self.writer = RadarBagWriter(
            self.out, cfg, self.scene, radar_mount=mount, overwrite=self.overwrite
        ).open()
        self._tf.clear()
        self.diag.extra["radar_mount"] = (
            "/tf_static" if mount else ("scene" if self.writer.radar_mount else "none")
        )
        self.get_logger().info(f"first frame at {stamp} ns: recording into {self.out}")

    def _mount(self, cfg) -> dict | None:
        """The /tf_static transform of the radar frame (prefix stripped), or None."""
        t = self._tf.get(itf.frame(cfg.frame_id, self.frame_prefix))
        if t is None:
            return None
        strip = self.frame_prefix

        def unprefixed(name: str) -> str:
            return name[len(strip) :] if strip and name.startswith(strip) else name

        tr, rot = t.transform.translation, t.transform.rotation
        return {
            "parent": unprefixed(t.header.frame_id),
            "child": cfg.frame_id,
            "translation": [tr.x, tr.y, tr.z],
            "rotation_xyzw": [rot.x, rot.y, rot.z, rot.w],
        }

    def _write_held(self) -> None:
        """Write the held frame, after the poses up to its stamp."""
        if self._held is None:
            return
        stamp, iq = self._held
        self._held = None
        self._flush_poses(upto_ns=stamp)
        self.writer.write_frame(stamp, iq)
        self._last_written = stamp
        self.diag.count("frames_written")

    def _flush_poses(self, upto_ns: int | None = None) -> None:
        out = []
        while self._poses and (upto_ns is None or self._poses[0][0] <= upto_ns):
            out.append(self._poses.popleft())
        self._write_poses(out)

    def _write_poses(self, poses) -> None:
        if not poses or self.writer is None:
            return
        stamps, pos, quat = zip(*poses, strict=True)
        try:
            with warnings.catch_warnings():  # its out-of-order warning: counted as late_poses
                warnings.simplefilter("ignore", UserWarning)
                self.writer.write_poses(list(stamps), list(pos), list(quat))
        except Exception as exc:  # checked at arrival: this is the disk
            return self._fail(exc)
        self.diag.count("poses_written", len(poses))

    def _fail(self, exc: BaseException) -> None:
        """The bag cannot be finished (disk full, ...): drop it, log, end the node (exit 1)."""
        self.diag.fault("write_failed", f"cannot write {self.out}: {exc}; no bag", error=True)
        if self.writer is not None:
            self.writer.abort()
            self.writer = None
        self.finished, self.exit_code = True, 1

    def finish(self, why: str = "stopped") -> None:
        """Write the held poses, finish the bag and rename it into place (idempotent).  No frame
        recorded: no bag."""
        if self.finished:
            return
        self.finished = True
        if self.writer is None:
            self.get_logger().warning(f"{why}: no frame recorded, no bag written at {self.out}")
            return
        try:
            self._write_held()
        except Exception as exc:
            return self._fail(exc)
        self._flush_poses()
        writer, self.writer = self.writer, None
        if writer is None:  # the poses' write failed (_fail)
            return
        try:
            writer.close()  # aborts itself on an error: no bag that looks complete
        except Exception as exc:
            return self._fail(exc)
        self.get_logger().info(
            f"{why}: {writer.frames_written} frames, {writer.poses_written} poses written to"
            f" {self.out}"
        )

    def destroy_node(self) -> None:
        # destroyed first: after a Ctrl-C the context is shut down, and the finishing log line
        # would print "Failed to publish log message to rosout"; the bag needs no ROS
        super().destroy_node()
        self.finish("shutting down")


def main(args=None) -> int:
    return main_loop(RecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
