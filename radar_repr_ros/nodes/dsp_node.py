"""dsp_node: ``/radar/adc`` -> ``/radar/range_doppler`` + ``/radar/range_azimuth`` (Image 32FC1),
optionally ``/radar/detections`` (PointCloud2 from CFAR), with one :class:`RadarDSP` per config.

Every output carries the ADC frame's header (stamp and frame_id) unchanged.  Bad frames (wrong
encoding, size, dimensions, empty data), duplicated or out-of-order stamps and frames before the
config are dropped with a throttled warning and a ``/diagnostics`` counter.
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from sensor_msgs.msg import Image, PointCloud2, PointField

from .. import interfaces as itf
from ..codec import (
    CodecError,
    adc_from_msg,
    fill_image,
    int16_iq_to_complex,
    map_image_fields,
    pointcloud_fields,
    to_byte_array,
)
from ..dsp.fused.fft import FFT_BACKENDS
from ._ros import (
    ConfigListener,
    Diagnostics,
    declare,
    declare_threads,
    limit_threads,
    load_dsp_kernels,
    main_loop,
    topic_qos,
)
from .core import StampGate

#: the CFAR detectors of ``cfar_method`` (:meth:`RadarDSP.detect`)
CFAR_METHODS = ("ca", "os")


class DspNode(Node):
    """RD and Capon RA maps (and CFAR detections) of every ADC frame."""

    def __init__(self, **kwargs) -> None:
        super().__init__("dsp_node", **kwargs)
        self.backend = declare(
            self,
            "backend",
            "numpy",
            "FFT of the fused DSP engine: numpy (scipy.fft; keeps torch, ~190 MB, out of this "
            "process), torch (MKL, ~0.7 ms faster per frame) or auto (torch when importable)",
            choices=FFT_BACKENDS,
        )
        self.evaluation = declare(
            self,
            "evaluation",
            False,
            "reliable QoS with depth (no frame lost) instead of sensor-data QoS",
        )
        self.adc_qos = declare(
            self,
            "adc_qos",
            "reliable",
            "QoS of the /radar/adc subscription in live mode: reliable (default; the 1 MiB frames "
            "lose fragments under best effort) or sensor_data (for a best-effort driver)",
            choices=itf.ADC_QOS_CHOICES,
        )
        self.pub_det = None
        self.publish_detections = declare(
            self,
            "detections",
            False,
            "also publish CFAR detections on /radar/detections (set false at run time: the "
            "publisher is destroyed, as if the node had started without it)",
            on_set=self._set_detections,
        )
        self.cfar_method = declare(
            self,
            "cfar_method",
            "ca",
            "CFAR detector: ca (cell averaging) or os (ordered statistic)",
            choices=CFAR_METHODS,
            on_set=lambda value: setattr(self, "cfar_method", value),
        )
        self.pfa = declare(
            self,
            "pfa",
            1e-4,
            "CFAR false-alarm probability per cell",
            minimum=0.0,
            maximum=1.0,
            exclusive=True,
            on_set=lambda value: setattr(self, "pfa", value),
        )
        self.threads = declare_threads(
            self,
            "torch threads of this process, when backend torch loads it (0 = torch's default)",
        )
        calibration_file = declare(
            self,
            "calibration_file",
            "",
            "array calibration of this board (a `radar-repr calibrate` JSON file): every frame's "
            "virtual channels are corrected before the maps; '' = the raw channels",
        )
        self.calibration = _load_calibration(calibration_file)
        self.diag = Diagnostics(self, inputs=(itf.TOPIC_ADC,), hardware_id="radar")
        self.dsp = None
        self.gate = StampGate()
        self.config = ConfigListener(
            self, self.diag, self._on_config, backlog=itf.EVAL_ADC_DEPTH, file_parameter=True
        )  # 1 MiB frames: at most the evaluation history
        self.pub_rd = self.create_publisher(
            Image,
            itf.node_topic(itf.TOPIC_RD),
            topic_qos(itf.TOPIC_RD, self.evaluation, role="publisher"),
        )
        self.pub_ra = self.create_publisher(
            Image,
            itf.node_topic(itf.TOPIC_RA),
            topic_qos(itf.TOPIC_RA, self.evaluation, role="publisher"),
        )
        if self.publish_detections:
            self._create_detections_publisher()
        self.create_subscription(
            Image,
            itf.node_topic(itf.TOPIC_ADC),
            self._on_adc,
            topic_qos(itf.TOPIC_ADC, self.evaluation, role="subscriber", adc_qos=self.adc_qos),
        )
        self._warm_up_before_spinning()

    def _create_detections_publisher(self) -> None:
        self.pub_det = self.create_publisher(
            PointCloud2,
            itf.node_topic(itf.TOPIC_DETECTIONS),
            topic_qos(itf.TOPIC_DETECTIONS, self.evaluation, role="publisher"),
        )

    def _set_detections(self, on: bool) -> None:
        """``detections`` set at run time: the /radar/detections publisher is created (the CFAR
        kernels load now, from numba's cache after the first start) or destroyed, so that the
        graph looks as it would after a restart with the new value."""
        self.publish_detections = on
        if on and self.pub_det is None:
            if self.dsp is not None:
                self.dsp.warm_up(detect=True)
            else:
                load_dsp_kernels(self.backend, detect=True)
            self._create_detections_publisher()
        elif not on and self.pub_det is not None:
            self.destroy_publisher(self.pub_det)
            self.pub_det = None

    def _warm_up_before_spinning(self) -> None:
        ready_s = load_dsp_kernels(self.backend, detect=self.pub_det is not None)
        limit_threads(self.threads, import_torch=False)  # torch is here if the FFT uses it
        self.get_logger().info(f"DSP kernels ready in {ready_s:.1f} s (before spinning)")

    def _on_config(self, config) -> None:
        from ..dsp import RadarDSP

        if self.calibration is not None and (
            (config.num_tx, config.num_rx) != (self.calibration.num_tx, self.calibration.num_rx)
        ):
            # a config the calibration does not fit: maps of raw channels, said loudly
            self.diag.fault(
                "calibration_mismatch",
                f"calibration_file is for {self.calibration.num_tx} TX x "
                f"{self.calibration.num_rx} RX, the radar config has {config.num_tx} x "
                f"{config.num_rx}: maps of the uncalibrated channels",
            )
            calibration = None
        else:
            calibration = self.calibration
        self.dsp = RadarDSP(config, backend=self.backend, calibration=calibration)
        ready_s = self.dsp.warm_up(detect=self.pub_det is not None)  # FFT plans before frame 1
        self.diag.extra.update(
            calibrated=str(calibration is not None).lower(),
            backend=self.dsp.backend,
            engine=self.dsp.engine,
            config_ready_ms=f"{ready_s * 1e3:.0f}",
        )
        # a gap of k frame periods between two admitted frames: k - 1 frames never arrived
        self.gate = StampGate(frame_period_ns=round(config.frame_period_s * 1e9))
        self.get_logger().info(
            f"radar config received; DSP backend {self.dsp.backend}, engine "
            f"{self.dsp.engine} (ready in {ready_s * 1e3:.0f} ms)"
        )

    def _on_adc(self, msg: Image) -> None:
        if self.config.hold(self._on_adc, msg):  # before its config: back here once it is in
            return
        self.diag.count("seen")
        try:  # validate before the order check: a bad frame must not take a good frame's stamp
            iq = adc_from_msg(msg, self.dsp.config)
        except CodecError as exc:
            return self.diag.fault("bad_adc", f"bad ADC frame dropped: {exc}")
        if not self.diag.admit(self.gate, msg.header, "ADC frame", msg.data):
            return
        cube = int16_iq_to_complex(iq)
        rd, ra = self.dsp.maps(cube)
        for pub, arr in ((self.pub_rd, rd), (self.pub_ra, ra)):
            pub.publish(fill_image(Image(header=msg.header), map_image_fields(arr)))
        if self.pub_det is not None:
            self._detections(msg, cube, rd, ra)
        self.diag.count("processed")

    def _detections(self, msg: Image, cube, rd, ra) -> None:
        from ..dsp.cfar import detections_to_pointcloud_fields

        f = pointcloud_fields(
            detections_to_pointcloud_fields(
                self.dsp.detect(cube, method=self.cfar_method, pfa=self.pfa, rd_map=rd, ra_map=ra)
            )
        )
        out = PointCloud2(
            header=msg.header,
            height=f["height"],
            width=f["width"],
            is_bigendian=False,
            point_step=f["point_step"],
            row_step=f["row_step"],
            is_dense=True,
        )
        out.fields = [
            PointField(name=n, offset=o, datatype=d, count=c) for n, o, d, c in f["fields"]
        ]
        out.data = to_byte_array(f["data"])
        self.pub_det.publish(out)


def _load_calibration(path: str):
    """The :class:`ArrayCalibration` of ``path`` ('' = None); an unusable file stops the node
    with one line (``SystemExit``, main_loop's convention)."""
    if not path:
        return None
    from ..dsp.calibration import ArrayCalibration, CalibrationError

    try:
        return ArrayCalibration.load(path)
    except CalibrationError as exc:
        raise SystemExit(f"calibration_file: {exc}") from None


def main(args=None) -> int:
    return main_loop(DspNode, args)


if __name__ == "__main__":
    sys.exit(main())
