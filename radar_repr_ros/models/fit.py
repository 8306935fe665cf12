"""``radar-repr fit-heads``: freeze an encoder, encode head-fitting bags, fit one MLP per task.

Distance and velocity heads come from ``wall`` bags, target distance and angle heads from
``target`` bags (the tasks each bag's scene supports).  Split, network and training:
:mod:`radar_repr_ros.models.heads`.  Frames without a valid ground truth are left out, and with
``train_frames="visible"`` (the default) so are the target frames whose reflector the radar's
map does not show (:mod:`radar_repr_ros.tasks.visibility`): a head fitted on them memorises its
recordings (docs/representation.md).  The split stays the one of all frames, so the paper's
protocol scores the same test segments either way.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from radar_repr_ros.models.heads import (
    SEGMENT_FRAMES,
    TEST_FRACTION,
    VALIDATION_FRACTION,
    HeadSet,
    contiguous_split,
    fit_head,
    validation_split,
)
from radar_repr_ros.tasks.ground_truth import TASKS
from radar_repr_ros.tasks.visibility import (
    ANGLE_TOL_BINS,
    RANGE_TOL_BINS,
    TARGET_TASKS,
    target_visible,
)

#: ``train_frames`` values: "visible" (target heads learn from frames whose reflector the map
#: shows) or "all" (the paper's: every frame with ground truth)
TRAIN_FRAMES = ("visible", "all")


@torch.no_grad()
def encode_entry(encoder, entry, batch_frames: int = 64) -> np.ndarray:
    """Latent means (F, 32) of a cache entry's frames, through the encoder's own preprocessing."""
    from radar_repr_ros.models.inputs import entry_input

    out = []
    for i in range(0, len(entry), batch_frames):
        sl = slice(i, i + batch_frames)
        x = entry_input(encoder.kind, encoder.params, entry, sl)
        out.append(encoder.encode_inputs(x)[0])
    return np.concatenate(out) if out else np.zeros((0, encoder.latent), np.float32)


def _encode_bags(kind: str, enc, bags: Sequence[str], cache_dir: str | None, progress: bool):
    """``(cache entries, latent means per entry)`` of ``bags``, each checked against the
    encoder's config."""
    from tqdm import tqdm

    from radar_repr_ros.models.cache import build_cache
    from radar_repr_ros.models.weights import check_config

    entries = []
    for b in tqdm(bags, desc="cache", unit="bag", disable=not progress):
        e = build_cache(b, cache_dir)
        check_config(enc.meta, entry_config(e), b)
        entries.append(e)
    latents = [
        encode_entry(enc, e)
        for e in tqdm(entries, desc=f"encode {kind}", unit="bag", disable=not progress)
    ]
    return entries, latents


def visible_frames(entry) -> np.ndarray:
    """(F,) bool: the frames of a target bag's cache entry whose RA map shows the reflector at
    its labelled cell."""
    return target_visible(
        np.asarray(entry.ra),
        np.asarray(entry.truth["target_distance"], np.float64),
        np.asarray(entry.truth["target_angle"], np.float64),
        entry_config(entry),
    )


def training_labels(
    entries: Sequence, task: str, train_frames: str = "visible"
) -> tuple[np.ndarray, np.ndarray, int]:
    """``(labels, use, n_labelled)`` of ``task`` over ``entries`` (their frames concatenated):
    labels (F,) float64; ``use`` (F,) bool, the frames a head of ``task`` learns from (a valid,
    finite ground truth and, with ``train_frames`` "visible" for a target task, a map that shows
    the reflector, :func:`visible_frames`); ``n_labelled`` counts them before the visibility
    rule.  The one rule for fit-heads, finetune and the label-efficiency script."""
    y = np.concatenate([np.asarray(e.truth[task], np.float64) for e in entries])
    use = np.concatenate([np.asarray(e.truth[f"{task}_valid"], bool) for e in entries])
    use &= np.isfinite(y)
    n_labelled = int(np.count_nonzero(use))
    if train_frames == "visible" and task in TARGET_TASKS:
        use &= np.concatenate([visible_frames(e) for e in entries])
    return y, use, n_labelled


def _fit_task(
    kind: str,
    task: str,
    entries: list,
    latents: list,
    *,
    epochs: int,
    seed: int,
    train_frames: str = "visible",
):
    """``(fit, report row)`` of the head of ``task`` on the bags that have it (None without one);
    the fit's figures are printed."""
    with_task = [i for i, e in enumerate(entries) if task in e.meta["tasks"]]
    if not with_task:
        return None
    z = np.concatenate([latents[i] for i in with_task])
    y, valid, n_labelled = training_labels([entries[i] for i in with_task], task, train_frames)
    frames = [len(entries[i]) for i in with_task]
    test = contiguous_split(frames, seed=seed)
    val = validation_split(frames, test, seed=seed)
    n_hidden = n_labelled - int(np.count_nonzero(valid))
    n_test = int(np.count_nonzero(test & valid))
    n_train = int(np.count_nonzero(~test & ~val & valid))
    if n_test == 0 or n_train == 0:
        raise ValueError(
            f"{task}: the {SEGMENT_FRAMES}-frame contiguous split leaves {n_train} training "
            f"and {n_test} test frames with ground truth; give at least {2 * SEGMENT_FRAMES} "
            f"frames of {task} bags"
            + (
                f" ({n_hidden} left out because the map does not show the target; "
                "--train-frames all keeps them)"
                if n_hidden
                else ""
            )
        )
    try:
        fr = fit_head(z[valid], y[valid], val[valid], test=test[valid], epochs=epochs, seed=seed)
    except ValueError as exc:  # name the task: the CLI prints this one line
        raise ValueError(f"{task}: {exc}") from None
    row = {
        "train_rmse": fr.train_rmse,
        "val_rmse": fr.val_rmse,
        "n_val": fr.n_val,
        "test_rmse": fr.test_rmse,
        "constant_test_rmse": fr.constant_test_rmse,
        "best_epoch": fr.best_epoch,
        "n_train": fr.n_train,
        "n_test": fr.n_test,
        "n_hidden": n_hidden,  # labelled frames left out: the map does not show the target
        "bags": [Path(entries[i].meta["bag"]).name for i in with_task],
    }
    # the fit's figures are the command's result: printed even with --quiet
    print(
        f"{kind} {task}: test RMSE {fr.test_rmse:.4f} (constant {fr.constant_test_rmse:.4f}), "
        f"validation {fr.val_rmse:.4f}, train {fr.train_rmse:.4f}, {fr.n_train}/{fr.n_val}/"
        f"{fr.n_test} frames, epoch {fr.best_epoch} (chosen on validation)"
        + (f", {n_hidden} frames without a visible target left out" if n_hidden else "")
    )
    return fr, row


