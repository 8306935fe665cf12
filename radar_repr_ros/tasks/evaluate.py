"""Offline evaluation of bags against MOCAP ground truth (the paper's Table II).

For each bag, frames stream through in batches of ``BATCH_FRAMES``: the ADC cubes of a batch are
decoded, mapped once by :class:`radar_repr_ros.dsp.RadarDSP` when some estimator needs the RD
or RA map (the same DSP as the live nodes), every
:class:`~radar_repr_ros.tasks.estimators.Estimator` runs on the batch, and the cubes and maps are
dropped.  Only per-frame estimates (a few floats) and one example map pair (the middle frame, for
the report) outlive a batch, so peak memory does not grow with the bag.  The ground truth comes
from the bag's own poses and scene.  Which tasks a bag supports follows from its scene: wall
distance and forward velocity where ``task_walls`` is set (scenario 2), target distance and angle
where ``target`` is set (scenario 3).  Frames without a MOCAP pose (after the last pose, before
the first, inside a gap over 50 ms) are excluded from the metrics with one warning per bag, and
counted (``pose_gap_frames``, as the live evaluator).
Pure core, no rclpy (learned estimators import torch, lazily, through radar_repr_ros.models).
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from radar_repr_ros.outputs import atomic_output
from radar_repr_ros.tasks.baselines import DEFAULT_MIN_RANGE_M, TARGET_MAX_RANGE_M
from radar_repr_ros.tasks.estimators import ClassicalEstimator, Estimator, FrameBatch
from radar_repr_ros.tasks.ground_truth import DEFAULT_MAX_GAP_S, clean_pose_stream, ground_truth
from radar_repr_ros.tasks.metrics import TASK_UNITS, TASKS, ErrorStats, error_stats, table2

BATCH_FRAMES = 16


@dataclass
class BagEvaluation:
    """Per-frame arrays of one bag: ``truth[task]``, ``estimates[method][task]``,
    ``valid[task]``."""

    path: str
    scenario: str
    tasks: list[str]
    times_s: np.ndarray
    truth: dict[str, np.ndarray]
    valid: dict[str, np.ndarray]
    estimates: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    example_maps: tuple[np.ndarray, np.ndarray] | None = None  # (rd, ra) of the middle frame
    config: object | None = None
    pose_gap_frames: int = (
        0  # frames excluded for lack of a MOCAP pose (outside the stream or in a gap)
    )


def bag_tasks(scene: dict | None) -> list[str]:
    """Tasks a bag's scene supports: (i)-(ii) with task walls, (iii)-(iv) with a target."""
    if not scene:
        return []
    tasks = []
    if scene.get("task_walls"):
        tasks += ["distance", "velocity"]
    if scene.get("target"):
        tasks += ["target_distance", "target_angle"]
    return tasks


def iter_batches(reader, batch_frames: int = BATCH_FRAMES):
    """``(index of the first frame, stamps (n,) int64, cubes (n, C, V, S) complex64)`` per batch of
    an open :class:`RadarBagReader`, in bag order.  Raises ValueError naming the bag when a frame's
    stamp is not after the previous one (ground truth and the velocity task need time order)."""
    stamps, cubes, first, last = [], [], 0, None
    for i, (stamp, cube) in enumerate(reader.iter_frames()):
        if last is not None and stamp <= last:
            raise ValueError(
                f"bag {reader.path}: radar frame {i} has stamp {stamp} ns, not after frame {i - 1}"
                f" ({last} ns); frames must be in strictly increasing stamp order"
            )
        last = stamp
        stamps.append(stamp)
        cubes.append(cube)
        if len(cubes) == batch_frames:
            yield first, np.asarray(stamps, np.int64), np.stack(cubes)
            first += len(cubes)
            stamps, cubes = [], []
    if cubes:
        yield first, np.asarray(stamps, np.int64), np.stack(cubes)


