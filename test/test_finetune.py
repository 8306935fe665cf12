"""``radar-repr finetune``, the "+FT" row: encoder and heads trained together, on tiny bags."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from radar_repr_ros.cli.main import main
from radar_repr_ros.config import RadarConfig
from radar_repr_ros.models import LearnedEstimator, load_encoder, load_heads
from radar_repr_ros.models.cache import build_cache
from radar_repr_ros.models.finetune import TARGET_TASKS, WALL_TASKS, _pool
from radar_repr_ros.models.fit import visible_frames
from radar_repr_ros.models.heads import contiguous_split
from radar_repr_ros.models.testing import tiny_weights
from radar_repr_ros.models.weights import read_weights

TINY = RadarConfig(num_samples=32, num_chirps=16, num_angle_bins=16)
pytestmark = pytest.mark.slow  # six tiny bags simulated, then fine-tuned


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("finetune")
    cfg = root / "tiny.json"
    cfg.write_text(json.dumps(TINY.to_dict()))
    out = {}
    for name, scenario, seed in (
        ("wall_a", "wall", 4),
        ("wall_b", "wall", 5),
        ("target_a", "target", 4),
        ("target_b", "target", 5),
        ("val_wall", "wall", 6),
        ("val_target", "target", 6),
    ):
        out[name] = root / name
        argv = ["simulate", "--scenario", scenario, "--frames", "60", "--seed", str(seed)]
        argv += ["--config", str(cfg), "--out", str(out[name]), "--quiet"]
        assert main(argv) == 0
    out["cache"] = root / "cache"
    return out


def _train(bags) -> list[str]:
    return [str(bags[n]) for n in ("wall_a", "wall_b", "target_a", "target_b")]


def test_the_pools_keep_the_split_and_the_visibility_rule(bags):
    """Fine-tuning trains where the heads train: the same contiguous test segments stay out,
    and the target labels count only where the map shows the reflector."""
    enc_path, _ = tiny_weights(bags["cache"].parent / "w0", "rd_ra", TINY)
    params = load_encoder("rd_ra", enc_path, config=TINY).params
    entries = [build_cache(b, bags["cache"]) for b in _train(bags)]
    target = _pool("rd_ra", params, entries, TARGET_TASKS, seed=0, hold_out=False)
    targets = entries[2:]
    np.testing.assert_array_equal(target.test, contiguous_split([60, 60], seed=0))
    visible = np.concatenate([visible_frames(e) for e in targets])
    assert 0 < visible.sum() < len(visible)  # both kinds of frame are there
    for t in TARGET_TASKS:
        np.testing.assert_array_equal(np.isfinite(target.y[t]), visible)
    wall = _pool("rd_ra", params, entries, WALL_TASKS, seed=0)
    assert set(wall.y) == set(WALL_TASKS) and len(wall.x) == 120
    assert wall.val.sum() == 60  # one of the two wall recordings validates, whole
    assert not target.val.any()


def test_finetune_writes_a_plus_ft_pair_that_beats_its_start_on_validation(bags, tmp_path):
    enc_path, heads_path = tiny_weights(tmp_path / "start", "rd_ra", TINY)
    out = tmp_path / "ft"
    argv = ["finetune", "rd_ra", *_train(bags), "--val-bags", str(bags["val_wall"])]
    argv += [str(bags["val_target"]), "--encoder", str(enc_path), "--heads", str(heads_path)]
    argv += ["--out", str(out), "--max-steps", "60", "--eval-every", "10", "--patience", "6"]
    argv += ["--cache", str(bags["cache"]), "--device", "cpu", "--quiet"]
    assert main(argv) == 0
    enc = load_encoder("rd_ra", out / "rd_ra_encoder.safetensors", config=TINY)
    heads = load_heads("rd_ra", out / "rd_ra_heads.safetensors")
    row = LearnedEstimator(enc, heads)  # the heads name the tuned encoder's id
    assert row.name == "RD+RAVAE+FT" and enc.meta["finetuned"] and heads.meta["finetuned"]
    tuned = enc.meta["finetune"]
    assert tuned["bags"] == ["wall_a", "wall_b", "target_a", "target_b"]
    assert tuned["validation_bags"] == ["val_wall", "val_target"]
    assert tuned["from_encoder"] == load_encoder("rd_ra", enc_path, config=TINY).stored_id
    # random starting heads: a working joint training lowers the validation loss
    assert tuned["val_loss_best"] < 0.9 * tuned["val_loss_start"], tuned
    assert tuned["best_step"] > 0
    start, _ = read_weights(enc_path, kind="rd_ra", part="encoder")
    now, _ = read_weights(out / "rd_ra_encoder.safetensors", kind="rd_ra", part="encoder")
    assert any(not torch.equal(start[k], now[k]) for k in start)  # the encoder moved too
    # the heads' metadata is the paper protocol's: same split rule, the training bags
    assert heads.meta["split"]["seed"] == 0
    assert heads.meta["training"]["bags"] == tuned["bags"]
    # a second run into the same folder is refused, naming --overwrite
    assert main(argv) == 2


def test_finetune_refuses_bad_arguments_and_a_missing_half(bags, tmp_path, capsys):
    assert (
        main(["finetune", "rd_ra", str(bags["wall_a"]), "--out", str(tmp_path), "--minutes", "0"])
        == 2
    )
    assert "--minutes" in capsys.readouterr().err
    enc_path, heads_path = tiny_weights(tmp_path / "start", "rd_ra", TINY)
    argv = ["finetune", "rd_ra", str(bags["wall_a"]), str(bags["wall_b"]), "--encoder"]
    argv += [str(enc_path), "--heads", str(heads_path), "--out", str(tmp_path / "ft")]
    argv += ["--cache", str(bags["cache"]), "--quiet"]
    assert main(argv) == 2
    assert "needs wall bags (distance, velocity) and target bags" in capsys.readouterr().err
    assert not (tmp_path / "ft" / "rd_ra_encoder.safetensors").exists()


def test_protocols_reads_the_plus_ft_row_only_from_a_fine_tuned_folder(tmp_path):
    from radar_repr_ros.cli.cmd_evaluate import build_estimators
    from radar_repr_ros.cli.main import UserError

    tiny_weights(tmp_path / "plain", "rd_ra", TINY)
    with pytest.raises(UserError, match="is not fine-tuned"):
        build_estimators("radar", None, 0.3, ft_dir=str(tmp_path / "plain"))
    with pytest.raises(UserError, match="holds no <kind>_encoder"):
        build_estimators("radar", None, 0.3, ft_dir=str(tmp_path / "empty"))


class _Entry:
    def __init__(self, name: str, tasks, scenario: str, seed: int) -> None:
        self.meta = {
            "bag": f"/bags/{name}",
            "tasks": list(tasks),
            "generator": {"scenario": scenario, "seed": seed},
        }


def _entries():
    return [
        _Entry("w1", WALL_TASKS, "wall", 1),
        _Entry("t1", TARGET_TASKS, "target", 2),
        _Entry("w2", WALL_TASKS, "wall", 3),
        _Entry("t2", TARGET_TASKS, "target", 4),
    ]


def test_the_split_must_be_the_starting_heads_and_validation_apart_from_training():
    """The review's findings: another bag order or seed moves the test segments onto frames
    the starting heads trained on; a validation bag that is a training bag validates nothing;
    validation frames never include the paper protocol's test segments."""
    from radar_repr_ros.models.finetune import (
        _check_disjoint,
        _check_split_of,
        _Pool,
        validation_frames,
    )

    meta = {"training": {"bags": ["t1", "t2", "w1", "w2"]}, "split": {"seed": 0}}
    _check_split_of(meta, _entries(), seed=0)  # halves in the same order: the heads' order
    _check_split_of({}, _entries(), seed=0)  # heads that record no bags: not checked
    swapped = [_entries()[i] for i in (2, 1, 0, 3)]  # w2 before w1
    with pytest.raises(ValueError, match="each half in the same order, and --seed 0"):
        _check_split_of(meta, swapped, seed=0)
    with pytest.raises(ValueError, match="--seed 0"):
        _check_split_of(meta, _entries(), seed=1)
    with pytest.raises(ValueError, match="same bags"):
        _check_split_of(meta, _entries()[:3], seed=0)
    _check_disjoint(_entries(), [_Entry("v", WALL_TASKS, "wall", 9)])
    for clash in (_Entry("w1", WALL_TASKS, "wall", 9), _Entry("copy", WALL_TASKS, "wall", 3)):
        with pytest.raises(ValueError, match="is also a training bag"):
            _check_disjoint(_entries(), [clash])
    test = np.array([True, False, False, True, False])
    pool = _Pool(np.zeros((5, 1)), {}, test, np.array([True, True, False, True, False]))
    assert validation_frames(pool).tolist() == [1]


