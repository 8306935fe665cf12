"""Table II under both protocols (``radar-repr protocols``): the bootstrap over bags against
numbers derived by hand, the paper's split rebuilt exactly as the heads' fit drew it, and an
end-to-end run on tiny bags whose figures are recomputed here by an independent path."""

import json
import math

import numpy as np
import pytest
from helpers.cli import assert_one_line_error, run_cli

from radar_repr_ros.models.heads import contiguous_split
from radar_repr_ros.tasks import protocols as pr
from radar_repr_ros.tasks.evaluate import BagEvaluation
from radar_repr_ros.tasks.metrics import error_stats


def _ev(name: str, errors: dict[str, np.ndarray], task: str = "distance") -> BagEvaluation:
    n = len(next(iter(errors.values())))
    truth = np.linspace(1.0, 5.0, n)
    return BagEvaluation(
        path=f"/bags/{name}",
        scenario="wall",
        tasks=[task],
        times_s=np.arange(n) * 0.2,
        truth={task: truth},
        valid={task: np.ones(n, bool)},
        estimates={row: {task: truth + e} for row, e in errors.items()},
    )


def test_bootstrap_interval_of_two_bags_spans_their_rmses():
    """Bags of RMSE 1 and 3 with equal frame counts: a resample pools (1, 1), (1, 3) or (3, 3)
    with probabilities 1/4, 1/2, 1/4, giving RMSE 1, sqrt(5) or 3: the 2.5 and 97.5
    percentiles are 1 and 3 exactly."""
    sse = np.array([10 * 1.0**2, 10 * 3.0**2])
    lo, hi = pr.bootstrap_rmse_ci(sse, np.array([10, 10]), n_boot=4000, seed=1)
    assert (lo, hi) == (pytest.approx(1.0), pytest.approx(3.0))
    same = pr.bootstrap_rmse_ci(np.array([4.0, 4.0, 4.0]), np.array([4, 4, 4]))
    assert same == (pytest.approx(1.0), pytest.approx(1.0))
    assert all(math.isnan(v) for v in pr.bootstrap_rmse_ci(np.zeros(2), np.zeros(2)))


def test_summarize_gives_pooled_per_bag_and_median_of_bags():
    a = _ev("a", {"radar": np.full(10, 1.0), "RDVAE": np.full(10, 0.5)})
    b = _ev("b", {"radar": np.full(10, 3.0), "RDVAE": np.full(10, -0.5)})
    c = _ev("c", {"radar": np.full(20, 2.0), "RDVAE": np.full(20, 0.5)})
    res = pr.summarize("heldout", [a, b, c], n_boot=500)
    assert res.per_bag["radar"]["distance"] == {"a": 1.0, "b": 3.0, "c": 2.0}
    assert res.median_of_bags["radar"]["distance"] == 2.0
    # pooled: (10 * 1 + 10 * 9 + 20 * 4) / 40 = 4.5
    assert res.pooled["radar"]["distance"].rmse == pytest.approx(math.sqrt(4.5))
    assert res.pooled["RDVAE"]["distance"].rmse == pytest.approx(0.5)
    lo, hi = res.ci["radar"]["distance"]
    assert 1.0 <= lo < math.sqrt(4.5) < hi <= 3.0
    text = pr.markdown([res])
    assert "x0.24" in text  # 0.5 / sqrt(4.5) = 0.236


