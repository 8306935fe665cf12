"""Regressions of an outside reliability review of the model tools and the evaluation report.

1. ``train --resume`` loads ``checkpoint.pt`` with ``weights_only=True``: a planted pickle never
   runs, and any bad checkpoint is one line naming the file; the checkpoint is saved atomically.
   The cache's ``np.load`` keeps ``allow_pickle=False`` and names a bad entry.
2. ``fit-heads`` / ``export-onnx`` / ``train`` refuse an existing output without ``--overwrite``,
   check the suffix, and replace atomically.
3. ``evaluate``: distinct plot names for bags sharing a folder name, a file count that is true, a
   reused ``--out`` without the previous run's plots, and a warning + ``pose_gap_frames`` for
   frames without a MOCAP pose.
4. ``check_heads_match``: heads against the hash of the encoder's stored tensors (float16
   encoders: against the float32 encoder they were rounded from).

Tiny radar config and 6-frame bags: every test runs in a few seconds."""

from __future__ import annotations

import json
import os
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers.cli import assert_one_line_error, run_cli

from radar_repr_ros.config import RadarConfig

TINY = RadarConfig(num_samples=32, num_chirps=16, num_angle_bins=16)


class _PlantedCommand:
    """Unpickling this runs a shell command: what a malicious file would carry."""

    def __init__(self, command: str) -> None:
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