def _no_truth_reason(pose_ns, positions, quats, stamps: np.ndarray, tasks: Sequence[str]) -> str:
    """Why no frame of a bag has a valid ground truth, in a few words."""
    t, _p, _q = clean_pose_stream(pose_ns, positions, quats)
    if t.size == 0:
        return (
            f"none of its {len(pose_ns)} MOCAP poses has a finite position "
            "and a non-zero quaternion"
        )
    if t.size == 1:
        return f"its MOCAP poses all share one stamp ({t[0]} ns), nothing to interpolate"
    if t[-1] < stamps[0] or t[0] > stamps[-1]:
        return (
            f"its MOCAP poses ({t[0] * 1e-9:.3f}-{t[-1] * 1e-9:.3f} s) do not overlap its radar "
            f"frames ({stamps[0] * 1e-9:.3f}-{stamps[-1] * 1e-9:.3f} s)"
        )
    return (
        f"no frame has a valid ground truth for {', '.join(tasks)} (MOCAP gaps over 50 ms, "
        "or no task wall in front of the radar)"
    )


def _pose_gap_warning(
    path, pose_ns, positions, quats, eval_ns: np.ndarray, pose_valid: np.ndarray
) -> str:
    """One sentence: how many frames of a bag have no MOCAP pose, and where they lie."""
    t, _p, _q = clean_pose_stream(pose_ns, positions, quats)
    missing = ~pose_valid
    after = int(np.count_nonzero(missing & (eval_ns > t[-1])))
    before = int(np.count_nonzero(missing & (eval_ns < t[0])))
    inside = int(np.count_nonzero(missing)) - after - before
    where = [
        f"{n} {label}"
        for n, label in (
            (after, "after the last pose"),
            (before, "before the first pose"),
            (inside, f"inside gaps over {DEFAULT_MAX_GAP_S * 1e3:.0f} ms"),
        )
        if n
    ]
    return (
        f"bag {path}: {int(np.count_nonzero(missing))} of {len(pose_valid)} frames have no MOCAP "
        f"pose ({', '.join(where)}) and are excluded from the metrics"
    )


@dataclass
class _BagInputs:
    """What :func:`evaluate_bag` takes from an open bag besides its frames."""

    config: Any
    scene: dict
    tasks: list[str]
    pose_ns: np.ndarray
    positions: np.ndarray
    quats: np.ndarray


@dataclass
class _Streamed:
    """What outlives the batches of a bag: stamps, per-frame estimates, one example map pair."""

    example_index: int
    parts: dict[str, dict[str, list[np.ndarray]]]
    stamps_parts: list[np.ndarray] = field(default_factory=list)
    example: tuple[np.ndarray, np.ndarray] | None = None


def _checked_estimators(
    estimators: Sequence[Estimator] | None, min_range_m: float, target_max_range_m: float
) -> tuple[Sequence[Estimator], frozenset[str]]:
    """The estimators to run (default: the classical baselines) and the inputs they need."""
    if estimators is None:
        estimators = [ClassicalEstimator(min_range_m, target_max_range_m)]
    if not estimators:
        raise ValueError("no estimator to evaluate")
    names = [e.name for e in estimators]
    if len(set(names)) != len(names):
        raise ValueError(f"estimator names must be unique, got {names}")
    return estimators, frozenset().union(*(e.needs for e in estimators))


def _bag_inputs(reader, path: str | Path) -> _BagInputs:
    """Config, scene, tasks and MOCAP poses of an open bag; ValueError when it has no task scene
    or no pose stream."""
    cfg = reader.config
    scene = reader.scene
    tasks = bag_tasks(scene)
    if scene is None or not tasks:
        raise ValueError(
            f"bag {path} has no scene with task walls or a target: nothing to evaluate"
        )
    pose_ns, positions, quats = reader.read_poses()
    if len(pose_ns) < 2:
        raise ValueError(f"bag {path} has no MOCAP pose stream (/mocap/pose): no ground truth")
    return _BagInputs(cfg, scene, tasks, pose_ns, positions, quats)


def _bag_dsp(cfg, dsp_pool: dict | None, backend: str):
    """A :class:`RadarDSP` for ``cfg``: new, or shared through ``dsp_pool`` (keyed by config)."""
    from radar_repr_ros.dsp import RadarDSP

    key = cfg.to_json()
    if dsp_pool is None:
        return RadarDSP(cfg, backend=backend)
    return dsp_pool.get(key) or dsp_pool.setdefault(key, RadarDSP(cfg, backend=backend))


