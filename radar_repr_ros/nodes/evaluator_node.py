"""evaluator_node: every estimate stream + ``/mocap/pose`` -> running Table II, a report at the end
of the replay (or on SIGINT, marked partial), progress on ``/diagnostics`` and
``/evaluator/progress``.

Ground truth is the core's :func:`~radar_repr_ros.tasks.ground_truth.ground_truth`, evaluated
at each frame's header stamp from the MOCAP poses received; the statistics and the report are
``radar-repr evaluate``'s own (:mod:`.live_eval`), so ``results.json`` has the same shape.  It
also gathers the other nodes' ``/diagnostics`` counters to report frames seen / processed /
dropped per stage.  A frame inside a MOCAP gap is excluded from the metrics and counted.
"""

from __future__ import annotations

import json
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from std_msgs.msg import String

from .. import interfaces as itf
from ..codec import estimate_from_msg
from ..jsonio import load_json
from ..rows import DEFAULT_KIND, KINDS, ROWS
from ..sim.scene import check_scene_dict
from ._ros import (
    ConfigListener,
    Diagnostics,
    EstimatePublishers,
    declare,
    main_loop,
    qos,
    stamp_ns,
    topic_qos,
    wall_timer,
)
from .core import check_replay_event
from .live_eval import LiveEvaluation

#: add_estimate / add_pose statuses that are faults -> (counter, log text)
_ESTIMATE_FAULTS = {
    "duplicate": ("duplicate_estimates", "repeated: ignored"),
    "conflict": ("conflict", "differs from the one received for that frame: refused"),
    "unexpected": ("unexpected_stamp", "is for no frame the replay published: ignored"),
}
_POSE_FAULTS = {
    "bad_pose": "a non-finite value or a quaternion that is not unit length",
    "pose_order": "its stamp repeats or goes back",
    "extra_poses": "the bag announced fewer poses",
}
#: topics that one node of the graph publishes (estimates are added per row)
#: a running-metrics refresh that took d s waits 20 d (minus the 1 s timer period) for the next
_METRICS_COST_FACTOR = 20.0
_EXCLUSIVE_TOPICS = (
    itf.TOPIC_ADC,
    itf.TOPIC_POSE,
    itf.TOPIC_CONFIG,
    itf.TOPIC_SCENE,
    itf.TOPIC_RD,
    itf.TOPIC_RA,
    itf.TOPIC_LATENT,
    itf.TOPIC_REPLAY_EVENTS,
    itf.TOPIC_EVAL_PROGRESS,
)


