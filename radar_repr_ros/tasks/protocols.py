"""The two evaluation protocols of Table II, side by side (pure: numpy and matplotlib only).

* **paper**: the paper's split.  The heads are fitted on 5/6 of each labelled recording and
  tested on the held-out contiguous 1/6 (25-frame segments drawn per bag, the rule stored in
  the heads' metadata, :func:`radar_repr_ros.models.heads.contiguous_split`).  Every row,
  the classical one included, is scored on those test segments only.
* **heldout**: whole recordings whose seeds no encoder or head ever saw, every frame scored.

For each protocol, row and task: the pooled RMSE / median / IQR (as ``radar-repr evaluate``),
the RMSE of every bag, the median of the per-bag RMSEs, and a bootstrap 95 % interval of the
pooled RMSE over bags (bags resampled with replacement, their frames pooled): with few
recordings, the spread between recordings is the uncertainty that matters.

Each row is also compared with each reference row present (``radar``, ``radar+cal``), per task
(:class:`Comparison`): the ratio of the pooled RMSEs with a *paired* bootstrap interval (the
same bags drawn for both rows), the median of the per-bag RMSE ratios, the bags won, and both
rows' RMSE on ordinary frames: a frame whose error is over :data:`GROSS_ERROR` (a wrong peak,
a lost wall) is a gross error, excluded there and counted apart.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .evaluate import BagEvaluation, combine
from .ground_truth import TASK_UNITS, TASKS
from .metrics import ErrorStats, error_stats

PROTOCOLS = ("paper", "heldout")
#: The rows every other row is compared with (:class:`Comparison`), where present.
REFERENCE_ROWS = ("radar", "radar+cal")
#: |error| over this (task unit) is a gross error: excluded from the ordinary-frame RMSE.  Half
#: a metre of distance or 0.2 rad (11 deg) of angle is a wrong peak, not a noisy one; 0.5 m/s
#: is a third of the fastest flight.
GROSS_ERROR: dict[str, float] = {
    "distance": 1.0,
    "velocity": 0.5,
    "target_distance": 0.5,
    "target_angle": 0.2,
}
PROTOCOL_TITLES = {
    "paper": "paper's split (heads' test segments: the contiguous 1/6 of each labelled bag)",
    "heldout": "held-out recordings (seeds no encoder or head saw; every frame)",
}


@dataclass
class Comparison:
    """One row against a reference row on one task, over the same bags.

    ``ratio``: pooled RMSE of the row over the reference's, ``ci``: its paired bootstrap 95 %
    interval over bags; ``median_ratio``: the median of the per-bag RMSE ratios; ``won``: bags
    where the row's RMSE is lower, of ``bags``; ``ordinary_rmse`` / ``reference_ordinary_rmse``:
    RMSE over each row's frames without a gross error (:data:`GROSS_ERROR`), and
    ``gross_fraction`` / ``reference_gross_fraction`` the share of frames excluded."""

    ratio: float
    ci: tuple[float, float]
    median_ratio: float
    won: int
    bags: int
    ordinary_rmse: float
    reference_ordinary_rmse: float
    gross_fraction: float
    reference_gross_fraction: float

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["ci"] = list(self.ci)
        return d


@dataclass
class ProtocolResult:
    """One protocol's figures: ``pooled[row][task]`` (ErrorStats), ``per_bag[row][task][bag]``
    (RMSE), ``median_of_bags[row][task]``, ``ci[row][task]`` = (low, high) of the pooled RMSE."""

    name: str
    bags: list[str]
    pooled: dict[str, dict[str, ErrorStats]]
    per_bag: dict[str, dict[str, dict[str, float]]]
    median_of_bags: dict[str, dict[str, float]]
    ci: dict[str, dict[str, tuple[float, float]]]
    frames: dict[str, int] = field(default_factory=dict)  # scored frames per task (first row)
    #: ``versus[reference][row][task]``: every other row against each reference row present
    versus: dict[str, dict[str, dict[str, Comparison]]] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "title": PROTOCOL_TITLES.get(self.name, self.name),
            "bags": self.bags,
            "frames": self.frames,
            "rows": {
                row: {
                    task: {
                        **st.as_dict(),
                        "ci95_rmse": list(self.ci[row][task]),
                        "median_of_bags_rmse": self.median_of_bags[row][task],
                        "per_bag_rmse": self.per_bag[row][task],
                    }
                    for task, st in tasks.items()
                }
                for row, tasks in self.pooled.items()
            },
            "gross_error": dict(GROSS_ERROR),
            "versus": {
                ref: {
                    row: {task: c.as_dict() for task, c in tasks.items()}
                    for row, tasks in rows.items()
                }
                for ref, rows in self.versus.items()
            },
        }


def masked(ev: BagEvaluation, masks: Mapping[str, np.ndarray]) -> BagEvaluation:
    """``ev`` scored only where ``masks[task]`` (bool, one per frame) holds; tasks without a
    mask are dropped."""
    tasks = [t for t in ev.tasks if t in masks]
    for t in tasks:
        if masks[t].shape != ev.valid[t].shape:
            raise ValueError(
                f"{ev.path}: a {t} mask of {masks[t].shape[0]} frames for a bag of "
                f"{ev.valid[t].shape[0]}"
            )
    return replace(
        ev,
        tasks=tasks,
        truth={t: ev.truth[t] for t in tasks},
        valid={t: ev.valid[t] & masks[t] for t in tasks},
        estimates={m: {t: est[t] for t in tasks} for m, est in ev.estimates.items()},
    )


def _bag_stats(ev: BagEvaluation, method: str, task: str) -> ErrorStats:
    """One bag's statistics of a method and task, scored as ``combine`` scores them."""
    return error_stats(ev.estimates[method][task], ev.truth[task], ev.valid[task])


