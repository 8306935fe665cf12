"""``radar-repr bench {dsp,sim,encoder,graph,capture}``: timing benchmarks (not tests).

Each target is a module with ``run(args)`` (``TARGETS``); ``--frames`` means what the help says
per target.
"""

from __future__ import annotations

import importlib

TARGETS = {"dsp": "radar_repr_ros.bench.dsp_bench", "sim": "radar_repr_ros.bench.sim_bench"}
TARGETS["encoder"] = "radar_repr_ros.models.bench"  # learned encoders, batch 1, 1 thread
TARGETS["graph"] = (
    "radar_repr_ros.bench.graph_bench"  # the ROS 2 node graph: latency, rate, CPU, bytes
)
TARGETS["capture"] = "radar_repr_ros.bench.capture_bench"  # DCA1000 capture on loopback


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="benchmark the pure core against peer libraries",
        description="Timing benchmarks that print figures and ratios: 'dsp' (RD map, Capon RA, "
        "CA-CFAR, paired with OpenRadar, xwr, scipy.fft, pyapril and this machine's "
        "FFT/GEMM limits), 'sim' (the simulator), 'encoder' (the learned encoders, "
        "batch 1, 1 thread), 'graph' (the ROS 2 node graph: latency, rate, CPU) or 'capture' "
        "(the DCA1000 capture path on loopback with 1 MiB frames: CPU, lossless rate, latency).",
    )
    p.add_argument("target", choices=sorted(TARGETS), help="what to benchmark")
    p.add_argument(
        "--frames",
        type=int,
        default=4,
        help="dsp: distinct cubes per figure; sim: frames per figure; graph: the "
        "latency run publishes 10 x this many frames; encoder: not used "
        "(default 4)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="runs over the cubes per block/figure; figures are medians "
        "(default: dsp 8 per block, sim 20)",
    )
    p.add_argument(
        "--blocks",
        type=int,
        default=5,
        help="dsp: interleaved blocks; ratios are medians over blocks (default 5, >= 3)",
    )
    p.add_argument(
        "--scaling",
        action="store_true",
        help="dsp: also RD + RA per frame against batch size (1/16/64) and threads "
        "(1/2), and a 2-process stream (iter_maps workers=2)",
    )
    p.add_argument(
        "--no-malloc-tuning",
        action="store_true",
        help="keep glibc's default malloc thresholds (see radar_repr_ros.dsp.allocator)",
    )
    p.add_argument(
        "--view",
        action="store_true",
        help="graph: the cost of watching instead: latency and lossless replay rate with no "
        "viz_node, an idle one and one with a Foxglove client (--repeats rounds, default 2)",
    )
    p.add_argument(
        "--seconds",
        type=float,
        default=None,
        help="capture: seconds streamed at 5 and at 30 Hz for the CPU figures, and up to 2 s "
        "per step of the lossless-rate sweep (default 5)",
    )
    p.add_argument(
        "--node",
        action="store_true",
        help="capture: also the real capture_node in this process (rclpy) at 5 and 30 Hz",
    )
    p.add_argument("--json", metavar="OUT", default=None, help="also write the figures as JSON")
    p.add_argument(
        "--markdown",
        metavar="OUT",
        default=None,
        help="dsp: also write the figures as a Markdown page (the project keeps its measured "
        "figures in docs/benchmarks.md, written this way)",
    )
    p.set_defaults(func=_run)


def _run(args) -> int:
    if args.markdown and args.target != "dsp":
        raise ValueError(f"--markdown is only written by 'bench dsp', not 'bench {args.target}'")
    module_name = TARGETS[args.target]
    if args.repeats is None:
        args.repeats = 8 if args.target == "dsp" else 20
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            raise ValueError(
                f"'bench {args.target}' is not available: module {module_name} "
                f"is not installed in this version"
            ) from None
        raise
    return int(module.run(args) or 0)