class EvaluatorNode(Node):
    """Live Table II of the learned row and the classical row against MOCAP ground truth."""

    def __init__(self, **kwargs) -> None:
        super().__init__("evaluator_node", **kwargs)
        #: this node's name, also after destroy_node (the report on Ctrl-C is written then)
        self.node_name = self.get_name()
        self.evaluation = declare(
            self,
            "evaluation",
            False,
            "reliable QoS with depth (no frame lost) instead of sensor-data QoS",
        )
        self.learned = learned = declare(
            self,
            "learned",
            ROWS[DEFAULT_KIND],  # the row of encoder_node's and task_node's default model
            "Table II row of the estimates on /radar/... ('' = none); it must be the row of "
            "task_node's model (a different one is counted as row_mismatch)",
            choices=("", *(ROWS[k] for k in KINDS)),
        )
        baseline = declare(
            self,
            "baseline",
            True,
            "also evaluate the classical row 'radar' on /radar/baseline/...",
        )
        self.report_dir = declare(
            self,
            "report_dir",
            "",
            "write the report here at the end of the replay or on SIGINT ('' = none)",
        )
        self.exit_when_finished = declare(
            self, "exit_on_done", False, "stop the node once the report is written"
        )
        self.exclusive = declare(
            self,
            "exclusive_topics",
            False,
            "count every publisher beyond the graph's own "
            "on the run's topics as foreign_publishers (the run is then not complete)",
        )
        rows = (
            ("radar" if baseline else "", itf.BASELINE_PREFIX),
            (learned, itf.LEARNED_PREFIX),
        )  # Table II order
        self.streams = {m: p for m, p in rows if m}
        self.live = LiveEvaluation(self.streams)
        self.diag = Diagnostics(
            self,
            inputs=tuple(f"{prefix}/..." for prefix in self.streams.values()),
            flow=tuple(f"{m}/{t}" for m in self.streams for t in itf.ESTIMATE_TOPICS),
        )
        self.config = ConfigListener(self, self.diag, self.live.set_config)
        self.stages: dict[str, dict[str, int]] = {}
        self.stage_seen: dict[str, float] = {}  # stage -> monotonic time of its last /diagnostics
        self._closing: float | None = None
        self.finished = self.replay_done = False
        self.report_files = []
        self.report_error: str | None = None  # why the report could not be written
        self._poses = 0
        self._row_checked = False  # a row mismatch is counted once
        from geometry_msgs.msg import PoseStamped

        types = EstimatePublishers.message_types()
        for method, prefix in self.streams.items():
            for task in itf.ESTIMATE_TOPICS:
                topic = itf.estimate_topic(task, prefix)
                self.create_subscription(
                    types[task],
                    itf.node_topic(topic),
                    lambda m, me=method, t=task: self._on_estimate(me, t, m),
                    topic_qos(topic, self.evaluation, role="subscriber"),
                )
        self.create_subscription(
            PoseStamped,
            itf.node_topic(itf.TOPIC_POSE),
            self._on_pose,
            topic_qos(itf.TOPIC_POSE, self.evaluation, role="subscriber"),
        )
        self.create_subscription(
            String, itf.node_topic(itf.TOPIC_SCENE), self._on_scene, qos(itf.LATCHED_READER)
        )
        self.create_subscription(
            String, itf.node_topic(itf.TOPIC_REPLAY_EVENTS), self._on_event, qos(itf.EVENTS)
        )
        self.create_subscription(
            DiagnosticArray, itf.TOPIC_DIAGNOSTICS, self._on_diagnostics, qos(itf.DIAGNOSTICS)
        )
        self.pub_progress = self.create_publisher(
            String, itf.node_topic(itf.TOPIC_EVAL_PROGRESS), qos(itf.EVENTS)
        )
        wall_timer(self, 1.0, self._report_progress)
        wall_timer(self, 0.25, self._maybe_finish)
        self._foreign: dict[str, int] = {}
        self._next_metrics = 0.0  # monotonic time of the next running-metrics refresh
        if self.exclusive:
            wall_timer(self, 1.0, self._check_publishers)
        self.get_logger().info(
            f"evaluating {', '.join(self.streams)} against /mocap/pose; report: "
            f"{self.report_dir or 'none'}"
        )

    def _on_estimate(self, method: str, task: str, msg) -> None:
        status = self.live.add_estimate(
            method, task, stamp_ns(msg.header), estimate_from_msg(task, msg)
        )
        if status == "new_frame":
            self.diag.count("seen")
        if status in _ESTIMATE_FAULTS:
            key, text = _ESTIMATE_FAULTS[status]
            return self.diag.fault(
                key, f"{method} {task} estimate at {stamp_ns(msg.header)} ns {text}"
            )
        self.diag.count(f"{method}/{task}")
        if status == "complete":
            self.diag.count("processed")
            self._send_progress()

    def _on_pose(self, msg) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        status = self.live.add_pose(stamp_ns(msg.header), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
        if status != "ok":
            return self.diag.fault(
                status, f"MOCAP pose at {stamp_ns(msg.header)} ns refused: {_POSE_FAULTS[status]}"
            )
        self._poses += 1
        if self._poses % 50 == 0 or (self.live.bags and self.live.bag_done(self.live.bags[-1])):
            self._send_progress()  # the replay holds poses back while we lag (flow control)

    def _on_scene(self, msg: String) -> None:
        try:
            scene = load_json(msg.data, itf.TOPIC_SCENE, check=check_scene_dict)
        except ValueError as exc:
            return self.diag.fault("bad_scene", f"ignoring an invalid scene: {exc}")
        known = self.live.current.scene if self.live.bags else self.live.scene
        if known is not None and scene != known:
            return self.diag.fault(
                "scene_changed", "refusing a second, different /scene for the bag being evaluated"
            )
        self.live.set_scene(scene)

    def _on_event(self, msg: String) -> None:
        from ..config.radar_config import RadarConfig

        try:
            ev = load_json(msg.data, itf.TOPIC_REPLAY_EVENTS, check=check_replay_event)
            last = self.live.bags[-1].index if self.live.bags else -1
            if ev["event"] == "bag_start":
                if int(ev["index"]) not in (last, last + 1) or self.replay_done:
                    raise ValueError(f"bag_start of bag {ev['index']} after bag {last}")
                self.live.start_bag(
                    ev["index"],
                    ev["path"],
                    ev["frames"],
                    scene=ev.get("scene"),
                    config=(
                        RadarConfig.from_json(ev["config"], f"{itf.TOPIC_REPLAY_EVENTS} config")
                        if ev.get("config")
                        else None
                    ),
                    poses=ev.get("poses"),
                )
            elif ev["event"] == "bag_end":
                if int(ev["index"]) != last or self.live.bags[-1].ended:
                    raise ValueError(f"bag_end of bag {ev['index']} while bag {last} is playing")
                removed = self.live.end_bag(
                    ev["index"], ev["frames"], ev.get("poses"), ev.get("stamps")
                )
                if removed:  # one count per estimate
                    self.diag.fault(
                        "unexpected_stamp",
                        f"{removed} estimate(s) at stamps the replay never"
                        " published: excluded from the metrics",
                        removed,
                    )
            elif ev["event"] == "done":
                self.replay_done = True
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            return self.diag.fault(
                "bad_events", f"ignoring a malformed /replay/events message: {exc}"
            )
        self._send_progress()

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        # /diagnostics is global: only the stages of this node's namespace (another drone's
        # graph reports there too)
        prefix = f"radar_repr_ros{self.get_namespace().rstrip('/')}/"
        for status in msg.status:
            name = status.name[len(prefix) :]
            if status.name.startswith(prefix) and "/" not in name and name != self.get_name():
                self.stages[name] = {
                    kv.key: int(kv.value) for kv in status.values if kv.value.lstrip("-").isdigit()
                }
                self.stage_seen[name] = time.monotonic()
                if name == "task_node":
                    self._check_row(
                        next((kv.value for kv in status.values if kv.key == "model"), "")
                    )

    def _check_row(self, model: str) -> None:
        """The learned row must be the row of the model task_node runs: a graph started node by
        node with ``learned: RDVAE`` labelled RD+RAVAE's estimates "RDVAE" (issue 32)."""
        row = ROWS.get(model)
        if self.learned and row and row != self.learned and not self._row_checked:
            self._row_checked = True
            self.diag.fault(
                "row_mismatch",
                f"task_node runs model {model} ({row}) but this node labels its estimates "
                f"{self.learned}: set learned:={row}",
                error=True,
            )

    def _send_progress(self) -> None:
        bag = self.live.bags[-1] if self.live.bags else None
        ready = all(
            self.count_publishers(itf.node_topic(itf.estimate_topic(t, p))) > 0
            for p in self.streams.values()
            for t in itf.ESTIMATE_TOPICS
        )
        self.pub_progress.publish(
            String(
                data=json.dumps(
                    {
                        "ready": ready,
                        "bag": bag.index if bag else -1,
                        "complete": bag.complete if bag else 0,
                        "poses": bag.pose_count if bag else 0,
                        "done": bool(bag and self.live.bag_done(bag)),
                    }
                )
            )
        )
        if (
            self.replay_done
            and self._closing is None
            and all(self.live.bag_done(b) for b in self.live.bags)
        ):
            self._closing = time.monotonic()  # finish once every stage has sent fresh counters

    def _maybe_finish(self) -> None:
        if self._closing is None or self.finished:
            return
        fresh = all(t > self._closing for t in self.stage_seen.values())
        if fresh or time.monotonic() - self._closing > 3.0:
            self.finish(partial=False)

    def _report_progress(self) -> None:
        self._send_progress()
        # the running metrics cost at most ~5 % of a core: refreshed every second, or every
        # 20x the last refresh's time once a long live run makes them slower than 50 ms
        if time.monotonic() < self._next_metrics:
            return
        started = time.perf_counter()
        try:
            self._refresh_metrics()
        finally:
            took = time.perf_counter() - started
            self._next_metrics = time.monotonic() + max(0.0, _METRICS_COST_FACTOR * took - 1.0)
            self.diag.extra["metrics_refresh_ms"] = f"{took * 1e3:.1f}"

    def _refresh_metrics(self) -> None:
        from ..tasks.evaluate import combine

        try:
            evaluations, gaps = self.live.evaluations(settled_gaps=True)
        except ValueError as exc:  # e.g. a scene without the planes its task_walls name
            return self.diag.fault("eval_errors", f"cannot evaluate yet: {exc}")
        if gaps > self.diag.counters["pose_gap_frames"]:
            self.diag.fault(
                "pose_gap_frames",
                f"{gaps - self.diag.counters['pose_gap_frames']} more frame(s) inside"
                " a MOCAP gap: excluded from the metrics",
            )
            self.diag.counters["pose_gap_frames"] = gaps
        for method, row in (combine(evaluations) if evaluations else {}).items():
            for task, st in row.items():
                self.diag.extra[f"{method}/{task}"] = st.summary_text()

    def _check_publishers(self) -> None:
        """Count publishers beyond the graph's own (one per topic) on the run's topics."""
        for topic in _EXCLUSIVE_TOPICS + tuple(
            itf.estimate_topic(t, p) for p in self.streams.values() for t in itf.ESTIMATE_TOPICS
        ):
            excess = self.count_publishers(itf.node_topic(topic)) - 1
            if excess > self._foreign.get(topic, 0):
                self.diag.fault(
                    "foreign_publishers",
                    f"{excess} foreign publisher(s) on {topic}: the run is not "
                    "complete (another run in this ROS domain, or forged input)",
                    excess - self._foreign.get(topic, 0),
                    error=True,
                )
                self._foreign[topic] = excess

    def integrity_faults(self) -> dict[str, int]:
        """Faults of any stage that mean foreign or forged input (:data:`~.core.INTEGRITY_KEYS`),
        as ``{"stage/key": count}``; empty for a clean run."""
        from .core import Counters, integrity_faults

        counters = Counters(self.diag.counters)
        stray_estimates, stray_poses = self.live.strays()  # arrived after the last bag was done
        counters.add("unexpected_stamp", stray_estimates)
        counters.add("extra_poses", stray_poses)
        found = {f"{self.node_name}/{k}": v for k, v in integrity_faults(counters).items()}
        for name, c in sorted(self.stages.items()):
            found.update({f"{name}/{k}": v for k, v in integrity_faults(c).items()})
        return found

    def stage_counts(self) -> dict[str, dict[str, int]]:
        stages = {
            name: {k: c.get(k, 0) for k in ("seen", "processed")}
            | {"dropped": c.get("seen", 0) - c.get("processed", 0)}
            | {k: v for k, v in c.items() if k not in ("seen", "processed", "published")}
            for name, c in sorted(self.stages.items())
        }
        replay = self.stages.get("replay_node", {})
        stages.setdefault("replay_node", {})["published"] = replay.get("published", 0)
        stages[self.node_name] = self.diag.counters.summary()
        return stages

    def _log(self, level: str, text: str) -> None:
        """Through the node's logger (severity, console, /rosout while the context lives); on
        stderr if the logger is unusable during a late shutdown."""
        try:
            getattr(self.get_logger(), level)(text)
        except Exception:  # pragma: no cover - rclpy torn down under us
            print(f"evaluator_node: {text}", file=sys.stderr)

    def on_interrupt(self) -> None:
        """Ctrl-C: the partial report (main_loop calls this after destroy_node)."""
        self.finish(partial=True)

    def finish(self, partial: bool) -> None:
        """Write the report (once) and mark the node finished."""
        if self.finished:
            return
        self.finished = True
        faults = self.integrity_faults()
        if self.report_dir:
            try:
                self.report_files = self.live.write(
                    self.report_dir,
                    partial=partial or bool(faults),
                    stages=self.stage_counts(),
                    integrity_faults=faults,
                )
            except (ValueError, OSError) as exc:
                self.report_error = str(exc)  # radar-repr pipeline: its error line, exit 2
                self._log("error", f"no report written to {self.report_dir}: {exc}")
                return
            self._log(
                "info", f"{'partial ' if partial else ''}report written to {self.report_dir}"
            )
        if self.context.ok():  # after Ctrl-C the context is already shut down
            self.diag.publish()


def main(args=None) -> int:
    return main_loop(EvaluatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
