#!/usr/bin/env python3
"""Where the target-angle error comes from: visible and hidden frames, per row, per bag.

    python scripts/target_angle_budget.py BAG [BAG ...] [--kind rd_ra] [--weights-dir DIR] \\
        [--json OUT.json] [--png OUT.png]

For every frame of the target bags: the classical row's and a learned row's target-angle error
against MOCAP, and whether the frame is *visible* by the heads' training rule
(:func:`radar_repr_ros.tasks.visibility.target_visible`: the RA map's gated peak lies within 2
range and 3 angle bins of the labelled cell; here it reads the labels only to sort the errors,
never to estimate).  Prints, per bag and pooled, the RMSE on visible and on hidden frames, the
share of the squared error that hidden frames carry, and the mean error (bias) on visible frames;
the PNG plots each row's error against the true angle, visible and hidden frames apart.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def _rmse(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if len(x) else float("nan")


def _summary(err: dict[str, np.ndarray], visible: np.ndarray) -> dict:
    out = {"frames": int(len(visible)), "visible_share": float(visible.mean())}
    for row, e in err.items():
        sse = float(np.sum(e**2))
        out[row] = {
            "rmse": _rmse(e),
            "rmse_visible": _rmse(e[visible]),
            "rmse_hidden": _rmse(e[~visible]),
            "hidden_share_of_sse": float(np.sum(e[~visible] ** 2) / sse) if sse else 0.0,
            "bias_visible": float(np.mean(e[visible])) if visible.any() else float("nan"),
        }
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", nargs="+", type=Path)
    parser.add_argument("--kind", default="rd_ra", help="learned row's model kind (rd_ra)")
    parser.add_argument("--weights-dir", type=Path, default=None, help="default: shipped")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--png", type=Path, default=None)
    args = parser.parse_args()
    missing = [str(b) for b in args.bags if not b.exists()]
    if missing:
        sys.exit(f"target_angle_budget: no bag at {', '.join(missing)}")

    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.dsp import RadarDSP
    from radar_repr_ros.models import LearnedEstimator, load_encoder, load_heads
    from radar_repr_ros.models.paths import weights_path
    from radar_repr_ros.tasks.estimators import ClassicalEstimator
    from radar_repr_ros.tasks.evaluate import evaluate_bag, iter_batches
    from radar_repr_ros.tasks.visibility import target_visible

    learned = LearnedEstimator(
        load_encoder(args.kind, weights_path(args.kind, "encoder", args.weights_dir)),
        load_heads(args.kind, weights_path(args.kind, "heads", args.weights_dir)),
    )
    per_bag, pooled = {}, {"err": {}, "visible": [], "truth": []}
    for bag in args.bags:
        ev = evaluate_bag(bag, estimators=[ClassicalEstimator(), learned])
        if "target_angle" not in ev.tasks:
            sys.exit(f"target_angle_budget: {bag} has no target (a target scenario bag?)")
        # the RA maps of the same frames, from the DSP the estimators ran on
        with RadarBagReader(bag) as reader:
            dsp = RadarDSP(reader.config)
            ra = np.concatenate([dsp.maps(cubes)[1] for _, _, cubes in iter_batches(reader, 16)])
        valid = ev.valid["target_angle"] & ev.valid["target_distance"]
        if len(ra) != len(valid):
            sys.exit(f"target_angle_budget: {bag}: {len(ra)} maps for {len(valid)} frames")
        visible = target_visible(
            ra, ev.truth["target_distance"], ev.truth["target_angle"], ev.config
        )[valid]
        truth = ev.truth["target_angle"][valid]
        err = {m: ev.estimates[m]["target_angle"][valid] - truth for m in ev.estimates}
        per_bag[bag.name] = _summary(err, visible)
        for m, e in err.items():
            pooled["err"].setdefault(m, []).append(e)
        pooled["visible"].append(visible)
        pooled["truth"].append(truth)
        print(_line(bag.name, per_bag[bag.name]), flush=True)
    err = {m: np.concatenate(v) for m, v in pooled["err"].items()}
    visible = np.concatenate(pooled["visible"])
    truth = np.concatenate(pooled["truth"])
    total = _summary(err, visible)
    print(_line("pooled", total))
    if args.json:
        args.json.write_text(json.dumps({"bags": per_bag, "pooled": total}, indent=2))
    if args.png:
        _plot(args.png, err, visible, truth)
        print(f"wrote {args.png}")
    return 0


def _line(name: str, s: dict) -> str:
    rows = [k for k in s if isinstance(s[k], dict)]
    parts = [f"{name}: {s['frames']} frames, {100 * s['visible_share']:.0f} % visible"]
    for r in rows:
        d = s[r]
        parts.append(
            f"{r} RMSE {d['rmse']:.3f} (visible {d['rmse_visible']:.3f}, hidden "
            f"{d['rmse_hidden']:.3f}, hidden {100 * d['hidden_share_of_sse']:.0f} % of the "
            f"squared error, visible bias {d['bias_visible']:+.3f})"
        )
    return " | ".join(parts)


def _plot(path: Path, err: dict, visible: np.ndarray, truth: np.ndarray) -> None:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(err), figsize=(5.5 * len(err), 4.2), sharey=True)
    for ax, (row, e) in zip(np.atleast_1d(axes), err.items(), strict=True):
        ax.scatter(truth[visible], e[visible], s=6, alpha=0.6, label="visible")
        ax.scatter(truth[~visible], e[~visible], s=6, alpha=0.6, label="hidden")
        ax.axhline(0, color="k", lw=0.6)
        ax.set_title(
            f"{row}: RMSE {_rmse(e):.3f} rad (visible {_rmse(e[visible]):.3f}, "
            f"hidden {_rmse(e[~visible]):.3f})",
            fontsize=9,
        )
        ax.set_xlabel("true target angle (rad, + left)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    np.atleast_1d(axes)[0].set_ylabel("estimate - truth (rad)")
    fig.suptitle("Target angle on held-out bags: visible (RA peak at the reflector) vs hidden")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
