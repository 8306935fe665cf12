"""Issue 34 (reliability round 3), the training rows: a recording is known by its ADC messages,
not its path, and the training and evaluation commands never let it play two parts.

* row 10: ``train`` / ``fit-heads`` / ``finetune`` given one recording twice (the same path, a
  symlink, a copy) refuse it in one line naming both paths; a validation bag that is a
  training bag too;
* row 11: ``train`` without validation frames says so and claims no validation MSE;
* row 12: a ``--report-bags`` bag that is a training recording is a warning and is left out
  of the held-out report.

Bags: :func:`helpers.bags.write_small_bag` at a tiny radar config (no simulation)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from helpers.bags import write_small_bag
from helpers.cli import assert_one_line_error, run_cli

from radar_repr_ros.config import RadarConfig

TINY = RadarConfig(num_samples=32, num_chirps=16, num_angle_bins=16)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """``a`` (20 frames) with a copy, a symlink, a second writing of the same frames under
    another name; ``b``, other frames; and a shared cache folder."""
    root = tmp_path_factory.mktemp("identity")
    write_small_bag(root / "a", TINY, n=20, seed=1)
    write_small_bag(root / "rewritten", TINY, n=20, seed=1)
    write_small_bag(root / "b", TINY, n=20, seed=2)
    shutil.copytree(root / "a", root / "copy")
    os.symlink(root / "a", root / "link")
    return {name: root / name for name in ("a", "copy", "link", "rewritten", "b")} | {
        "cache": root / "cache"
    }


def test_a_recording_is_its_adc_messages_whatever_its_path(recordings):
    from radar_repr_ros.bag.identity import check_distinct_recordings, recording_id

    ident = recording_id(recordings["a"])
    for twin in ("copy", "link", "rewritten"):
        assert recording_id(recordings[twin]) == ident, twin
    mcap = next(recordings["a"].glob("*.mcap"))  # the bare .mcap file of the bag
    assert recording_id(mcap) == ident
    assert recording_id(recordings["b"]) != ident
    check_distinct_recordings({"training bag": [recordings["a"], recordings["b"]]})
    with pytest.raises(ValueError, match="is the same recording as training bag"):
        check_distinct_recordings(
            {"training bag": [recordings["a"]], "validation bag": [recordings["link"]]}
        )


@pytest.mark.parametrize("twin", ["a", "link", "copy", "rewritten"])
def test_train_refuses_one_recording_twice(recordings, twin, tmp_path, capsys):
    """Old code: trained on both, and its validation split held frames of the training twin."""
    a, other = recordings["a"], recordings[twin]
    rc, _, err = run_cli(
        capsys,
        "train",
        "rd",
        a,
        other,
        "--out",
        tmp_path / "run",
        "--epochs",
        "1",
        "--quiet",
        "--cache",
        tmp_path / "cache",
    )
    assert_one_line_error(rc, err, f"training bags {a} and {other}", "same recording")
    assert not (tmp_path / "run").exists()  # refused before any work or write


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """Simulated (labelled) wall and two target bags at :data:`TINY`, a copy and a symlink of the
    wall bag, and a tiny encoder + heads pair of that config: inputs the old code accepted, so
    that only the repeated recording can refuse them."""
    from radar_repr_ros.cli.main import main
    from radar_repr_ros.models.testing import tiny_weights

    root = tmp_path_factory.mktemp("labelled")
    cfg = root / "tiny.json"
    cfg.write_text(json.dumps(TINY.to_dict()))
    for name, scenario, seed in (
        ("wall", "wall", 4),
        ("target", "target", 4),
        ("target2", "target", 5),
    ):
        argv = ["simulate", "--scenario", scenario, "--frames", "60", "--seed", str(seed)]
        assert main([*argv, "--config", str(cfg), "--out", str(root / name), "--quiet"]) == 0
    shutil.copytree(root / "wall", root / "wall_copy")
    os.symlink(root / "wall", root / "wall_link")
    encoder, heads = tiny_weights(root / "weights", "rd_ra", TINY)
    return {n: root / n for n in ("wall", "target", "target2", "wall_copy", "wall_link")} | {
        "encoder": encoder,
        "heads": heads,
        "cache": root / "cache",
    }


@pytest.mark.slow
@pytest.mark.parametrize("twin", ["wall_link", "wall_copy"])
def test_fit_heads_refuses_one_recording_twice(labelled, twin, tmp_path, capsys):
    """Old code: fitted (exit 0), and the twin's test segments were the first copy's training
    frames (the outside tester's test RMSE fell from 0.898 to 0.085 m)."""
    a, other = labelled["wall"], labelled[twin]
    out = tmp_path / "heads.safetensors"
    argv = ["fit-heads", "rd_ra", a, labelled["target"], other, "--out", out, "--epochs", "1"]
    argv += ["--encoder", labelled["encoder"], "--quiet", "--cache", labelled["cache"]]
    rc, _, err = run_cli(capsys, *argv)
    assert_one_line_error(rc, err, f"head-fitting bags {a} and {other}", "same recording")
    assert not out.exists()


@pytest.mark.slow
def test_finetune_refuses_a_training_recording_twice_or_as_validation(labelled, tmp_path, capsys):
    """Old code: fine-tuned on the wall recording twice (exit 0).  A symlink of a training bag
    as validation bag it refused already (by path and simulator seed), naming one path only."""
    wall, target, copy, link = (labelled[n] for n in ("wall", "target", "wall_copy", "wall_link"))
    argv = ["finetune", "rd_ra", wall, target, copy, labelled["target2"], "--out", tmp_path / "ft"]
    argv += ["--encoder", labelled["encoder"], "--heads", labelled["heads"], "--max-steps", "2"]
    argv += ["--eval-every", "1", "--cache", labelled["cache"], "--device", "cpu", "--quiet"]
    rc, _, err = run_cli(capsys, *argv)
    assert_one_line_error(rc, err, f"training bags {wall} and {copy}", "same recording")
    rc, _, err = run_cli(capsys, *argv[:4], *argv[5:], "--val-bags", link)
    assert_one_line_error(
        rc, err, f"validation bag {link} is the same recording as training bag {wall}"
    )
    assert not (tmp_path / "ft").exists()


def _train(capsys, recordings, out: Path, *extra):
    return run_cli(
        capsys,
        "train",
        "rd",
        recordings["a"],
        "--out",
        out,
        "--epochs",
        "1",
        "--batch-size",
        "8",
        "--device",
        "cpu",
        "--cache",
        recordings["cache"],
        "--quiet",
        *extra,
    )


@pytest.mark.slow
def test_a_run_without_validation_frames_claims_no_validation_mse(recordings, tmp_path, capsys):
    """20 frames leave no 25-frame validation segment.  Old code: "best validation MSE 4.685e-03"
    (the last training step's error) while metrics.json said ``val_frames: 0``."""
    rc, out, err = _train(capsys, recordings, tmp_path / "run")
    assert rc == 0, err
    assert "no validation frames" in err  # a warning up front
    assert "no validation frames (last epoch kept)" in out
    assert "validation MSE" not in out
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["val_frames"] == 0 and metrics["best_val_mse"] is None
    assert metrics["stop_reason"] == "epochs"  # no early stop on a training error
    rows = (tmp_path / "run" / "metrics.csv").read_text().splitlines()
    assert all(line.endswith(",") for line in rows[1:])  # an empty val_mse column


@pytest.mark.slow
def test_report_bags_that_are_training_recordings_are_not_held_out(recordings, tmp_path, capsys):
    """Old code: the training bag's copy was reported as "held-out maps"."""
    rc, out, err = _train(
        capsys, recordings, tmp_path / "run", "--report-bags", recordings["copy"], recordings["b"]
    )
    assert rc == 0, err
    assert f"--report-bags {recordings['copy']} is the same recording as training bag" in err
    assert "held-out maps (20 frames)" in out  # b only
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["heldout"]["bags"] == [str(recordings["b"])]
    rc, out, err = _train(
        capsys, recordings, tmp_path / "run2", "--report-bags", recordings["rewritten"]
    )
    assert rc == 0, err
    assert "same recording" in err and "held-out" not in out
