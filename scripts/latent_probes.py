#!/usr/bin/env python3
"""Is the information in the latent?  Probes of each encoder's latent on held-out recordings.

    python scripts/latent_probes.py --encoder rd_ra:W/rd_ra_encoder.safetensors \\
        --encoder rd:W/rd_encoder.safetensors --train-bags LABELLED... --test-bags HELD_OUT... \\
        [--json OUT.json] [--md OUT.md] [--png OUT.png] [--cache DIR]

Per encoder and task, each probe is fitted on every labelled frame of ``--train-bags`` (the
heads' bags) and scored (RMSE) on every frame of ``--test-bags`` (bags no encoder or head saw):

* ``linear``: least squares on the 32 standardised latent means (ridge 1e-3);
* ``knn``: the mean label of the 5 nearest training latents (standardised, Euclidean);
* ``keypoint``: no fitting at all, for encoders trained with ``--keypoints``: the first
  keypoint read from the latent with the radar's own bin sizes (range bin x range resolution;
  (angle bin - A/2) x pi / A), for the tasks a position answers (distance, target distance,
  target angle).

Beside them the classical row (``radar``, the paper's peak pickers on the same frames' maps)
and predicting the training mean (``constant``).  numpy only, no torch training.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

TASKS = ("distance", "velocity", "target_distance", "target_angle")
POSITION_TASKS = ("distance", "target_distance", "target_angle")


def _parse_encoder(text: str) -> tuple[str, Path]:
    kind, sep, path = text.partition(":")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"--encoder wants KIND:PATH, got {text!r}")
    return kind, Path(path)


def _valid(entry, task) -> tuple[np.ndarray, np.ndarray]:
    """(labels, mask of the frames with ground truth) of ``task`` in a cache entry."""
    y = np.asarray(entry.truth[task], np.float64)
    return y, np.asarray(entry.truth[f"{task}_valid"], bool) & np.isfinite(y)


def _labelled(entries, latents, task):
    """(latents, labels) of the frames of ``entries`` that have ``task``'s ground truth."""
    zs, ys = [], []
    for e, z in zip(entries, latents, strict=True):
        if task not in e.meta["tasks"]:
            continue
        y, ok = _valid(e, task)
        zs.append(z[ok])
        ys.append(y[ok])
    if not zs:
        return np.zeros((0, latents[0].shape[1])), np.zeros(0)
    return np.concatenate(zs), np.concatenate(ys)


def _rmse(pred: np.ndarray, y: np.ndarray) -> float:
    return float(np.sqrt(np.mean((pred - y) ** 2))) if len(y) else math.nan


def linear_probe(z_tr, y_tr, z_te, ridge: float = 1e-3) -> np.ndarray:
    mu, sd = z_tr.mean(0), z_tr.std(0) + 1e-9
    a = np.c_[(z_tr - mu) / sd, np.ones(len(z_tr))]
    w = np.linalg.solve(a.T @ a + ridge * len(a) * np.eye(a.shape[1]), a.T @ y_tr)
    return np.c_[(z_te - mu) / sd, np.ones(len(z_te))] @ w


def knn_probe(z_tr, y_tr, z_te, k: int = 5) -> np.ndarray:
    mu, sd = z_tr.mean(0), z_tr.std(0) + 1e-9
    a, b = (z_tr - mu) / sd, (z_te - mu) / sd
    d2 = (b * b).sum(1)[:, None] - 2 * b @ a.T + (a * a).sum(1)[None, :]
    nearest = np.argpartition(d2, k, axis=1)[:, :k]
    return y_tr[nearest].mean(1)


