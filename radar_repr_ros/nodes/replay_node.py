"""replay_node: plays radar bags into the graph at the recorded rate (or ``rate`` times it).

Publishes the recorded CDR bytes as they are (no decode/encode), on names relative to the node's
namespace (``-r __ns:=/drone1`` gives ``/drone1/radar/adc``): ``radar/adc`` (5 Hz),
``mocap/pose`` (~100 Hz), ``radar/config`` and ``scene`` transient-local at each bag start, JSON
events on ``replay/events`` (bag_start / bag_end / done); and on the global ``/clock`` (with
every ADC frame, else at most 40 Hz of bag time, for ``use_sim_time``) and ``/tf_static`` (where
``tf2_msgs`` imports).  ``frame_prefix`` ('drone1/') prefixes the frame ids of the ADC frames
and of /tf_static (the ADC header is rewritten in place; the rest of the 1 MiB stays as is).

Evaluation mode (``evaluation: true``): reliable, transient-local QoS; the replay waits until
``/radar/adc`` has ``min_subscribers`` matched subscriptions, ``/radar/config`` every one the
graph shows (a node whose config reader matches late would get maps before its config), and
``/mocap/pose`` one, when ``wait_for_evaluator``; holds frames back while the evaluator lags more
than ``max_lag_frames``, and waits at each bag end until the evaluator has every frame
(``/evaluator/progress``).
"""

from __future__ import annotations

import json
import sys
import time

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image
from std_msgs.msg import String

from .. import interfaces as itf
from ._ros import Diagnostics, declare, main_loop, qos, topic_qos, wall_timer
from .core import FlowControl, Pacer
from .playlist import (
    BagPlaylist,
    cdr_header_frame_id,
    cdr_header_stamp_ns,
    with_header_frame_id,
)

_MAX_PER_TICK = 200  # keep the executor responsive when many messages are due at once
_POLL_S = 0.004  # waiting for subscribers, draining, or replaying as fast as allowed
_CLOCK_PERIOD_NS = 25_000_000  # /clock at 40 Hz of bag time (and with every ADC frame)


