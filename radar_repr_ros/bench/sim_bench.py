"""``radar-repr bench sim``: simulator frames per second on one core.

Measures the full per-frame cost (poses at 256 chirp times, scatterer amplitudes and culling,
ranges at every chirp, the two complex GEMMs, leakage, noise, int16 quantization) for:

* a synthetic scene of exactly N visible point scatterers (default 2000, the issue's figure);
* the three scenarios (aisles, wall, target) as ``radar-repr simulate`` builds them.

The goal is >= 20 frames/s on one core for ~2000 scatterers; it is printed, not asserted.
On the synthetic scene it also times, in the same process and interleaved frame by frame, the
exact dense-GEMM synthesis (``SimOptions(synthesis="exact")``, what the simulator did before the
gridded one) and splits a gridded frame into its stages, so it says what bounds the speed.
"""

from __future__ import annotations

import json
import math
import statistics
import time
from dataclasses import dataclass

import numpy as np


def _time_frames(sim, frames: int, repeats: int) -> tuple[float, float]:
    """Median and best seconds per frame over ``repeats`` passes of ``frames`` frames."""
    sim.frame(0)  # warm caches
    per_frame = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(frames):
            sim.frame(k % 20)
        per_frame.append((time.perf_counter() - t0) / frames)
    return statistics.median(per_frame), min(per_frame)


def _synthetic_scene(n: int, seed: int = 0):
    from radar_repr_ros.sim.scene import PointScatterer, RadarMount, Scene

    rng = np.random.default_rng(seed)
    r = rng.uniform(0.5, 12.0, n)
    az = rng.uniform(-math.radians(60), math.radians(60), n)
    el = rng.uniform(-math.radians(10), math.radians(10), n)
    pts = np.stack(
        [r * np.cos(az) * np.cos(el), r * np.sin(az) * np.cos(el), 1.4 + r * np.sin(el)], 1
    )
    points = [
        PointScatterer(f"p{i}", "clutter", p, float(s))
        for i, (p, s) in enumerate(zip(pts, rng.uniform(0.05, 1.0, n), strict=True))
    ]
    return Scene("synthetic", seed, [], points, RadarMount(translation=[0, 0, 0]))


@dataclass
class _Synthetic:
    """The synthetic scene's figures: its table row, the paired exact/gridded times, the
    stages of a gridded frame."""

    row: tuple
    paired: tuple[float, float]
    stages: dict[str, float]


def _synthetic_bench(cfg, n_points: int, frames: int, repeats: int) -> _Synthetic:
    """The synthetic scene of ``n_points`` scatterers flown past at 0.3 m/s: gridded frames/s,
    exact vs gridded interleaved, and the stages of a gridded frame."""
    from radar_repr_ros.sim.synth import FrameSimulator, SimOptions
    from radar_repr_ros.sim.trajectory import Trajectory

    t = np.arange(0, 30, 0.01)
    traj = Trajectory(
        t,
        np.column_stack([0.3 * t, np.zeros_like(t), np.full_like(t, 1.4)]),
        np.zeros((len(t), 3)),
    )
    sim = FrameSimulator(
        cfg,
        _synthetic_scene(n_points),
        traj,
        options=SimOptions(cull_integrated_snr=0.0),
        start_time_s=0.5,
    )
    med, best = _time_frames(sim, frames, repeats)
    k = sim.frame(0)[2]["synthesized"]
    row = ("synthetic", n_points, k, med, best)
    exact = FrameSimulator(
        cfg,
        _synthetic_scene(n_points),
        traj,
        options=SimOptions(cull_integrated_snr=0.0, synthesis="exact"),
        start_time_s=0.5,
    )
    paired = _paired(exact, sim, frames * repeats)
    return _Synthetic(row, paired, _stages(sim, frames * repeats))


def _scenario_rows(cfg, frames: int, repeats: int) -> list[tuple]:
    """A table row per scenario, as ``radar-repr simulate`` builds it (25 frames, seed 1)."""
    from radar_repr_ros.sim.scenarios import FLIGHT_SCENARIOS, build_scenario
    from radar_repr_ros.sim.synth import FrameSimulator

    rows = []
    for name in FLIGHT_SCENARIOS:
        setup = build_scenario(name, 25, 1, cfg)
        sim = FrameSimulator(
            cfg, setup.scene, setup.trajectory, start_time_s=setup.first_frame_time_s
        )
        med, best = _time_frames(sim, frames, repeats)
        st = sim.frame(5)[2]
        rows.append((name, st["scatterers"], st["synthesized"], med, best))
    return rows


