#!/usr/bin/env python3
"""CPU of ``replay_node`` replaying a bag live at rate 1 (5 Hz frames, 100 Hz poses).

Starts the node on its own ROS domain with ``loop: true``, lets it start for 4 s, then reads
its process CPU time (``/proc/PID/stat``, user + system) over ``--seconds``; prints the share
of one core.  ``--root CHECKOUT`` measures another revision's node (its package first on
``PYTHONPATH``), so two revisions can be compared on one machine:

    python scripts/replay_cpu.py bags/demo_wall
    python scripts/replay_cpu.py bags/demo_wall --root /tmp/old_checkout
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from radar_repr_ros.bench.timing import process_cpu_seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    parser.add_argument("--seconds", type=float, default=12.0)
    args = parser.parse_args()
    if not args.bag.exists():
        parser.error(f"no bag at {args.bag} (bash scripts/demo.sh simulates the demo bags)")
    env = dict(os.environ, PYTHONPATH=str(args.root), ROS_DOMAIN_ID=str(150 + os.getpid() % 50))
    node = [sys.executable, "-m", "radar_repr_ros.nodes.replay_node", "--ros-args"]
    node += ["-p", f'bags:=["{args.bag.resolve()}"]', "-p", "rate:=1.0", "-p", "loop:=true"]
    # cwd "/": with ``python -m`` the working directory comes first on sys.path, and a checkout
    # there would shadow --root
    proc = subprocess.Popen(
        node, env=env, cwd="/", stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    try:
        time.sleep(4.0)
        if proc.poll() is not None:
            sys.exit(f"replay_cpu: replay_node ended early (exit {proc.returncode})")
        c0, t0 = process_cpu_seconds(proc.pid), time.monotonic()
        time.sleep(args.seconds)
        c1, t1 = process_cpu_seconds(proc.pid), time.monotonic()
    finally:
        proc.terminate()
        proc.wait(10)
    print(
        f"replay_node ({args.root}): {100 * (c1 - c0) / (t1 - t0):.1f} % of one core "
        f"over {t1 - t0:.0f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