def bootstrap_rmse_ci(
    sse: np.ndarray, counts: np.ndarray, n_boot: int = 2000, seed: int = 0, level: float = 0.95
) -> tuple[float, float]:
    """Percentile interval of the pooled RMSE ``sqrt(sum sse / sum n)`` when the bags (their
    squared-error sums ``sse`` and frame ``counts``) are drawn with replacement ``n_boot``
    times.  (nan, nan) without a scored frame; a single bag gives its own RMSE twice."""
    sse, counts = np.asarray(sse, float), np.asarray(counts, float)
    keep = counts > 0
    sse, counts = sse[keep], counts[keep]
    if not counts.size:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, counts.size, size=(int(n_boot), counts.size))
    rmse = np.sqrt(sse[draws].sum(1) / counts[draws].sum(1))
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(rmse, [tail, 100 - tail])
    return (float(lo), float(hi))


def paired_bootstrap_ratio_ci(
    sse: np.ndarray,
    counts: np.ndarray,
    ref_sse: np.ndarray,
    ref_counts: np.ndarray,
    n_boot: int = 2000,
    seed: int = 0,
    level: float = 0.95,
) -> tuple[float, float]:
    """Percentile interval of ``pooled RMSE(row) / pooled RMSE(reference)`` when the bags are
    drawn with replacement ``n_boot`` times, the same draw for both rows (per-bag squared-error
    sums and frame counts, one entry per bag, in the same order).  (nan, nan) without a bag
    both rows scored."""
    arrays = [np.asarray(a, float) for a in (sse, counts, ref_sse, ref_counts)]
    keep = (arrays[1] > 0) & (arrays[3] > 0)
    sse, counts, ref_sse, ref_counts = (a[keep] for a in arrays)
    if not counts.size:
        return (math.nan, math.nan)
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, counts.size, size=(int(n_boot), counts.size))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.sqrt(sse[draws].sum(1) / counts[draws].sum(1)) / np.sqrt(
            ref_sse[draws].sum(1) / ref_counts[draws].sum(1)
        )
    ratio = ratio[np.isfinite(ratio)]
    if not ratio.size:
        return (math.nan, math.nan)
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(ratio, [tail, 100 - tail])
    return (float(lo), float(hi))


def _errors(ev: BagEvaluation, method: str, task: str) -> np.ndarray:
    """Signed errors of the frames ``combine`` scores (valid truth, finite estimate)."""
    est = np.asarray(ev.estimates[method][task], float)
    tru = np.asarray(ev.truth[task], float)
    keep = ev.valid[task] & np.isfinite(tru) & np.isfinite(est)
    return est[keep] - tru[keep]


