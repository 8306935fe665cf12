#!/usr/bin/env python3
"""Held-out recordings with more of them: leave-recordings-out cross-validation of the target
heads against the classical row.

    python scripts/heads_cv.py BAG [BAG ...] [--kind rd_ra] [--encoder FILE] [--folds 5] \\
        [--epochs 500] [--cache DIR] [--json OUT.json] [--png OUT.png]

The held-out protocol of ``radar-repr protocols`` scores the shipped heads on 6 target bags;
that is few recordings for a task whose error comes from a handful of frames.  Here the target
bags (the head-fitting ones: the encoder never saw them, labels or not) are split by recording
into ``--folds`` folds; for each fold, heads are fitted with the shipped recipe
(:func:`radar_repr_ros.models.heads.fit_head`, 500 epochs, the target heads on visible frames
only, :mod:`radar_repr_ros.tasks.visibility`) on the other folds' bags and score every labelled
frame of the fold's own bags.  The classical row scores the same frames.  Prints pooled RMSE,
per-bag wins and a paired bootstrap over recordings (95 % interval of the learned / classical
RMSE ratio) per task; the PNG plots per-bag RMSE, learned against classical.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

TASKS = ("target_distance", "target_angle")


def paired_ratio_ci(
    sse_a: np.ndarray, sse_b: np.ndarray, counts: np.ndarray, n_boot: int = 4000, seed: int = 0
) -> tuple[float, float, float]:
    """(ratio, low, high): pooled RMSE of ``a`` over that of ``b``, and its 95 % percentile
    interval when the recordings are drawn with replacement (the same draw for both rows)."""
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, len(counts), size=(n_boot, len(counts)))
    ratio = np.sqrt(sse_a[draws].sum(1) / sse_b[draws].sum(1))
    lo, hi = np.percentile(ratio, [2.5, 97.5])
    return float(np.sqrt(sse_a.sum() / sse_b.sum())), float(lo), float(hi)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", nargs="+", type=Path)
    parser.add_argument("--kind", default="rd_ra")
    parser.add_argument("--encoder", type=Path, default=None, help="default: the shipped one")
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--epochs", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0, help="fold draw and head init (0)")
    parser.add_argument("--cache", type=Path, default=None, help="preprocessed-data cache dir")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--png", type=Path, default=None)
    args = parser.parse_args()
    missing = [str(b) for b in args.bags if not b.exists()]
    if missing:
        sys.exit(f"heads_cv: no bag at {', '.join(missing)}")
    if not 2 <= args.folds <= len(args.bags):
        sys.exit(f"heads_cv: --folds must lie in 2..{len(args.bags)} (one bag at least per fold)")

    import torch
    from tqdm import tqdm

    from radar_repr_ros.models.cache import build_cache
    from radar_repr_ros.models.fit import encode_entry, visible_frames
    from radar_repr_ros.models.heads import contiguous_split, fit_head
    from radar_repr_ros.models.inference import load_encoder
    from radar_repr_ros.tasks.estimators import ClassicalEstimator
    from radar_repr_ros.tasks.evaluate import evaluate_bag

    encoder = load_encoder(args.kind, args.encoder)
    bags = []
    for path in tqdm(args.bags, desc="encode + classical", unit="bag"):
        entry = build_cache(path, args.cache)
        if not all(t in entry.meta["tasks"] for t in TASKS):
            sys.exit(f"heads_cv: {path} has no target (a target scenario bag?)")
        ev = evaluate_bag(path, estimators=[ClassicalEstimator()])
        for t in TASKS:  # the cache's frames are the evaluation's frames, in the same order
            if not np.allclose(entry.truth[t], ev.truth[t], equal_nan=True, atol=1e-9):
                sys.exit(f"heads_cv: {path}: cache and evaluation disagree on {t} ground truth")
        bags.append(
            {
                "name": path.name,
                "z": encode_entry(encoder, entry),
                "truth": {t: np.asarray(ev.truth[t], np.float64) for t in TASKS},
                "valid": {t: np.asarray(ev.valid[t], bool) for t in TASKS},
                "classical": {t: np.asarray(ev.estimates["radar"][t], np.float64) for t in TASKS},
                "visible": visible_frames(entry),
            }
        )
    order = np.random.default_rng(args.seed).permutation(len(bags))
    folds = np.array_split(order, args.folds)
    learned = {t: [None] * len(bags) for t in TASKS}
    torch.manual_seed(args.seed)
    for held in tqdm(folds, desc="folds", unit="fold"):
        train = [bags[i] for i in order if i not in set(held.tolist())]
        z = np.concatenate([b["z"] for b in train])
        split = contiguous_split([len(b["z"]) for b in train], seed=args.seed)
        for t in TASKS:
            y = np.concatenate([b["truth"][t] for b in train])
            use = np.concatenate([b["valid"][t] & b["visible"] for b in train]) & np.isfinite(y)
            fit = fit_head(z[use], y[use], split[use], epochs=args.epochs, seed=args.seed)
            with torch.no_grad():
                for i in held:
                    zt = torch.from_numpy(np.asarray(bags[i]["z"], np.float32))
                    learned[t][i] = fit.head(zt).double().numpy()
    report = {"bags": [b["name"] for b in bags], "folds": args.folds, "tasks": {}}
    for t in TASKS:
        rows = []
        for i, b in enumerate(bags):
            # frames both rows estimate (a classical miss would otherwise score as no error)
            v = b["valid"][t] & np.isfinite(b["classical"][t]) & np.isfinite(learned[t][i])
            e_l = learned[t][i][v] - b["truth"][t][v]
            e_c = b["classical"][t][v] - b["truth"][t][v]
            rows.append((int(v.sum()), float(np.sum(e_l**2)), float(np.sum(e_c**2))))
        n, sse_l, sse_c = (np.array(c) for c in zip(*rows, strict=True))
        ratio, lo, hi = paired_ratio_ci(sse_l, sse_c, n, seed=args.seed)
        rmse_l, rmse_c = np.sqrt(sse_l / n), np.sqrt(sse_c / n)
        report["tasks"][t] = {
            "rmse_learned": float(np.sqrt(sse_l.sum() / n.sum())),
            "rmse_classical": float(np.sqrt(sse_c.sum() / n.sum())),
            "ratio": ratio,
            "ratio_ci95": [lo, hi],
            "bags_learned_wins": int(np.sum(rmse_l < rmse_c)),
            "per_bag_rmse_learned": rmse_l.tolist(),
            "per_bag_rmse_classical": rmse_c.tolist(),
            "frames": int(n.sum()),
        }
        r = report["tasks"][t]
        print(
            f"{t}: {encoder.name} {r['rmse_learned']:.3f} vs radar {r['rmse_classical']:.3f} "
            f"(x{ratio:.2f}, 95 % interval over recordings x{lo:.2f}-x{hi:.2f}); learned wins "
            f"{r['bags_learned_wins']} of {len(bags)} recordings; median per-bag RMSE "
            f"{np.median(rmse_l):.3f} vs {np.median(rmse_c):.3f}; {r['frames']} frames"
        )
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
    if args.png:
        _plot(args.png, report, encoder.name)
        print(f"wrote {args.png}")
    return 0


def _plot(path: Path, report: dict, row: str) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(TASKS), figsize=(10, 4.5))
    for ax, t in zip(axes, TASKS, strict=True):
        r = report["tasks"][t]
        c, lrn = np.array(r["per_bag_rmse_classical"]), np.array(r["per_bag_rmse_learned"])
        ax.scatter(c, lrn, s=14)
        lim = [min(c.min(), lrn.min()) * 0.8, max(c.max(), lrn.max()) * 1.25]
        ax.plot(lim, lim, "k--", lw=0.8)
        ax.set(xscale="log", yscale="log", xlim=lim, ylim=lim)
        unit = "rad" if t == "target_angle" else "m"
        ax.set_xlabel(f"radar (classical) RMSE per recording ({unit})")
        ax.set_ylabel(f"{row} RMSE per recording ({unit})")
        lo, hi = r["ratio_ci95"]
        ax.set_title(
            f"{t}: pooled x{r['ratio']:.2f} [{lo:.2f}, {hi:.2f}], "
            f"{r['bags_learned_wins']}/{len(c)} below the diagonal",
            fontsize=9,
        )
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(
        f"Leave-recordings-out ({report['folds']} folds): below the diagonal, learned wins"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
