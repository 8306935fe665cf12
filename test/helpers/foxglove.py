"""The Foxglove test client (``test/foxglove_client/client.js``: @foxglove/ws-protocol under Node)
from the tests: start it against a view, wait until it subscribed, read its events back."""

from __future__ import annotations

import base64
import json
import select
import shutil
import subprocess
import time
from pathlib import Path

CLIENT_DIR = Path(__file__).resolve().parents[1] / "foxglove_client"
CLIENT = CLIENT_DIR / "client.js"


def client_missing() -> str | None:
    """Why the client cannot run here (None when it can)."""
    if shutil.which("node") is None:
        return "Node.js is not installed (the Foxglove client test needs node >= 18)"
    if not (CLIENT_DIR / "node_modules" / "@foxglove" / "ws-protocol").is_dir():
        return "test/foxglove_client/node_modules is missing: run bash scripts/bootstrap.sh"
    return None


def start_client(port: int, out: Path, *flags: str, seconds: float = 60.0) -> subprocess.Popen:
    """The client, connected to ``ws://127.0.0.1:port``, writing its events to ``out``."""
    argv = ["node", str(CLIENT), "--url", f"ws://127.0.0.1:{port}", "--out", str(out)]
    return subprocess.Popen(
        [*argv, "--seconds", str(seconds), *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def wait_subscribed(proc: subprocess.Popen, timeout: float = 30.0, spin=None) -> int:
    """Wait for the client's ``subscribed N`` line (spinning ``spin()`` meanwhile, if given);
    returns N.  Fails with the client's output when it exits or the time runs out."""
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
    raise AssertionError(f"the Foxglove client did not subscribe: {''.join(seen)!r}")


def read_events(path: Path) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def messages(events: list[dict], topic: str) -> list[dict]:
    """The decoded messages of ``topic``, each with ``log_time_ns`` as an int."""
    out = []
    for e in events:
        if e.get("event") == "message" and e["topic"] == topic:
            assert e["error"] is None, (topic, e["error"])
            out.append({**e, "log_time_ns": int(e["log_time_ns"])})
    return out


def image_pixels(message: dict):
    """A decoded ``foxglove.RawImage`` (base64 data) as a numpy array (H, W, C) or (H, W)."""
    import numpy as np

    m = message["message"]
    data = base64.b64decode(m["data"])
    if m["encoding"] == "rgb8":
        return np.frombuffer(data, np.uint8).reshape(m["height"], m["width"], 3)
    if m["encoding"] == "32FC1":
        return np.frombuffer(data, "<f4").reshape(m["height"], m["width"])
    raise AssertionError(f"unexpected image encoding {m['encoding']!r}")
