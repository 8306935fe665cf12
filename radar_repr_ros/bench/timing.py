"""Paired, interleaved timing of several implementations of one stage (``radar-repr bench``).

Every implementation is called frame by frame, interleaved with the others in a rotating
order, on the same inputs, in one process; each call is timed by thread CPU time and wall
time.  A run is split into blocks, a ratio is computed per block and reported as the median
over blocks with its min..max spread (see :mod:`radar_repr_ros.bench.dsp_bench`).
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = [
    "process_cpu_seconds",
    "Impl",
    "warm_block",
    "idle_block",
    "start_blocks",
    "paired_block",
    "spread",
    "summarize",
]


_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def process_cpu_seconds(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, s (``/proc/PID/stat``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


@dataclass
class Impl:
    """One implementation of a stage: ``fn(inputs[k])`` for frame k."""

    label: str
    fn: Callable[[Any], Any]
    inputs: list
    ours: bool = False
    cpu: list = field(default_factory=list)  # per block: list of seconds
    wall: list = field(default_factory=list)
    warm: list = field(default_factory=list)  # ours only: per block, back-to-back median
    idle: list = field(default_factory=list)  # ours only: per block, median after a sleep


def _median_call(im: Impl, calls: int, sleep_s: float) -> float:
    """Median thread CPU time of ``calls`` calls of ``im`` on its first frame, each after
    ``sleep_s`` of sleep (0: back to back), nothing else run in between."""
    x = im.inputs[0]
    ts = []
    for _ in range(calls):
        if sleep_s:
            time.sleep(sleep_s)
        c0 = time.thread_time()
        im.fn(x)
        ts.append(time.thread_time() - c0)
    return statistics.median(ts)


def warm_block(im: Impl, calls: int = 12) -> None:
    """Ours called back to back on one frame (caches warm, as when the limits are measured):
    appends the block's median thread CPU time to ``im.warm``."""
    im.fn(im.inputs[0])
    im.warm.append(_median_call(im, calls, 0.0))


def idle_block(im: Impl, calls: int = 12, sleep_s: float = 0.005) -> None:
    """Ours after ``sleep_s`` of sleep before every call (a node at 5 Hz sleeps between
    frames): appends the block's median thread CPU time to ``im.idle``."""
    im.idle.append(_median_call(im, calls, sleep_s))


def start_blocks(impls: list[Impl], blocks: int) -> None:
    """Warm every implementation up (plans, caches, buffers) and empty its per-block samples."""
    for im in impls:
        im.fn(im.inputs[0])
        im.cpu, im.wall = [[] for _ in range(blocks)], [[] for _ in range(blocks)]


def paired_block(impls: list[Impl], b: int, repeats: int) -> None:
    """Block ``b``: ``repeats`` rounds over the frames, the implementations interleaved call by
    call in a rotating order."""
    frames = len(impls[0].inputs)
    turn = b * repeats * frames
    for _ in range(repeats):
        for k in range(frames):
            order = impls[turn % len(impls) :] + impls[: turn % len(impls)]
            turn += 1
            for im in order:
                x = im.inputs[k]
                w0, c0 = time.perf_counter(), time.thread_time()
                im.fn(x)
                c1, w1 = time.thread_time(), time.perf_counter()
                im.cpu[b].append(c1 - c0)
                im.wall[b].append(w1 - w0)


def _block_medians(samples: list[list[float]]) -> list[float]:
    return [statistics.median(s) for s in samples]


def spread(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def summarize(
    impls: list[Impl], lower_bound_s: float | None, block_bounds_s: list[float] | None = None
) -> dict[str, Any]:
    """Medians (ms) of ours and each peer, per-block ratios, and "x peer" / "x limit" as
    median with min..max over blocks (CPU time; wall time kept alongside).

    ``lower_bound_s``: the stage's bound at the best rates of the whole run;
    ``block_bounds_s``: per block, the bound at the rates measured right before ours was
    timed warm in that block.  "x limit" per block is ours (warm: ``x_limit_warm``, the goals;
    interleaved: ``x_limit``; after a sleep: ``x_limit_idle``) over that block's bound;
    ``x_limit_warm_vs_best`` is ours' fastest warm block over the best-of-run bound and
    ``x_limit_interleaved_vs_best`` ours interleaved over it (the earlier releases' criterion).
    Every "x limit" is a median of per-block ratios (not the ratio of the printed medians)."""
    ours = next(im for im in impls if im.ours)
    ours_cpu = _block_medians(ours.cpu)
    ours_wall = _block_medians(ours.wall)
    rows = []
    for im in impls:
        cpu = _block_medians(im.cpu)
        wall = _block_medians(im.wall)
        row: dict[str, Any] = {
            "label": im.label,
            "ours": im.ours,
            "cpu_ms": 1e3 * statistics.median([x for blk in im.cpu for x in blk]),
            "wall_ms": 1e3 * statistics.median([x for blk in im.wall for x in blk]),
            "cpu_ms_blocks": [1e3 * v for v in cpu],
            "wall_ms_blocks": [1e3 * v for v in wall],
        }
        if not im.ours:
            row["x_peer"] = spread([p / o for p, o in zip(cpu, ours_cpu, strict=True)])
            row["x_peer_wall"] = spread([p / o for p, o in zip(wall, ours_wall, strict=True)])
        rows.append(row)
    out: dict[str, Any] = {"rows": rows}
    if lower_bound_s:
        per_block = list(block_bounds_s) if block_bounds_s else [lower_bound_s] * len(ours_cpu)
        out["lower_bound_best_ms"] = 1e3 * lower_bound_s
        out["lower_bound_ms"] = 1e3 * statistics.median(per_block)
        out["lower_bound_ms_blocks"] = [1e3 * v for v in per_block]
        out["x_limit"] = spread([o / lb for o, lb in zip(ours_cpu, per_block, strict=True)])
        if ours.warm:
            out["warm_ms"] = 1e3 * statistics.median(ours.warm)
            out["x_limit_warm"] = spread(
                [w / lb for w, lb in zip(ours.warm, per_block, strict=True)]
            )
            out["x_limit_warm_vs_best"] = min(ours.warm) / lower_bound_s
        # the criterion of the earlier releases: ours interleaved over the best-of-run bound
        out["x_limit_interleaved_vs_best"] = spread([o / lower_bound_s for o in ours_cpu])
        if ours.idle:
            out["idle_ms"] = 1e3 * statistics.median(ours.idle)
            out["x_limit_idle"] = spread(
                [w / lb for w, lb in zip(ours.idle, per_block, strict=True)]
            )
    return out
