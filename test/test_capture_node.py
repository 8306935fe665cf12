"""capture_node (issue 30 items 1 and 5): the lifecycle node over the fake DCA1000 (config
responder on 127.0.0.2, datagrams streamed to the node's data socket) and a fake radar CLI on a
pty, in-process (own Context + SingleThreadedExecutor), plus one process run for Ctrl-C.

:data:`CFG`'s frame is 8192 bytes (5.63 packets of 1456 bytes: most packets straddle two
frames, and a frame starts on a packet boundary every 91 frames, as a 1 MiB frame does).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from types import SimpleNamespace

import numpy as np
import pytest
from helpers.graph import domain_ids, isolate_ros_domain, ros_context, spin_until
from helpers.process import sigint_default

from radar_repr_ros.capture.dca1000 import MAX_PAYLOAD_BYTES, Command, config_fpga_payload
from radar_repr_ros.capture.fake import (
    FakeDCAConfig,
    FakeRadarCLI,
    capture_node_parameters,
    packetize,
    send_datagrams,
)
from radar_repr_ros.capture.layout import device_bytes_from_frame, frame_bytes
from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.config.ti_cfg import parse_ti_cfg, ti_cfg_from_radar_config

pytestmark = pytest.mark.ros
_DOMAINS = domain_ids(isolate_ros_domain() + 83)
rclpy = pytest.importorskip("rclpy")
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from radar_repr_ros import interfaces as itf  # noqa: E402
from radar_repr_ros.codec import adc_from_msg  # noqa: E402

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE
PERIOD_S = 0.02  # 50 Hz: the test streams at the cfg's own frame rate
CFG_TEXT = ti_cfg_from_radar_config(
    RadarConfig(num_chirps=8, num_samples=32, frame_rate_hz=1 / PERIOD_S)
)
CFG = parse_ti_cfg(CFG_TEXT).config  # what the node reads back (with extra["ti_cfg"])
F = frame_bytes(CFG)
CLI_LINES = [c.text for c in parse_ti_cfg(CFG_TEXT).commands]
TIMEOUT = 8.0


def dense_frames(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [
        rng.integers(-32768, 32768, size=CFG.cube_shape + (2,), dtype=np.int16) for _ in range(n)
    ]


class _Log:
    """Stands in for the node's logger: what it logged, by severity."""

    def __init__(self) -> None:
        self.lines: dict[str, list[str]] = {"error": [], "warning": [], "info": [], "fatal": []}

    def __getattr__(self, level: str):
        return self.lines[level].append


@contextmanager
def rig(tmp_path, *, dca: dict | None = None, cli: dict | None = None, **params):
    """The fakes, the node (autostart off) and a probe node with /radar/adc, /radar/config and
    /diagnostics subscriptions, spun by one executor."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import qos
    from radar_repr_ros.nodes.capture_node import CaptureNode

    cfg_file = tmp_path / "tiny.cfg"
    cfg_file.write_text(CFG_TEXT)
    with (
        ros_context(next(_DOMAINS)) as ctx,
        FakeDCAConfig(**(dca or {})) as fake_dca,
        FakeRadarCLI(**(cli or {})) as radar,
    ):
        values = {
            **capture_node_parameters(cfg_file, fake_dca, radar),
            "reply_timeout_s": 0.3,
            "autostart": False,
            **params,
        }
        node = CaptureNode(
            context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()]
        )
        log = _Log()
        node.get_logger = lambda: log
        probe = rclpy.create_node("probe", context=ctx)
        got = SimpleNamespace(adc=[], config=[], diag=[])
        probe.create_subscription(
            Image, itf.TOPIC_ADC, got.adc.append, qos(itf.QosSpec("reliable", "volatile", 500))
        )
        probe.create_subscription(
            String, itf.TOPIC_CONFIG, got.config.append, qos(itf.LATCHED_READER)
        )
        probe.create_subscription(
            DiagnosticArray, itf.TOPIC_DIAGNOSTICS, got.diag.append, qos(itf.DIAGNOSTICS)
        )
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(node)
        executor.add_node(probe)
        try:
            yield SimpleNamespace(
                node=node, dca=fake_dca, radar=radar, got=got, log=log, executor=executor
            )
        finally:
            executor.shutdown(timeout_sec=1.0)
            node.destroy_node()
            probe.destroy_node()


def last_values(r) -> dict[str, str]:
    """The key/values of the node's latest /diagnostics status."""
    r.node.publish_diagnostics()
    n = len(r.got.diag)
    spin_until(r.executor, lambda: len(r.got.diag) > n, TIMEOUT)
    return {kv.key: kv.value for kv in r.got.diag[-1].status[0].values}


