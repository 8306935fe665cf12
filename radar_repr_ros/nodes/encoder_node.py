"""encoder_node: a frozen VAE encoder -> ``/radar/latent`` (Image 32FC1, 2 x 32: row 0 mean, row 1
std).

``model`` rd | ra | rd_ra (input ``radar/range_doppler`` | ``radar/range_azimuth`` | both,
joined by stamp, from the dsp_node; or with ``input: adc`` the node computes the maps itself
from ``radar/adc``, e.g. on the drone) or chirp | chirp_fft (always ``radar/adc``).
``weights`` '' = the shipped weights.  Missing, corrupt or mismatched weights, a device that
this torch cannot use and a bad parameter stop the node at start with one FATAL line and exit
status 1.
Decode the latent with :func:`radar_repr_ros.codec.decode_latent`.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import Image

from .. import interfaces as itf
from ..codec import (
    CodecError,
    adc_from_msg,
    fill_image,
    int16_iq_to_complex,
    latent_image_fields,
    map_from_msg,
)
from ..dsp.fused.fft import FFT_BACKENDS
from ..rows import DEFAULT_KIND, KINDS, MAP_INPUTS
from ._ros import (
    ConfigListener,
    Diagnostics,
    declare,
    declare_threads,
    limit_threads,
    load_dsp_kernels,
    main_loop,
    stamp_ns,
    topic_qos,
)
from .core import StampGate, StampJoiner, joiner_blocker


class EncoderNode(Node):
    """One latent per radar frame; the message carries the frame's header unchanged."""

    def __init__(self, **kwargs) -> None:
        super().__init__("encoder_node", **kwargs)
        from ..models import WeightsError
        from ..models.runtime_choice import REFUSED, RUNTIMES, load_runtime_encoder

        self.model = declare(
            self,
            "model",
            DEFAULT_KIND,
            "encoder: rd (RDVAE), ra (RAVAE), chirp (CVAE), chirp_fft (CVAE+FFT) or rd_ra "
            "(RD+RAVAE: both maps)",
            choices=KINDS,
        )
        weights = declare(
            self,
            "weights",
            "",
            "encoder weights: '' = the shipped ones, a .safetensors file (torch) or a .onnx "
            "file of radar-repr export-onnx (ONNX Runtime)",
        )
        runtime = declare(
            self,
            "runtime",
            "auto",
            "auto: ONNX Runtime for the shipped export or a .onnx file (no torch in this "
            "process: ~190 MB less memory, latents within ~1e-5 of torch), else torch; "
            "torch: training's own network, bit-identical to radar-repr evaluate; onnx",
            choices=RUNTIMES,
        )
        device = declare(
            self,
            "device",
            "cpu",
            "torch device: cpu, cuda or auto",
            choices=("cpu", "cuda", "auto"),
        )
        self.input = declare(
            self,
            "input",
            "auto",
            "auto: maps from dsp_node (rd, ra, rd_ra) or ADC (chirp models); adc: always ADC",
            choices=("auto", "adc"),
        )
        self.evaluation = declare(
            self,
            "evaluation",
            False,
            "reliable QoS with depth (no frame lost) instead of sensor-data QoS",
        )
        self.backend = declare(
            self,
            "backend",
            "auto",
            "DSP backend when the node computes maps from ADC itself",
            choices=FFT_BACKENDS,
        )
        self.adc_qos = declare(
            self,
            "adc_qos",
            "reliable",
            "QoS of the /radar/adc subscription in live mode (when this node reads the ADC): "
            "reliable or sensor_data (for a best-effort driver)",
            choices=itf.ADC_QOS_CHOICES,
        )
        threads = declare_threads(
            self,
            "threads of the network's runtime (torch or ONNX Runtime; 0 = its default)",
        )
        try:
            self.encoder, runtime, why = load_runtime_encoder(
                runtime, self.model, weights, device=device, threads=threads
            )
        except (WeightsError, ValueError, OSError) as exc:
            raise SystemExit(
                f"encoder_node: cannot load the {self.model!r} encoder: {exc}"
            ) from None
        limit_threads(threads, import_torch=False)  # torch's threads, when torch runs it
        self.runtime = runtime
        if runtime == "onnx" and self.backend == "auto":
            self.backend = "numpy"  # the ADC path's FFT without torch too: none in this process
        self.maps = MAP_INPUTS[self.model]  # the maps the encoder reads (none: the chirps)
        self.from_adc = not self.maps or self.input == "adc"
        topics = (
            (itf.TOPIC_ADC,)
            if self.from_adc
            else tuple({"rd": itf.TOPIC_RD, "ra": itf.TOPIC_RA}[m] for m in self.maps)
        )
        # reading the ADC, this node faces the sensor; reading maps, it is downstream of dsp_node
        self.diag = Diagnostics(self, inputs=topics, hardware_id="radar" if self.from_adc else "")
        self.diag.extra.update(model=self.model, weights=self.encoder.path, runtime=runtime)
        self.dsp = None
        self.gate = StampGate()
        # maps: one gate per map (a repeated stamp must not replace a map), joined by stamp
        self.gates = {m: StampGate() for m in self.maps}
        self.joiner = StampJoiner(self.maps)
        names = dict(zip(self.maps, self.diag.health.inputs, strict=False))  # resolved; maps only
        self.diag.add_blocker(
            lambda: joiner_blocker(self.joiner, names, self.diag.counters["processed"])
        )
        self._mismatch = ""  # why the last frame did not fit the weights ("" = it did)
        self.diag.add_blocker(
            lambda: self._mismatch and f"weights do not fit /radar/config: {self._mismatch}"
        )
        self.config = ConfigListener(
            self,
            self.diag,
            self._on_config,
            backlog=itf.EVAL_ADC_DEPTH if self.from_adc else itf.EVAL_DEPTH,
            file_parameter=True,
        )
        self.pub = self.create_publisher(
            Image,
            itf.node_topic(itf.TOPIC_LATENT),
            topic_qos(itf.TOPIC_LATENT, self.evaluation, role="publisher"),
        )
        if self.from_adc:
            self.create_subscription(
                Image,
                itf.node_topic(itf.TOPIC_ADC),
                self._on_adc,
                topic_qos(itf.TOPIC_ADC, self.evaluation, role="subscriber", adc_qos=self.adc_qos),
            )
        else:
            for name, topic in zip(self.maps, topics, strict=True):
                self.create_subscription(
                    Image,
                    itf.node_topic(topic),
                    lambda msg, n=name: self._on_map(n, msg),
                    topic_qos(topic, self.evaluation, role="subscriber"),
                )
        # one line; a warning when a refused cache file put torch in ONNX Runtime's place
        log = self.get_logger().warning if why.startswith(REFUSED) else self.get_logger().info
        log(
            f"{self.encoder.name} encoder from {self.encoder.path} on {runtime} ({why}), input "
            + " + ".join(itf.resolve_topic(t, self.get_namespace()) for t in topics)
        )
        if self.from_adc and self.maps:
            load_dsp_kernels(self.backend)  # before spinning

    def _on_config(self, config) -> None:
        if self.from_adc and self.maps:
            from ..dsp import RadarDSP

            self.dsp = RadarDSP(config, backend=self.backend)
            self.dsp.warm_up()  # FFT plans before the first frame (the kernels are loaded)

    def _on_map(self, name: str, msg: Image) -> None:
        """One map of a frame: checked, gated, joined with the frame's other map (rd_ra)."""
        if self.config.hold(lambda m: self._on_map(name, m), msg):  # before its config
            return
        if name == self.maps[0]:
            self.diag.count("seen")
        cfg = self.config.config
        cols = cfg.num_chirps if name == "rd" else cfg.num_angle_bins
        try:
            arr = map_from_msg(msg, (cfg.num_samples, cols))
            if not np.isfinite(arr).all():
                raise CodecError(f"{name.upper()} map contains NaN/inf")
        except CodecError as exc:
            return self.diag.fault("bad_input", f"bad input dropped: {exc}")
        if not self.diag.admit(self.gates[name], msg.header, f"{name.upper()} map", msg.data):
            return
        evicted = self.joiner.evicted
        joined = self.joiner.add(name, stamp_ns(msg.header), (msg.header, arr))
        if self.joiner.evicted > evicted:
            self.diag.fault("unpaired", "RD/RA map without its partner evicted")
        if joined is not None:
            header = joined[self.maps[0]][0]
            self._encode(header, {m: joined[m][1][None] for m in self.maps})

    def _on_adc(self, msg: Image) -> None:
        if self.config.hold(self._on_adc, msg):  # before its config: back here once it is in
            return
        self.diag.count("seen")
        cfg = self.config.config
        try:  # decode before the order check: a frame that fails must not take a stamp
            cube = int16_iq_to_complex(adc_from_msg(msg, cfg))
        except CodecError as exc:
            return self.diag.fault("bad_input", f"bad input dropped: {exc}")
        if not self.diag.admit(self.gate, msg.header, "frame", msg.data):
            return
        if self.dsp is None:
            return self._encode(msg.header, {"cubes": cube[None]})
        rd, ra = self.dsp.maps(cube)
        self._encode(msg.header, {"rd": rd[None], "ra": ra[None]})

    def _encode(self, header, fields: dict) -> None:
        from ..models import WeightsError
        from ..tasks.estimators import FrameBatch

        cfg = self.config.config
        try:
            batch = FrameBatch(cfg, np.array([stamp_ns(header)], np.int64), **fields)
            mean, std = self.encoder.encode(batch)
        except WeightsError as exc:
            self._mismatch = str(exc)
            return self.diag.fault("config_mismatch", f"frame dropped: {exc}")
        self._mismatch = ""
        self.pub.publish(fill_image(Image(header=header), latent_image_fields(mean[0], std[0])))
        self.diag.count("processed")


def main(args=None) -> int:
    return main_loop(EncoderNode, args)


if __name__ == "__main__":
    sys.exit(main())
