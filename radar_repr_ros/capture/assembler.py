"""DCA1000 data packets -> complete ADC frames, with loss accounting and drift-following stamps.

Pure Python + numpy, no sockets: :class:`FrameAssembler` is fed ``(arrival_time_s, datagram)``
pairs (what a receiver reads, :mod:`radar_repr_ros.capture.receiver`) and returns the frames
they complete, so every rule below is tested without a network.

Frame rules
-----------
* ``frame_bytes`` F = ``C * V * S * 4`` (:func:`radar_repr_ros.capture.layout.frame_bytes`); the
  DCA1000 streams frames back to back, so byte ``b`` of the recording is byte ``b % F`` of
  frame ``k = b // F``.  A datagram's byte count (bytes sent before it) places its payload:
  the frame index survives lost packets, and F need not be a multiple of the 1456-byte payload
  (a 1 MiB frame is 720.18 packets: a frame starts on a packet boundary only every 91 frames,
  and a packet may span two frames, or several for a tiny F).
* Payload bytes are written at their byte count, so packets reordered within the window land
  in place.  A frame is emitted only when every one of its F bytes arrived; frames are emitted
  in increasing ``k`` and never twice.
* At most ``window`` consecutive frames (default 3) are open.  When a packet opens frame ``k``
  the frames below ``k - window + 1`` are given up, and when frame ``k`` completes every older
  open frame is given up; a given-up frame counts in ``incomplete_frames`` and its missing
  bytes in ``lost_bytes`` (a frame of which no byte arrived, e.g. in a multi-frame gap, counts
  with all F bytes).  Memory: ``window`` frame buffers.
* The first frame of a capture that starts mid-frame (first byte count not a multiple of F) is
  dropped and counted in ``partial_first_frames``, not in ``incomplete_frames``/``lost_bytes``
  (its bytes were sent before we listened).
* ``duplicate_packets``: a datagram that brings no new byte: its bytes are already in open
  frames (same byte count) or belong to frames emitted (one of the last 64, which had every
  byte already).  ``late_packets``: a datagram that brings no new byte because its frame was
  given up (or emitted longer ago): reordered past the window, or a duplicate of one.
  ``bad_packets``: no payload, or bytes that overlap an earlier packet's without matching it
  (not a DCA1000 stream); dropped.
* Reordering is recovered while the packet's frame is open: until a newer frame completes or
  the window overflows.  Frames are emitted in order without waiting for older ones, so a
  packet that arrives after the next frame completed is late.

Stamps
------
``t(k) = t0 + k * T`` is fitted to the *lower envelope* of the arrival times of each frame's
first packet (the one carrying byte ``k * F``) over the last ``fit_window`` frames (default
256: 51 s at 5 Hz): ``T`` is the slope between the lowest point (relative to the nominal
period) of the first third of the window and that of the last third, and ``t0`` then puts the
line under every point.  Network and scheduling delays only ever add to an arrival time, so
the envelope drops that jitter; its slope is the radar's frame period in the host clock, so
the stamps follow clock drift; the line moves only when a new lowest arrival enters the fit,
so consecutive stamps are one period apart.  (Measured on the fake with arrivals jittered
uniformly over 2 ms and a 50 ppm drift, 95 frames: median stamp error 0.13 ms against 1 ms for
the raw arrivals; in the tests.)  Until two frames are seen the slope is the config's nominal
period.

The stamp of frame ``k`` is ``t(k) - first_packet_delay_s``: the frame start (the first chirp's
start) in the host clock.  :func:`first_packet_delay_s` = ADC start time + the first chirp's
sampling time (the radar sends chirp 0's samples once they are sampled); the rest of the delay
(LVDS, the DCA1000's buffering, Ethernet and the kernel: tens of microseconds on a direct link)
is a constant bias, not corrected.  ``fit_residual_s`` is the latest frame's arrival minus the
fitted line (>= 0 up to drift): its jitter.

Stamps strictly increase: the stamp of an emitted frame ``k`` is never less than
``s_prev + (k - k_prev - 1/2) * T_nom``, where ``(k_prev, s_prev)`` is the previous emitted
frame and its stamp and ``T_nom`` the config's nominal period (one frame after the last:
at least half a period later; after a gap of frames, at most half a period before the grid).
The fit alone can step back: when a sender fell 10-30 ms behind on a 20 ms period and then
caught up, the first on-time arrival is a new lowest point far under the line, and the line
drops by more than a period at once.  The floor holds the stamps until the line passes it;
``stamp_floor_hits`` counts the frames it held.

Why not PyPI ``xwr`` 0.5.1's receiver
-------------------------------------
RadarML ``xwr`` (MIT) has a C ``recvmmsg`` receiver, ``xwr.capture._fast.FrameStream``, that
zero-fills by byte count and flags incomplete frames.  Measured on the same impaired loopback
stream (tiny config, 95 frames of 8192 bytes; ``_fast`` loaded alone, nothing installed):
one swapped packet cost xwr a frame (94 of 95 flagged complete) and this assembler none (95
bit-exact); a duplicate is discarded by both but xwr does not count it; both drop exactly one
frame for one lost packet and for a mid-stream start.  xwr also gives no frame index (a
multi-frame gap is a run of zero-filled frames), stamps each frame with the wall clock at its
first byte (the jitter this fit removes), reads the socket itself (no pure function to test
against), its pure-Python fallback marks zero-filled frames complete, and the package pulls
pyfftw, jaxtyping, beartype and pyserial.  This assembler runs at ~190 MB/s (7.7 us per
1456-byte packet, 1 MiB frames, one core of the 2-core dev machine): 6x the 31 MB/s of
1 MiB frames at 30 Hz, ~3 % of a core at 5 Hz.
"""

