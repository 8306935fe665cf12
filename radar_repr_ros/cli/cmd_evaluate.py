"""``radar-repr evaluate``: estimates against MOCAP ground truth, the paper's Table II."""
from __future__ import annotations

import argparse
import sys

from radar_repr_ros.cli.main import UserError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate", help="evaluate bags against MOCAP ground truth (Table II)",
        description="Compute RD and Capon RA maps of every frame, run the paper's classical radar baselines "
                    "(highest RA peak for distances and angle, highest RD peak for forward velocity), compute "
                    "the ground truth from each bag's own MOCAP poses and scene, and print RMSE, median and "
                    "inter-quartile range of the error per task. Writes the table, a JSON of the figures and "
                    "PNG plots (traces and error histograms) to --out.")
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bags (wall scenario: tasks i-ii, "
                                                           "target scenario: tasks iii-iv)")
    p.add_argument("--out", default="reports/evaluate", help="report folder (default reports/evaluate)")
    p.add_argument("--min-range", type=float, default=None, metavar="M",
                   help="range gate of the baselines in metres (default 0.3: self-leakage, DC, propellers)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.tasks.baselines import DEFAULT_MIN_RANGE_M
    from radar_repr_ros.tasks.evaluate import combine, evaluate_bag, write_report
    from radar_repr_ros.tasks.metrics import table2

    min_range = DEFAULT_MIN_RANGE_M if args.min_range is None else args.min_range
    if not min_range >= 0:
        raise UserError(f"--min-range must be >= 0, got {args.min_range}")
    total = 0
    for bag in args.bags:  # open every bag first: a bad one fails before any work is done
        with RadarBagReader(bag) as reader:
            total += reader.frame_count
    evaluations = []
    with tqdm(total=total, desc="evaluate", unit="frame", file=sys.stderr, disable=args.quiet) as bar:
        for bag in args.bags:
            evaluations.append(evaluate_bag(bag, min_range_m=min_range, progress=bar.update))
    results = combine(evaluations)
    written = write_report(evaluations, results, args.out)
    for ev in evaluations:
        print(f"{ev.path}: scenario {ev.scenario}, {len(ev.times_s)} frames, tasks {', '.join(ev.tasks)}")
    print()
    print(table2(results))
    print(f"\nreport: {Path(args.out)} ({len(written)} files: table2.txt/.md, results.json, PNG plots)")
    return 0
