"""task_node: learned heads on ``/radar/latent`` -> ``/radar/{wall_distance, velocity,
target_distance, target_bearing}`` (Range, TwistStamped, Range, PointStamped; radar_link).

``model`` selects the heads fitted on that encoder (rd_ra, rd, ra, chirp, chirp_fft);
``weights`` '' = the shipped heads.  The heads run in numpy
(:mod:`radar_repr_ros.models.head_runtime`): torch is not loaded in this process.  Tasks the
heads do not cover are published as NaN.  Missing or corrupt weights stop the node at start
with one error line and exit status 1.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image

from .. import interfaces as itf
from ..codec import CodecError, decode_latent
from ..rows import DEFAULT_KIND, KINDS
from ..tasks.baselines import DEFAULT_MIN_RANGE_M
from ._ros import (
    ConfigListener,
    Diagnostics,
    EstimatePublishers,
    declare,
    declare_threads,
    main_loop,
    topic_qos,
)
from .core import StampGate


class TaskNode(Node):
    """Downstream task estimates from the latent mean."""

    def __init__(self, **kwargs) -> None:
        super().__init__("task_node", **kwargs)
        from ..models import WeightsError, load_heads

        self.model = declare(
            self,
            "model",
            DEFAULT_KIND,
            "heads of which encoder: rd_ra, rd, ra, chirp or chirp_fft",
            choices=KINDS,
        )
        weights = declare(
            self, "weights", "", "heads weights file ('' = the shipped heads of the model)"
        )
        self.evaluation = declare(
            self,
            "evaluation",
            False,
            "reliable QoS with depth (no frame lost) instead of sensor-data QoS",
        )
        threads = declare_threads(
            self,
            "BLAS threads of this process (the heads run in numpy; 0 = the library's default)",
        )
        if threads > 0:  # tiny matmuls: one thread, no pool of idle spinners
            from threadpoolctl import threadpool_limits

            self._blas_limit = threadpool_limits(limits=int(threads))
        try:
            self.heads = load_heads(self.model, weights or None)
        except (WeightsError, ValueError, OSError) as exc:
            raise SystemExit(f"task_node: cannot load the {self.model!r} heads: {exc}") from None
        self.diag = Diagnostics(self, inputs=(itf.TOPIC_LATENT,))
        self.diag.extra.update(model=self.model, weights=self.heads.path)
        self.config = ConfigListener(self, self.diag, file_parameter=True)
        self.gate = StampGate()
        self.out = EstimatePublishers(self, itf.LEARNED_PREFIX, self.evaluation)
        self.create_subscription(
            Image,
            itf.node_topic(itf.TOPIC_LATENT),
            self._on_latent,
            topic_qos(itf.TOPIC_LATENT, self.evaluation, role="subscriber"),
        )

    def _on_latent(self, msg: Image) -> None:
        self.diag.count("seen")
        try:  # validate before the order check: a bad latent must not take a good latent's stamp
            mean, _std = decode_latent(msg)
            if not np.isfinite(mean).all():
                raise CodecError("latent mean contains NaN/inf")
        except CodecError as exc:
            return self.diag.fault("bad_latent", f"bad latent dropped: {exc}")
        if not self.diag.admit(self.gate, msg.header, "latent", msg.data):
            return
        cfg = self.config.config
        self.out.publish(
            msg.header, self.heads.predict(mean[None]), cfg, min_range_m=DEFAULT_MIN_RANGE_M
        )
        self.diag.count("processed")


def main(args=None) -> int:
    return main_loop(TaskNode, args)


if __name__ == "__main__":
    sys.exit(main())
