"""``radar-repr calibrate``: the array calibration of a board, from a bench recording.

The recording is TI's calibration setup: the radar still, a corner reflector on its boresight at
a surveyed range (``radar-repr simulate --scenario calibration`` makes one; its ``/scene``
records the range under ``calibration``).  The command writes the per-virtual-channel
correction and the range bias as JSON (:mod:`radar_repr_ros.dsp.calibration`), for
``evaluate --calibration``, the DSP node's ``calibration_file`` and ``RadarDSP(calibration=)``,
and prints the ``compRangeBiasAndRxChanPhase`` line that applies the same numbers on the chip.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from radar_repr_ros.cli.main import UserError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "calibrate",
        help="measure the array's channel correction and range bias on a calibration bag",
        description="Estimate the complex correction of every virtual channel and the range "
        "bias from a corner reflector at boresight (TI's measureRangeBiasAndRxChanPhase), write "
        "them as JSON and print the compRangeBiasAndRxChanPhase CLI line for the chip.",
    )
    p.add_argument("bag", help="a calibration recording (simulate --scenario calibration)")
    p.add_argument("--out", required=True, help="calibration file to write (.json)")
    p.add_argument(
        "--range",
        type=float,
        dest="range_m",
        metavar="M",
        help="surveyed reflector range from the radar origin, m (default: the bag's /scene)",
    )
    p.add_argument(
        "--search-window",
        type=float,
        default=0.5,
        metavar="M",
        help="search the reflector within this distance of its range (default 0.5 m)",
    )
    p.add_argument(
        "--chip",
        default="IWR1443",
        help="chip of the printed compRangeBiasAndRxChanPhase line (default IWR1443: 3 TX)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")
    p.set_defaults(func=run)


def _reflector_range(scene: dict | None, bag: str) -> float:
    block = scene.get("calibration") if isinstance(scene, dict) else None
    if not isinstance(block, dict):
        raise UserError(
            f"bag {bag} has no calibration reflector (its /scene has no 'calibration' entry); "
            "record one with `radar-repr simulate --scenario calibration`, or give --range"
        )
    value = block.get("range_m")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UserError(f"bag {bag}: /scene calibration.range_m is not a number: {value!r}")
    return float(value)


def calibrate_bag(bag_path, range_m: float | None = None, search_window_m: float = 0.5):
    """The :class:`~radar_repr_ros.dsp.calibration.ArrayCalibration` of a bench recording:
    its reflector at ``range_m`` (default: the bag's ``/scene`` ``calibration.range_m``).
    UserError naming the bag when it has no calibration reflector there."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.dsp.calibration import CalibrationError, estimate_calibration

    try:
        with RadarBagReader(bag_path) as bag:
            reflector_range = (
                range_m if range_m is not None else _reflector_range(bag.scene, bag_path)
            )
            return estimate_calibration(
                (cube for _, cube in bag.iter_frames()),
                bag.config,
                reflector_range,
                search_window_m=search_window_m,
                source={"bag": str(bag_path)},
            )
    except CalibrationError as exc:
        raise UserError(f"bag {bag_path}: {exc}") from None


def run(args: argparse.Namespace) -> int:
    from radar_repr_ros.dsp.calibration import CHIP_NUM_TX
    from radar_repr_ros.outputs import atomic_output, check_output_file

    if args.chip.upper() not in CHIP_NUM_TX:
        raise UserError(f"unknown --chip {args.chip!r}; choose one of {', '.join(CHIP_NUM_TX)}")
    if not (math.isfinite(args.search_window) and 0 < args.search_window <= 5):
        raise UserError(f"--search-window must be in (0, 5] m, got {args.search_window}")
    out = check_output_file(args.out, ".json", overwrite=args.overwrite)
    calibration = calibrate_bag(args.bag, args.range_m, args.search_window)
    with atomic_output(out) as tmp:
        tmp.write_text(json.dumps(calibration.to_dict(), indent=2) + "\n", encoding="utf-8")
    src = calibration.source
    print(
        f"calibrated {args.bag}: reflector at {src['reflector_range_m']:.4f} m measured at "
        f"{src['measured_range_m']:.4f} m (range bias {calibration.range_bias_m * 1000:+.1f} mm), "
        f"{src['frames']} frames, peak {src['peak_to_floor_db']:.0f} dB above the floor; "
        f"wrote {out}",
        file=sys.stderr,
    )
    print(calibration.ti_cli_line(args.chip))
    return 0
