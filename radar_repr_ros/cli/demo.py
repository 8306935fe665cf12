"""The README's main job (A): make sure the demo bags exist, then describe them.

Demo bags are simulated deterministically (fixed seeds) into ``bags/`` when missing or
unreadable, and are git-ignored: only their recipe is in the repository.  Later stages
(DSP baselines, encoders, evaluation) grow from here.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEMO_BAGS = {  # name -> (scenario, frames, seed)
    "demo_aisles": ("aisles", 60, 1),
    "demo_wall": ("wall", 60, 2),
    "demo_target": ("target", 60, 3),
}


def ensure_demo_bags(bag_dir: Path, quiet: bool = False) -> list[Path]:
    """Simulate every demo bag that is missing or unreadable; return their paths."""
    from tqdm import tqdm

    from radar_repr_ros.bag.errors import BagError
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.sim.generate import simulate_bag

    paths = []
    for name, (scenario, frames, seed) in DEMO_BAGS.items():
        path = bag_dir / name
        ok = False
        if path.exists():
            try:
                with RadarBagReader(path) as reader:
                    ok = reader.frame_count == frames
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
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    from radar_repr_ros.cli.main import main as cli_main

    bag_dir = Path(args.bags)
    bag_dir.mkdir(parents=True, exist_ok=True)
    for path in ensure_demo_bags(bag_dir, args.quiet):
        print(f"\n=== radar-repr info {path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}")
        sys.stdout.flush()
        rc = cli_main(["info", str(path)])
        if rc:
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())
