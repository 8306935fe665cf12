"""The rclpy side of ``radar-repr bench graph`` (:mod:`radar_repr_ros.bench.graph_bench`).

The bench's own node (:class:`Probe`, started by :func:`start_probe`) publishes the ADC frames
and timestamps every arrival; :func:`image_type` and :func:`serialized_size` are the message
helpers of the bench's byte and codec figures.  Only this package imports rclpy; the bench
keeps the timing and the figures.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image
from std_msgs.msg import String

from .. import interfaces as itf
from ._ros import EstimatePublishers, qos, stamp_ns, topic_qos


@dataclass
class Probe:
    """The bench's own node: publishes the ADC frames and timestamps every arrival."""

    ctx: Any
    node: Any
    executor: Any
    adc: Any  # the ADC publisher
    got: dict[str, dict[int, int]]  # row -> stamp -> perf_counter_ns at the first arrival
    sent: dict[int, int] = field(default_factory=dict)  # stamp -> perf_counter_ns at publish

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def warm_up(self, raws: list) -> None:
        """Frames every 0.2 s until an estimate of both rows arrives (nodes started, torch
        loaded, matched; at most 180 s); then the arrivals are forgotten."""
        deadline = time.monotonic() + 180
        k = 0
        while not (self.got["learned"] and self.got["baseline"]) and time.monotonic() < deadline:
            msg = deserialize_message(raws[k % len(raws)], Image)
            msg.header.stamp.sec = 1 + k
            self.adc.publish(msg)
            self.spin_for(0.2)
            k += 1
        for row in self.got.values():
            row.clear()

    def publish_at_5hz(self, raws: list, frames: int) -> None:
        """``frames`` frames at 5 Hz (spinning between publishes), each publish time kept in
        ``sent``; then up to 2 s for the learned row's last estimates."""
        period = 0.2
        t_next = time.monotonic()
        for i in range(frames):
            msg = deserialize_message(raws[i % len(raws)], Image)
            stamp = 10_000 * 10**9 + i * 200_000_000
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
            data = serialize_message(msg)
            while time.monotonic() < t_next:
                self.executor.spin_once(
                    timeout_sec=max(0.0, min(0.005, t_next - time.monotonic()))
                )
            self.sent[stamp] = time.perf_counter_ns()
            self.adc.publish(data)
            t_next += period
        end = time.monotonic() + 2.0
        while time.monotonic() < end and len(self.got["learned"]) < frames:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def start_probe(cfg, adc_qos: str = "reliable") -> Probe:
    """A node in a context of its own, subscribed to the estimates, latents and RD maps (sensor
    data QoS; the RD maps a second time with the default QoS, reliable depth 10, as most users
    subscribe), with the config latched and an ADC publisher: reliable, or best effort like a
    REP 2003 sensor driver when ``adc_qos`` is "sensor_data"."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("graph_bench", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    got: dict[str, dict[int, int]] = {
        "learned": {},
        "baseline": {},
        "latent": {},
        "maps": {},
        "maps_reliable": {},
    }
    types = EstimatePublishers.message_types()

    def arrive(row):
        return lambda m: got[row].setdefault(stamp_ns(m.header), time.perf_counter_ns())

    node.create_subscription(
        types["distance"], itf.estimate_topic("distance"), arrive("learned"), qos(itf.SENSOR_DATA)
    )
    node.create_subscription(
        types["distance"],
        itf.estimate_topic("distance", itf.BASELINE_PREFIX),
        arrive("baseline"),
        qos(itf.SENSOR_DATA),
    )
    node.create_subscription(Image, itf.TOPIC_LATENT, arrive("latent"), qos(itf.SENSOR_DATA))
    node.create_subscription(Image, itf.TOPIC_RD, arrive("maps"), qos(itf.SENSOR_DATA))
    node.create_subscription(Image, itf.TOPIC_RD, arrive("maps_reliable"), 10)
    node.create_publisher(String, itf.TOPIC_CONFIG, qos(itf.LATCHED)).publish(
        String(data=cfg.to_json())
    )
    adc_profile = (
        qos(itf.SENSOR_DATA)
        if adc_qos == "sensor_data"
        else topic_qos(itf.TOPIC_ADC, False, role="publisher")
    )
    adc = node.create_publisher(Image, itf.TOPIC_ADC, adc_profile)
    return Probe(ctx, node, ex, adc, got)


def image_type() -> type:
    """rclpy's ``sensor_msgs/msg/Image`` class."""
    return Image


def serialized_size(msg) -> int:
    """Bytes of ``msg`` (an rclpy message) serialized as CDR."""
    return len(serialize_message(msg))
