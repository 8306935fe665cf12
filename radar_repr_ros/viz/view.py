"""The live view: a Foxglove WebSocket server fed with the graph's maps, estimates and poses.

No rclpy here: :class:`RadarView` takes plain arrays and numbers (``viz_node`` is the ROS
adapter, a test drives it directly), and serves them with the Foxglove SDK (``foxglove-sdk``:
its server is written in Rust and runs on its own threads; :meth:`RadarView` calls only queue
a message per subscribed client and return).

What it serves, every topic under ``/viz`` (the same names in every ROS namespace: one server,
one port, per drone), log time = the frame's header stamp (ns, bag time):

* ``/viz/range_doppler``, ``/viz/range_azimuth``: ``foxglove.RawImage`` rgb8, the map in dB with
  a colour map (:mod:`.render`: range up; RA mirrored, left is left), frame ``radar_link``;
* ``/viz/range_doppler/raw``, ``/viz/range_azimuth/raw``: ``foxglove.RawImage`` 32FC1, the DSP's
  floats unchanged (range bins x columns, as on ``/radar/range_doppler``);
* ``/viz/range_doppler/annotations``, ``/viz/range_azimuth/annotations``:
  ``foxglove.ImageAnnotations``, a circle per row (learned, classical, truth) where its estimate
  lies on the image;
* ``/viz/detections``: ``foxglove.PointCloud`` (x, y, z, velocity, snr), ``radar_link``;
* ``/viz/latent``: JSON ``{mean: [32], std: [32]}``;
* ``/viz/{learned,classical,truth}/<task>``: JSON ``{value, row}`` (m, m/s, rad; null = none);
* ``/viz/metrics``: JSON ``{table: [{row, task, n, rmse, median, iqr}]}``, the evaluator's;
* ``/viz/scene``: ``foxglove.SceneUpdate``, walls and reflector in ``mocap``;
* ``/viz/estimates_3d``: ``foxglove.SceneUpdate``, the estimates in ``radar_link``;
* ``/viz/tf``: ``foxglove.FrameTransforms``, ``mocap`` -> ``base_link`` (MOCAP) and
  ``base_link`` -> ``radar_link`` (the mount).

Why Foxglove's schemas and not the ROS messages: the images are colour-mapped dB renderings
(no ROS topic carries them), and the 3-D scene, the image annotations and the transforms have
no equivalent among the messages the graph uses (``tf2_msgs`` and ``visualization_msgs`` are
not on PyPI); the scalars are JSON so that the Plot panel reads them by name.  Nothing is
encoded for a channel nobody subscribes to (``has_sinks``), so an idle view costs the graph
only its subscriptions; a slow client loses the oldest queued messages (``backlog``), never
delays the graph.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from .. import interfaces as itf
from ..geometry import normalize_radar_mount
from ..tasks.ground_truth import TASKS
from . import render
from .front import (
    DEFAULT_MAX_CLIENTS,
    FOXGLOVE_APP_ORIGINS,
    Front,
    Gate,
    private_loopback_address,
)
from .scene3d import Box, evaluator_metrics, scene_boxes
from .truth import TruthTracker

#: the row names of the estimate traces, by the method key the nodes publish under
METHODS = ("learned", "classical", "truth")
TOPIC_PREFIX = "/viz"
MAP_TOPICS = {"rd": "/viz/range_doppler", "ra": "/viz/range_azimuth"}
#: the estimates a map image marks: (range, column) of the RD map, of the RA map
MARK_PAIRS = {"rd": ("distance", "velocity"), "ra": ("target_distance", "target_angle")}
VIEW_DETECTIONS = "/viz/detections"
VIEW_LATENT = "/viz/latent"
VIEW_METRICS = "/viz/metrics"
VIEW_SCENE = "/viz/scene"
VIEW_ESTIMATES_3D = "/viz/estimates_3d"
VIEW_TF = "/viz/tf"
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
#: the longest :meth:`RadarView.close` waits for the SDK server to stop
STOP_TIMEOUT_S = 2.0
#: the latest stamp a Foxglove ``Timestamp`` holds (uint32 seconds), ns
MAX_STAMP_NS = 2**32 * 1_000_000_000 - 1

# colours (r, g, b) of the markers: learned, classical, truth
COLOURS = {
    "learned": (1.0, 0.25, 0.25),
    "classical": (0.2, 0.6, 1.0),
    "truth": (1.0, 1.0, 1.0),
}


def estimate_topic(method: str, task: str) -> str:
    """``/viz/<method>/<task>``, e.g. ``/viz/truth/target_angle``."""
    if method not in METHODS or task not in TASKS:
        raise ValueError(f"no view topic for method {method!r} and task {task!r}")
    return f"{TOPIC_PREFIX}/{method}/{task}"


def served_topics() -> list[str]:
    """Every topic :class:`RadarView` advertises."""
    maps = [t + suffix for t in MAP_TOPICS.values() for suffix in ("", "/raw", "/annotations")]
    fixed = [VIEW_DETECTIONS, VIEW_LATENT, VIEW_METRICS, VIEW_SCENE, VIEW_ESTIMATES_3D, VIEW_TF]
    return maps + fixed + [estimate_topic(m, t) for m in METHODS for t in TASKS]


def check_host(host: str, allow_remote: bool) -> str:
    """``host`` when it is a loopback address, or any address with ``allow_remote``; else
    ValueError: serving beyond this machine must be asked for (the server has no
    authentication)."""
    if host in LOOPBACK_HOSTS or allow_remote:
        return host
    raise ValueError(
        f"{host!r} is not a loopback address: set allow_remote true to serve the view to other"
        " machines (anyone who reaches the port sees every map, pose and estimate)"
    )


class SdkLog(logging.Handler):
    """Hands the Foxglove SDK's own log records (a client's invalid message, a connection that
    dropped, a subscription to a channel that does not exist...) to ``sink(levelno, text)``."""

    def __init__(self, sink: Callable[[int, str], None]) -> None:
        super().__init__(logging.INFO)
        self.sink = sink

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.sink(record.levelno, record.getMessage())
        except Exception:  # noqa: BLE001 - a logging handler must never raise
            self.handleError(record)


def _json_schema(properties: dict) -> dict:
    return {"type": "object", "properties": properties}


_NUMBER_OR_NULL = {"type": ["number", "null"]}
_VECTOR = {"type": "array", "items": {"type": "number"}}


class RadarView:
    """The Foxglove server and its channels.  Feed it with :meth:`set_config`,
    :meth:`set_scene`, :meth:`add_pose`, :meth:`add_map`, :meth:`add_detections`,
    :meth:`add_latent`, :meth:`add_estimate`, :meth:`set_metrics`, and call :meth:`tick`
    regularly (truth, scene refresh).  ``port`` 0 picks a free port (:attr:`port`)."""

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = 8765,
        allow_remote: bool = False,
        name: str = "radar_repr_ros",
        frame_prefix: str = "",
        dynamic_range_db: float = render.DEFAULT_DYNAMIC_RANGE_DB,
        backlog: int = 256,
        max_image_rate_hz: float = 10.0,
        mcap_path: str = "",
        log: Callable[[int, str], None] | None = None,
        max_clients: int = DEFAULT_MAX_CLIENTS,
        allowed_origins: Sequence[str] = FOXGLOVE_APP_ORIGINS,
        on_fault: Callable[[str, str], None] | None = None,
    ) -> None:
        from foxglove.websocket import Capability

        import foxglove
        from foxglove import channels as ch

        check_host(host, allow_remote)
        self._log_handler: SdkLog | None = None
        if log is not None:  # the SDK's records to the caller (the node: its logger, counters)
            self._log_handler = SdkLog(log)
            sdk_logger = logging.getLogger("foxglove")
            sdk_logger.setLevel(logging.INFO)
            sdk_logger.addHandler(self._log_handler)
            sdk_logger.propagate = False
            foxglove.set_log_level("INFO")  # takes effect once per process, before a server
        self.ctx = foxglove.Context()
        self.frame_prefix = itf.check_frame_prefix(frame_prefix)
        self.dynamic_range_db = float(dynamic_range_db)
        # a replay faster than real time renders at most this often per map (0: every frame)
        self.min_image_period_s = 1.0 / max_image_rate_hz if max_image_rate_hz > 0 else 0.0
        self._rendered_at: dict[str, float] = {}
        self.config: Any = None
        self.scene: dict | None = None
        self.truth = TruthTracker()
        self.counts: dict[str, int] = {}
        self._on_fault = on_fault or (lambda key, text: None)
        self._estimates: dict[int, dict[tuple[str, str], float]] = {}  # stamp -> values
        self._last_stamp = 0
        self._scene_sent_at = -math.inf
        self._boxes: list[Box] = []
        c = self.ctx
        self.images = {k: ch.RawImageChannel(t, context=c) for k, t in MAP_TOPICS.items()}
        self.raw = {k: ch.RawImageChannel(t + "/raw", context=c) for k, t in MAP_TOPICS.items()}
        self.annotations = {
            k: ch.ImageAnnotationsChannel(t + "/annotations", context=c)
            for k, t in MAP_TOPICS.items()
        }
        self.detections = ch.PointCloudChannel(VIEW_DETECTIONS, context=c)
        self.scene_channel = ch.SceneUpdateChannel(VIEW_SCENE, context=c)
        self.estimates_3d = ch.SceneUpdateChannel(VIEW_ESTIMATES_3D, context=c)
        self.tf = ch.FrameTransformsChannel(VIEW_TF, context=c)
        self.latent = foxglove.Channel(
            VIEW_LATENT,
            schema=_json_schema({"mean": _VECTOR, "std": _VECTOR}),
            context=c,
        )
        value_schema = _json_schema({"value": _NUMBER_OR_NULL, "row": {"type": "string"}})
        self.scalars = {
            (m, t): foxglove.Channel(estimate_topic(m, t), schema=value_schema, context=c)
            for m in METHODS
            for t in TASKS
        }
        self.metrics = foxglove.Channel(
            VIEW_METRICS, schema=_json_schema({"table": {"type": "array"}}), context=c
        )
        self.rows = {"learned": "learned", "classical": "radar", "truth": "MOCAP"}
        self.mcap = (
            foxglove.open_mcap(mcap_path, allow_overwrite=True, context=c) if mcap_path else None
        )
        # The SDK server on a private loopback port, the user's port on the front (module
        # front: the Origin/Host checks, the client limit, a stop that no client can hold up)
        private = private_loopback_address()
        self.server: Any = foxglove.start_server(
            name=name,
            host=private,
            port=0,
            capabilities=[Capability.Time],
            context=c,
            message_backlog_size=int(backlog),
        )
        try:
            self.front: Front | None = Front(
                host,
                int(port),
                (private, int(self.server.port)),
                gate=Gate.for_host(host, allowed_origins),
                max_clients=max_clients,
            )
        except BaseException:
            self._stop_server()
            raise

    def watched(self) -> bool:
        """Whether anyone takes what the view serves: a client subscribed to a channel, or
        the MCAP recording."""
        return self.mcap is not None or any(c.has_sinks() for c in self._channels())

    def _channels(self) -> list:
        return [
            *self.images.values(),
            *self.raw.values(),
            *self.annotations.values(),
            *self.scalars.values(),
            self.detections,
            self.scene_channel,
            self.estimates_3d,
            self.tf,
            self.latent,
            self.metrics,
        ]

    @property
    def port(self) -> int:
        """The port clients connect to (the front's)."""
        assert self.front is not None, "the view is closed"
        return self.front.port

    def close(self) -> None:
        """Stop the server (clients are disconnected) and finish the MCAP file (idempotent).
        Returns within :data:`STOP_TIMEOUT_S` (s, front and SDK server together) whatever the
        clients do: a client that never reads cannot hold up the node's shutdown."""
        deadline = time.monotonic() + STOP_TIMEOUT_S
        if self.front is not None:
            # every client socket closed: the SDK has nobody left to wait for
            self.front.close(timeout_s=STOP_TIMEOUT_S / 2)
            self.front = None
        self._stop_server(max(0.0, deadline - time.monotonic()))
        if self._log_handler is not None:
            logging.getLogger("foxglove").removeHandler(self._log_handler)
            self._log_handler = None
        if self.mcap is not None:
            self.mcap.close()
            self.mcap = None

    def _stop_server(self, timeout_s: float | None = None) -> None:
        """``server.stop()`` waits for every client's sends; the front has closed them, and
        in case the SDK still waits, this waits at most ``timeout_s`` (default
        :data:`STOP_TIMEOUT_S`; the stop goes on in a daemon thread, its sockets are closed
        already) and counts ``stop_abandoned``."""
        server, self.server = self.server, None
        if server is None:
            return
        timeout_s = STOP_TIMEOUT_S if timeout_s is None else timeout_s
        stopper = threading.Thread(target=server.stop, name="radar-view-stop", daemon=True)
        stopper.start()
        stopper.join(timeout_s)
        if stopper.is_alive():
            self._fault("stop_abandoned", f"the Foxglove server did not stop in {timeout_s:.1f} s")

    def _count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def _fault(self, key: str, text: str) -> None:
        """Count fault ``key`` and tell ``on_fault`` (viz_node: a throttled warning and the
        counter on ``/diagnostics``)."""
        self._count(key)
        self._on_fault(key, text)

    def _stamp(self, stamp_ns) -> int | None:
        """``stamp_ns`` as an int when a Foxglove time can hold it (0 .. :data:`MAX_STAMP_NS`),
        else None and a count of ``bad_stamps`` (a forged ``sec = -1`` is a counter, never an
        OverflowError out of the SDK)."""
        try:
            stamp = int(stamp_ns)
        except (TypeError, ValueError, OverflowError):  # OverflowError: int(inf)
            stamp = -1
        if 0 <= stamp <= MAX_STAMP_NS:
            return stamp
        self._fault("bad_stamps", f"dropped a message stamped {stamp_ns!r}: not a Foxglove time")
        return None

    def _frame(self, frame_id: str) -> str:
        return itf.frame(frame_id, self.frame_prefix)

    # --- inputs ----------------------------------------------------------------------------
    def set_config(self, config) -> None:
        self.config = config
        self.truth.config = config

    def set_scene(self, scene: dict) -> None:
        """The ``/scene`` dict (ValueError for one that does not parse, or whose mount or boxes
        are not finite 3-vectors and quaternions: nothing changes)."""
        if not isinstance(scene, Mapping):
            raise ValueError(f"a scene must be a JSON object, got {type(scene).__name__}")
        try:
            boxes = scene_boxes(dict(scene))
            mount = normalize_radar_mount(scene.get("radar_mount") or {})
        except (TypeError, KeyError, IndexError, AttributeError) as exc:
            raise ValueError(f"invalid scene description: {exc!r}") from None
        if not all(np.isfinite([*b.center, *b.quat_xyzw, *b.size]).all() for b in boxes):
            raise ValueError("invalid scene description: a plane or point is not finite")
        named = {b.name for b in boxes}
        unknown = [n for n in [*scene.get("task_walls", []), scene.get("target")] if n]
        unknown = [n for n in unknown if not isinstance(n, str) or n not in named]
        if unknown:  # the truth would fail on every frame
            raise ValueError(f"invalid scene description: {unknown[0]!r} is not in the scene")
        scene = {**scene, "radar_mount": mount}  # the checked mount, defaults filled in
        self.scene, self._boxes = scene, boxes
        self.truth.scene = scene
        self._log_scene()

    def set_rows(self, learned: str, classical: str = "radar") -> None:
        """The Table II row names shown with the learned and classical traces."""
        self.rows.update(learned=learned, classical=classical)

    def add_pose(self, stamp_ns: int, position, quat_xyzw) -> None:
        """One MOCAP pose of ``base_link`` in ``mocap``: a transform, and the truth's input."""
        from foxglove.messages import FrameTransform, FrameTransforms

        checked = self._stamp(stamp_ns)
        if checked is None:
            return
        stamp_ns = checked
        if len(position) != 3 or len(quat_xyzw) != 4:
            return self._fault("bad_poses", "dropped a pose that is not 3 + 4 numbers")
        if not self.truth.add_pose(stamp_ns, position, quat_xyzw):
            return self._fault(
                "bad_poses", "dropped a MOCAP pose: not finite, not unit, or not after the last"
            )
        if self.tf.has_sinks():
            ts = _timestamp(stamp_ns)
            tf = FrameTransform(
                timestamp=ts,
                parent_frame_id=itf.MOCAP_FRAME_ID,
                child_frame_id=self._frame(itf.BASE_FRAME_ID),
                translation=_vec3(position),
                rotation=_quat(quat_xyzw),
            )
            self.tf.log(FrameTransforms(transforms=[tf]), log_time=int(stamp_ns))

    def add_map(self, kind: str, stamp_ns: int, values: np.ndarray) -> None:
        """One RD (``kind`` "rd") or RA ("ra") map, ``(range bins, columns)`` float32, as the
        DSP published it: the dB image, and on request the raw floats."""
        from foxglove.messages import RawImage

        checked = self._stamp(stamp_ns)
        if checked is None:
            return
        stamp_ns = checked
        values = np.asarray(values)
        if values.ndim != 2 or kind not in MAP_TOPICS:
            return self._fault("bad_maps", f"dropped a {kind!r} map of shape {values.shape}")
        self._new_frame(stamp_ns)
        if self.server is not None:
            self.server.broadcast_time(stamp_ns)
        now = time.monotonic()
        if now - self._rendered_at.get(kind, -math.inf) < self.min_image_period_s:
            return self._count(f"{kind}_images_skipped")  # the view's loss, never the graph's
        self._rendered_at[kind] = now
        ts, frame_id = _timestamp(stamp_ns), self._frame(itf.RADAR_FRAME_ID)
        image = self.images[kind]
        if image.has_sinks():
            rgb, _top = render.map_image(values, kind, dynamic_range_db=self.dynamic_range_db)
            h, w = rgb.shape[:2]
            image.log(
                RawImage(
                    timestamp=ts,
                    frame_id=frame_id,
                    width=w,
                    height=h,
                    encoding="rgb8",
                    step=3 * w,
                    data=rgb.tobytes(),
                ),
                log_time=stamp_ns,
            )
            self._count(f"{kind}_images")
        raw = self.raw[kind]
        if raw.has_sinks():
            m = np.ascontiguousarray(values, dtype="<f4")
            raw.log(
                RawImage(
                    timestamp=ts,
                    frame_id=frame_id,
                    width=m.shape[1],
                    height=m.shape[0],
                    encoding="32FC1",
                    step=4 * m.shape[1],
                    data=m.tobytes(),
                ),
                log_time=stamp_ns,
            )

    def add_detections(self, stamp_ns: int, points: np.ndarray) -> None:
        """CFAR detections, a structured array with float32 fields x, y, z (m, radar_link),
        velocity (m/s), snr (dB)."""
        from foxglove.messages import PackedElementField, PackedElementFieldNumericType, PointCloud

        checked = self._stamp(stamp_ns)
        if checked is None or not self.detections.has_sinks():
            return
        stamp_ns = checked
        names = ("x", "y", "z", "velocity", "snr")
        pts = np.zeros(len(points), dtype=[(n, "<f4") for n in names])
        for n in names:
            pts[n] = points[n]
        fields = [
            PackedElementField(name=n, offset=4 * i, type=PackedElementFieldNumericType.Float32)
            for i, n in enumerate(names)
        ]
        self.detections.log(
            PointCloud(
                timestamp=_timestamp(stamp_ns),
                frame_id=self._frame(itf.RADAR_FRAME_ID),
                point_stride=pts.dtype.itemsize,
                fields=fields,
                data=pts.tobytes(),
            ),
            log_time=int(stamp_ns),
        )

    def add_latent(self, stamp_ns: int, mean: np.ndarray, std: np.ndarray) -> None:
        checked = self._stamp(stamp_ns)
        if checked is None:
            return
        stamp_ns = checked
        self._new_frame(stamp_ns)
        if self.latent.has_sinks():
            self.latent.log({"mean": _floats(mean), "std": _floats(std)}, log_time=int(stamp_ns))

    def add_estimate(self, method: str, task: str, stamp_ns: int, value: float) -> None:
        """One estimate (``method`` "learned" or "classical"; SI units; NaN = none)."""
        checked = self._stamp(stamp_ns)
        if checked is None:
            return
        stamp_ns = checked
        try:
            value = float(value)
        except (TypeError, ValueError):
            return self._fault("bad_estimates", f"dropped a {task} estimate that is no number")
        if (method, task) not in self.scalars:
            return self._fault("bad_estimates", f"no view of {method} {task} estimates")
        self._new_frame(stamp_ns)
        self._log_scalar(method, task, stamp_ns, value)
        slot = self._estimates.setdefault(stamp_ns, {})
        slot[(method, task)] = float(value)
        if len(self._estimates) > 20:  # only the frames still waiting for their marks
            del self._estimates[min(self._estimates)]
        # re-send only what this estimate changes: a map's marks when it completed a finite
        # pair, the 3-D view when it added a slab or a sphere (8 estimates a frame, not 8x all)
        kinds = {
            k for k, pair in MARK_PAIRS.items() if task in pair and _finite(slot, method, pair)
        }
        sphere_or_slab = "ra" in kinds or (task == "distance" and math.isfinite(float(value)))
        self._annotate(stamp_ns, kinds, with_3d=sphere_or_slab)

    def set_metrics(self, values: Mapping[str, str]) -> None:
        """The evaluator's ``/diagnostics`` key/values (running RMSE, median, IQR)."""
        table = [
            {"row": row, "task": task, **stats}
            for row, tasks in evaluator_metrics(dict(values)).items()
            for task, stats in tasks.items()
        ]
        if table and self.metrics.has_sinks():
            self.metrics.log({"table": _finite_or_null(table)}, log_time=self._last_stamp or None)

    def tick(self, scene_period_s: float = 1.0) -> None:
        """Hand out the truth that became known (traces, marks), re-send the scene every
        ``scene_period_s`` (a client that connected late gets it within that time), and count
        the connections the front refused (faults ``refused_*``) or closed because they
        stopped reading (fault ``clients_stalled``)."""
        for key, text in self.front.events() if self.front is not None else []:
            if key.startswith("refused"):
                self._fault(key, text)
            elif key == "stalled":  # closed by the front: it stopped reading
                self._fault("clients_stalled", text)
            else:
                self._count(f"clients_{key}")
        try:
            ready = self.truth.ready()
        except ValueError as exc:  # a scene set_scene let through that the truth cannot use
            self.truth.scene = None
            ready = []
            self._fault("bad_scene", f"no truth in the view for this /scene: {exc}")
        for stamp, values in ready:
            for task, value in values.items():
                self._log_scalar("truth", task, stamp, math.nan if value is None else value)
                self._estimates.setdefault(stamp, {})[("truth", task)] = (
                    math.nan if value is None else value
                )
            self._annotate(stamp, set(MARK_PAIRS), with_3d=True)
        now = time.monotonic()
        if now - self._scene_sent_at >= scene_period_s:
            self._log_scene()

    # --- outputs ---------------------------------------------------------------------------
    def _new_frame(self, stamp_ns: int) -> None:
        self.truth.add_frame(stamp_ns)
        self._last_stamp = max(self._last_stamp, stamp_ns)

    def _log_scalar(self, method: str, task: str, stamp_ns: int, value: float) -> None:
        channel = self.scalars[(method, task)]
        if channel.has_sinks():
            v = float(value)
            channel.log(
                {"value": v if math.isfinite(v) else None, "row": self.rows[method]},
                log_time=stamp_ns,
            )

    def _annotate(self, stamp_ns: int, kinds: set[str], with_3d: bool) -> None:
        """Marks of every method that has estimates of this frame on the map images of
        ``kinds``, and (``with_3d``) the 3-D estimates (target sphere, wall slab) in
        radar_link."""
        if self.config is None:
            return
        slot = self._estimates.get(stamp_ns, {})
        pixel = {"rd": render.rd_pixel, "ra": render.ra_pixel}
        for kind in kinds:
            first, second = MARK_PAIRS[kind]
            points = [
                (method, pixel[kind](slot[(method, first)], slot[(method, second)], self.config))
                for method in METHODS
                if _finite(slot, method, (first, second))
            ]
            channel = self.annotations[kind]
            if points and channel.has_sinks():
                channel.log(_annotations(stamp_ns, points), log_time=stamp_ns)
        if with_3d and self.estimates_3d.has_sinks():
            self.estimates_3d.log(self._estimate_entities(stamp_ns, slot), log_time=stamp_ns)

    def _estimate_entities(self, stamp_ns: int, slot: dict):
        from foxglove.messages import CubePrimitive, SceneEntity, SceneUpdate, SpherePrimitive

        entities = []
        for method in METHODS:
            cubes, spheres = [], []
            d = slot.get((method, "distance"), math.nan)
            if math.isfinite(d):  # a slab across the boresight at the wall distance
                cubes.append(
                    CubePrimitive(
                        pose=_pose((d, 0.0, 0.0)),
                        size=_vec3((0.02, 2.0, 1.0)),
                        color=_colour(method, 0.35),
                    )
                )
            if _finite(slot, method, MARK_PAIRS["ra"]):
                td, ta = (slot[(method, t)] for t in MARK_PAIRS["ra"])
                xyz = (td * math.cos(ta), td * math.sin(ta), 0.0)
                spheres.append(
                    SpherePrimitive(
                        pose=_pose(xyz), size=_vec3((0.2, 0.2, 0.2)), color=_colour(method, 0.9)
                    )
                )
            if cubes or spheres:
                entities.append(
                    SceneEntity(
                        timestamp=_timestamp(stamp_ns),
                        frame_id=self._frame(itf.RADAR_FRAME_ID),
                        id=f"estimate/{method}",
                        cubes=cubes,
                        spheres=spheres,
                    )
                )
        return SceneUpdate(entities=entities)

    def _log_scene(self) -> None:
        from foxglove.messages import (
            CubePrimitive,
            FrameTransform,
            FrameTransforms,
            SceneEntity,
            SceneUpdate,
        )

        if self.scene is None:
            return
        self._scene_sent_at = time.monotonic()
        ts = _timestamp(self._last_stamp)
        if self.scene_channel.has_sinks():
            entities = [
                SceneEntity(
                    timestamp=ts,
                    frame_id=itf.MOCAP_FRAME_ID,
                    id=f"scene/{box.name}",
                    cubes=[
                        CubePrimitive(
                            pose=_pose(box.center, box.quat_xyzw),
                            size=_vec3(box.size),
                            color=_box_colour(box),
                        )
                    ],
                )
                for box in self._boxes
            ]
            self.scene_channel.log(SceneUpdate(entities=entities), log_time=self._last_stamp)
        mount = self.scene["radar_mount"]  # checked by set_scene
        if self.tf.has_sinks():
            tf = FrameTransform(
                timestamp=ts,
                parent_frame_id=self._frame(mount["parent"]),
                child_frame_id=self._frame(mount["child"]),
                translation=_vec3(mount["translation"]),
                rotation=_quat(mount["rotation_xyzw"]),
            )
            self.tf.log(FrameTransforms(transforms=[tf]), log_time=self._last_stamp)


# --- message helpers ---------------------------------------------------------------------------


def _finite(slot: dict, method: str, tasks) -> bool:
    """Whether ``slot`` holds a finite estimate of ``method`` for every one of ``tasks``."""
    return all(math.isfinite(slot.get((method, t), math.nan)) for t in tasks)


def _timestamp(stamp_ns: int):
    from foxglove.messages import Timestamp

    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def _vec3(v):
    from foxglove.messages import Vector3

    return Vector3(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(q):
    from foxglove.messages import Quaternion

    return Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))


