"""capture_node: a TI radar (IWR1443 & co.) through a DCA1000EVM -> ``radar/adc`` live.

A managed (lifecycle) node, thin over :mod:`radar_repr_ros.capture` (docs/capture.md, "Live
capture"):

* **configure**: read ``cfg_file`` (a TI mmWave ``.cfg``, :mod:`radar_repr_ros.config.ti_cfg`)
  into a checked :class:`RadarConfig`; set up the DCA1000 (SYSTEM_CONNECT, READ_FPGA_VERSION,
  CONFIG_FPGA_GEN for ``device``'s LVDS lanes, CONFIG_PACKET_DATA); open the data socket;
  send the ``.cfg``'s commands over the CLI UART (``cli_port``; '' = configured elsewhere), each
  answered by ``Done``, all but ``sensorStart``; publish the latched ``radar/config``.  A cfg
  the package cannot serve, a DCA1000 that does not answer and a CLI error each stop the
  transition with one error line (the cfg line is named), and the node stays unconfigured.
* **activate**: RECORD_START, the receive thread, then ``sensorStart``: complete frames go out
  on ``radar/adc`` (16SC2 in the package's layout, the replay's publisher QoS, stamped with the
  frame start from the assembler's fit, frame id ``frame_prefix`` + the config's).
* **deactivate**: ``sensorStop``, RECORD_STOP, the thread stops.  **cleanup**/**shutdown**
  close the sockets and the port; Ctrl-C and destroying the node also stop the radar and the
  recording first.

``autostart`` (default true) configures and activates at start, so that
``ros2 run radar_repr_ros capture_node --ros-args -p cfg_file:=...`` streams; a failure then
ends the process (exit 1) after its one line.
"""

from __future__ import annotations

import errno
import ipaddress
import sys
import threading
import time
from contextlib import contextmanager

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from sensor_msgs.msg import Image
from std_msgs.msg import String

from .. import interfaces as itf
from ..capture.assembler import AssembledFrame, FrameAssembler
from ..capture.dca1000 import DEFAULT_PACKET_DELAY_US
from ..capture.layout import DEVICE_LANES, DEVICES, check_device, frame_from_device_bytes
from ..capture.radar_cli import DEFAULT_BAUD, RadarCLI, RadarCLIError, baud_constant
from ..capture.udp import (
    DEFAULT_CONFIG_PORT,
    DEFAULT_DATA_PORT,
    DEFAULT_DCA_IP,
    DEFAULT_HOST_IP,
    DCA1000Client,
    DCA1000Receiver,
    DCAError,
    DCATimeout,
)
from ..codec import adc_image_fields, fill_image
from ..config.radar_config import ConfigError
from ._ros import Diagnostics, declare, main_loop, set_stamp, topic_qos, wall_timer

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
_POLL_S = 0.05  # the receive thread's wait for a datagram (and its stop latency)
#: assembler counters that are faults (a WARN on /diagnostics); the rest go out as values
_FAULTS = ("incomplete_frames", "duplicate_packets", "late_packets", "bad_packets")
_ERRORS = (ConfigError, ValueError, OSError, DCAError, DCATimeout, RadarCLIError)


