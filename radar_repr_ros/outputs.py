"""Output files the commands write: refuse an existing one without ``--overwrite``, replace
atomically.

* :func:`check_output_file` runs before any work: a wrong suffix, a directory in the way, or an
  existing file without ``overwrite`` raises ValueError (the CLI prints one line, exit 2).
* :func:`atomic_output` yields a hidden temporary sibling (``.NAME.PID.tmp``, same folder, so the
  rename never crosses a file system) and renames it onto the target only when the block ends
  without an exception; on an error or an interrupt the temporary file is removed and the target
  keeps its previous content.  An interrupted write therefore never leaves a partial file under
  the output's name.
* :func:`check_not_an_input` refuses an output that is one of the run's inputs (the same file
  or folder, by resolved path or inode) or lies inside an input folder (a bag).
* :func:`lock_output_folder` holds an exclusive ``flock`` on a lock file inside an ``--out``
  folder for the life of a command, so that two runs never mix their files in one folder; the
  second is refused, naming the first (its pid and command line are in the lock file).

Pure Python, no torch, no rclpy.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shlex
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path

#: the lock file :func:`lock_output_folder` keeps in an output folder while a run lasts (hidden)
LOCK_NAME = ".radar-repr.lock"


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
    if out.exists() and not out.is_file():  # /dev/full, a FIFO: the rename would replace it
        raise ValueError(f"{option} {out} is not a regular file")
    if os.path.lexists(out) and not overwrite:
        raise ValueError(f"{option} {out} exists; pass --overwrite to replace it")
    return out


def temporary_sibling(path: str | os.PathLike) -> Path:
    """The hidden temporary name :func:`atomic_output` writes ``path`` under (``.NAME.PID.tmp``,
    same folder); for a writer that is not a Python block (``pipeline --record-view``)."""
    target = Path(path)
    return target.with_name(f".{target.name}.{os.getpid()}.tmp")


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Context manager: write to the yielded temporary path; it replaces ``path`` on success."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(target)
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()


def check_not_an_input(
    path: str | os.PathLike, inputs: Iterable[str | os.PathLike], *, option: str = "--out"
) -> None:
    """ValueError when the output ``path`` is one of ``inputs`` (the same resolved path, or the
    same inode: a hard link, a symlink, ``/proc/self/cwd/...``) or lies inside an input folder
    (e.g. a bag's ``.mcap`` or a report in a bag folder): writing it would destroy or change
    what the run reads."""
    out = Path(path)
    target = out.resolve()
    for given in inputs:
        source = Path(given)
        if not os.path.exists(source):
            continue
        resolved = source.resolve()
        same = target == resolved
        if not same and out.exists():  # a hard link to the bag's .mcap, outside its folder
            same = any(os.path.samefile(out, m) for m in (source, *_files_in(source)))
        if same:
            raise ValueError(f"{option} {out} is an input of this run ({source}): choose another")
        if source.is_dir() and resolved in target.parents:
            raise ValueError(
                f"{option} {out} is inside the input folder {source}: choose a path outside it"
            )


def _files_in(path: Path) -> list[Path]:
    """The files directly in the folder ``path`` (a bag: metadata.yaml, its .mcap files); [] for
    a file."""
    if not path.is_dir():
        return []
    try:
        return [p for p in path.iterdir() if p.is_file()]
    except OSError:
        return []


class OutputFolderLock:
    """An output folder held by this process until :meth:`release` (or the process ends: the
    kernel drops a ``flock`` with its last file descriptor, also on ``kill -9``; the next run
    then takes over the stale lock file)."""

    def __init__(self, folder: Path, handle, created: list[Path]) -> None:
        self.folder = folder
        self._handle = handle
        self._created = created  # the folders lock_output_folder made, deepest first

    def release(self) -> None:
        """Remove the lock file, drop the lock, then remove the folders the lock made if the
        run left them empty (a command refused after the lock leaves no trace)."""
        if self._handle is None:
            return
        with contextlib.suppress(OSError):
            os.unlink(self.folder / LOCK_NAME)  # while still held: see _lock_file
        self._handle.close()  # closing the file drops the flock
        self._handle = None
        for folder in self._created:
            try:
                folder.rmdir()
            except OSError:  # not empty: the run's output
                break

    def __enter__(self) -> OutputFolderLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def lock_output_folder(path: str | os.PathLike, *, option: str = "--out") -> OutputFolderLock:
    """Create the output folder ``path`` (and its missing parents) and lock it for this run.

    ValueError (naming ``option``) when ``path`` is something other than a folder, cannot be
    created or written, or another live run holds it (the message names that run: its pid and
    command line, which the lock file :data:`LOCK_NAME` holds while the run lasts).  Release
    removes the lock file and the folders made here if they stayed empty."""
    folder = Path(path)
    if os.path.lexists(folder) and not folder.is_dir():
        raise ValueError(f"{option} {folder} is not a folder")
    created = [p for p in (folder, *folder.parents) if not os.path.lexists(p)]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle = _lock_file(folder / LOCK_NAME)
    except BlockingIOError as exc:
        raise ValueError(
            f"{option} {folder} is being written by another run ({exc.args[0]}): wait for it "
            "to end or choose another folder"
        ) from None
    except OSError as exc:
        for made in created:
            with contextlib.suppress(OSError):
                made.rmdir()
        raise ValueError(f"{option} {folder} cannot be written: {exc.strerror or exc}") from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"pid {os.getpid()}: {shlex.join(_command_line())}\n")
    handle.flush()
    return OutputFolderLock(folder, handle, created)


def _lock_file(path: Path):
    """The open lock file ``path``, exclusively ``flock``'ed; BlockingIOError (its argument:
    the holder, as the lock file names it) while another process holds it.

    A holder removes the file before it drops the lock, so a file locked here that is no longer
    the one at ``path`` (its holder removed it meanwhile) is let go and ``path`` opened anew:
    two runs never hold locks on two different files of one folder."""
    while True:
        handle = open(path, "a+", encoding="utf-8")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "a run that has not written its name yet"
            handle.close()
            raise BlockingIOError(holder) from None
        except BaseException:
            handle.close()
            raise
        try:
            same = os.path.samestat(os.fstat(handle.fileno()), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            return handle
        handle.close()


def _command_line() -> list[str]:
    """This process's command line, the program as its base name (``radar-repr evaluate ...``)."""
    argv = list(sys.argv) or ["python"]
    return [Path(argv[0]).name, *argv[1:]]
