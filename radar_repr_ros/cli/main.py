"""``radar-repr``: the command-line front end of the pure core.

Each sub-command lives in its own module ``radar_repr_ros.cli.cmd_<name>`` that exposes
``add_parser(subparsers)`` (registers its arguments and sets ``func``).  :func:`build_parser`
imports every one of them (``--help`` lists them all), so a command module imports only light
modules at its top and its heavy ones (numpy, torch, rclpy, the pure core) inside the function
that runs it: ``radar-repr info`` does not pay for torch (a test checks that building the parser
imports none of them).

Error policy: bad input raises :class:`UserError` (or any ``ValueError``/``OSError`` with a
clear message) inside a command; ``main`` prints one line ``radar-repr: error: ...`` on stderr
and exits 2. A traceback is a bug.  Warnings print as one line ``radar-repr: warning: ...``.
SIGINT and SIGTERM both unwind the command (so a bag being written is removed, never left
half-written) and exit 130 / 143; a closed stdout (``radar-repr info BAG | head -1``) ends the
command quietly with status 141, as Unix tools do.

Output folders: a command that writes an ``--out`` folder names that option's attribute with
``set_defaults(out_folder="out")``; ``main`` locks the folder for the whole command
(:func:`radar_repr_ros.outputs.lock_output_folder`), so that a second run into the same folder
is refused up front, naming the first, instead of mixing its files with the first one's.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import threading
import warnings

# name -> module; order is the order of ``radar-repr --help``.
COMMANDS = {
    "simulate": "radar_repr_ros.cli.cmd_simulate",
    "info": "radar_repr_ros.cli.cmd_info",
    "calibrate": "radar_repr_ros.cli.cmd_calibrate",
    "import-h5": "radar_repr_ros.cli.cmd_import_h5",
    "evaluate": "radar_repr_ros.cli.cmd_evaluate",
    "protocols": "radar_repr_ros.cli.cmd_protocols",
    "train": "radar_repr_ros.cli.cmd_train",
    "fit-heads": "radar_repr_ros.cli.cmd_fit_heads",
    "finetune": "radar_repr_ros.cli.cmd_finetune",
    "export-onnx": "radar_repr_ros.cli.cmd_export_onnx",
    "pipeline": "radar_repr_ros.cli.cmd_pipeline",
    "bench": "radar_repr_ros.cli.cmd_bench",
    "config": "radar_repr_ros.cli.cmd_config",
}


#: the attributes holding a command's input bags (an output folder may not be, or be in, one)
INPUT_BAGS = ("bags", "val_bags", "report_bags")


class UserError(Exception):
    """Bad input from the user: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump): ``radar-repr: error: ...``, exit 2."""

    def error(self, message: str):  # argparse API
        self.exit(2, f"radar-repr: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="radar-repr",
        description="FMCW radar sensing for indoor drones; the commands: "
        + ", ".join(COMMANDS)
        + " (radar-repr COMMAND --help for each).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module_name in COMMANDS.values():
        importlib.import_module(module_name).add_parser(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that ``with`` blocks (bag writers) clean up."""


def _raise_terminated(signum, frame):  # signal handler API: both arguments unused
    raise Terminated()


# warnings.showwarning API: filename, lineno and line are unused
def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    text = str(message).strip().splitlines()[0] if str(message).strip() else category.__name__
    print(f"radar-repr: warning: {text}", file=sys.stderr if file is None else file)


@contextlib.contextmanager
def _cli_signals_and_warnings():
    """SIGTERM -> :class:`Terminated` and one-line warnings, for the duration of one command."""
    old_handler = None
    if threading.current_thread() is threading.main_thread():
        old_handler = signal.signal(signal.SIGTERM, _raise_terminated)
    old_show = warnings.showwarning
    warnings.showwarning = _one_line_warning
    try:
        yield
    finally:
        warnings.showwarning = old_show
        if old_handler is not None:
            signal.signal(signal.SIGTERM, old_handler)


def _quiet_broken_pipe() -> int:
    """stdout was closed by the reader: drop what is still buffered, without a message."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (
        OSError,
        ValueError,
        AttributeError,
    ):  # pragma: no cover - stdout without a file descriptor
        pass
    return 141  # 128 + SIGPIPE


@contextlib.contextmanager
def _output_folder_locked(args: argparse.Namespace):
    """The command's output folder (its ``out_folder`` default names the attribute) locked for
    the duration of the command; nothing without one, and under ``torchrun`` only on rank 0
    (the ranks of one training run share its ``--out``, rank 0 writes it)."""
    name = getattr(args, "out_folder", None)
    folder = getattr(args, name, None) if name else None
    if not folder or os.environ.get("RANK", "0") not in ("", "0"):
        yield
        return
    from radar_repr_ros.outputs import check_not_an_input, lock_output_folder

    option = "--" + name.replace("_", "-")
    inputs = [p for attr in INPUT_BAGS for p in (getattr(args, attr, None) or [])]
    check_not_an_input(folder, inputs, option=option)  # before the lock file goes in there
    with lock_output_folder(folder, option=option):
        yield


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with _cli_signals_and_warnings(), _output_folder_locked(args):
            code = int(args.func(args) or 0)
            sys.stdout.flush()  # a closed pipe shows up here, inside the handler below
            return code
    except Terminated:
        print("radar-repr: terminated", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("radar-repr: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return _quiet_broken_pipe()
    except (UserError, ValueError, OSError, KeyError) as exc:
        message = str(exc) or exc.__class__.__name__
        if isinstance(exc, KeyError):
            message = f"missing key {message}"
        print(f"radar-repr: error: {message}".splitlines()[0], file=sys.stderr)
        return 2


if __name__ == "__main__":  # python -m radar_repr_ros.cli.main: the commands raise the UserError
    from radar_repr_ros.cli.main import main as _main  # of the imported module, not __main__'s

    sys.exit(_main())