class CaptureNode(LifecycleNode):
    """DCA1000EVM capture as a managed node (module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("capture_node", **kwargs)
        self.cfg_file = declare(
            self, "cfg_file", "", "the radar's TI mmWave .cfg (e.g. configs/iwr1443_table1.cfg)"
        )
        self.cli_port = declare(
            self,
            "cli_port",
            "",
            "serial device of the radar's CLI UART (e.g. /dev/ttyACM0); '' = the radar is "
            "configured and started elsewhere",
        )
        self.cli_baud = declare(
            self, "cli_baud", DEFAULT_BAUD, "CLI UART baud rate", minimum=50, maximum=4_000_000
        )
        try:
            baud_constant(self.cli_baud)
        except ValueError as exc:
            raise SystemExit(f"capture_node: parameter cli_baud: {exc}") from None
        self.host_ip = _ip(
            declare(self, "host_ip", DEFAULT_HOST_IP, "this host's IP on the DCA1000 link"),
            "host_ip",
        )
        self.dca_ip = _ip(declare(self, "dca_ip", DEFAULT_DCA_IP, "the DCA1000's IP"), "dca_ip")
        self.dca_config_port = declare(
            self,
            "dca_config_port",
            DEFAULT_CONFIG_PORT,
            "UDP config port (the DCA1000's, and this host's)",
            minimum=1,
            maximum=65535,
        )
        self.dca_data_port = declare(
            self,
            "dca_data_port",
            DEFAULT_DATA_PORT,
            "UDP port this host receives the raw data on (0 = any free port, for tests)",
            minimum=0,
            maximum=65535,
        )
        self.device = declare(
            self,
            "device",
            "xwr14xx",
            "radar family: LVDS lanes and byte layout (xwr14xx: 4 lanes; xwr16xx/xwr18xx: 2)",
            choices=DEVICES,
        )
        self.socket_buffer = declare(
            self,
            "socket_buffer",
            4 * 1024 * 1024,
            "SO_RCVBUF of the data socket, bytes (capped by net.core.rmem_max)",
            minimum=65536,
            maximum=1 << 30,
        )
        self.packet_delay_us = declare(
            self,
            "packet_delay_us",
            DEFAULT_PACKET_DELAY_US,
            "the DCA1000's delay between data packets, us (CONFIG_PACKET_DATA)",
            minimum=5.0,
            maximum=500.0,
        )
        self.reply_timeout_s = declare(
            self,
            "reply_timeout_s",
            1.0,
            "wait this long for a DCA1000 config reply or a CLI answer",
            minimum=0.0,
            maximum=60.0,
            exclusive=True,
        )
        self.frame_prefix = declare(
            self, "frame_prefix", "", "prefix of the ADC frames' frame id, e.g. 'drone1/'"
        )
        try:
            itf.check_frame_prefix(self.frame_prefix)
        except ValueError as exc:
            raise SystemExit(
                f"capture_node: parameter frame_prefix={self.frame_prefix!r} {exc}"
            ) from None
        self.autostart = declare(
            self, "autostart", True, "configure and activate at start (false: wait for lifecycle)"
        )
        self.diag = Diagnostics(self, period_s=0, hardware_id="radar")
        for key in (
            *_FAULTS,
            "dca_timeouts",
            "dca_errors",
            "cli_errors",
            "receive_errors",
            "seen",
            "published",
        ):
            self.diag.counters[key] = 0  # every key up front: the thread never grows the dict
        self.diag.extra["state"] = "unconfigured"
        self.pub_adc = self.create_publisher(
            Image, itf.node_topic(itf.TOPIC_ADC), topic_qos(itf.TOPIC_ADC, False, role="publisher")
        )
        self.pub_config = self.create_publisher(
            String,
            itf.node_topic(itf.TOPIC_CONFIG),
            topic_qos(itf.TOPIC_CONFIG, False, role="publisher"),
        )
        self.ti = self.config = self.assembler = None
        self.client: DCA1000Client | None = None
        self.receiver: DCA1000Receiver | None = None
        self.cli: RadarCLI | None = None
        self._sensor_start = "sensorStart"
        self._recording = self._streaming = False
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._snapshot: dict[str, int] = {}
        self._rate_at = (time.monotonic(), 0)
        self.last_error = ""
        self.finished = False  # main_loop: set when autostart failed, with exit_code 1
        self.exit_when_finished = True
        self.exit_code = 0
        self._diag_timer = wall_timer(self, 1.0, self.publish_diagnostics)

    # --- lifecycle --------------------------------------------------------------------------
    def on_start(self) -> None:
        """main_loop, once the node is in its executor: ``autostart`` to active."""
        if not self.autostart:
            return
        if self.trigger_configure() != SUCCESS or self.trigger_activate() != SUCCESS:
            self.finished, self.exit_code = True, 1

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            self._configure()
        except _ERRORS as exc:
            return self._fail("configure", exc)
        self._set_state("inactive")
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        try:
            assert self.client is not None and self.receiver is not None
            self.client.start_record()
            self._recording = True
            self._stop.clear()
            self._thread = threading.Thread(target=self._receive, name="dca-rx", daemon=True)
            self._thread.start()
            if self.cli is not None:
                self._send_cli(self._sensor_start)
                self._streaming = True
        except _ERRORS as exc:
            self._stop_radar()
            return self._fail("activate", exc, release=False)
        self._set_state("active")
        self.get_logger().info(
            f"capturing {self.config.cube_shape} frames ({self.assembler.frame_bytes} bytes) "
            f"at {self.config.frame_rate_hz:g} Hz from the DCA1000 at {self.dca_ip}"
        )
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_radar()
        self._set_state("inactive")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release()
        self._set_state("unconfigured")
        return SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_radar()
        self._release()
        self._set_state("finalized")
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._stop_radar()
        self._release()
        self._set_state("unconfigured")
        return SUCCESS

    def on_interrupt(self) -> None:
        """Ctrl-C (main_loop): stop the radar and the recording before anything else."""
        self._stop_radar()

    def destroy_node(self):
        self._stop_radar()
        self._release()
        return super().destroy_node()

    # --- the steps --------------------------------------------------------------------------
    def _configure(self) -> None:
        from ..config.ti_cfg import read_ti_cfg

        if not self.cfg_file:
            raise ValueError("parameter cfg_file is empty: give the radar's TI .cfg")
        try:
            ti = read_ti_cfg(self.cfg_file, self.device)
        except OSError as exc:
            raise ValueError(f"cannot read cfg_file {self.cfg_file}: {exc.strerror}") from None
        check_device(self.device, ti.config)
        if ti.stream.lvds_enabled is False:
            raise ValueError(
                f"{self.cfg_file} enables no LVDS stream: the DCA1000 would receive nothing"
            )
        if ti.stream.lvds_header:
            raise ValueError(
                f"{self.cfg_file} turns the LVDS (HSI) header on: the DCA1000 would record it "
                "among the samples; turn it off"
            )
        self.ti, self.config = ti, ti.config
        self.assembler = FrameAssembler(ti.config)
        self._snapshot, self._rate_at = {}, (time.monotonic(), 0)
        with _binding(self.host_ip, self.dca_config_port):
            self.client = DCA1000Client(
                self.host_ip, self.dca_ip, self.dca_config_port, timeout_s=self.reply_timeout_s
            )
        major, minor, playback = self.client.setup(DEVICE_LANES[self.device], self.packet_delay_us)
        self.diag.extra["fpga_version"] = f"{major}.{minor}" + (" playback" if playback else "")
        if playback:
            raise DCAError(f"the DCA1000's FPGA {major}.{minor} is in playback mode, not record")
        with _binding(self.host_ip, self.dca_data_port):
            self.receiver = DCA1000Receiver(
                self.assembler, self.host_ip, self.dca_data_port, socket_buffer=self.socket_buffer
            )
        self.diag.extra["socket_buffer"] = str(self.receiver.socket_buffer)
        if self.receiver.socket_buffer < self.socket_buffer:  # Linux reports twice the grant
            self.get_logger().warning(
                f"the data socket got {self.receiver.socket_buffer // 2} of the "
                f"{self.socket_buffer} bytes asked: raise net.core.rmem_max"
            )
        if self.cli_port:
            self.cli = RadarCLI(self.cli_port, self.cli_baud, timeout_s=self.reply_timeout_s)
            for cmd in ti.commands:
                if cmd.name == "sensorStart":
                    self._sensor_start = cmd.text
                    continue
                self._send_cli(cmd.text, f"{self.cfg_file} line {cmd.line}")
        self.pub_config.publish(String(data=ti.config.to_json()))

    def _send_cli(self, line: str, where: str = "") -> None:
        assert self.cli is not None
        try:
            self.cli.send(line)
        except RadarCLIError as exc:
            self.diag.counters.add("cli_errors")
            raise RadarCLIError(f"{where + ': ' if where else ''}{exc}") from None

    def _receive(self) -> None:
        """The receive thread: datagrams -> complete frames -> ``radar/adc``."""
        receiver = self.receiver
        assert receiver is not None
        while not self._stop.is_set():
            try:
                frames = receiver.poll(_POLL_S)
            except OSError as exc:  # the socket closed under us (cleanup)
                if not self._stop.is_set():
                    self.diag.fault("receive_errors", f"data socket: {exc}", error=True)
                return
            for frame in frames:
                try:
                    self._publish(frame)
                except Exception:  # noqa: BLE001 - the context went away (Ctrl-C)
                    return
            self._count_stream()

    def _publish(self, frame: AssembledFrame) -> None:
        self.diag.count("seen")
        iq = frame_from_device_bytes(frame.data, self.config, self.device)
        msg = fill_image(Image(), adc_image_fields(iq))
        msg.header.frame_id = itf.frame(self.config.frame_id, self.frame_prefix)
        set_stamp(msg.header, round(frame.stamp_s * 1e9))
        self.pub_adc.publish(msg)
        self.diag.count("published")

    def _count_stream(self) -> None:
        """The assembler's new faults into the node's counters (one throttled warning)."""
        counters = self.assembler.counters.as_dict()
        for key in _FAULTS:
            n = counters[key] - self._snapshot.get(key, 0)
            if n > 0:
                lost = counters["lost_bytes"] - self._snapshot.get("lost_bytes", 0)
                self.diag.fault(
                    key,
                    f"DCA1000 stream: {n} {key.replace('_', ' ')}"
                    + (f" ({lost} bytes lost)" if key == "incomplete_frames" else "")
                    + ": dropped",
                    n,
                )
        self._snapshot = counters

    def _stop_radar(self) -> None:
        """sensorStop, RECORD_STOP, the thread (each only if started; errors logged)."""
        if self._streaming and self.cli is not None:
            self._streaming = False
            try:
                self._send_cli("sensorStop")
            except RadarCLIError as exc:
                self.get_logger().error(f"stopping the radar: {exc}")
        if self._recording and self.client is not None:
            self._recording = False
            try:
                self.client.stop_record()
            except (DCAError, DCATimeout, OSError) as exc:
                self._dca_fault(exc)
                self.get_logger().error(f"stopping the DCA1000 recording: {exc}")
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=2.0)
            self._thread = None
            if self.assembler is not None:
                self._count_stream()

    def _release(self) -> None:
        for name in ("cli", "receiver", "client"):
            part = getattr(self, name)
            if part is not None:
                part.close()
                setattr(self, name, None)

    def _dca_fault(self, exc: BaseException) -> None:
        key = "dca_timeouts" if isinstance(exc, DCATimeout) else "dca_errors"
        if isinstance(exc, (DCATimeout, DCAError)):
            self.diag.counters.add(key)
        self.diag.extra["dca_status"] = str(exc)

    def _fail(
        self, step: str, exc: BaseException, release: bool = True
    ) -> TransitionCallbackReturn:
        """One error line, the counters out, resources closed; the transition fails."""
        self._dca_fault(exc)
        if release:
            self._release()
        self.last_error = f"{step} failed: {exc}"
        self.get_logger().error(self.last_error)
        self.publish_diagnostics()
        return FAILURE

    def _set_state(self, state: str) -> None:
        self.diag.extra["state"] = state
        if state == "active":
            self.diag.extra["dca_status"] = "recording"
        elif self.client is not None:
            self.diag.extra["dca_status"] = "connected"

    def publish_diagnostics(self) -> None:
        """The counters, the packet rate, the stamp fit and the DCA status on /diagnostics."""
        asm = self.assembler
        if asm is not None:
            d = asm.diagnostics()
            now, packets = time.monotonic(), d["packets"]
            t0, p0 = self._rate_at
            if now > t0:
                self.diag.extra["packet_rate_hz"] = f"{(packets - p0) / (now - t0):.1f}"
            self._rate_at = (now, packets)
            for key in (
                "packets",
                "lost_bytes",
                "partial_first_frames",
                "frames",
                "stamp_floor_hits",
            ):
                self.diag.extra[key] = str(d[key])
            self.diag.extra["fit_residual_ms"] = f"{d['fit_residual_s'] * 1e3:.3f}"
            self.diag.extra["fit_period_ms"] = f"{d['fit_period_s'] * 1e3:.4f}"
        self.diag.publish()


@contextmanager
def _binding(ip: str, port: int):
    """A socket bind's OSError as one line naming the address and the likely cause."""
    try:
        yield
    except OSError as exc:
        hint = {
            errno.EADDRNOTAVAIL: f": {ip} is not an address of this host (host_ip; set the "
            "static IP of the DCA1000 link)",
            errno.EADDRINUSE: ": another capture holds the port",
        }.get(exc.errno or 0, "")
        raise ValueError(f"cannot bind {ip}:{port}: {exc.strerror}{hint}") from None


def _ip(value: str, name: str) -> str:
    try:
        return str(ipaddress.IPv4Address(value))
    except ValueError:
        raise SystemExit(
            f"capture_node: parameter {name}={value!r} is not an IPv4 address"
        ) from None


def main(args=None) -> int:
    return main_loop(CaptureNode, args)


if __name__ == "__main__":
    sys.exit(main())