def _print_rows(rows: list[tuple]) -> None:
    print(
        "simulator frames/s, one core (BLAS limited to 1 thread; the simulator is numpy-only), "
        "full 128 x 8 x 256 int16 frame"
    )
    print(
        f"{'scene':<10} {'scatterers':>10} {'synthesized':>11} {'ms/frame':>9} {'frames/s':>9} "
        f"{'best pass':>10}"
    )
    for name, n_scene, n_syn, med, best in rows:
        print(
            f"{name:<10} {n_scene:>10} {n_syn:>11} {med * 1e3:>9.1f} {1 / med:>9.1f} "
            f"{1 / best:>10.1f}"
        )


def _print_verdicts(syn: _Synthetic, n_points: int, n_paired: int) -> None:
    """The 20 frames/s goal, exact vs gridded, and what bounds a gridded frame."""
    fps, fps_best = 1 / syn.row[3], 1 / syn.row[4]
    verdict = "PASS" if fps >= 20 else f"MISS (x{20 / fps:.2f} short)"
    print(
        f"goal: >= 20 frames/s for {n_points} scatterers: {fps:.1f} frames/s (median pass; best "
        f"pass {fps_best:.1f}, what a quiet core gives when other processes share this machine) "
        f"-> {verdict}"
    )
    t_exact, t_grid = syn.paired
    print(
        f"paired, same process, interleaved ({n_paired} frames each): exact dense GEMM "
        f"{t_exact * 1e3:.1f} ms, gridded {t_grid * 1e3:.1f} ms per frame -> "
        f"x{t_exact / t_grid:.2f}"
    )
    stages = syn.stages
    total = sum(stages.values())
    print(
        "where a gridded frame's time goes (synthetic scene, medians): "
        + ", ".join(
            f"{name} {t * 1e3:.1f} ms ({100 * t / total:.0f} %)" for name, t in stages.items()
        )
    )
    print(f"bound: {max(stages, key=stages.get)}")


def _write_json(out: str, rows: list[tuple]) -> None:
    with open(out, "w", encoding="utf-8") as fh:
        json.dump(
            [
                {
                    "scene": r[0],
                    "scatterers": r[1],
                    "synthesized": r[2],
                    "ms_per_frame": r[3] * 1e3,
                    "frames_per_s": 1 / r[3],
                }
                for r in rows
            ],
            fh,
            indent=2,
        )


def run(args) -> int:
    from threadpoolctl import threadpool_limits

    from radar_repr_ros.config import RadarConfig

    frames = _count(args, "frames", 10)
    repeats = _count(args, "repeats", 3)
    n_points = _count(args, "scatterers", 2000)
    cfg = RadarConfig()
    if not getattr(args, "no_malloc_tuning", False):
        from radar_repr_ros.dsp.allocator import tune_malloc

        tune_malloc()  # as radar-repr simulate does: reuse freed heap instead of fresh mmap pages
    with threadpool_limits(1):  # the simulator is numpy-only (no torch)
        syn = _synthetic_bench(cfg, n_points, frames, repeats)
        rows = [syn.row] + _scenario_rows(cfg, frames, repeats)
    _print_rows(rows)
    _print_verdicts(syn, n_points, frames * repeats)
    out = getattr(args, "json", None)
    if out:
        _write_json(out, rows)
    return 0


def _count(args, name: str, default: int) -> int:
    """A positive count from the command line (None: the default); anything else is refused."""
    value = getattr(args, name, None)
    if value is None:
        return default
    if int(value) < 1:
        raise ValueError(f"--{name} must be >= 1, got {value}")
    return int(value)


def _paired(a, b, n: int) -> tuple[float, float]:
    """Median seconds per frame of simulators ``a`` and ``b``, interleaved frame by frame (so
    both see the same load from other processes)."""
    ta, tb = [], []
    for k in range(n):
        for sim, out in ((a, ta), (b, tb)):
            t0 = time.perf_counter()
            sim.frame(k % 20)
            out.append(time.perf_counter() - t0)
    return statistics.median(ta), statistics.median(tb)


def _stages(sim, n: int) -> dict[str, float]:
    """Median seconds of a frame's stages: geometry (poses, amplitudes, ranges at 256 chirps),
    the gridded sum of tones (phasors, spreading GEMMs, FFT), and the rest (noise, leakage, I/Q,
    int16 quantization) as the frame's remainder."""
    from radar_repr_ros.sim.synth import synthesize_cube

    geo, tones, whole = [], [], []
    for k in range(n):
        t0 = time.perf_counter()
        scat, _ = sim.frame_scatterers(k % 20)
        t1 = time.perf_counter()
        synthesize_cube(sim.config, scat, None, sim.options)
        t2 = time.perf_counter()
        sim.frame(k % 20)
        t3 = time.perf_counter()
        geo.append(t1 - t0)
        tones.append(t2 - t1)
        whole.append(t3 - t2)
    g, s, w = statistics.median(geo), statistics.median(tones), statistics.median(whole)
    return {
        "scatterer geometry": g,
        "sum of tones (gridded)": s,
        "noise + leakage + quantization": max(w - g - s, 0.0),
    }