from __future__ import annotations

import bisect
from collections import deque
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from radar_repr_ros.capture.dca1000 import DATA_HEADER_BYTES
from radar_repr_ros.capture.layout import frame_bytes as config_frame_bytes
from radar_repr_ros.config.radar_config import RadarConfig

#: how many emitted frames are remembered to tell a duplicate from a late packet
RECENT_EMITTED = 64

__all__ = [
    "AssembledFrame",
    "CaptureCounters",
    "EnvelopeClock",
    "FrameAssembler",
    "first_packet_delay_s",
]


def first_packet_delay_s(config: RadarConfig) -> float:
    """Frame start -> the first data packet leaving the radar, s: ADC start + chirp 0 sampling."""
    return config.adc_start_time_s + config.sampling_time_s


@dataclass
class CaptureCounters:
    """What happened to the stream (cumulative; see the module docstring for each rule)."""

    packets: int = 0
    payload_bytes: int = 0
    frames: int = 0  # complete frames emitted
    incomplete_frames: int = 0
    lost_bytes: int = 0
    partial_first_frames: int = 0
    duplicate_packets: int = 0
    late_packets: int = 0
    bad_packets: int = 0
    stamp_floor_hits: int = 0  # stamps raised to keep them strictly increasing

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class AssembledFrame:
    """One complete frame: index ``k``, the F device bytes (uint8, owned by the caller), the
    arrival of its first packet and its fitted stamp (frame start, s, the arrival clock)."""

    index: int
    data: np.ndarray
    first_arrival_s: float
    stamp_s: float