def _touch_command(marker: Path) -> _PlantedCommand:
    return _PlantedCommand(f"touch {shlex.quote(str(marker))}")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Tiny-config aisles and wall bags (6 frames), a 50-frame wall bag (two head-split segments),
    a shared cache folder and one finished rd training run (its checkpoint is copied by tests)."""
    root = tmp_path_factory.mktemp("model_tools")
    cfg = root / "tiny.json"
    cfg.write_text(json.dumps(TINY.to_dict()))
    paths = {"root": root, "cache": root / "cache"}
    for name, scenario, frames in (
        ("aisles", "aisles", 6),
        ("wall", "wall", 6),
        ("wall50", "wall", 50),
    ):
        paths[name] = root / name
        from radar_repr_ros.cli.main import main

        assert (
            main(
                [
                    "simulate",
                    "--scenario",
                    scenario,
                    "--frames",
                    str(frames),
                    "--seed",
                    "5",
                    "--config",
                    str(cfg),
                    "--out",
                    str(paths[name]),
                    "--quiet",
                ]
            )
            == 0
        )
    paths["run"] = root / "run"
    from radar_repr_ros.models.train import TrainOptions, train_vae

    train_vae(
        "rd",
        [paths["aisles"]],
        paths["run"],
        TrainOptions(epochs=1, batch_size=4, progress=False),
        cache_dir=paths["cache"],
    )
    return paths


def _train(capsys, tiny, out, *extra, kind="rd"):
    return run_cli(
        capsys,
        "train",
        kind,
        tiny["aisles"],
        "--out",
        out,
        "--epochs",
        "1",
        "--batch-size",
        "4",
        "--device",
        "cpu",
        "--cache",
        tiny["cache"],
        "--quiet",
        *extra,
    )


def _checkpoint_folder(tmp_path: Path, payload=None, data: bytes | None = None) -> Path:
    out = tmp_path / "resume"
    out.mkdir()
    if data is not None:
        (out / "checkpoint.pt").write_bytes(data)
    else:
        torch.save(payload, out / "checkpoint.pt")
    return out


# --- 1. checkpoints: weights_only, one line, atomic ----------------------------------------------


def test_resume_never_runs_the_code_of_a_planted_checkpoint(tiny, tmp_path, capsys):
    """Old code: torch.load(weights_only=False) ran the command (the marker appeared), then
    crashed."""
    marker = tmp_path / "marker"
    out = _checkpoint_folder(tmp_path, {"model": _touch_command(marker), "kind": "rd"})
    rc, _, err = _train(capsys, tiny, out, "--resume")
    assert not marker.exists(), "unpickling the checkpoint ran its command"
    assert_one_line_error(rc, err, str(out / "checkpoint.pt"), "posix.system", "could run code")


def _real_checkpoint(tiny) -> dict:
    return torch.load(tiny["run"] / "checkpoint.pt", weights_only=True)


@pytest.mark.parametrize(
    "case, words",
    [
        ("missing keys", ["keys", "missing"]),  # old: RuntimeError traceback from load_state_dict
        ("a list", ["holds a list"]),  # old: TypeError traceback
        ("truncated", ["refused"]),  # old: RuntimeError traceback (zip archive)
        ("random bytes", ["refused", "not a torch checkpoint"]),  # old: UnpicklingError traceback
        ("another kind", ["kind 'rd', not 'ra'"]),  # old: RuntimeError traceback (shapes)
        ("wrong shapes", ["does not fit this model"]),  # old: RuntimeError traceback
    ],
)
def test_a_bad_checkpoint_is_one_line_naming_the_file(tiny, tmp_path, capsys, case, words):
    real = (tiny["run"] / "checkpoint.pt").read_bytes()
    kind = "rd"
    if case == "missing keys":
        out = _checkpoint_folder(tmp_path, {"model": {}, "kind": "rd"})
    elif case == "a list":
        out = _checkpoint_folder(tmp_path, [1, 2, 3])
    elif case == "truncated":
        out = _checkpoint_folder(tmp_path, data=real[: len(real) // 2])
    elif case == "random bytes":
        out = _checkpoint_folder(tmp_path, data=np.random.default_rng(0).bytes(4096))
    elif case == "another kind":
        out, kind = _checkpoint_folder(tmp_path, data=real), "ra"
    else:
        ck = _real_checkpoint(tiny)
        name = next(iter(ck["model"]))
        ck["model"][name] = torch.zeros(3)
        out = _checkpoint_folder(tmp_path, ck)
    rc, _, err = _train(capsys, tiny, out, "--resume", kind=kind)
    assert_one_line_error(rc, err, str(out / "checkpoint.pt"), *words)


def test_the_checkpoint_holds_plain_data_and_an_interrupted_save_keeps_the_previous_one(
    tiny, tmp_path, monkeypatch
):
    """Old code: torch.save wrote straight onto checkpoint.pt, so the interrupted save left it
    partial."""
    from radar_repr_ros.models.train import TrainOptions, train_vae

    out = tmp_path / "run"
    shutil.copytree(tiny["run"], out)
    before = (out / "checkpoint.pt").read_bytes()
    ck = torch.load(
        out / "checkpoint.pt", weights_only=True
    )  # rows, GECO, RNG, optimizer: all plain
    assert ck["kind"] == "rd" and isinstance(ck["rows"], list) and ck["rng"].dtype == torch.uint8
    real_save = torch.save

    def interrupted_save(obj, f, *args, **kwargs):
        Path(f).write_bytes(b"half a checkpoint")
        raise KeyboardInterrupt

    monkeypatch.setattr(torch, "save", interrupted_save)
    with pytest.raises(KeyboardInterrupt):
        train_vae(
            "rd",
            [tiny["aisles"]],
            out,
            TrainOptions(epochs=2, batch_size=4, progress=False, resume=True),
            cache_dir=tiny["cache"],
        )
    monkeypatch.setattr(torch, "save", real_save)
    assert (out / "checkpoint.pt").read_bytes() == before
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], (
        "a temporary file was left behind"
    )


def test_a_cache_entry_holding_a_pickle_is_refused_naming_the_entry(tiny, tmp_path):
    """Audit of np.load: allow_pickle stays False (nothing runs); old code's error did not name
    the entry."""
    from radar_repr_ros.models.cache import build_cache

    cache = tmp_path / "cache"
    entry = build_cache(tiny["wall"], cache)
    marker = tmp_path / "marker"
    np.savez(entry.root / "truth.npz", distance=np.array([_touch_command(marker)], dtype=object))
    with pytest.raises(ValueError, match="cache entry .* is unreadable") as info:
        build_cache(tiny["wall"], cache)
    assert str(entry.root) in str(info.value) and "delete it" in str(info.value)
    assert not marker.exists()


# --- 2. outputs: refused without --overwrite, suffix checked, replaced atomically ----------------


@pytest.mark.parametrize(
    "name, exists, words",
    [
        ("heads.safetensors", True, ["exists", "--overwrite"]),  # old: replaced it silently
        ("heads.bin", True, [".safetensors"]),  # old: replaced a file of any suffix
        ("heads", False, [".safetensors"]),
    ],
)
def test_fit_heads_refuses_an_existing_or_misnamed_out(
    tiny, tmp_path, capsys, name, exists, words
):
    from radar_repr_ros.models.testing import tiny_weights

    enc, _ = tiny_weights(tmp_path / "w", "rd", TINY)
    out = tmp_path / name
    if exists:
        out.write_bytes(b"keep")
    rc, _, err = run_cli(
        capsys,
        "fit-heads",
        "rd",
        tiny["wall50"],
        "--encoder",
        enc,
        "--out",
        out,
        "--epochs",
        "2",
        "--cache",
        tiny["cache"],
        "--quiet",
    )
    assert_one_line_error(rc, err, str(out), *words)
    assert (out.read_bytes() == b"keep") if exists else not out.exists()


def test_fit_heads_overwrite_replaces_the_file_and_records_the_stored_encoder(
    tiny, tmp_path, capsys
):
    """Old code: no --overwrite option (argparse error, exit 2)."""
    from radar_repr_ros.models import load_encoder, load_heads
    from radar_repr_ros.models.testing import tiny_weights

    enc_path, _ = tiny_weights(tmp_path / "w", "rd", TINY, fp16=True)
    out = tmp_path / "heads.safetensors"
    out.write_bytes(b"old heads")
    rc, _, err = run_cli(
        capsys,
        "fit-heads",
        "rd",
        tiny["wall50"],
        "--encoder",
        enc_path,
        "--out",
        out,
        "--epochs",
        "2",
        "--cache",
        tiny["cache"],
        "--quiet",
        "--overwrite",
    )
    assert rc == 0, err
    heads, enc = load_heads("rd", out), load_encoder("rd", enc_path)
    # fitted on the float16 tensors themselves (now also the file's weights_id), not their source
    assert heads.encoder_id == enc.stored_id == enc.weights_id != enc.rounded_from
    assert sorted(p.name for p in tmp_path.iterdir()) == ["heads.safetensors", "w"]


@pytest.mark.parametrize(
    "name, exists, words",
    [
        ("enc.onnx", True, ["exists", "--overwrite"]),  # old: replaced it silently
        ("enc.txt", False, [".onnx"]),  # old: wrote ONNX under any name
    ],
)
def test_export_onnx_refuses_an_existing_or_misnamed_out(tmp_path, capsys, name, exists, words):
    from radar_repr_ros.models.testing import tiny_weights

    enc, _ = tiny_weights(tmp_path / "w", "rd", TINY)
    out = tmp_path / name
    if exists:
        out.write_bytes(b"keep")
    rc, _, err = run_cli(capsys, "export-onnx", "rd", "--encoder", enc, "--out", out)
    assert_one_line_error(rc, err, str(out), *words)
    assert (out.read_bytes() == b"keep") if exists else not out.exists()


@pytest.mark.parametrize("what", ["/dev/null", "folder", "fifo"])
def test_weights_that_exist_but_are_no_file_say_what_is_wrong(tmp_path, capsys, what):
    """Issue 34 row 22: ``--encoder /dev/null`` (or ``weights:=/dev/null``) said "does not
    exist"; it exists and is not a weights file.  A FIFO is never opened (it would block).
    Before: "does not exist" in the line, the word "not a regular file" missing."""
    path = {"/dev/null": Path("/dev/null"), "folder": tmp_path, "fifo": tmp_path / "pipe"}[what]
    if what == "fifo":
        os.mkfifo(path)
    out = tmp_path / "enc.onnx"
    rc, _, err = run_cli(capsys, "export-onnx", "rd", "--encoder", path, "--out", out)
    line = assert_one_line_error(rc, err, str(path), "not a regular file")
    assert "does not exist" not in line and not out.exists()
    from radar_repr_ros.models import WeightsError
    from radar_repr_ros.models.encoder_runtime import load_onnx_encoder

    with pytest.raises(WeightsError, match="is not an ONNX file \\(not a regular file\\)"):
        load_onnx_encoder("rd", path)


def test_export_onnx_overwrite_is_atomic(tmp_path, capsys, monkeypatch):
    """Old code: no --overwrite; and the export wrote straight onto --out (a failure left it
    partial)."""
    from radar_repr_ros.models.testing import tiny_weights

    enc, _ = tiny_weights(tmp_path / "w", "rd", TINY)
    out = tmp_path / "enc.onnx"
    out.write_bytes(b"previous export")
    real_export = torch.onnx.export

    def failing_export(model, args, f, *a, **kw):
        Path(f).write_bytes(b"half a graph")
        raise OSError("disk full")

    monkeypatch.setattr(torch.onnx, "export", failing_export)
    rc, _, err = run_cli(
        capsys, "export-onnx", "rd", "--encoder", enc, "--out", out, "--overwrite"
    )
    assert_one_line_error(rc, err, "disk full")
    assert out.read_bytes() == b"previous export"
    monkeypatch.setattr(torch.onnx, "export", real_export)
    rc, _, err = run_cli(
        capsys, "export-onnx", "rd", "--encoder", enc, "--out", out, "--overwrite"
    )
    assert rc == 0, err
    assert out.read_bytes()[:8] != b"previous" and out.stat().st_size > 10_000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["enc.onnx", "w"]


def test_train_refuses_a_previous_run_without_resume_or_overwrite(tiny, tmp_path, capsys):
    """Old code: trained over the previous run and replaced its files without a word."""
    out = tmp_path / "run"
    shutil.copytree(tiny["run"], out)
    before = (out / "rd_encoder.safetensors").read_bytes()
    rc, _, err = _train(capsys, tiny, out)
    assert_one_line_error(rc, err, str(out), "previous training run", "--resume", "--overwrite")
    assert (out / "rd_encoder.safetensors").read_bytes() == before
    rc, _, err = _train(capsys, tiny, out, "--resume", "--overwrite")
    assert_one_line_error(rc, err, "--resume", "--overwrite")


def test_train_overwrite_replaces_the_previous_run(tiny, tmp_path, capsys):
    """Old code: no --overwrite option; the other kind's stale weights stayed next to the new
    run."""
    out = tmp_path / "run"
    shutil.copytree(tiny["run"], out)
    (out / "ra_encoder.safetensors").write_bytes(b"an older run of another kind")
    (out / "notes.txt").write_text("not the tool's")
    rc, _, err = _train(capsys, tiny, out, "--overwrite")
    assert rc == 0, err
    assert not (out / "ra_encoder.safetensors").exists() and (out / "notes.txt").exists()
    assert torch.load(out / "checkpoint.pt", weights_only=True)["step"] >= 1


# --- 3. evaluate's report ------------------------------------------------------------------------


def _evaluate(capsys, out, *bags):
    return run_cli(capsys, "evaluate", *bags, "--out", out, "--methods", "radar", "--quiet")


def _report_count(stdout: str) -> int:
    line = next(line for line in stdout.splitlines() if line.startswith("report: "))
    return int(line.split("(")[1].split()[0])


@pytest.mark.compile
def test_two_bags_of_the_same_name_get_their_own_plots_and_a_true_count(tiny, tmp_path, capsys):
    """Old code: d1/B and d2/B wrote the same 5 PNGs twice and printed 14 files where 9 existed."""
    bags = [tmp_path / d / "B" for d in ("d1", "d2")]
    for bag in bags:
        shutil.copytree(tiny["wall"], bag)
    out = tmp_path / "rep"
    rc, stdout, err = _evaluate(capsys, out, *bags)
    assert rc == 0, err
    names = sorted(p.name for p in out.iterdir())
    manifest = json.loads((out / "results.json").read_text())["files"]
    assert _report_count(stdout) == len(names) == len(manifest) == 14 and sorted(manifest) == names
    assert {
        "d1_B_maps.png",
        "d2_B_maps.png",
        "d1_B_distance_trace.png",
        "d2_B_distance_trace.png",
    } <= set(names)


@pytest.mark.compile
def test_a_reused_out_keeps_no_plot_of_the_previous_run(tiny, tmp_path, capsys):
    """Old code: the first bag's plots stayed next to the second run's results.json."""
    other = tmp_path / "other"
    shutil.copytree(tiny["wall"], other)
    out = tmp_path / "rep"
    assert _evaluate(capsys, out, tiny["wall"])[0] == 0
    (out / "notes.txt").write_text("the user's, not the report's")
    rc, stdout, err = _evaluate(capsys, out, other)
    assert rc == 0, err
    names = sorted(p.name for p in out.iterdir())
    assert not [n for n in names if n.startswith("wall_")], names
    manifest = json.loads((out / "results.json").read_text())["files"]
    assert sorted(manifest + ["notes.txt"]) == names and _report_count(stdout) == len(manifest)


@pytest.mark.compile
def test_frames_after_the_last_mocap_pose_are_a_warning_and_counted(
    tiny, tmp_path, capsys, monkeypatch
):
    """Old code: the 2 frames after the MOCAP's end were excluded without a word, and no count."""
    from radar_repr_ros.bag.reader import RadarBagReader

    with RadarBagReader(tiny["wall"]) as r:
        stamps = [s for s, _ in r.iter_frames(complex_=False)]
        pose_ns, pos, quat = r.read_poses()
        half_burst_ns = int(r.config.active_frame_time_s / 2 * 1e9)
    end = (
        stamps[3] + half_burst_ns + 20_000_000
    )  # poses stop 20 ms after frame 3's evaluation time
    keep = pose_ns <= end
    monkeypatch.setattr(
        RadarBagReader, "read_poses", lambda self: (pose_ns[keep], pos[keep], quat[keep])
    )
    out = tmp_path / "rep"
    rc, _, err = _evaluate(capsys, out, tiny["wall"])
    assert rc == 0, err
    warnings = [line for line in err.splitlines() if line.startswith("radar-repr: warning: ")]
    assert len(warnings) == 1, err
    assert (
        str(tiny["wall"]) in warnings[0]
        and "2 of 6 frames" in warnings[0]
        and "after the last pose" in warnings[0]
    )
    assert json.loads((out / "results.json").read_text())["pose_gap_frames"] == 2


