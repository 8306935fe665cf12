"""``radar-repr finetune KIND BAG... --out DIR``: the "+FT" row, encoder and heads trained
together on labelled bags (:mod:`radar_repr_ros.models.finetune`)."""

from __future__ import annotations

import argparse

from radar_repr_ros.cli.main import UserError
from radar_repr_ros.models.paths import KINDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "finetune",
        help='fine-tune encoder + heads together on labelled bags (the "+FT" ceiling row)',
        description="Start from an encoder and the heads fitted on it (default: the shipped "
        "pair) and train both jointly on labelled wall and target bags, with the heads' split "
        "(contiguous 5/6 : 1/6 per bag) and visibility rule; keep the state with the lowest test "
        "loss. Departs from the paper's frozen unsupervised encoder: its row is '<row>+FT' and "
        "never replaces the unsupervised one. Writes DIR/<kind>_encoder.safetensors and "
        "DIR/<kind>_heads.safetensors (float32); radar-repr protocols --ft-dir DIR scores them.",
    )
    p.add_argument("kind", choices=KINDS, help="model kind")
    p.add_argument("bags", nargs="+", metavar="BAG", help="labelled wall and target bags")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the two files")
    p.add_argument("--encoder", default=None, help="starting encoder (default: shipped)")
    p.add_argument("--heads", default=None, help="starting heads, fitted on --encoder")
    p.add_argument(
        "--val-bags",
        nargs="+",
        default=(),
        metavar="BAG",
        help="labelled wall and target bags of other seeds that choose the kept state (default: "
        "one recording in five of BAG..., held out of training)",
    )
    p.add_argument(
        "--minutes",
        type=float,
        default=8.0,
        help="time budget of the training, its validation losses included (default 8)",
    )
    p.add_argument("--max-steps", type=int, default=100_000, help="step limit (100000)")
    p.add_argument("--batch-size", type=int, default=16, help="frames per half per step (16)")
    p.add_argument("--lr", type=float, default=1e-4, help="encoder learning rate (1e-4)")
    p.add_argument("--eval-every", type=int, default=100, help="steps between test losses")
    p.add_argument("--patience", type=int, default=10, help="evaluations without improvement")
    p.add_argument("--seed", type=int, default=0, help="split and sampling seed (0)")
    p.add_argument("--device", default="auto", choices=("cpu", "cuda", "auto"))
    p.add_argument("--threads", type=int, default=None, help="torch threads")
    p.add_argument("--cache", default=None, help="preprocessed-data cache dir")
    p.add_argument("--overwrite", action="store_true", help="replace existing files in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run, out_folder="out")


def run(args: argparse.Namespace) -> int:
    if args.minutes <= 0 or args.max_steps < 1 or args.batch_size < 1 or args.eval_every < 1:
        raise UserError("--minutes, --max-steps, --batch-size and --eval-every must be positive")
    if args.lr <= 0 or args.patience < 1 or args.seed < 0:
        raise UserError("--lr and --patience must be positive, --seed >= 0")
    import torch

    from radar_repr_ros.models.finetune import finetune

    if args.threads:
        torch.set_num_threads(args.threads)
    finetune(
        args.kind,
        args.encoder,
        args.heads,
        args.bags,
        args.out,
        minutes=args.minutes,
        max_steps=args.max_steps,
        batch_size=args.batch_size,
        lr_encoder=args.lr,
        eval_every=args.eval_every,
        patience=args.patience,
        seed=args.seed,
        cache_dir=args.cache,
        device=args.device,
        progress=not args.quiet,
        overwrite=args.overwrite,
        val_bags=args.val_bags,
    )
    return 0