class EnvelopeClock:
    """Online lower-envelope fit ``t(k) = t0 + k * T`` over the last ``window`` points."""

    def __init__(self, nominal_period_s: float, window: int = 64) -> None:
        if window < 2:
            raise ValueError(f"the stamp fit needs a window of >= 2 frames, got {window}")
        if not nominal_period_s > 0:
            raise ValueError(f"nominal_period_s must be > 0, got {nominal_period_s}")
        self.nominal_period_s = float(nominal_period_s)
        self._points: deque[tuple[int, float]] = deque(maxlen=window)
        self._ref: tuple[int, float] | None = None  # (k, t) origin, for float precision
        self._line: tuple[float, float] = (0.0, nominal_period_s)  # t - t_ref = a + b (k - k_ref)
        self.residual_s = 0.0

    def add(self, k: int, t: float) -> None:
        """Add frame ``k``'s first-packet arrival ``t`` (s); ``k`` must increase."""
        if self._ref is None:
            self._ref = (k, t)
        elif self._points and k <= self._points[-1][0]:
            raise ValueError(f"frame {k} added after frame {self._points[-1][0]}")
        k_ref, t_ref = self._ref
        self._points.append((k - k_ref, t - t_ref))
        self._line = self._fit()
        a, b = self._line
        self.residual_s = (t - t_ref) - (a + b * (k - k_ref))

    def _fit(self) -> tuple[float, float]:
        pts = list(self._points)
        if len(pts) == 1:
            k, t = pts[0]
            return t - self.nominal_period_s * k, self.nominal_period_s
        # the lowest point (relative to the nominal period) of the first and of the last third
        # of the window: a slope over at least a third of the window, then the line moved down
        # under every point
        nominal = self.nominal_period_s
        third = max(1, len(pts) // 3)
        k1, t1 = min(pts[:third], key=lambda p: p[1] - nominal * p[0])
        k2, t2 = min(pts[-third:], key=lambda p: p[1] - nominal * p[0])
        b = (t2 - t1) / (k2 - k1)
        a = min(t - b * k for k, t in pts)
        return a, b

    def __call__(self, k: int) -> float:
        """The fitted arrival time of frame ``k`` (s, the clock of :meth:`add`)."""
        if self._ref is None:
            raise ValueError("no frame was added to the stamp fit yet")
        k_ref, t_ref = self._ref
        a, b = self._line
        return t_ref + a + b * (k - k_ref)

    @property
    def period_s(self) -> float:
        """The fitted frame period (s per frame, host clock)."""
        return self._line[1]


class _OpenFrame:
    __slots__ = ("buf", "filled", "starts", "ends", "start_arrival")

    def __init__(self, buf: np.ndarray) -> None:
        self.buf = buf
        self.filled = 0
        self.starts: list[int] = []
        self.ends: list[int] = []
        self.start_arrival: float | None = None

    def classify(self, lo: int, hi: int) -> tuple[str, int]:
        """('new', insert position), ('dup', -1) or ('overlap', -1) for bytes [lo, hi)."""
        starts, ends = self.starts, self.ends
        i = bisect.bisect_right(starts, lo)
        if i and starts[i - 1] == lo and ends[i - 1] == hi:
            return "dup", -1
        if (i and ends[i - 1] > lo) or (i < len(starts) and starts[i] < hi):
            return "overlap", -1
        return "new", i


class FrameAssembler:
    """Reassemble frames of ``frame_bytes`` from DCA1000 datagrams (module docstring).

    ``config`` gives F and the stamp fit's nominal period and first-packet delay; pass
    ``frame_bytes`` alone for a bare byte stream (stamps then use a 1 s nominal period and no
    delay).  :meth:`feed` returns the frames a datagram completed (usually none, sometimes one).
    """

    def __init__(
        self,
        config: RadarConfig | None = None,
        *,
        frame_bytes: int | None = None,
        window: int = 3,
        fit_window: int = 256,
    ) -> None:
        if config is None and frame_bytes is None:
            raise ValueError("give a RadarConfig or frame_bytes")
        if frame_bytes is None:
            assert config is not None
            frame_bytes = config_frame_bytes(config)
        self.frame_bytes = int(frame_bytes)
        if self.frame_bytes <= 0:
            raise ValueError(f"frame_bytes must be > 0, got {self.frame_bytes}")
        if window < 1:
            raise ValueError(f"window must be >= 1 frame, got {window}")
        self.window = int(window)
        period = 1.0 / config.frame_rate_hz if config is not None else 1.0
        self.delay_s = first_packet_delay_s(config) if config is not None else 0.0
        self.nominal_period_s = period
        self._last_stamp: tuple[int, float] | None = None  # (k, stamp) of the last emitted
        self.clock = EnvelopeClock(period, fit_window)
        self.counters = CaptureCounters()
        self._open: dict[int, _OpenFrame] = {}
        self._spare: list[np.ndarray] = []
        self._next_k: int | None = None  # lowest frame not yet emitted or given up
        self._partial_k: int | None = None  # the mid-stream first frame, if any
        self._emitted: set[int] = set()  # the last RECENT_EMITTED frames emitted
        self._emitted_order: deque[int] = deque()

    # --- state ------------------------------------------------------------------------------
    @property
    def open_frames(self) -> list[int]:
        """Indices of the frames being filled (at most ``window``)."""
        return sorted(self._open)

    @property
    def next_frame(self) -> int | None:
        """The lowest frame index not yet emitted or given up (None before the first packet)."""
        return self._next_k

    def diagnostics(self) -> dict[str, Any]:
        """Counters plus the stamp fit's period and residual (s)."""
        out: dict[str, Any] = self.counters.as_dict()
        out["fit_period_s"] = self.clock.period_s
        out["fit_residual_s"] = self.clock.residual_s
        return out

    # --- input ------------------------------------------------------------------------------
    def feed(
        self, arrival_s: float, packet: bytes | bytearray | memoryview
    ) -> list[AssembledFrame]:
        """Add one raw datagram (10-byte header + payload) that arrived at ``arrival_s``."""
        if len(packet) <= DATA_HEADER_BYTES:
            self.counters.packets += 1
            self.counters.bad_packets += 1
            return []
        view = memoryview(packet)
        byte_count = int.from_bytes(view[4:DATA_HEADER_BYTES], "little")
        return self.feed_payload(arrival_s, byte_count, view[DATA_HEADER_BYTES:])

    def feed_payload(
        self, arrival_s: float, byte_count: int, payload: bytes | bytearray | memoryview
    ) -> list[AssembledFrame]:
        """Add the payload of a datagram whose byte count is ``byte_count``."""
        c = self.counters
        c.packets += 1
        n = len(payload)
        if n == 0:
            c.bad_packets += 1
            return []
        c.payload_bytes += n
        size = self.frame_bytes
        k0 = byte_count // size
        k1 = (byte_count + n - 1) // size
        if self._next_k is None:
            self._next_k = k0
            if byte_count % size:
                self._partial_k = k0
        if k1 < self._next_k:  # every byte is for a resolved frame
            if all(k in self._emitted for k in range(k0, k1 + 1)):
                c.duplicate_packets += 1  # an emitted frame had all its bytes already
            else:
                c.late_packets += 1
            return []
        first = max(k0, self._next_k)
        # classify every part first: a packet is placed whole or not at all
        parts = []
        for k in range(first, k1 + 1):
            base = k * size
            lo = max(byte_count, base) - base
            hi = min(byte_count + n, base + size) - base
            fr = self._open.get(k)
            kind, pos = ("new", 0) if fr is None else fr.classify(lo, hi)
            if kind == "overlap":
                c.bad_packets += 1
                return []
            parts.append((k, lo, hi, kind, pos))
        if all(kind == "dup" for *_, kind, _ in parts):
            if all(k in self._emitted for k in range(k0, first)):
                c.duplicate_packets += 1
            else:
                c.late_packets += 1
            return []
        if k1 >= self._next_k + self.window:
            self._give_up_below(k1 - self.window + 1)
        out: list[AssembledFrame] = []
        for k, lo, hi, kind, pos in parts:
            if kind == "dup" or k < self._next_k:
                continue
            fr = self._open.get(k)
            if fr is None:
                fr = self._open[k] = _OpenFrame(self._new_buffer())
                pos = 0
            src = lo + k * size - byte_count
            fr.buf[lo:hi] = np.frombuffer(payload, np.uint8, hi - lo, src)
            fr.starts.insert(pos, lo)
            fr.ends.insert(pos, hi)
            fr.filled += hi - lo
            if lo == 0:
                fr.start_arrival = arrival_s
            if fr.filled == size:
                out.append(self._emit(k))
        return out

    def flush(self) -> None:
        """End of stream: give up every open frame (they can no longer complete)."""
        if self._open:
            self._give_up_below(max(self._open) + 1)

    # --- internals --------------------------------------------------------------------------
    def _new_buffer(self) -> np.ndarray:
        return self._spare.pop() if self._spare else np.empty(self.frame_bytes, np.uint8)

    def _resolve(self, k: int, fr: _OpenFrame | None) -> None:
        """Feed frame ``k``'s start arrival (if seen) to the stamp fit, in increasing k."""
        if fr is not None and fr.start_arrival is not None:
            self.clock.add(k, fr.start_arrival)

    def _give_up_below(self, k_stop: int) -> None:
        """Give up every frame in [next_k, k_stop) (open or never seen)."""
        assert self._next_k is not None
        if k_stop <= self._next_k:
            return
        c = self.counters
        seen = sorted(k for k in self._open if k < k_stop)
        unseen = (k_stop - self._next_k) - len(seen)
        c.incomplete_frames += unseen
        c.lost_bytes += unseen * self.frame_bytes
        for k in seen:
            fr = self._open.pop(k)
            self._resolve(k, fr)
            if k == self._partial_k:
                c.partial_first_frames += 1
            else:
                c.incomplete_frames += 1
                c.lost_bytes += self.frame_bytes - fr.filled
            self._spare.append(fr.buf)
        self._next_k = k_stop

    def _emit(self, k: int) -> AssembledFrame:
        self._give_up_below(k)
        fr = self._open.pop(k)
        self._next_k = k + 1
        self._resolve(k, fr)
        self.counters.frames += 1
        self._emitted.add(k)
        self._emitted_order.append(k)
        if len(self._emitted_order) > RECENT_EMITTED:
            self._emitted.discard(self._emitted_order.popleft())
        assert fr.start_arrival is not None  # byte 0 arrived
        stamp = self.clock(k) - self.delay_s
        if self._last_stamp is not None:  # strictly increasing (module docstring)
            k_prev, s_prev = self._last_stamp
            floor = s_prev + (k - k_prev - 0.5) * self.nominal_period_s
            if stamp < floor:
                stamp = floor
                self.counters.stamp_floor_hits += 1
        self._last_stamp = (k, stamp)
        return AssembledFrame(k, fr.buf, fr.start_arrival, stamp)
