"""Pure helpers of the nodes (no rclpy): counters, frame-order gate, stamp joiner.

They hold the decisions a node makes about a message before the core call, so they are tested
with plain pytest and the nodes stay thin.
"""

from __future__ import annotations

import math
from collections import OrderedDict, deque
from collections.abc import Hashable, Iterable
from typing import Any

from ..interfaces import TOPIC_EVAL_PROGRESS
from ..jsonio import load_json

#: counters that describe the flow, not a fault (``dropped`` = seen - processed is derived);
#: a node declares its own further flow counters (:class:`Counters` ``flow``), e.g. the
#: evaluator's per-row ``RDVAE/range``
FLOW_KEYS = frozenset({"seen", "processed", "published", "time_resets", "held_for_config"})

#: faults that mean foreign or forged input may have reached a stage or the metrics: a run that
#: counts any of them is not complete (the other faults are rejected messages, which cannot)
INTEGRITY_KEYS = frozenset(
    {
        "conflict",  # a second message for a frame's stamp with different content
        "config_changed",  # a second, different /radar/config (refused: never mixed)
        "scene_changed",  # a second, different /scene
        "unexpected_stamp",  # an estimate for a stamp the replay never published
        "extra_poses",  # more /mocap/pose messages than the bag announced
        "pose_order",  # a pose stamp that repeats or goes backwards
        "foreign_publishers",  # a publisher on the run's topics that is not the run's own node
        "row_mismatch",  # the evaluator's learned row is not the row of task_node's model
    }
)


def integrity_faults(counters: dict) -> dict[str, int]:
    """The :data:`INTEGRITY_KEYS` entries of ``counters`` that are non-zero."""
    return {k: int(v) for k, v in sorted(counters.items()) if k in INTEGRITY_KEYS and int(v)}


def describe_faults(faults: dict[str, int]) -> str:
    """``{"key": n, ...}`` as ``"key n, key n"`` (for one-line messages)."""
    return ", ".join(f"{k} {v}" for k, v in faults.items())


