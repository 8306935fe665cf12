"""``radar-repr bench capture``: the live capture path on loopback, with 1 MiB frames.

A child process plays the DCA1000 (the fake's addresses: it sends from 127.0.0.2, as
:mod:`radar_repr_ros.capture.fake` does) and streams frames of the paper's config
(``RadarConfig()``: 128 x 8 x 256 I/Q int16 = 1 MiB, 720.18 packets of 1456 bytes) to this
process, which runs the capture path exactly as ``capture_node``'s receive thread does, minus
ROS: :class:`~radar_repr_ros.capture.udp.DCA1000Receiver` (4 MiB SO_RCVBUF requested) polling
into a :class:`~radar_repr_ros.capture.assembler.FrameAssembler`, then each complete frame
turned into the package's int16 cube (``frame_from_device_bytes``, what the node publishes).

The sender paces each frame as the DCA1000 does with its default 25 us inter-packet delay
(58 MB/s, 18 ms per frame), or faster when the period is shorter than that (the frame then
fills 80 % of the period), and sends frame ``k``'s first byte at ``k / rate``.

Figures:

* CPU % of the capture process (process CPU time / wall time over the run: one core = 100 %)
  at 5 Hz and at 30 Hz;
* the highest frame rate held with 0 loss: rates stepped up (5, 10, 20, 30, 40, 50, 60, 80,
  100, 120, 150, 200 Hz) until a run loses a frame or the sender cannot hold the rate;
* latency from the send of a frame's last packet (the sender's ``time.monotonic``, the same
  clock in both processes) to the frame ready as an int16 cube, p50 / p99.

``--node``: also the real ``capture_node`` (in this process: own Context, the fakes'
DCA1000 config responder and radar CLI on a pty, a ``.cfg`` of the config at the rate; no
subscriber) at 5 and 30 Hz, latency to its ``radar/adc`` publish returning.

Goals (issue 30): 0 frames lost at 30 Hz; capture CPU <= 10 % of a core at 5 Hz; printed,
not asserted.  The sender shares the machine's cores with the capture process.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

SWEEP_HZ = (5, 10, 20, 30, 40, 50, 60, 80, 100, 120, 150, 200)
PACKET_DELAY_S = 25e-6  # the DCA1000's default inter-packet delay (capture_node's default)
CHUNK = 8  # packets sent between pacing checks


def _sender(conn, source_ip: str, frame_bytes: int, seed: int) -> None:
    """The fake DCA1000's data side (child process): for each ``(dest, rate_hz, n)`` command
    stream ``n`` frames from byte 0, reply with the send time of each frame's last packet."""
    import socket

    from radar_repr_ros.capture.dca1000 import MAX_PAYLOAD_BYTES

    rng = np.random.default_rng(seed)
    frame = rng.integers(0, 256, frame_bytes, dtype=np.uint8).tobytes()
    buf = memoryview(frame + frame)  # byte p of the stream is frame[p % F]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((source_ip, 0))
    while True:
        cmd = conn.recv()
        if cmd is None:
            break
        dest, rate_hz, n = cmd
        period = 1.0 / rate_hz
        packets = math.ceil(frame_bytes / MAX_PAYLOAD_BYTES)
        gap = min(PACKET_DELAY_S, 0.8 * period / packets)
        total = n * frame_bytes
        last_sent = [0.0] * n
        seq, p, i = 1, 0, 0
        t0 = time.monotonic() + 0.05
        while p < total:
            k = p // frame_bytes
            # this packet leaves at its frame's start plus its place in the frame
            due = t0 + k * period + (p - k * frame_bytes) / MAX_PAYLOAD_BYTES * gap
            if i % CHUNK == 0:
                wait = due - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            n_bytes = min(MAX_PAYLOAD_BYTES, total - p)
            off = p % frame_bytes
            header = seq.to_bytes(4, "little") + p.to_bytes(6, "little")
            sock.sendto(header + buf[off : off + n_bytes], dest)
            p += n_bytes
            seq += 1
            i += 1
            done_k = p // frame_bytes  # frames whose last byte is now out
            if done_k > k:
                now = time.monotonic()
                for j in range(k, min(done_k, n)):
                    last_sent[j] = now
        conn.send((t0, time.monotonic(), last_sent))
    sock.close()


@dataclass
class RunFigures:
    """One streaming run at ``rate_hz``."""

    rate_hz: float
    frames_sent: int
    frames_ready: int
    incomplete_frames: int
    lost_bytes: int
    sent_rate_hz: float  # what the sender held
    cpu_percent: float  # capture process CPU / wall, one core = 100
    latency_ms_p50: float
    latency_ms_p99: float
    latencies_ms: list[float] = field(repr=False)

    @property
    def lossless(self) -> bool:
        return self.frames_ready == self.frames_sent and self.incomplete_frames == 0

    @property
    def rate_held(self) -> bool:
        return self.sent_rate_hz >= 0.95 * self.rate_hz