def test_the_time_budget_holds_the_steps_and_the_evaluations(bags, tmp_path, monkeypatch):
    """Issue 34 row 13: ``--minutes 0.2`` trained 1.2 minutes, because the budget was looked at
    only after an evaluation (every ``eval_every`` steps).  A fake clock that moves only while a
    loss is computed (0.5 s per loss: a step is two, each evaluation here two) gives a 12 s
    budget exactly: 10 steps fit with the starting and the final evaluation."""
    from radar_repr_ros.models import finetune as ft

    now = [0.0]
    real_loss = ft._loss

    def slow_loss(*args, **kwargs):
        now[0] += 0.5
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(ft, "_loss", slow_loss)
    monkeypatch.setattr(ft, "_clock", lambda: now[0], raising=False)
    enc_path, heads_path = tiny_weights(tmp_path / "start", "rd_ra", TINY)
    result = ft.finetune(
        "rd_ra",
        enc_path,
        heads_path,
        _train(bags),
        tmp_path / "ft",
        minutes=0.2,
        max_steps=300,
        eval_every=100,
        patience=100,
        cache_dir=str(bags["cache"]),
        device="cpu",
        progress=False,
        val_bags=[str(bags["val_wall"]), str(bags["val_target"])],
    )
    summary = result["summary"]
    assert summary["stop_reason"] == "time budget of 0.2 min"
    assert summary["steps"] == 10  # old: 100 or more (it read the real clock, at evaluations)
    assert now[0] == pytest.approx(12.0)  # every loss of the run, the final evaluation's too
    assert summary["wall_minutes"] <= 0.2 * 1.1
    assert summary["best_step"] in (0, 10)  # the last steps were scored, not thrown away