def _collect_estimates(
    estimators: Sequence[Estimator], batch: FrameBatch, n: int, parts: dict
) -> None:
    """Run every estimator on ``batch`` (``n`` frames), appending its values to ``parts``."""
    for est in estimators:
        for task, values in est.estimate(batch).items():
            values = np.asarray(values, np.float64)
            if values.shape != (n,):
                raise ValueError(
                    f"estimator {est.name!r} returned shape {values.shape} for"
                    f" {task!r}, expected ({n},)"
                )
            parts[est.name].setdefault(task, []).append(values)


def _stream_estimates(
    reader,
    cfg,
    estimators: Sequence[Estimator],
    needs: frozenset[str],
    dsp,
    batch_frames: int,
    workers: int,
    progress: Callable[[int], None] | None,
) -> _Streamed:
    """Every estimator over the bag's frames, batch by batch; the maps of a batch never outlive
    it."""
    streamed = _Streamed(max(0, reader.frame_count // 2), {e.name: {} for e in estimators})
    batches = (
        (first, FrameBatch(cfg, stamps, cubes=cubes))
        for first, stamps, cubes in iter_batches(reader, batch_frames)
    )
    if {"rd", "ra"} & needs:
        stream = dsp.iter_maps(batches, workers, cubes=lambda item: item[1].cubes)
    else:
        stream = ((item, None, None) for item in batches)
    for (first, batch), rd, ra in stream:
        stamps, cubes = batch.stamps_ns, batch.cubes
        batch.rd, batch.ra = rd, ra
        holds_example = first <= streamed.example_index < first + len(stamps)
        _collect_estimates(estimators, batch, len(stamps), streamed.parts)
        if holds_example or streamed.example is None:
            k = streamed.example_index - first if holds_example else len(stamps) - 1
            if batch.rd is not None:
                streamed.example = (batch.rd[k].copy(), batch.ra[k].copy())
            else:
                rd1, ra1 = dsp.maps(cubes[k])
                streamed.example = (rd1, ra1)
        streamed.stamps_parts.append(stamps)
        del batch, cubes  # the maps of a batch never outlive it
        if progress is not None:
            progress(len(stamps))
    return streamed


def _checked_ground_truth(path: str | Path, bag: _BagInputs, stamps: np.ndarray) -> dict:
    """Ground truth at the frame stamps; ValueError when no frame has one for any task."""
    gt = ground_truth(bag.pose_ns, bag.positions, bag.quats, stamps, bag.scene, bag.config)
    if not any(np.any(gt[f"{t}_valid"]) for t in bag.tasks):
        raise ValueError(
            f"bag {path}: zero evaluable frames of {len(stamps)}:"
            f" {_no_truth_reason(bag.pose_ns, bag.positions, bag.quats, stamps, bag.tasks)}"
        )
    return gt


def evaluate_bag(
    path: str | Path,
    estimators: Sequence[Estimator] | None = None,
    *,
    min_range_m: float = DEFAULT_MIN_RANGE_M,
    target_max_range_m: float = TARGET_MAX_RANGE_M,
    dsp=None,
    progress: Callable[[int], None] | None = None,
    batch_frames: int = BATCH_FRAMES,
    workers: int = 1,
    dsp_pool: dict | None = None,
    backend: str = "auto",
) -> BagEvaluation:
    """Every estimator of one bag against its ground truth, streamed batch by batch.

    ``estimators`` default to the classical baselines alone (``ClassicalEstimator(min_range_m,
    target_max_range_m)``).  ``dsp``: a :class:`RadarDSP` for the bag's config (default: a new one
    with ``backend``: "auto", "torch" or "numpy", see :class:`radar_repr_ros.dsp.RadarDSP`).
    Raises ValueError (naming the bag) when the bag has no task scene, no pose stream, frames out
    of stamp order, or no frame with a valid ground truth."""
    from radar_repr_ros.bag.reader import RadarBagReader

    estimators, needs = _checked_estimators(estimators, min_range_m, target_max_range_m)
    with RadarBagReader(path) as reader:
        bag = _bag_inputs(reader, path)
        if dsp is None:  # also for the report's example map when no estimator needs maps
            dsp = _bag_dsp(bag.config, dsp_pool, backend)
        streamed = _stream_estimates(
            reader, bag.config, estimators, needs, dsp, batch_frames, workers, progress
        )
    if not streamed.stamps_parts:
        raise ValueError(f"bag {path} has no radar frames")
    stamps = np.concatenate(streamed.stamps_parts)
    gt = _checked_ground_truth(path, bag, stamps)
    pose_gap_frames = int(np.count_nonzero(~gt["pose_valid"]))
    if pose_gap_frames:
        warnings.warn(
            _pose_gap_warning(
                path, bag.pose_ns, bag.positions, bag.quats, gt["eval_stamps_ns"], gt["pose_valid"]
            ),
            stacklevel=2,
        )
    nan = np.full(len(stamps), np.nan)
    return BagEvaluation(
        path=str(path),
        scenario=str(bag.scene.get("name", "?")),
        tasks=bag.tasks,
        times_s=(stamps - stamps[0]) / 1e9,
        truth={t: gt[t] for t in bag.tasks},
        valid={t: gt[f"{t}_valid"] for t in bag.tasks},
        estimates={
            name: {t: (np.concatenate(per[t]) if t in per else nan.copy()) for t in bag.tasks}
            for name, per in streamed.parts.items()
        },
        example_maps=streamed.example,
        config=bag.config,
        pose_gap_frames=pose_gap_frames,
    )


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
                results[method][task] = error_stats(
                    np.concatenate(per_task[task]),
                    np.concatenate(truth[task]),
                    np.concatenate(valid[task]),
                )
    return results


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (strict JSON has no NaN /
    Infinity)."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(float(value)) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    return value


#: The paper's Fig. 6 (wall distance: radar, CVAE, RDVAE) and Fig. 7 (target angle: radar, CVAE,
#: RAVAE).
PAPER_FIGURES = {
    "fig6_distance": ("distance", ("radar", "CVAE", "RDVAE")),
    "fig7_angle": ("target_angle", ("radar", "CVAE", "RAVAE")),
}


#: Suffixes of the files :func:`write_report` writes (the only ones it ever removes).
REPORT_SUFFIXES = (".png", ".txt", ".md", ".json")


def report_stems(paths: Sequence[str]) -> list[str]:
    """A distinct file-name stem per bag: the bag's name; its parent folder's name in front where
    two bags share a name (``d1/B``, ``d2/B`` -> ``d1_B``, ``d2_B``); its 1-based position
    appended where that still collides (the same bag twice)."""
    names = [Path(os.path.abspath(p)).name or "bag" for p in paths]
    counts = Counter(names)
    stems = [
        f"{Path(os.path.abspath(p)).parent.name}_{n}" if counts[n] > 1 else n
        for p, n in zip(paths, names, strict=True)
    ]
    unique: list[str] = []
    for i, stem in enumerate(stems):
        while stem in unique:
            stem = f"{stem}_{i + 1}"
        unique.append(stem)
    return unique


def previous_report_files(out: Path) -> list[Path]:
    """The files an earlier :func:`write_report` listed in ``out/results.json`` (its ``files``):
    plain names inside ``out`` with a :data:`REPORT_SUFFIXES` suffix; [] without a readable
    list."""
    from ..jsonio import load_json_file

    try:  # an earlier run's, or any file put there: bounded (a deep one raised RecursionError)
        listed = load_json_file(out / "results.json").get("files", [])
    except (OSError, ValueError):
        return []
    if not isinstance(listed, list):
        return []
    return [
        out / name
        for name in listed
        if isinstance(name, str)
        and name == Path(name).name
        and name not in ("", ".", "..")
        and name.endswith(REPORT_SUFFIXES)
        and (out / name).is_file()
    ]


def _write_tables(out: Path, results: dict[str, dict[str, ErrorStats]]) -> list[Path]:
    """Table II as text and markdown."""
    (out / "table2.txt").write_text(table2(results) + "\n", encoding="utf-8")
    (out / "table2.md").write_text(table2(results, fmt="markdown") + "\n", encoding="utf-8")
    return [out / "table2.txt", out / "table2.md"]


def _plot_bag(out: Path, ev: BagEvaluation, stem: str) -> list[Path]:
    """A bag's example map pair, then a trace and an error histogram per task."""
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.tasks.report import plot_error_histograms, plot_maps, plot_task_traces

    written = []
    if ev.example_maps is not None:
        written.append(
            Path(
                plot_maps(
                    *ev.example_maps,
                    ev.config or RadarConfig(),
                    str(out / f"{stem}_maps.png"),
                    title=f"{stem}: frame {len(ev.times_s) // 2}",
                )
            )
        )
    for task in ev.tasks:
        unit = TASK_UNITS.get(task, "")
        ests = {m: e[task] for m, e in ev.estimates.items()}
        written.append(
            Path(
                plot_task_traces(
                    ev.times_s,
                    ev.truth[task],
                    ests,
                    str(out / f"{stem}_{task}_trace.png"),
                    title=f"{stem}: {task}",
                    unit=unit,
                    mask=ev.valid[task],
                    quantity=task.replace("_", " "),
                )
            )
        )
        written.append(
            Path(
                plot_error_histograms(
                    ev.truth[task],
                    ests,
                    str(out / f"{stem}_{task}_errors.png"),
                    title=f"{stem}: {task} error",
                    unit=unit,
                    mask=ev.valid[task],
                )
            )
        )
    return written


def _plot_paper_figure(
    out: Path, evaluations: list[BagEvaluation], fig_name: str, task: str, rows: Sequence[str]
) -> Path | None:
    """The paper's figure ``fig_name`` (``task`` over time, ``rows``) from the first bag with the
    task; None without one."""
    from radar_repr_ros.tasks.report import plot_task_traces

    fig_ev = next((e for e in evaluations if task in e.tasks), None)
    if fig_ev is None:
        return None
    shown = [m for m in rows if m in fig_ev.estimates]
    if not any(m != "radar" for m in shown):
        # none of the paper's learned rows ran: show the ones that did
        shown += [m for m in fig_ev.estimates if m not in shown]
    ests = {m: fig_ev.estimates[m][task] for m in shown}
    return Path(
        plot_task_traces(
            fig_ev.times_s,
            fig_ev.truth[task],
            ests,
            str(out / f"{fig_name}.png"),
            title=f"{Path(fig_ev.path).name}: {task} over time (simulated; paper Fig. "
            f"{fig_name[3]})",
            unit=TASK_UNITS.get(task, ""),
            mask=fig_ev.valid[task],
            quantity=task.replace("_", " "),
        )
    )


def _results_payload(
    evaluations: list[BagEvaluation],
    stems: list[str],
    results: dict[str, dict[str, ErrorStats]],
    written: list[Path],
) -> dict:
    """The content of ``results.json``: bags, Table II, frames without a pose, files written."""
    return {
        "bags": [
            {
                "path": e.path,
                "scenario": e.scenario,
                "frames": len(e.times_s),
                "tasks": e.tasks,
                "report_stem": stem,
            }
            for e, stem in zip(evaluations, stems, strict=True)
        ],
        "results": {m: {t: s.as_dict() for t, s in per.items()} for m, per in results.items()},
        "pose_gap_frames": sum(int(e.pose_gap_frames) for e in evaluations),
        "files": [p.name for p in written],
    }


def write_report(
    evaluations: list[BagEvaluation],
    results: dict[str, dict[str, ErrorStats]],
    out_dir: str | Path,
) -> list[Path]:
    """Table II (text, markdown, JSON), one trace + histogram PNG per bag and task, an example map
    per bag, and the paper's Fig. 6 / Fig. 7 (first bag with the task) into ``out_dir``.

    Each bag's PNGs carry a stem of its own (:func:`report_stems`).  The files of a previous report
    in ``out_dir`` (those its ``results.json`` lists under ``files``) are removed first; no other
    file there is touched.  ``results.json`` is written last, atomically, with ``files`` (every
    name written, itself included) and ``pose_gap_frames`` (the bags' frames without a MOCAP pose).
    Returns the paths written, each once."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for stale in previous_report_files(out):
        stale.unlink()
    written = _write_tables(out, results)
    stems = report_stems([e.path for e in evaluations])
    for ev, stem in zip(evaluations, stems, strict=True):
        written += _plot_bag(out, ev, stem)
    for fig_name, (task, rows) in PAPER_FIGURES.items():
        figure = _plot_paper_figure(out, evaluations, fig_name, task, rows)
        if figure is not None:
            written.append(figure)
    written.append(out / "results.json")
    written = list(dict.fromkeys(written))
    payload = _results_payload(evaluations, stems, results, written)
    with atomic_output(out / "results.json") as tmp:
        tmp.write_text(json.dumps(json_safe(payload), indent=2, allow_nan=False), encoding="utf-8")
    return written
