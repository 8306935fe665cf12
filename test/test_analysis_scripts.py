"""The statistics of scripts/heads_cv.py and scripts/target_angle_budget.py, against numbers
derived by hand."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_paired_ratio_is_the_pooled_rmse_ratio_and_its_interval_follows_the_recordings():
    cv = _load("heads_cv")
    counts = np.array([100.0, 100.0, 100.0, 100.0])
    sse_b = np.array([1.0, 4.0, 9.0, 16.0])
    # every recording 4x the squared error: RMSE ratio exactly 2, whatever the draw
    assert cv.paired_ratio_ci(4 * sse_b, sse_b, counts) == pytest.approx((2.0, 2.0, 2.0))
    # one recording differs: the pooled ratio is sqrt(31 / 30), and draws without it give 1
    sse_a = sse_b.copy()
    sse_a[0] = 2.0
    ratio, lo, hi = cv.paired_ratio_ci(sse_a, sse_b, counts, n_boot=2000)
    assert ratio == pytest.approx(np.sqrt(31 / 30))
    assert lo == pytest.approx(1.0) and 1.0 < hi <= np.sqrt(2.0)


def test_the_budget_splits_the_squared_error_between_visible_and_hidden_frames():
    budget = _load("target_angle_budget")
    visible = np.array([True, True, True, False])
    err = {"radar": np.array([0.1, 0.1, 0.1, 1.0])}
    s = budget._summary(err, visible)
    assert s["frames"] == 4 and s["visible_share"] == 0.75
    r = s["radar"]
    assert r["rmse_visible"] == pytest.approx(0.1) and r["rmse_hidden"] == pytest.approx(1.0)
    assert r["bias_visible"] == pytest.approx(0.1)
    assert r["hidden_share_of_sse"] == pytest.approx(1.0 / 1.03)
    assert r["rmse"] == pytest.approx(np.sqrt(1.03 / 4))
