"""A bounded, seeded fuzzer of the node graph: random well-formed and malformed messages on every
input topic of the graph during a short evaluation run.

Three properties hold for every seed:

* the run ends within a bound (it completes, or the stall watch stops it naming a stage);
* every injected message is counted, as a fault or a conflict, by some stage (the sum of the
  fault counters is at least the number of messages injected);
* with malformed messages only (nothing forged can reach the metrics), the live table equals
  offline ``radar-repr evaluate`` on the same bag within 1e-6, and the only integrity fault is
  the fuzzer's own publishers (``foreign_publishers``).

``RADAR_REPR_FUZZ_SCALE`` (default 1) multiplies the number of seeds and of messages per run;
CI runs the default in well under a minute.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest
from helpers.graph import (
    assert_tables_match,
    domain_ids,
    evaluate_offline,
    isolate_ros_domain,
    rd_spec,
    ros_context,
    simulate_bag,
)

_DOMAINS = domain_ids(isolate_ros_domain() * 11 + 157)
rclpy = pytest.importorskip("rclpy")

from radar_repr_ros import codec  # noqa: E402
from radar_repr_ros import interfaces as itf  # noqa: E402
from radar_repr_ros.nodes.core import FLOW_KEYS  # noqa: E402

pytestmark = pytest.mark.ros  # every test runs a fuzzed in-process graph

SCALE = max(1, int(os.environ.get("RADAR_REPR_FUZZ_SCALE", "1")))
FRAMES = 6
MESSAGES = 24 * SCALE  # per run
BOUND_S = 60.0  # a run ends within this (stall watch at 4 s)


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    return simulate_bag(tmp_path_factory.mktemp("fuzz") / "wall", "wall", FRAMES, seed=9)


@pytest.fixture(scope="module")
def offline(bag, weights, tmp_path_factory):
    return evaluate_offline(bag, weights, tmp_path_factory.mktemp("fuzz_offline"))["results"]


DEEP = 100_000  # levels: json.loads recursed into a RecursionError (issue 34 row 1)
JSON_FORGERIES = ("deep", "deep_field", "unclosed", "escapes", "cut", "top", "field", "huge")
#: per JSON topic, a field and the values that break its schema (the consumer must refuse each)
POISONS = {
    itf.TOPIC_CONFIG: [
        (("num_chirps",), ["x", None, [8], float("inf"), 0.5, -3, True]),
        (("num_angle_bins",), [float("nan"), "64", {}]),
    ],
    itf.TOPIC_SCENE: [
        (("radar_mount", "translation"), [[0.1, 0.0], [0.1, 0.0, float("nan")], "x", None]),
        (("radar_mount", "rotation_xyzw"), [[0, 0, 1], [0, 0, 0, 0], {}]),
        (("radar_mount",), [[], "x", 3]),
    ],
    itf.TOPIC_REPLAY_EVENTS: [
        (("index",), [float("inf"), "0", 1.5, None, [0]]),
        (("frames",), [float("-inf"), "3"]),
        (("stamps",), [[1.5], "x", [float("nan")]]),
        (("event",), [3, "bogus", None]),
    ],
    itf.TOPIC_EVAL_PROGRESS: [
        (("complete",), [float("inf"), "x", [1]]),
        (("bag",), [1e300, "0", {}]),
    ],
}


def json_forgery(rng: np.random.Generator, topic: str, base: dict, kind: str) -> str:
    """A text on JSON ``topic`` that its consumers must refuse, made from ``base`` (a valid
    document of the topic): nested :data:`DEEP` levels (whole, in a field, unclosed), an
    unterminated string of escaped quotes (quadratic for a backtracking string regex), a proper
    prefix (never valid JSON), a top level that is not an object, a field of the wrong type or
    shape (:data:`POISONS`), a scene mount translation of 2 elements (``mount_2``), or over the
    reader's size limit."""
    from radar_repr_ros.jsonio import MAX_JSON_BYTES

    n = DEEP + int(rng.integers(0, 1000))
    if kind == "deep":
        return str(rng.choice(["[" * n + "]" * n, '{"a": ' * n + "1" + "}" * n]))
    if kind == "deep_field":
        key = str(rng.choice(list(base)))
        return json.dumps(dict(base, **{key: "DEEP"})).replace('"DEEP"', "[" * n + "]" * n)
    if kind == "mount_2":  # issue 34 row 6: the scene's mount translation of 2 elements
        mount = dict(base.get("radar_mount") or {}, translation=[0.12, 0.0])
        return json.dumps(dict(base, radar_mount=mount))
    if kind == "unclosed":
        return "{" + '"a": [' * n
    if kind == "escapes":
        return '{"a": "' + '\\"' * int(rng.integers(40_000, 60_000))
    text = json.dumps(base)
    if kind == "cut":
        return text[: int(rng.integers(1, len(text)))]
    if kind == "top":
        return str(rng.choice(["[]", "[" + text + "]", "1", '"x"', "null", "true"]))
    if kind == "huge":
        return json.dumps(dict(base, pad="x" * MAX_JSON_BYTES))
    path, values = POISONS[topic][int(rng.integers(len(POISONS[topic])))]
    doc = json.loads(text)
    inner = doc
    for key in path[:-1]:
        inner = inner[key]
    inner[path[-1]] = values[int(rng.integers(len(values)))]
    return json.dumps(doc)


