"""What a ROS 2 user sees of the nodes' health (issue 32): ``/diagnostics`` that name the real
blocker and stay OK in normal flow, one set of defaults, and a Ctrl-C that ends a node cleanly
(no FATAL, no traceback, no rosout noise) at every replay rate."""

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from helpers.graph import domain_ids, isolate_ros_domain, simulate_bag
from helpers.process import sigint_default

_DOMAINS = domain_ids(isolate_ros_domain() + 131)
pytest.importorskip("rclpy")

pytestmark = pytest.mark.ros
TIMEOUT = 120.0  # the machine is shared: a node process may take long to start

#: what a clean shutdown never prints
_NOISE = ("FATAL", "Traceback", "KeyboardInterrupt", "Failed to publish log message")


@pytest.fixture(scope="module")
def tiny_bag(tmp_path_factory):
    return simulate_bag(tmp_path_factory.mktemp("bag") / "wall", "wall", 10, 5)


def _wait_for_diagnostics(domain: int, status_name: str) -> None:
    """Block until ``status_name`` reports on ``/diagnostics`` in ``domain``: the node spins
    (its constructor's last log line comes before that; a SIGINT there is another case)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from helpers.graph import ros_context, spin_until
    from rclpy.executors import SingleThreadedExecutor

    from radar_repr_ros import interfaces as itf

    with ros_context(domain) as context:
        node = rclpy.create_node("probe", context=context)
        names: set[str] = set()
        node.create_subscription(
            DiagnosticArray,
            itf.TOPIC_DIAGNOSTICS,
            lambda m: names.update(s.name for s in m.status),
            10,
        )
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        spin_until(executor, lambda: status_name in names, TIMEOUT)
        node.destroy_node()


def _interrupt(argv, ready: str, sigints: int, cwd) -> tuple[int, str]:
    """Start ``argv``, wait for its status ``ready`` on /diagnostics, send ``sigints`` SIGINTs
    back to back (``ros2 launch`` sends a second one); returns the exit status and stderr."""
    domain = next(_DOMAINS)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        argv,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=cwd,
        preexec_fn=sigint_default,
    )
    try:
        _wait_for_diagnostics(domain, ready)
        for _ in range(sigints):
            proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=TIMEOUT)
        return proc.returncode, err
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.parametrize("sigints", [1, 2])
@pytest.mark.parametrize("rate", [0.0, 1.0])
def test_ctrl_c_stops_the_replay_cleanly_at_every_rate(tiny_bag, tmp_path, rate, sigints):
    """``replay_node -p rate:=0.0`` and Ctrl-C printed a FATAL "Exception in 'timers'
    callback" and a stack on 10 of 10 tries (the timer's publish after rclpy's signal handler
    shut the context down), plus "Failed to publish log message to rosout".  Now: exit 0 and
    none of that, at rate 0 and 1, with one and two SIGINTs, three times each."""
    argv = [sys.executable, "-m", "radar_repr_ros.nodes.replay_node", "--ros-args"]
    argv += ["-p", f"bags:=[{tiny_bag}]", "-p", f"rate:={rate}", "-p", "loop:=true"]
    for _ in range(3):
        status, err = _interrupt(argv, "radar_repr_ros/replay_node", sigints, tmp_path)
        assert status == 0, err
        assert not [w for w in _NOISE if w in err], err


@pytest.mark.parametrize(
    "module,args,ready",
    [
        ("evaluator_node", ["-p", "report_dir:=report"], "radar_repr_ros/evaluator_node"),
        ("viz_node", ["-p", "port:=0"], "radar_repr_ros/viz_node"),
    ],
)
def test_ctrl_c_stops_evaluator_and_viz_without_rosout_noise(tmp_path, module, args, ready):
    """The evaluator's "partial report written" and the Foxglove server's "Shutting down" came
    after rclpy's SIGINT handler shut the context down: each printed "Failed to publish log
    message to rosout".  The lines still reach the console (and the report is written)."""
    argv = [sys.executable, "-m", f"radar_repr_ros.nodes.{module}", "--ros-args", *args]
    status, err = _interrupt(argv, ready, 1, tmp_path)
    assert status == 0, err
    assert not [w for w in _NOISE if w in err], err
    if module == "evaluator_node":
        assert "partial report written" in err and (tmp_path / "report").is_dir(), err
    else:
        assert "Foxglove: Shutting down" in err, err


SIX = ("replay_node", "dsp_node", "encoder_node", "task_node", "baseline_node", "evaluator_node")


def _shipped_context(domain: int, *overrides: str):
    """A Context whose nodes read the shipped params/*.yaml, as ``ros2 run ... --params-file``
    would, plus ``overrides`` (``-p`` arguments, ``node:name:=value`` for one node)."""
    from pathlib import Path

    import rclpy

    params = Path(__file__).resolve().parents[1] / "params"
    args = ["--ros-args"]
    for name in SIX:
        args += ["--params-file", str(params / f"{name}.yaml")]
    for item in overrides:
        args += ["-p", item]
    context = rclpy.Context()
    rclpy.init(args=args, context=context, domain_id=domain)
    return context


