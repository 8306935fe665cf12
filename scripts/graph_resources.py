#!/usr/bin/env python3
"""CPU and memory of each node of the live graph, one process per node, at the recorded 5 Hz.

Starts the six nodes as ``ros2 run`` would (``python -m radar_repr_ros.nodes.<node>`` with the
shipped parameter files' defaults), live mode (``evaluation: false``), the replay looping
``BAG`` at rate 1, on a ROS domain of its own.  After ``--settle`` seconds it reads each
process's CPU time (``/proc/PID/stat``, user + system) over ``--seconds`` and then its memory
from ``/proc/PID/smaps_rollup``:

* RSS, what ``top`` shows: shared library pages count in every process that maps them;
* PSS, each shared page divided among the processes that map it: the sum over the nodes is
  what the graph really takes from the machine's memory.

Whether each node imported torch is read from ``/proc/PID/maps`` (libtorch mapped).  Prints a
table and, with ``--json OUT``, writes the figures.  ``--root CHECKOUT`` measures another
revision's nodes (its package first on ``PYTHONPATH``), so two revisions compare on one machine:

    python scripts/graph_resources.py bags/demo_wall
    python scripts/graph_resources.py bags/demo_wall --root /tmp/old_checkout
    python scripts/graph_resources.py bags/demo_wall --encoder-runtime torch
    python scripts/graph_resources.py bags/demo_wall --encoder-onnx rd_ra_encoder.onnx

The encoder runs as the shipped parameters say (``runtime: auto``: the shipped ONNX export, no
torch) unless ``--encoder-runtime`` or ``--encoder-onnx`` say otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from radar_repr_ros.bench.timing import process_cpu_seconds

NODES = ("replay_node", "dsp_node", "encoder_node", "task_node", "baseline_node", "evaluator_node")


def memory_mb(pid: int) -> dict[str, float]:
    """``{"rss_mb", "pss_mb"}`` of a process (smaps_rollup, kB -> MB)."""
    out = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        key, _, rest = line.partition(":")
        if key in ("Rss", "Pss"):
            out[f"{key.lower()}_mb"] = int(rest.split()[0]) / 1024
    return out


def shm_rss_mb(pid: int) -> float:
    """RSS of the process's mappings of ``/dev/shm`` (the DDS shared-memory transport: pages
    that every participant mapping a segment counts in its own RSS), MB."""
    total_kb, in_shm = 0, False
    for line in Path(f"/proc/{pid}/smaps").read_text().splitlines():
        fields = line.split()
        if fields and "-" in fields[0] and len(fields) >= 5:  # a mapping's header line
            in_shm = len(fields) >= 6 and fields[5].startswith("/dev/shm/")
        elif in_shm and fields[:1] == ["Rss:"]:
            total_kb += int(fields[1])
    return total_kb / 1024


def maps_torch(pid: int) -> bool:
    return "libtorch" in Path(f"/proc/{pid}/maps").read_text()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--root", type=Path, default=Path(__file__).resolve().parents[1])
    parser.add_argument("--settle", type=float, default=20.0, help="start-up seconds (20)")
    parser.add_argument("--seconds", type=float, default=15.0, help="measured seconds (15)")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT")
    parser.add_argument(
        "--encoder-onnx",
        type=Path,
        default=None,
        metavar="FILE",
        help="run encoder_node with runtime:=onnx on FILE (radar-repr export-onnx rd_ra)",
    )
    parser.add_argument(
        "--encoder-runtime",
        choices=("auto", "torch", "onnx"),
        default=None,
        help="encoder_node's runtime (default: the shipped parameter file's, auto)",
    )
    args = parser.parse_args()
    if not args.bag.exists():
        parser.error(f"no bag at {args.bag} (bash scripts/demo.sh simulates the demo bags)")
    env = dict(os.environ, PYTHONPATH=str(args.root), ROS_DOMAIN_ID=str(150 + os.getpid() % 50))
    extra = {
        "replay_node": ["-p", f'bags:=["{args.bag.resolve()}"]', "-p", "loop:=true"],
        "evaluator_node": ["-p", "report_dir:=''"],
    }
    if args.encoder_onnx:
        onnx = ["-p", "runtime:=onnx", "-p", f"weights:={args.encoder_onnx.resolve()}"]
        extra["encoder_node"] = onnx
    elif args.encoder_runtime:
        extra["encoder_node"] = ["-p", f"runtime:={args.encoder_runtime}"]
    logs = Path(tempfile.mkdtemp(prefix="radar_resources_"))
    procs = {}
    try:
        for name in NODES:
            params = args.root / "params" / f"{name}.yaml"
            cmd = [sys.executable, "-m", f"radar_repr_ros.nodes.{name}", "--ros-args"]
            cmd += ["--params-file", str(params), "-p", "evaluation:=false"]
            cmd += extra.get(name, [])
            if name == "replay_node":
                cmd += ["-p", "rate:=1.0"]
            # cwd "/": with ``python -m`` the working directory comes first on sys.path, and a
            # checkout there would shadow --root
            with open(logs / f"{name}.log", "w") as log:
                procs[name] = subprocess.Popen(
                    cmd, env=env, cwd="/", stdout=log, stderr=subprocess.STDOUT
                )
        print(f"graph_resources: {len(procs)} nodes started; settling {args.settle:.0f} s")
        time.sleep(args.settle)
        dead = {n: p.returncode for n, p in procs.items() if p.poll() is not None}
        if dead:
            sys.exit(f"graph_resources: nodes ended early {dead} (logs: {logs})")
        c0, t0 = {n: process_cpu_seconds(p.pid) for n, p in procs.items()}, time.monotonic()
        time.sleep(args.seconds)
        window = time.monotonic() - t0
        rows = {
            n: {
                "cpu_percent": 100 * (process_cpu_seconds(p.pid) - c0[n]) / window,
                **memory_mb(p.pid),
                "shm_rss_mb": shm_rss_mb(p.pid),
                "torch": maps_torch(p.pid),
            }
            for n, p in procs.items()
        }
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(2)
        for p in procs.values():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
    keys = ("cpu_percent", "rss_mb", "pss_mb", "shm_rss_mb")
    total = {k: sum(r[k] for r in rows.values()) for k in keys}
    print(
        f"{'node':16s} {'CPU %':>6s} {'RSS MB':>7s} {'PSS MB':>7s} "
        f"{'of RSS: /dev/shm':>17s}  torch"
    )
    for n, r in rows.items():
        print(
            f"{n:16s} {r['cpu_percent']:6.1f} {r['rss_mb']:7.0f} {r['pss_mb']:7.0f} "
            f"{r['shm_rss_mb']:17.0f}  {'yes' if r['torch'] else 'no'}"
        )
    print(
        f"{'total':16s} {total['cpu_percent']:6.1f} {total['rss_mb']:7.0f} {total['pss_mb']:7.0f}"
        f" {total['shm_rss_mb']:17.0f}"
    )
    if args.json:
        args.json.write_text(json.dumps({"nodes": rows, "total": total}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
