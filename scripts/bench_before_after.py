#!/usr/bin/env python3
"""``radar-repr bench dsp`` of two code revisions in one run, on the same frames.

A refactor must keep every stage's speed within its run-to-run spread.  Timing the two
revisions in separate sessions on a shared machine mixes the code with the minute's load, so
this script alternates them: round r runs the benchmark of revision A, then B (the order
rotates every round), each in a fresh process whose ``PYTHONPATH`` puts that revision's
package first; the benchmark's frames are seeded (``bench_cubes``), so both see the same
cubes.  Per stage it prints ours' warm, idle and interleaved medians of each revision (median
over the rounds, [min..max]) and the verdict: "within spread" when B's median is no slower
than A's slowest round.

    python scripts/bench_before_after.py --before /tmp/before_checkout --rounds 3
    git worktree add /tmp/before_checkout <rev>   # a checkout of the old revision

Progress goes to stderr; ``--json OUT`` keeps every round's figures.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIGURES = (("warm", "warm_ms"), ("idle", "idle_ms"), ("interleaved", None))


def _ours(stage: dict) -> dict:
    return next(row for row in stage["rows"] if row["ours"])


def _figures(result: dict) -> dict[str, dict[str, float]]:
    """stage key -> {"warm", "idle", "interleaved"} ms of ours, from one bench JSON."""
    out = {}
    for key, stage in result["stages"].items():
        row = {"interleaved": _ours(stage)["cpu_ms"]}
        for name, field in FIGURES:
            if field and field in stage:
                row[name] = stage[field]
        out[key] = row
    return out


def run_bench(root: Path, bench_args: list[str], label: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.json"
        env = dict(os.environ, PYTHONPATH=str(root), MPLBACKEND="Agg")
        cmd = [sys.executable, "-m", "radar_repr_ros.cli.main", "bench", "dsp", *bench_args]
        t0 = time.monotonic()
        proc = subprocess.run(
            [*cmd, "--json", str(out)], cwd=tmp, env=env, capture_output=True, text=True
        )
        if proc.returncode != 0:
            sys.exit(f"bench_before_after: {label} failed ({proc.returncode}): {proc.stderr}")
        print(f"  {label}: {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)
        return json.loads(out.read_text())


def _spread(values: list[float]) -> str:
    return f"{statistics.median(values):7.3f} [{min(values):.3f}..{max(values):.3f}]"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--before", required=True, type=Path, help="checkout of revision A")
    parser.add_argument("--after", type=Path, default=REPO, help="revision B (default: here)")
    parser.add_argument("--rounds", type=int, default=3, help="A/B rounds (default 3)")
    parser.add_argument("--json", type=Path, default=None, help="write every round's figures")
    parser.add_argument(
        "bench_args", nargs="*", default=[], help="passed to `bench dsp` (after --)"
    )
    args = parser.parse_args(argv)
    if args.rounds < 2:
        parser.error("--rounds must be >= 2 (a spread needs two rounds)")
    for root in (args.before, args.after):
        if not (root / "radar_repr_ros" / "__init__.py").is_file():
            parser.error(f"{root} is not a checkout of this package")
    sides = {"before": args.before.resolve(), "after": args.after.resolve()}
    runs: dict[str, list[dict]] = {"before": [], "after": []}
    for r in range(args.rounds):
        order = ["before", "after"] if r % 2 == 0 else ["after", "before"]
        print(f"round {r + 1}/{args.rounds}", file=sys.stderr, flush=True)
        for side in order:
            runs[side].append(_figures(run_bench(sides[side], args.bench_args, side)))
    stages = [k for k in runs["before"][0] if k in runs["after"][0]]
    print(f"bench dsp, before = {sides['before']}, after = {sides['after']}, ")
    print(f"{args.rounds} alternating rounds; ms of ours, median [min..max] over rounds")
    header = (
        f"{'stage':8} {'figure':12} {'before':>26} {'after':>26} {'after/before':>12}  verdict"
    )
    print(header)
    worst_ok = True
    for key in stages:
        for name, _ in FIGURES:
            before = [run[key][name] for run in runs["before"] if name in run[key]]
            after = [run[key][name] for run in runs["after"] if name in run[key]]
            if not before or not after:
                continue
            ratio = statistics.median(after) / statistics.median(before)
            ok = statistics.median(after) <= max(before)
            if name == "warm":
                worst_ok = worst_ok and ok
            verdict = "within spread" if ok else "SLOWER than before's slowest round"
            print(
                f"{key:8} {name:12} {_spread(before):>26} {_spread(after):>26} "
                f"{ratio:12.2f}  {verdict}"
            )
    if args.json:
        args.json.write_text(json.dumps(runs, indent=2, sort_keys=True))
        print(f"wrote {args.json}")
    return 0 if worst_ok else 1


if __name__ == "__main__":
    sys.exit(main())
