"""Offline evaluation of bags against MOCAP ground truth (the paper's Table II).

For each bag: read the ADC frames, compute the RD and Capon RA maps (the same core functions
as the live DSP node), run the estimators, compute the ground truth from the bag's own poses
and scene, and collect per-frame errors.  Which tasks a bag supports follows from its scene:
wall distance and forward velocity where ``task_walls`` is set (scenario 2), target distance
and angle where ``target`` is set (scenario 3).  Pure core, no rclpy.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from radar_repr_ros.tasks.baselines import DEFAULT_MIN_RANGE_M, TARGET_MAX_RANGE_M, classical_baselines
from radar_repr_ros.tasks.ground_truth import ground_truth
from radar_repr_ros.tasks.metrics import TASK_UNITS, TASKS, ErrorStats, error_stats, table2

BATCH_FRAMES = 16


@dataclass
class BagEvaluation:
    """Per-frame arrays of one bag: ``truth[task]``, ``estimates[method][task]``, ``valid[task]``."""

    path: str
    scenario: str
    tasks: list[str]
    times_s: np.ndarray
    truth: dict[str, np.ndarray]
    valid: dict[str, np.ndarray]
    estimates: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    example_maps: tuple[np.ndarray, np.ndarray] | None = None  # (rd, ra) of the middle frame
    config: object | None = None


def bag_tasks(scene: dict | None) -> list[str]:
    """Tasks a bag's scene supports (design.md section 4)."""
    if not scene:
        return []
    tasks = []
    if scene.get("task_walls"):
        tasks += ["distance", "velocity"]
    if scene.get("target"):
        tasks += ["target_distance", "target_angle"]
    return tasks


def compute_maps(reader, progress: Callable[[int], None] | None = None, **capon_options):
    """RD and RA maps of every frame of an open :class:`RadarBagReader`, batched.

    Returns ``(stamps_ns (F,), rd (F, S, C), ra (F, S, A))``."""
    from radar_repr_ros.dsp.capon import range_doppler_azimuth_maps

    cfg = reader.config
    stamps, rds, ras, batch = [], [], [], []

    def flush():
        rd, ra = range_doppler_azimuth_maps(np.stack(batch), cfg, **capon_options)
        rds.append(rd)
        ras.append(ra)
        if progress is not None:
            progress(len(batch))
        batch.clear()

    for stamp, cube in reader.iter_frames():
        stamps.append(stamp)
        batch.append(cube)
        if len(batch) == BATCH_FRAMES:
            flush()
    if batch:
        flush()
    if not stamps:
        raise ValueError(f"bag {reader.path} has no radar frames")
    return np.asarray(stamps, np.int64), np.concatenate(rds), np.concatenate(ras)


def evaluate_bag(path: str | Path, *, min_range_m: float = DEFAULT_MIN_RANGE_M,
                 target_max_range_m: float = TARGET_MAX_RANGE_M,
                 progress: Callable[[int], None] | None = None) -> BagEvaluation:
    """Classical radar baselines (method ``radar``) of one bag against its ground truth."""
    from radar_repr_ros.bag.reader import RadarBagReader

    with RadarBagReader(path) as reader:
        cfg = reader.config
        scene = reader.scene
        tasks = bag_tasks(scene)
        if not tasks:
            raise ValueError(f"bag {path} has no scene with task walls or a target: nothing to evaluate")
        pose_ns, positions, quats = reader.read_poses()
        if len(pose_ns) < 2:
            raise ValueError(f"bag {path} has no MOCAP pose stream (/mocap/pose): no ground truth")
        stamps, rd, ra = compute_maps(reader, progress)
    gt = ground_truth(pose_ns, positions, quats, stamps, scene, cfg)
    est = classical_baselines(cfg, rd, ra, min_range_m=min_range_m, target_max_range_m=target_max_range_m)
    return BagEvaluation(
        path=str(path), scenario=str(scene.get("name", "?")), tasks=tasks,
        times_s=(stamps - stamps[0]) / 1e9,
        truth={t: gt[t] for t in tasks}, valid={t: gt[f"{t}_valid"] for t in tasks},
        estimates={"radar": {t: est[t] for t in tasks}},
        example_maps=(rd[len(rd) // 2], ra[len(ra) // 2]), config=cfg)


def combine(evaluations: Iterable[BagEvaluation]) -> dict[str, dict[str, ErrorStats]]:
    """Error statistics per method and task over all bags (frames pooled)."""
    pooled: dict[str, dict[str, list]] = {}
    truth: dict[str, list] = {}
    valid: dict[str, list] = {}
    for ev in evaluations:
        for task in ev.tasks:
            truth.setdefault(task, []).append(ev.truth[task])
            valid.setdefault(task, []).append(ev.valid[task])
            for method, est in ev.estimates.items():
                pooled.setdefault(method, {}).setdefault(task, []).append(est[task])
    results: dict[str, dict[str, ErrorStats]] = {}
    for method, per_task in pooled.items():
        results[method] = {}
        for task in TASKS:
            if task in per_task:
                results[method][task] = error_stats(np.concatenate(per_task[task]), np.concatenate(truth[task]),
                                                    np.concatenate(valid[task]))
    return results


def write_report(evaluations: list[BagEvaluation], results: dict[str, dict[str, ErrorStats]],
                 out_dir: str | Path) -> list[Path]:
    """Table II (text, markdown, JSON) and one trace + histogram PNG per task into ``out_dir``."""
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.tasks.report import plot_error_histograms, plot_maps, plot_task_traces

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    (out / "table2.txt").write_text(table2(results) + "\n", encoding="utf-8")
    (out / "table2.md").write_text(table2(results, fmt="markdown") + "\n", encoding="utf-8")
    payload = {"bags": [{"path": e.path, "scenario": e.scenario, "frames": len(e.times_s), "tasks": e.tasks}
                        for e in evaluations],
               "results": {m: {t: s.as_dict() for t, s in per.items()} for m, per in results.items()}}
    (out / "results.json").write_text(json.dumps(payload, indent=2, default=float), encoding="utf-8")
    written += [out / "table2.txt", out / "table2.md", out / "results.json"]
    for ev in evaluations:
        stem = Path(ev.path).name
        if ev.example_maps is not None:
            written.append(Path(plot_maps(*ev.example_maps, ev.config or RadarConfig(), out / f"{stem}_maps.png",
                                          title=f"{stem}: frame {len(ev.times_s) // 2}")))
        for task in ev.tasks:
            unit = TASK_UNITS.get(task, "")
            ests = {m: e[task] for m, e in ev.estimates.items()}
            written.append(plot_task_traces(ev.times_s, ev.truth[task], ests, out / f"{stem}_{task}_trace.png",
                                            title=f"{stem}: {task}", unit=unit, mask=ev.valid[task]))
            written.append(plot_error_histograms(ev.truth[task], ests, out / f"{stem}_{task}_errors.png",
                                                 title=f"{stem}: {task} error", unit=unit, mask=ev.valid[task]))
    return written