class Counters(dict):
    """``{key: int}`` with :meth:`add`; keys outside :attr:`flow` (:data:`FLOW_KEYS` plus the
    node's own ``flow`` keys) are faults."""

    def __init__(self, *args, flow: Iterable[str] = (), **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.flow = FLOW_KEYS | frozenset(flow)

    def add(self, key: str, n: int = 1) -> None:
        self[key] = self.get(key, 0) + int(n)

    def __missing__(self, key: str) -> int:
        return 0

    def faults(self) -> int:
        return sum(v for k, v in self.items() if k not in self.flow)

    def dropped(self) -> int:
        return self.get("seen", 0) - self.get("processed", 0)

    def summary(self) -> dict[str, int]:
        """seen / processed / dropped plus every fault counter (for the evaluator's report)."""
        out = {
            "seen": self.get("seen", 0),
            "processed": self.get("processed", 0),
            "dropped": self.dropped(),
        }
        out.update({k: v for k, v in sorted(self.items()) if k not in out and k != "published"})
        return out


#: diagnostic_msgs/DiagnosticStatus levels (plain ints: this module imports no ROS)
LEVEL_OK, LEVEL_WARN, LEVEL_ERROR = 0, 1, 2


class Health:
    """The ``/diagnostics`` level of a node from its counters over time.

    * ERROR: a node that reads an input got frames and then none for ``stale_after_s``;
    * WARN: it waits for its first input (the message names the topics), or faults were
      counted within the last ``fault_window_s`` (a fault does not keep WARN on forever);
    * OK otherwise.

    :meth:`update` also gives the input rate (frames seen per second over the last
    ``fault_window_s``).  Times are monotonic seconds supplied by the caller.
    """

    def __init__(
        self,
        start_s: float,
        inputs: tuple[str, ...] = (),
        stale_after_s: float = 5.0,
        window_s: float = 10.0,
    ) -> None:
        self.inputs = tuple(inputs)
        self.stale_after_s = float(stale_after_s)
        self.window_s = float(window_s)
        # (t, seen, faults): the oldest kept sample is the newest one at least a window old
        self._samples: deque[tuple[float, int, int]] = deque([(float(start_s), 0, 0)])
        self._last_input_t: float | None = None
        self._last_seen = 0

    def update(
        self, now_s: float, counters: Counters, blocked: str = ""
    ) -> tuple[int, str, float]:
        """``(level, message, input rate in Hz)`` at ``now_s``.  ``blocked``: what the node
        waits for besides its inputs (``"waiting for /radar/config (48 frames held)"``); it
        is the message, at WARN, while it is set."""
        seen, faults = counters.get("seen", 0), counters.faults()
        if seen != self._last_seen:
            self._last_seen, self._last_input_t = seen, now_s
        self._samples.append((now_s, seen, faults))
        while len(self._samples) > 1 and self._samples[1][0] <= now_s - self.window_s:
            self._samples.popleft()
        t0, seen0, faults0 = self._samples[0]
        rate = (seen - seen0) / (now_s - t0) if now_s > t0 else 0.0
        if blocked:
            return LEVEL_WARN, blocked, rate
        if self.inputs and self._last_input_t is None:
            return LEVEL_WARN, f"waiting for input on {', '.join(self.inputs)}", rate
        if self.inputs and self._last_input_t is not None:
            quiet = now_s - self._last_input_t
            if quiet >= self.stale_after_s:
                return LEVEL_ERROR, f"no input for {quiet:.0f} s", rate
        recent = faults - faults0
        if recent > 0:
            return LEVEL_WARN, f"{recent} fault(s) in the last {self.window_s:.0f} s", rate
        return LEVEL_OK, "ok", rate


class Backlog:
    """Messages that came before what they need (the radar config): kept in arrival order, at
    most ``maxlen`` (a longer wait drops the oldest, counted in :attr:`dropped`), and handed back
    by :meth:`release`.  Latched and transient-local history arrive in no set order: under an
    event-driven executor an ADC frame from the history can beat the latched config."""

    def __init__(self, maxlen: int) -> None:
        self.maxlen = int(maxlen)
        self.items: deque = deque()
        self.dropped = 0

    def hold(self, item) -> int:
        """Keep ``item``; returns how many old items were dropped to make room (0 or 1)."""
        self.items.append(item)
        if len(self.items) > self.maxlen:
            self.items.popleft()
            self.dropped += 1
            return 1
        return 0

    def release(self) -> list:
        """Everything held, oldest first; the backlog is empty afterwards."""
        items, self.items = list(self.items), deque()
        return items


class StampGate:
    """Admit frames in strictly increasing stamp order.

    :meth:`check` returns ``"ok"``, ``"duplicate"`` (same stamp and the same ``payload`` as the
    last admitted frame), ``"conflict"`` (same stamp, different payload: one of the two is
    forged, and neither first nor last may silently win), ``"out_of_order"`` (older, by less
    than ``reset_jump_ns``) or ``"reset"`` (older by at least ``reset_jump_ns``: a new bag or a
    loop of the replay; admitted, the order starts again).  Only the last admitted payload is
    kept (a reference, compared only when a stamp repeats).

    With a ``frame_period_ns`` (the radar's frame period), an admitted frame that follows the
    last one after ``k`` periods (1.5 < k, up to ``max_gap_frames`` + 1) adds ``round(k) - 1``
    to :attr:`missed`: frames that never arrived (a keep-last queue overrun while the node was
    busy, best-effort loss).  A longer gap is a pause or a new recording, not a loss.
    """

    def __init__(
        self,
        reset_jump_ns: int = 1_000_000_000,
        *,
        frame_period_ns: int | None = None,
        max_gap_frames: int = 50,
    ) -> None:
        self.reset_jump_ns = int(reset_jump_ns)
        self.frame_period_ns = int(frame_period_ns) if frame_period_ns else None
        self.max_gap_frames = int(max_gap_frames)
        self.last: int | None = None
        self._payload = None
        self.missed = 0  #: frames missing between admitted ones (needs ``frame_period_ns``)

    def check(self, stamp_ns: int, payload=None) -> str:
        stamp_ns = int(stamp_ns)
        if self.last is None or stamp_ns > self.last:
            if self.last is not None and self.frame_period_ns:
                periods = (stamp_ns - self.last) / self.frame_period_ns
                if 1.5 < periods <= self.max_gap_frames + 1.5:
                    self.missed += round(periods) - 1
            self.last, self._payload = stamp_ns, payload
            return "ok"
        if stamp_ns == self.last:
            same = (
                payload is None or self._payload is None or bytes(payload) == bytes(self._payload)
            )
            return "duplicate" if same else "conflict"
        if self.last - stamp_ns >= self.reset_jump_ns:
            self.last, self._payload = stamp_ns, payload
            return "reset"
        return "out_of_order"


class StampJoiner:
    """Join one message per stream for the same stamp (what message_filters' ExactTime does).

    :meth:`add` returns ``{stream: value}`` once every stream has a value for ``stamp``, else
    None.  At most ``max_pending`` incomplete stamps are kept; older ones are evicted and
    counted in :attr:`evicted`.
    """

    def __init__(self, streams: Iterable[Hashable], max_pending: int = 32) -> None:
        self.streams = frozenset(streams)
        self.max_pending = int(max_pending)
        self._pending: OrderedDict[int, dict] = OrderedDict()
        self.evicted = 0

    def add(self, stream: Hashable, stamp_ns: int, value: Any) -> dict | None:
        if stream not in self.streams:
            raise ValueError(f"unknown stream {stream!r}")
        slot = self._pending.setdefault(int(stamp_ns), {})
        slot[stream] = value
        if slot.keys() == self.streams:
            del self._pending[int(stamp_ns)]
            return slot
        while len(self._pending) > self.max_pending:
            self._pending.popitem(last=False)
            self.evicted += 1
        return None

    @property
    def pending(self) -> int:
        return len(self._pending)

    def missing(self) -> frozenset:
        """The streams that no pending stamp has yet (empty when nothing is pending)."""
        have = frozenset().union(*self._pending.values()) if self._pending else self.streams
        return self.streams - have


def joiner_blocker(joiner: StampJoiner, topics: dict, processed: int) -> str:
    """What a node that joins streams (``topics``: stream -> topic) waits for: one stream came
    and another never did (``"waiting for /radar/range_azimuth (3 frames with only
    /radar/range_doppler)"``), before the first frame was processed; "" otherwise."""
    missing = joiner.missing()
    if processed or not joiner.pending or not missing:
        return ""
    have = ", ".join(topics[s] for s in sorted(joiner.streams - missing))
    return (
        f"waiting for {', '.join(topics[s] for s in sorted(missing))} "
        f"({joiner.pending} frame(s) with only {have})"
    )


class Pacer:
    """When a recorded message is due: bag time runs ``rate`` times faster than wall time from
    :meth:`start`; ``rate <= 0`` means every message is due at once (as fast as allowed)."""

    def __init__(self, rate: float) -> None:
        self.rate = float(rate)
        self._bag0 = self._wall0 = 0

    def start(self, bag_ns: int, wall_ns: int) -> None:
        self._bag0, self._wall0 = int(bag_ns), int(wall_ns)

    def due(self, bag_ns: int, wall_ns: int) -> bool:
        return self.wait_ns(bag_ns, wall_ns) == 0

    def set_rate(self, rate: float, next_bag_ns: int, wall_ns: int) -> None:
        """Play at ``rate`` from ``wall_ns`` on: the bag time reached by then stays where it is
        (at rate 0, where bag time runs as fast as allowed, it is ``next_bag_ns``, the next
        message's), and from there bag time runs at the new rate."""
        if self.rate > 0:
            bag_now = self._bag0 + (int(wall_ns) - self._wall0) * self.rate
            bag_now = min(bag_now, float(next_bag_ns))  # no message becomes overdue by it
        else:
            bag_now = float(next_bag_ns)
        self.rate = float(rate)
        self._bag0, self._wall0 = round(bag_now), int(wall_ns)

    def wait_ns(self, bag_ns: int, wall_ns: int) -> int:
        """Wall nanoseconds until the message recorded at ``bag_ns`` is due (0: due now)."""
        if self.rate <= 0:
            return 0
        due_wall = self._wall0 + (int(bag_ns) - self._bag0) / self.rate
        return max(0, int(math.ceil(due_wall - wall_ns)))


def _integer(value: Any, what: str) -> int:
    """``value`` as an int64-sized integer (an integral float is one); ValueError otherwise."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**63:
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int) or abs(value) >= 2**63:
        raise ValueError(f"{what} must be an integer, got {str(value)[:40]!r}")
    return value


def _count_field(p: dict, key: str, default: int) -> int:
    return _integer(p.get(key, default), key)


def _progress_fields(p: dict) -> tuple[int, int, int, bool, bool]:
    """``(bag, complete, poses, done, ready)`` of an ``/evaluator/progress`` object."""
    return (
        _count_field(p, "bag", -1),
        _count_field(p, "complete", 0),
        _count_field(p, "poses", 0),
        bool(p.get("done", False)),
        bool(p.get("ready", False)),
    )


def _optional_count(p: dict, key: str) -> int | None:
    return None if p.get(key) is None else _count_field(p, key, 0)


#: the events the replay node sends on ``/replay/events``
REPLAY_EVENTS = ("bag_start", "bag_end", "done")


def check_replay_event(ev: dict) -> dict:
    """A ``/replay/events`` object with the fields the evaluator reads checked (ValueError,
    one sentence): ``event`` one of :data:`REPLAY_EVENTS`; for ``bag_start`` an integer
    ``index`` and ``frames``, a string ``path``, ``poses`` an integer or null, ``scene`` a scene
    (:func:`~radar_repr_ros.sim.scene.check_scene_dict`) or null, ``config`` a JSON string or
    null; for ``bag_end`` an integer ``index`` and ``frames``, ``poses`` an integer or null and
    ``stamps`` a list of integer ns or null.  Returns ``ev``."""
    from ..sim.scene import check_scene_dict

    event = ev.get("event")
    if not isinstance(event, str):
        raise ValueError(f"event must be a string, got {str(event)[:40]!r}")
    if event not in REPLAY_EVENTS:
        raise ValueError(f"unknown event {event[:40]!r}")
    if event == "done":
        return ev
    for key in ("index", "frames"):
        if key not in ev:
            raise ValueError(f"a {event} event needs {key}")
        _count_field(ev, key, 0)
    _optional_count(ev, "poses")
    if event == "bag_start":
        if not isinstance(ev.get("path"), str):
            raise ValueError("a bag_start event needs a string path")
        if ev.get("scene") is not None:
            check_scene_dict(ev["scene"])
        if ev.get("config") is not None and not isinstance(ev["config"], str):
            raise ValueError("a bag_start event's config must be a JSON string")
    elif ev.get("stamps") is not None:
        stamps = ev["stamps"]
        if not isinstance(stamps, list):
            raise ValueError("a bag_end event's stamps must be a list")
        for stamp in stamps:
            _integer(stamp, "a bag_end stamp")
    return ev


class FlowControl:
    """Evaluation-mode back-pressure: hold the next frame while the evaluator has completed fewer
    than ``published - max_lag`` frames of the current bag (no evaluator: never hold)."""

    def __init__(self, max_lag: int, max_pose_lag: int = 200) -> None:
        self.max_lag = int(max_lag)
        self.max_pose_lag = int(max_pose_lag)
        self.published = self.poses_published = self.poses_received = 0
        self.complete = 0
        self.done = False
        self.bag = -1
        self.overclaims = 0

    def new_bag(self, index: int) -> None:
        self.bag, self.published, self.complete, self.done = int(index), 0, 0, False
        self.poses_published = self.poses_received = 0

    def progress(self, bag: int, complete: int, done: bool = False, poses: int = 0) -> None:
        if int(bag) == self.bag:
            self.complete = max(self.complete, int(complete))
            self.poses_received = max(self.poses_received, int(poses))
            self.done = self.done or bool(done)

    def progress_json(self, text: str) -> bool:
        """Apply an ``/evaluator/progress`` message (JSON); returns its ``ready`` flag.
        Raises ValueError (:class:`~radar_repr_ros.jsonio.JSONInputError`) for a malformed one
        (too large or deep, not a JSON object, counts that are not integers); one that claims
        more frames or poses of the current bag than were published is clamped and counted in
        :attr:`overclaims`."""
        bag, complete, poses, done, ready = load_json(
            text, TOPIC_EVAL_PROGRESS, check=_progress_fields
        )
        if bag == self.bag and (complete > self.published or poses > self.poses_published):
            # more than was published: forged progress, or forged frames or poses the evaluator
            # counted; clamped (so the flow goes on) and counted in ``overclaims``
            self.overclaims += 1
            complete, poses = min(complete, self.published), min(poses, self.poses_published)
        self.progress(bag, complete, done, poses)
        return ready

    def may_publish(self, active: bool, frame: bool = True) -> bool:
        """May the next frame (``frame``) or pose go out now?"""
        if not active:
            return True
        if frame:
            return self.published - self.complete < self.max_lag
        return self.poses_published - self.poses_received < self.max_pose_lag

    def drained(self) -> bool:
        """The evaluator has the whole current bag (frames and poses)."""
        return self.done


class StallWatch:
    """Notices a graph that stopped moving.

    :meth:`update` takes a signature of every counter (None: not started yet), the time now and
    the time of the stalest stage's last report; it returns True once the signature has not
    changed for ``stall_s`` seconds and every stage has reported since it last changed (alive
    and idle: a stage busy in one long callback, such as a first kernel compile, reports nothing
    and is not called stalled)."""

    def __init__(self, stall_s: float) -> None:
        self.stall_s = float(stall_s)
        self._signature = None
        self._since = 0.0

    def update(self, signature, now: float, oldest_report: float) -> bool:
        if signature is None or signature != self._signature:
            self._signature, self._since = signature, now
            return False
        return now - self._since >= self.stall_s and oldest_report > self._since


#: each stage of the graph and the stage it reads frames from (chirp models read the replay)
_UPSTREAM = {
    "dsp_node": "replay_node",
    "encoder_node": "dsp_node",
    "task_node": "encoder_node",
    "baseline_node": "dsp_node",
}


def stalled_stage(stages: dict[str, dict[str, int]], model: str | None) -> str:
    """One sentence naming the first stage (in graph order) that processed fewer frames than its
    input stage delivered, with its fault counters; ``stages`` as the evaluator's
    ``stage_counts()`` (``published`` for the replay, ``processed`` and faults for the others)."""

    def out(name: str) -> int:
        c = stages.get(name, {})
        return int(c.get("published", 0) if name == "replay_node" else c.get("processed", 0))

    upstream = dict(_UPSTREAM)
    if model in ("chirp", "chirp_fft"):
        upstream["encoder_node"] = "replay_node"
    rows = [n for n in ("task_node", "baseline_node") if n in stages]
    chain = [n for n in ("dsp_node", "encoder_node", "task_node", "baseline_node") if n in stages]
    for name in chain:
        if out(name) < out(upstream[name]):
            return _stage_sentence(name, stages[name], out(name), out(upstream[name]))
    expected = min((out(n) for n in rows), default=out("replay_node"))
    ev = next((n for n in stages if n.startswith("evaluator")), None)
    if ev is not None and out(ev) < expected:
        return _stage_sentence(ev, stages[ev], out(ev), expected)
    return (
        f"every stage processed what it received ({out('replay_node')} frames published); "
        "the replay waits (for subscribers or the evaluator)"
    )


def _stage_sentence(name: str, counters: dict, done: int, delivered: int) -> str:
    faults = {k: v for k, v in counters.items() if k not in FLOW_KEYS and k != "dropped" and v}
    why = describe_faults(dict(sorted(faults.items()))) or "no fault counted"
    return f"{name} processed {done} of {delivered} frames ({why})"
