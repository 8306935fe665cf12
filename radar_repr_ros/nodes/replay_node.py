"""replay_node: plays radar bags into the graph at the recorded rate (or ``rate`` times it).

Publishes the recorded CDR bytes as they are (no decode/encode): ``/radar/adc`` (5 Hz),
``/mocap/pose`` (~100 Hz), ``/clock`` (each message's log time, for ``use_sim_time``),
``/radar/config`` and ``/scene`` transient-local at each bag start, ``/tf_static`` where
``tf2_msgs`` imports, and JSON events on ``/replay/events`` (bag_start / bag_end / done).

Evaluation mode (``evaluation: true``): reliable, transient-local QoS; the replay waits until
``/radar/adc`` has ``min_subscribers`` matched subscriptions (and ``/mocap/pose`` one, when
``wait_for_evaluator``), holds frames back while the evaluator lags more than ``max_lag_frames``,
and waits at each bag end until the evaluator has every frame (``/evaluator/progress``).
"""
from __future__ import annotations

import json
import sys
import time

from rclpy.node import Node
from std_msgs.msg import String

from .. import interfaces as itf
from ._ros import Diagnostics, declare, main_loop, qos, topic_qos
from .core import FlowControl, Pacer

_MAX_PER_TICK = 200  # keep the executor responsive when many messages are due at once