def _stamp(msg, ns: int):
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(ns), 10**9)
    return msg


class Fuzzer:
    """Message makers per input topic; ``malformed`` ones must be rejected by their consumers,
    the others are well-formed forgeries (random stamps around the bag's, other configs...)."""

    def __init__(
        self, rng: np.random.Generator, cfg, stamps: list[int], scene: dict | None = None
    ) -> None:
        self.rng, self.cfg, self.stamps = rng, cfg, stamps
        self.bases = {  # a valid document of each JSON topic, for json_forgery
            itf.TOPIC_CONFIG: cfg.to_dict(),
            itf.TOPIC_SCENE: scene or {"name": "x", "radar_mount": {}},
            itf.TOPIC_REPLAY_EVENTS: {"event": "bag_end", "index": 0, "frames": 3, "stamps": []},
            itf.TOPIC_EVAL_PROGRESS: {"bag": 0, "complete": 0, "poses": 0},
        }

    def stamp(self) -> int:
        """A real frame's stamp, one near it, or one far away."""
        s = int(self.rng.choice(self.stamps))
        return int(
            self.rng.choice(
                [
                    s,
                    s + int(self.rng.integers(1, 10**8)),
                    s - int(self.rng.integers(1, 10**8)),
                    2**31 * 10**9,
                ]
            )
        )

    def image(self, fields, ns):
        from sensor_msgs.msg import Image

        msg = codec.fill_image(Image(), fields)
        msg.header.frame_id = itf.RADAR_FRAME_ID
        return _stamp(msg, ns)

    def adc(self, malformed):
        iq = self.rng.integers(-300, 300, self.cfg.cube_shape + (2,), dtype=np.int16)
        msg = self.image(codec.adc_image_fields(iq), self.stamp())
        if malformed:
            field = self.rng.choice(["encoding", "height", "data"])
            if field == "encoding":
                msg.encoding = "mono8"
            elif field == "height":
                msg.height = msg.height + 1
            else:
                msg.data = msg.data[:100]
        return [(itf.TOPIC_ADC, msg)]

    def maps(self, malformed):
        rows, ns = self.cfg.num_samples, self.stamp()
        rd = self.rng.random((rows, self.cfg.num_chirps), dtype=np.float32)
        ra = self.rng.random((rows, self.cfg.num_angle_bins), dtype=np.float32)
        if malformed:  # one map, NaN-filled or the wrong shape
            topic = str(self.rng.choice([itf.TOPIC_RD, itf.TOPIC_RA]))
            arr = rd if topic == itf.TOPIC_RD else ra
            bad = arr[:, :-1].copy() if self.rng.random() < 0.5 else np.full_like(arr, np.nan)
            return [(topic, self.image(codec.map_image_fields(bad), ns))]
        return [
            (itf.TOPIC_RD, self.image(codec.map_image_fields(rd), ns)),  # a pair, as the DSP sends
            (itf.TOPIC_RA, self.image(codec.map_image_fields(ra), ns)),
        ]

    def latent(self, malformed):
        mean = self.rng.normal(size=32).astype(np.float32)
        if malformed:
            mean[int(self.rng.integers(32))] = np.nan
        return [
            (
                itf.TOPIC_LATENT,
                self.image(codec.latent_image_fields(mean, np.ones(32, np.float32)), self.stamp()),
            )
        ]

    def pose(self, malformed):
        from geometry_msgs.msg import PoseStamped

        msg = _stamp(PoseStamped(), self.stamp())
        msg.header.frame_id = itf.MOCAP_FRAME_ID
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = self.rng.normal(
            size=3
        ).tolist()
        msg.pose.orientation.w = 1.0
        if malformed:
            if self.rng.random() < 0.5:
                msg.pose.position.x = float("nan")
            else:
                msg.pose.orientation.w = 3.0
        return [(itf.TOPIC_POSE, msg)]

    def text(self, malformed, topic):
        from std_msgs.msg import String

        if malformed and self.rng.random() < 0.5:
            kind = str(self.rng.choice(JSON_FORGERIES))
            return [(topic, String(data=json_forgery(self.rng, topic, self.bases[topic], kind)))]
        if malformed or topic == itf.TOPIC_EVAL_PROGRESS:
            choices = {
                itf.TOPIC_CONFIG: ["{", "[]", '{"num_chirps": "x"}'],
                itf.TOPIC_SCENE: ["{", "[1, 2]", "null"],
                itf.TOPIC_REPLAY_EVENTS: [
                    "{",
                    '{"event": "bag_end", "index": 99, "frames": 1}',
                    '{"event": "bag_start", "index": 7, "path": "x", "frames": 1}',
                ],
                itf.TOPIC_EVAL_PROGRESS: ["{", '{"bag": 0, "complete": 100000, "poses": 0}'],
            }[topic]
            return [(topic, String(data=str(self.rng.choice(choices))))]
        if topic == itf.TOPIC_CONFIG:  # another valid config
            return [
                (
                    topic,
                    String(
                        data=self.cfg.replace(
                            slope_hz_per_s=self.cfg.slope_hz_per_s * 0.5
                        ).to_json()
                    ),
                )
            ]
        if topic == itf.TOPIC_SCENE:
            return [(topic, String(data=json.dumps({"name": "forged", "walls": []})))]
        return [(topic, String(data='{"event": "bag_end", "index": 42, "frames": 3}'))]

    def estimate(self, malformed, topic, task):
        from radar_repr_ros.nodes._ros import EstimatePublishers

        msg_type = EstimatePublishers.message_types()[task]
        msg = codec.fill_estimate(task, _stamp(msg_type(), self.stamp()), float(self.rng.normal()))
        msg.header.frame_id = itf.RADAR_FRAME_ID
        return [(topic, msg)]

    def makers(self, streams, malformed_only: bool):
        out = {
            itf.TOPIC_ADC: self.adc,
            "maps": self.maps,
            itf.TOPIC_LATENT: self.latent,
            itf.TOPIC_POSE: self.pose,
        }
        for t in (
            itf.TOPIC_CONFIG,
            itf.TOPIC_SCENE,
            itf.TOPIC_REPLAY_EVENTS,
            itf.TOPIC_EVAL_PROGRESS,
        ):
            out[t] = lambda m, t=t: self.text(m, t)
        if malformed_only:  # an estimate has no malformed form (NaN means "no estimate")
            return out
        for prefix in streams:
            for task in itf.ESTIMATE_TOPICS:
                topic = itf.estimate_topic(task, prefix)
                out[topic] = lambda m, topic=topic, task=task: self.estimate(m, topic, task)
        return out


