"""baseline_node: the paper's classical estimators on ``/radar/range_doppler`` +
``/radar/range_azimuth`` (joined by header stamp) -> ``/radar/baseline/{wall_distance, velocity,
target_distance, target_bearing}``.

The core call is :class:`radar_repr_ros.tasks.estimators.ClassicalEstimator` (row "radar" of
Table II), the same object ``radar-repr evaluate`` uses.  Maps with the wrong encoding or shape,
or with NaN/inf, are dropped with a warning and a ``/diagnostics`` counter.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image

from .. import interfaces as itf
from ..codec import CodecError, map_from_msg
from ._ros import (
    ConfigListener,
    Diagnostics,
    EstimatePublishers,
    declare,
    main_loop,
    stamp_ns,
    topic_qos,
)
from .core import StampGate, StampJoiner, joiner_blocker


class BaselineNode(Node):
    """Classical radar processing: highest gated peaks of the RA and RD maps."""

    def __init__(self, **kwargs) -> None:
        super().__init__("baseline_node", **kwargs)
        from ..tasks.estimators import ClassicalEstimator

        self.evaluation = declare(
            self,
            "evaluation",
            False,
            "reliable QoS with depth (no frame lost) instead of sensor-data QoS",
        )
        min_range = declare(
            self,
            "min_range_m",
            0.3,
            "range gate: ignore bins nearer than this (m; leakage, propellers)",
            minimum=0.0,
        )
        target_max = declare(
            self,
            "target_max_range_m",
            5.0,
            "target window: search the reflector up to this range (m)",
            minimum=0.0,
            exclusive=True,
        )
        if target_max <= min_range:
            raise SystemExit(
                f"baseline_node: target_max_range_m={target_max} must exceed the range gate "
                f"min_range_m={min_range}"
            )
        subbin = declare(
            self,
            "subbin",
            False,
            "refine peaks by a 3-point parabola (the paper uses bin centres)",
        )
        self.estimator = ClassicalEstimator(min_range, target_max, subbin)
        self.diag = Diagnostics(self, inputs=(itf.TOPIC_RD, itf.TOPIC_RA))
        self.config = ConfigListener(self, self.diag, file_parameter=True)
        self.joiner = StampJoiner(("rd", "ra"))
        topics = {"rd": itf.TOPIC_RD, "ra": itf.TOPIC_RA}
        names = {k: itf.resolve_topic(t, self.get_namespace()) for k, t in topics.items()}
        self.diag.add_blocker(
            lambda: joiner_blocker(self.joiner, names, self.diag.counters["processed"])
        )
        self.gates = {
            "rd": StampGate(),
            "ra": StampGate(),
        }  # a repeated stamp must not replace a map
        self.out = EstimatePublishers(self, itf.BASELINE_PREFIX, self.evaluation)
        for name, topic in (("rd", itf.TOPIC_RD), ("ra", itf.TOPIC_RA)):
            self.create_subscription(
                Image,
                itf.node_topic(topic),
                lambda msg, n=name: self._on_map(n, msg),
                topic_qos(topic, self.evaluation, role="subscriber"),
            )

    def _on_map(self, name: str, msg: Image) -> None:
        if self.config.hold(lambda m: self._on_map(name, m), msg):  # before its config
            return
        cfg = self.config.config
        if name == "rd":
            self.diag.count("seen")
        cols = cfg.num_chirps if name == "rd" else cfg.num_angle_bins
        try:
            arr = map_from_msg(msg, (cfg.num_samples, cols))
        except CodecError as exc:
            return self.diag.fault("bad_map", f"bad {name.upper()} map dropped: {exc}")
        if not np.isfinite(arr).all():
            return self.diag.fault("nan_map", f"{name.upper()} map with NaN/inf dropped")
        if not self.diag.admit(self.gates[name], msg.header, f"{name.upper()} map", msg.data):
            return
        evicted = self.joiner.evicted
        pair = self.joiner.add(name, stamp_ns(msg.header), (msg.header, arr))
        if self.joiner.evicted > evicted:
            self.diag.fault("unpaired", "RD/RA map without its partner evicted")
        if pair is not None:
            self._estimate(pair["rd"][0], pair["rd"][1], pair["ra"][1])

    def _estimate(self, header, rd, ra) -> None:
        from ..tasks.estimators import FrameBatch

        cfg = self.config.config
        batch = FrameBatch(cfg, np.array([stamp_ns(header)], np.int64), rd=rd[None], ra=ra[None])
        self.out.publish(
            header, self.estimator.estimate(batch), cfg, min_range_m=self.estimator.min_range_m
        )
        self.diag.count("processed")


def main(args=None) -> int:
    return main_loop(BaselineNode, args)


if __name__ == "__main__":
    sys.exit(main())
