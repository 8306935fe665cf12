"""``radar-repr evaluate``: estimates against MOCAP ground truth, the paper's Table II."""

from __future__ import annotations

import argparse
import sys

from radar_repr_ros.cli.main import UserError
from radar_repr_ros.rows import CLASSICAL_ROW, KINDS, ROW_NAMES, ROWS

_LEARNED = ", ".join(ROWS[k] for k in KINDS)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "evaluate",
        help="evaluate bags against MOCAP ground truth (Table II)",
        description="Stream every frame through the DSP (RD and Capon RA maps) and every method: "
        "the paper's classical radar baselines (highest RA peak for distances and angle, highest "
        "RD peak for forward velocity) and the learned encoders + heads ("
        + _LEARNED
        + "); compute the ground truth from each bag's own MOCAP poses and scene, and "
        "print RMSE, median and inter-quartile range of the error per task. Writes the table, a "
        "JSON of the figures and PNG plots (traces and error histograms) to --out. Frames "
        "without a MOCAP pose are excluded with a warning and counted in results.json "
        "(pose_gap_frames).",
    )
    p.add_argument(
        "bags",
        nargs="+",
        metavar="BAG",
        help="rosbag2 bags (wall scenario: tasks i-ii, target scenario: tasks iii-iv)",
    )
    p.add_argument(
        "--out",
        default="reports/evaluate",
        help="report folder (default reports/evaluate); the files of a previous report there "
        "(those its results.json lists) are removed first, other files are left alone; bags "
        "sharing a folder name get their parent folder's name in front of their plots' names",
    )
    p.add_argument(
        "--min-range",
        type=float,
        default=None,
        metavar="M",
        help="range gate of the baselines in metres (default 0.3: self-leakage, DC, propellers)",
    )
    p.add_argument(
        "--methods",
        default=None,
        metavar="LIST",
        help=f"comma-separated Table II rows to run: {', '.join(ROW_NAMES)} (default: "
        f"{CLASSICAL_ROW} plus every learned model whose weights are shipped or in --weights-dir)",
    )
    p.add_argument(
        "--weights-dir",
        default=None,
        metavar="DIR",
        help="folder with <kind>_encoder.safetensors / <kind>_heads.safetensors (default: the "
        "weights shipped in the package)",
    )
    p.add_argument(
        "--backend",
        choices=("auto", "torch", "numpy"),
        default="auto",
        help="FFT backend of the DSP: auto (torch's MKL when torch imports, as the DSP "
        "node), numpy (scipy.fft: no torch import when only the radar row runs)",
    )
    p.add_argument(
        "--calibration",
        default=None,
        metavar="FILE",
        help="array calibration of the board (radar-repr calibrate): adds the row radar+cal, the "
        "classical processing on calibrated maps with the range bias removed (the other rows "
        "are unchanged: the learned encoders were trained on uncalibrated maps)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run, out_folder="out")


def build_estimators(
    methods: str | None, weights_dir: str | None, min_range_m: float, ft_dir: str | None = None
) -> list:
    """Estimators for the ``--methods`` list (rows in Table II order, as given), then, with
    ``ft_dir``, the "+FT" row of every kind with a fine-tuned pair there (radar-repr
    finetune)."""
    from radar_repr_ros.tasks.estimators import LEARNED_ROWS, ROW_NAMES, ClassicalEstimator

    kinds = {row: kind for kind, row in LEARNED_ROWS.items()}
    if methods is None:
        from radar_repr_ros.models.paths import available_kinds

        rows = ["radar"] + [LEARNED_ROWS[k] for k in available_kinds(weights_dir)]
    else:
        rows = [m.strip() for m in methods.split(",") if m.strip()]
        bad = [m for m in rows if m not in ROW_NAMES]
        if bad or not rows:
            raise UserError(
                f"unknown method {bad[0] if bad else methods!r} in --methods; choose from "
                f"{', '.join(ROW_NAMES)}"
            )
        if len(set(rows)) != len(rows):
            raise UserError(f"--methods lists a method twice: {methods}")
    estimators = []
    for row in rows:
        if row == "radar":
            estimators.append(ClassicalEstimator(min_range_m))
        else:
            estimators.append(_learned(kinds[row], weights_dir))
    if ft_dir is not None:
        from radar_repr_ros.models.paths import available_kinds

        tuned = available_kinds(ft_dir)
        if not tuned:
            raise UserError(f"--ft-dir {ft_dir} holds no <kind>_encoder + <kind>_heads pair")
        for kind in tuned:
            est = _learned(kind, ft_dir)
            if not est.encoder.meta.get("finetuned"):
                raise UserError(
                    f"--ft-dir {ft_dir}: {kind}_encoder.safetensors is not fine-tuned "
                    "(radar-repr finetune writes that folder)"
                )
            estimators.append(est)
    return estimators


def with_calibrated_row(estimators: list, calibration_file: str, min_range_m: float, backend: str):
    """``estimators`` with the "radar+cal" row (:class:`CalibratedClassicalEstimator` of the
    file) after the classical row, or first without one."""
    from radar_repr_ros.dsp.calibration import ArrayCalibration, CalibrationError
    from radar_repr_ros.tasks.estimators import CalibratedClassicalEstimator

    try:
        calibration = ArrayCalibration.load(calibration_file)
    except CalibrationError as exc:
        raise UserError(f"--calibration: {exc}") from None
    row = CalibratedClassicalEstimator(calibration, min_range_m, backend=backend)
    names = [e.name for e in estimators]
    at = names.index("radar") + 1 if "radar" in names else 0
    return estimators[:at] + [row] + estimators[at:]


def _learned(kind: str, weights_dir: str | None):
    """The LearnedEstimator of ``kind`` from ``weights_dir`` (None: the shipped weights)."""
    from radar_repr_ros.models import LearnedEstimator, load_encoder, load_heads
    from radar_repr_ros.models.paths import weights_path

    enc = load_encoder(kind, path=weights_path(kind, "encoder", weights_dir))
    heads = load_heads(kind, path=weights_path(kind, "heads", weights_dir))
    return LearnedEstimator(enc, heads)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.tasks.baselines import DEFAULT_MIN_RANGE_M
    from radar_repr_ros.tasks.evaluate import combine, evaluate_bag, write_report
    from radar_repr_ros.tasks.metrics import table2

    min_range = DEFAULT_MIN_RANGE_M if args.min_range is None else args.min_range
    if not min_range >= 0:
        raise UserError(f"--min-range must be >= 0, got {args.min_range}")
    estimators = build_estimators(args.methods, args.weights_dir, min_range)
    if args.calibration is not None:
        estimators = with_calibrated_row(estimators, args.calibration, min_range, args.backend)
    total = 0
    for bag in args.bags:  # open every bag first: a bad one fails before any work is done
        with RadarBagReader(bag) as reader:
            total += reader.frame_count
    evaluations = []
    dsps: dict = {}  # one RadarDSP per config: its second-core worker process serves every bag
    try:
        with tqdm(
            total=total, desc="evaluate", unit="frame", file=sys.stderr, disable=args.quiet
        ) as bar:
            for bag in args.bags:
                evaluations.append(
                    evaluate_bag(
                        bag,
                        estimators,
                        progress=bar.update,
                        workers=2,
                        dsp_pool=dsps,
                        backend=args.backend,
                    )
                )
    finally:
        for dsp in dsps.values():
            dsp.close()
    results = combine(evaluations)
    written = write_report(evaluations, results, args.out)
    for ev in evaluations:
        print(
            f"{ev.path}: scenario {ev.scenario}, {len(ev.times_s)} frames, tasks "
            f"{', '.join(ev.tasks)}"
        )
    print()
    print(table2(results))
    print(
        f"\nreport: {Path(args.out)} "
        f"({len(written)} files: table2.txt/.md, results.json, PNG plots)"
    )
    return 0
