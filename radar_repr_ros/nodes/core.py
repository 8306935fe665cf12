"""Pure helpers of the nodes (no rclpy): counters, frame-order gate, stamp joiner.

They hold the decisions a node makes about a message before the core call, so they are tested
with plain pytest and the nodes stay thin.
"""
from __future__ import annotations

from collections import OrderedDict
from typing import Any, Hashable, Iterable

#: counters that describe the flow, not a fault (``dropped`` = seen - processed is derived)
FLOW_KEYS = frozenset({"seen", "processed", "published", "time_resets"})


class Counters(dict):
    """``{key: int}`` with :meth:`add`; keys outside :data:`FLOW_KEYS` are faults."""

    def add(self, key: str, n: int = 1) -> None:
        self[key] = self.get(key, 0) + int(n)

    def __missing__(self, key: str) -> int:
        return 0

    def faults(self) -> int:
        return sum(v for k, v in self.items() if k not in FLOW_KEYS)

    def dropped(self) -> int:
        return self.get("seen", 0) - self.get("processed", 0)

    def summary(self) -> dict[str, int]:
        """seen / processed / dropped plus every fault counter (for the evaluator's report)."""
        out = {"seen": self.get("seen", 0), "processed": self.get("processed", 0), "dropped": self.dropped()}
        out.update({k: v for k, v in sorted(self.items()) if k not in out and k != "published"})
        return out


class StampGate:
    """Admit frames in strictly increasing stamp order.

    :meth:`check` returns ``"ok"``, ``"duplicate"`` (same stamp as the last admitted frame),
    ``"out_of_order"`` (older, by less than ``reset_jump_ns``) or ``"reset"`` (older by at least
    ``reset_jump_ns``: a new bag or a loop of the replay; admitted, the order starts again).
    """

    def __init__(self, reset_jump_ns: int = 1_000_000_000) -> None:
        self.reset_jump_ns = int(reset_jump_ns)
        self.last: int | None = None

    def check(self, stamp_ns: int) -> str:
        stamp_ns = int(stamp_ns)
        if self.last is None or stamp_ns > self.last:
            self.last = stamp_ns
            return "ok"
        if stamp_ns == self.last:
            return "duplicate"
        if self.last - stamp_ns >= self.reset_jump_ns:
            self.last = stamp_ns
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


class Pacer:
    """When a recorded message is due: bag time runs ``rate`` times faster than wall time from
    :meth:`start`; ``rate <= 0`` means every message is due at once (as fast as allowed)."""

    def __init__(self, rate: float) -> None:
        self.rate = float(rate)
        self._bag0 = self._wall0 = 0

    def start(self, bag_ns: int, wall_ns: int) -> None:
        self._bag0, self._wall0 = int(bag_ns), int(wall_ns)

    def due(self, bag_ns: int, wall_ns: int) -> bool:
        if self.rate <= 0:
            return True
        return wall_ns - self._wall0 >= (int(bag_ns) - self._bag0) / self.rate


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
        Raises ValueError for a malformed one."""
        import json
        try:
            p = json.loads(text)
            self.progress(int(p.get("bag", -1)), int(p.get("complete", 0)), bool(p.get("done", False)),
                          int(p.get("poses", 0)))
            return bool(p.get("ready", False))
        except (TypeError, AttributeError) as exc:
            raise ValueError(f"malformed progress message: {exc}") from None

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
