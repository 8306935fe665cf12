"""A fake DCA1000EVM for tests and benches: a config responder and an impaired packet streamer.

* :class:`FakeDCAConfig`: a UDP config responder (default 127.0.0.2, so that it and the host
  side on 127.0.0.1 have different addresses, as on the real link); it answers each config
  request with the 8-byte reply, and can answer a command with an error status or not at all.
* :func:`packetize`: frames (already in the device byte layout,
  :func:`radar_repr_ros.capture.layout.device_bytes_from_frame`) -> the DCA1000's datagrams:
  sequence numbers from 1, byte counts of the bytes sent before, payloads of 1456 bytes that
  run across frame boundaries.
* :func:`impair`: the network's and the host's faults on that list (loss, duplicates, swaps, a
  mid-stream start, multi-frame gaps); :func:`arrival_times`: arrival times on a frame grid
  with jitter and drift; :func:`send_datagrams`: the list over UDP.
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from radar_repr_ros.capture.dca1000 import (
    MAX_PAYLOAD_BYTES,
    Command,
    ProtocolError,
    decode_request,
    encode_data_packet,
    encode_reply,
)

FAKE_DCA_IP = "127.0.0.2"

__all__ = [
    "FAKE_DCA_IP",
    "FakeDCAConfig",
    "FakeRadarCLI",
    "Impairments",
    "arrival_times",
    "impair",
    "packetize",
    "send_datagrams",
]


def packetize(
    frames: Iterable[Any], payload_bytes: int = MAX_PAYLOAD_BYTES, first_sequence: int = 1
) -> Iterator[bytes]:
    """The DCA1000 datagrams that carry ``frames`` (each a bytes-like of device bytes) back to
    back: u32 sequence, u48 byte count before the packet, ``payload_bytes`` of payload (the
    last packet may be shorter)."""
    pending = bytearray()
    sent = 0
    seq = first_sequence
    for frame in frames:
        pending += np.ascontiguousarray(frame).reshape(-1).view(np.uint8).tobytes()
        while len(pending) >= payload_bytes:
            yield encode_data_packet(seq, sent, pending[:payload_bytes])
            del pending[:payload_bytes]
            sent += payload_bytes
            seq += 1
    if pending:
        yield encode_data_packet(seq, sent, pending)


def byte_count(datagram: bytes) -> int:
    """The byte count field of a datagram."""
    return int.from_bytes(datagram[4:10], "little")


@dataclass(frozen=True)
class Impairments:
    """Faults applied by :func:`impair`, by packet index in the clean stream (0-based).

    ``start_byte``: the host starts listening here (a mid-stream start): packets whose byte
    count is below it never arrive.  ``gap_frames``: ``(first, stop)`` frame ranges of which
    no packet arrives (a multi-frame gap: packets touching any frame in the range are lost).
    ``drop``: lost packets.  ``duplicate``: packets that arrive twice (the copy
    ``duplicate_lag`` packets later).  ``swap``: packet ``i`` arrives after packet ``i + 1``.
    """

    start_byte: int = 0
    gap_frames: Sequence[tuple[int, int]] = ()
    drop: Collection[int] = ()
    duplicate: Collection[int] = ()
    duplicate_lag: int = 1
    swap: Collection[int] = ()
    frame_bytes: int = 0  # needed for gap_frames


def impair(datagrams: Sequence[bytes], imp: Impairments) -> list[tuple[int, bytes]]:
    """``(clean index, datagram)`` in arrival order after the faults of ``imp``."""
    if imp.gap_frames and imp.frame_bytes <= 0:
        raise ValueError("gap_frames needs Impairments.frame_bytes")
    kept: list[tuple[int, bytes]] = []
    for i, d in enumerate(datagrams):
        bc = byte_count(d)
        if bc < imp.start_byte or i in imp.drop:
            continue
        if imp.gap_frames:
            k0 = bc // imp.frame_bytes
            k1 = (bc + len(d) - 11) // imp.frame_bytes
            if any(k1 >= a and k0 < b for a, b in imp.gap_frames):
                continue
        kept.append((i, d))
    out = list(kept)
    for i in sorted(imp.swap):
        pos = next((j for j, (idx, _) in enumerate(out) if idx == i), None)
        if pos is not None and pos + 1 < len(out):
            out[pos], out[pos + 1] = out[pos + 1], out[pos]
    for i in sorted(imp.duplicate, reverse=True):
        pos = next((j for j, (idx, _) in enumerate(out) if idx == i), None)
        if pos is not None:
            out.insert(min(pos + imp.duplicate_lag + 1, len(out)), out[pos])
    return out


def arrival_times(
    datagrams: Sequence[tuple[int, bytes]],
    frame_bytes: int,
    period_s: float,
    *,
    t0_s: float = 1000.0,
    delay_s: float = 0.0,
    byte_rate: float = 50e6,
    jitter_s: float = 0.0,
    drift: float = 0.0,
    seed: int = 0,
) -> np.ndarray:
    """An arrival time for each datagram: frame ``k`` starts at ``t0 + k * period * (1 +
    drift)`` (the radar's clock seen by the host), its first byte is out ``delay_s`` later and
    its bytes flow at ``byte_rate`` B/s; a datagram leaves when its last byte is out, and
    arrives after a jitter uniform in ``[0, jitter_s)`` (delays only add), never before the
    datagram ahead of it (a FIFO link: the times are non-decreasing in list order)."""
    rng = np.random.default_rng(seed)
    t = np.empty(len(datagrams))
    last = -np.inf
    for j, (_, d) in enumerate(datagrams):
        k, offset = divmod(byte_count(d) + len(d) - 11, frame_bytes)  # leaves when full
        nominal = t0_s + k * period_s * (1.0 + drift) + delay_s + offset / byte_rate
        last = max(last, nominal + rng.uniform(0.0, jitter_s) if jitter_s else nominal)
        t[j] = last
    return t


def send_datagrams(
    datagrams: Iterable[bytes],
    dest: tuple[str, int],
    *,
    source_ip: str = FAKE_DCA_IP,
    pace_every: int = 0,
    pace_s: float = 0.0,
) -> int:
    """Send ``datagrams`` to ``dest`` from ``source_ip``; sleep ``pace_s`` every ``pace_every``
    packets (0: no pacing).  Returns the number sent."""
    n = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((source_ip, 0))
        for d in datagrams:
            sock.sendto(d, dest)
            n += 1
            if pace_every and n % pace_every == 0:
                time.sleep(pace_s)
    return n


class FakeDCAConfig:
    """UDP config responder on ``(ip, port)`` (port 0: any free port, see :attr:`address`).

    ``status``: command -> the status its reply carries (non-zero = an error); ``silent``:
    commands it never answers (the host times out).  ``commands`` logs ``(command, payload)``
    of every request received, ``malformed`` counts requests that did not decode.
    READ_FPGA_VERSION answers ``fpga_version_status`` (2.8 in record mode by default)."""

    def __init__(
        self,
        ip: str = FAKE_DCA_IP,
        port: int = 0,
        *,
        status: dict[int, int] | None = None,
        silent: Collection[int] = (),
        fpga_version_status: int = (8 << 7) | 2,
    ) -> None:
        self.status = dict(status or {})
        self.silent = set(silent)
        self.fpga_version_status = fpga_version_status
        self.commands: list[tuple[int, bytes]] = []
        self.malformed = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((ip, port))
        self.sock.settimeout(0.05)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="fake-dca-config", daemon=True)
        self._thread.start()

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, peer = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                command, payload = decode_request(data)
            except ProtocolError:
                self.malformed += 1
                continue
            self.commands.append((command, payload))
            if command in self.silent:
                continue
            if command == Command.READ_FPGA_VERSION:
                reply_status = self.fpga_version_status
            else:
                reply_status = self.status.get(command, 0)
            self.sock.sendto(encode_reply(command, reply_status), peer)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()

    def __enter__(self) -> FakeDCAConfig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FakeRadarCLI:
    """A TI mmWave CLI on a pty (``os.openpty``): :attr:`port` is the device to open.

    A thread reads command lines and answers each as the SDK firmware does: the echo, ``Done``
    and the prompt ``mmwDemo:/>``; a command named in ``errors`` gets that text (e.g.
    ``"Error -1"``) and the prompt instead, one in ``silent`` no answer.  ``commands`` logs the
    lines received, in order."""

    PROMPT = "mmwDemo:/>"

    def __init__(self, errors: dict[str, str] | None = None, silent: Collection[str] = ()) -> None:
        import os

        self.errors = dict(errors or {})
        self.silent = set(silent)
        self.commands: list[str] = []
        self.master, self._slave = os.openpty()
        self.port = os.ttyname(self._slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="fake-radar-cli", daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        import os
        import select

        pending = b""
        while not self._stop.is_set():
            try:
                if not select.select([self.master], [], [], 0.05)[0]:
                    continue
                pending += os.read(self.master, 4096)
            except OSError:
                return
            while b"\n" in pending:
                raw, pending = pending.split(b"\n", 1)
                line = raw.decode("ascii", "replace").strip()
                if not line:
                    continue
                self.commands.append(line)
                name = line.split()[0]
                if name in self.silent:
                    continue
                answer = self.errors.get(name, "Done")
                os.write(self.master, f"{line}\r\n{answer}\r\n\n{self.PROMPT}".encode())

    def close(self) -> None:
        import os

        self._stop.set()
        self._thread.join(timeout=2.0)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> FakeRadarCLI:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def capture_node_parameters(cfg_file: str, dca: FakeDCAConfig, radar: FakeRadarCLI) -> dict:
    """The ``capture_node`` parameters that point it at these fakes on loopback: the .cfg, the
    fake CLI's pty, the fake DCA1000's config address and any free data port."""
    return {
        "cfg_file": str(cfg_file),
        "cli_port": radar.port,
        "host_ip": "127.0.0.1",
        "dca_ip": dca.address[0],
        "dca_config_port": dca.address[1],
        "dca_data_port": 0,
    }