def _types():
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import Image
    from std_msgs.msg import String

    from radar_repr_ros.nodes._ros import EstimatePublishers

    types = {t: Image for t in (itf.TOPIC_ADC, itf.TOPIC_RD, itf.TOPIC_RA, itf.TOPIC_LATENT)}
    types.update(
        {
            t: String
            for t in (
                itf.TOPIC_CONFIG,
                itf.TOPIC_SCENE,
                itf.TOPIC_REPLAY_EVENTS,
                itf.TOPIC_EVAL_PROGRESS,
            )
        }
    )
    types[itf.TOPIC_POSE] = PoseStamped
    msg_types = EstimatePublishers.message_types()
    for prefix in (itf.LEARNED_PREFIX, itf.BASELINE_PREFIX):
        for task in itf.ESTIMATE_TOPICS:
            types[itf.estimate_topic(task, prefix)] = msg_types[task]
    return types


def _faults(graph) -> int:
    """Every fault counted by every node of the graph, plus the evaluator's strays."""
    total = sum(
        v
        for node in graph.nodes.values()
        for k, v in node.diag.counters.items()
        if k not in FLOW_KEYS and k not in ("foreign_publishers", "pose_gap_frames")
    )
    return total + sum(graph.evaluator.live.strays())


def _run(bag, weights, report, seed, malformed_only, json_only=False):
    """A fuzzed evaluation run in a Context of its own: (outcome, seconds, messages sent,
    faults counted, integrity faults).  ``json_only``: one :func:`json_forgery` of each kind on
    each JSON topic, in a seeded order, instead of random messages on every topic."""
    with ros_context(next(_DOMAINS)) as ctx:
        return _run_in(ctx, bag, weights, report, seed, malformed_only, json_only)


