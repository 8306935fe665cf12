"""``radar-repr bench dsp``: paired, interleaved timing of our DSP against OpenRadar, xwr,
scipy.fft and pyapril, and against this machine's own measured limit.

Why paired: on a shared machine, timing each implementation in its own block gives ratios that
swing 2-4x between runs (another process takes the core during one block and not the other).
Here every stage's implementations are called **frame by frame, interleaved** (ours, peer 1,
peer 2, ours, ... with a rotating order), on the same input, in one process, and each call is
timed by **thread CPU time** (``time.thread_time``: time the core actually spent on us) and by
wall time.  The run is split into ``--blocks`` blocks; a ratio is computed per block (median
of that block's calls) and the table shows the **median over blocks with its spread**
(min..max).

Why a limit: "x peer" only says we beat slow code.  "x limit" compares with what this machine
can do at best, measured in the same process: the FFT throughput of MKL (torch.fft) on
contiguous batches of exactly the stage's transform lengths, the GEMM throughput of a
cache-resident 256x256 sgemm, and the element-wise throughput of a float32 add over one map,
each measured hot (15 calls back to back, median; the add's arrays 64-byte aligned).  They
are measured in every block right before ours is timed warm (best of 3 such measurements), so
that a block's bound and ours come from the same seconds (on a
shared host the speed drifts by tens of per cent during a run), and before every block and
after the last one for the best-of-run rates printed in the header.  A stage's lower bound is
its textbook arithmetic at those rates (the fused engine does about half of it: a real Gram
through the unitary transform, a 15-term quadratic form):

* RD: ``C*V`` range FFTs of length S + ``S*V`` Doppler FFTs of length C (``5 n log2 n`` flops);
* Capon from the range FFT: per range bin the real V x V forward-backward Gram of the ``(V, 2C)``
  snapshots (``2 V^2 2C``), the V x V inverse (``2 V^3``) and the quadratic form over A angles
  (``2 V^2 A``), at the GEMM rate;
* RA from the cube: range FFT + Capon; RD + RA: RD + Capon;
* CA-CFAR: 11 element-wise operations per cell (summed-area table: 2; two box sums: 6; ring,
  scale, compare: 3) at the element-wise rate.

Warm, idle and interleaved.  The limits are measured warm (each kernel called back to back
on the same data), so after each block ours is timed the same way ("warm": 12 calls on one
frame, median): "x limit warm" = ours warm / the bound, like with like.  Two colder
conditions are printed next to it, over the same warm bound:

* "interl.": ours in the paired rotation, after a peer's call (tens of MiB touched: the cube,
  our buffers and the code start cold): what a node sees when other work runs between
  frames;
* "idle": ours after a 5 ms ``time.sleep`` with nothing run in between (12 calls, median):
  a 5 Hz node's thread sleeps between frames.

The limit kernels are not timed cold: a cold library call is no lower bound (tried: in the
rotation, numpy's element-wise add over one map took longer than our whole CA-CFAR, and MKL's
FFT slowed down 2-3x against 1.7x for our RD map), so a cold figure over the warm bound mixes
two conditions.  It is kept (``x_limit``, ``x_limit_idle`` in the JSON) as what a node sees.

Each limit goal gets two verdicts, printed side by side so that neither is read alone: warm
(ours warm over the bound measured right before it in the same block) and, as in earlier
releases, ours interleaved over the best-of-run bound (the strictest: the coldest condition
over the fastest minute).

Threads: one (BLAS/OpenMP pools limited with threadpoolctl, ``torch.set_num_threads(1)``,
scipy.fft ``workers=1``, xwr's FFTW one thread); glibc malloc tuned (``--no-malloc-tuning``
keeps the default).  ``--json OUT`` keeps every figure, every block's medians and ratios.

OpenRadar (``mmwave``) still uses ``np.complex`` (removed in numpy 1.24): the shim
``np.complex = complex`` is set in this benchmark process only, before importing it.
"""

from __future__ import annotations

import json
import platform
import statistics
import time
from typing import Any

import numpy as np

