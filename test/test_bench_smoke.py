"""The benchmark commands run end to end (tiny sizes; they print figures, nothing is timed
here)."""

import json
import math

import pytest

from radar_repr_ros.cli.main import main


def test_bench_sim_prints_frames_per_second(tmp_path, capsys):
    out = tmp_path / "sim.json"
    assert main(["bench", "sim", "--frames", "1", "--repeats", "1", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "frames/s" in text and "goal: >= 20 frames/s" in text
    rows = json.loads(out.read_text())
    assert [r["scene"] for r in rows] == ["synthetic", "aisles", "wall", "target"]
    assert rows[0]["scatterers"] == 2000 and all(r["frames_per_s"] > 0 for r in rows)


# OpenRadar's aoa_capon builds np.matrix objects: not ours, ignore only that warning.
@pytest.mark.filterwarnings(
    "ignore:the matrix subclass is not the recommended way:PendingDeprecationWarning"
)
def test_bench_dsp_prints_ratios_against_the_peers(tmp_path, capsys):
    out = tmp_path / "dsp.json"
    assert (
        main(
            [
                "bench",
                "dsp",
                "--frames",
                "1",
                "--repeats",
                "2",
                "--blocks",
                "3",
                "--json",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    for peer in ("xwr", "OpenRadar", "pyapril"):
        assert peer in text
    assert text.count("PASS") + text.count("MISS") == 7  # 3 limit goals judged two ways, 1 peer
    assert "x peer" in text and "x limit" in text
    res = json.loads(out.read_text())
    assert res["blocks"] == 3 and res["frames"] == 1
    assert set(res["stages"]) == {"rd", "capon", "ra", "rd_ra", "cfar"}
    for stage in res["stages"].values():
        assert stage["lower_bound_ms"] > 0
        lim = stage["x_limit"]
        assert 0 < lim["min"] <= lim["median"] <= lim["max"]
        warm = stage["x_limit_warm"]  # ours back to back, once per block: the goals' figure
        assert 0 < warm["min"] <= warm["median"] <= warm["max"] and stage["warm_ms"] > 0
        idle = stage["x_limit_idle"]  # ours after a sleep, once per block
        assert 0 < idle["min"] <= idle["median"] <= idle["max"] and stage["idle_ms"] > 0
        # all three over the same warm bound
        assert stage["x_limit_warm"]["median"] == pytest.approx(
            stage["warm_ms"] / stage["lower_bound_ms"], rel=0.5
        )
        ours = [r for r in stage["rows"] if r["ours"]]
        peers = [r for r in stage["rows"] if not r["ours"]]
        assert len(ours) == 1 and peers
        for row in stage["rows"]:  # every block's medians are kept, CPU and wall
            assert len(row["cpu_ms_blocks"]) == len(row["wall_ms_blocks"]) == 3
        for row in peers:
            sp = row["x_peer"]
            assert 0 < sp["min"] <= sp["median"] <= sp["max"]
    assert res["limits"]["fft_range_gflops"] > 0 and res["limits"]["gemm_gflops"] > 0
    assert res["goal_basis"].startswith("x_limit_warm")
    st = res["stages"]["rd_ra"]  # the verdicts: the warm ratio, and interleaved over best
    assert res["goals"]["rd_ra_limit"] == (st["x_limit_warm"]["median"] <= 3.0)
    assert res["goals_interleaved"]["rd_ra_limit"] == (
        st["x_limit_interleaved_vs_best"]["median"] <= 3.0
    )
    for stage in res["stages"].values():  # one bound per block, lined up with the blocks
        assert len(stage["lower_bound_ms_blocks"]) == 3 and stage["lower_bound_best_ms"] > 0
        ours = next(r for r in stage["rows"] if r["ours"])
        per_block = [
            o / b
            for o, b in zip(ours["cpu_ms_blocks"], stage["lower_bound_ms_blocks"], strict=True)
        ]
        assert stage["x_limit"]["median"] == pytest.approx(sorted(per_block)[1])


@pytest.mark.slow
def test_bench_capture_prints_cpu_rate_and_latency(tmp_path, capsys):
    out = tmp_path / "capture.json"
    assert main(["bench", "capture", "--seconds", "0.2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "highest rate held with 0 loss" in text and "lat p99 ms" in text
    assert text.count("PASS") + text.count("MISS") == 2
    res = json.loads(out.read_text())
    assert res["frame_bytes"] == 1024 * 1024
    assert set(res["cpu"]) == {"5", "30"} and res["sweep"]
    for r in [*res["cpu"].values(), *res["sweep"]]:
        assert r["frames_sent"] >= 3 and 0 <= r["frames_ready"] <= r["frames_sent"]
        assert math.isfinite(r["cpu_percent"]) and r["cpu_percent"] >= 0
        assert math.isfinite(r["sent_rate_hz"]) and r["sent_rate_hz"] > 0
        if r["frames_ready"]:
            assert 0 <= r["latency_ms_p50"] <= r["latency_ms_p99"] < 10_000
    assert [r["rate_hz"] for r in res["sweep"]] == sorted(r["rate_hz"] for r in res["sweep"])
    held = res["max_lossless_rate_hz"]
    assert held is None or held in [r["rate_hz"] for r in res["sweep"] if r["lossless"]]
    assert set(res["goals"]) == {"lossless_at_30_hz", "cpu_at_5_hz_le_10_percent"}


@pytest.mark.ros
def test_bench_capture_node_runs_the_real_capture_node(tmp_path, capsys, monkeypatch):
    pytest.importorskip("rclpy")
    from helpers.graph import domain_ids, isolate_ros_domain

    domains = domain_ids(isolate_ros_domain() + 233)  # held while this test runs
    monkeypatch.setenv("ROS_DOMAIN_ID", str(next(domains)))
    out = tmp_path / "capture.json"
    assert main(["bench", "capture", "--seconds", "0.2", "--node", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "(capture_node, to publish)" in text and text.count("PASS") + text.count("MISS") == 4
    res = json.loads(out.read_text())
    assert set(res["node"]) == {"5", "30"}
    for r in res["node"].values():
        assert r["frames_sent"] >= 3 and 0 < r["frames_ready"] <= r["frames_sent"]
        assert math.isfinite(r["cpu_percent"]) and r["cpu_percent"] >= 0
        assert 0 <= r["latency_ms_p50"] <= r["latency_ms_p99"] < 10_000
