"""The view's front door (:mod:`radar_repr_ros.viz.front`), with raw sockets: a handshake from a
foreign web page (``Origin``) or through a foreign name (``Host``, DNS rebinding) is refused with
403 and counted, a client beyond the limit gets 503, and a client that subscribes to everything
and never reads again cannot hold up :meth:`RadarView.close` (before, ``server.stop()`` waited
for it forever)."""

import threading
import time

import numpy as np
import pytest
from helpers.foxglove import handshake, status_code, subscribe_all

from radar_repr_ros.viz import view as view_module
from radar_repr_ros.viz.front import Gate, host_name, parse_request
from radar_repr_ros.viz.view import RadarView, served_topics


@pytest.fixture
def view():
    faults: list[tuple[str, str]] = []
    v = RadarView(port=0, on_fault=lambda key, text: faults.append((key, text)))
    v.faults = faults
    try:
        yield v
    finally:
        v.close()


def test_a_foreign_origin_or_host_is_refused_with_403_and_local_ones_are_upgraded(view):
    port = view.port
    assert status_code(port) == 101  # no Origin: a program, not a web page
    assert status_code(port, origin=f"http://localhost:{port}") == 101
    assert status_code(port, origin="http://127.0.0.1:3000") == 101  # a page served locally
    assert status_code(port, origin="https://app.foxglove.dev") == 101  # the Foxglove web app
    assert status_code(port, host=f"localhost:{port}") == 101
    assert status_code(port, origin="http://evil.example") == 403
    assert status_code(port, origin="file://") == 101  # a local (Electron) app
    assert status_code(port, origin="null") == 403  # a sandboxed frame of any page
    assert status_code(port, origin="https://app.foxglove.dev.evil.example") == 403
    assert status_code(port, host="evil.example") == 403  # DNS rebinding: the name is foreign
    assert status_code(port, host=f"evil.example:{port}", origin="http://evil.example") == 403
    view.tick()
    assert view.counts["refused_origin"] == 3 and view.counts["refused_host"] == 2
    keys = [key for key, _text in view.faults]
    assert keys.count("refused_origin") == 3 and keys.count("refused_host") == 2
    assert any("evil.example" in text for _key, text in view.faults)


def test_the_gate_accepts_loopback_the_configured_host_and_on_a_wildcard_ip_literals():
    local = Gate.for_host("127.0.0.1")
    assert local.refusal({"host": "[::1]:8765"}) is None
    assert local.refusal({"host": "127.0.0.1"}) is None
    assert local.refusal({"host": "192.168.1.5:8765"}) is not None  # not what it bound
    assert local.refusal({}) == "no Host header"
    lan = Gate.for_host("192.168.1.5")
    assert lan.refusal({"host": "192.168.1.5:8765", "origin": "http://192.168.1.5:80"}) is None
    assert lan.refusal({"host": "10.0.0.1:8765"}) is not None
    anywhere = Gate.for_host("0.0.0.0", origins=("https://viewer.example/",))
    assert anywhere.refusal({"host": "10.0.0.1:8765"}) is None  # an address: no rebinding
    assert anywhere.refusal({"host": "rebind.example:8765"}) is not None
    assert anywhere.refusal({"host": "10.0.0.1", "origin": "https://viewer.example"}) is None
    assert host_name("LocalHost.:80") == "localhost" and host_name("[::1]") == "::1"
    with pytest.raises(ValueError):
        parse_request(b"\x16\x03\x01 garbage")


def test_a_client_beyond_max_clients_gets_503_and_a_place_once_one_leaves():
    v = RadarView(port=0, max_clients=2)
    try:
        first, second = (handshake(v.port)[0] for _ in range(2))
        assert status_code(v.port) == 503
        first.close()
        deadline = time.monotonic() + 10.0  # the front sees the hang-up on its next round
        while v.front.clients > 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert status_code(v.port) == 101
        second.close()
        v.tick()
        assert v.counts["refused_full"] == 1
    finally:
        v.close()


