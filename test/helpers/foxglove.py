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


# --- a raw WebSocket client on a plain socket: handshakes with any header, and a client that
# subscribes and then never reads (what no well-behaved library lets a test do)

SUBPROTOCOL = "foxglove.sdk.v1"


def handshake(port: int, *, host: str | None = None, origin: str | None = None, rcvbuf: int = 0):
    """Open ``ws://127.0.0.1:port`` with this ``Host`` (default ``127.0.0.1:port``) and
    ``Origin`` (default none); returns ``(socket, status line, bytes after the head)``."""
    import os
    import socket

    sock = socket.socket()
    if rcvbuf:  # before connect: the window the server sees
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    sock.settimeout(10.0)
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    lines = [
        "GET / HTTP/1.1",
        f"Host: {host or f'127.0.0.1:{port}'}",
        "Upgrade: websocket",
        "Connection: Upgrade",
        f"Sec-WebSocket-Key: {key}",
        "Sec-WebSocket-Version: 13",
        f"Sec-WebSocket-Protocol: {SUBPROTOCOL}",
        *([f"Origin: {origin}"] if origin is not None else []),
    ]
    sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(4096)
        if not chunk:
            break
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    return sock, head.decode("latin-1").split("\r\n")[0], rest


def status_code(port: int, **headers) -> int:
    """The HTTP status a handshake with these headers gets (the socket closed after)."""
    sock, status, _ = handshake(port, **headers)
    sock.close()
    return int(status.split()[1]) if status else 0


def _split_frame(buf: bytes):
    """``(opcode, payload, rest)`` of the first whole server (unmasked) frame, or None."""
    import struct

    if len(buf) < 2:
        return None
    n, offset = buf[1] & 0x7F, 2
    if n == 126:
        if len(buf) < 4:
            return None
        n, offset = struct.unpack(">H", buf[2:4])[0], 4
    elif n == 127:
        if len(buf) < 10:
            return None
        n, offset = struct.unpack(">Q", buf[2:10])[0], 10
    if len(buf) < offset + n:
        return None
    return buf[0] & 0x0F, buf[offset : offset + n], buf[offset + n :]


def _frames(sock, buf: bytes):
    """Yield ``(opcode, payload)`` of the server's frames, reading ``sock`` as needed."""
    while True:
        frame = _split_frame(buf)
        if frame is None:
            chunk = sock.recv(65536)
            if not chunk:
                return
            buf += chunk
            continue
        opcode, payload, buf = frame
        yield opcode, payload


def _send_text(sock, text: str) -> None:
    import os
    import struct

    data, mask = text.encode(), os.urandom(4)
    n = len(data)
    size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
    sock.sendall(bytes([0x81]) + size + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))


def subscribe_all(port: int, channels: int, *, rcvbuf: int = 0):
    """A raw client subscribed to the first ``channels`` channels the server advertises;
    returns its socket (the caller decides whether it ever reads again)."""
    import json

    sock, status, rest = handshake(port, rcvbuf=rcvbuf)
    assert status.split()[1] == "101", status
    ids: list[int] = []
    for opcode, payload in _frames(sock, rest):
        if opcode == 1:
            message = json.loads(payload)
            if message.get("op") == "advertise":
                ids += [c["id"] for c in message["channels"]]
        if len(ids) >= channels:
            break
    assert len(ids) >= channels, ids
    subs = [{"id": k, "channelId": c} for k, c in enumerate(ids)]
    _send_text(sock, json.dumps({"op": "subscribe", "subscriptions": subs}))
    return sock
