"""The README's main job (A): make sure the demo bags exist, replay them through the ROS 2 node
graph (``radar-repr pipeline``: replay -> DSP -> encoder -> heads, classical baseline, evaluator)
with the shipped weights, print the live Table II, then check it against the offline
``radar-repr evaluate`` on the same bags.

Demo bags are simulated deterministically (fixed seeds) into ``bags/`` when missing or
unreadable, and are git-ignored: only their recipe is in the repository.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from radar_repr_ros.rows import DEFAULT_KIND, ROWS

ROOT = Path(__file__).resolve().parents[2]
DEMO_BAGS = {  # name -> (scenario, frames, seed)
    "demo_aisles": ("aisles", 60, 1),
    "demo_wall": ("wall", 150, 2),
    "demo_target": ("target", 150, 3),
}


def ensure_demo_bags(bag_dir: Path, quiet: bool = False) -> list[Path]:
    """Simulate every demo bag that is missing or unreadable; return their paths."""
    from tqdm import tqdm

    from radar_repr_ros.bag.errors import BagError
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.sim.generate import generator_recipe, simulate_bag

    paths = []
    for name, (scenario, frames, seed) in DEMO_BAGS.items():
        path = bag_dir / name
        ok = False
        if path.exists():
            try:
                with RadarBagReader(path) as reader:
                    made_by = (reader.scene or {}).get("generator")
                    ok = reader.frame_count == frames and made_by == generator_recipe(
                        scenario, frames, seed
                    )
                if not ok:
                    print(
                        f"demo: {path} was made by another simulator version or recipe; "
                        "simulating it again",
                        file=sys.stderr,
                    )
            except BagError as exc:
                print(f"demo: {path} is unusable ({exc}); simulating it again", file=sys.stderr)
        if not ok:
            with tqdm(
                total=frames, desc=f"simulate {name}", unit="frame", file=sys.stderr, disable=quiet
            ) as bar:
                simulate_bag(
                    scenario, frames, seed, path, overwrite=path.exists(), progress=bar.update
                )
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__)
    parser.add_argument("--bags", default=str(ROOT / "bags"), help="folder of the demo bags")
    parser.add_argument("--report", default=str(ROOT / "reports" / "demo"), help="report folder")
    parser.add_argument(
        "--model",
        default=DEFAULT_KIND,
        help=f"learned row for the pipeline (default {DEFAULT_KIND} = {ROWS[DEFAULT_KIND]})",
    )
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    from radar_repr_ros.cli.main import main as cli_main
    from radar_repr_ros.models.paths import available_kinds
    from radar_repr_ros.tasks.estimators import LEARNED_ROWS

    bag_dir = Path(args.bags)
    bag_dir.mkdir(parents=True, exist_ok=True)
    paths = ensure_demo_bags(bag_dir, args.quiet)
    evaluated = [p for p in paths if DEMO_BAGS[p.name][0] in ("wall", "target")]
    model = args.model if args.model in available_kinds() else "none"
    if model == "none":
        print(
            f"demo: no shipped {args.model} weights in this checkout; the pipeline runs the "
            "classical row only",
            file=sys.stderr,
        )
    report = Path(args.report)
    quiet = ["--quiet"] if args.quiet else []
    steps = [
        ["pipeline", *map(str, evaluated), "--model", model, "--report", str(report / "pipeline")]
        + quiet,
        [
            "evaluate",
            *map(str, evaluated),
            "--methods",
            "radar" + (f",{LEARNED_ROWS[model]}" if model != "none" else ""),
            "--out",
            str(report / "offline"),
        ]
        + quiet,
    ]
    for argv_ in steps:
        print(
            "\n=== radar-repr "
            f"{' '.join(_show(Path(a)) if a.startswith('/') else a for a in argv_)}"
        )
        sys.stdout.flush()
        rc = cli_main(argv_)
        if rc:
            return rc
    return _compare(report / "pipeline" / "results.json", report / "offline" / "results.json")


def _compare(live_json: Path, offline_json: Path, tol: float = 1e-6) -> int:
    """Print whether the live (graph) and offline Table II agree within ``tol``; 1 if not."""
    import json

    live, offline = (
        json.loads(p.read_text(encoding="utf-8"))["results"] for p in (live_json, offline_json)
    )
    diffs = [
        abs(a - b)
        for m, row in offline.items()
        for t, st in row.items()
        for k, b in st.items()
        for a in [live.get(m, {}).get(t, {}).get(k)]
        if isinstance(b, float) and isinstance(a, float)
    ]
    same_keys = {(m, t) for m, r in live.items() for t in r} == {
        (m, t) for m, r in offline.items() for t in r
    }
    worst = max(diffs, default=0.0)
    ok = same_keys and worst <= tol
    print(
        f"\n=== live graph vs offline evaluate: {'MATCH' if ok else 'MISMATCH'} "
        f"(largest difference {worst:.1e} over {len(diffs)} figures, tolerance {tol:g})"
    )
    return 0 if ok else 1


def _show(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


if __name__ == "__main__":
    sys.exit(main())