def _json_plan(rng, fuzz):
    """Makers and plan of a ``json_only`` run: every (topic, forgery kind) pair once."""
    from std_msgs.msg import String

    pairs = [(t, k) for t in fuzz.bases for k in JSON_FORGERIES] + [(itf.TOPIC_SCENE, "mount_2")]
    makers = {
        f"{t} {k}": (
            lambda _bad, t=t, k=k: [(t, String(data=json_forgery(rng, t, fuzz.bases[t], k)))]
        )
        for t, k in pairs
    }
    plan = [(f"{t} {k}", True) for t, k in (pairs[i] for i in rng.permutation(len(pairs)))]
    return makers, plan


def _run_in(ctx, bag, weights, report, seed, malformed_only, json_only):
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.nodes._ros import qos, topic_qos
    from radar_repr_ros.nodes.graph import GraphError, InProcessGraph

    with RadarBagReader(bag) as r:
        cfg, scene = r.config, r.scene
        stamps = [int(s) for s, _iq in r.iter_frames(complex_=False)]
    spec = rd_spec(bag, weights, report, rate=2.0)
    rng = np.random.default_rng(seed)
    fuzz = Fuzzer(rng, cfg, stamps, scene)
    makers = fuzz.makers((itf.LEARNED_PREFIX, itf.BASELINE_PREFIX), malformed_only)
    if json_only:
        makers, plan = _json_plan(rng, fuzz)
    graph = InProcessGraph(spec, context=ctx)
    node = rclpy.create_node("fuzzer", context=ctx)
    graph.executor.add_node(node)
    types = _types()
    latched = (itf.TOPIC_CONFIG, itf.TOPIC_SCENE)
    pubs = {
        t: node.create_publisher(
            types[t], t, qos(itf.LATCHED) if t in latched else topic_qos(t, True, role="publisher")
        )
        for t in types
    }
    if not json_only:
        plan = [
            (str(rng.choice(list(makers))), malformed_only or bool(rng.random() < 0.5))
            for _ in range(MESSAGES)
        ]
    sent = []

    def inject():  # once the bag plays, a few messages per tick, spread over the run
        live = graph.evaluator.live
        if len(sent) >= len(plan) or not (live.bags and live.bags[-1].expected_frames):
            return
        for _ in range(max(3, MESSAGES // 8)):  # all sent within about 0.8 s, while the bag plays
            if len(sent) < len(plan):
                key, bad = plan[len(sent)]
                msgs = makers[key](bad)
                for topic, msg in msgs:
                    pubs[topic].publish(msg)
                sent.append((key, bad, len(msgs)))

    node.create_timer(0.1, inject)
    started = time.monotonic()
    outcome = "complete"
    try:
        try:
            if not graph.run(BOUND_S, stall_s=4.0):
                outcome = "timeout"
        except GraphError as exc:
            outcome = f"stalled: {exc}"
        if outcome != "complete":  # what the evaluator still waited for
            ev = graph.evaluator
            b = ev.live.bags[-1] if ev.live.bags else None
            outcome += f"; replay done {ev.replay_done}, {len(ev.live.bags)} bag(s)" + (
                f", last ended {b.ended}, {b.complete}/{b.expected_frames} frames,"
                f" {len(b.poses)}/{b.expected_poses} poses; stages {ev.stage_counts()}"
                if b
                else ""
            )
        elapsed = time.monotonic() - started
        graph.evaluator.finish(partial=outcome != "complete")
        faults, integrity = _faults(graph), graph.evaluator.integrity_faults()
    finally:
        graph.close()
    return outcome, elapsed, sent, faults, integrity


SEEDS = list(range(2 * SCALE))


@pytest.mark.parametrize("seed", SEEDS)
def test_fuzzed_graph_ends_and_counts_every_injected_message(bag, weights, tmp_path, seed):
    outcome, elapsed, sent, faults, integrity = _run(
        bag, weights, tmp_path / "r", seed, malformed_only=False
    )
    assert elapsed < BOUND_S and outcome != "timeout", outcome
    injected = sum(n for _k, _bad, n in sent)
    assert len(sent) == MESSAGES
    assert faults >= injected, (faults, injected, sent)
    assert integrity.get("evaluator_node/foreign_publishers", 0) >= 1
    payload = json.loads((tmp_path / "r" / "results.json").read_text())
    assert payload["partial"] is True  # foreign publishers: never "complete"


@pytest.mark.parametrize("seed", SEEDS)
def test_malformed_messages_leave_the_table_equal_to_evaluate(
    bag, weights, offline, tmp_path, seed
):
    outcome, elapsed, sent, faults, integrity = _run(
        bag, weights, tmp_path / "r", 100 + seed, malformed_only=True
    )
    assert outcome == "complete", outcome
    injected = sum(n for _k, _bad, n in sent)
    assert faults >= injected, (faults, injected, sent)
    assert set(integrity) == {"evaluator_node/foreign_publishers"}, integrity
    live = json.loads((tmp_path / "r" / "results.json").read_text())["results"]
    assert_tables_match(live, offline)


@pytest.mark.parametrize("seed", SEEDS)
def test_forged_json_on_every_json_topic_is_counted_and_changes_nothing(
    bag, weights, offline, tmp_path, seed
):
    """Issue 34 row 1 (and row 6 without the view): 100k-deep, unclosed, huge, cut, mistyped
    and misshapen (a 2-element mount translation) JSON on /radar/config, /scene,
    /replay/events and /evaluator/progress during a run: each is counted by its consumers with
    a reason, none ends a node, and the table equals offline ``evaluate``.  Before: the
    RecursionError of the first deep message ended the graph's executor."""
    outcome, elapsed, sent, faults, integrity = _run(
        bag, weights, tmp_path / "r", 200 + seed, malformed_only=True, json_only=True
    )
    assert outcome == "complete", outcome
    assert len(sent) == 4 * len(JSON_FORGERIES) + 1
    assert faults >= len(sent), (faults, sent)
    assert set(integrity) == {"evaluator_node/foreign_publishers"}, integrity
    live = json.loads((tmp_path / "r" / "results.json").read_text())["results"]
    assert_tables_match(live, offline)