class _Bench:
    def __init__(self, config, device: str = "xwr14xx", seed: int = 0) -> None:
        from radar_repr_ros.capture.fake import FAKE_DCA_IP
        from radar_repr_ros.capture.layout import frame_bytes

        self.config = config
        self.device = device
        self.frame_bytes = frame_bytes(config)
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(
            target=_sender, args=(child, FAKE_DCA_IP, self.frame_bytes, seed), daemon=True
        )
        self.proc.start()

    def close(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout=5)

    def run(self, rate_hz: float, n: int) -> RunFigures:
        """Stream ``n`` frames at ``rate_hz`` through a fresh receiver + assembler."""
        from radar_repr_ros.capture.assembler import FrameAssembler
        from radar_repr_ros.capture.layout import frame_from_device_bytes
        from radar_repr_ros.capture.udp import DCA1000Receiver

        asm = FrameAssembler(frame_bytes=self.frame_bytes)
        ready: dict[int, float] = {}
        with DCA1000Receiver(
            asm, "127.0.0.1", 0, socket_buffer=4 * 1024 * 1024, clock=time.monotonic
        ) as rx:

            def step() -> None:
                for f in rx.poll(0.05):  # capture_node's _POLL_S
                    frame_from_device_bytes(f.data, self.config, self.device)
                    ready[f.index] = time.monotonic()

            return self._stream(rx.address, asm, rate_hz, n, ready, step)

    def run_node(self, rate_hz: float, n: int) -> RunFigures:
        """Stream ``n`` frames at ``rate_hz`` to a fresh ``capture_node`` in this process
        (:mod:`radar_repr_ros.nodes.capture_bench_rig`, configured at ``rate_hz``), spun here; a
        frame is ready when its ``radar/adc`` publish returned (no subscriber)."""
        from dataclasses import replace

        from radar_repr_ros.nodes.capture_bench_rig import capture_node_rig

        with capture_node_rig(replace(self.config, frame_rate_hz=rate_hz)) as rig:
            return self._stream(
                rig.data_address, rig.assembler, rate_hz, n, rig.published, rig.spin_once
            )

    def _stream(self, dest, asm, rate_hz: float, n: int, ready: dict, step) -> RunFigures:
        """Have the sender stream ``n`` frames to ``dest``; run ``step()`` (the capture work,
        or a wait while a thread does it) until every frame resolved in ``asm`` or the sender
        is done and 0.5 s passed; ``ready``: frame index -> ready time (monotonic)."""
        self.conn.send((dest, float(rate_hz), int(n)))
        cpu0, wall0 = time.process_time(), time.monotonic()
        cpu1 = wall1 = None
        reply = None
        quiet_until = 0.0
        while True:
            step()
            resolved = asm.counters.frames + asm.counters.incomplete_frames
            if cpu1 is None and resolved >= n:
                cpu1, wall1 = time.process_time(), time.monotonic()
            if reply is None and self.conn.poll():
                reply = self.conn.recv()
                quiet_until = time.monotonic() + 0.5
            if reply is not None and (cpu1 is not None or time.monotonic() > quiet_until):
                break
        if cpu1 is None:
            cpu1, wall1 = time.process_time(), time.monotonic()
        asm.flush()
        t0, t_end, last_sent = reply
        lat = [(ready[k] - last_sent[k]) * 1e3 for k in sorted(ready) if k < n]
        sent_rate = (n - 1) / (last_sent[-1] - last_sent[0]) if n > 1 else float(rate_hz)
        assert wall1 is not None
        return RunFigures(
            rate_hz=float(rate_hz),
            frames_sent=n,
            frames_ready=len(ready),
            incomplete_frames=asm.counters.incomplete_frames,
            lost_bytes=asm.counters.lost_bytes,
            sent_rate_hz=sent_rate,
            cpu_percent=100.0 * (cpu1 - cpu0) / max(wall1 - wall0, 1e-9),
            latency_ms_p50=float(np.percentile(lat, 50)) if lat else math.nan,
            latency_ms_p99=float(np.percentile(lat, 99)) if lat else math.nan,
            latencies_ms=lat,
        )