from radar_repr_ros.bench.dsp_limits import limit_kernels, lower_bounds, measure_limits
from radar_repr_ros.bench.dsp_stages import bench_cubes, build_stages
from radar_repr_ros.bench.timing import (
    idle_block,
    paired_block,
    start_blocks,
    summarize,
    warm_block,
)
from radar_repr_ros.config.radar_config import RadarConfig

#: the "x limit" goals: goal key -> (stage key, the most x its lower bound)
LIMIT_GOALS = {
    "rd_ra_limit": ("rd_ra", 3.0),
    "capon_limit": ("capon", 4.0),
    "cfar_limit": ("cfar", 4.0),
}


GOALS = {
    "rd_ra_limit": "RD + RA <= 3x its lower bound",
    "capon_limit": "Capon (from the range FFT) <= 4x its lower bound",
    "cfar_limit": "CA-CFAR <= 4x its lower bound",
    "capon_peer": "Capon >= 8x faster than OpenRadar aoa_capon",
}


def scaling(
    config: RadarConfig, sizes=(1, 16, 64), repeats: int = 3, stream_batches: int = 8
) -> dict[str, Any]:
    """Per-frame RD + RA cost against batch size N and the caller's thread count (torch
    intra-op + BLAS), wall time per call / N, median of ``repeats`` interleaved calls:

    * ``module``: :func:`range_doppler_azimuth_maps` (the float64 reference, whole batch at
      once, runs with the caller's threads);
    * ``RadarDSP(threads=None)``: our pipeline with the caller's threads;
    * ``RadarDSP()`` (default ``threads=1``): pinned to one thread during its calls;
    * ``iter_maps(workers=2)``: a stream of ``stream_batches`` batches of 16 through
      the second core (worker started and warmed before timing).
    """
    from threadpoolctl import threadpool_limits

    from radar_repr_ros.dsp import RadarDSP, range_doppler_azimuth_maps
    from radar_repr_ros.dsp.fused.fft import load_torch

    torch = load_torch()
    base = bench_cubes(config, 4, seed=3)
    rows = []
    pinned, free = RadarDSP(config), RadarDSP(config, threads=None)
    impls = {
        "reference (module function)": lambda x: range_doppler_azimuth_maps(x, config),
        "RadarDSP(threads=None)": free.maps,
        "RadarDSP(threads=1)": pinned.maps,
    }
    for threads in (1, 2):
        with threadpool_limits(limits=threads):
            if torch is not None:
                torch.set_num_threads(threads)
            for n in sizes:
                x = np.ascontiguousarray(np.resize(base, (n, *config.cube_shape)))
                for fn in impls.values():
                    fn(x)  # warm-up
                samples = {k: [] for k in impls}
                for r in range(repeats):
                    keys = list(impls)[r % len(impls) :] + list(impls)[: r % len(impls)]
                    for k in keys:
                        t0 = time.perf_counter()
                        impls[k](x)
                        samples[k].append((time.perf_counter() - t0) / n)
                rows.append(
                    {
                        "threads": threads,
                        "N": n,
                        **{k: 1e3 * statistics.median(v) for k, v in samples.items()},
                    }
                )
    if torch is not None:
        torch.set_num_threads(1)
    stream = [np.ascontiguousarray(np.resize(base, (16, *config.cube_shape)))] * stream_batches
    with RadarDSP(config) as dsp2:
        list(dsp2.iter_maps(stream[:1], workers=2))
        deadline = time.time() + 60
        while not dsp2._worker._poll_ready(0.2) and time.time() < deadline:
            pass
        one, two = [], []
        for _ in range(max(1, repeats - 1)):
            t0 = time.perf_counter()
            for _ in dsp2.iter_maps(stream, workers=1):
                pass
            one.append((time.perf_counter() - t0) / (16 * stream_batches))
            t0 = time.perf_counter()
            for _ in dsp2.iter_maps(stream, workers=2):
                pass
            two.append((time.perf_counter() - t0) / (16 * stream_batches))
    return {
        "rows": rows,
        "stream_frames": 16 * stream_batches,
        "stream_workers1_ms": 1e3 * statistics.median(one),
        "stream_workers2_ms": 1e3 * statistics.median(two),
    }