# --- 4. heads against the encoder's stored tensors -----------------------------------------------


def _edited_encoder(src: Path, dst: Path, **meta_changes) -> Path:
    """A copy of an encoder file with its metadata changed (tensors as stored, dtype field
    kept)."""
    from safetensors.torch import save_file

    from radar_repr_ros.models.weights import META_KEY, read_weights

    tensors, meta = read_weights(src)
    save_file(
        {k: v.contiguous() for k, v in tensors.items()},
        str(dst),
        metadata={META_KEY: json.dumps({**meta, **meta_changes}, sort_keys=True)},
    )
    return dst


def test_heads_are_checked_against_the_stored_tensors_not_the_metadata_id(tmp_path):
    """Old code: compared the metadata ids only, so an encoder claiming the heads' id passed."""
    from radar_repr_ros.models import (
        LearnedEstimator,
        WeightsError,
        check_heads_match,
        load_encoder,
        load_heads,
    )
    from radar_repr_ros.models.testing import tiny_weights

    enc0, heads0 = tiny_weights(tmp_path / "a", "rd", TINY, seed=0)
    enc1, _ = tiny_weights(tmp_path / "b", "rd", TINY, seed=1)
    heads = load_heads("rd", heads0)
    check_heads_match(load_encoder("rd", enc0), heads)
    with pytest.raises(WeightsError, match="were fitted on encoder"):
        check_heads_match(load_encoder("rd", enc1), heads)
    claimed = _edited_encoder(enc1, tmp_path / "claimed.safetensors", weights_id=heads.encoder_id)
    with pytest.raises(WeightsError, match="hash to"):
        LearnedEstimator(load_encoder("rd", claimed), heads)
    # a float32 file calling itself float16 (whose weights_id the check would then trust as
    # lineage)
    forged = _edited_encoder(
        enc1, tmp_path / "forged.safetensors", weights_id=heads.encoder_id, dtype="float16"
    )
    with pytest.raises(WeightsError, match="not float16 values"):
        load_encoder("rd", forged)


def test_a_float16_encoder_matches_the_heads_of_its_float32_source(tmp_path):
    from radar_repr_ros.models import check_heads_match, load_encoder, load_heads
    from radar_repr_ros.models.paths import available_kinds
    from radar_repr_ros.models.testing import tiny_weights

    enc16, heads = tiny_weights(tmp_path, "ra", TINY, fp16=True)
    enc = load_encoder("ra", enc16)
    # weights_id is the true hash of the stored float16 tensors; the lineage is rounded_from
    assert enc.stored_dtype == "float16" and enc.stored_id == enc.weights_id
    assert enc.rounded_from == load_heads("ra", heads).encoder_id != enc.weights_id
    check_heads_match(enc, load_heads("ra", heads))
    for kind in available_kinds():  # the shipped set: fp16 encoders, heads fitted on fp32
        shipped = load_encoder(kind)
        assert shipped.stored_dtype == "float16" and shipped.stored_id == shipped.weights_id
        assert shipped.rounded_from and shipped.rounded_from != shipped.weights_id
        check_heads_match(shipped, load_heads(kind))