def _ordinary(errors: Sequence[np.ndarray], task: str) -> tuple[float, float]:
    """(RMSE over the frames without a gross error, share of gross-error frames)."""
    e = np.concatenate(list(errors)) if errors else np.zeros(0)
    if not e.size:
        return (math.nan, math.nan)
    gross = np.abs(e) > GROSS_ERROR[task]
    ok = e[~gross]
    return (float(np.sqrt(np.mean(ok**2))) if ok.size else math.nan, float(gross.mean()))


def compare(
    evaluations: Sequence[BagEvaluation],
    row: str,
    reference: str,
    task: str,
    *,
    n_boot: int = 2000,
    seed: int = 0,
) -> Comparison | None:
    """``row`` against ``reference`` on ``task`` over the bags both scored (None: none)."""
    pairs = [
        (_errors(ev, row, task), _errors(ev, reference, task))
        for ev in evaluations
        if task in ev.tasks and row in ev.estimates and reference in ev.estimates
    ]
    pairs = [(a, b) for a, b in pairs if a.size and b.size]
    if not pairs:
        return None
    sse = np.array([np.sum(a**2) for a, _ in pairs])
    n = np.array([a.size for a, _ in pairs], float)
    ref_sse = np.array([np.sum(b**2) for _, b in pairs])
    ref_n = np.array([b.size for _, b in pairs], float)
    bag_rmse, ref_bag_rmse = np.sqrt(sse / n), np.sqrt(ref_sse / ref_n)
    with np.errstate(divide="ignore", invalid="ignore"):
        bag_ratio = bag_rmse / ref_bag_rmse
        ratio = float(np.sqrt(sse.sum() / n.sum()) / np.sqrt(ref_sse.sum() / ref_n.sum()))
    finite = bag_ratio[np.isfinite(bag_ratio)]
    ordinary, gross = _ordinary([a for a, _ in pairs], task)
    ref_ordinary, ref_gross = _ordinary([b for _, b in pairs], task)
    return Comparison(
        ratio=ratio,
        ci=paired_bootstrap_ratio_ci(sse, n, ref_sse, ref_n, n_boot, seed),
        median_ratio=float(np.median(finite)) if finite.size else math.nan,
        won=int(np.sum(bag_rmse < ref_bag_rmse)),
        bags=len(pairs),
        ordinary_rmse=ordinary,
        reference_ordinary_rmse=ref_ordinary,
        gross_fraction=gross,
        reference_gross_fraction=ref_gross,
    )


def summarize(
    name: str,
    evaluations: Sequence[BagEvaluation],
    *,
    n_boot: int = 2000,
    seed: int = 0,
    bag_name: Callable[[BagEvaluation], str] = lambda ev: Path(ev.path).name,
) -> ProtocolResult:
    """A :class:`ProtocolResult` of ``evaluations`` (already :func:`masked` for the paper
    protocol)."""
    pooled = combine(evaluations)
    per_bag: dict[str, dict[str, dict[str, float]]] = {}
    medians: dict[str, dict[str, float]] = {}
    ci: dict[str, dict[str, tuple[float, float]]] = {}
    for row, tasks in pooled.items():
        per_bag[row], medians[row], ci[row] = {}, {}, {}
        for task in tasks:
            stats = {
                bag_name(ev): _bag_stats(ev, row, task)
                for ev in evaluations
                if task in ev.tasks and row in ev.estimates
            }
            per_bag[row][task] = {b: st.rmse for b, st in stats.items()}
            finite = [v for v in per_bag[row][task].values() if math.isfinite(v)]
            medians[row][task] = float(np.median(finite)) if finite else math.nan
            counts = np.array([st.count for st in stats.values()], float)
            sse = np.array([st.rmse**2 * st.count if st.count else 0.0 for st in stats.values()])
            ci[row][task] = bootstrap_rmse_ci(sse, counts, n_boot, seed)
    first = next(iter(pooled.values()), {})
    versus: dict[str, dict[str, dict[str, Comparison]]] = {}
    for ref in REFERENCE_ROWS:
        if ref not in pooled:
            continue
        versus[ref] = {}
        for row, tasks in pooled.items():
            if row == ref:
                continue
            found = {
                task: compare(evaluations, row, ref, task, n_boot=n_boot, seed=seed)
                for task in tasks
            }
            versus[ref][row] = {t: c for t, c in found.items() if c is not None}
    return ProtocolResult(
        name=name,
        bags=[bag_name(ev) for ev in evaluations],
        pooled=pooled,
        per_bag=per_bag,
        median_of_bags=medians,
        ci=ci,
        frames={t: st.count for t, st in first.items()},
        versus=versus,
    )