def _print_scaling(sc: dict[str, Any]) -> None:
    keys = [k for k in sc["rows"][0] if k not in ("threads", "N")]
    print(
        "  scaling: RD + RA wall ms per frame, median of interleaved calls "
        "(caller's torch+BLAS threads x batch N)"
    )
    print(f"  {'threads':>8}{'N':>5}" + "".join(f"{k:>26}" for k in keys))
    for row in sc["rows"]:
        print(f"  {row['threads']:>8}{row['N']:>5}" + "".join(f"{row[k]:>26.2f}" for k in keys))
    print(
        f"  stream of {sc['stream_frames']} frames in batches of 16: iter_maps workers=1 "
        f"{sc['stream_workers1_ms']:.2f} ms/frame ({1e3 / sc['stream_workers1_ms']:.0f} "
        f"frames/s), workers=2 {sc['stream_workers2_ms']:.2f} ms/frame "
        f"({1e3 / sc['stream_workers2_ms']:.0f} frames/s)"
    )


def run(args) -> int:
    from threadpoolctl import threadpool_limits

    from radar_repr_ros.dsp.allocator import tune_malloc

    tuned = False if getattr(args, "no_malloc_tuning", False) else tune_malloc()
    frames = int(getattr(args, "frames", 4))
    repeats = int(getattr(args, "repeats", 8))
    blocks = int(getattr(args, "blocks", 5) or 5)
    if frames < 1 or repeats < 1 or blocks < 3:
        raise ValueError("--frames and --repeats must be >= 1 and --blocks >= 3")
    from radar_repr_ros.dsp.fused.fft import load_torch

    torch_threads = None
    if load_torch() is not None:
        import torch

        torch_threads = torch.get_num_threads()
        torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            results = _run(frames, repeats, blocks)
    finally:
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
    results["malloc_tuned"] = tuned
    if getattr(args, "scaling", False):
        results["scaling"] = scaling(RadarConfig(), repeats=max(3, min(repeats, 5)))
    _print_table(results)
    if "scaling" in results:
        _print_scaling(results["scaling"])
    markdown = getattr(args, "markdown", None)
    if markdown:
        write_markdown(results, markdown, "radar-repr bench dsp " + _flags(args))
        print(f"wrote {markdown}")
    out = getattr(args, "json", None)
    if out:
        with open(out, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=2, sort_keys=True)
        print(f"wrote {out}")
    return 0


def _flags(args: Any) -> str:
    """The options of this run as a command line (for the generated page)."""
    parts = [f"--frames {args.frames}", f"--repeats {args.repeats}", f"--blocks {args.blocks}"]
    if getattr(args, "scaling", False):
        parts.append("--scaling")
    if getattr(args, "markdown", None):
        parts.append(f"--markdown {args.markdown}")
    return " ".join(parts)