def test_comparison_with_the_classical_row_by_hand():
    """Issue 29's four statistics per task, on three bags whose numbers are worked out here:

    a: radar 0.9 x 10, RDVAE 0.5 x 10 (ratio 0.5556, won); b: radar 0.2 x 10, RDVAE 0.4 x 10
    (ratio 2, lost); c: radar 0.1 x 19 plus one gross 3.0, RDVAE 0.3 x 20 (radar's bag RMSE
    sqrt(9.19 / 20) = 0.6779, ratio 0.4426, won).  Pooled: radar sqrt(17.69 / 40) = 0.66502,
    RDVAE sqrt(5.9 / 40) = 0.38406, ratio 0.57752; median of the bag ratios 0.5556; won 2/3.
    Ordinary frames (|error| <= 1 m): radar sqrt(8.69 / 39) = 0.47204 with 1/40 gross, RDVAE
    all 40 frames."""
    a = _ev("a", {"radar": np.full(10, 0.9), "RDVAE": np.full(10, 0.5)})
    b = _ev("b", {"radar": np.full(10, 0.2), "RDVAE": np.full(10, 0.4)})
    c = _ev("c", {"radar": np.r_[np.full(19, 0.1), 3.0], "RDVAE": np.full(20, 0.3)})
    res = pr.summarize("heldout", [a, b, c], n_boot=2000)
    cmp = res.versus["radar"]["RDVAE"]["distance"]
    assert cmp.ratio == pytest.approx(0.57752, abs=1e-5)
    assert cmp.median_ratio == pytest.approx(0.5556, abs=1e-4)
    assert (cmp.won, cmp.bags) == (2, 3)
    assert cmp.reference_ordinary_rmse == pytest.approx(0.47204, abs=1e-5)
    assert cmp.reference_gross_fraction == pytest.approx(1 / 40)
    assert cmp.ordinary_rmse == pytest.approx(0.38406, abs=1e-5) and cmp.gross_fraction == 0.0
    lo, hi = cmp.ci
    assert 0.4425 <= lo < cmp.ratio < hi <= 2.0  # within the bag ratios 0.44257 and 2
    assert "radar" not in res.versus["radar"]  # a row is not compared with itself
    text = pr.markdown([res])
    assert (
        "x0.58 [" in text and "won 2/3" in text and "ordinary 0.384 (0 %) vs 0.472 (2 %)" in text
    )
    payload = res.as_dict()
    assert payload["versus"]["radar"]["RDVAE"]["distance"]["won"] == 2
    assert payload["gross_error"]["distance"] == 1.0


def test_paired_bootstrap_of_bags_with_one_ratio_is_that_ratio():
    """Every bag at ratio 0.5 (any RMSEs): every paired draw pools to 0.5, so the interval is
    (0.5, 0.5); an unpaired resampling of the two rows would spread it."""
    sse = np.array([0.25, 1.0, 4.0]) * 10
    lo, hi = pr.paired_bootstrap_ratio_ci(sse / 4, np.full(3, 10), sse, np.full(3, 10))
    assert (lo, hi) == (pytest.approx(0.5), pytest.approx(0.5))
    nan = pr.paired_bootstrap_ratio_ci(np.zeros(2), np.zeros(2), np.ones(2), np.ones(2))
    assert all(math.isnan(v) for v in nan)


def test_paper_masks_are_the_split_the_heads_were_fitted_with():
    """Per task, the bags that have it, in the metadata's order, split as the fit split them;
    a bag's mask covers its own frames only, in 25-frame segments, about 1/6 of them."""
    meta = {
        "split": {"seed": 3, "segment_frames": 25, "test_fraction": 1 / 6},
        "training": {"bags": ["target_250", "wall_200", "wall_201"]},
    }
    frames = {"target_250": 150, "wall_200": 150, "wall_201": 100}
    tasks_of = {
        "target_250": ["target_distance", "target_angle"],
        "wall_200": ["distance", "velocity"],
        "wall_201": ["distance", "velocity"],
    }
    masks = pr.paper_test_masks(meta, frames, tasks_of, contiguous_split)
    direct = contiguous_split([150, 100], seed=3)  # what fit_heads draws for "distance"
    got = np.concatenate([masks["wall_200"]["distance"], masks["wall_201"]["distance"]])
    np.testing.assert_array_equal(got, direct)
    assert "distance" not in masks["target_250"]
    np.testing.assert_array_equal(
        masks["target_250"]["target_angle"], contiguous_split([150], seed=3)
    )
    m = masks["wall_200"]["distance"]
    assert m.sum() == 25 and np.all(m.reshape(6, 25).all(1) | ~m.reshape(6, 25).any(1))
    with pytest.raises(KeyError, match="wall_201"):
        pr.paper_test_masks(meta, {"target_250": 150, "wall_200": 150}, tasks_of, contiguous_split)


def test_masked_scores_only_the_test_frames():
    ev = _ev("a", {"radar": np.r_[np.full(5, 1.0), np.full(5, 9.0)]})
    mask = np.r_[np.ones(5, bool), np.zeros(5, bool)]
    res = pr.summarize("paper", [pr.masked(ev, {"distance": mask})])
    assert res.pooled["radar"]["distance"].count == 5
    assert res.pooled["radar"]["distance"].rmse == pytest.approx(1.0)
    with pytest.raises(ValueError, match="mask of 3 frames"):
        pr.masked(ev, {"distance": np.ones(3, bool)})