def measure(
    seconds: float = 5.0, sweep_seconds: float = 2.0, min_frames: int = 3, node: bool = False
) -> dict:
    """The bench's figures (module docstring) as a JSON-ready dict."""
    from radar_repr_ros.capture.layout import frame_bytes
    from radar_repr_ros.config.radar_config import RadarConfig

    cfg = RadarConfig()

    def frames_for(rate: float, secs: float) -> int:
        return max(min_frames, round(rate * secs))

    bench = _Bench(cfg)
    try:
        cpu_runs = {rate: bench.run(rate, frames_for(rate, seconds)) for rate in (5, 30)}
        sweep: list[RunFigures] = []
        held = None
        stop = "every step held"
        for rate in SWEEP_HZ:
            r = bench.run(rate, frames_for(rate, sweep_seconds))
            sweep.append(r)
            if not r.rate_held:
                stop = f"the sender held only {r.sent_rate_hz:.1f} Hz of {rate} Hz"
                break
            if not r.lossless:
                stop = (
                    f"{r.frames_sent - r.frames_ready} of {r.frames_sent} frames lost at {rate} Hz"
                )
                break
            held = rate
        node_runs = (
            {rate: bench.run_node(rate, frames_for(rate, seconds)) for rate in (5, 30)}
            if node
            else {}
        )
    finally:
        bench.close()

    def row(r: RunFigures) -> dict:
        d = asdict(r)
        d.pop("latencies_ms")
        d["lossless"] = r.lossless
        return d

    return {
        "config": "RadarConfig() (128 x 8 x 256 I/Q int16)",
        "frame_bytes": frame_bytes(cfg),
        "path": "DCA1000Receiver.poll -> FrameAssembler -> frame_from_device_bytes",
        "cpu": {str(rate): row(r) for rate, r in cpu_runs.items()},
        "sweep": [row(r) for r in sweep],
        "node": {str(rate): row(r) for rate, r in node_runs.items()},
        "max_lossless_rate_hz": held,
        "sweep_stopped_by": stop,
        "goals": {
            "lossless_at_30_hz": cpu_runs[30].lossless,
            "cpu_at_5_hz_le_10_percent": cpu_runs[5].cpu_percent <= 10.0,
        },
    }


def _print(res: dict) -> None:
    print(
        f"capture path on loopback, {res['frame_bytes']} B frames ({res['config']}): {res['path']}"
    )
    print(
        f"{'rate Hz':>7} {'sent':>5} {'ready':>5} {'lost':>5} {'sender Hz':>9} {'CPU %':>6} "
        f"{'lat p50 ms':>10} {'lat p99 ms':>10}"
    )
    rows = [("cpu", r) for r in res["cpu"].values()] + [("sweep", r) for r in res["sweep"]]
    rows += [("node", r) for r in res["node"].values()]
    for kind, r in rows:
        print(
            f"{r['rate_hz']:>7.0f} {r['frames_sent']:>5} {r['frames_ready']:>5} "
            f"{r['frames_sent'] - r['frames_ready']:>5} {r['sent_rate_hz']:>9.1f} "
            f"{r['cpu_percent']:>6.1f} {r['latency_ms_p50']:>10.2f} {r['latency_ms_p99']:>10.2f}"
            + {"cpu": "", "sweep": "  (sweep)", "node": "  (capture_node, to publish)"}[kind]
        )
    print(
        f"highest rate held with 0 loss: {res['max_lossless_rate_hz']} Hz "
        f"(stopped: {res['sweep_stopped_by']})"
    )
    c5, c30 = res["cpu"]["5"], res["cpu"]["30"]
    print(
        f"goal: 0 frames lost at 30 Hz: {c30['frames_sent'] - c30['frames_ready']} lost -> "
        f"{'PASS' if res['goals']['lossless_at_30_hz'] else 'MISS'}"
    )
    print(
        f"goal: capture CPU <= 10 % of a core at 5 Hz: {c5['cpu_percent']:.1f} % -> "
        f"{'PASS' if res['goals']['cpu_at_5_hz_le_10_percent'] else 'MISS'}"
        f" (30 Hz: {c30['cpu_percent']:.1f} %)"
    )
    if res["node"]:
        n5, n30 = res["node"]["5"], res["node"]["30"]
        print(
            f"capture_node (to publish, no subscriber): CPU {n5['cpu_percent']:.1f} % at 5 Hz "
            f"-> {'PASS' if n5['cpu_percent'] <= 10.0 else 'MISS'}, {n30['cpu_percent']:.1f} % "
            f"at 30 Hz; {n30['frames_sent'] - n30['frames_ready']} frames lost at 30 Hz -> "
            f"{'PASS' if n30['lossless'] else 'MISS'}"
        )


def run(args) -> int:
    seconds = getattr(args, "seconds", None)
    seconds = 5.0 if seconds is None else float(seconds)
    if not seconds > 0:
        raise ValueError(f"--seconds must be > 0, got {seconds}")
    node = bool(getattr(args, "node", False))
    if node:
        import importlib.util

        if importlib.util.find_spec("rclpy") is None:
            raise ValueError(
                "'bench capture --node' needs rclpy (ROS 2 Jazzy), not importable here"
            )
    res = measure(seconds=seconds, sweep_seconds=min(seconds, 2.0), node=node)
    _print(res)
    if getattr(args, "json", None):
        Path(args.json).write_text(json.dumps(res, indent=2))
        print(f"figures: {args.json}")
    return 0