def test_a_tiny_budget_holds_on_the_real_clock(bags, tmp_path, monkeypatch):
    """Row 13 on the real clock: each loss takes at least 25 ms (a sleep on top of the tiny
    network), so a step takes 50 ms or more and 120 steps at least 6 s.  A 3 s budget (0.05
    min) stops within it; the old code looked at the clock only after an evaluation, every
    ``eval_every`` = 120 steps here, and trained 6 s or more.  The tolerance (1.5 x) is for a
    loaded 2-core CI machine, where one step can take longer than the one before it."""
    import time

    from radar_repr_ros.models import finetune as ft

    real_loss = ft._loss

    def slow_loss(*args, **kwargs):
        time.sleep(0.025)
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(ft, "_loss", slow_loss)
    enc_path, heads_path = tiny_weights(tmp_path / "start", "rd_ra", TINY)
    minutes = 0.05
    t0 = time.monotonic()
    result = ft.finetune(
        "rd_ra",
        enc_path,
        heads_path,
        _train(bags),
        tmp_path / "ft",
        minutes=minutes,
        max_steps=120,
        eval_every=120,
        patience=100,
        cache_dir=str(bags["cache"]),
        device="cpu",
        progress=False,
        val_bags=[str(bags["val_wall"]), str(bags["val_target"])],
    )
    summary = result["summary"]
    assert summary["stop_reason"] == f"time budget of {minutes:g} min"  # old: max_steps
    assert 0.5 * minutes <= summary["wall_minutes"] <= 1.5 * minutes, summary  # old: >= 6 s
    assert time.monotonic() - t0 > summary["wall_minutes"] * 60  # it is the training's time