class _Statuses:
    """The last /diagnostics status of every node, seen by a user's node."""

    def __init__(self, context, executor):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray

        from radar_repr_ros import interfaces as itf

        self.node = rclpy.create_node("user", context=context)
        self.last: dict = {}
        self.node.create_subscription(DiagnosticArray, itf.TOPIC_DIAGNOSTICS, self._on, 100)
        executor.add_node(self.node)

    def _on(self, msg) -> None:
        for st in msg.status:
            self.last[st.name.removeprefix("radar_repr_ros/")] = st

    def level(self, name: str) -> int | None:
        st = self.last.get(name)
        return None if st is None else st.level[0]

    def text(self) -> str:
        return "; ".join(f"{k}: {v.message}" for k, v in sorted(self.last.items()))


def test_six_nodes_from_the_shipped_params_files_report_ok_while_frames_flow(tiny_bag):
    """The six nodes, each with its shipped params file (and the bag, looped at rate 0.5):
    once frames flow, every node says OK on /diagnostics.  Before, the evaluator always said
    WARN "400 fault(s) in the last 10 s" (its per-row counters counted as faults)."""
    from helpers.graph import spin_until
    from rclpy.executors import SingleThreadedExecutor

    from radar_repr_ros.nodes.baseline_node import BaselineNode
    from radar_repr_ros.nodes.dsp_node import DspNode
    from radar_repr_ros.nodes.encoder_node import EncoderNode
    from radar_repr_ros.nodes.evaluator_node import EvaluatorNode
    from radar_repr_ros.nodes.replay_node import ReplayNode
    from radar_repr_ros.nodes.task_node import TaskNode

    context = _shipped_context(
        next(_DOMAINS),
        f"replay_node:bags:=[{tiny_bag}]",
        "replay_node:rate:=0.5",
        "replay_node:loop:=true",
    )
    try:
        executor = SingleThreadedExecutor(context=context)
        seen = _Statuses(context, executor)
        nodes = [
            cls(context=context)
            for cls in (DspNode, EncoderNode, TaskNode, BaselineNode, EvaluatorNode, ReplayNode)
        ]
        for node in nodes:
            executor.add_node(node)
        evaluator = nodes[4]
        assert evaluator.streams == {"radar": "/radar/baseline", "RD+RAVAE": "/radar"}
        try:
            spin_until(
                executor,
                lambda: (
                    evaluator.diag.counters["processed"] >= 3
                    and all(seen.level(n) == 0 for n in SIX)
                ),
                TIMEOUT,
            )
        except AssertionError:
            raise AssertionError(f"not every node OK: {seen.text()}") from None
        assert evaluator.diag.counters.faults() == 0, dict(evaluator.diag.counters)
        for node in nodes:
            node.destroy_node()
        seen.node.destroy_node()
    finally:
        import rclpy

        rclpy.try_shutdown(context=context)


def test_a_waiting_node_names_its_blocker():
    """dsp_node fed ADC frames but no /radar/config said WARN "waiting for input on
    /radar/adc" (input rate 0.00, held_for_config 48): it says "waiting for /radar/config (3
    frames held)"; the baseline fed RD maps and no RA map says it waits for
    /radar/range_azimuth; both with the shipped params (evaluation mode)."""
    from helpers.graph import adc_msg, spin_until
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image

    from radar_repr_ros import codec
    from radar_repr_ros import interfaces as itf
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.nodes._ros import qos, topic_qos
    from radar_repr_ros.nodes.baseline_node import BaselineNode
    from radar_repr_ros.nodes.dsp_node import DspNode

    context = _shipped_context(next(_DOMAINS), "evaluation:=true")
    try:
        executor = SingleThreadedExecutor(context=context)
        seen = _Statuses(context, executor)
        dsp, baseline = DspNode(context=context), BaselineNode(context=context)
        for node in (dsp, baseline):
            executor.add_node(node)
        cfg = RadarConfig()
        pub = seen.node.create_publisher
        adc = pub(Image, itf.TOPIC_ADC, topic_qos(itf.TOPIC_ADC, True, role="publisher"))
        period = round(cfg.frame_period_s * 1e9)
        spin_until(executor, lambda: adc.get_subscription_count() > 0, TIMEOUT)
        for k in range(3):
            adc.publish(adc_msg(cfg, (k + 1) * period, seed=k))
        held = "waiting for /radar/config (3 frames held)"
        spin_until(executor, lambda: _message(seen, "dsp_node") == held, TIMEOUT)
        assert seen.level("dsp_node") == 1 and dsp.diag.counters["held_for_config"] == 3
        # the baseline: its config, then RD maps only (dsp_node gone: it would send both)
        executor.remove_node(dsp)
        dsp.destroy_node()
        from std_msgs.msg import String

        pub(String, itf.TOPIC_CONFIG, qos(itf.LATCHED)).publish(String(data=cfg.to_json()))
        spin_until(executor, lambda: baseline.config.config is not None, TIMEOUT)
        rd = pub(Image, itf.TOPIC_RD, topic_qos(itf.TOPIC_RD, True, role="publisher"))
        rd_map = np.zeros((cfg.num_samples, cfg.num_chirps), np.float32)
        for k in range(2):
            msg = codec.fill_image(Image(), codec.map_image_fields(rd_map))
            msg.header.stamp.sec = 100 + k
            rd.publish(msg)
        want = "waiting for /radar/range_azimuth (2 frame(s) with only /radar/range_doppler)"
        spin_until(executor, lambda: _message(seen, "baseline_node") == want, TIMEOUT)
        for node in (baseline, seen.node):
            node.destroy_node()
    finally:
        import rclpy

        rclpy.try_shutdown(context=context)


def _message(seen: _Statuses, name: str) -> str:
    st = seen.last.get(name)
    return "" if st is None else st.message
