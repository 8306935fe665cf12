"""The live view checked with Foxglove's own client library (@foxglove/ws-protocol, under Node):
on a short bag through the whole graph, the client lists and decodes every channel, a map image's
pixels are the DSP's map of that frame, a plotted estimate is the task node's and the plotted
truth the evaluator's; and the server survives garbage, hang-ups and slow clients."""

import logging
import math
import threading
import time

import numpy as np
import pytest
from helpers.foxglove import (
    client_missing,
    image_pixels,
    messages,
    read_events,
    start_client,
    wait_subscribed,
)
from helpers.graph import domain_ids, isolate_ros_domain, rd_spec, simulate_bag, spin_until

from radar_repr_ros.tasks.evaluate import bag_tasks
from radar_repr_ros.tasks.ground_truth import TASKS, ground_truth
from radar_repr_ros.viz import render
from radar_repr_ros.viz.view import RadarView, served_topics

pytestmark = pytest.mark.skipif(client_missing() is not None, reason=str(client_missing()))

_DOMAINS = domain_ids(isolate_ros_domain() + 191)


@pytest.mark.ros
def test_a_foxglove_client_sees_the_graph_maps_estimates_and_truth_as_computed(tmp_path, weights):
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.dsp import RadarDSP
    from radar_repr_ros.nodes.graph import InProcessGraph

    bag = simulate_bag(tmp_path / "target", "target", 10, 5)
    spec = rd_spec(
        bag,
        weights,
        tmp_path / "report",
        rate=1.0,
        view=True,
        view_port=0,
        domain_id=next(_DOMAINS),
    )
    graph = InProcessGraph(spec)
    try:
        viz = graph.nodes["viz_node"]

        def spin():
            graph.executor.spin_once(timeout_sec=0.01)

        def streams():
            return {s.topic_name for s in viz.subscriptions} & {"/radar/range_doppler"}

        assert not streams() and viz.diag.extra["watching"] == "no"  # idle: takes nothing
        client = start_client(viz.view.port, tmp_path / "events.jsonl")
        n = wait_subscribed(client, spin=spin)
        spin_until(graph.executor, lambda: viz.diag.extra["watching"] == "yes", 10.0)
        assert streams()
        assert graph.run(120.0), "the graph did not finish"
        end = time.monotonic() + 2.0  # the last truth (next tick) and a metrics refresh
        while time.monotonic() < end:
            graph.executor.spin_once(timeout_sec=0.05)
        # what the task and baseline nodes sent
        live = graph.evaluator.live.estimates_of(graph.evaluator.live.bags[0])
        client.terminate()  # the last watcher leaves: the view lets go of the streams
        client.wait(timeout=20)
        spin_until(graph.executor, lambda: viz.diag.extra["watching"] == "no", 10.0)
        assert not streams()
    finally:
        graph.close()
    events = read_events(tmp_path / "events.jsonl")

    advertised = [e["topic"] for e in events if e["event"] == "advertise"]
    assert sorted(advertised) == sorted(served_topics()) and n == len(served_topics())
    server = next(e for e in events if e["event"] == "server")
    assert server["name"] == "radar_repr_ros/viz_node" and "time" in server["capabilities"]
    for topic in served_topics():  # every channel delivered and decoded
        assert messages(events, topic), f"nothing decoded on {topic}"

    with RadarBagReader(bag) as reader:
        cfg, scene = reader.config, reader.scene
        cubes = dict(reader.iter_frames())
        pose_ns, pos, quat = reader.read_poses()
    dsp = RadarDSP(cfg)
    images = {m["log_time_ns"]: image_pixels(m) for m in messages(events, "/viz/range_doppler")}
    raws = {m["log_time_ns"]: image_pixels(m) for m in messages(events, "/viz/range_doppler/raw")}
    assert len(images) >= 8 and set(images) <= set(cubes)  # stamps of the bag's own frames
    for stamp, rgb in images.items():
        rd = dsp.maps(cubes[stamp])[0]
        np.testing.assert_allclose(raws[stamp], rd, rtol=1e-4, atol=1e-4 * float(rd.max()))
        assert np.array_equal(rgb, render.map_image(raws[stamp], "rd")[0])
        peak = render.image_peak(rd, "rd")  # the brightest pixel is the DSP's largest cell
        assert rgb[peak].tolist() == render.colormap_lut()[255].tolist()
    ra = {m["log_time_ns"]: image_pixels(m) for m in messages(events, "/viz/range_azimuth")}
    stamp = sorted(ra)[len(ra) // 2]
    ra_map = dsp.maps(cubes[stamp])[1]
    assert tuple(np.argwhere(ra[stamp].sum(axis=2) >= 0)[0]) == (0, 0)  # decoded, full size
    assert ra[stamp].shape == (cfg.num_samples, cfg.num_angle_bins, 3)
    assert ra[stamp][render.image_peak(ra_map, "ra")].tolist() == (
        render.colormap_lut()[255].tolist()
    )

    compared = 0
    for method, row in (("learned", "RDVAE"), ("classical", "radar")):
        for task in TASKS:
            for m in messages(events, f"/viz/{method}/{task}"):
                want = live[m["log_time_ns"]][(row, task)]
                got = m["message"]["value"]
                assert (got is None) == math.isnan(want), (method, task)
                if got is not None:
                    assert got == want, (method, task)  # the task node's value, unchanged
                    compared += 1
    assert compared >= 40

    frames = np.array(sorted(cubes), np.int64)
    gt = ground_truth(pose_ns, pos, quat, frames, scene, cfg)
    seen_frames = set(images)
    truths = 0
    for task in TASKS:
        for m in messages(events, f"/viz/truth/{task}"):
            k = int(np.searchsorted(frames, m["log_time_ns"]))
            neighbours = {int(f) for f in frames[max(0, k - 1) : k + 2]}
            if task == "velocity" and not neighbours <= seen_frames:
                continue  # the view's central difference used other neighbours
            scored = task in bag_tasks(scene)  # the evaluator scores only the scene's tasks
            want = gt[task][k] if scored and gt[f"{task}_valid"][k] else None
            got = m["message"]["value"]
            assert (got is None) == (want is None), (task, k)
            if want is not None:
                assert got == pytest.approx(float(want), abs=1e-9), (task, k)
                truths += 1
    assert truths >= 12  # target distance and angle of most frames

    # the marks on the RD image sit where the learned estimate of that frame points: the last
    # marks of each frame, what the Image panel shows once that frame's estimates are in
    final_marks = {m["log_time_ns"]: m for m in messages(events, "/viz/range_doppler/annotations")}
    marked = 0
    for stamp, m in final_marks.items():
        points = {
            (round(c["position"]["x"], 4), round(c["position"]["y"], 4))
            for c in m["message"]["circles"]
        }
        d, v = live[stamp][("RDVAE", "distance")], live[stamp][("RDVAE", "velocity")]
        if math.isfinite(d) and math.isfinite(v):
            x, y = render.rd_pixel(d, v, cfg)
            assert (round(x, 4), round(y, 4)) in points, stamp
            marked += 1
    assert marked >= 8
    metrics = messages(events, "/viz/metrics")[-1]["message"]["table"]
    assert {r["row"] for r in metrics} == {"RDVAE", "radar"} and all("rmse" in r for r in metrics)


@pytest.mark.slow
def test_the_view_survives_garbage_hangups_and_slow_clients_and_keeps_serving(tmp_path):
    """A client that sends garbage and subscribes to a channel that does not exist, one that
    vanishes mid-stream and one too slow to keep up: the producer never blocks nor raises, and a
    well-behaved client connected afterwards still receives the maps."""
    from radar_repr_ros.config import RadarConfig

    cfg = RadarConfig()
    records: list[tuple[int, str]] = []
    view = RadarView(port=0, backlog=16, log=lambda level, text: records.append((level, text)))
    view.set_config(cfg)
    stop = threading.Event()
    produced, errors = [], []

    def produce():
        rng = np.random.default_rng(0)
        k = 0
        while not stop.is_set():
            try:
                m = rng.random((cfg.num_samples, cfg.num_chirps)).astype(np.float32)
                view.add_map("rd", 10**12 + k * 50_000_000, m)
                produced.append(k)
            except Exception as exc:  # noqa: BLE001 - the test reports whatever it was
                errors.append(repr(exc))
            k += 1
            time.sleep(0.05)

    thread = threading.Thread(target=produce, daemon=True)
    thread.start()
    try:
        abusive = start_client(view.port, tmp_path / "abuse.jsonl", "--abuse", seconds=3)
        hangup = start_client(view.port, tmp_path / "hangup.jsonl", "--hangup-after", "3")
        slow = start_client(view.port, tmp_path / "slow.jsonl", "--slow-ms", "400", seconds=4)
        for proc in (abusive, hangup, slow):
            wait_subscribed(proc)
        hangup.wait(timeout=20)
        abusive.wait(timeout=20)
        good = start_client(view.port, tmp_path / "good.jsonl", seconds=2)
        wait_subscribed(good)
        good.wait(timeout=20)
        slow.wait(timeout=20)
    finally:
        stop.set()
        thread.join(timeout=5)
        view.close()
    assert errors == []
    # the server logged each bad input (viz_node: a throttled warning and client_errors)
    logged = [text for level, text in records if level >= logging.ERROR]
    assert any("unknown channel" in t for t in logged), logged
    assert any("Invalid message" in t for t in logged), logged
    hung = read_events(tmp_path / "hangup.jsonl")
    assert hung[-1]["event"] == "hangup"
    got = messages(read_events(tmp_path / "good.jsonl"), "/viz/range_doppler")
    assert len(got) >= 10  # ~40 produced while it listened
    slow_got = messages(read_events(tmp_path / "slow.jsonl"), "/viz/range_doppler")
    assert len(slow_got) < len(produced) / 2  # it fell behind: its queue dropped the oldest
