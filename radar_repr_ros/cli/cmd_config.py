"""``radar-repr config``: radar configurations between the package's JSON and TI's ``.cfg``.

* ``config import-ti FILE.cfg [--out FILE.json]``: the :class:`RadarConfig` of a TI mmWave SDK
  CLI file, printed (or written) as JSON; the commands without a RadarConfig field travel in
  its ``extra``.
* ``config export-ti [--config FILE.json] --out FILE.cfg``: the ``.cfg`` that sets the radar to
  a config (default: ``RadarConfig()``, the paper's Table I, which the shipped weights expect;
  ``configs/iwr1443_table1.cfg`` is that file).

The conversions are :mod:`radar_repr_ros.config.ti_cfg` (docs/ti_cfg.md).
"""

from __future__ import annotations

import argparse
import json
import sys

from radar_repr_ros.cli.main import UserError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "config",
        help="convert radar configs between JSON and TI mmWave SDK .cfg files",
        description="Import a TI mmWave SDK CLI .cfg as a radar config (JSON), or export a "
        "radar config as the .cfg that sets the sensor to it (docs/ti_cfg.md).",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    imp = actions.add_parser(
        "import-ti",
        help="a TI .cfg -> radar config JSON",
        description="Read and check a TI mmWave SDK CLI .cfg and print its radar config as "
        "JSON (or write it with --out). A .cfg the package cannot serve is refused with one "
        "line naming the line, the command and the field.",
    )
    imp.add_argument("cfg", metavar="FILE.cfg", help="TI mmWave SDK CLI configuration")
    imp.add_argument("--out", metavar="FILE.json", help="write the JSON here instead of stdout")
    _device_and_overwrite(imp)
    imp.set_defaults(func=run_import)
    exp = actions.add_parser(
        "export-ti",
        help="radar config JSON -> a TI .cfg",
        description="Write the TI mmWave SDK CLI .cfg that configures the sensor for a radar "
        "config (default: the paper's Table I, the config of the shipped weights).",
    )
    exp.add_argument(
        "--config", metavar="FILE.json", help="radar config (.json or YAML; default Table I)"
    )
    exp.add_argument("--out", metavar="FILE.cfg", required=True, help="the .cfg to write")
    _device_and_overwrite(exp)
    exp.set_defaults(func=run_export)


#: ``config.ti_cfg.DEVICES``' names, here so that building the parser imports no numpy
#: (test_ti_cfg checks that the two agree)
DEVICE_NAMES = ("xwr14xx", "xwr16xx", "xwr18xx")


def _device_and_overwrite(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--device",
        default="xwr14xx",
        choices=DEVICE_NAMES,
        help="radar family: TX layout, ADC limits, LVDS lanes and firmware (default xwr14xx)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out file")


def run_import(args: argparse.Namespace) -> int:
    from radar_repr_ros.config.ti_cfg import read_ti_cfg
    from radar_repr_ros.outputs import atomic_output, check_output_file

    out = check_output_file(args.out, ".json", overwrite=args.overwrite) if args.out else None
    try:
        parsed = read_ti_cfg(args.cfg, device=args.device)
    except FileNotFoundError:
        raise UserError(f"TI cfg {args.cfg} does not exist") from None
    except IsADirectoryError:
        raise UserError(f"TI cfg {args.cfg} is a directory, not a .cfg file") from None
    text = json.dumps(parsed.config.to_dict(), indent=2, sort_keys=True) + "\n"
    cfg = parsed.config
    summary = (
        f"{args.cfg}: {cfg.num_chirps} chirps x {cfg.num_tx} TX "
        f"({', '.join(f'TX{t}' for t in parsed.tx_order)}) x {cfg.num_rx} RX x "
        f"{cfg.num_samples} samples, {cfg.frame_rate_hz:g} Hz"
    )
    if out is None:
        sys.stdout.write(text)
        print(summary, file=sys.stderr)
        return 0
    with atomic_output(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    print(f"{summary}; wrote {out}", file=sys.stderr)
    return 0


def run_export(args: argparse.Namespace) -> int:
    from radar_repr_ros.config import RadarConfig
    from radar_repr_ros.config.ti_cfg import ti_cfg_from_radar_config
    from radar_repr_ros.outputs import atomic_output, check_output_file

    out = check_output_file(args.out, ".cfg", overwrite=args.overwrite)
    if args.config:
        try:
            config = RadarConfig.from_file(args.config)
        except FileNotFoundError:
            raise UserError(f"radar config {args.config} does not exist") from None
        except IsADirectoryError:
            raise UserError(f"radar config {args.config} is a directory") from None
    else:
        config = RadarConfig()
    text = ti_cfg_from_radar_config(config, device=args.device)
    with atomic_output(out) as tmp:
        tmp.write_text(text, encoding="utf-8")
    print(
        f"wrote {out}: {len([x for x in text.splitlines() if not x.startswith('%')])} commands "
        f"for {args.device}",
        file=sys.stderr,
    )
    return 0
