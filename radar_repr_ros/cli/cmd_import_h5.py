"""``radar-repr import-h5 DIR OUT_BAG``: convert one sequence of the public HDF5 dataset to a bag.

See :mod:`radar_repr_ros.bag.h5_import` for what is inferred about the public format.
"""

from __future__ import annotations

import sys


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "import-h5",
        help="convert a sequence of the public HDF5 dataset into a radar bag",
        description="Convert one HDF5 sequence (IDLab dommel FilePool layout: one .h5 file per "
        "sequence, one gzip dataset per sensor, time first) into a rosbag2 MCAP radar bag.",
    )
    p.add_argument("src", metavar="DIR", help="directory of .h5 sequence files, or one .h5 file")
    p.add_argument("out_bag", metavar="OUT_BAG", help="bag directory to create")
    p.add_argument(
        "--keys",
        default=None,
        metavar="radar=NAME,pose=NAME,stamp=NAME",
        help="dataset names per role (also pose_stamp=NAME); an empty NAME means none "
        "(pose= : no poses, stamp= : stamps at the config frame rate)",
    )
    p.add_argument(
        "--sequence", default=None, metavar="NAME", help="sequence file name or stem inside DIR"
    )
    p.add_argument(
        "--config", default=None, metavar="FILE", help="radar config JSON/YAML (default: Table I)"
    )
    p.add_argument(
        "--stamp-unit",
        default="auto",
        choices=("auto", "s", "ms", "us", "ns"),
        help="unit of the stamp datasets (auto: float = s, integer = ns)",
    )
    p.add_argument(
        "--pose-layout",
        default="xyzw",
        choices=("xyzw", "wxyz"),
        help="quaternion order of (T, 7) poses after x, y, z",
    )
    p.add_argument(
        "--scale", type=float, default=1.0, help="multiply radar samples before int16 quantization"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace OUT_BAG if it is an existing bag"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..bag.errors import BagError
    from ..bag.h5_import import import_h5, parse_keys
    from ..config.radar_config import RadarConfig

    config = None
    if args.config:
        try:
            config = RadarConfig.from_file(args.config)
        except OSError as exc:
            raise BagError(
                f"cannot read radar config {args.config}: {exc.strerror or exc}"
            ) from None
    result = import_h5(
        args.src,
        args.out_bag,
        keys=parse_keys(args.keys),
        config=config,
        sequence=args.sequence,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        stamp_unit=args.stamp_unit,
        pose_layout=args.pose_layout,
        scale=args.scale,
    )
    for warning in result["warnings"]:
        print(f"radar-repr: warning: {warning}", file=sys.stderr)
    print(
        f"imported sequence {result['sequence']} ({result['file']}): {result['frames']} frames, "
        f"{result['poses']} poses, {result['clipped_values']} I/Q values clipped "
        f"-> {result['bag']}"
    )
    return 0
