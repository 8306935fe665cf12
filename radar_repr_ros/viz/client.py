"""Foxglove's own client library as a child process: the view's test client
(``test/foxglove_client/client.js``, @foxglove/ws-protocol under Node, installed by
``scripts/bootstrap.sh``), for the tests and ``radar-repr bench graph --view``.  It needs a
checkout (the client is not part of the installed package) and Node.js."""

from __future__ import annotations

import json
import select
import shutil
import subprocess
import time
from pathlib import Path

CLIENT_DIR = Path(__file__).resolve().parents[2] / "test" / "foxglove_client"
CLIENT = CLIENT_DIR / "client.js"


def client_missing() -> str | None:
    """Why the client cannot run here (None when it can)."""
    if shutil.which("node") is None:
        return "Node.js is not installed (the Foxglove client needs node >= 18)"
    if not (CLIENT_DIR / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        return "test/foxglove_client/node_modules is missing: run bash scripts/bootstrap.sh"
    return None


def start_client(
    port: int, out: Path, *flags: str, seconds: float = 60.0, retry_s: float = 0.0
) -> subprocess.Popen:
    """The client, connected to ``ws://127.0.0.1:port`` (trying again for ``retry_s`` while the
    server is not up), writing its events to ``out`` (one JSON line each) for ``seconds``."""
    argv = ["node", str(CLIENT), "--url", f"ws://127.0.0.1:{port}", "--out", str(out)]
    return subprocess.Popen(
        [*argv, "--seconds", str(seconds), "--retry-s", str(retry_s), *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def wait_subscribed(proc: subprocess.Popen, timeout: float = 30.0, spin=None) -> int:
    """Wait for the client's ``subscribed N`` line (calling ``spin()`` meanwhile, if given);
    returns N.  RuntimeError with the client's output when it exits or the time runs out."""
    deadline = time.monotonic() + timeout
    seen = []
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        if spin is not None:
            spin()
        ready, _, _ = select.select([proc.stdout], [], [], 0.05)
        if ready:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            seen.append(line)
            if line.startswith("subscribed "):
                return int(line.split()[1])
    raise RuntimeError(f"the Foxglove client did not subscribe: {''.join(seen)!r}")


def read_events(path: Path) -> list[dict]:
    """The client's events, in order (none if it wrote nothing yet)."""
    path = Path(path)
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
