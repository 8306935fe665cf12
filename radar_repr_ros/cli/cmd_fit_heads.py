"""``radar-repr fit-heads KIND BAG...``: downstream MLP heads on a frozen encoder's latent mean."""

from __future__ import annotations

import argparse

from radar_repr_ros.cli.main import UserError
from radar_repr_ros.models.paths import KINDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit-heads",
        help="fit the downstream task heads on a frozen encoder",
        description="Encode wall bags (distance, velocity) and target bags (target distance, "
        "angle) with a frozen encoder (latent mean) and fit one MLP (2 x 128) per task on a 5/6 "
        ": 1/6 split of contiguous 5 s segments (seeded). The target heads learn only from frames "
        "whose RA map shows the reflector at its MOCAP cell (--train-frames). Writes "
        "<kind>_heads.safetensors.",
    )
    p.add_argument("kind", choices=KINDS, help="model kind")
    p.add_argument("bags", nargs="+", metavar="BAG", help="head-fitting bags (wall and/or target)")
    p.add_argument("--encoder", default=None, help="encoder weights (default: the shipped one)")
    p.add_argument(
        "--out",
        required=True,
        help="heads weights file to write (.safetensors; an existing file is "
        "refused unless --overwrite)",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace an existing --out file (atomically)"
    )
    p.add_argument(
        "--epochs", type=int, default=500, help="epochs per head (default 500, the paper's)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the split and the init (default 0)"
    )
    # literal copies of models.fit.TRAIN_FRAMES and tasks.visibility's tolerances, so that
    # `radar-repr --help` imports neither torch nor numpy; test/test_visibility.py compares them
    p.add_argument(
        "--train-frames",
        choices=("visible", "all"),
        default="visible",
        help="target-head training frames: 'visible' (default: the RA peak lies within 2 range "
        "and 3 angle bins of the MOCAP target) or 'all' (the paper's: every labelled frame)",
    )
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--cache", default=None, help="preprocessed-data cache dir")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.epochs < 1 or args.seed < 0:
        raise UserError("--epochs must be >= 1 and --seed >= 0")
    import torch

    from radar_repr_ros.models.fit import fit_heads

    if args.threads:
        torch.set_num_threads(args.threads)
    report = fit_heads(
        args.kind,
        args.encoder,
        args.bags,
        args.out,
        epochs=args.epochs,
        seed=args.seed,
        cache_dir=args.cache,
        progress=not args.quiet,
        overwrite=args.overwrite,
        train_frames=args.train_frames,
    )
    print(f"wrote {args.out}: heads for {', '.join(report)}")
    return 0
