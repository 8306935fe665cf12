"""``radar-repr simulate``: synthesize a scenario into a rosbag2 MCAP bag."""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

from radar_repr_ros.cli.main import UserError

EFFECTS = ("thermal_noise", "diffuse", "specular", "multipath", "leakage", "propellers")

# Up-front bounds: the scenario's trajectory and MOCAP stream are built for the whole recording
# before the first frame (measured: 1.2 GB for 5.6 h of aisles), so a recording is capped at 1 h;
# and a bag that cannot fit on the disk is refused before anything is synthesized.
MAX_DURATION_S = 3600.0
MIN_COMPRESSION = 0.25  # zstd never shrinks noisy int16 ADC frames below about half: 1/4 is safe


def check_recording_fits(frames: int, config, out: str) -> None:
    """Raise :class:`UserError` when ``frames`` frames are longer than :data:`MAX_DURATION_S` or
    cannot fit in the free space of the file system that will hold ``out``."""
    import shutil

    duration = frames * config.frame_period_s
    if duration > MAX_DURATION_S:
        limit = int(MAX_DURATION_S * config.frame_rate_hz)
        raise UserError(
            f"--frames {frames} is {duration / 3600:.1f} h of data at {config.frame_rate_hz:g} Hz;"
            f" one bag holds at most {MAX_DURATION_S / 3600:g} h ({limit} frames)"
        )
    need = (
        frames * config.num_chirps * config.num_virtual * config.num_samples * 4 * MIN_COMPRESSION
    )
    parent = os.path.dirname(os.path.abspath(out))
    while parent and not os.path.isdir(parent):
        parent = os.path.dirname(parent)
    try:
        free = shutil.disk_usage(parent).free
    except OSError:
        return
    if need > free:
        raise UserError(
            f"--frames {frames} needs at least {need / 1e9:.1f} GB for {out}, but only"
            f" {free / 1e9:.1f} GB are free there"
        )


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate a scenario (aisles, wall, target) into a bag",
        description="Synthesize raw int16 ADC frames (TDM-MIMO, 5 FPS) and ~100 Hz MOCAP poses "
        "of one of the paper's scenarios into a rosbag2 MCAP bag. Deterministic by --seed.",
    )
    p.add_argument("--scenario", required=True, help="aisles (scenario 1), wall (2) or target (3)")
    p.add_argument(
        "--frames", type=int, default=50, help="number of radar frames (default 50 = 10 s)"
    )
    p.add_argument("--seed", type=int, default=0, help="random seed (scene, trajectory, noise)")
    p.add_argument(
        "--out", required=True, help="output bag directory (must not exist unless --overwrite)"
    )
    p.add_argument(
        "--config",
        help="radar config file (JSON or YAML, RadarConfig fields); default: paper Table I",
    )
    p.add_argument(
        "--realism",
        choices=("ideal", "lab"),
        default="lab",
        help="real-world error profile (default lab: uncalibrated radar, hand-flown drone, "
        "logging latency; ideal: the clean physics world); recorded in /scene",
    )
    p.add_argument(
        "--disable",
        action="append",
        default=[],
        metavar="EFFECT",
        help=f"switch an effect off (repeatable): {', '.join(EFFECTS)}",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.sim.scenarios import SCENARIOS
    from radar_repr_ros.sim.synth import SimOptions

    if args.scenario not in SCENARIOS:
        raise UserError(
            f"unknown scenario {args.scenario!r}; choose one of {', '.join(SCENARIOS)}"
        )
    if args.frames < 1:
        raise UserError(f"--frames must be >= 1, got {args.frames}")
    if args.seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {args.seed}")
    bad = [e for e in args.disable if e not in EFFECTS]
    if bad:
        raise UserError(
            f"unknown effect {bad[0]!r} for --disable; choose from {', '.join(EFFECTS)}"
        )
    if os.path.lexists(args.out) and not args.overwrite:
        raise UserError(f"output path {args.out} exists (pass --overwrite to replace a bag)")
    config = RadarConfig.from_file(args.config) if args.config else RadarConfig()
    check_recording_fits(args.frames, config, args.out)
    options = dataclasses.replace(SimOptions(), **{e: False for e in args.disable})

    from tqdm import tqdm

    from radar_repr_ros.sim.generate import simulate_bag

    with tqdm(
        total=args.frames,
        desc=f"simulate {args.scenario}",
        unit="frame",
        file=sys.stderr,
        disable=args.quiet,
    ) as bar:
        summary = simulate_bag(
            args.scenario,
            args.frames,
            args.seed,
            args.out,
            config=config,
            options=options,
            overwrite=args.overwrite,
            progress=bar.update,
            realism=args.realism,
        )
    print(
        f"wrote {summary.path}: {summary.frames} frames, {summary.poses} MOCAP poses, "
        f"{summary.mean_scatterers_synthesized:.0f} scatterers/frame, {summary.clipped_values} "
        f"clipped values, {summary.frames_per_second:.1f} frames/s"
    )
    return 0