def test_a_client_that_subscribes_to_everything_and_never_reads_cannot_hold_up_close():
    """The raw maps fill the client's socket, the front's buffer and the SDK's queue; close()
    must still return (it waited for this client forever before)."""
    from radar_repr_ros.config import RadarConfig

    cfg = RadarConfig()
    v = RadarView(port=0, max_image_rate_hz=0.0, backlog=64)
    stuck = subscribe_all(v.port, len(served_topics()), rcvbuf=4096)
    try:
        deadline = time.monotonic() + 10.0
        while not v.raw["rd"].has_sinks() and time.monotonic() < deadline:
            time.sleep(0.01)  # the subscription travels through the front
        assert v.raw["rd"].has_sinks()
        big = np.ones((cfg.num_samples, 4 * cfg.num_chirps), np.float32)  # 128 KiB raw
        for k in range(100):  # 13 MiB: far more than every buffer on the way holds
            v.add_map("rd", 10**12 + k * 50_000_000, big)
        closer = threading.Thread(target=v.close, daemon=True)
        t0 = time.monotonic()
        closer.start()
        closer.join(timeout=10.0)  # the hang of old: still waiting when the client left
        elapsed = time.monotonic() - t0
        assert not closer.is_alive(), "close() is held up by a client that does not read"
        # the bound (measured: 0.01-0.05 s; 1 s of slack for a loaded machine's scheduling)
        assert elapsed < view_module.STOP_TIMEOUT_S + 1.0, elapsed
        assert v.counts.get("stop_abandoned", 0) == 0  # the front's close was enough
    finally:
        stuck.close()
        v.close()


def test_a_server_stop_that_never_returns_is_abandoned_after_the_bound(monkeypatch):
    """The last line of defence: should the SDK's stop() block anyway, close() gives up on it."""
    monkeypatch.setattr(view_module, "STOP_TIMEOUT_S", 0.2)
    v = RadarView(port=0)
    real, release = v.server, threading.Event()

    class Stuck:
        def stop(self):
            release.wait()

    v.server = Stuck()
    try:
        v.close()
        assert v.counts["stop_abandoned"] == 1
    finally:
        release.set()
        real.stop()


def test_a_client_that_stops_reading_is_closed_after_the_stall_timeout_and_frees_its_place():
    """Falling behind costs a client its messages (the SDK's queue drops the oldest); taking no
    byte at all for the stall timeout costs it the connection, counted, so that with
    max_clients 1 a stuck client cannot keep everyone else out for the whole run."""
    from radar_repr_ros.config import RadarConfig

    cfg = RadarConfig()
    v = RadarView(port=0, max_image_rate_hz=0.0, backlog=64, max_clients=1)
    v.front.stall_timeout_s = 0.3
    stuck = subscribe_all(v.port, len(served_topics()), rcvbuf=4096)
    try:
        deadline = time.monotonic() + 10.0
        while not v.raw["rd"].has_sinks() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert status_code(v.port) == 503  # its place is taken
        big = np.ones((cfg.num_samples, 4 * cfg.num_chirps), np.float32)
        k = 0
        while v.front.clients and time.monotonic() < deadline:
            v.add_map("rd", 10**12 + k * 50_000_000, big)  # fills every buffer on the way
            k += 1
            time.sleep(0.005)
        assert v.front.clients == 0, "a client that reads nothing was never closed"
        assert status_code(v.port) == 101  # the place is free again
        v.tick()
        assert v.counts["clients_stalled"] == 1
    finally:
        stuck.close()
        v.close()


def test_pipeline_max_clients_out_of_range_is_one_error_line(tmp_path, capsys):
    from helpers.cli import assert_one_line_error, run_cli

    rc, _out, err = run_cli(
        capsys, "pipeline", str(tmp_path / "none"), "--view", "--max-clients", "0", "--quiet"
    )
    assert_one_line_error(rc, err, "--max-clients must be 1..1000, got 0")
