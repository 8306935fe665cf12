"""``radar-repr simulate``: synthesize a scenario into a rosbag2 MCAP bag."""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys

from radar_repr_ros.cli.main import UserError

EFFECTS = ("thermal_noise", "diffuse", "specular", "multipath", "leakage", "propellers")


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate", help="simulate a scenario (aisles, wall, target) into a bag",
        description="Synthesize raw int16 ADC frames (TDM-MIMO, 5 FPS) and ~100 Hz MOCAP poses of one of the "
                    "paper's scenarios into a rosbag2 MCAP bag. Deterministic by --seed.")
    p.add_argument("--scenario", required=True, help="aisles (scenario 1), wall (2) or target (3)")
    p.add_argument("--frames", type=int, default=50, help="number of radar frames (default 50 = 10 s)")
    p.add_argument("--seed", type=int, default=0, help="random seed (scene, trajectory, noise)")
    p.add_argument("--out", required=True, help="output bag directory (must not exist unless --overwrite)")
    p.add_argument("--config", help="radar config file (JSON or YAML, RadarConfig fields); default: paper Table I")
    p.add_argument("--disable", action="append", default=[], metavar="EFFECT",
                   help=f"switch an effect off (repeatable): {', '.join(EFFECTS)}")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.sim.scenarios import SCENARIOS
    from radar_repr_ros.sim.synth import SimOptions

    if args.scenario not in SCENARIOS:
        raise UserError(f"unknown scenario {args.scenario!r}; choose one of {', '.join(SCENARIOS)}")
    if args.frames < 1:
        raise UserError(f"--frames must be >= 1, got {args.frames}")
    bad = [e for e in args.disable if e not in EFFECTS]
    if bad:
        raise UserError(f"unknown effect {bad[0]!r} for --disable; choose from {', '.join(EFFECTS)}")
    if os.path.lexists(args.out) and not args.overwrite:
        raise UserError(f"output path {args.out} exists (pass --overwrite to replace a bag)")
    config = RadarConfig.from_file(args.config) if args.config else RadarConfig()
    options = dataclasses.replace(SimOptions(), **{e: False for e in args.disable})

    from tqdm import tqdm

    from radar_repr_ros.sim.generate import simulate_bag

    with tqdm(total=args.frames, desc=f"simulate {args.scenario}", unit="frame", file=sys.stderr,
              disable=args.quiet) as bar:
        summary = simulate_bag(args.scenario, args.frames, args.seed, args.out, config=config,
                               options=options, overwrite=args.overwrite, progress=bar.update)
    print(f"wrote {summary.path}: {summary.frames} frames, {summary.poses} MOCAP poses, "
          f"{summary.mean_scatterers_synthesized:.0f} scatterers/frame, {summary.clipped_values} clipped values, "
          f"{summary.frames_per_second:.1f} frames/s")
    return 0
