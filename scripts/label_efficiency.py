#!/usr/bin/env python3
"""Label efficiency: task RMSE on held-out bags against the number of labelled frames.

    python scripts/label_efficiency.py --encoder rd_ra:W/rd_ra_encoder.safetensors \\
        --train-bags HEAD_BAG... --test-bags HELDOUT_BAG... --out DIR

Three rows per task, all scored on every valid frame of the held-out ``--test-bags``:

* **heads on the frozen latent**: the package's task head (``fit_head``: MLP 2 x 128) fitted on
  ``n`` labelled frames drawn at random from ``--train-bags`` (the last sixth of them picks the
  epoch), for each ``n`` of ``--sizes`` and each of ``--seeds`` draws;
* **end to end**: the same encoder architecture with the same head, trained from scratch on the
  same ``n`` labelled maps for ``--e2e-seconds`` (sizes ``--e2e-sizes``, first seed): what the
  labels alone buy without the unsupervised representation;
* **classical**: the radar row (no labels).

``--train-frames visible`` (the default, as ``radar-repr fit-heads``): the target tasks draw
their labelled frames only from frames whose RA map shows the reflector at its label
(:mod:`radar_repr_ros.tasks.visibility`); ``all``: every labelled frame.  The test bags are
always scored on every valid frame.

Prints a table and writes ``label_efficiency.{md,json,png}`` to ``--out``; progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def _parse_encoder(text: str) -> tuple[str, Path]:
    kind, sep, path = text.partition(":")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"--encoder wants KIND:PATH, got {text!r}")
    return kind, Path(path)


def _sizes(text: str) -> list[int]:
    try:
        out = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"sizes like 50,100,200, got {text!r}") from None
    if not out or min(out) < 12:
        raise argparse.ArgumentTypeError(f"sizes must be >= 12 labelled frames, got {text!r}")
    return out


def _log(text: str) -> None:
    print(f"[label_efficiency] {text}", file=sys.stderr, flush=True)


def _frames(entries, encoder, task: str, visible_only: bool = False):
    """(latents (F, L), maps input (F, C, R, A) or None, truth (F,)) of the valid frames;
    ``visible_only``: of a target task, only those whose map shows the reflector."""
    from radar_repr_ros.models.fit import encode_entry, training_labels
    from radar_repr_ros.models.inputs import entry_input
    from radar_repr_ros.rows import MAP_INPUTS

    zs, xs, ys = [], [], []
    for e in entries:
        if f"{task}_valid" not in e.truth:
            continue
        y, valid, _ = training_labels([e], task, "visible" if visible_only else "all")
        if not valid.any():
            continue
        zs.append(encode_entry(encoder, e)[valid])
        ys.append(y[valid])
        if MAP_INPUTS[encoder.kind]:
            xs.append(entry_input(encoder.kind, encoder.params, e, slice(None))[valid])
    if not zs:
        return None
    return np.concatenate(zs), (np.concatenate(xs) if xs else None), np.concatenate(ys)


def _end_to_end(kind, cfg, x_tr, y_tr, x_te, y_te, seconds: float, seed: int) -> float:
    """RMSE on the test maps of encoder + head trained from scratch on (x_tr, y_tr)."""
    import torch

    from radar_repr_ros.models.heads import HeadMLP
    from radar_repr_ros.models.networks import build_encoder

    torch.manual_seed(seed)
    enc, head = build_encoder(kind, cfg), HeadMLP()
    params = list(enc.parameters()) + list(head.parameters())
    opt = torch.optim.Adam(params, lr=1e-3)
    y_mean, y_std = float(y_tr.mean()), float(y_tr.std()) + 1e-9
    xt = torch.from_numpy(np.ascontiguousarray(x_tr, np.float32))
    yt = torch.from_numpy(((y_tr - y_mean) / y_std).astype(np.float32))
    gen = torch.Generator().manual_seed(seed)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        perm = torch.randperm(len(xt), generator=gen)
        for i in range(0, len(perm), 16):
            idx = perm[i : i + 16]
            mean, _std = enc(xt[idx])
            loss = torch.mean((head(mean) - yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            if time.monotonic() >= end:
                break
    with torch.no_grad():
        preds = []
        for i in range(0, len(x_te), 64):
            mean, _ = enc(torch.from_numpy(np.ascontiguousarray(x_te[i : i + 64], np.float32)))
            preds.append(head(mean).double().numpy() * y_std + y_mean)
    pred = np.concatenate(preds)
    return float(np.sqrt(np.mean((pred - y_te) ** 2)))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--encoder", type=_parse_encoder, required=True)
    p.add_argument("--train-bags", nargs="+", type=Path, required=True)
    p.add_argument("--test-bags", nargs="+", type=Path, required=True)
    p.add_argument("--sizes", type=_sizes, default=_sizes("50,100,200,500,1000,2000"))
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--epochs", type=int, default=300)
    p.add_argument("--e2e-sizes", type=_sizes, default=_sizes("100,500"))
    p.add_argument("--e2e-seconds", type=float, default=45.0)
    p.add_argument("--out", type=Path, default=Path("reports/label_efficiency"))
    p.add_argument("--cache", default=None)
    p.add_argument(
        "--train-frames",
        choices=("visible", "all"),
        default="visible",
        help="target-task training frames: visible (default, as fit-heads) or all",
    )
    args = p.parse_args()
    for b in [*args.train_bags, *args.test_bags]:
        if not b.exists():
            p.error(f"no bag at {b}")
    if args.seeds < 1:
        p.error("--seeds must be >= 1")
    import torch

    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.models.cache import build_cache
    from radar_repr_ros.models.heads import fit_head
    from radar_repr_ros.models.inference import load_encoder
    from radar_repr_ros.tasks.evaluate import combine, evaluate_bag
    from radar_repr_ros.tasks.ground_truth import TASK_UNITS, TASKS

    torch.set_num_threads(2)
    kind, path = args.encoder
    encoder = load_encoder(kind, path)
    cfg = RadarConfig.from_dict(encoder.meta["config"])
    _log("caches")
    train_entries = [build_cache(b, args.cache) for b in args.train_bags]
    test_entries = [build_cache(b, args.cache) for b in args.test_bags]
    _log("classical row on the test bags")
    classical = combine([evaluate_bag(b) for b in args.test_bags])["radar"]
    results: dict = {
        "encoder": str(path),
        "kind": kind,
        "train_frames": args.train_frames,
        "train_bags": [b.name for b in args.train_bags],
        "test_bags": [b.name for b in args.test_bags],
        "tasks": {},
    }
    for task in TASKS:
        tr = _frames(train_entries, encoder, task, visible_only=args.train_frames == "visible")
        te = _frames(test_entries, encoder, task)
        if tr is None or te is None:
            continue
        z_tr, x_tr, y_tr = tr
        z_te, x_te, y_te = te
        row: dict = {"classical": classical[task].rmse, "heads": {}, "end_to_end": {}}
        for n in [n for n in args.sizes if n <= len(y_tr)]:
            rmses = []
            for seed in range(args.seeds):
                idx = np.random.default_rng([seed, n]).choice(len(y_tr), size=n, replace=False)
                val = np.zeros(n, bool)
                val[-max(2, n // 6) :] = True  # the last sixth picks the epoch
                fr = fit_head(z_tr[idx], y_tr[idx], val, epochs=args.epochs, seed=seed)
                with torch.no_grad():
                    pred = fr.head(torch.from_numpy(z_te)).double().numpy()
                rmses.append(float(np.sqrt(np.mean((pred - y_te) ** 2))))
            row["heads"][n] = rmses
            _log(f"{task}: {n} labels -> heads RMSE {np.median(rmses):.3f} ({args.seeds} draws)")
        if x_tr is not None:
            for n in [n for n in args.e2e_sizes if n <= len(y_tr)]:
                idx = np.random.default_rng([0, n]).choice(len(y_tr), size=n, replace=False)
                r = _end_to_end(kind, cfg, x_tr[idx], y_tr[idx], x_te, y_te, args.e2e_seconds, 0)
                row["end_to_end"][n] = r
                _log(f"{task}: {n} labels -> end to end RMSE {r:.3f} ({args.e2e_seconds:.0f} s)")
        results["tasks"][task] = row
    args.out.mkdir(parents=True, exist_ok=True)
    lines = [
        f"# Label efficiency ({kind}, {path.name})",
        "",
        "Task RMSE on every valid frame of the held-out bags against the labelled frames used;"
        f" heads: median [min-max] over {args.seeds} draws; end to end: one draw,"
        f" {args.e2e_seconds:.0f} s of training. Target-task training frames: "
        f"{args.train_frames}; {len(args.train_bags)} training bags, "
        f"{len(args.test_bags)} test bags.",
        "",
    ]
    for task, row in results["tasks"].items():
        lines += [f"## {task} [{TASK_UNITS[task]}]: classical {row['classical']:.3f}", ""]
        lines += ["| labelled frames | heads on the latent | end to end |", "|---|---|---|"]
        for n in sorted(set(row["heads"]) | set(row["end_to_end"])):
            h = row["heads"].get(n)
            cell = f"{np.median(h):.3f} [{min(h):.3f}-{max(h):.3f}]" if h else "-"
            e = row["end_to_end"].get(n)
            lines.append(
                f"| {n} | {cell} | {e:.3f} |" if e is not None else f"| {n} | {cell} | - |"
            )
        lines.append("")
    (args.out / "label_efficiency.md").write_text("\n".join(lines))
    (args.out / "label_efficiency.json").write_text(json.dumps(results, indent=1, default=str))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(results["tasks"])
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        row = results["tasks"][task]
        ns = sorted(row["heads"])
        med = [np.median(row["heads"][n]) for n in ns]
        lo = [min(row["heads"][n]) for n in ns]
        hi = [max(row["heads"][n]) for n in ns]
        ax.fill_between(ns, lo, hi, alpha=0.25, color="tab:blue")
        ax.plot(ns, med, "o-", color="tab:blue", label="heads on the latent")
        if row["end_to_end"]:
            ne = sorted(row["end_to_end"])
            ax.plot(
                ne,
                [row["end_to_end"][n] for n in ne],
                "s--",
                color="tab:red",
                label="end to end, same labels",
            )
        ax.axhline(row["classical"], color="k", ls=":", label="classical (no labels)")
        ax.set_xscale("log")
        ax.set_title(f"{task} [{TASK_UNITS[task]}]")
        ax.set_xlabel("labelled frames")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("RMSE on held-out bags")
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "label_efficiency.png", dpi=100)
    print("\n".join(lines))
    print(f"report: {args.out} (label_efficiency.md/.json/.png)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