class ReplayNode(Node):
    """Bag player with real-time pacing, loop and a lossless evaluation mode."""

    def __init__(self, **kwargs) -> None:
        super().__init__("replay_node", **kwargs)
        self.bags = list(declare(self, "bags", [""], "bag directories (or .mcap files) to play, in order"))
        self.bags = [b for b in self.bags if b]
        self.rate = declare(self, "rate", 1.0, "playback speed: 1.0 = recorded 5 Hz; 0 = as fast as allowed")
        self.loop = declare(self, "loop", False, "start again after the last bag (ignored in evaluation mode)")
        self.evaluation = declare(self, "evaluation", False, "lossless replay: reliable QoS, waits for subscribers and the evaluator")
        self.min_subscribers = declare(self, "min_subscribers", 1, "evaluation mode: matched /radar/adc subscriptions to wait for")
        self.wait_for_evaluator = declare(self, "wait_for_evaluator", True, "evaluation mode: also wait for the evaluator (pose subscription, progress)")
        self.max_lag_frames = declare(self, "max_lag_frames", 20, "evaluation mode: frames the evaluator may lag behind")
        self.wait_timeout_s = declare(self, "wait_timeout_s", 60.0, "evaluation mode: give up waiting for subscribers/evaluator after this")
        self.diag = Diagnostics(self)
        self.pubs = {t: self.create_publisher(self._msg_type(t), t, topic_qos(t, self.evaluation))
                     for t in (itf.TOPIC_ADC, itf.TOPIC_POSE, itf.TOPIC_CONFIG, itf.TOPIC_SCENE)}
        self.pubs[itf.TOPIC_TF_STATIC] = self._tf_publisher()
        from rosgraph_msgs.msg import Clock
        self.pub_clock = self.create_publisher(Clock, itf.TOPIC_CLOCK, qos(itf.CLOCK))
        self.pub_events = self.create_publisher(String, itf.TOPIC_REPLAY_EVENTS, qos(itf.EVENTS))
        self.create_subscription(String, itf.TOPIC_EVAL_PROGRESS, self._on_progress, qos(itf.EVENTS))
        self.flow = FlowControl(self.max_lag_frames)
        self.pacer = Pacer(self.rate)
        self.state, self.bag_index, self.frames_total = "waiting", -1, 0
        self.finished = not self.bags
        self.exit_when_finished = True  # like `ros2 bag play`: the process ends with the replay
        self._reader = self._it = self._next = None
        self._since = time.monotonic()
        self._evaluator_ready = False
        self.timer = self.create_timer(0.004, self._tick)
        if not self.bags:
            self.get_logger().error("no bags given (parameter 'bags'): nothing to replay")

    @staticmethod
    def _msg_type(topic: str):
        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import Image
        return {itf.TOPIC_ADC: Image, itf.TOPIC_POSE: PoseStamped}.get(topic, String)

    def _tf_publisher(self):
        try:
            from tf2_msgs.msg import TFMessage  # real Jazzy installs only; the PyPI wheels lack it
        except ImportError:
            return None
        return self.create_publisher(TFMessage, itf.TOPIC_TF_STATIC, qos(itf.LATCHED))

    def _on_progress(self, msg: String) -> None:
        try:
            p = json.loads(msg.data)
            self._evaluator_ready = bool(p.get("ready", False))
            self.flow.progress(int(p.get("bag", -1)), int(p.get("complete", 0)), bool(p.get("done", False)),
                               int(p.get("poses", 0)))
        except (ValueError, TypeError, AttributeError):
            self.diag.fault("bad_progress", "ignoring malformed /evaluator/progress message")

    def _event(self, **payload) -> None:
        self.pub_events.publish(String(data=json.dumps(payload)))

    def _evaluator_active(self) -> bool:
        return self.evaluation and self.wait_for_evaluator and self.count_publishers(itf.TOPIC_EVAL_PROGRESS) > 0

    def _timed_out(self, what: str) -> bool:
        if time.monotonic() - self._since < self.wait_timeout_s:
            return False
        self.diag.fault("wait_timeouts", f"gave up waiting for {what} after {self.wait_timeout_s} s")
        return True

    def _tick(self) -> None:
        if self.finished:
            return
        if self.state == "waiting":
            if self.evaluation and not self._ready() and not self._timed_out("subscribers"):
                return
            self._open_next()
        if self.state == "playing":
            self._play()
        if self.state == "draining":
            if self._evaluator_active() and not self.flow.drained() and not self._timed_out("the evaluator"):
                return
            self._open_next()

    def _ready(self) -> bool:
        if self.pubs[itf.TOPIC_ADC].get_subscription_count() < self.min_subscribers:
            return False
        if self.wait_for_evaluator and self.count_subscribers(itf.TOPIC_POSE) > 0:
            return self.pubs[itf.TOPIC_POSE].get_subscription_count() > 0 and self._evaluator_ready
        return True

    def _open_next(self) -> None:
        from ..bag.reader import RadarBagReader
        if self._reader is not None:
            self._reader.close()
        self.bag_index += 1
        if self.bag_index >= len(self.bags):
            if not (self.loop and not self.evaluation):
                return self._finish()
            self.bag_index = 0
        path = self.bags[self.bag_index]
        try:
            self._reader = RadarBagReader(path)
        except ValueError as exc:
            self.diag.fault("bad_bags", f"skipping bag {path}: {exc}")
            return self._open_next()
        topics = self._reader.topics
        latched = [itf.TOPIC_CONFIG, itf.TOPIC_SCENE] + ([itf.TOPIC_TF_STATIC] if self.pubs[itf.TOPIC_TF_STATIC] else [])
        for _topic, _type, _t, raw in self._reader.iter_raw([t for t in latched if t in topics]):
            self.pubs[_topic].publish(bytes(raw))
        self.flow.new_bag(self.bag_index)
        self._event(event="bag_start", index=self.bag_index, path=str(path), frames=self._reader.frame_count,
                    poses=topics.get(itf.TOPIC_POSE, ("", 0))[1], scene=self._reader.scene,
                    config=self._reader.config.to_json())
        self._it = self._reader.iter_raw([itf.TOPIC_ADC, itf.TOPIC_POSE])
        self._next = next(self._it, None)
        self.pacer.start(self._next[2] if self._next else 0, time.monotonic_ns())
        self.state = "playing"
        self.get_logger().info(f"playing bag {self.bag_index + 1}/{len(self.bags)}: {path}")

    def _play(self) -> None:
        from rosgraph_msgs.msg import Clock
        flow_on = self._evaluator_active()
        for _ in range(_MAX_PER_TICK):
            if self._next is None:
                self._event(event="bag_end", index=self.bag_index, frames=self.flow.published,
                            poses=self.flow.poses_published)
                self.state, self._since = "draining", time.monotonic()
                return
            topic, _type, t_ns, raw = self._next
            if not self.pacer.due(t_ns, time.monotonic_ns()):
                return
            if not self.flow.may_publish(flow_on, frame=topic == itf.TOPIC_ADC):
                return
            if topic == itf.TOPIC_ADC:
                self.flow.published += 1
                self.frames_total += 1
                self.diag.count("published")
            else:
                self.flow.poses_published += 1
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
            self.pub_clock.publish(clock)
            self.pubs[topic].publish(bytes(raw))
            self._next = next(self._it, None)

    def _finish(self) -> None:
        self.finished = True
        self.state = "done"
        self._event(event="done", bags=len(self.bags), frames=self.frames_total)
        self.diag.publish()
        self.get_logger().info(f"replay done: {self.frames_total} frames from {len(self.bags)} bag(s)")

    def destroy_node(self):
        if self._reader is not None:
            self._reader.close()
        return super().destroy_node()


def main(args=None) -> int:
    return main_loop(ReplayNode, args)


if __name__ == "__main__":
    sys.exit(main())