def _pose(xyz, quat_xyzw=(0.0, 0.0, 0.0, 1.0)):
    from foxglove.messages import Pose

    return Pose(position=_vec3(xyz), orientation=_quat(quat_xyzw))


def _colour(method: str, alpha: float):
    from foxglove.messages import Color

    r, g, b = COLOURS[method]
    return Color(r=r, g=g, b=b, a=alpha)


def _box_colour(box: Box):
    from foxglove.messages import Color

    if box.kind == "reflector":
        return Color(r=1.0, g=0.8, b=0.0, a=1.0)
    if box.is_task:
        return Color(r=0.55, g=0.55, b=0.6, a=0.6)
    return Color(r=0.4, g=0.4, b=0.42, a=0.25)


def _annotations(stamp_ns: int, points: list):
    from foxglove.messages import (
        CircleAnnotation,
        Color,
        ImageAnnotations,
        Point2,
        TextAnnotation,
    )

    ts = _timestamp(stamp_ns)
    circles, texts = [], []
    for method, (x, y) in points:
        r, g, b = COLOURS[method]
        circles.append(
            CircleAnnotation(
                timestamp=ts,
                position=Point2(x=x, y=y),
                diameter=7.0,
                thickness=2.0,
                outline_color=Color(r=r, g=g, b=b, a=1.0),
                fill_color=Color(r=0.0, g=0.0, b=0.0, a=0.0),
            )
        )
        texts.append(
            TextAnnotation(
                timestamp=ts,
                position=Point2(x=x + 6.0, y=y - 4.0),
                text=method,
                font_size=9.0,
                text_color=Color(r=r, g=g, b=b, a=1.0),
                background_color=Color(r=0.0, g=0.0, b=0.0, a=0.5),
            )
        )
    return ImageAnnotations(circles=circles, texts=texts)


def _floats(values) -> list[float | None]:
    return [float(v) if math.isfinite(float(v)) else None for v in np.asarray(values).ravel()]


def _finite_or_null(table: list[dict]) -> list[dict]:
    return [
        {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in row.items()}
        for row in table
    ]
