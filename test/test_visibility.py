"""The target heads' training-frame rule: does the map show the reflector at its label?"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from radar_repr_ros.config import RadarConfig
from radar_repr_ros.models.fit import _fit_task, heads_meta
from radar_repr_ros.tasks.visibility import labelled_cells, target_visible

CFG = RadarConfig()
DR = CFG.range_resolution_m
A = CFG.num_angle_bins


def _map_with_peak(range_m: float, angle_rad: float, frames: int = 1) -> np.ndarray:
    """RA maps (frames, S, A) of a floor of 1 with one cell of 10 at the target's cell and a
    brighter leak (50) at range bin 1, inside the 0.3 m gate."""
    ra = np.ones((frames, CFG.num_samples, A), np.float32)
    ra[:, round(range_m / DR), A // 2 + round(angle_rad * A / math.pi)] = 10.0
    ra[:, 1, A // 2] = 50.0
    return ra


def test_labelled_cell_is_the_bin_a_hand_calculation_gives():
    cells = labelled_cells(np.array([2.0]), np.array([math.pi / 4]), CFG)
    assert cells[0, 0] == round(2.0 / DR) and cells[0, 1] == A // 2 + A // 4


def test_visible_when_the_peak_is_at_the_label_and_not_when_it_is_elsewhere():
    ra = _map_with_peak(2.0, 0.3, frames=7)
    d = np.array([2.0, 2.0 + 2 * DR, 2.0 + 3 * DR, 2.0, 2.0, np.nan, 2.0])
    th = np.array([0.3, 0.3 + 3 * math.pi / A, 0.3, 0.3 + 4 * math.pi / A, -0.3, 0.3, np.nan])
    vis = target_visible(ra, d, th, CFG)
    # at the label; at the tolerance (2 range, 3 angle bins); 3 range bins off; 4 angle bins
    # off; the mirrored angle; no label; no angle label.  The gated-out leak never counts.
    assert vis.tolist() == [True, True, False, False, False, False, False]


def test_a_constant_map_shows_nothing():
    ra = np.ones((1, CFG.num_samples, A), np.float32)
    assert not target_visible(ra, np.array([2.0]), np.array([0.0]), CFG)[0]


class _Entry(SimpleNamespace):
    def __len__(self) -> int:
        return len(self.ra)


def _entry(n_frames: int, shown: np.ndarray) -> _Entry:
    """A target cache entry: the reflector at 2 m, 0.2 rad by MOCAP; the map shows it there in
    the frames where ``shown`` is True and at 3.5 m, -0.5 rad in the others."""
    ra = np.where(
        shown[:, None, None],
        _map_with_peak(2.0, 0.2, n_frames),
        _map_with_peak(3.5, -0.5, n_frames),
    )
    truth = {
        "target_distance": np.full(n_frames, 2.0),
        "target_angle": np.full(n_frames, 0.2) + np.linspace(-0.01, 0.01, n_frames),
        "target_distance_valid": np.ones(n_frames, bool),
        "target_angle_valid": np.ones(n_frames, bool),
    }
    return _Entry(
        meta={"tasks": ["target_distance", "target_angle"], "config": CFG.to_dict(), "bag": "b"},
        truth=truth,
        ra=ra,
    )


@pytest.mark.parametrize("rule", ["visible", "all"])
def test_target_heads_leave_out_the_frames_whose_map_does_not_show_the_target(rule, capsys):
    n = 100
    shown = np.arange(n) % 4 != 0  # every fourth frame hides the reflector
    e = _entry(n, shown)
    z = np.random.default_rng(0).normal(size=(n, 8)).astype(np.float32)
    _fit, row = _fit_task("ra", "target_angle", [e], [z], epochs=1, seed=0, train_frames=rule)
    hidden = int(np.count_nonzero(~shown))
    if rule == "visible":
        assert row["n_hidden"] == hidden == 25
        assert row["n_train"] + row["n_val"] + row["n_test"] == n - hidden
        assert "25 frames without a visible target left out" in capsys.readouterr().out
    else:
        assert row["n_hidden"] == 0 and row["n_train"] + row["n_val"] + row["n_test"] == n
    # the wall tasks are never filtered: this entry has none, so no head
    assert _fit_task("ra", "distance", [e], [z], epochs=1, seed=0, train_frames=rule) is None


def test_heads_metadata_records_the_rule():
    enc = SimpleNamespace(latent=8, stored_id="x", config_hash="y")
    e = _entry(10, np.ones(10, bool))
    meta = heads_meta("ra", enc, {}, {}, [e], epochs=1, seed=0, train_frames="visible")
    assert meta["train_frames"]["rule"] == "visible"
    assert meta["train_frames"]["tasks"] == ["target_distance", "target_angle"]
    rule = meta["train_frames"]
    assert (rule["range_tol_bins"], rule["angle_tol_bins"]) == (2, 3)
    meta = heads_meta("ra", enc, {}, {}, [e], epochs=1, seed=0, train_frames="all")
    assert meta["train_frames"]["rule"] == "all" and meta["train_frames"]["tasks"] == []


def test_the_cli_states_the_rule_the_fit_applies():
    """`radar-repr fit-heads --train-frames` keeps literal copies (the CLI imports no numpy):
    its choices and the tolerances in its help are the fit's."""
    import argparse

    from radar_repr_ros.cli import cmd_fit_heads
    from radar_repr_ros.models.fit import TRAIN_FRAMES
    from radar_repr_ros.tasks.visibility import ANGLE_TOL_BINS, RANGE_TOL_BINS

    parser = argparse.ArgumentParser()
    cmd_fit_heads.add_parser(parser.add_subparsers())
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    action = next(a for a in sub.choices["fit-heads"]._actions if a.dest == "train_frames")
    assert tuple(action.choices) == TRAIN_FRAMES and action.default == TRAIN_FRAMES[0]
    assert f"within {RANGE_TOL_BINS} range and {ANGLE_TOL_BINS} angle bins" in " ".join(
        action.help.split()
    )