def heads_meta(
    kind: str,
    enc,
    fits: dict,
    report: dict,
    entries: list,
    *,
    epochs: int,
    seed: int,
    train_frames: str = "visible",
) -> dict:
    """The metadata stored with the heads: encoder identity, split rule, fit report, bags."""
    from radar_repr_ros.models.weights import code_revision

    return {
        "kind": kind,
        "part": "heads",
        "latent": enc.latent,
        "tasks": list(fits),
        "encoder_id": enc.stored_id,
        "config_hash": enc.config_hash,
        "code_revision": code_revision(),
        "split": {
            "segment_frames": SEGMENT_FRAMES,
            "test_fraction": TEST_FRACTION,
            "validation_fraction": VALIDATION_FRACTION,
            "seed": seed,
            "rule": "contiguous segments per bag, round(n/6) drawn with default_rng([seed, bag])",
            "validation_rule": "round(n/6) of the other segments, default_rng([seed, bag, 1])",
            "selection": "validation",  # the epoch is chosen on validation, never on test
        },
        "train_frames": {
            "rule": train_frames,
            "tasks": list(TARGET_TASKS) if train_frames == "visible" else [],
            "range_tol_bins": RANGE_TOL_BINS,
            "angle_tol_bins": ANGLE_TOL_BINS,
            "text": "target heads learn from frames whose RA peak (0.3-5 m) lies within "
            f"{RANGE_TOL_BINS} range and {ANGLE_TOL_BINS} angle bins of the MOCAP target"
            if train_frames == "visible"
            else "every frame with ground truth (the paper's)",
        },
        "epochs": epochs,
        "fit": report,
        "training": {
            "bags": [Path(e.meta["bag"]).name for e in entries],
            "generators": [e.meta.get("generator") for e in entries],
        },
    }


def fit_heads(
    kind: str,
    encoder_path: str | os.PathLike | None,
    bags: Sequence[str],
    out_path: str | os.PathLike,
    *,
    epochs: int = 500,
    seed: int = 0,
    cache_dir: str | None = None,
    progress: bool = True,
    overwrite: bool = False,
    train_frames: str = "visible",
) -> dict:
    """Fit and save the heads of ``kind``; returns ``{task: {train_rmse, test_rmse,
    constant_test_rmse, n_hidden, ...}}``.

    ``train_frames``: "visible" (default: the target heads learn only from frames whose map
    shows the reflector at its label, :mod:`radar_repr_ros.tasks.visibility`) or "all" (the
    paper's rule).

    ``out_path`` must end in .safetensors and, unless ``overwrite``, not exist (checked before any
    work); it is written atomically.  The heads record the hash of the encoder's stored tensors
    as ``encoder_id`` (:func:`~radar_repr_ros.models.inference.check_heads_match`)."""
    from radar_repr_ros.bag.identity import check_distinct_recordings
    from radar_repr_ros.models.inference import load_encoder
    from radar_repr_ros.models.weights import save_weights
    from radar_repr_ros.outputs import check_output_file

    if train_frames not in TRAIN_FRAMES:
        raise ValueError(f"train_frames must be one of {TRAIN_FRAMES}, got {train_frames!r}")
    out_path = check_output_file(out_path, ".safetensors", overwrite=overwrite)
    # a recording given twice would put its training frames into its twin's test segments
    check_distinct_recordings({"head-fitting bag": bags})
    enc = load_encoder(kind, encoder_path)
    entries, latents = _encode_bags(kind, enc, bags, cache_dir, progress)
    fits, report = {}, {}
    for task in TASKS:
        fitted = _fit_task(
            kind, task, entries, latents, epochs=epochs, seed=seed, train_frames=train_frames
        )
        if fitted is not None:
            fits[task], report[task] = fitted
    if not fits:
        raise ValueError("none of the bags has a task scene (wall or target): no head to fit")
    heads = HeadSet.from_fits(fits, enc.latent)
    meta = heads_meta(
        kind, enc, fits, report, entries, epochs=epochs, seed=seed, train_frames=train_frames
    )
    save_weights(out_path, heads.state_dict(), meta)
    return report


def entry_config(entry):
    from radar_repr_ros.config import RadarConfig

    return RadarConfig.from_dict(entry.meta["config"])
