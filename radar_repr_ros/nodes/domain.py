"""A private ROS 2 domain for one run of the graph (pure, no rclpy).

Two ``radar-repr pipeline`` runs in one DDS domain see each other's topics: their nodes
interleave both bags' frames and both report the mixture as complete.  Each run therefore takes
a domain id of its own, reserved for the life of the run with an exclusive ``flock`` on a lock
file per id, so that concurrent runs of this user on one host never pick the same id.  The lock
goes with the process (also on ``kill -9``); nothing needs cleaning up.

Ids come from 1..101: 0 is the default domain (a user's live radar, ``ros2 topic echo``), and on
Linux the ports of ids above 101 may collide with the ephemeral port range.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

AUTO_DOMAIN_IDS = range(1, 102)


def lock_dir() -> Path:
    """Per-user folder of the lock files (``$XDG_RUNTIME_DIR`` when set, else the temp dir)."""
    base = os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()
    path = Path(base) / f"radar_repr_ros-domains-{os.getuid()}"
    path.mkdir(mode=0o700, exist_ok=True)
    return path


class DomainReservation:
    """A domain id held until :meth:`release` (or the process ends)."""

    def __init__(self, domain_id: int, handle=None) -> None:
        self.domain_id = int(domain_id)
        self._handle = handle

    def release(self) -> None:
        if self._handle is not None:
            self._handle.close()  # closing the file drops the flock
            self._handle = None


def reserve_domain(ids=AUTO_DOMAIN_IDS, start: int | None = None) -> DomainReservation:
    """The first id of ``ids`` (from a pid-dependent offset) that no other live run holds.

    Raises RuntimeError when every id is taken."""
    ids = list(ids)
    offset = (os.getpid() if start is None else int(start)) % len(ids)
    folder = lock_dir()
    for i in range(len(ids)):
        domain = ids[(offset + i) % len(ids)]
        handle = open(folder / f"{domain}.lock", "a")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        return DomainReservation(domain, handle)
    raise RuntimeError(
        f"every ROS domain id {ids[0]}..{ids[-1]} is held by another run (lock files in {folder})"
    )
