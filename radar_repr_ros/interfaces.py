"""The topic contract of the radar_repr_ros graph, as plain data (no rclpy, no rosbags).

The bag writer/reader, the ROS 2 nodes, the launch file and the README all take topic names,
message types, frame ids and QoS from here, so there is one place to change them.

QoS is described by :class:`QosSpec` (plain strings and ints); the nodes turn a spec into an
``rclpy.qos.QoSProfile`` (``radar_repr_ros.nodes._ros.qos``) and the bag writer into a rosbags
``Qos``.  Two families:

* **live** (``evaluation=False``), per REP 2003: the processed streams (maps, detections,
  latents, estimates) are *published* reliable + volatile, keep last 5, and the graph's own
  nodes *subscribe* to them with ``qos_profile_sensor_data`` (best effort, keep last 5): a late
  frame is worth less than the next one.  A reliable publisher matches both a default (reliable)
  subscriber and a sensor-data one, so a user's ``create_subscription(Image, 'radar/latent',
  cb, 10)`` receives.  The 1 MiB ADC frames: published reliable, keep last 2; ``dsp_node``
  subscribes per its ``adc_qos`` parameter, ``reliable`` by default (best effort loses a large
  share of 1 MiB frames between processes, ``radar-repr bench graph`` measures it; a queue of 2
  still never delivers stale frames) or ``sensor_data`` for a best-effort driver.
* **evaluation** (``evaluation=True``): every stream reliable + transient-local, keep last
  :data:`EVAL_DEPTH` (:data:`EVAL_ADC_DEPTH` for the 1 MiB ADC frames), so a subscriber that
  matches late still gets the frames it missed; the replay waits for its subscribers and holds
  back when the evaluator falls more than ``max_lag_frames`` behind, so no frame is lost.

Latched topics (``/radar/config``, ``/scene``, ``/tf_static``) are reliable + transient-local,
depth 1, in both families, so a subscriber that starts late still gets them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

# --- frame ids (REP 103 / REP 105) ------------------------------------------------------------
RADAR_FRAME_ID = "radar_link"  #: x forward (boresight), y left, z up
BASE_FRAME_ID = "base_link"  #: drone body; parent of radar_link on /tf_static
MOCAP_FRAME_ID = "mocap"  #: world frame of /mocap/pose and the scene

# --- message types (ROS 2 names, "pkg/msg/Type") -------------------------------------------------
TYPE_IMAGE = "sensor_msgs/msg/Image"
TYPE_POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
TYPE_RANGE = "sensor_msgs/msg/Range"
TYPE_STRING = "std_msgs/msg/String"
TYPE_POSE = "geometry_msgs/msg/PoseStamped"
TYPE_TWIST = "geometry_msgs/msg/TwistStamped"
TYPE_POINT = "geometry_msgs/msg/PointStamped"
TYPE_TF = "tf2_msgs/msg/TFMessage"
TYPE_CLOCK = "rosgraph_msgs/msg/Clock"
TYPE_DIAGNOSTICS = "diagnostic_msgs/msg/DiagnosticArray"

# --- topics -------------------------------------------------------------------------------------
# The names below are the ones in the root namespace, as bags record them.  The nodes open every
# topic *relative* (:func:`node_topic`: ``radar/adc``, ``radar/latent``, ...), so that
# ``-r __ns:=/drone1`` moves a whole graph to ``/drone1/radar/...``; only :data:`GLOBAL_TOPICS`
# (``/clock``, ``/tf_static``, ``/diagnostics``) stay absolute, as ROS 2 tools expect them.
TOPIC_ADC = "/radar/adc"  #: Image 16SC2, (C*V) x S, one radar frame
TOPIC_CONFIG = "/radar/config"  #: String, RadarConfig JSON (latched)
TOPIC_SCENE = "/scene"  #: String, scene JSON (latched)
TOPIC_POSE = "/mocap/pose"  #: PoseStamped of base_link in mocap, ~100 Hz
TOPIC_TF_STATIC = "/tf_static"  #: TFMessage, radar_link in base_link (latched)
TOPIC_CLOCK = "/clock"  #: Clock, sim time from the replay
TOPIC_DIAGNOSTICS = "/diagnostics"  #: DiagnosticArray, per-node counters
TOPIC_RD = "/radar/range_doppler"  #: Image 32FC1, range bins x Doppler bins
TOPIC_RA = "/radar/range_azimuth"  #: Image 32FC1, range bins x angle bins
TOPIC_DETECTIONS = "/radar/detections"  #: PointCloud2 (CFAR detections, radar_link)
TOPIC_LATENT = "/radar/latent"  #: Image 32FC1, 2 x 32: row 0 mean, row 1 std
TOPIC_REPLAY_EVENTS = (
    "/replay/events"  #: String JSON: bag_start / bag_end / done events of the replay
)
TOPIC_EVAL_PROGRESS = (
    "/evaluator/progress"  #: String JSON: {"ready", "bag", "complete"} (replay flow control)
)

#: the topics every namespace shares (ROS 2 conventions: one clock, one TF tree, one aggregator)
GLOBAL_TOPICS = frozenset({TOPIC_CLOCK, TOPIC_TF_STATIC, TOPIC_DIAGNOSTICS})


def node_topic(topic: str) -> str:
    """The name a node opens ``topic`` under: relative (``/radar/adc`` -> ``radar/adc``, so it
    resolves inside the node's namespace), except the :data:`GLOBAL_TOPICS`."""
    return topic if topic in GLOBAL_TOPICS else topic.lstrip("/")


def resolve_topic(topic: str, namespace: str = "/") -> str:
    """The fully qualified name of ``topic`` for a node in ``namespace`` (``'/drone1'``):
    ``resolve_topic('/radar/adc', '/drone1')`` -> ``/drone1/radar/adc``."""
    name = node_topic(topic)
    if name.startswith("/"):
        return name
    return f"{normalize_namespace(namespace).rstrip('/')}/{name}"


def normalize_namespace(namespace: str) -> str:
    """``''``, ``'/'`` -> ``'/'``; ``'drone1'``, ``'/drone1/'`` -> ``'/drone1'`` (ValueError for
    a name ROS 2 refuses: tokens of letters, digits and ``_``, not starting with a digit)."""
    tokens = [t for t in (namespace or "").strip().split("/") if t]
    for token in tokens:
        if not (token.replace("_", "a").isalnum() and token.isascii()) or token[0].isdigit():
            raise ValueError(
                f"namespace {namespace!r}: each part must be letters, digits or '_', not starting"
                " with a digit (e.g. /drone1)"
            )
    return "/" + "/".join(tokens)


_FRAME_PREFIX = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_/]*")


