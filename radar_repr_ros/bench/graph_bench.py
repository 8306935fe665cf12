"""``radar-repr bench graph``: the node graph on this machine, one process per node.

Figures (printed; ``--json OUT`` keeps them):

* **latency**: ADC publish -> estimate receive, p50 / p99 over ``10 x --frames`` frames at the
  recorded 5 Hz, live QoS (sensor data), for the learned row (dsp_node -> encoder_node ->
  task_node) and the classical row (dsp_node -> baseline_node).  The bench process publishes
  the frames of a simulated bag and timestamps each publish and each arrival with one clock
  (its node, the only rclpy of the bench: :mod:`radar_repr_ros.nodes.bench_probe`).
* **CPU per node** at 5 Hz: (user + system) CPU time of each node process over the window,
  in % of one core, from ``/proc/<pid>/stat``.
* **sustained replay rate** in evaluation mode: ``replay_node`` at ``rate: 0`` (as fast as the
  evaluator's flow control allows) through the whole graph; frames evaluated per second
  between the first and the last evaluated frame, and the frames lost at every stage (0).
* **bytes per frame per topic**: serialized CDR size of each message a frame produces.
* **codec cost**: our message <-> numpy path (``np.frombuffer`` views, one memcpy into
  ``array.array``) against the Python-list path, paired and interleaved in one process.

Weights: the shipped ones when present, else seeded untrained ones (same architecture and
cost; said in the output).
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

from .timing import process_cpu_seconds

if TYPE_CHECKING:
    from radar_repr_ros.nodes.bench_probe import Probe


def _pct(values, q):
    vals = sorted(values)
    if not vals:
        return float("nan")
    k = (len(vals) - 1) * q / 100
    lo, hi = int(k), min(int(k) + 1, len(vals) - 1)
    return vals[lo] + (vals[hi] - vals[lo]) * (k - lo)


def _weights(tmp: Path, model: str) -> tuple[str, str, str]:
    from radar_repr_ros.models.paths import available_kinds, weights_path

    if model in available_kinds():
        return str(weights_path(model, "encoder")), str(weights_path(model, "heads")), "shipped"
    from radar_repr_ros.models.testing import tiny_weights

    enc, heads = tiny_weights(tmp, model)
    return str(enc), str(heads), "untrained (no shipped weights in this checkout)"


def _bag(tmp: Path, frames: int) -> Path:
    from radar_repr_ros.sim.generate import simulate_bag

    path = tmp / f"wall_{frames}"
    simulate_bag("wall", frames, 2, path)
    return path


def _timed_window(probe: Probe, procs: dict, raws: list, frames: int) -> dict[str, float]:
    """Publish the measured frames; CPU of every node process and of the bench over the window,
    in % of one core."""
    cpu0 = {n: process_cpu_seconds(p.pid) for n, p in procs.items()}
    me0, wall0 = time.process_time(), time.monotonic()
    probe.publish_at_5hz(raws, frames)
    window = time.monotonic() - wall0
    cpu = {n: 100 * (process_cpu_seconds(p.pid) - cpu0[n]) / window for n, p in procs.items()}
    cpu["bench (ADC publisher)"] = 100 * (time.process_time() - me0) / window
    return cpu


def _latency_rows(probe: Probe) -> dict:
    """Publish -> arrival statistics of each row, over the frames that arrived."""
    out = {}
    for row in ("maps", "maps_reliable", "latent", "learned", "baseline"):
        ms = [(probe.got[row][s] - probe.sent[s]) / 1e6 for s in probe.sent if s in probe.got[row]]
        out[row] = {
            "received": len(ms),
            "p50_ms": _pct(ms, 50),
            "p99_ms": _pct(ms, 99),
            "max_ms": max(ms, default=float("nan")),
            "all_ms": sorted(ms),
        }
    return out


#: the view cases of ``--view``: no viz_node, viz_node without a client, viz_node + a client
VIEW_CASES = ("no view", "view, no client", "view + client")


def latency(
    bag: Path,
    enc: str,
    heads: str,
    model: str,
    frames: int,
    adc_qos: str = "reliable",
    view: str | None = None,
) -> dict:
    """Publish ``frames`` ADC frames of ``bag`` at 5 Hz to dsp/encoder/task/baseline processes;
    ``adc_qos``: the ADC link's QoS on both sides ("reliable", the default, or "sensor_data").
    ``view``: one of :data:`VIEW_CASES` (the DSP then computes its CFAR detections in every
    case, as under ``--view``), or None for the plain graph."""
    from radar_repr_ros import interfaces as itf
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.nodes import use_shm_profile
    from radar_repr_ros.nodes.bench_probe import start_probe
    from radar_repr_ros.nodes.graph import spawn_nodes, stop_processes

    with RadarBagReader(bag) as reader:
        cfg = reader.config
        raws = [raw for _t, _ty, _s, raw in reader.iter_raw([itf.TOPIC_ADC])]
    params: dict[str, dict] = {
        "dsp_node": {"adc_qos": adc_qos, "detections": view is not None},
        "encoder_node": {"model": model, "weights": enc},
        "task_node": {"model": model, "weights": heads},
        "baseline_node": {},
    }
    port = free_port()
    if view in VIEW_CASES[1:]:
        params["viz_node"] = {"port": port, "model": model}
    use_shm_profile()
    log_dir = Path(tempfile.mkdtemp(prefix="radar_bench_graph_"))
    procs = spawn_nodes(params, list(params), log_dir=log_dir)
    client = ViewClient(port) if view == VIEW_CASES[2] else None
    probe = start_probe(cfg, adc_qos)
    try:
        if client is not None:
            client.wait_subscribed()
        probe.warm_up(raws)
        if client is not None:
            client.mark()
        cpu = _timed_window(probe, procs, raws, frames)
    finally:
        probe.close()
        received = client.close() if client is not None else None
        if all(code == 0 for code in stop_processes(procs).values()):
            import shutil

            shutil.rmtree(log_dir, ignore_errors=True)  # kept for the post mortem otherwise
    out = {"frames_sent": frames, "cpu_percent_of_one_core": cpu, **_latency_rows(probe)}
    if received is not None:
        out["client_rd_images"] = received
    return out


def free_port() -> int:
    """A TCP port free on localhost now (for a viz_node in another process)."""
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


class ViewClient:
    """The Foxglove test client (:mod:`radar_repr_ros.viz.client`), subscribed to every
    channel of the view on ``port``; it retries until the server is up."""

    def __init__(self, port: int, seconds: float = 600.0) -> None:
        from radar_repr_ros.viz.client import client_missing, start_client

        missing = client_missing()
        if missing is not None:
            raise SystemExit(f"bench graph --view: {missing}")
        self.out = Path(tempfile.mkdtemp(prefix="radar_bench_view_")) / "events.jsonl"
        self.proc = start_client(port, self.out, seconds=seconds, retry_s=120.0)
        self._skip = 0

    def wait_subscribed(self, timeout_s: float = 120.0) -> None:
        from radar_repr_ros.viz.client import wait_subscribed

        try:
            wait_subscribed(self.proc, timeout_s)
        except RuntimeError as exc:
            raise SystemExit(f"bench graph --view: {exc}") from None

    def _rd_images(self) -> int:
        from radar_repr_ros.viz.client import read_events

        events = read_events(self.out)
        return sum(e["event"] == "message" and e["topic"] == "/viz/range_doppler" for e in events)

    def mark(self) -> None:
        """Count only what arrives from now on (the timed window)."""
        self._skip = self._rd_images()

    def close(self) -> int:
        """Stop the client; the RD images it received since :meth:`mark`."""
        self.proc.terminate()
        self.proc.wait(timeout=10)
        return self._rd_images() - self._skip


def throughput(bag: Path, enc: str, heads: str, model: str, view: str | None = None) -> dict:
    """The full graph in evaluation mode, one process per node, replay as fast as allowed;
    ``view`` as for :func:`latency` (the client connects while the nodes start)."""
    from radar_repr_ros.nodes.graph import GraphSpec, ProcessGraph

    port = free_port()
    spec = GraphSpec(
        bags=[str(bag)],
        model=model,
        encoder_weights=enc,
        heads_weights=heads,
        rate=0.0,
        evaluation=True,
        view=view in VIEW_CASES[1:],
        view_port=port,
        extra={"dsp_node": {"detections": True}} if view is not None else {},
    )
    client = ViewClient(port) if view == VIEW_CASES[2] else None
    graph = ProcessGraph(spec)
    times: list[float] = []
    started: list[float] = []
    live = graph.evaluator.live
    add, start = live.add_estimate, live.start_bag

    def timed(*a):
        status = add(*a)
        if status == "complete":
            times.append(time.monotonic())
        return status

    def bag_start(*a, **kw):  # the replay announces the bag as it starts playing it
        started.append(time.monotonic())
        return start(*a, **kw)

    live.add_estimate, live.start_bag = timed, bag_start
    try:
        ok = graph.run(600.0)
        stages = graph.evaluator.stage_counts()
    finally:
        graph.close()
        received = client.close() if client is not None else None
    n = len(times)
    # from the bag's start to the last evaluated frame (not first-to-last completion: the
    # transient-local history can hand a late-matched evaluator several frames at once)
    rate = (
        n / (times[-1] - started[0]) if n and started and times[-1] > started[0] else float("nan")
    )
    lost = {name: c.get("dropped", 0) for name, c in stages.items() if name != "replay_node"}
    published = sum(b.expected_frames or 0 for b in live.bags)  # the replay's bag_end counts
    out = {
        "finished": ok,
        "frames": n,
        "frames_per_s": rate,
        "lost_per_stage": lost,
        "published": published,
    }
    if received is not None:
        out["client_rd_images"] = received
    return out


def view_cost(bag: Path, enc: str, heads: str, model: str, frames: int, rounds: int) -> dict:
    """Latency at 5 Hz and lossless replay rate for each of :data:`VIEW_CASES`, the cases
    alternated over ``rounds`` rounds (like with like: the machine's drift hits every case)."""
    out: dict[str, dict[str, list]] = {c: {"latency": [], "throughput": []} for c in VIEW_CASES}
    for r in range(rounds):
        for case in VIEW_CASES if r % 2 == 0 else VIEW_CASES[::-1]:
            print(f"view cost, round {r + 1}/{rounds}: {case} ...", file=sys.stderr, flush=True)
            out[case]["latency"].append(latency(bag, enc, heads, model, frames, view=case))
            out[case]["throughput"].append(throughput(bag, enc, heads, model, view=case))
    return out


def message_bytes(bag: Path) -> dict:
    """Serialized CDR bytes per frame of every topic a frame produces."""
    import numpy as np

    from radar_repr_ros import codec
    from radar_repr_ros import interfaces as itf
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.dsp import RadarDSP
    from radar_repr_ros.nodes import EstimatePublishers
    from radar_repr_ros.nodes.bench_probe import image_type, serialized_size

    Image = image_type()

    with RadarBagReader(bag) as reader:
        cfg = reader.config
        adc_raw = next(reader.iter_raw([itf.TOPIC_ADC]))[3]
        pose_raw = next(reader.iter_raw([itf.TOPIC_POSE]))[3]
        stamp, cube = next(reader.iter_frames())
    rd, ra = RadarDSP(cfg).maps(cube)

    def image(fields):
        msg = codec.fill_image(Image(), fields)
        msg.header.frame_id = cfg.frame_id
        return serialized_size(msg)

    out = {
        itf.TOPIC_ADC: len(adc_raw),
        itf.TOPIC_RD: image(codec.map_image_fields(rd)),
        itf.TOPIC_RA: image(codec.map_image_fields(ra)),
        itf.TOPIC_LATENT: image(codec.latent_image_fields(np.zeros(32), np.ones(32))),
    }
    for task, cls in EstimatePublishers.message_types().items():
        msg = cls()
        msg.header.frame_id = cfg.frame_id
        out[itf.estimate_topic(task)] = serialized_size(codec.fill_estimate(task, msg, 1.0))
    out[itf.TOPIC_POSE + " (x20 per frame at 100 Hz)"] = len(pose_raw)
    return out


def codec_cost(bag: Path, repeats: int) -> dict:
    """ms per message: our codec vs the Python-list path, paired and interleaved."""
    import numpy as np

    from radar_repr_ros import codec
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.nodes.bench_probe import image_type

    Image = image_type()

    with RadarBagReader(bag) as reader:
        cfg = reader.config
        _stamp, iq = next(reader.iter_frames(complex_=False))
    rd = np.random.default_rng(0).random((cfg.num_samples, cfg.num_chirps), dtype=np.float32)
    msg_adc = codec.fill_image(Image(), codec.adc_image_fields(np.array(iq)))
    cases = {
        "ADC decode (1 MiB)": (
            lambda: codec.adc_from_msg(msg_adc, cfg),
            lambda: np.array(list(msg_adc.data), np.uint8).view("<i2").reshape(iq.shape),
        ),
        "RD map encode (128 KiB)": (
            lambda: codec.fill_image(Image(), codec.map_image_fields(rd)),
            lambda: setattr(Image(), "data", list(rd.tobytes())),
        ),
    }
    out = {}
    for name, (ours, lists) in cases.items():
        t_ours, t_list = [], []
        for i in range(max(3, repeats)):
            for fn, acc in ((ours, t_ours), (lists, t_list))[:: 1 if i % 2 == 0 else -1]:
                t0 = time.perf_counter()
                fn()
                acc.append(time.perf_counter() - t0)
        a, b = statistics.median(t_ours) * 1e3, statistics.median(t_list) * 1e3
        out[name] = {
            "ours_ms": a,
            "python_list_ms": b,
            "speedup": b / a if a > 0 else float("inf"),
        }
    return out


def run(args) -> int:
    model = "rd"
    frames = 10 * max(1, int(args.frames))
    # a DDS domain of our own unless one is set: other ROS 2 processes on this machine stay out of
    # the figures
    os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))
    tmp = Path(tempfile.mkdtemp(prefix="graph_bench_"))
    print(f"bench graph: simulating a {frames}-frame wall bag ...", file=sys.stderr, flush=True)
    bag = _bag(tmp, frames)
    enc, heads, which = _weights(tmp, model)
    print(f"weights: {which}", flush=True)
    res = {"weights": which, "model": model, "cpus": os.cpu_count()}
    if getattr(args, "view", False):
        res["view"] = view_cost(bag, enc, heads, model, frames, max(1, args.repeats or 2))
        _print_view(res)
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=2))
            png = plot_view(res, Path(args.json).with_suffix(".png"))
            print(f"figures: {args.json}, plot: {png}")
        return 0
    res["codec"] = codec_cost(bag, args.repeats or 20)
    res["bytes_per_frame"] = message_bytes(bag)
    print("latency at 5 Hz (one process per node, live QoS) ...", file=sys.stderr, flush=True)
    res["latency"] = latency(bag, enc, heads, model, frames)
    print("the same with a best-effort ADC link (adc_qos: sensor_data) ...", file=sys.stderr)
    res["latency_adc_best_effort"] = latency(bag, enc, heads, model, frames, "sensor_data")
    print("sustained replay rate (evaluation mode, rate 0) ...", file=sys.stderr, flush=True)
    res["throughput"] = throughput(bag, enc, heads, model)
    _print(res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
        print(f"figures: {args.json}, plot: {plot(res, Path(args.json).with_suffix('.png'))}")
    return 0


def plot(res: dict, path: Path) -> Path:
    """Latency distribution per stage (left) and bytes per frame per topic (right), PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for row, label in (
        ("maps", "RD map"),
        ("latent", "latent"),
        ("learned", "RDVAE estimate"),
        ("baseline", "classical estimate"),
    ):
        ms = res["latency"][row]["all_ms"]
        if ms:
            a.plot(
                ms,
                [(i + 1) / len(ms) for i in range(len(ms))],
                label=f"{label} (p50 {res['latency'][row]['p50_ms']:.0f} ms)",
            )
    a.axvline(30, ls="--", c="grey")
    a.axvline(60, ls=":", c="grey")
    a.set(
        xlabel="ADC publish -> arrival (ms)",
        ylabel="fraction of frames",
        title="latency at 5 Hz, one process per node",
    )
    a.legend(fontsize=8)
    topics = {t.split(" ")[0]: v for t, v in res["bytes_per_frame"].items()}
    b.barh(list(topics), list(topics.values()))
    b.set_xscale("log")
    b.set(xlabel="bytes per frame (CDR)", title="what each topic costs on the wire")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _print(res: dict) -> None:
    lat = res["latency"]
    print(
        f"\nADC publish -> arrival, {lat['frames_sent']} frames at 5 Hz, all nodes on "
        f"{res['cpus']} cores:"
    )
    print(f"  {'stage':<34} {'received':>8} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8}")
    for row, label in (
        ("maps", "/radar/range_doppler (dsp)"),
        ("maps_reliable", "  the same, default QoS subscriber"),
        ("latent", "/radar/latent (dsp+encoder)"),
        ("learned", "/radar/wall_distance (RDVAE)"),
        ("baseline", "/radar/baseline/wall_distance"),
    ):
        r = lat[row]
        print(
            f"  {label:<34} {r['received']:>8} {r['p50_ms']:>8.1f} {r['p99_ms']:>8.1f} "
            f"{r['max_ms']:>8.1f}"
        )
    print(
        "CPU per node at 5 Hz (% of one core): "
        + ", ".join(f"{n} {v:.0f}" for n, v in lat["cpu_percent_of_one_core"].items())
    )
    be = res["latency_adc_best_effort"]
    print(
        f"best-effort ADC link (adc_qos: sensor_data): {be['maps']['received']} of "
        f"{be['frames_sent']} frames reached the RD map (reliable: {lat['maps']['received']}), "
        f"p50 {be['maps']['p50_ms']:.1f} ms"
    )
    tp = res["throughput"]
    print(
        f"sustained replay, evaluation mode: {tp['frames_per_s']:.1f} frames/s over "
        f"{tp['frames']} frames ({tp['published']} published), lost per stage: "
        f"{tp['lost_per_stage']}"
    )
    print(
        "bytes per frame per topic: "
        + ", ".join(f"{t} {b}" for t, b in res["bytes_per_frame"].items())
    )
    for name, c in res["codec"].items():
        print(
            f"codec {name}: ours {c['ours_ms']:.3f} ms, Python list {c['python_list_ms']:.1f} ms "
            f"({c['speedup']:.0f}x)"
        )


def _view_rows(res: dict) -> list[tuple[str, list[float], list[float], list[float], list]]:
    """Per case: learned-row p50s, p99s, lossless rates and the client's RD images."""
    rows = []
    for case, runs in res["view"].items():
        lat = [r["learned"] for r in runs["latency"]]
        rates = [t["frames_per_s"] for t in runs["throughput"]]
        images = [r.get("client_rd_images") for r in runs["latency"]]
        rows.append((case, [x["p50_ms"] for x in lat], [x["p99_ms"] for x in lat], rates, images))
    return rows


def _print_view(res: dict) -> None:
    print(
        "\nthe cost of watching (learned row, ADC publish -> /radar/wall_distance at 5 Hz; "
        "lossless replay in evaluation mode); median [min-max] over rounds:"
    )
    print(f"  {'case':<18} {'p50 ms':>20} {'p99 ms':>20} {'replay frames/s':>22}  client")

    def spread(v):
        return f"{statistics.median(v):.1f} [{min(v):.1f}-{max(v):.1f}]"

    for case, p50, p99, rates, images in _view_rows(res):
        seen = "" if images[0] is None else f"{images} RD images"
        print(f"  {case:<18} {spread(p50):>20} {spread(p99):>20} {spread(rates):>22}  {seen}")
    for case, runs in res["view"].items():
        cpu = runs["latency"][-1]["cpu_percent_of_one_core"]
        print(f"  CPU at 5 Hz, {case}: " + ", ".join(f"{n} {v:.0f}%" for n, v in cpu.items()))
    print("goals (graph issue): p50 <= 30 ms, p99 <= 60 ms, replay >= 25 frames/s")


def plot_view(res: dict, path: Path) -> Path:
    """Latency p50 / p99 and replay rate per view case, every round a dot, PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _view_rows(res)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    for i, (_case, p50, p99, rates, _images) in enumerate(rows):
        a.scatter([i - 0.1] * len(p50), p50, c="C0", label="p50" if i == 0 else None)
        a.scatter([i + 0.1] * len(p99), p99, c="C3", label="p99" if i == 0 else None)
        b.scatter([i] * len(rates), rates, c="C2")
    for ax in (a, b):
        ax.set_xticks(range(len(rows)), [r[0] for r in rows])
    a.axhline(30, ls="--", c="C0", lw=0.8)
    a.axhline(60, ls="--", c="C3", lw=0.8)
    a.set(ylabel="ms", title="ADC -> learned estimate at 5 Hz")
    a.legend(fontsize=8)
    b.axhline(25, ls="--", c="grey", lw=0.8)
    b.set(ylabel="frames/s", title="lossless replay, evaluation mode", ylim=(0, None))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
