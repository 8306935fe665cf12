"""``radar-repr train {rd,ra,chirp,chirp_fft} BAG...``: train a VAE with GECO (runs under
torchrun)."""

from __future__ import annotations

import argparse

from radar_repr_ros.cli.main import UserError
from radar_repr_ros.models.paths import KINDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help=f"train a VAE ({', '.join(KINDS)}) with GECO on aisles bags",
        description="Unsupervised VAE training as in the paper: MSE likelihood, KL to N(0, I), "
        "GECO reconstruction constraint, Adam lr 1e-4. The DSP runs once per bag into a "
        "memory-mapped cache. Writes <kind>_encoder.safetensors, <kind>_vae.safetensors, "
        "metrics.csv/json, curves.png and checkpoint.pt to --out. Runs unchanged under "
        "torchrun (DDP).",
    )
    p.add_argument("kind", choices=KINDS, help="model kind")
    p.add_argument(
        "bags", nargs="+", metavar="BAG", help="training bags (the paper: aisles, scenario 1)"
    )
    p.add_argument(
        "--out",
        required=True,
        help="output folder (one holding a previous run is refused unless "
        "--resume or --overwrite)",
    )
    p.add_argument("--epochs", type=int, default=100, help="maximum epochs (default 100)")
    p.add_argument(
        "--batch-size", type=int, default=32, help="frames per step and process (default 32)"
    )
    p.add_argument(
        "--lr", type=float, default=1e-4, help="Adam learning rate (default 1e-4, the paper's)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of init, shuffling, split (default 0)"
    )
    p.add_argument("--device", default="auto", help="auto (CUDA when present), cpu, cuda, cuda:N")
    p.add_argument(
        "--kappa-fraction",
        type=float,
        default=0.25,
        help="GECO tolerance as a fraction of the targets' per-pixel variance (default 0.25)",
    )
    p.add_argument(
        "--peak-weight",
        type=float,
        default=0.0,
        metavar="G",
        help="weight the reconstruction error of each map cell by 1 + G x its excess over the "
        "median of its range row (normalised to mean 1): small strong peaks (a corner "
        "reflector) count instead of vanishing in the MSE (default 0: the paper's plain MSE)",
    )
    p.add_argument(
        "--keypoints",
        type=int,
        default=0,
        metavar="K",
        help="K of the 32 latent means become (range, angle) coordinates of a spatial "
        "soft-argmax over the RA map, drawn back as Gaussian blobs by the RA decoder (kinds "
        "ra, rd_ra; default 0: the paper's networks)",
    )
    p.add_argument(
        "--keypoint-gate",
        type=float,
        default=0.3,
        metavar="M",
        help="range gate of the keypoint heatmap, m: nearer cells hold the TX-RX leakage (0.3)",
    )
    p.add_argument(
        "--max-minutes",
        type=float,
        default=None,
        help="stop after this many minutes (time budget)",
    )
    p.add_argument(
        "--patience",
        type=int,
        default=10,
        help="early stop after this many epochs without a better validation MSE (default 10)",
    )
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument(
        "--cache",
        default=None,
        help="preprocessed-data cache dir (default $RADAR_REPR_CACHE or ~/.cache/radar_repr_ros)",
    )
    p.add_argument(
        "--report-bags",
        nargs="*",
        default=[],
        metavar="BAG",
        help="held-out bags: reconstruction MSE and active latent dims after training (no "
        "decision is taken on them; one that is a training recording is left out, with a "
        "warning)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue from --out/checkpoint.pt (read with "
        "weights_only: tensors and plain data only)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a previous run in --out (its checkpoint, "
        "weights, metrics and curves are removed when "
        "training starts)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run, out_folder="out")


def run(args: argparse.Namespace) -> int:
    for name in ("epochs", "batch_size", "patience"):
        if getattr(args, name) < 1:
            raise UserError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not args.lr > 0 or not args.kappa_fraction > 0:
        raise UserError("--lr and --kappa-fraction must be > 0")
    if not args.peak_weight >= 0:
        raise UserError(f"--peak-weight must be >= 0, got {args.peak_weight}")
    if args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    from radar_repr_ros.models.networks import check_architecture

    try:
        architecture = check_architecture(
            args.kind, {"keypoints": args.keypoints, "gate_m": args.keypoint_gate}
        )
    except ValueError as exc:
        raise UserError(f"--keypoints / --keypoint-gate: {exc}") from None
    from radar_repr_ros.models.train import TrainOptions, train_vae

    opts = TrainOptions(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        device=args.device,
        kappa_fraction=args.kappa_fraction,
        peak_weight=args.peak_weight,
        architecture=architecture,
        max_minutes=args.max_minutes,
        patience=args.patience,
        resume=args.resume,
        overwrite=args.overwrite,
        num_threads=args.threads,
        progress=not args.quiet,
    )
    s = train_vae(
        args.kind, args.bags, args.out, opts, cache_dir=args.cache, report_bags=args.report_bags
    )
    validation = (
        "no validation frames (last epoch kept)"
        if s["best_val_mse"] is None
        else f"best validation MSE {s['best_val_mse']:.3e}"
    )
    print(
        f"{args.kind}: {s['epochs_run']} epochs, {s['steps']} steps ({s['stop_reason']}), "
        f"{validation}, lambda {s['final_lambda']:.3g}, "
        f"{s['train_frames_per_s'] or 0:.1f} training frames/s, {s['wall_minutes']:.1f} min"
    )
    ho = s.get("heldout") or {}
    if ho:
        print(
            f"held-out maps ({ho['frames']} frames): MSE {ho['mse']}, active latent dims "
            f"{ho['active_fraction'] * 100:.0f} % (KL > 0.01 nats)"
        )
    print(
        f"wrote {args.out}/{args.kind}_encoder.safetensors, {args.kind}_vae.safetensors, "
        "metrics, curves.png"
    )
    return 0
