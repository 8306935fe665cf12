"""Output files the commands write: refuse an existing one without ``--overwrite``, replace
atomically.

* :func:`check_output_file` runs before any work: a wrong suffix, a directory in the way, or an
  existing file without ``overwrite`` raises ValueError (the CLI prints one line, exit 2).
* :func:`atomic_output` yields a hidden temporary sibling (``.NAME.PID.tmp``, same folder, so the
  rename never crosses a file system) and renames it onto the target only when the block ends
  without an exception; on an error or an interrupt the temporary file is removed and the target
  keeps its previous content.  An interrupted write therefore never leaves a partial file under
  the output's name.

Pure Python, no torch, no rclpy.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


def check_output_file(
    path: str | os.PathLike, suffix: str, *, overwrite: bool, option: str = "--out"
) -> Path:
    """``path`` as a Path when it may be written: it ends in ``suffix`` (e.g. ".onnx"), is not a
    directory, and does not exist unless ``overwrite``; otherwise ValueError naming ``option``."""
    out = Path(path)
    if not out.name.endswith(suffix) or out.name == suffix:
        raise ValueError(f"{option} {out} must be a file name ending in {suffix}")
    if out.is_dir():
        raise ValueError(f"{option} {out} is a directory, not a {suffix} file")
    if os.path.lexists(out) and not overwrite:
        raise ValueError(f"{option} {out} exists; pass --overwrite to replace it")
    return out


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Context manager: write to the yielded temporary path; it replaces ``path`` on success."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()
