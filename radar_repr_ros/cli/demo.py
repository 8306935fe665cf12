"""The README's main job (A): make sure the demo bags exist, describe them, and evaluate the
paper's classical radar baselines on them against MOCAP ground truth (Table II, PNG plots).

Demo bags are simulated deterministically (fixed seeds) into ``bags/`` when missing or
unreadable, and are git-ignored: only their recipe is in the repository.  Later stages
(encoders, learned heads, bag replay through the node graph) grow from here.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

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
                    ok = reader.frame_count == frames and made_by == generator_recipe(scenario, frames, seed)
                if not ok:
                    print(f"demo: {path} was made by another simulator version or recipe; simulating it again",
                          file=sys.stderr)
            except BagError as exc:
                print(f"demo: {path} is unusable ({exc}); simulating it again", file=sys.stderr)
        if not ok:
            with tqdm(total=frames, desc=f"simulate {name}", unit="frame", file=sys.stderr, disable=quiet) as bar:
                simulate_bag(scenario, frames, seed, path, overwrite=path.exists(), progress=bar.update)
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="demo", description=__doc__)
    parser.add_argument("--bags", default=str(ROOT / "bags"), help="folder of the demo bags")
    parser.add_argument("--report", default=str(ROOT / "reports" / "demo"), help="report folder")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    from radar_repr_ros.cli.main import main as cli_main

    bag_dir = Path(args.bags)
    bag_dir.mkdir(parents=True, exist_ok=True)
    paths = ensure_demo_bags(bag_dir, args.quiet)
    for path in paths:
        print(f"\n=== radar-repr info {_show(path)}")
        sys.stdout.flush()
        rc = cli_main(["info", str(path)])
        if rc:
            return rc
    evaluated = [p for p in paths if DEMO_BAGS[p.name][0] in ("wall", "target")]
    print(f"\n=== radar-repr evaluate {' '.join(_show(p) for p in evaluated)} --out {_show(Path(args.report))}")
    sys.stdout.flush()
    argv = ["evaluate", *map(str, evaluated), "--out", args.report] + (["--quiet"] if args.quiet else [])
    return cli_main(argv)


def _show(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


if __name__ == "__main__":
    sys.exit(main())