@pytest.mark.parametrize("text,want", [("600-602", [600, 601, 602]), ("7,9", [7, 9]), ("5", [5])])
def test_seed_lists(text, want):
    from radar_repr_ros.cli.cmd_protocols import parse_seeds

    assert parse_seeds(text, "--wall-seeds") == want


@pytest.mark.parametrize("bad", ["6-2", "a-b", "1,1", "-3", ""])
def test_bad_seed_lists_are_one_clear_error(bad, capsys):
    code, _out, err = run_cli(
        capsys, "protocols", "--wall-seeds", bad, "--out", "/nonexistent/x", "--methods", "radar"
    )
    assert_one_line_error(code, err, "--wall-seeds")


def _heads_with_recipes(tmp_path, seeds: dict[str, int], frames: int):
    """Tiny RD weights whose heads record head-fitting bags (as fit_heads does) that this
    simulator can re-make."""
    from radar_repr_ros.models.testing import tiny_weights
    from radar_repr_ros.models.weights import read_weights, save_weights
    from radar_repr_ros.sim.generate import SIM_MODEL_VERSION

    _enc, heads = tiny_weights(tmp_path, "rd")
    tensors, meta = read_weights(heads, kind="rd", part="heads")
    names = [f"head_{sc}_{s}" for sc, s in seeds.items()]
    meta["split"] = {"seed": 0, "segment_frames": 25, "test_fraction": 1 / 6}
    meta["training"] = {
        "bags": names,
        "generators": [
            {
                "scenario": sc,
                "seed": s,
                "frames": frames,
                "realism": "lab",
                "sim_model": SIM_MODEL_VERSION,
            }
            for sc, s in seeds.items()
        ],
    }
    save_weights(heads, tensors, meta)
    return names


@pytest.mark.slow
def test_protocols_end_to_end_on_tiny_bags(tmp_path, capsys):
    """Both protocols on 50-frame bags and a tiny RD model: the paper protocol scores each
    head-fitting bag's one 25-frame test segment; recomputed here from ``evaluate_bag`` and the
    split directly, the classical RMSE matches.  A held-out seed the heads trained on is
    refused."""
    from radar_repr_ros.tasks.evaluate import evaluate_bag

    names = _heads_with_recipes(tmp_path / "w", {"wall": 700, "target": 750}, frames=50)
    argv = [
        "protocols",
        "--out",
        str(tmp_path / "rep"),
        "--bags-dir",
        str(tmp_path / "bags"),
        "--weights-dir",
        str(tmp_path / "w"),
        "--methods",
        "radar,RDVAE",
        "--frames",
        "50",
        "--bootstrap",
        "200",
        "--quiet",
    ]
    code, out, err = run_cli(capsys, *argv, *["--wall-seeds", "700", "--target-seeds", "760"])
    assert code == 2 and "held-out seed 700 was used to train RDVAE heads" in err
    code, out, err = run_cli(capsys, *argv, *["--wall-seeds", "701", "--target-seeds", "751"])
    assert code == 0, err
    report = json.loads((tmp_path / "rep" / "protocols.json").read_text())
    paper, heldout = report["protocols"]
    assert paper["name"] == "paper" and sorted(paper["bags"]) == sorted(names)
    assert heldout["bags"] == ["wall_701", "target_751"]
    for name, task in ((names[0], "distance"), (names[1], "target_angle")):
        ev = evaluate_bag(tmp_path / "bags" / "paper" / name)
        test = contiguous_split([len(ev.times_s)], seed=0)
        assert test.sum() == 25
        want = error_stats(ev.estimates["radar"][task], ev.truth[task], ev.valid[task] & test)
        got = paper["rows"]["radar"][task]
        assert got["count"] == want.count and got["rmse"] == pytest.approx(want.rmse, rel=1e-9)
    assert (tmp_path / "rep" / "protocols.png").stat().st_size > 10_000
    assert "held-out recordings" in (tmp_path / "rep" / "protocols.md").read_text()
    # the calibrated classical row (a bench recording, calibrated) and every row against both
    # reference rows, in both protocols, on the same frames
    assert report["calibration"].endswith("calibration.json")
    cal = json.loads((tmp_path / "rep" / "calibration.json").read_text())
    assert abs(cal["range_bias_m"] - 0.04) < 0.005  # the lab board's 40 mm
    for proto in (paper, heldout):
        assert set(proto["rows"]) == {"radar", "radar+cal", "RDVAE"}
        assert set(proto["versus"]) == {"radar", "radar+cal"}
        assert set(proto["versus"]["radar"]) == {"radar+cal", "RDVAE"}
        won = proto["versus"]["radar+cal"]["RDVAE"]["target_angle"]
        assert won["bags"] >= 1 and 0 <= won["won"] <= won["bags"]