# --- the paper's split, from the heads' metadata ----------------------------------------------
def paper_test_masks(
    heads_meta: Mapping[str, Any],
    frames: Mapping[str, int],
    tasks_of: Mapping[str, Sequence[str]],
    split: Callable[..., np.ndarray],
) -> dict[str, dict[str, np.ndarray]]:
    """``{bag name: {task: bool test mask}}`` of the bags the heads were fitted on, exactly as
    the fit drew them: per task, the bags that have it, in the order the metadata lists them,
    split by ``split(frames_per_bag, seed=, segment_frames=, test_fraction=)`` (the fit's
    ``contiguous_split``).  ``frames[bag]`` and ``tasks_of[bag]``: each bag's frame count and
    tasks.  KeyError names a bag of the metadata that is missing."""
    rule = heads_meta["split"]
    order = list(heads_meta["training"]["bags"])
    missing = [b for b in order if b not in frames]
    if missing:
        raise KeyError(f"the heads were fitted on bag {missing[0]}, which is not here")
    masks: dict[str, dict[str, np.ndarray]] = {b: {} for b in order}
    for task in TASKS:
        with_task = [b for b in order if task in tasks_of[b]]
        if not with_task:
            continue
        test = split(
            [frames[b] for b in with_task],
            seed=int(rule["seed"]),
            segment_frames=int(rule["segment_frames"]),
            test_fraction=float(rule["test_fraction"]),
        )
        bounds = np.cumsum([0] + [frames[b] for b in with_task])
        for i, b in enumerate(with_task):
            masks[b][task] = test[bounds[i] : bounds[i + 1]]
    return masks


# --- tables and plot --------------------------------------------------------------------------
def _cell(v: float, digits: int = 2) -> str:
    return "-" if not math.isfinite(v) else f"{v:.{digits}f}"


def markdown(
    results: Sequence[ProtocolResult],
    paper_table: Mapping[str, Sequence[Sequence[float]]] | None = None,
    classical: str = "radar",
) -> str:
    """Both protocols' Table II (RMSE / median / IQR, the 95 % interval of the RMSE, the median
    of the per-bag RMSEs, and each learned row's RMSE over the classical row's), the paper's own
    ratios beside them, and the per-bag RMSE tables."""
    lines: list[str] = []
    for res in results:
        lines += [f"### {PROTOCOL_TITLES.get(res.name, res.name)}", ""]
        lines += [
            f"{len(res.bags)} bags; scored frames per task: "
            + ", ".join(f"{t} {n}" for t, n in res.frames.items()),
            "",
        ]
        tasks = [t for t in TASKS if any(t in r for r in res.pooled.values())]
        head = ["row"] + [f"{t} [{TASK_UNITS[t]}]" for t in tasks]
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row, per_task in res.pooled.items():
            cells = [row]
            for t in tasks:
                st = per_task.get(t)
                if st is None:
                    cells.append("-")
                    continue
                lo, hi = res.ci[row][t]
                ratio = ""
                ref = res.pooled.get(classical, {}).get(t)
                if row != classical and ref is not None and ref.rmse > 0:
                    ratio = f" (x{st.rmse / ref.rmse:.2f})"
                cells.append(
                    f"{_cell(st.rmse)} [{_cell(lo)}-{_cell(hi)}] / {_cell(st.median)} / "
                    f"{_cell(st.iqr)}; bag median {_cell(res.median_of_bags[row][t])}{ratio}"
                )
            lines.append("| " + " | ".join(cells) + " |")
        lines += [
            "",
            "Cells: pooled RMSE [bootstrap 95 % interval over bags] / median / IQR; the median of"
            " the per-bag RMSEs; (x: the row's RMSE over the classical row's).",
            "",
        ]
        lines += _versus_tables(res, tasks)
    if paper_table:
        lines += ["### The paper's Table II (real data): learned RMSE over classical RMSE", ""]
        lines += ["| row | " + " | ".join(TASKS) + " |", "|" + "---|" * (len(TASKS) + 1)]
        paper_ref = paper_table.get(classical)
        for row, paper_cells in paper_table.items():
            if row == classical or paper_ref is None:
                continue
            ratios = [f"x{c[0] / b[0]:.2f}" for c, b in zip(paper_cells, paper_ref, strict=True)]
            lines.append(f"| {row} | " + " | ".join(ratios) + " |")
        lines.append("")
    for res in results:
        lines += [f"### Per bag, {res.name}: RMSE", ""]
        for t in TASKS:
            bags = sorted({b for row in res.per_bag.values() for b in row.get(t, {})})
            if not bags:
                continue
            lines += [f"{t} [{TASK_UNITS[t]}]", ""]
            lines += ["| row | " + " | ".join(bags) + " |", "|" + "---|" * (len(bags) + 1)]
            for row, bag_rmse in res.per_bag.items():
                if t in bag_rmse:
                    lines.append(
                        f"| {row} | "
                        + " | ".join(_cell(bag_rmse[t].get(b, math.nan)) for b in bags)
                        + " |"
                    )
            lines.append("")
    return "\n".join(lines)


