"""``radar-repr pipeline BAG...``: replay bags through the whole ROS 2 node graph and print the
live Table II (the same numbers as ``radar-repr evaluate`` on the same bags)."""
from __future__ import annotations

import argparse
import sys
import time

from radar_repr_ros.cli.main import UserError
from radar_repr_ros.models.paths import KINDS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "pipeline", help="replay bags through the ROS 2 node graph, print the live Table II",
        description="Run replay_node -> dsp_node -> encoder_node -> task_node, baseline_node and evaluator_node "
                    "(rclpy) on BAG..., in evaluation mode (reliable QoS, no frame lost), and print Table II "
                    "as the evaluator computes it. --report DIR gets the same results.json as "
                    "'radar-repr evaluate --out', plus live.json (frames per stage).")
    p.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 bags (as for radar-repr evaluate)")
    p.add_argument("--model", default="rd", choices=KINDS + ("none",),
                   help="learned row: encoder + heads kind (default rd = RDVAE; none = classical row only)")
    p.add_argument("--weights-dir", default=None, metavar="DIR",
                   help="folder with <kind>_encoder/_heads.safetensors (default: the shipped weights)")
    p.add_argument("--rate", type=float, default=0.0,
                   help="replay speed: 1 = recorded 5 Hz, 0 = as fast as the graph keeps up (default 0)")
    p.add_argument("--report", default=None, metavar="DIR", help="write the report here")
    p.add_argument("--processes", action="store_true",
                   help="one process per node (default: every node on one executor in this process)")
    p.add_argument("--timeout", type=float, default=1800.0, help="give up after this many seconds (default 1800)")
    p.add_argument("--every", type=float, default=5.0, metavar="S",
                   help="print the live table on stderr every S seconds (default 5)")
    p.add_argument("--quiet", action="store_true", help="no live table on stderr")
    p.set_defaults(func=run)


def _spec(args):
    from pathlib import Path

    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.nodes.graph import GraphSpec
    for bag in args.bags:  # a bad bag fails here, with one line, before any node starts
        RadarBagReader(bag).close()
    if not args.rate >= 0:
        raise UserError(f"--rate must be >= 0, got {args.rate}")
    if not args.every > 0:
        raise UserError(f"--every must be > 0 seconds, got {args.every}")
    model = None if args.model == "none" else args.model
    enc = heads = ""
    if model:
        from radar_repr_ros.models.paths import weights_path
        enc, heads = (str(weights_path(model, part, args.weights_dir)) for part in ("encoder", "heads"))
        missing = [p for p in (enc, heads) if not Path(p).is_file()]
        if missing:
            raise UserError(f"no {model} weights: {missing[0]} does not exist (train them, or pass --weights-dir)")
    return GraphSpec(bags=list(args.bags), model=model, encoder_weights=enc, heads_weights=heads,
                     rate=args.rate, report_dir=str(args.report or ""))


def live_table(evaluator) -> str:
    from radar_repr_ros.tasks.metrics import table2
    results = evaluator.live.results()
    done = sum(b.complete for b in evaluator.live.bags)
    head = f"[pipeline] {done} frames evaluated"
    return head + ("\n" + table2(results) if results else "")


def run(args: argparse.Namespace) -> int:
    from radar_repr_ros.nodes.graph import InProcessGraph, ProcessGraph
    spec = _spec(args)
    started = time.monotonic()
    graph = (ProcessGraph if args.processes else InProcessGraph)(spec)
    tick = None if args.quiet else (lambda: print(live_table(graph.evaluator) + "\n", file=sys.stderr, flush=True))
    try:
        finished = graph.run(args.timeout, on_tick=tick, tick_s=args.every)
        if not finished:
            graph.evaluator.finish(partial=True)
        return _final(graph.evaluator, finished, started, args)
    except BaseException as exc:  # Ctrl-C: KeyboardInterrupt, or rclpy's handler shut the context down
        from rclpy.executors import ExternalShutdownException
        if not isinstance(exc, (KeyboardInterrupt, ExternalShutdownException)):
            raise
        graph.evaluator.finish(partial=True)
        print(live_table(graph.evaluator) + "\n(partial: interrupted)", flush=True)
        raise KeyboardInterrupt from None
    finally:
        graph.close()


def _final(evaluator, finished: bool, started: float, args) -> int:
    print(live_table(evaluator))
    stages = evaluator.stage_counts()
    print("frames per stage: " + ", ".join(f"{n} {c['published'] if n == 'replay_node' else c.get('processed', 0)}"
                                           for n, c in stages.items()))
    print(f"{'complete' if finished else 'PARTIAL (timeout)'} in {time.monotonic() - started:.1f} s"
          + (f"; report: {args.report}" if args.report else ""))
    return 0 if finished else 1
