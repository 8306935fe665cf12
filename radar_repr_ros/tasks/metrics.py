"""Error statistics of the paper's Table II, and the table formatter.  Pure numpy.

The error is SIGNED: ``error = estimate - truth`` (a positive median means overestimation, as for
the paper's radar distance baseline).  Percentiles use numpy's default ("linear") method, so
for errors [1, -1, 2, -2, 0]: q25 = -1, q75 = 1, IQR = 2, median = 0, RMSE = sqrt(2).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from radar_repr_ros.tasks.ground_truth import TASK_UNITS, TASKS

TASK_TITLES: dict[str, str] = {
    "distance": "Distance (i)",
    "velocity": "Velocity (ii)",
    "target_distance": "Target Distance (iii)",
    "target_angle": "Target Angle (iv)",
}
STAT_COLUMNS: tuple[tuple[str, str], ...] = (
    ("rmse", "RMSE"),
    ("median", "Med."),
    ("iqr", "IntQuart."),
)


@dataclass(frozen=True)
class ErrorStats:
    """Statistics of ``estimate - truth`` over the evaluated frames.

    ``count``: frames with a finite estimate and a valid truth (the statistics use these);
    ``misses``: frames with a valid truth but a NaN/inf estimate (excluded from the statistics);
    ``rmse``, ``mean``, ``median``, ``q25``, ``q75``, ``iqr`` (= q75 - q25), ``mae`` in the task
    unit; ``outlier_fraction``: share of the counted frames with ``|error| > outlier_threshold``
    (NaN when no threshold was given).  All statistics are NaN when ``count == 0``.
    """

    count: int
    misses: int
    rmse: float
    mean: float
    median: float
    q25: float
    q75: float
    iqr: float
    mae: float
    outlier_threshold: float | None = None
    outlier_fraction: float = math.nan

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    def summary_text(self) -> str:
        """``n=... rmse=... median=... iqr=...``: the evaluator's running figures as one
        ``/diagnostics`` value (:func:`parse_summary_text` reads it back)."""
        return f"n={self.count} rmse={self.rmse:.4g} median={self.median:.4g} iqr={self.iqr:.4g}"


SUMMARY_KEYS = ("n", "rmse", "median", "iqr")


def parse_summary_text(text: str) -> dict[str, float]:
    """``{"n", "rmse", "median", "iqr"}`` of an :meth:`ErrorStats.summary_text` (ValueError for
    any other text)."""
    try:
        values = dict(part.split("=", 1) for part in str(text).split())
        return {key: float(values[key]) for key in SUMMARY_KEYS}
    except (KeyError, ValueError):
        raise ValueError(f"not a metrics summary: {text!r}") from None


def error_stats(
    estimate: Any, truth: Any, mask: Any = None, outlier_threshold: float | None = None
) -> ErrorStats:
    """Statistics of the signed error ``estimate - truth`` (1-D arrays of equal length).

    ``mask`` (bool, same length) selects the evaluated frames (e.g. the ground-truth validity
    mask or the test split); frames whose truth is not finite are excluded too.  Among the
    selected frames, a non-finite estimate is a MISS: counted in ``misses``, excluded from the
    statistics.  ``outlier_threshold`` (> 0, task unit) enables ``outlier_fraction``.
    """
    est = np.asarray(estimate, float)
    tru = np.asarray(truth, float)
    if est.ndim != 1 or tru.ndim != 1 or est.shape != tru.shape:
        raise ValueError(
            f"estimate and truth must be 1-D arrays of equal length, got shapes"
            f" {est.shape} and {tru.shape}"
        )
    sel = np.isfinite(tru)
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != tru.shape or m.dtype != bool:
            raise ValueError(
                f"mask must be a bool array of shape {tru.shape}, got {m.dtype} {m.shape}"
            )
        sel &= m
    if outlier_threshold is not None and not (
        outlier_threshold > 0 and math.isfinite(outlier_threshold)
    ):
        raise ValueError(
            f"outlier_threshold must be a positive finite number, got {outlier_threshold!r}"
        )
    hit = sel & np.isfinite(est)
    misses = int(np.count_nonzero(sel & ~np.isfinite(est)))
    err = est[hit] - tru[hit]
    n = int(err.size)
    if n == 0:
        nan = math.nan
        return ErrorStats(0, misses, nan, nan, nan, nan, nan, nan, nan, outlier_threshold, nan)
    q25, med, q75 = (float(v) for v in np.percentile(err, [25.0, 50.0, 75.0]))
    outliers = (
        float(np.count_nonzero(np.abs(err) > outlier_threshold)) / n
        if outlier_threshold is not None
        else math.nan
    )
    return ErrorStats(
        count=n,
        misses=misses,
        rmse=float(np.sqrt(np.mean(err**2))),
        mean=float(np.mean(err)),
        median=med,
        q25=q25,
        q75=q75,
        iqr=q75 - q25,
        mae=float(np.mean(np.abs(err))),
        outlier_threshold=outlier_threshold,
        outlier_fraction=outliers,
    )


def evaluate_methods(
    estimates: Mapping[str, Mapping[str, Any]],
    truth: Mapping[str, Any],
    mask: Any = None,
    tasks: Sequence[str] = TASKS,
    outlier_thresholds: Mapping[str, float] | None = None,
) -> dict[str, dict[str, ErrorStats]]:
    """``{method: {task: ErrorStats}}`` for ``estimates = {method: {task: (F,) array}}``.

    ``truth`` is the dict of :func:`ground_truth` (``truth[task]`` and ``truth[task + "_valid"]``);
    ``mask`` (bool (F,), e.g. the test split) is ANDed with each task's validity mask.  Tasks a
    method does not estimate are left out of its row.
    """
    thresholds = dict(outlier_thresholds or {})
    results: dict[str, dict[str, ErrorStats]] = {}
    for method, per_task in estimates.items():
        row: dict[str, ErrorStats] = {}
        for task in tasks:
            if task not in per_task or task not in truth:
                continue
            valid = np.asarray(
                truth.get(task + "_valid", np.isfinite(np.asarray(truth[task], float)))
            )
            if mask is not None:
                valid = valid & np.asarray(mask, bool)
            row[task] = error_stats(per_task[task], truth[task], valid, thresholds.get(task))
        results[method] = row
    return results


def _stat_value(stats: Any, key: str) -> float:
    if stats is None:
        return math.nan
    if isinstance(stats, ErrorStats):
        return float(getattr(stats, key))
    return float(stats[key])


def _fmt(value: float, digits: int) -> str:
    return "-" if not math.isfinite(value) else f"{value:.{digits}f}"


def table2(
    results: Mapping[str, Mapping[str, Any]],
    tasks: Sequence[str] = TASKS,
    digits: int = 2,
    fmt: str = "text",
) -> str:
    """Table shaped like the paper's Table II: rows = methods, columns = task x (RMSE, Med.,
    IntQuart.).

    ``results``: ``{method: {task: ErrorStats or dict with rmse/median/iqr}}`` (as returned by
    :func:`evaluate_methods`); a missing task prints "-".  ``fmt`` "text" (aligned columns) or
    "markdown".  Units follow the tasks (m, m/s, m, rad).  Returns the table as a string.
    """
    if fmt not in ("text", "markdown"):
        raise ValueError(f"fmt must be 'text' or 'markdown', got {fmt!r}")
    for task in tasks:
        if task not in TASK_TITLES:
            raise ValueError(f"unknown task {task!r}; known: {', '.join(TASK_TITLES)}")
    header1 = ["model"] + [f"{TASK_TITLES[t]} [{TASK_UNITS[t]}]" for t in tasks]
    header2 = ["model"] + [label for _ in tasks for _key, label in STAT_COLUMNS]
    rows = []
    for method, per_task in results.items():
        cells = [str(method)]
        for task in tasks:
            stats = per_task.get(task)
            cells += [_fmt(_stat_value(stats, key), digits) for key, _label in STAT_COLUMNS]
        rows.append(cells)
    ncol = 3
    if fmt == "markdown":
        head = ["model"] + [
            f"{TASK_TITLES[t]} {label}" for t in tasks for _k, label in STAT_COLUMNS
        ]
        lines = [
            "| " + " | ".join(head) + " |",
            "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|",
        ]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        return "\n".join(lines) + "\n"
    # text: first column then groups of three.
    w0 = max([len(header2[0])] + [len(r[0]) for r in rows])
    widths = [max([len(header2[i])] + [len(r[i]) for r in rows]) for i in range(1, len(header2))]
    group_w = []
    for g in range(len(tasks)):
        inner = sum(widths[g * ncol : (g + 1) * ncol]) + 2 * (ncol - 1)
        title = header1[g + 1]
        if len(title) > inner:  # widen the last column of the group to fit the title
            widths[g * ncol + ncol - 1] += len(title) - inner
            inner = len(title)
        group_w.append(inner)
    sep = " | "
    line1 = (
        "model".ljust(w0)
        + sep
        + sep.join(header1[g + 1].center(group_w[g]) for g in range(len(tasks)))
    )

    def row_line(cells: list[str]) -> str:
        groups = [
            "  ".join(cells[1 + g * ncol + i].rjust(widths[g * ncol + i]) for i in range(ncol))
            for g in range(len(tasks))
        ]
        return cells[0].ljust(w0) + sep + sep.join(groups)

    line2 = row_line([""] + header2[1:])
    rule = "-" * len(line1)
    return "\n".join([line1, line2, rule] + [row_line(r) for r in rows]) + "\n"


def table2_markdown(
    results: Mapping[str, Mapping[str, Any]], tasks: Sequence[str] = TASKS, digits: int = 2
) -> str:
    """Markdown version of :func:`table2`."""
    return table2(results, tasks=tasks, digits=digits, fmt="markdown")