def check_frame_prefix(prefix: str) -> str:
    """``prefix`` when it is a valid ``frame_prefix`` ('' or e.g. 'drone1/'), else ValueError
    (tf2 frame ids must not start with '/')."""
    if prefix and not _FRAME_PREFIX.fullmatch(prefix):
        raise ValueError(
            "must be letters, digits, '_' and '/', not starting with '/' (e.g. drone1/)"
        )
    return prefix


def frame(frame_id: str, prefix: str = "") -> str:
    """``frame_id`` with a ``frame_prefix`` (``'drone1/'`` + ``radar_link``), as
    robot_state_publisher's ``frame_prefix`` does; the world frame :data:`MOCAP_FRAME_ID` is
    shared and never prefixed."""
    return frame_id if not prefix or frame_id == MOCAP_FRAME_ID else f"{prefix}{frame_id}"


#: estimate name -> (topic suffix, message type); learned under /radar/, classical under
#: /radar/baseline/
ESTIMATE_TOPICS: dict[str, tuple[str, str]] = {
    "distance": ("wall_distance", TYPE_RANGE),  # Range.range, m
    "velocity": ("velocity", TYPE_TWIST),  # twist.linear.x, m/s (forward, radar_link)
    "target_distance": ("target_distance", TYPE_RANGE),  # Range.range, m
    "target_angle": (
        "target_bearing",
        TYPE_POINT,
    ),  # unit vector (cos a, sin a, 0); a = atan2(y, x), rad
}
LEARNED_PREFIX = "/radar"
BASELINE_PREFIX = "/radar/baseline"


def estimate_topic(task: str, prefix: str = LEARNED_PREFIX) -> str:
    """Topic of one estimate, e.g. ``estimate_topic('distance', BASELINE_PREFIX)`` ->
    ``/radar/baseline/wall_distance``."""
    if task not in ESTIMATE_TOPICS:
        raise ValueError(f"unknown task {task!r}; expected one of {', '.join(ESTIMATE_TOPICS)}")
    return f"{prefix.rstrip('/')}/{ESTIMATE_TOPICS[task][0]}"


#: ``sensor_msgs/Range.radiation_type`` of the distance estimates.  The message knows only
#: ULTRASOUND (0) and INFRARED (1); a 77 GHz radar is neither, but like infrared it is an
#: electromagnetic, line-of-sight measurement (no speed-of-sound or acoustic cone semantics),
#: so INFRARED is the closer of the two.  The field of view and the range limits say the rest.
RANGE_RADIATION_TYPE = 1