def time_stages(
    config: RadarConfig, stages: dict[str, Any], blocks: int, repeats: int
) -> tuple[list[dict[str, Any]], dict[str, list[float]]]:
    """Run the paired blocks of every stage.  The machine's FFT/GEMM/element-wise rates are
    measured before every block and after the last one (the machine's speed drifts by tens of
    per cent over a run on a shared host: a single measurement may catch a slow minute); like
    with like, right before ours is timed warm in a block the limit kernels are timed warm too
    (the same seconds of a drifting machine): that block's bound of the stage.

    Returns ``(limits of each block, stage key -> per-block warm bounds in s)``."""
    for _, impls, _ in stages.values():
        start_blocks(impls, blocks)
    kernels = limit_kernels(config)
    limits_blocks = []
    warm_bounds: dict[str, list[float]] = {key: [] for key in stages}
    for b in range(blocks):
        limits_blocks.append(measure_limits(config, 1, kernels))
        for key, (_, impls, slow) in stages.items():
            paired_block(impls, b, max(1, repeats // slow))
            ours_impl = next(im for im in impls if im.ours)
            lim = measure_limits(config, 3, kernels)  # best of 3: a 4 us add is noisy
            warm_bounds[key].append(lower_bounds(config, lim)[key])
            warm_block(ours_impl)
            idle_block(ours_impl)
    limits_blocks.append(measure_limits(config, 1, kernels))
    return limits_blocks, warm_bounds


def best_limits(limits_blocks: list[dict[str, Any]]) -> dict[str, Any]:
    """The best rate of every kernel over the run, and which library gave it."""
    rate_keys = [k for k in limits_blocks[0] if k.endswith("_gflops") or k.endswith("_gops")]
    best = {k: max(lb[k] for lb in limits_blocks) for k in rate_keys}
    by = {k: limits_blocks[0][k] for k in limits_blocks[0] if k.endswith("_by")}
    for key in ("fft_range", "fft_doppler", "gemm"):
        by[f"{key}_by"] = next(
            lb[f"{key}_by"] for lb in limits_blocks if lb[f"{key}_gflops"] == best[f"{key}_gflops"]
        )
    return {**best, **by}


def judge_goals(out_stages: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """The goals, warm (like with like) and by the earlier releases' criterion (ours
    interleaved over the best-of-run bound), printed side by side so neither is read alone."""
    goals = {
        key: _goal_le(out_stages[stage].get("x_limit_warm"), target)
        for key, (stage, target) in LIMIT_GOALS.items()
    }
    goals["capon_peer"] = _goal_peer(out_stages["capon"], "OpenRadar", 8.0)
    goals_interleaved = {
        key: _goal_le(out_stages[stage].get("x_limit_interleaved_vs_best"), target)
        for key, (stage, target) in LIMIT_GOALS.items()
    }
    return goals, goals_interleaved


def _machine() -> str:
    import scipy

    versions = f"numpy {np.__version__} scipy {scipy.__version__}"
    try:
        import torch

        versions += f" torch {torch.__version__}"
    except ImportError:  # pragma: no cover
        pass
    cpu = f"{platform.machine()} {platform.processor() or ''}".strip()
    return f"{cpu} python {platform.python_version()} {versions}"


def _run(frames: int, repeats: int, blocks: int) -> dict[str, Any]:
    config = RadarConfig()
    notes: dict[str, str] = {}
    stages = build_stages(config, bench_cubes(config, frames), notes)
    limits_blocks, warm_bounds = time_stages(config, stages, blocks, repeats)
    limits = best_limits(limits_blocks)
    bounds = lower_bounds(config, limits)
    out_stages = {
        key: {"title": title, **summarize(impls, bounds.get(key), warm_bounds[key])}
        for key, (title, impls, _) in stages.items()
    }
    goals, goals_interleaved = judge_goals(out_stages)
    rate_keys = [k for k in limits_blocks[0] if k.endswith("_gflops") or k.endswith("_gops")]
    return {
        "frames": frames,
        "repeats": repeats,
        "blocks": blocks,
        "cube_shape": list(config.cube_shape),
        "timing": "paired: implementations interleaved call by call (rotating order) on the "
        "same frames; thread CPU time; ratios per block, median [min..max] over blocks",
        "threads": "1 (threadpoolctl BLAS/OpenMP limit, torch.set_num_threads(1), scipy.fft "
        "workers=1, FFTW 1 thread)",
        "machine": _machine(),
        "limits": limits,
        "limits_blocks": [{k: lb[k] for k in rate_keys} for lb in limits_blocks],
        "lower_bounds_ms": {k: 1e3 * v for k, v in bounds.items()},
        "stages": out_stages,
        "goals": goals,
        "goals_interleaved": goals_interleaved,
        "goal_text": GOALS,
        "notes": notes,
        "goal_basis": "x_limit_warm: ours warm / the bound at the warm rates (like with like)",
    }


def write_markdown(r: dict[str, Any], path: str, command: str) -> None:
    """The figures of one run as a Markdown page (``docs/benchmarks.md``): what was run, on
    which machine, the measured limits, every stage's table and the goals.  Written whole to a
    temporary file, then renamed: a partial page never replaces a complete one."""
    from radar_repr_ros.outputs import atomic_output

    lim = r["limits"]
    lines = [
        "# DSP benchmark figures",
        "",
        "Generated by `" + command + "`; do not edit by hand, run the command again.",
        "How to read it: the docstring of `radar_repr_ros/bench/dsp_bench.py` (paired,",
        "interleaved timing; the lower bound of each stage from this machine's measured rates).",
        "",
        f"- run: {r['frames']} frame(s) x {r['repeats']} repeats x {r['blocks']} blocks, cube "
        f"{tuple(r['cube_shape'])} complex64, {time.strftime('%Y-%m-%d', time.gmtime())}",
        f"- machine: {r['machine']}",
        f"- threads: {r['threads']}; glibc malloc tuned: {r.get('malloc_tuned')}",
        f"- measured limits (best of the run): FFT n=256 {lim['fft_range_gflops']:.1f} GFLOP/s "
        f"({lim['fft_range_by']}), FFT n=128 {lim['fft_doppler_gflops']:.1f} GFLOP/s "
        f"({lim['fft_doppler_by']}), GEMM {lim['gemm_gflops']:.1f} GFLOP/s ({lim['gemm_by']}), "
        f"element-wise {lim['elementwise_gops']:.2f} Gop/s",
        "",
        "| stage | implementation | CPU ms (interleaved) | wall ms | x peer [spread] "
        "| bound ms | warm ms | x limit warm [spread] | x limit interleaved | x limit idle |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for st in r["stages"].values():
        for i, row in enumerate(st["rows"]):
            peer, bound, warm, xl, xi, xd = _row_cells(st, row)
            label = row["label"].replace("|", "\\|")
            lines.append(
                f"| {st['title'] if i == 0 else ''} | {label} | {row['cpu_ms']:.3f} "
                f"| {row['wall_ms']:.3f} | {peer} | {bound} | {warm} | {xl} | {xi} | {xd} |"
            )
    lines += ["", "Goals (warm: like with like; interleaved: over the best-of-run bound):", ""]
    for key, text in r["goal_text"].items():

        def word(ok: bool | None) -> str:
            return "n/a" if ok is None else ("PASS" if ok else "MISS")

        lines.append(
            f"- {text}: warm {word(r['goals'].get(key))}, interleaved "
            f"{word(r['goals_interleaved'].get(key))}"
        )
    if "scaling" in r:
        sc = r["scaling"]
        keys = [k for k in sc["rows"][0] if k not in ("threads", "N")]
        lines += [
            "",
            "RD + RA wall ms per frame against the caller's threads and the batch size N:",
            "",
            "| threads | N | " + " | ".join(keys) + " |",
            "|---:|---:|" + "---:|" * len(keys),
        ]
        for row in sc["rows"]:
            cells = " | ".join(f"{row[k]:.2f}" for k in keys)
            lines.append(f"| {row['threads']} | {row['N']} | {cells} |")
        lines.append(
            f"\nStream of {sc['stream_frames']} frames in batches of 16: iter_maps workers=1 "
            f"{sc['stream_workers1_ms']:.2f} ms/frame, workers=2 "
            f"{sc['stream_workers2_ms']:.2f} ms/frame."
        )
    for k, v in r["notes"].items():
        lines.append(f"\nNote ({k}): {v}")
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")


def _goal_le(spread: dict | None, target: float) -> bool | None:
    return None if not spread else bool(spread["median"] <= target)


def _goal_peer(stage: dict, peer: str, target: float) -> bool | None:
    for row in stage["rows"]:
        if peer in row["label"] and "x_peer" in row:
            return bool(row["x_peer"]["median"] >= target)
    return None


def _range_of(r: dict[str, Any], key: str) -> str:
    vals = [lb[key] for lb in r["limits_blocks"]]
    return f"{min(vals):.1f}-{max(vals):.1f}"


def _fmt_spread(sp: dict | None) -> str:
    if not sp:
        return ""
    return f"{sp['median']:.2f}x [{sp['min']:.2f}-{sp['max']:.2f}]"


def _row_cells(st: dict[str, Any], row: dict[str, Any]) -> tuple[str, ...]:
    """The text cells of one table row: x peer (peers only); the bound, warm ms, x limit warm,
    interleaved and idle (ours only)."""
    peer = _fmt_spread(row.get("x_peer")) if not row["ours"] else ""
    bound = warm = xl = xi = xd = ""
    if row["ours"] and "lower_bound_ms" in st:
        bound = f"{st['lower_bound_ms']:.3f}"
        warm = f"{st['warm_ms']:.3f}" if "warm_ms" in st else ""
        xl = _fmt_spread(st.get("x_limit_warm"))
        xi = f"{st['x_limit']['median']:.2f}x"
        xd = f"{st['x_limit_idle']['median']:.2f}x" if "x_limit_idle" in st else ""
    return peer, bound, warm, xl, xi, xd


def _print_table(r: dict[str, Any]) -> None:
    lim = r["limits"]
    print(
        f"radar-repr bench dsp: {r['frames']} frame(s) x {r['repeats']} repeats x "
        f"{r['blocks']} blocks, cube {tuple(r['cube_shape'])} complex64, threads {r['threads']}"
    )
    print(f"  {r['machine']}")
    print(f"  timing: {r['timing']}")
    print(
        f"  measured limits: FFT {lim['fft_range_gflops']:.1f} GFLOP/s (n=256, "
        f"{lim['fft_range_by']}), {lim['fft_doppler_gflops']:.1f} GFLOP/s (n=128, "
        f"{lim['fft_doppler_by']}), GEMM {lim['gemm_gflops']:.1f} GFLOP/s ({lim['gemm_by']}), "
        f"element-wise {lim['elementwise_gops']:.2f} Gop/s (best of {len(r['limits_blocks'])} "
        f"measurements, one before each block and one after: FFT n=256 "
        f"{_range_of(r, 'fft_range_gflops')}, GEMM {_range_of(r, 'gemm_gflops')})"
    )
    print(
        f"  {'stage':<24}{'implementation':<40}{'CPU ms':>8}{'wall ms':>9}"
        f"{'x peer [spread]':>22}{'bound ms':>10}{'warm ms':>9}{'x limit warm':>22}"
        f"{'interl.':>9}{'idle':>8}"
    )
    for st in r["stages"].values():
        first = True
        for row in st["rows"]:
            stage = st["title"] if first else ""
            peer, bound, warm, xl, xi, xd = _row_cells(st, row)
            print(
                f"  {stage:<24}{row['label'][:39]:<40}{row['cpu_ms']:>8.3f}"
                f"{row['wall_ms']:>9.3f}{peer:>22}{bound:>10}{warm:>9}{xl:>22}{xi:>9}{xd:>8}"
            )
            first = False
    print(
        "  x peer = peer CPU time / ours (>1: ours faster), interleaved; x limit warm = ours "
        "called back to back on one frame / the lower bound at the rates measured warm right "
        "before, per block; interl. = ours interleaved (CPU ms column) / the same bound; idle "
        "= ours after a 5 ms sleep / the same bound; every x limit is the median of per-block "
        "ratios"
    )
    print(
        "  over the header's best-of-run bound: ours' fastest warm block "
        + "; ".join(
            f"{st['title']} {st['x_limit_warm_vs_best']:.2f}x"
            for st in r["stages"].values()
            if "x_limit_warm_vs_best" in st
        )
    )
    print(
        "  goals: warm (like with like) | interleaved over the best-of-run bound (the "
        "criterion of earlier releases):"
    )

    def word(ok):
        return "n/a " if ok is None else ("PASS" if ok else "MISS")

    for key, text in r["goal_text"].items():
        st = r["stages"].get(LIMIT_GOALS.get(key, ("",))[0], {})
        if "x_limit_warm" in st:
            inter = st["x_limit_interleaved_vs_best"]
            print(
                f"    {word(r['goals'].get(key))} warm {_fmt_spread(st['x_limit_warm'])} | "
                f"{word(r['goals_interleaved'].get(key))} interleaved "
                f"{_fmt_spread(inter)}  {text}"
            )
        else:
            print(f"    {word(r['goals'].get(key))}  {text}")
    for k, v in r["notes"].items():
        print(f"  note ({k}): {v}")
