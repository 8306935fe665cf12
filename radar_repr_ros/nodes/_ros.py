"""rclpy plumbing shared by the nodes: QoS from :mod:`radar_repr_ros.interfaces` specs, header
stamps, the radar config from the latched ``/radar/config``, and per-node ``/diagnostics``
counters."""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterValueException,
    ParameterException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import interfaces as itf
from ..codec import fill_estimate, sec_nsec_to_stamp, stamp_to_sec_nsec
from .core import Counters, Health


def qos(spec: itf.QosSpec) -> QoSProfile:
    """rclpy ``QoSProfile`` of a plain-data :class:`~radar_repr_ros.interfaces.QosSpec`."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=int(spec.depth),
        reliability=(
            ReliabilityPolicy.RELIABLE
            if spec.reliability == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=(
            DurabilityPolicy.TRANSIENT_LOCAL if spec.transient_local else DurabilityPolicy.VOLATILE
        ),
    )


def topic_qos(topic: str, evaluation: bool, *, role: str, adc_qos: str = "reliable") -> QoSProfile:
    """rclpy profile of :func:`radar_repr_ros.interfaces.stream_qos` (``role``: "publisher" or
    "subscriber")."""
    return qos(itf.stream_qos(topic, evaluation, role=role, adc_qos=adc_qos))


def stamp_ns(header) -> int:
    """Integer nanoseconds of ``header.stamp``."""
    return sec_nsec_to_stamp(header.stamp.sec, header.stamp.nanosec)


def set_stamp(header, ns: int) -> None:
    header.stamp.sec, header.stamp.nanosec = stamp_to_sec_nsec(ns)


#: The descriptor's note on a parameter read once at start (every parameter without ``on_set``)
READ_ONLY_NOTE = "read-only: restart the node to change it"
#: The descriptor's note on a parameter a running node takes (``ros2 param set``)
RUN_TIME_NOTE = "settable at run time"


@dataclass(frozen=True)
class _Rule:
    """The allowed values of one parameter: ``choices``, or a range (``exclusive``: both bounds
    excluded).  The same check at start (a bad value stops the node) and at run time (a bad
    ``ros2 param set`` is refused with its reason)."""

    choices: tuple[str, ...] | None = None
    minimum: float | None = None
    maximum: float | None = None
    exclusive: bool = False
    range_note: str = ""

    def refusal(self, name: str, value: Any) -> str | None:
        """Why ``value`` is not allowed for ``name`` (one line), or None."""
        if self.choices is not None:
            if value not in self.choices:
                return f"parameter {name}={value!r} is not one of {', '.join(self.choices)}"
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return None
        lo, hi = self.minimum, self.maximum
        if self.exclusive:
            if not ((lo is None or value > lo) and (hi is None or value < hi)):
                return f"parameter {name}={value!r} must be strictly between {lo} and {hi}"
        elif not ((lo is None or value >= lo) and (hi is None or value <= hi)):
            return f"parameter {name}={value!r} must be {_range_text(lo, hi)}{self.range_note}"
        return None


def declare(
    node: Node,
    name: str,
    default: Any,
    description: str,
    *,
    choices: tuple[str, ...] | None = None,
    minimum: float | None = None,
    maximum: float | None = None,
    exclusive: bool = False,
    range_note: str = "",
    on_set: Callable[[Any], None] | None = None,
) -> Any:
    """Declare one parameter and return its checked value.

    The descriptor carries the description, the allowed values (``choices``) or the range
    (``minimum`` / ``maximum``; ``exclusive``: both bounds excluded).  Without ``on_set`` the
    parameter is read once: its descriptor is ``read_only`` and its description ends with
    :data:`READ_ONLY_NOTE`, so ``ros2 param set`` is refused instead of reporting success and
    being ignored.  With ``on_set`` it is settable on the running node: the node's one
    parameter callback (:func:`_registry`) refuses a bad value with the same check as at start
    (``SetParametersResult.reason``) and calls ``on_set(value)`` once the value is set.

    At start, a value of the wrong type, outside the range or not among the choices stops the
    node with one line (``SystemExit``: ``main_loop`` logs it at FATAL, exit 1);
    ``range_note`` ends the out-of-range line (where a bound comes from)."""
    rule = _Rule(choices, minimum, maximum, exclusive, range_note)
    note = RUN_TIME_NOTE if on_set is not None else READ_ONLY_NOTE
    descriptor = ParameterDescriptor(
        description=f"{description} ({note})", read_only=on_set is None
    )
    if choices is not None:
        descriptor.additional_constraints = "one of: " + ", ".join(choices)
    if (minimum is not None or maximum is not None) and not isinstance(default, bool):
        lo = -_BIG if minimum is None else minimum
        hi = _BIG if maximum is None else maximum
        if isinstance(default, float):
            descriptor.floating_point_range = [
                FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)
            ]
        elif isinstance(default, int):
            descriptor.integer_range = [
                IntegerRange(
                    from_value=int(max(lo, -(2**62))), to_value=int(min(hi, 2**62)), step=1
                )
            ]
        if exclusive:
            descriptor.additional_constraints = f"strictly between {lo} and {hi}"
    try:
        node.declare_parameter(name, default, descriptor)
    except InvalidParameterValueException:  # outside the descriptor's range
        given = _override_text(node, name)
        raise SystemExit(
            f"{node.get_name()}: parameter {name}{given} must be {_range_text(minimum, maximum)}"
            f"{range_note}"
        ) from None
    except (ParameterException, TypeError, ValueError) as exc:  # e.g. an int for a double
        raise SystemExit(f"{node.get_name()}: parameter {name}: {exc}") from None
    try:
        value = node.get_parameter(name).value
    except ParameterUninitializedException:
        # `-p bags:=[]`: an empty YAML list has no element type, so rcl leaves the parameter
        # unset; for a list parameter that can only mean "no items"
        if not isinstance(default, list):
            raise SystemExit(f"{node.get_name()}: parameter {name} was given no value") from None
        value = []
    refusal = rule.refusal(name, value)
    if refusal is not None:
        raise SystemExit(f"{node.get_name()}: {refusal}")
    if on_set is not None:
        _registry(node)[name] = (rule, on_set)
    return value


_REGISTRY_ATTR = "_radar_repr_run_time_parameters"


def _registry(node: Node) -> dict[str, tuple[_Rule, Callable[[Any], None]]]:
    """``{name: (rule, on_set)}`` of the node's run-time parameters; the first call installs the
    node's one pair of parameter callbacks: validation (every parameter of a set, before any is
    stored: a refused set changes nothing) and, once rclpy stored the values, ``on_set``.
    Parameters not in the registry (``use_sim_time``) pass through untouched; the read-only
    ones never get here (rclpy refuses them first)."""
    from rcl_interfaces.msg import SetParametersResult

    registry = getattr(node, _REGISTRY_ATTR, None)
    if registry is not None:
        return registry
    registry = {}
    setattr(node, _REGISTRY_ATTR, registry)

    def validate(params) -> SetParametersResult:
        for param in params:
            entry = registry.get(param.name)
            refusal = entry and entry[0].refusal(param.name, param.value)
            if refusal:
                return SetParametersResult(successful=False, reason=refusal)
        return SetParametersResult(successful=True)

    def apply(params) -> None:
        for param in params:
            entry = registry.get(param.name)
            if entry is not None:
                entry[1](param.value)
                node.get_logger().info(f"parameter {param.name} set to {param.value!r}")

    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(apply)
    return registry


_FAULT_LOG_PERIOD_S = 2.0  #: at most one fault log of each severity per node this often
_BIG = 1e300  # an open end of a parameter range (rcl ranges need two finite bounds)


def declare_threads(node: Node, description: str) -> int:
    """The ``threads`` parameter of a node (default 1, 0 = the library's default), at most
    :data:`THREADS_PER_CPU` times the CPUs this process may run on: a params file written on
    a bigger machine still starts, and a huge count is one FATAL line (``threads:=100000``
    made torch's thread pool exhaust the address space, so that the node died in a later
    import with an ImportError traceback)."""
    cpus = usable_cpus()
    return declare(
        node,
        "threads",
        1,
        f"{description}; at most {THREADS_PER_CPU} per CPU this process may use",
        minimum=0,
        maximum=THREADS_PER_CPU * cpus,
        range_note=(
            f" (0 = the library's default; at most {THREADS_PER_CPU} x the {cpus} CPU(s) "
            "this process may run on)"
        ),
    )


#: The most threads per usable CPU a node's ``threads`` may ask for (more only adds contention)
THREADS_PER_CPU = 4


def usable_cpus() -> int:
    """How many CPUs this process may run on (its affinity mask; os.cpu_count() elsewhere)."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # no affinity call on this platform
        return max(1, os.cpu_count() or 1)


def _range_text(minimum: float | None, maximum: float | None) -> str:
    """The allowed range as the user must read it, open ends included (``_BIG``)."""
    lo = -_BIG if minimum is None else minimum
    hi = _BIG if maximum is None else maximum
    return f"between {lo:g} and {hi:g}"


def _override_text(node: Node, name: str) -> str:
    """``"=1e+308"``: the value the user gave for ``name`` (``-p`` or a params file), or ""."""
    override = getattr(node, "_parameter_overrides", {}).get(name)
    value = getattr(override, "value", None)
    return "" if value is None else f"={value!r}"


def use_shm_profile() -> None:
    """Point Fast DDS at the package's profile (4 MiB shared-memory segment) before rclpy.init,
    unless the user chose a profile file or another RMW."""
    import os
    from pathlib import Path

    if os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") != "rmw_fastrtps_cpp":
        return
    os.environ.setdefault(
        "FASTRTPS_DEFAULT_PROFILES_FILE", str(Path(__file__).with_name("fastdds_profiles.xml"))
    )


def wall_timer(node: Node, period_s: float, callback):
    """A timer on the steady clock: with ``use_sim_time`` a node's own clock stops when the replay
    stops publishing /clock, and its housekeeping (diagnostics, report, pacing) must not."""
    from rclpy.clock import Clock, ClockType

    return node.create_timer(
        period_s, shutdown_safe(node, callback), clock=Clock(clock_type=ClockType.STEADY_TIME)
    )


def shutdown_safe(node: Node, callback):
    """``callback`` for a timer or subscription, quiet while the context shuts down: a Ctrl-C
    shuts the context down from rclpy's signal handler, possibly while the callback runs, and
    its next ``publish`` then raises ("publisher's context is invalid"), which the
    EventsExecutor logged as a FATAL "Exception in 'timers' callback" plus a stack (issue 32:
    ``replay_node -p rate:=0.0`` on 10 of 10 Ctrl-C).  The Ctrl-C itself may land in the
    callback as a ``KeyboardInterrupt`` (Python's handler, which rclpy's chains to, raises it
    in whatever code runs; rclpy's own shuts the context down, so the node's loop ends there):
    swallowed too.  Any other exception while the context is still valid is a real error and
    propagates."""

    def guarded(*args):
        try:
            return callback(*args)
        except KeyboardInterrupt:
            return None
        except Exception:
            if node.context.ok():
                raise
            return None

    return guarded


def limit_threads(n: int, *, import_torch: bool = True) -> None:
    """Use ``n`` intra-op threads in torch: one process per node on a small machine runs
    faster with 1 each than with every node fighting over all cores.  ``import_torch=False``:
    only if this process already imported torch (a node that does not need it must not pay
    its ~190 MB for a thread setting)."""
    if n <= 0:
        return
    torch = sys.modules.get("torch")
    if torch is None and import_torch:
        import torch
    if torch is not None:
        torch.set_num_threads(int(n))


def load_dsp_kernels(backend: str, detect: bool = False) -> float:
    """Load (on a fresh install: compile, then cache) the DSP kernels, in a node's
    constructor, before it spins; returns the seconds it took.  The kernels depend on dtypes,
    not on sizes, so this runs on the default config, and the config that arrives later only
    builds its FFT plans (milliseconds): the executor, which may carry other nodes, is never
    blocked for seconds."""
    from ..config import RadarConfig
    from ..dsp import RadarDSP

    return RadarDSP(RadarConfig(), backend=backend).warm_up(detect=detect)


class Diagnostics:
    """Counters of one node, published as one ``DiagnosticStatus`` on ``/diagnostics`` every
    ``period_s`` and on :meth:`publish`; :meth:`fault` also logs a throttled warning.

    diagnostic_msgs conventions: the status is named after the node's fully qualified name
    (``radar_repr_ros/<namespace>/<node>``); ``hardware_id`` names the radar for the nodes that
    face the sensor and is empty for the others; the level comes from :class:`~.core.Health`
    (ERROR when ``inputs`` went quiet for 5 s, WARN while waiting for the first input or after
    faults in the last 10 s, OK otherwise; a blocker, :meth:`add_blocker`, names what else it
    waits for).  ``flow``: the node's counters beyond :data:`~.core.FLOW_KEYS` that are no
    faults (the evaluator's ``RDVAE/range``).  Besides the counters the status carries the input
    rate and the p50 / p99 processing latency (from a frame's ``seen`` to its ``processed``)
    over the last 100 frames."""

    def __init__(
        self,
        node: Node,
        period_s: float = 1.0,
        *,
        inputs: tuple[str, ...] = (),
        hardware_id: str = "",
        flow: tuple[str, ...] = (),
    ) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        self.counters = Counters(flow=flow)
        #: what the node waits for besides its inputs (:meth:`add_blocker`)
        self._blockers: list[Callable[[], str]] = []
        self.extra: dict[str, str] = {}
        self.hardware_id = hardware_id
        # the waiting message names the topics as resolved in the node's namespace
        ns = node.get_namespace()
        self.health = Health(time.monotonic(), tuple(itf.resolve_topic(t, ns) for t in inputs))
        self._seen_at: float | None = None
        self._latencies_s: deque[float] = deque(maxlen=100)
        self._msg_type = DiagnosticArray
        self._pub = node.create_publisher(
            DiagnosticArray, itf.TOPIC_DIAGNOSTICS, qos(itf.DIAGNOSTICS)
        )
        self._timer = wall_timer(node, period_s, self.publish) if period_s > 0 else None
        self._logged_at: dict[bool, float] = {}  # severity (error?) -> monotonic s of its last log

    def add_blocker(self, blocker: Callable[[], str]) -> None:
        """``blocker()``: what the node waits for now ("" = nothing), e.g. the radar config
        while frames are held for it; the first non-empty one is the status message (WARN)."""
        self._blockers.append(blocker)

    def blocked(self) -> str:
        return next((text for text in (b() for b in self._blockers) if text), "")

    def count(self, key: str, n: int = 1) -> None:
        """Count ``n`` of flow counter ``key`` (one of :data:`~.core.FLOW_KEYS` or this node's
        ``flow`` keys; anything else is a fault, counted by :meth:`fault`)."""
        if key not in self.counters.flow:
            raise ValueError(f"{key!r} is no flow counter of this node: declare it in flow")
        self.counters.add(key, n)
        if key == "seen":
            self._seen_at = time.perf_counter()
        elif key == "processed" and self._seen_at is not None:
            self._latencies_s.append(time.perf_counter() - self._seen_at)
            self._seen_at = None

    def fault(self, key: str, text: str, n: int = 1, *, error: bool = False) -> None:
        """Count ``n`` of fault ``key`` and log ``text`` (a warning, or with ``error`` an error;
        at most one of each every 2 s per node)."""
        self.counters.add(key, n)
        # throttled here, before the logger: rclpy's own throttle looks up the caller's frame
        # and source line on every call, logged or not (py-spy: a fault at every progress
        # message took 4 % of the replay's wall time)
        now = time.monotonic()
        if now - self._logged_at.get(error, -math.inf) < _FAULT_LOG_PERIOD_S:
            return
        self._logged_at[error] = now
        text = f"{text} [{key}: {self.counters[key]}]"
        if error:
            self.node.get_logger().error(text)
        else:
            self.node.get_logger().warning(text)

    def admit(self, gate, header, what: str, payload=None) -> bool:
        """Pass a frame through a :class:`~.core.StampGate`; a duplicate, conflicting (same stamp,
        other ``payload``) or out-of-order frame is counted, logged and refused (False).  A big
        jump back (new bag, loop) is admitted.  Call it after the frame was validated, so that a
        malformed message never takes a good frame's stamp."""
        missed = gate.missed
        verdict = gate.check(stamp_ns(header), payload)
        if gate.missed > missed:
            self.fault(
                "missed_frames",
                f"{gate.missed - missed} {what}(s) before {stamp_ns(header)} ns never arrived",
                gate.missed - missed,
            )
        if verdict in ("duplicate", "conflict", "out_of_order"):
            text = {"conflict": "a second, different message for an admitted stamp"}.get(
                verdict, verdict.replace("_", " ")
            )
            self.fault(verdict, f"{what} at {stamp_ns(header)} ns is {text}: dropped")
            return False
        self.count("time_resets", verdict == "reset")
        return True

    def publish(self) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

        level, message, rate_hz = self.health.update(
            time.monotonic(), self.counters, self.blocked()
        )
        status = DiagnosticStatus(
            name=f"radar_repr_ros{self.node.get_fully_qualified_name()}",
            hardware_id=self.hardware_id,
            level=bytes([level]),
            message=message,
        )
        status.values = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.counters.items())]
        timing = {"input_rate_hz": f"{rate_hz:.2f}"}
        if self._latencies_s:
            ms = np.asarray(self._latencies_s) * 1e3
            timing["latency_p50_ms"] = f"{np.percentile(ms, 50):.2f}"
            timing["latency_p99_ms"] = f"{np.percentile(ms, 99):.2f}"
        status.values += [KeyValue(key=k, value=v) for k, v in timing.items()]
        status.values += [KeyValue(key=k, value=v) for k, v in sorted(self.extra.items())]
        msg = self._msg_type(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._pub.publish(msg)


#: ``config_file``'s descriptor: what it reads and which config wins
CONFIG_FILE_DESCRIPTION = (
    "the radar config when no /radar/config is published (a driver that publishes only "
    "radar/adc): a RadarConfig .json / .yaml file or a TI mmWave SDK .cfg (xwr14xx); '' = "
    "wait for /radar/config.  Given, it wins: a /radar/config that differs is refused "
    "(config_conflict, an error logged)"
)


def load_config_file(path: str):
    """The :class:`RadarConfig` of ``path``: a TI ``.cfg`` (:func:`~..config.ti_cfg.read_ti_cfg`,
    xwr14xx) or a JSON / YAML RadarConfig (:meth:`RadarConfig.from_file`); ValueError or
    OSError (one line) for a file that is missing, unreadable or not a valid config."""
    from ..config.radar_config import RadarConfig

    if str(path).lower().endswith(".cfg"):
        from ..config.ti_cfg import read_ti_cfg

        return read_ti_cfg(path).config
    return RadarConfig.from_file(path)


class ConfigListener:
    """Holds the RadarConfig from the latched ``/radar/config`` (JSON); ``on_config`` runs once,
    for the first valid config.  A later, different config is refused (counted as
    ``config_changed``, an error logged): maps, latents and estimates of two configs must never
    mix, so a radar that changes its configuration needs its nodes restarted.

    ``file_parameter``: the node also declares ``config_file`` (:data:`CONFIG_FILE_DESCRIPTION`),
    for a driver that publishes only ``radar/adc``.  A file given is loaded in the constructor
    (``on_config`` runs there; a bad file stops the node with one line, ``SystemExit``) and wins
    over the topic: the node may already have processed frames with it and the user named it for
    this node, so a ``/radar/config`` that differs is refused (``config_conflict``, an error
    logged, the file's config kept); one that equals it is taken silently.

    A message that needs the config and comes first is held (:meth:`hold`, at most ``backlog``
    of them, counted as ``held_for_config``) and handed to its callback once the config is
    there: the transient-local history of the frames and the latched config arrive in no set
    order (under the EventsExecutor an ADC frame often beats the config).  Only a longer wait
    loses frames, each counted as ``no_config``."""

    def __init__(
        self,
        node: Node,
        diag: Diagnostics,
        on_config: Callable[[Any], None] | None = None,
        *,
        backlog: int = itf.EVAL_DEPTH,
        file_parameter: bool = False,
    ) -> None:
        from std_msgs.msg import String

        from .core import Backlog

        self.config = None
        self.config_file = ""
        self._text = None
        self._diag = diag
        self._on_config = on_config
        self._held = Backlog(backlog)
        self._topic = itf.resolve_topic(itf.TOPIC_CONFIG, node.get_namespace())
        diag.add_blocker(self.blocker)
        if file_parameter:
            self.config_file = declare(node, "config_file", "", CONFIG_FILE_DESCRIPTION)
        if self.config_file:
            try:
                config = load_config_file(self.config_file)
            except (ValueError, OSError) as exc:
                raise SystemExit(
                    f"{node.get_name()}: parameter config_file={self.config_file!r}: {exc}"
                ) from None
            self._accept(config, None)
            diag.extra["config_source"] = self.config_file
            node.get_logger().info(f"radar config from config_file {self.config_file}")
        node.create_subscription(
            String, itf.node_topic(itf.TOPIC_CONFIG), self._cb, qos(itf.LATCHED_READER)
        )

    def _accept(self, config, text: str | None) -> None:
        self._text, self.config = text, config
        if self._on_config is not None:
            self._on_config(config)
        for callback, message in self._held.release():
            callback(message)

    def _cb(self, msg) -> None:
        from ..config.radar_config import RadarConfig

        if msg.data == self._text:
            return
        try:
            config = RadarConfig.from_json(msg.data, itf.TOPIC_CONFIG)
        except ValueError as exc:
            self._diag.fault("bad_config", f"ignoring an invalid config: {exc}")
            return
        if self.config is None:
            return self._accept(config, msg.data)
        if config == self.config:
            self._text = msg.data  # the same config again (the file's, or a re-latch)
        elif self.config_file:
            self._diag.fault(
                "config_conflict",
                f"refusing a /radar/config that differs from config_file {self.config_file}:"
                " this node keeps the file's config",
                error=True,
            )
        else:
            self._diag.fault(
                "config_changed",
                "refusing a second, different /radar/config: this node keeps"
                " the first; restart it for a new radar configuration",
                error=True,
            )

    def blocker(self) -> str:
        """``"waiting for /radar/config (48 frames held)"`` while frames wait for it, else ""."""
        if self.config is not None or not self._held.items:
            return ""
        return f"waiting for {self._topic} ({len(self._held.items)} frames held)"

    def hold(self, callback: Callable[[Any], None], msg) -> bool:
        """True (and ``msg`` kept for ``callback``) while there is no config yet; the caller
        returns, and ``callback(msg)`` runs again once the config has arrived."""
        if self.config is not None:
            return False
        self._diag.count("held_for_config")
        if self._held.hold((callback, msg)):
            self._diag.fault(
                "no_config",
                f"more than {self._held.maxlen} frames before /radar/config: the oldest dropped",
            )
        return True


class EstimatePublishers:
    """One publisher per task under ``prefix`` (``/radar`` or ``/radar/baseline``)."""

    @staticmethod
    def message_types() -> dict:
        """task -> rclpy message class."""
        from geometry_msgs.msg import PointStamped, TwistStamped
        from sensor_msgs.msg import Range

        types = {itf.TYPE_RANGE: Range, itf.TYPE_TWIST: TwistStamped, itf.TYPE_POINT: PointStamped}
        return {task: types[spec[1]] for task, spec in itf.ESTIMATE_TOPICS.items()}

    def __init__(self, node: Node, prefix: str, evaluation: bool) -> None:
        self._types = self.message_types()
        self._pubs = {
            task: node.create_publisher(
                self._types[task],
                itf.node_topic(itf.estimate_topic(task, prefix)),
                topic_qos(itf.estimate_topic(task, prefix), evaluation, role="publisher"),
            )
            for task in itf.ESTIMATE_TOPICS
        }

    def publish(
        self, header, estimates: dict, config: Any = None, min_range_m: float = 0.0
    ) -> None:
        """Publish every task (NaN where ``estimates`` lacks it), each with ``header``
        unchanged.  ``config`` (the radar's, None before it arrived) gives the distances'
        ``max_range`` and ``field_of_view``; ``min_range_m`` is the range gate."""
        limits: dict[str, float] = {"min_range_m": float(min_range_m)}
        if config is not None:
            bins = config.angle_bins_rad
            limits["max_range_m"] = float(config.max_range_m)
            # the azimuth arc the estimate searches: the whole angle grid, one bin per bin
            limits["field_of_view_rad"] = float(bins[-1] - bins[0] + (bins[1] - bins[0]))
        for task, pub in self._pubs.items():
            value = float(estimates[task][0]) if task in estimates else float("nan")
            pub.publish(fill_estimate(task, self._types[task](header=header), value, **limits))


def die_with_parent() -> bool:
    """A node started by the graph runner (``RADAR_REPR_PARENT_PID`` set) asks Linux for SIGTERM
    when that process dies, even by ``kill -9`` (``PR_SET_PDEATHSIG``); rclpy's handler then
    shuts the node down.  Returns False when the parent is already gone (the node must not
    start: nobody would stop it)."""
    import ctypes
    import os
    import signal

    parent = os.environ.get("RADAR_REPR_PARENT_PID", "")
    if not parent.isdigit():
        return True
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return True
    return os.getppid() == int(parent)


#: ``RADAR_REPR_EXECUTOR``: ``events`` (default where rclpy has it) or ``single``
EXECUTORS = ("single", "events")


def make_executor():
    """The executor of a node process: rclpy's EventsExecutor (Jazzy 7.1.4+,
    ``rclpy.experimental``; the default), or with ``RADAR_REPR_EXECUTOR=single`` its
    SingleThreadedExecutor, which rebuilds a wait set of every waitable in Python on each
    wake-up instead of dispatching in C++.  At 5 Hz frames and 100 Hz poses the events executor
    takes the six nodes from 37 to 16-18 % of a core (replay 6.3 -> 3.4-3.7 %, evaluator 17 ->
    4.6-5.2 %, ``scripts/graph_resources.py``).  An rclpy without it falls back to the
    single-threaded one.  Its one failure, a frame dispatched before the latched config, is
    handled by holding such frames (``held_for_config``)."""
    import os

    choice = os.environ.get("RADAR_REPR_EXECUTOR", "events")
    if choice not in EXECUTORS:
        raise SystemExit(f"RADAR_REPR_EXECUTOR={choice!r} is not one of {', '.join(EXECUTORS)}")
    if choice == "events":
        try:
            from rclpy.experimental import EventsExecutor

            return EventsExecutor()
        except ImportError:  # an rclpy older than 7.1.4
            pass
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


def main_loop(node_class, args=None) -> int:
    """The nodes' ``main()`` (demo_nodes_py style): init, spin, and on Ctrl-C or an external
    shutdown destroy the node and ``try_shutdown``.  A node whose constructor raises
    ``SystemExit(message)`` (e.g. unusable weights) prints the message and returns 1.  Nodes with
    a ``finished`` attribute (replay, evaluator) return once it is set and ``exit_when_finished``
    is true, with their ``exit_code`` (default 0); ``on_interrupt()`` runs on Ctrl-C, after
    ``destroy_node`` (the evaluator writes its partial report).  Fatal start errors go to the
    node's logger at FATAL (console and ``/rosout``).  After the first Ctrl-C, SIGINT is
    ignored while the node cleans up: ``ros2 launch`` sends a second one, which must not turn
    the clean shutdown into a ``KeyboardInterrupt`` traceback inside ``destroy_node``.  A node
    with ``on_start()`` (capture_node: its lifecycle autostart) has it called once the node is
    in the executor."""
    import signal

    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.impl.implementation_singleton import rclpy_implementation

    RCLError = rclpy_implementation.RCLError  # rclpy's C extension raises it

    logger_name = _node_name(node_class)
    use_shm_profile()
    if not die_with_parent():
        print(
            f"{logger_name}: the process that started this node is gone: not starting",
            file=sys.stderr,
        )
        return 1
    try:
        rclpy.init(args=args)
    except RCLError as exc:  # e.g. `-p name:=` (no value): rcl cannot parse the arguments
        first = str(exc).split(", at ")[0]
        print(f"{logger_name}: bad ROS arguments: {first}", file=sys.stderr)
        return 1
    node = executor = None
    status = 0
    interrupted = False
    try:
        node = node_class()
        executor = make_executor()
        executor.add_node(node)
        if hasattr(node, "on_start"):  # capture_node: its lifecycle autostart, once spinnable
            node.on_start()
        while rclpy.ok() and not (
            getattr(node, "finished", False) and getattr(node, "exit_when_finished", False)
        ):
            executor.spin_once(timeout_sec=0.1)
        if not rclpy.ok():  # SIGINT between two spins: rclpy's handler shut the context down
            raise ExternalShutdownException()
        for _ in range(5):  # let the last events and diagnostics go out
            executor.spin_once(timeout_sec=0.05)
        status = int(getattr(node, "exit_code", 0))
    except SystemExit as exc:
        rclpy.logging.get_logger(logger_name).fatal(str(exc))
        status = 1
    except (KeyboardInterrupt, Exception) as exc:
        # A SIGINT that lands inside spin_once shuts the context down under it: rclpy then
        # raises RCLError ("the given context is not valid") instead of the interrupt.  That is
        # the same clean shutdown; any other exception while the context is valid is an error.
        interrupted = isinstance(exc, (KeyboardInterrupt, ExternalShutdownException))
        if not interrupted and rclpy.ok():
            raise
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        interrupted = True
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C: cleanup goes on
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            # destroyed before anything logs: rclpy's SIGINT handler shut the context down but
            # left the node's /rosout publisher registered, so that every log line until then
            # printed "Failed to publish log message to rosout" (the evaluator's "partial
            # report written", the Foxglove server's "Shutting down"); a destroyed node's
            # logger writes to the console and the log file only
            node.destroy_node()
            if interrupted and hasattr(node, "on_interrupt"):
                node.on_interrupt()
        rclpy.try_shutdown()
    return status


def _node_name(node_class: type) -> str:
    """``DspNode`` -> ``dsp_node``: the logger name of a node that failed to start."""
    name = node_class.__name__
    return "".join("_" + c.lower() if c.isupper() and i else c.lower() for i, c in enumerate(name))