# --- QoS as plain data ------------------------------------------------------------------------
@dataclass(frozen=True)
class QosSpec:
    """A QoS profile as plain data: ``reliability`` 'reliable'|'best_effort', ``durability``
    'volatile'|'transient_local', ``depth`` (keep-last history)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    depth: int = 10

    @property
    def transient_local(self) -> bool:
        return self.durability == "transient_local"


EVAL_DEPTH = 100  #: 20 s of 5 Hz frames: a stage may lag that far behind without a loss
EVAL_ADC_DEPTH = 30  #: 30 MiB of ADC history in the replay; above its max_lag_frames (20)
LATCHED = QosSpec("reliable", "transient_local", 1)
#: the readers of latched topics keep 10: with a depth of 1, a burst of other messages (forged,
#: or a second publisher) could replace the replay's config in the queue before it is read
LATCHED_READER = QosSpec("reliable", "transient_local", 10)
SENSOR_DATA = QosSpec("best_effort", "volatile", 5)  # = rclpy.qos.qos_profile_sensor_data
#: the live publishers of processed streams: matched by default and sensor-data subscribers
PUBLISHED_LIVE = QosSpec("reliable", "volatile", 5)
ADC_LIVE = QosSpec("reliable", "volatile", 2)
#: ``adc_qos`` parameter values of the nodes that subscribe to the ADC frames
ADC_QOS_CHOICES = ("reliable", "sensor_data")
ROLES = ("publisher", "subscriber")
RELIABLE_EVAL = QosSpec("reliable", "transient_local", EVAL_DEPTH)
EVENTS = QosSpec("reliable", "transient_local", 100)
POSE_LIVE = QosSpec("reliable", "volatile", 100)
DIAGNOSTICS = QosSpec("reliable", "volatile", 10)
CLOCK = QosSpec("best_effort", "volatile", 1)

#: how a bag records each topic: topic -> (message type, history depth, transient_local?)
BAG_TOPIC_SPECS: dict[str, tuple[str, int, bool]] = {
    TOPIC_ADC: (TYPE_IMAGE, 10, False),
    TOPIC_CONFIG: (TYPE_STRING, 1, True),
    TOPIC_SCENE: (TYPE_STRING, 1, True),
    TOPIC_POSE: (TYPE_POSE, 100, False),
    TOPIC_TF_STATIC: (TYPE_TF, 1, True),
}

LATCHED_TOPICS = frozenset({TOPIC_CONFIG, TOPIC_SCENE, TOPIC_TF_STATIC})


def stream_qos(topic: str, evaluation: bool, *, role: str, adc_qos: str = "reliable") -> QosSpec:
    """The QoS of ``topic`` for a ``role`` ("publisher" or "subscriber") in live
    (``evaluation=False``) or evaluation mode; ``adc_qos`` ("reliable" or "sensor_data") is the
    subscriber side of the ADC frames in live mode."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    if adc_qos not in ADC_QOS_CHOICES:
        raise ValueError(f"adc_qos must be one of {ADC_QOS_CHOICES}, got {adc_qos!r}")
    if topic in LATCHED_TOPICS:
        return LATCHED
    if topic == TOPIC_CLOCK:
        return CLOCK
    if topic == TOPIC_DIAGNOSTICS:
        return DIAGNOSTICS
    if topic in (TOPIC_REPLAY_EVENTS, TOPIC_EVAL_PROGRESS):
        return EVENTS
    if evaluation:
        if topic == TOPIC_ADC:
            return QosSpec("reliable", "transient_local", EVAL_ADC_DEPTH)
        if topic == TOPIC_POSE:  # ~100 Hz: 10 s of history (small messages)
            return QosSpec("reliable", "transient_local", 1000)
        return RELIABLE_EVAL
    if topic == TOPIC_POSE:
        return POSE_LIVE
    if topic == TOPIC_ADC:
        # 1 MiB frames travel in ~16 fragments: best effort loses a share of them between
        # processes (radar-repr bench graph), so reliable by default, with a short queue (no
        # stale frames); a best-effort driver needs adc_qos=sensor_data on the subscriber
        if role == "subscriber" and adc_qos == "sensor_data":
            return SENSOR_DATA
        return ADC_LIVE
    return PUBLISHED_LIVE if role == "publisher" else SENSOR_DATA


#: every topic of the contract -> message type (for the README table and the launch test)
TOPIC_TYPES: dict[str, str] = {
    TOPIC_ADC: TYPE_IMAGE,
    TOPIC_CONFIG: TYPE_STRING,
    TOPIC_SCENE: TYPE_STRING,
    TOPIC_POSE: TYPE_POSE,
    TOPIC_TF_STATIC: TYPE_TF,
    TOPIC_CLOCK: TYPE_CLOCK,
    TOPIC_DIAGNOSTICS: TYPE_DIAGNOSTICS,
    TOPIC_RD: TYPE_IMAGE,
    TOPIC_RA: TYPE_IMAGE,
    TOPIC_DETECTIONS: TYPE_POINTCLOUD2,
    TOPIC_LATENT: TYPE_IMAGE,
    TOPIC_REPLAY_EVENTS: TYPE_STRING,
    TOPIC_EVAL_PROGRESS: TYPE_STRING,
    **{
        estimate_topic(t, p): spec[1]
        for t, spec in ESTIMATE_TOPICS.items()
        for p in (LEARNED_PREFIX, BASELINE_PREFIX)
    },
}
