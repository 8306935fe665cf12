"""The Foxglove test client from the tests: started, awaited and read back by
:mod:`radar_repr_ros.viz.client` (re-exported here); what arrived, decoded."""

from __future__ import annotations

import base64

from radar_repr_ros.viz.client import (  # noqa: F401 - the tests import them from here
    client_missing,
    read_events,
    start_client,
    wait_subscribed,
)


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