def test_seed_ranges_over_the_budget_are_refused_before_any_list_is_made():
    """Issue 34 row 14: ``--wall-seeds 800-100000000`` listed 1e8 seeds (11.4 GB RSS after
    60 s).  The count is checked before ``range`` is expanded; the limit is in --help."""
    from radar_repr_ros.cli.cmd_protocols import MAX_SEEDS, parse_seeds
    from radar_repr_ros.cli.main import UserError

    assert len(parse_seeds(f"1-{MAX_SEEDS}", "--wall-seeds")) == MAX_SEEDS
    for text in ("0-1000000", f"1-{MAX_SEEDS},{MAX_SEEDS + 1}", "800-100000000000000000000"):
        with pytest.raises(UserError, match=f"at most {MAX_SEEDS} per option"):
            parse_seeds(text, "--wall-seeds")


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--wall-seeds", "800-100000000"], ["--wall-seeds", "more than 100 seeds"]),
        (["--frames", "100000"], ["--frames", "at most 3000"]),
        (["--bootstrap", "1000000000"], ["--bootstrap", "100 to 100000"]),
        (
            ["--wall-seeds", "800-899", "--target-seeds", "900-999", "--frames", "1000"],
            ["200 held-out bags of 1000 frames", "more than 24000 frames"],
        ),
    ],
)
def test_work_over_the_budget_is_one_line_before_any_work(extra, words, tmp_path, capsys):
    """``--methods nope`` would be refused next: the budget is checked before the rows, the
    bags and every allocation (old code: the seed list first, or the unknown row)."""
    argv = ["protocols", "--out", tmp_path / "rep", "--bags-dir", tmp_path / "bags"]
    code, _out, err = run_cli(capsys, *argv, "--methods", "nope", *extra)
    assert_one_line_error(code, err, *words)
    assert not (tmp_path / "bags").exists()
    assert "--wall-seeds A-B" in run_cli(capsys, "protocols", "--help")[1]


def test_protocols_refuse_a_held_out_bag_that_is_a_paper_bag_or_comes_twice(tmp_path):
    """The protocols' bags by content: a held-out bag that is a head-fitting bag (a copy), or
    two held-out bags of one recording, are refused; two rows may share their paper bags."""
    import shutil

    from helpers.bags import write_small_bag

    from radar_repr_ros.cli.cmd_protocols import _check_recordings
    from radar_repr_ros.cli.main import UserError

    for name, seed in (("p1", 1), ("p2", 2), ("h1", 3)):
        write_small_bag(tmp_path / name, n=2, seed=seed)
    shutil.copytree(tmp_path / "p1", tmp_path / "h_copy")
    paper = [tmp_path / "p1", tmp_path / "p2"]
    metas = {row: {"training": {"bags": ["p1", "p2"]}} for row in ("RDVAE", "RAVAE")}
    _check_recordings(paper, metas, [tmp_path / "h1"])
    with pytest.raises(UserError, match="held-out bag .*h_copy is the same recording as RDVAE"):
        _check_recordings(paper, metas, [tmp_path / "h1", tmp_path / "h_copy"])
    with pytest.raises(UserError, match="held-out bags .*h1 and .*h1 are the same recording"):
        _check_recordings([], {}, [tmp_path / "h1", tmp_path / "h1"])
    # a row whose own bags repeat a recording, though another row saw that recording first
    shutil.copytree(tmp_path / "p1", tmp_path / "p1_copy")
    metas["RAVAE"]["training"]["bags"] = ["p1", "p1_copy"]
    with pytest.raises(UserError, match="RAVAE paper-protocol bags .*p1 and .*p1_copy are"):
        _check_recordings([*paper, tmp_path / "p1_copy"], metas, [tmp_path / "h1"])