class ReplayNode(Node):
    """Bag player with real-time pacing, loop and a lossless evaluation mode."""

    def __init__(self, **kwargs) -> None:
        super().__init__("replay_node", **kwargs)
        bags = declare(self, "bags", [""], "bag directories (or .mcap files) to play, in order")
        self.rate = declare(
            self,
            "rate",
            1.0,
            "playback speed: 1.0 = recorded 5 Hz; 0 = as fast as allowed; set at run time, "
            "the next message is paced at the new rate",
            minimum=0.0,
            on_set=self._set_rate,
        )
        self.loop = declare(
            self, "loop", False, "start again after the last bag (ignored in evaluation mode)"
        )
        self.evaluation = declare(
            self,
            "evaluation",
            False,
            "lossless replay: reliable QoS, waits for subscribers and the evaluator",
        )
        self.min_subscribers = declare(
            self,
            "min_subscribers",
            1,
            "evaluation mode: matched /radar/adc subscriptions to wait for",
            minimum=0,
        )
        self.min_config_subscribers = declare(
            self,
            "min_config_subscribers",
            0,
            "evaluation mode: matched /radar/config subscriptions to wait for (0: as many as the "
            "graph shows)",
            minimum=0,
        )
        self.wait_for_evaluator = declare(
            self,
            "wait_for_evaluator",
            True,
            "evaluation mode: also wait for the evaluator (pose subscription, progress)",
        )
        self.max_lag_frames = declare(
            self,
            "max_lag_frames",
            20,
            "evaluation mode: frames the evaluator may lag behind",
            minimum=1,
        )
        self.wait_timeout_s = declare(
            self,
            "wait_timeout_s",
            60.0,
            "evaluation mode: give up waiting for subscribers/evaluator after this",
            minimum=0.0,
            exclusive=True,
        )
        self.batch_ns = int(
            1e6
            * declare(
                self,
                "batch_ms",
                50.0,
                "at a rate: what falls due within this many ms goes out in one wake-up (at most "
                "this early, never late); fewer wake-ups, less CPU",
                minimum=0.0,
                maximum=200.0,
            )
        )
        self.frame_prefix = declare(
            self,
            "frame_prefix",
            "",
            "prefix of the recorded frame ids (radar_link, base_link), e.g. 'drone1/' for a "
            "second drone; the world frame mocap stays shared",
        )
        try:
            itf.check_frame_prefix(self.frame_prefix)
        except ValueError as exc:
            raise SystemExit(
                f"replay_node: parameter frame_prefix={self.frame_prefix!r} {exc}"
            ) from None
        self.diag = Diagnostics(self, hardware_id="radar")  # the recorded radar's source
        self.pubs = {
            t: self.create_publisher(
                cls, itf.node_topic(t), topic_qos(t, self.evaluation, role="publisher")
            )
            for t, cls in (
                (itf.TOPIC_ADC, Image),
                (itf.TOPIC_POSE, PoseStamped),
                (itf.TOPIC_CONFIG, String),
                (itf.TOPIC_SCENE, String),
            )
        }
        self.pubs[itf.TOPIC_TF_STATIC] = self._tf_publisher()
        self.pub_clock = self.create_publisher(Clock, itf.TOPIC_CLOCK, qos(itf.CLOCK))
        self.pub_events = self.create_publisher(
            String, itf.node_topic(itf.TOPIC_REPLAY_EVENTS), qos(itf.EVENTS)
        )
        self.create_subscription(
            String, itf.node_topic(itf.TOPIC_EVAL_PROGRESS), self._on_progress, qos(itf.EVENTS)
        )
        latched = [itf.TOPIC_CONFIG, itf.TOPIC_SCENE] + (
            [itf.TOPIC_TF_STATIC] if self.pubs[itf.TOPIC_TF_STATIC] else []
        )
        self.playlist = BagPlaylist(
            bags,
            loop=self.loop and not self.evaluation,
            latched=latched,
            on_skip=lambda path, exc: self.diag.fault("bad_bags", f"skipping bag {path}: {exc}"),
        )
        self.flow = FlowControl(self.max_lag_frames)
        self.pacer = Pacer(self.rate)
        self.state, self.frames_total = "waiting", 0
        self.finished = not self.playlist.bags
        self.exit_when_finished = True  # like `ros2 bag play`: the process ends with the replay
        self._it = self._next = None
        self._since = time.monotonic()
        self._evaluator_ready = False
        # bag time is paced against the wall clock: while playing at a rate, the timer is armed
        # for the next message's due time; waiting, draining or as fast as allowed it polls
        self.timer = wall_timer(self, _POLL_S, self._tick)
        self._period_ns = int(_POLL_S * 1e9)
        self._clock_ns = -(2**62)  # bag time of the last /clock
        self._frame_ids: dict[str, str] = {}  # recorded ADC frame id -> prefixed
        #: the process's exit status (main_loop returns it): 1 when no frame was played
        self.exit_code = 0
        if self.finished:
            self.exit_code = 1
            self.get_logger().error("no bags given (parameter 'bags'): nothing to replay")

    def _set_rate(self, rate: float) -> None:
        """``rate`` set at run time: bag time goes on from where it is, at the new rate, and the
        timer is re-armed for the next message's new due time."""
        self.rate = rate
        if self._next is None:  # between bags: the next bag starts at the new rate
            self.pacer.rate = float(rate)
        else:
            self.pacer.set_rate(rate, self._next[1], time.monotonic_ns())
        self._arm_timer()

    def _tf_publisher(self):
        try:
            from tf2_msgs.msg import TFMessage  # real Jazzy installs only; the PyPI wheels lack it
        except ImportError:
            return None
        return self.create_publisher(TFMessage, itf.TOPIC_TF_STATIC, qos(itf.LATCHED))

    def _adc_frame_id(self, raw: bytes) -> str:
        """The prefixed frame id of a recorded ADC frame (cached: one frame id per bag)."""
        recorded = cdr_header_frame_id(raw)
        cached = self._frame_ids.get(recorded)
        if cached is None:
            cached = self._frame_ids[recorded] = itf.frame(recorded, self.frame_prefix)
        return cached

    def _prefixed_transforms(self, raw: bytes) -> bytes:
        """The recorded /tf_static with ``frame_prefix`` on its frames (mocap excepted)."""
        from rclpy.serialization import deserialize_message, serialize_message
        from tf2_msgs.msg import TFMessage

        msg = deserialize_message(raw, TFMessage)
        for t in msg.transforms:
            t.header.frame_id = itf.frame(t.header.frame_id, self.frame_prefix)
            t.child_frame_id = itf.frame(t.child_frame_id, self.frame_prefix)
        return serialize_message(msg)

    def _on_progress(self, msg: String) -> None:
        overclaims = self.flow.overclaims
        try:
            self._evaluator_ready = self.flow.progress_json(msg.data)
        except ValueError as exc:  # names /evaluator/progress and the reason
            return self.diag.fault("bad_progress", f"ignoring a malformed message: {exc}")
        if self.flow.overclaims > overclaims:
            self.diag.fault(
                "bad_progress", "/evaluator/progress claims more than was published: clamped"
            )

    def _event(self, **payload) -> None:
        self.pub_events.publish(String(data=json.dumps(payload)))

    def _evaluator_active(self) -> bool:
        return (
            self.evaluation
            and self.wait_for_evaluator
            and self.count_publishers(itf.node_topic(itf.TOPIC_EVAL_PROGRESS)) > 0
        )

    def _timed_out(self, what: str) -> bool:
        if time.monotonic() - self._since < self.wait_timeout_s:
            return False
        self.diag.fault(
            "wait_timeouts", f"gave up waiting for {what} after {self.wait_timeout_s} s"
        )
        return True

    def _tick(self) -> None:
        self._step()
        self._arm_timer()

    def _arm_timer(self) -> None:
        """Next tick: at the next message's due time while playing at a rate (1 ms .. 0.2 s
        ahead), else after the poll period."""
        period = int(_POLL_S * 1e9)
        if self.state == "playing" and self._next is not None and self.pacer.rate > 0:
            # wake at the next message's due time and send with it what falls due within
            # batch_ns after it: at 50 ms, 100 Hz poses go out five per wake-up
            wait = self.pacer.wait_ns(self._next[1], time.monotonic_ns())
            period = min(max(wait, 1_000_000), 200_000_000)
        if period != self._period_ns:
            self.timer.timer_period_ns = period
            self.timer.reset()
            self._period_ns = period

    def _step(self) -> None:
        if self.finished:
            return
        if self.state == "waiting":
            if self.evaluation and not self._ready() and not self._timed_out("subscribers"):
                return
            self._open_next()
        if self.state == "playing":
            self._play()
        if self.state == "draining":
            if (
                self._evaluator_active()
                and not self.flow.drained()
                and not self._timed_out("the evaluator")
            ):
                return
            self._open_next()

    def _ready(self) -> bool:
        if self.pubs[itf.TOPIC_ADC].get_subscription_count() < self.min_subscribers:
            return False
        config_readers = self.min_config_subscribers or self.count_subscribers(
            itf.node_topic(itf.TOPIC_CONFIG)
        )
        if self.pubs[itf.TOPIC_CONFIG].get_subscription_count() < config_readers:
            return False
        if self.wait_for_evaluator and self.count_subscribers(itf.node_topic(itf.TOPIC_POSE)) > 0:
            return self.pubs[itf.TOPIC_POSE].get_subscription_count() > 0 and self._evaluator_ready
        return True

    def _open_next(self) -> None:
        if self.playlist.next_bag() is None:
            return self._finish()
        for topic, raw in self.playlist.latched_messages():
            if topic == itf.TOPIC_TF_STATIC and self.frame_prefix:
                raw = self._prefixed_transforms(raw)
            self.pubs[topic].publish(raw)
        self.flow.new_bag(self.playlist.play)
        self._stamps: list[int] = []
        self._event(**self.playlist.describe())
        self._it = self.playlist.stream()
        self._next = next(self._it, None)
        self.pacer.start(self._next[1] if self._next else 0, time.monotonic_ns())
        self.state = "playing"
        # each bag once at info; the passes of a loop at debug (a short bag looped at rate 0
        # logged ten lines a second)
        first_pass = self.playlist.play < len(self.playlist.bags)
        (self.get_logger().info if first_pass else self.get_logger().debug)(
            f"playing bag {self.playlist.index + 1}/{len(self.playlist.bags)}: "
            f"{self.playlist.bags[self.playlist.index]}"
        )

    def _play(self) -> None:
        flow_on = self._evaluator_active()
        for _ in range(_MAX_PER_TICK):
            if self._next is None:
                # the stamps of the frames played: the evaluator rejects estimates of any other
                # stamp
                self._event(
                    event="bag_end",
                    index=self.playlist.play,
                    frames=self.flow.published,
                    poses=self.flow.poses_published,
                    stamps=self._stamps,
                )
                self.state, self._since = "draining", time.monotonic()
                return
            topic, t_ns, raw = self._next
            # due within batch_ns: published in this tick (one wake-up for what is due together)
            if self.pacer.wait_ns(t_ns, time.monotonic_ns()) > self.batch_ns:
                return
            if not self.flow.may_publish(flow_on, frame=topic == itf.TOPIC_ADC):
                return
            if topic == itf.TOPIC_ADC:
                self._stamps.append(cdr_header_stamp_ns(raw))
                self.flow.published += 1
                self.frames_total += 1
                self.diag.count("published")
            else:
                self.flow.poses_published += 1
            # /clock: with every ADC frame, and otherwise at most every _CLOCK_PERIOD_NS of bag
            # time (40 Hz, as ros2 bag play's default), not once per 100 Hz pose
            if topic == itf.TOPIC_ADC or t_ns - self._clock_ns >= _CLOCK_PERIOD_NS:
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = divmod(int(t_ns), 1_000_000_000)
                self.pub_clock.publish(clock)
                self._clock_ns = t_ns
            if topic == itf.TOPIC_ADC and self.frame_prefix:
                raw = with_header_frame_id(raw, self._adc_frame_id(raw))
            self.pubs[topic].publish(raw)
            self._next = next(self._it, None)

    def _finish(self) -> None:
        self.finished = True
        self.state = "done"
        self._event(event="done", bags=len(self.playlist.bags), frames=self.frames_total)
        self.diag.publish()
        done = f"replay done: {self.frames_total} frames from {len(self.playlist.bags)} bag(s)"
        if self.frames_total == 0:  # every bag missing or unreadable: a failure, not a replay
            self.exit_code = 1
            self.get_logger().error(done + ": no bag could be played")
        else:
            self.get_logger().info(done)

    def destroy_node(self):
        self.playlist.close()
        return super().destroy_node()


def main(args=None) -> int:
    return main_loop(ReplayNode, args)


if __name__ == "__main__":
    sys.exit(main())
