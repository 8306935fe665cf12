#!/usr/bin/env python3
"""Does each VAE keep the corner reflector?  Reconstruction peak figures on target bags.

    python scripts/peak_hits.py BAG [BAG ...] --vae rd_ra:DIR/rd_ra_vae.safetensors \\
        --vae rd_ra:OTHER/rd_ra_vae.safetensors [--json OUT.json] [--png OUT.png]

For every frame: the RA map's largest cell beyond the 0.3 m gate, in the input and in the
VAE's reconstruction from the posterior mean; a hit when they lie within 1 range bin and 2
angle bins (radar_repr_ros.models.peaks).  Prints the hit rate, the input and reconstruction
at the input's peak, and the floor, per VAE; the PNG shows a frame's input and reconstructions.
Needs the full VAE (``<kind>_vae.safetensors`` from ``radar-repr train``), with an RA decoder.
For a VAE with keypoints (``radar-repr train --keypoints K``) it also scores the latent itself:
the share of frames whose first keypoint, read from the latent mean, lies within the same
tolerance of the input's peak.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np


def _parse_vae(text: str) -> tuple[str, Path]:
    kind, sep, path = text.partition(":")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"--vae wants KIND:PATH, got {text!r}")
    return kind, Path(path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bags", nargs="+", type=Path)
    parser.add_argument("--vae", action="append", type=_parse_vae, required=True)
    parser.add_argument("--gate", type=float, default=0.3, help="range gate, m (0.3)")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--png", type=Path, default=None)
    parser.add_argument("--cache", default=None, help="cache folder (RADAR_REPR_CACHE)")
    args = parser.parse_args()
    import torch

    from radar_repr_ros.models.cache import build_cache
    from radar_repr_ros.models.inference import load_vae
    from radar_repr_ros.models.inputs import entry_input
    from radar_repr_ros.models.peaks import keypoint_cells, peak_cells, peak_figures
    from radar_repr_ros.tasks.visibility import cells_within

    for b in args.bags:
        if not b.exists():
            sys.exit(f"peak_hits: no bag at {b}")
    entries = []
    for b in args.bags:
        print(f"[peak_hits] cache {b.name}", file=sys.stderr, flush=True)
        entries.append(build_cache(b, args.cache))
    truth = np.concatenate([np.asarray(e.ra, np.float32) for e in entries])
    results, examples = {}, {}
    for kind, path in args.vae:
        net, meta = load_vae(kind, path)
        if "ra" not in net.decoders:
            sys.exit(f"peak_hits: the {kind} VAE {path} has no RA decoder")
        from radar_repr_ros.config import RadarConfig

        cfg = RadarConfig.from_dict(meta["config"])
        first_bin = math.ceil(args.gate / cfg.range_resolution_m)
        recons, means = [], []
        with torch.no_grad():
            for e in entries:
                for i in range(0, len(e), 32):
                    sl = slice(i, i + 32)
                    x = entry_input(kind, meta["preprocessing"], e, sl)
                    out, mean, _s = net(torch.from_numpy(np.ascontiguousarray(x)), sample=False)
                    recons.append(out["ra"][:, 0].numpy())
                    means.append(mean.numpy())
        rec = np.concatenate(recons)
        label = f"{kind} {path.parent.name}"
        fig = peak_figures(truth, rec, first_bin)
        g = meta.get("training", {}).get("peak_weight", 0.0)
        k = int(meta.get("architecture", {}).get("keypoints", 0))
        results[label] = {**fig.as_dict(), "peak_weight": g, "keypoints": k, "path": str(path)}
        if k:
            cells = keypoint_cells(np.concatenate(means), k, truth.shape[1:])
            hit = cells_within(cells, peak_cells(truth, first_bin))
            results[label]["latent_keypoint_hit_rate"] = float(hit.mean())
            print(
                f"{label}: the latent's first keypoint is on the input's peak in {hit.mean():.1%}"
            )
        examples[label] = rec[len(rec) // 2]
        print(
            f"{label} (peak weight {g}): hits {fig.hit_rate:.1%} of {fig.frames} frames; at the "
            f"input's peak: input {fig.peak_input:.2f}, reconstruction {fig.peak_recon:.2f}; "
            f"floor {fig.floor:.2f}"
        )
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    if args.png:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        n = 1 + len(examples)
        fig_, axes = plt.subplots(1, n, figsize=(3.6 * n, 4.2))
        panels = [("input (middle frame)", truth[len(truth) // 2])] + [
            (f"{k}\nhits {results[k]['hit_rate']:.0%}", v) for k, v in examples.items()
        ]
        for ax, (title, img) in zip(axes, panels, strict=True):
            ax.imshow(img, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="viridis")
            ax.set_title(title, fontsize=9)
            ax.set_xlabel("angle bin")
        axes[0].set_ylabel("range bin")
        fig_.tight_layout()
        fig_.savefig(args.png, dpi=100)
        print(f"[peak_hits] {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
