"""The rclpy side of ``radar-repr bench capture --node`` (bench/capture_bench.py).

:func:`capture_node_rig` starts a real ``capture_node`` in this process (its own Context in
``ROS_DOMAIN_ID``, the fake DCA1000's config responder and the fake radar CLI on a pty, a
``.cfg`` of the config given) and takes it to active; the bench streams to its data socket and
keeps the timing and the figures.  Only this package imports rclpy.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from radar_repr_ros.capture.assembler import FrameAssembler
from radar_repr_ros.capture.fake import FakeDCAConfig, FakeRadarCLI, capture_node_parameters
from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.config.ti_cfg import ti_cfg_from_radar_config
from radar_repr_ros.nodes.capture_node import CaptureNode

__all__ = ["CaptureRig", "capture_node_rig"]


@dataclass
class CaptureRig:
    """An active capture_node: where to stream, its assembler (the counters), one spin of its
    executor, and frame index -> the time (``time.monotonic``) its ``radar/adc`` publish
    returned."""

    data_address: tuple[str, int]
    assembler: FrameAssembler
    spin_once: Callable[[], None]
    published: dict[int, float]


@contextmanager
def capture_node_rig(config: RadarConfig) -> Iterator[CaptureRig]:
    """A capture_node configured with ``config`` (as a TI ``.cfg``) and active; no subscriber."""
    published: dict[int, float] = {}
    with (
        tempfile.TemporaryDirectory(prefix="radar_bench_capture_") as tmp,
        FakeDCAConfig() as dca,
        FakeRadarCLI() as radar,
    ):
        cfg_file = os.path.join(tmp, "bench.cfg")
        with open(cfg_file, "w", encoding="utf-8") as fh:
            fh.write(ti_cfg_from_radar_config(config))
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
        node = None
        try:
            values = {**capture_node_parameters(cfg_file, dca, radar), "autostart": False}
            node = CaptureNode(
                context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
            )
            publish = node._publish

            def timed_publish(frame) -> None:
                publish(frame)
                published[frame.index] = time.monotonic()

            node._publish = timed_publish  # type: ignore[method-assign]
            executor = SingleThreadedExecutor(context=ctx)
            executor.add_node(node)
            node.trigger_configure()
            node.trigger_activate()
            if node.receiver is None or node.assembler is None or not node._streaming:
                raise RuntimeError(
                    f"capture_node did not activate (radar CLI saw {radar.commands[-3:]})"
                )
            yield CaptureRig(
                node.receiver.address,
                node.assembler,
                lambda: executor.spin_once(timeout_sec=0.05),
                published,
            )
        finally:
            if node is not None:
                node.trigger_deactivate()
                node.destroy_node()
            rclpy.try_shutdown(context=ctx)
