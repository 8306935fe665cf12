"""Fast DDS shared-memory segments that dead participants left in ``/dev/shm`` (pure, no rclpy).

A participant of Fast DDS keeps a segment ``fastrtps_<16 hex>`` (16 MiB with the package's
profile, plus a 512 KiB default one) and holds a ``flock`` on its ``..._el`` file while alive.  A
participant that is killed (``kill -9``, the OOM killer) leaves both behind, and the next
participant does not reclaim them (measured with the Jazzy wheels: ports are reclaimed,
segments are not).  :func:`remove_dead_segments` removes the segments whose lock nobody holds.
"""

from __future__ import annotations

import fcntl
import re
import time
from pathlib import Path

SHM_DIR = Path("/dev/shm")
_SEGMENT = re.compile(r"^fastrtps_[0-9a-f]{16}$")


def remove_dead_segments(
    since: float | None = None, *, min_age_s: float = 2.0, shm_dir: Path = SHM_DIR
) -> list[Path]:
    """Remove the segments of dead participants created at or after ``since`` (epoch seconds;
    None: any age); returns the removed segment paths.  A segment younger than ``min_age_s`` is
    left alone (its participant may not have locked it yet)."""
    removed = []
    now = time.time()
    try:
        candidates = sorted(p for p in shm_dir.iterdir() if _SEGMENT.match(p.name))
    except OSError:  # no /dev/shm (not Linux): nothing to do
        return removed
    for segment in candidates:
        lock = segment.with_name(segment.name + "_el")
        try:
            mtime = lock.stat().st_mtime
            if (since is not None and mtime < since) or now - mtime < min_age_s:
                continue
            with open(lock, "rb") as handle:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)  # fails while the owner lives
                segment.unlink(missing_ok=True)
                lock.unlink(missing_ok=True)
            removed.append(segment)
        except OSError:
            continue
    return removed
