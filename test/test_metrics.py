"""Error statistics on hand-computed arrays; Table II formatting; report figures."""

import math

import numpy as np
import pytest

from radar_repr_ros.tasks.metrics import error_stats, evaluate_methods, table2, table2_markdown


def test_hand_computed_stats():
    # errors [1, -1, 2, -2, 0]: RMSE sqrt(10/5) = sqrt(2), median 0; numpy's default linear
    # percentiles of sorted [-2, -1, 0, 1, 2]: q25 = -1, q75 = 1 -> IQR 2
    truth = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    est = truth + np.array([1.0, -1.0, 2.0, -2.0, 0.0])
    s = error_stats(est, truth)
    assert s.count == 5 and s.misses == 0
    assert s.rmse == pytest.approx(math.sqrt(2.0))
    assert s.median == pytest.approx(0.0) and s.mean == pytest.approx(0.0)
    assert (s.q25, s.q75, s.iqr) == pytest.approx((-1.0, 1.0, 2.0))
    assert s.mae == pytest.approx(1.2)
    assert math.isnan(s.outlier_fraction)
    assert error_stats(est, truth, outlier_threshold=1.5).outlier_fraction == pytest.approx(0.4)


def test_signed_error_and_linear_percentiles():
    # estimate - truth = [0, 1, 2, 3]: median 1.5, q25 = 0.75, q75 = 2.25 (linear interpolation)
    s = error_stats(np.array([0.0, 1, 2, 3]), np.zeros(4))
    assert s.median == pytest.approx(1.5)
    assert (s.q25, s.q75, s.iqr) == pytest.approx((0.75, 2.25, 1.5))
    assert s.rmse == pytest.approx(math.sqrt(14 / 4))
    # overestimation is a positive error
    assert error_stats(np.array([2.0]), np.array([1.0])).median == 1.0


def test_nan_estimates_are_misses_and_mask_and_nan_truth_are_excluded():
    truth = np.array([1.0, 2.0, 3.0, np.nan, 5.0, 6.0])
    est = np.array([1.5, np.nan, 3.0, 4.0, 100.0, np.inf])
    mask = np.array([True, True, True, True, False, True])
    s = error_stats(est, truth, mask)
    # selected: frames 0, 1, 2, 5 (3 has NaN truth, 4 is masked); misses: 1 and 5
    assert s.count == 2 and s.misses == 2
    assert s.rmse == pytest.approx(math.sqrt((0.25 + 0.0) / 2))
    empty = error_stats(np.full(3, np.nan), np.ones(3))
    assert empty.count == 0 and empty.misses == 3 and math.isnan(empty.rmse)


def test_error_stats_validation():
    with pytest.raises(ValueError):
        error_stats(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError):
        error_stats(np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError):
        error_stats(np.zeros(3), np.zeros(3), mask=np.array([1, 0, 1]))
    with pytest.raises(ValueError):
        error_stats(np.zeros(3), np.zeros(3), outlier_threshold=-1.0)


def test_evaluate_methods_uses_validity_masks():
    truth = {
        "distance": np.array([1.0, 2.0, 3.0]),
        "distance_valid": np.array([True, True, False]),
        "velocity": np.array([0.5, 0.5, 0.5]),
        "velocity_valid": np.array([False, True, True]),
    }
    est = {
        "radar": {"distance": np.array([1.5, 2.5, 99.0]), "velocity": np.array([9.0, 0.4, 0.6])},
        "vae": {"distance": np.array([1.0, 2.0, 3.0])},
    }
    res = evaluate_methods(est, truth, mask=np.array([True, True, True]))
    assert res["radar"]["distance"].count == 2 and res["radar"][
        "distance"
    ].median == pytest.approx(0.5)
    assert res["radar"]["velocity"].rmse == pytest.approx(0.1)
    assert "velocity" not in res["vae"] and res["vae"]["distance"].rmse == 0.0
    split = evaluate_methods(est, truth, mask=np.array([False, True, True]))
    assert split["radar"]["distance"].count == 1


def test_table2_layout():
    s = error_stats(np.array([1.0, -1, 2, -2, 0]), np.zeros(5))
    results = {"radar": {"distance": s, "velocity": s.as_dict()}, "RDVAE": {"distance": s}}
    text = table2(results)
    lines = text.splitlines()
    assert "Distance (i)" in lines[0] and "Target Angle (iv)" in lines[0]
    assert [w for w in lines[1].split() if w != "|"] == ["RMSE", "Med.", "IntQuart."] * 4
    radar = [line for line in lines if line.startswith("radar")][0]
    # RMSE sqrt(2) -> 1.41, median 0.00, IQR 2.00; missing tasks print "-"
    assert radar.split()[:8] == ["radar", "|", "1.41", "0.00", "2.00", "|", "1.41", "0.00"]
    assert radar.count("-") == 6
    md = table2_markdown(results)
    md_lines = md.splitlines()
    assert md_lines[0].startswith(
        "| model | Distance (i) RMSE | Distance (i) Med. | Distance (i) IntQuart."
    )
    assert (
        md_lines[2]
        == "| radar | 1.41 | 0.00 | 2.00 | 1.41 | 0.00 | 2.00 | - | - | - | - | - | - |"
    )
    assert len(md_lines) == 4 and all(line.count("|") == 14 for line in md_lines)
    with pytest.raises(ValueError):
        table2(results, fmt="latex")


def test_report_figures_are_written(tmp_path):
    from radar_repr_ros.tasks.report import plot_error_histograms, plot_task_traces

    t = np.linspace(0, 10, 51)
    truth = 5.0 - 0.4 * t
    est = {"radar": truth + 0.1, "RDVAE": np.where(t > 8, np.nan, truth - 0.05)}
    p1 = plot_task_traces(t, truth, est, str(tmp_path / "traces.png"), "distance to wall", "m")
    p2 = plot_error_histograms(
        truth, est, str(tmp_path / "sub" / "hist.png"), "distance", "m", mask=t > 1, clip=1.0
    )
    for p in (p1, p2):
        with open(p, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError):
        plot_task_traces(t, truth[:-1], est, str(tmp_path / "bad.png"))
