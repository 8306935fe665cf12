"""``radar-repr``: the command-line front end of the pure core.

Each sub-command lives in its own module ``radar_repr_ros.cli.cmd_<name>`` that exposes
``add_parser(subparsers)`` (registers its arguments and sets ``func``) and is imported lazily,
so ``radar-repr info`` does not pay for torch.

Error policy: bad input raises :class:`UserError` (or any ``ValueError``/``OSError`` with a
clear message) inside a command; ``main`` prints one line ``radar-repr: error: ...`` on stderr
and exits 2. A traceback is a bug.
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> module; order is the order of ``radar-repr --help``.
COMMANDS = {
    "simulate": "radar_repr_ros.cli.cmd_simulate",
    "info": "radar_repr_ros.cli.cmd_info",
    "import-h5": "radar_repr_ros.cli.cmd_import_h5",
    "evaluate": "radar_repr_ros.cli.cmd_evaluate",
    "bench": "radar_repr_ros.cli.cmd_bench",
}


class UserError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump): ``radar-repr: error: ...``, exit 2."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"radar-repr: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="radar-repr",
        description="FMCW radar sensing for indoor drones: simulate bags, inspect them, import the "
                    "public HDF5 dataset, benchmark the DSP.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name in COMMANDS.values():
        importlib.import_module(module_name).add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("radar-repr: interrupted", file=sys.stderr)
        return 130
    except (UserError, ValueError, OSError, KeyError) as exc:
        message = str(exc) or exc.__class__.__name__
        if isinstance(exc, KeyError):
            message = f"missing key {message}"
        print(f"radar-repr: error: {message}".splitlines()[0], file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
