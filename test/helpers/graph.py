"""Helpers of the ROS graph tests: simulated bags, private DDS domains, spinning, messages.

Nothing here imports rclpy at import time: a module that needs it calls
``pytest.importorskip("rclpy")`` itself (after :func:`isolate_ros_domain`).
"""

from __future__ import annotations

import collections
import json
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from radar_repr_ros import codec
from radar_repr_ros.cli.main import main as cli

#: how many of a generator's reserved domains stay held: a Context shut down a moment ago may
#: still have participants in flight, so its id is not handed to anyone for a few more tests
_HELD_PER_GENERATOR = 4

#: this process's own domain (``ROS_DOMAIN_ID`` of the test session), held until it exits
_SESSION_DOMAIN: list = []


def isolate_ros_domain() -> int:
    """A DDS domain of our own for this test process, set as ``ROS_DOMAIN_ID``: other test
    sessions and ``radar-repr pipeline`` runs on this machine must not see our topics, nor we
    theirs.  The id is reserved through the pipeline's lock (``nodes/domain.py``: a ``flock``
    per id, held until this process ends), never guessed from the pid, and an inherited
    ``ROS_DOMAIN_ID`` (a user's live domain) is not reused.  Returns the id."""
    from radar_repr_ros.nodes.domain import reserve_domain

    if not _SESSION_DOMAIN:
        _SESSION_DOMAIN.append(reserve_domain())
        os.environ["ROS_DOMAIN_ID"] = str(_SESSION_DOMAIN[0].domain_id)
    return _SESSION_DOMAIN[0].domain_id


def domain_ids(start: int) -> Iterator[int]:
    """Endless DDS domain ids, one per Context, each reserved through the pipeline's lock, so
    that nothing a previous test left behind can reach the next test's nodes and no concurrent
    run on this host is given the same id.  The search for a free id begins at ``start`` and
    moves on after each id handed out; the last few ids stay held (``_HELD_PER_GENERATOR``).
    Give each module a different ``start`` (derived from :func:`isolate_ros_domain`)."""
    from radar_repr_ros.nodes.domain import AUTO_DOMAIN_IDS, reserve_domain

    held: collections.deque = collections.deque()
    offset = int(start)
    while True:
        reservation = reserve_domain(start=offset)
        held.append(reservation)
        while len(held) > _HELD_PER_GENERATOR:
            held.popleft().release()
        offset = AUTO_DOMAIN_IDS.index(reservation.domain_id) + 1
        yield reservation.domain_id


@contextmanager
def ros_context(domain_id: int):
    """An initialised ``rclpy.Context`` in ``domain_id``, shut down on exit."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def simulate_bag(path, scenario: str, frames: int, seed: int, *extra):
    """``radar-repr simulate`` a bag at ``path`` (in this process, ``extra`` arguments
    appended); returns ``path``."""
    argv = ["simulate", "--scenario", scenario, "--frames", str(frames), "--seed", str(seed)]
    assert cli([*argv, "--out", str(path), "--quiet", *map(str, extra)]) == 0
    return path


def spin_until(executor, condition, timeout: float) -> None:
    """Spin ``executor`` until ``condition()`` holds; fails after ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting for the graph"
        executor.spin_once(timeout_sec=0.05)


def spin_until_future(executor, node, condition, timeout: float, period_s: float = 0.05) -> None:
    """Spin ``executor`` until ``condition()`` holds, checked by a timer of ``node`` every
    ``period_s`` that completes a future (``spin_until_future_complete``, as ros2cli's tests);
    fails after ``timeout`` seconds."""
    import rclpy

    future = rclpy.task.Future(executor=executor)

    def check():
        if not future.done() and condition():
            future.set_result(True)

    timer = node.create_timer(period_s, check)
    executor.spin_until_future_complete(future, timeout_sec=timeout)
    node.destroy_timer(timer)
    assert future.done(), "timed out waiting for the graph"


def ros_parameters(**kw) -> list:
    """``rclpy.parameter.Parameter`` overrides from keyword arguments."""
    from rclpy.parameter import Parameter

    return [Parameter(k, value=v) for k, v in kw.items()]


def adc_msg(cfg, stamp_ns: int, seed: int = 0, **override):
    """A ``sensor_msgs/Image`` with random int16 I/Q of ``cfg`` at ``stamp_ns``; ``override``
    sets message fields afterwards."""
    from sensor_msgs.msg import Image

    iq = np.random.default_rng(seed).integers(-500, 500, cfg.cube_shape + (2,), dtype=np.int16)
    msg = codec.fill_image(Image(), codec.adc_image_fields(iq))
    msg.header.frame_id = cfg.frame_id
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 10**9)
    for k, v in override.items():
        setattr(msg, k, v)
    return msg


def rd_spec(bag, weights, report, **kw):
    """A one-bag ``GraphSpec`` with the tiny RD model of ``weights`` reporting to ``report``."""
    from radar_repr_ros.nodes.graph import GraphSpec

    return GraphSpec(
        bags=[str(bag)],
        model="rd",
        encoder_weights=str(weights / "rd_encoder.safetensors"),
        heads_weights=str(weights / "rd_heads.safetensors"),
        report_dir=str(report),
        **kw,
    )


def flat_results(results: dict) -> dict:
    """``results[method][task][key]`` as ``{(method, task, key): value}``."""
    return {
        (m, t, k): v for m, row in results.items() for t, st in row.items() for k, v in st.items()
    }


def assert_results_match(live: dict, offline: dict, tol: float = 1e-6) -> None:
    """A live report (``results.json``) equals the offline one: complete, same bags, every
    statistic within ``tol`` (the ranges travel as float32), every count equal."""
    assert live["partial"] is False and live["bags"] == offline["bags"]
    assert_tables_match(live["results"], offline["results"], tol)


def assert_tables_match(live: dict, offline: dict, tol: float = 1e-6) -> None:
    """The ``results`` of two reports agree: the same statistics, each float within ``tol``,
    every count equal."""
    import pytest

    a, b = flat_results(live), flat_results(offline)
    assert a.keys() == b.keys() and len(a) > 20
    for key, want in b.items():
        if isinstance(want, float):
            assert a[key] == pytest.approx(want, abs=tol), key
        else:
            assert a[key] == want, key


def evaluate_offline(bag, weights, out) -> dict:
    """``radar-repr evaluate`` of ``bag`` (radar baseline and the RD model of ``weights``) into
    ``out``; returns its ``results.json``."""
    argv = ["evaluate", str(bag), "--methods", "radar,RDVAE", "--weights-dir", str(weights)]
    assert cli([*argv, "--out", str(out), "--quiet"]) == 0
    return json.loads((out / "results.json").read_text())