def _versus_tables(res: ProtocolResult, tasks: Sequence[str]) -> list[str]:
    """Per reference row: each other row's four statistics per task (:class:`Comparison`)."""
    lines: list[str] = []
    for ref, rows in res.versus.items():
        lines += [f"Against `{ref}`, per task: ratio of pooled RMSEs [paired bootstrap 95 %], "
                  "median of the per-bag ratios, bags won; RMSE on ordinary frames (row vs "
                  f"`{ref}`; gross errors excluded: |error| > "
                  + ", ".join(f"{GROSS_ERROR[t]:g} {TASK_UNITS[t]}" for t in tasks)
                  + ", their share in brackets).", ""]  # fmt: skip
        head = ["row"] + list(tasks)
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for row, per_task in rows.items():
            cells = [row]
            for t in tasks:
                c = per_task.get(t)
                if c is None:
                    cells.append("-")
                    continue
                gross, ref_gross = 100 * c.gross_fraction, 100 * c.reference_gross_fraction
                cells.append(
                    f"x{_cell(c.ratio)} [{_cell(c.ci[0])}-{_cell(c.ci[1])}], bag median "
                    f"x{_cell(c.median_ratio)}, won {c.won}/{c.bags}; ordinary "
                    f"{_cell(c.ordinary_rmse, 3)} ({gross:.0f} %) vs "
                    f"{_cell(c.reference_ordinary_rmse, 3)} ({ref_gross:.0f} %)"
                )
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def plot(results: Sequence[ProtocolResult], out: Path) -> Path:
    """One panel per task: each row's pooled RMSE with its bootstrap 95 % interval, per
    protocol side by side, and the per-bag RMSEs as dots."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(dict.fromkeys(r for res in results for r in res.pooled))
    fig, axes = plt.subplots(1, len(TASKS), figsize=(4.2 * len(TASKS), 3.8))
    width = 0.8 / max(1, len(results))
    colors = ("tab:blue", "tab:orange", "tab:green")
    for ax, task in zip(np.atleast_1d(axes), TASKS, strict=True):
        for j, res in enumerate(results):
            xs, ys, lo, hi = [], [], [], []
            for i, row in enumerate(rows):
                st = res.pooled.get(row, {}).get(task)
                if st is None:
                    continue
                x = i + (j - (len(results) - 1) / 2) * width
                xs.append(x)
                ys.append(st.rmse)
                lo.append(st.rmse - res.ci[row][task][0])
                hi.append(res.ci[row][task][1] - st.rmse)
                dots = [v for v in res.per_bag[row][task].values() if math.isfinite(v)]
                ax.plot([x] * len(dots), dots, ".", color="k", ms=4, alpha=0.6, zorder=3)
            ax.bar(
                xs,
                ys,
                width,
                yerr=[np.maximum(lo, 0), np.maximum(hi, 0)],
                capsize=3,
                color=colors[j % len(colors)],
                alpha=0.75,
                label=res.name,
            )
        ax.set_xticks(range(len(rows)), rows, rotation=30)
        ax.set_title(f"{task} RMSE [{TASK_UNITS[task]}]")
        ax.grid(axis="y", alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.suptitle("Table II under both protocols (bars: pooled RMSE, 95 % bootstrap over bags)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, format="png")
    plt.close(fig)
    return out