def keypoint_readout(z: np.ndarray, task: str, keypoints: int, config) -> np.ndarray:
    """The first keypoint of latent means ``z`` as a range (m) or an angle (rad), with the
    classical row's bin conventions (radar_repr_ros.tasks.baselines.target_peak)."""
    from radar_repr_ros.models.peaks import keypoint_cells

    cells = keypoint_cells(z, keypoints, (config.num_samples, config.num_angle_bins))
    if task in ("distance", "target_distance"):
        return cells[:, 0] * config.range_resolution_m
    a_bins = config.num_angle_bins
    return (cells[:, 1] - a_bins // 2) * math.pi / a_bins


def classical(entries, task, config) -> tuple[np.ndarray, np.ndarray]:
    """(estimates, labels) of the classical row on ``entries``' cached (scaled) maps: the peak
    pickers are monotonic in the map values, so the scaling does not move their peaks."""
    from radar_repr_ros.tasks.baselines import classical_baselines

    preds, ys = [], []
    for e in entries:
        if task not in e.meta["tasks"]:
            continue
        y, ok = _valid(e, task)
        est = classical_baselines(config, rd_maps=np.asarray(e.rd), ra_maps=np.asarray(e.ra))
        preds.append(np.asarray(est[task], np.float64)[ok])
        ys.append(y[ok])
    return np.concatenate(preds), np.concatenate(ys)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--encoder", action="append", type=_parse_encoder, required=True)
    parser.add_argument("--train-bags", nargs="+", type=Path, required=True)
    parser.add_argument("--test-bags", nargs="+", type=Path, required=True)
    parser.add_argument("--cache", default=None, help="cache folder (RADAR_REPR_CACHE)")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--md", type=Path, default=None)
    parser.add_argument("--png", type=Path, default=None)
    args = parser.parse_args()
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.models import load_encoder
    from radar_repr_ros.models.cache import build_cache
    from radar_repr_ros.models.fit import encode_entry

    for b in [*args.train_bags, *args.test_bags]:
        if not b.exists():
            sys.exit(f"latent_probes: no bag at {b}")
    print("[latent_probes] caching the bags", file=sys.stderr, flush=True)
    train = [build_cache(b, args.cache) for b in args.train_bags]
    test = [build_cache(b, args.cache) for b in args.test_bags]
    config = RadarConfig.from_dict(train[0].meta["config"])
    results: dict = {"classical": {}, "encoders": {}}
    for task in TASKS:
        p, y = classical(test, task, config)
        results["classical"][task] = {"radar": _rmse(p, y), "frames": len(y)}
    for kind, path in args.encoder:
        enc = load_encoder(kind, path)
        k = int(enc.meta.get("architecture", {}).get("keypoints", 0))
        print(f"[latent_probes] encode with {kind} {path}", file=sys.stderr, flush=True)
        z_train = [encode_entry(enc, e) for e in train]
        z_test = [encode_entry(enc, e) for e in test]
        row = {}
        for task in TASKS:
            z_tr, y_tr = _labelled(train, z_train, task)
            z_te, y_te = _labelled(test, z_test, task)
            if not len(y_tr) or not len(y_te):
                continue
            fig = {
                "constant": _rmse(np.full(len(y_te), y_tr.mean()), y_te),
                "linear": _rmse(linear_probe(z_tr, y_tr, z_te), y_te),
                "knn": _rmse(knn_probe(z_tr, y_tr, z_te), y_te),
            }
            if k and task in POSITION_TASKS:
                fig["keypoint"] = _rmse(keypoint_readout(z_te, task, k, config), y_te)
            row[task] = fig
        label = f"{kind} ({path.parent.name})"
        results["encoders"][label] = {"kind": kind, "keypoints": k, "tasks": row}
    lines = ["| latent | probe | " + " | ".join(TASKS) + " |", "|---|---|" + "---|" * len(TASKS)]
    lines.append(
        "| classical row | radar | "
        + " | ".join(f"{results['classical'][t]['radar']:.3f}" for t in TASKS)
        + " |"
    )
    for label, r in results["encoders"].items():
        for probe in ("constant", "linear", "knn", "keypoint"):
            cells = [r["tasks"].get(t, {}).get(probe) for t in TASKS]
            if all(c is None for c in cells):
                continue
            lines.append(
                f"| {label} | {probe} | "
                + " | ".join("" if c is None else f"{c:.3f}" for c in cells)
                + " |"
            )
    table = "\n".join(lines)
    print(table)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    if args.md:
        args.md.write_text(
            "RMSE on the held-out frames (distance, target distance: m; velocity: m/s; target "
            "angle: rad)\n\n" + table + "\n"
        )
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig_, axes = plt.subplots(1, len(TASKS), figsize=(4.2 * len(TASKS), 4.0))
        labels = list(results["encoders"])
        probes = ("linear", "knn", "keypoint")
        for ax, task in zip(axes, TASKS, strict=True):
            for j, probe in enumerate(probes):
                vals = [
                    results["encoders"][lab]["tasks"].get(task, {}).get(probe) for lab in labels
                ]
                xs = [i + (j - 1) * 0.27 for i in range(len(labels))]
                ax.bar(
                    [x for x, v in zip(xs, vals, strict=True) if v is not None],
                    [v for v in vals if v is not None],
                    width=0.27,
                    label=probe,
                )
            ax.axhline(results["classical"][task]["radar"], color="k", ls="--", label="classical")
            ax.set_xticks(range(len(labels)), [lab.split(" ")[0] for lab in labels], rotation=30)
            ax.set_title(task, fontsize=10)
        axes[0].set_ylabel("held-out RMSE")
        axes[0].legend(fontsize=8)
        fig_.tight_layout()
        fig_.savefig(args.png, dpi=100)
        print(f"[latent_probes] {args.png}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
