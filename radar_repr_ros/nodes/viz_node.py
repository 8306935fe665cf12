"""viz_node: the graph's topics on a Foxglove WebSocket server (``ws://127.0.0.1:8765``).

It reads the maps, detections, latent, both rows of estimates, ``/scene``, ``/radar/config``,
``/mocap/pose`` and the evaluator's ``/diagnostics``, and serves them through
:class:`radar_repr_ros.viz.view.RadarView` (topics: its module docstring).  Open Foxglove,
"Open connection", ``ws://localhost:8765``, and import the layout
``share/radar_repr_ros/foxglove/radar_repr.json``.

It subscribes to the graph's streams only while someone watches (a client subscribed to one of
its channels, or ``record``), so an idle view costs the graph nothing.  Every subscription is
best effort (``qos_profile_sensor_data``), in live and in evaluation mode: a reliable publisher
never waits for the view, so watching cannot slow the graph's dataflow or lose one of its
frames; the view itself drops what it cannot keep up with.  The server binds to localhost;
``host`` beyond loopback needs ``allow_remote: true`` (it has no authentication).  A
handshake whose ``Origin`` or ``Host`` is neither loopback nor ``host`` (nor one of
``allowed_origins``) is refused with 403, one beyond ``max_clients`` with 503 (counters
``refused_*``), and a client that stops reading never holds up the node's shutdown
(:mod:`radar_repr_ros.viz.front`).
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import Image, PointCloud2
from std_msgs.msg import String

from .. import interfaces as itf
from ..codec import CodecError, decode_latent, estimate_from_msg, map_from_msg, pointcloud_from_msg
from ..jsonio import load_json
from ..rows import DEFAULT_KIND, KINDS, ROWS
from ..sim.scene import check_scene_dict
from ..viz import render
from ._ros import (
    ConfigListener,
    Diagnostics,
    EstimatePublishers,
    declare,
    main_loop,
    qos,
    stamp_ns,
    wall_timer,
)

#: the view's subscriptions, best effort: it must never hold a publisher back
VIEW_QOS = itf.SENSOR_DATA
#: at 100 Hz, a deeper queue for the poses (still best effort)
VIEW_POSE_QOS = itf.QosSpec("best_effort", "volatile", 50)


def check_record(path: str) -> None:
    """The ``record`` parameter: empty (no recording) or an MCAP file in a folder that exists
    (ValueError otherwise: the start error names it, not the server)."""
    if path and not Path(path).parent.is_dir():
        raise ValueError(f"the folder of {path} does not exist")


class VizNode(Node):
    """Serves the graph on a Foxglove WebSocket server."""

    def __init__(self, **kwargs) -> None:
        super().__init__("viz_node", **kwargs)
        from ..viz.front import DEFAULT_MAX_CLIENTS, FOXGLOVE_APP_ORIGINS, MAX_CLIENTS
        from ..viz.view import RadarView, check_host

        host = declare(self, "host", "127.0.0.1", "address the server binds to (loopback)")
        allow_remote = declare(
            self,
            "allow_remote",
            False,
            "allow a host beyond loopback: anyone who reaches the port sees every stream",
        )
        port = declare(
            self,
            "port",
            8765,
            "TCP port of the server (0 = any free port)",
            minimum=0,
            maximum=65535,
        )
        model = declare(
            self,
            "model",
            DEFAULT_KIND,
            "which encoder the learned row is (its label)",
            choices=KINDS,
        )
        dynamic_range = declare(
            self,
            "dynamic_range_db",
            render.DEFAULT_DYNAMIC_RANGE_DB,
            "colour scale of the map images: the frame's peak down to this many dB below",
            minimum=1.0,
            maximum=200.0,
        )
        backlog = declare(
            self,
            "backlog",
            256,
            "messages queued per client; a slower client loses the oldest",
            minimum=1,
            maximum=100_000,
        )
        max_rate = declare(
            self,
            "max_image_rate_hz",
            10.0,
            "render each map at most this often (a fast replay: the view skips, the graph not; "
            "0 = every frame)",
            minimum=0.0,
            maximum=1000.0,
        )
        max_clients = declare(
            self,
            "max_clients",
            DEFAULT_MAX_CLIENTS,
            "clients served at a time; one more is refused (HTTP 503)",
            minimum=1,
            maximum=MAX_CLIENTS,
        )
        allowed_origins = declare(
            self,
            "allowed_origins",
            list(FOXGLOVE_APP_ORIGINS),
            "web pages (Origin) allowed to connect besides loopback and host, e.g. the Foxglove"
            " web app; any other Origin is refused (HTTP 403)",
        )
        record = declare(self, "record", "", "also write the served streams to this MCAP file")
        self.record = record
        frame_prefix = declare(self, "frame_prefix", "", "prefix of the drone's frames")
        for name, check in (
            ("host", lambda: check_host(host, allow_remote)),
            ("frame_prefix", lambda: itf.check_frame_prefix(frame_prefix)),
            ("record", lambda: check_record(record)),
        ):
            try:
                check()
            except ValueError as exc:
                raise SystemExit(f"viz_node: parameter {name}: {exc}") from None
        # no input watch: an idle view subscribes to nothing, and that is no fault
        self.diag = Diagnostics(self, flow=("clients_connected",))
        try:
            self.view = RadarView(
                host=host,
                port=port,
                allow_remote=allow_remote,
                name=f"radar_repr_ros{self.get_fully_qualified_name()}",
                frame_prefix=frame_prefix,
                dynamic_range_db=dynamic_range,
                backlog=backlog,
                max_image_rate_hz=max_rate,
                mcap_path=record,
                log=self._on_sdk_log,
                max_clients=max_clients,
                allowed_origins=allowed_origins,
                on_fault=self.diag.fault,
            )
        except (RuntimeError, OSError) as exc:  # e.g. the port is taken
            raise SystemExit(f"viz_node: cannot serve on {host}:{port}: {exc}") from None
        self.view.set_rows(ROWS[model])
        self.diag.extra.update(url=f"ws://{host}:{self.view.port}", watching="no")
        self.config = ConfigListener(self, self.diag, on_config=self.view.set_config)
        self.evaluator_status = f"radar_repr_ros{self._sibling('evaluator_node')}"
        self.create_subscription(
            String,
            itf.node_topic(itf.TOPIC_SCENE),
            self._guarded("scene", self._on_scene),
            qos(itf.LATCHED_READER),
        )
        # The streams are subscribed only while someone watches (a client subscribed to a
        # channel, or the MCAP recording): an idle view takes nothing from the graph.
        self._streams: list = []
        self._reconcile()
        self._watch_timer = wall_timer(self, 0.25, self._reconcile)
        self._tick = wall_timer(self, 0.1, self._guarded("tick", self.view.tick))
        self.get_logger().info(
            f"Foxglove view on ws://{host}:{self.view.port} (Open connection in Foxglove)"
        )

    def _reconcile(self) -> None:
        """Subscribe to the graph's streams when the view gains its first watcher, and drop
        the subscriptions when the last one leaves."""
        watched = self.view.watched()
        if watched and not self._streams:
            self._streams = self._subscribe_streams()
            self.diag.extra["watching"] = "yes"
        elif not watched and self._streams:
            for subscription in self._streams:
                self.destroy_subscription(subscription)
            self._streams = []
            self.diag.extra["watching"] = "no"

    def _guarded(self, what: str, callback):
        """``callback`` that never raises: whatever a message's content makes it raise (a
        value the SDK's types cannot hold, a shape the view did not expect) is the fault
        ``view_errors``, a throttled warning naming ``what``, and the message is dropped; the
        node keeps serving.  The view counts what it recognises itself (``bad_stamps``...)."""

        def guarded(*args):
            try:
                callback(*args)
            except Exception as exc:  # noqa: BLE001 - one message must not end the node
                self.diag.fault("view_errors", f"{what} dropped by the view: {exc!r}")

        return guarded

    def _subscribe_streams(self) -> list:
        view_qos, g = qos(VIEW_QOS), self._guarded

        def sub(msg_type, topic, callback, profile):
            return self.create_subscription(msg_type, topic, g(topic, callback), profile)

        subs = [
            sub(PoseStamped, itf.node_topic(itf.TOPIC_POSE), self._on_pose, qos(VIEW_POSE_QOS)),
            sub(PointCloud2, itf.node_topic(itf.TOPIC_DETECTIONS), self._on_detections, view_qos),
            sub(Image, itf.node_topic(itf.TOPIC_LATENT), self._on_latent, view_qos),
            sub(DiagnosticArray, itf.TOPIC_DIAGNOSTICS, self._on_diagnostics, view_qos),
        ]
        for kind, topic in (("rd", itf.TOPIC_RD), ("ra", itf.TOPIC_RA)):
            subs.append(
                sub(Image, itf.node_topic(topic), lambda m, k=kind: self._on_map(k, m), view_qos)
            )
        for method, prefix in (
            ("learned", itf.LEARNED_PREFIX),
            ("classical", itf.BASELINE_PREFIX),
        ):
            for task, cls in EstimatePublishers.message_types().items():
                subs.append(
                    sub(
                        cls,
                        itf.node_topic(itf.estimate_topic(task, prefix)),
                        lambda m, a=method, t=task: self._on_estimate(a, t, m),
                        view_qos,
                    )
                )
        return subs

    def _on_sdk_log(self, level: int, text: str) -> None:
        """The server's own log: a misbehaving client is a throttled warning and a counter
        (``client_errors``); connections are counted and logged."""
        if level >= logging.WARNING:
            return self.diag.fault("client_errors", f"Foxglove client: {text}")
        if text.startswith("Registered client"):
            self.diag.count("clients_connected")
        self.get_logger().info(f"Foxglove: {text}")

    def _sibling(self, name: str) -> str:
        ns = self.get_namespace().rstrip("/")
        return f"{ns}/{name}"

    def destroy_node(self) -> None:
        # the node first: after a Ctrl-C its /rosout publisher is dead, and the server's own
        # "Shutting down" lines each printed "Failed to publish log message to rosout"
        super().destroy_node()
        try:
            self.view.close()
        except RuntimeError as exc:  # the MCAP recording could not be finished (a full disk)
            self.get_logger().error(f"the recording {self.record} is incomplete: {exc}")

    # --- inputs: decode, hand to the view; a bad message is counted and dropped -----------
    def _on_scene(self, msg: String) -> None:
        try:
            self.view.set_scene(load_json(msg.data, itf.TOPIC_SCENE, check=check_scene_dict))
        except (ValueError, TypeError, AttributeError) as exc:
            self.diag.fault("bad_scene", f"ignoring an invalid /scene: {exc}")

    def _on_pose(self, msg: PoseStamped) -> None:
        p, q = msg.pose.position, msg.pose.orientation
        self.view.add_pose(stamp_ns(msg.header), (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))

    def _on_map(self, kind: str, msg: Image) -> None:
        self.diag.count("seen")
        try:
            values = map_from_msg(msg)
        except CodecError as exc:
            return self.diag.fault("bad_map", f"{kind} map dropped: {exc}")
        self.view.add_map(kind, stamp_ns(msg.header), values)
        self.diag.count("processed")

    def _on_detections(self, msg: PointCloud2) -> None:
        try:
            points = pointcloud_from_msg(msg)
            self.view.add_detections(stamp_ns(msg.header), points)
        except (CodecError, ValueError) as exc:  # ValueError: a field the view needs is absent
            self.diag.fault("bad_detections", f"detections dropped: {exc}")

    def _on_latent(self, msg: Image) -> None:
        try:
            mean, std = decode_latent(msg)
        except CodecError as exc:
            return self.diag.fault("bad_latent", f"latent dropped: {exc}")
        self.view.add_latent(stamp_ns(msg.header), mean, std)

    def _on_estimate(self, method: str, task: str, msg) -> None:
        self.view.add_estimate(method, task, stamp_ns(msg.header), estimate_from_msg(task, msg))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == self.evaluator_status:
                self.view.set_metrics({kv.key: kv.value for kv in status.values})


def main(args=None) -> int:
    return main_loop(VizNode, args)


if __name__ == "__main__":
    sys.exit(main())
