"""What a ROS 2 user sees of the nodes' health (issue 32): ``/diagnostics`` that name the real
blocker and stay OK in normal flow, one set of defaults, and a Ctrl-C that ends a node cleanly
(no FATAL, no traceback, no rosout noise) at every replay rate."""

import os
import signal
import subprocess
import sys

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