def stream(r, datagrams, expect: int) -> None:
    """Send ``datagrams`` to the node's data socket as the radar does, from a thread: the
    packets that end frame ``k`` at ``k`` frame periods; spin until ``expect`` frames came."""
    import threading

    dest = r.node.receiver.address
    bursts: dict[int, list[bytes]] = {}
    for d in datagrams:
        end = int.from_bytes(d[4:10], "little") + len(d) - 11
        bursts.setdefault(end // F, []).append(d)

    def send() -> None:
        t0 = time.monotonic() + PERIOD_S
        for k, burst in sorted(bursts.items()):
            time.sleep(max(0.0, t0 + k * PERIOD_S - time.monotonic()))  # the radar's frame clock
            send_datagrams(burst, dest)

    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    spin_until(r.executor, lambda: len(r.got.adc) >= expect, TIMEOUT)
    sender.join(timeout=TIMEOUT)


def activate(r) -> None:
    assert r.node.trigger_configure() == SUCCESS, r.log.lines
    assert r.node.trigger_activate() == SUCCESS, r.log.lines
    spin_until(r.executor, lambda: r.node.pub_adc.get_subscription_count() > 0, TIMEOUT)


def one_packet_inside_a_frame(datagrams, k: int) -> int:
    """The index of a datagram whose payload lies inside frame ``k`` alone."""
    for i in range(len(datagrams)):
        lo = i * MAX_PAYLOAD_BYTES
        if lo >= k * F and lo + MAX_PAYLOAD_BYTES <= (k + 1) * F:
            return i
    raise AssertionError(f"no packet inside frame {k}")


def test_frames_are_bit_exact_and_one_dropped_packet_costs_one_counted_frame(tmp_path):
    """Issue 30 item 5: bag -> bytes -> node is bit-exact over >= 91 frames; one drop costs
    exactly one frame, counted in /diagnostics; the stamps come from the fit (increasing by
    the fitted period), the frame id carries the prefix, and the latched config is the cfg's."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.bag.writer import RadarBagWriter

    n = 96
    bag = tmp_path / "bag"
    with RadarBagWriter(bag, CFG, {"name": "capture", "seed": 0}) as w:
        for k, iq in enumerate(dense_frames(n)):
            w.write_frame(1_000_000_000 + k * 200_000_000, iq)
    with RadarBagReader(bag) as reader:
        frames = [np.array(iq) for _, iq in reader.iter_frames(complex_=False)]
    datagrams = list(packetize(device_bytes_from_frame(iq, CFG, "xwr14xx") for iq in frames))
    lost_k = 40
    drop = one_packet_inside_a_frame(datagrams, lost_k)
    with rig(tmp_path, frame_prefix="drone1/") as r:
        activate(r)
        spin_until(r.executor, lambda: r.got.config, TIMEOUT)
        assert RadarConfig.from_json(r.got.config[-1].data) == CFG
        stream(r, datagrams[:drop] + datagrams[drop + 1 :], expect=n - 1)
        kept = [k for k in range(n) if k != lost_k]
        assert len(r.got.adc) == n - 1
        for k, msg in zip(kept, r.got.adc, strict=True):
            assert msg.encoding == "16SC2" and msg.header.frame_id == "drone1/radar_link"
            np.testing.assert_array_equal(adc_from_msg(msg, CFG), frames[k], err_msg=f"frame {k}")
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in r.got.adc])
        # the assembler's fitted frame starts (its rules: test_capture_dca): one period apart
        steps = np.diff(stamps) / np.diff(kept)
        assert np.all(steps > 0.5 * PERIOD_S)
        assert np.median(steps) == pytest.approx(PERIOD_S, rel=0.02)
        assert np.all(stamps < time.time()) and stamps[-1] > time.time() - 2.0
        values = last_values(r)
        assert values["incomplete_frames"] == "1"
        assert values["lost_bytes"] == str(MAX_PAYLOAD_BYTES)
        assert values["published"] == str(n - 1) and values["frames"] == str(n - 1)
        assert values["duplicate_packets"] == "0" and values["late_packets"] == "0"
        assert float(values["packet_rate_hz"]) > 0 and "fit_residual_ms" in values
        assert values["state"] == "active" and values["dca_status"] == "recording"


def test_cli_sequence_and_dca_commands_through_the_lifecycle(tmp_path):
    """configure sends the cfg (sensorStop, flushCfg, ...) but sensorStart and sets the DCA1000
    up for 4 lanes; activate is RECORD_START then sensorStart; deactivate sensorStop then
    RECORD_STOP; a second activate starts both again."""
    with rig(tmp_path) as r:
        assert r.node.trigger_configure() == SUCCESS, r.log.lines
        assert r.radar.commands == CLI_LINES[:-1]
        assert CLI_LINES[:2] == ["sensorStop", "flushCfg"] and CLI_LINES[-1] == "sensorStart"
        codes = [c for c, _ in r.dca.commands]
        assert codes == [
            Command.SYSTEM_CONNECT,
            Command.READ_FPGA_VERSION,
            Command.CONFIG_FPGA_GEN,
            Command.CONFIG_PACKET_DATA,
        ]
        assert r.dca.commands[2][1] == config_fpga_payload(4)
        assert r.node.trigger_activate() == SUCCESS
        assert r.radar.commands[-1] == "sensorStart"
        assert r.dca.commands[-1][0] == Command.RECORD_START
        assert r.node.trigger_deactivate() == SUCCESS
        assert r.radar.commands[-1] == "sensorStop"
        assert [c for c, _ in r.dca.commands[-2:]] == [Command.RECORD_START, Command.RECORD_STOP]
        assert r.node.trigger_activate() == SUCCESS
        assert r.radar.commands[-1] == "sensorStart"
        assert r.node.trigger_shutdown() == SUCCESS  # from active: stops both first
        assert r.radar.commands[-1] == "sensorStop"
        assert r.dca.commands[-1][0] == Command.RECORD_STOP
        assert r.node.client is None and r.node.cli is None and r.node.receiver is None
        assert r.log.lines["error"] == []


def test_a_cli_error_stops_configure_with_one_line_naming_the_cfg_line(tmp_path):
    with rig(tmp_path, cli={"errors": {"profileCfg": "Error -1"}}) as r:
        assert r.node.trigger_configure() == FAILURE
        line = next(i for i, t in enumerate(CFG_TEXT.split("\n"), 1) if t.startswith("profileCfg"))
        (error,) = r.log.lines["error"]
        assert "\n" not in error and f"tiny.cfg line {line}" in error, error
        assert "'profileCfg'" in error and "Error -1" in error, error
        assert r.radar.commands[-1].startswith("profileCfg")  # nothing sent after the error
        assert r.node.client is None and r.node.cli is None  # closed: configure can be retried
        assert last_values(r)["cli_errors"] == "1"
        assert r.node._state_machine.current_state[1] == "unconfigured"


def test_a_cli_error_on_sensor_start_fails_activate_and_stops_the_recording(tmp_path):
    with rig(tmp_path, cli={"errors": {"sensorStart": "Error -2"}}) as r:
        assert r.node.trigger_configure() == SUCCESS
        assert r.node.trigger_activate() == FAILURE
        (error,) = r.log.lines["error"]
        assert error.startswith("activate failed") and "'sensorStart'" in error, error
        assert [c for c, _ in r.dca.commands[-2:]] == [Command.RECORD_START, Command.RECORD_STOP]
        assert r.node._state_machine.current_state[1] == "inactive"


def test_a_silent_radar_cli_is_a_timeout_naming_the_command(tmp_path):
    with rig(tmp_path, cli={"silent": {"flushCfg"}}) as r:
        assert r.node.trigger_configure() == FAILURE
        (error,) = r.log.lines["error"]
        assert "did not answer 'flushCfg'" in error and "0.3 s" in error, error


@pytest.mark.parametrize(
    ("dca", "key", "words"),
    [
        ({"silent": {Command.SYSTEM_CONNECT}}, "dca_timeouts", "did not answer SYSTEM_CONNECT"),
        ({"silent": {Command.CONFIG_PACKET_DATA}}, "dca_timeouts", "CONFIG_PACKET_DATA within"),
        ({"status": {Command.CONFIG_FPGA_GEN: 5}}, "dca_errors", "refused CONFIG_FPGA_GEN"),
    ],
)
def test_dca_timeouts_and_refusals_show_in_diagnostics_and_fail_configure(
    tmp_path, dca, key, words
):
    with rig(tmp_path, dca=dca) as r:
        t0 = time.monotonic()
        assert r.node.trigger_configure() == FAILURE
        assert time.monotonic() - t0 < 3.0
        (error,) = r.log.lines["error"]
        assert words in error and "\n" not in error, error
        values = last_values(r)
        assert values[key] == "1" and words in values["dca_status"], values
        assert r.radar.commands == []  # the radar is not touched without a DCA1000
        assert r.got.diag[-1].status[0].level == bytes([1])  # WARN: a fault just now


def test_a_cfg_the_node_cannot_use_is_one_line(tmp_path):
    with rig(tmp_path, cfg_file=str(tmp_path / "missing.cfg")) as r:
        assert r.node.trigger_configure() == FAILURE
        (error,) = r.log.lines["error"]
        assert "cannot read cfg_file" in error and "missing.cfg" in error, error
        assert r.dca.commands == []


def test_ctrl_c_of_the_autostarted_process_sends_sensor_stop_and_record_stop(tmp_path):
    """`ros2 run ... capture_node --ros-args -p cfg_file:=...`: autostart to active; SIGINT
    then stops the radar (sensorStop) and the recording (RECORD_STOP), exit 0, no traceback."""
    cfg_file = tmp_path / "tiny.cfg"
    cfg_file.write_text(CFG_TEXT)
    with FakeDCAConfig() as dca, FakeRadarCLI() as radar:
        args = capture_node_parameters(cfg_file, dca, radar)
        argv = [sys.executable, "-m", "radar_repr_ros.nodes.capture_node", "--ros-args"]
        for k, v in args.items():
            argv += ["-p", f"{k}:={v}"]
        env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
        proc = subprocess.Popen(
            argv, env=env, stderr=subprocess.PIPE, text=True, preexec_fn=sigint_default
        )
        try:
            deadline = time.monotonic() + 60
            while "sensorStart" not in radar.commands:
                assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read()
                time.sleep(0.05)
            assert dca.commands[-1][0] == Command.RECORD_START
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=20)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, err
        assert radar.commands[-1] == "sensorStop", radar.commands
        assert dca.commands[-1][0] == Command.RECORD_STOP
        assert "Traceback" not in err


def test_autostart_with_a_bad_cfg_exits_1_with_one_line(tmp_path):
    bad = tmp_path / "bad.cfg"
    bad.write_text(CFG_TEXT.replace("channelCfg 15 5 0", "channelCfg 15 7 0"))
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "radar_repr_ros.nodes.capture_node",
            "--ros-args",
            "-p",
            f"cfg_file:={bad}",
        ],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert proc.returncode == 1, proc.stderr
    errors = [ln for ln in proc.stderr.splitlines() if "ERROR" in ln or "FATAL" in ln]
    assert len(errors) == 1 and "bad.cfg line" in errors[0] and "channelCfg" in errors[0], errors
    assert "Traceback" not in proc.stderr
