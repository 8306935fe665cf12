"""Write radar bags: rosbag2 (version 9) directories with one zstd-chunked MCAP file.

Topics (docs/design.md section 2)::

    /radar/adc    sensor_msgs/msg/Image 16SC2   reliable, volatile, keep_last 10
    /radar/config std_msgs/msg/String (JSON)    reliable, transient_local, keep_last 1
    /scene        std_msgs/msg/String (JSON)    reliable, transient_local, keep_last 1 (if given)
    /mocap/pose   geometry_msgs/msg/PoseStamped reliable, volatile, keep_last 100      (if written)
    /tf_static    tf2_msgs/msg/TFMessage        reliable, transient_local, keep_last 1 (if mounted)

``/clock`` is not recorded: the replay node publishes it.  Every message is logged at its own
``header.stamp`` (log time = publish time = stamp), so ``ros2 bag play --clock`` reproduces
the recorded time line.

Compression: MCAP *chunk* compression with zstd (rosbags' ``CompressionMode.STORAGE``), the same
thing rosbag2's MCAP storage plugin does with a ``zstd_*`` storage preset.  metadata.yaml says
``compression_mode: ''`` (no rosbag2 file/message compression), so every MCAP reader, including
``ros2 bag play`` on Jazzy, reads the chunks transparently.  The chunks are zstd level 1 frames
with a content checksum (see :func:`_use_checked_zstd`), so a corrupt chunk is detected on read.
A chunk closes at about 1 MiB of messages, i.e. roughly one full-size ADC frame per chunk.

Ordering: the writer buffers nothing big (the current MCAP chunk closes at about 1 MiB), so
callers should write in non-decreasing stamp order, interleaving poses and frames: a simulator
calls :meth:`RadarBagWriter.write_poses` for the poses up to a frame's stamp, then
:meth:`RadarBagWriter.write_frame`.  Out-of-order writes are accepted (MCAP readers sort by log
time through the chunk index) but cost reader memory and raise a one-time warning.  The latched
topics are written once, at the first stamp written.

Atomicity: the bag is built in a hidden temporary sibling directory and renamed into place
only by a clean :meth:`RadarBagWriter.close`; an exception inside the ``with`` block removes the
temporary directory, so a half-written bag never appears at ``path``.  A process killed outright
(SIGKILL, power loss) cannot clean up: its sibling ``.NAME.XXXX.partial/`` stays, and the next
writer of the same ``path`` removes it (with a warning) when its owner process is gone.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .. import geometry
from ..codec import adc_image_fields, complex_to_int16_iq, stamp_to_sec_nsec
from ..config.radar_config import RadarConfig
from ..interfaces import BAG_TOPIC_SPECS as TOPIC_SPECS  # topic -> (type, depth, transient_local?)

# The topic contract lives in radar_repr_ros.interfaces; re-exported here for the bag layer.
from ..interfaces import (
    MOCAP_FRAME_ID,
    TOPIC_ADC,
    TOPIC_CONFIG,
    TOPIC_POSE,
    TOPIC_SCENE,
    TOPIC_TF_STATIC,
    TYPE_IMAGE,
    TYPE_POSE,
    TYPE_STRING,
    TYPE_TF,
)
from .errors import BagError

FORMAT_VERSION = "1"

_TYPESTORE = None


def typestore():
    """The rosbags type store for ROS 2 Jazzy (created once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore

        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def qos_profile(depth: int, transient_local: bool):
    """A reliable keep-last rosbags ``Qos`` (durations 0 = RMW default, i.e. infinite)."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    zero = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST,
        depth,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL if transient_local else QosDurability.VOLATILE,
        zero,
        zero,
        QosLiveliness.AUTOMATIC,
        zero,
        False,
    )


def json_default(obj: Any) -> Any:
    """``json.dumps`` fallback for numpy values in scene dicts."""
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (set, tuple)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"scene value of type {type(obj).__name__} is not JSON serializable")


def normalize_radar_mount(
    mount: Mapping[str, Any], default_child: str = "radar_link"
) -> dict[str, Any]:
    """Validate a mount dict (:func:`radar_repr_ros.geometry.normalize_radar_mount`); raises
    BagError."""
    try:
        return geometry.normalize_radar_mount(mount, default_child)
    except ValueError as exc:
        raise BagError(str(exc)) from None


PARTIAL_SUFFIX = ".partial"
PARTIAL_OWNER = ".owner"  # file in a partial directory: the writing process id
_STARTED = time.time()  # before this module was imported no partial of this process existed


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True  # exists but belongs to someone else (or cannot tell): keep its partial
    return True


def remove_stale_partials(target: Path) -> list[Path]:
    """Remove the ``.NAME.*.partial`` siblings of ``target`` that interrupted writers left behind.

    A partial directory is stale when it is older than this process and the process that made
    it (its :data:`PARTIAL_OWNER` file) is gone or unknown.  Each removal raises a warning that
    names it; returns the removed paths.
    """
    removed = []
    try:
        candidates = list(target.parent.glob(f".{target.name}.*{PARTIAL_SUFFIX}"))
    except OSError:
        return removed
    for tmp in candidates:
        try:
            if not tmp.is_dir() or tmp.is_symlink() or tmp.stat().st_mtime >= _STARTED:
                continue
            try:
                pid = int((tmp / PARTIAL_OWNER).read_text().split()[0])
            except (OSError, ValueError, IndexError):
                pid = None
            if pid is not None and (pid == os.getpid() or _pid_alive(pid)):
                continue
            shutil.rmtree(tmp)
        except OSError:
            continue
        removed.append(tmp)
        warnings.warn(
            f"removed {tmp}, a partial bag left by an interrupted write of {target}", stacklevel=3
        )
    return removed


ZSTD_LEVEL = 1  # ~3x faster than level 3 and the same ratio on noise-dominated ADC data


def _zstd_module():
    """The zstd module rosbags itself uses (PEP 784 ``compression.zstd`` or its backport)."""
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        from backports import zstd  # rosbags' dependency backports.zstd
    return zstd


def _checked_zstd(data: bytes) -> bytes:
    """zstd frame with a content checksum, so any zstd decoder detects a corrupt chunk."""
    zstd = _zstd_module()
    return zstd.compress(
        data,
        options={
            zstd.CompressionParameter.compression_level: ZSTD_LEVEL,
            zstd.CompressionParameter.checksum_flag: 1,
        },
    )


def _use_checked_zstd(writer) -> None:
    """Make rosbags' MCAP storage compress chunks with :func:`_checked_zstd`.

    rosbags writes MCAP chunk CRCs as 0 ("not computed") and plain zstd frames, so corruption
    inside a chunk would go unnoticed.  Its ``McapWriter`` keeps the chunk compressor in a
    ``compressor`` attribute; swapping it keeps the chunks standard zstd (compression field
    ``zstd``) that every MCAP reader, ``ros2 bag play`` included, decodes and verifies.  If a
    future rosbags drops the attribute we silently keep its default zstd compressor.
    """
    storage = getattr(writer, "storage", None)
    if getattr(storage, "compression", None) != "zstd" or not hasattr(storage, "compressor"):
        return
    try:
        _zstd_module()
    except ImportError:  # pragma: no cover - rosbags itself needs it
        return
    storage.compressor = _checked_zstd


class RadarBagWriter:
    """Write a radar bag (see the module docstring for topics, compression, order, atomicity).

    Use as a context manager::

        with RadarBagWriter("out_bag", config, scene, radar_mount=mount) as bag:
            bag.write_poses(pose_stamps, positions, quats)   # poses up to the frame
            bag.write_frame(stamp_ns, cube)                  # complex (C,V,S) or int16 (C,V,S,2)

    Outside a ``with`` block call :meth:`open` (or just write: the first write opens) and then
    :meth:`close` or :meth:`abort`.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        config: RadarConfig,
        scene: dict | None = None,
        *,
        radar_mount: dict | None = None,
        overwrite: bool = False,
    ) -> None:
        if not isinstance(config, RadarConfig):
            raise TypeError(f"config must be a RadarConfig, got {type(config).__name__}")
        self.path = Path(path)
        # Absolute and normalized ('.', '..', 'bag/..'), so that the temporary sibling really is a
        # sibling of the bag, never a folder inside it.
        self._target = Path(os.path.abspath(self.path))
        self.config = config
        self.overwrite = bool(overwrite)
        self._check_target()
        if scene is not None and not isinstance(scene, Mapping):
            raise BagError(f"scene must be a dict or None, got {type(scene).__name__}")
        self.scene = dict(scene) if scene is not None else None
        try:
            self._scene_json = (
                json.dumps(self.scene, sort_keys=True, default=json_default)
                if self.scene is not None
                else None
            )
        except (TypeError, ValueError) as exc:
            raise BagError(f"scene cannot be stored as JSON: {exc}") from None
        if (
            radar_mount is None
            and self.scene is not None
            and isinstance(self.scene.get("radar_mount"), Mapping)
        ):
            radar_mount = self.scene["radar_mount"]
        self.radar_mount = (
            normalize_radar_mount(radar_mount, config.frame_id)
            if radar_mount is not None
            else None
        )

        self._writer = None
        self._tmp_root: Path | None = None
        self._connections: dict[str, Any] = {}
        self._latched_written = False
        self._closed = False
        self._last_stamp = -1
        self._warned_order = False
        self.frames_written = 0
        self.poses_written = 0
        self.clipped_values = 0  # I/Q components clipped while quantizing complex frames

    # --- lifecycle -----------------------------------------------------------------------
    def _check_target(self) -> None:
        if not (self._target.exists() or self._target.is_symlink()):
            return
        if not self.overwrite:
            raise BagError(
                f"output path {self.path} exists "
                "(pass --overwrite, or overwrite=True, to replace it)"
            )
        cwd = Path(os.path.abspath(os.getcwd()))
        if self._target == cwd or self._target in cwd.parents:
            raise BagError(
                f"refusing to overwrite {self.path}: it holds the current directory; run from"
                " outside it"
            )
        # Overwrite replaces a bag, never an arbitrary directory or file.
        target = self._target
        is_bag = (
            target.is_dir() and not target.is_symlink() and (target / "metadata.yaml").is_file()
        )
        is_empty_dir = target.is_dir() and not target.is_symlink() and not any(target.iterdir())
        if not (is_bag or is_empty_dir):
            raise BagError(f"refusing to overwrite {self.path}: it is not a rosbag2 bag directory")

    def open(self) -> RadarBagWriter:
        """Create the temporary bag directory and the rosbags writer."""
        if self._writer is not None:
            return self
        if self._closed:
            raise BagError(f"bag writer for {self.path} is already closed")
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        self._check_target()
        parent = self._target.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            remove_stale_partials(self._target)
            self._tmp_root = Path(
                tempfile.mkdtemp(
                    prefix=f".{self._target.name}.", suffix=PARTIAL_SUFFIX, dir=parent
                )
            )
            (self._tmp_root / PARTIAL_OWNER).write_text(f"{os.getpid()}\n")
        except OSError as exc:
            if self._tmp_root is not None:
                shutil.rmtree(self._tmp_root, ignore_errors=True)
                self._tmp_root = None
            raise BagError(
                f"cannot create the bag next to {self.path}: {exc.strerror or exc}"
            ) from None
        writer = Writer(
            self._tmp_root / self._target.name, version=9, storage_plugin=StoragePlugin.MCAP
        )
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        writer.set_custom_data("radar_repr_ros.format_version", FORMAT_VERSION)
        try:
            writer.open()
        except Exception:
            shutil.rmtree(self._tmp_root, ignore_errors=True)
            raise
        _use_checked_zstd(writer)
        self._writer = writer
        self._add(TOPIC_CONFIG)
        if self._scene_json is not None:
            self._add(TOPIC_SCENE)
        if self.radar_mount is not None:
            self._add(TOPIC_TF_STATIC)
        self._add(TOPIC_ADC)
        return self

    def _add(self, topic: str):
        msgtype, depth, latched = TOPIC_SPECS[topic]
        conn = self._writer.add_connection(
            topic,
            msgtype,
            typestore=typestore(),
            offered_qos_profiles=[qos_profile(depth, latched)],
        )
        self._connections[topic] = conn
        return conn

    def close(self) -> None:
        """Finish the bag (index, metadata.yaml) and rename it into place."""
        if self._closed:
            return
        if self._writer is None:
            self.open()
        try:
            if not self._latched_written:
                self._write_latched(max(self._last_stamp, 0))
            self._writer.set_custom_data("radar_repr_ros.frames", str(self.frames_written))
            self._writer.set_custom_data("radar_repr_ros.clipped_values", str(self.clipped_values))
            self._writer.close()
            self._writer = None
            built = self._tmp_root / self._target.name
            if self._target.exists() or self._target.is_symlink():
                self._check_target()
                old = self._tmp_root / ".replaced"
                os.rename(self._target, old)
            os.rename(built, self._target)
        except BaseException:
            self.abort()
            raise
        shutil.rmtree(self._tmp_root, ignore_errors=True)
        self._tmp_root = None
        self._closed = True

    def abort(self) -> None:
        """Drop everything written so far; nothing appears at ``path``."""
        if self._writer is not None:
            try:
                self._writer.abort()
            except Exception:  # best effort, the directory goes anyway
                pass
            self._writer = None
        if self._tmp_root is not None:
            shutil.rmtree(self._tmp_root, ignore_errors=True)
            self._tmp_root = None
        self._closed = True

    def __enter__(self) -> RadarBagWriter:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:  # never swallows the exception
        if exc_type is None:
            self.close()
        else:
            self.abort()

    # --- writing -------------------------------------------------------------------------
    def _ensure_open(self) -> None:
        if self._writer is None:
            self.open()

    def _log(self, topic: str, stamp_ns: int, msg: Any, msgtype: str) -> None:
        data = typestore().serialize_cdr(msg, msgtype)
        self._writer.write(self._connections[topic], stamp_ns, data)

    def _stamp(self, stamp_ns: int) -> int:
        """Validate a stamp, write the latched topics before the first message, track order."""
        try:
            stamp = int(stamp_ns)
        except (TypeError, ValueError):
            raise BagError(f"stamp must be integer nanoseconds, got {stamp_ns!r}") from None
        if stamp != stamp_ns:
            raise BagError(f"stamp must be integer nanoseconds, got {stamp_ns!r}")
        stamp_to_sec_nsec(stamp)  # range check
        self._ensure_open()
        if not self._latched_written:
            self._write_latched(stamp)
        if stamp < self._last_stamp and not self._warned_order:
            warnings.warn(
                f"{self.path}: stamps written out of order ({stamp} after {self._last_stamp});"
                " interleave poses and frames in time order",
                stacklevel=3,
            )
            self._warned_order = True
        self._last_stamp = max(self._last_stamp, stamp)
        return stamp

    def _header(self, stamp_ns: int, frame_id: str):
        types = typestore().types
        sec, nsec = stamp_to_sec_nsec(stamp_ns)
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id=frame_id
        )

    def _write_latched(self, stamp_ns: int) -> None:
        types = typestore().types
        self._ensure_open()
        self._latched_written = True
        string = types[TYPE_STRING]
        self._log(TOPIC_CONFIG, stamp_ns, string(data=self.config.to_json()), TYPE_STRING)
        if self._scene_json is not None:
            self._log(TOPIC_SCENE, stamp_ns, string(data=self._scene_json), TYPE_STRING)
        if self.radar_mount is not None:
            m = self.radar_mount
            tfs = types["geometry_msgs/msg/TransformStamped"](
                header=self._header(stamp_ns, m["parent"]),
                child_frame_id=m["child"],
                transform=types["geometry_msgs/msg/Transform"](
                    translation=types["geometry_msgs/msg/Vector3"](*m["translation"]),
                    rotation=types["geometry_msgs/msg/Quaternion"](*m["rotation_xyzw"]),
                ),
            )
            self._log(TOPIC_TF_STATIC, stamp_ns, types[TYPE_TF](transforms=[tfs]), TYPE_TF)

    def write_frame(self, stamp_ns: int, cube: np.ndarray) -> int:
        """Write one ADC frame at ``stamp_ns``; returns the number of I/Q values clipped.

        ``cube`` is complex ``(C, V, S)`` (rounded and clipped to int16) or int16 ``(C, V, S, 2)``
        (written as is); the shape must match the config.
        """
        cube = np.asarray(cube)
        shape = self.config.cube_shape
        if np.iscomplexobj(cube):
            if cube.shape != shape:
                raise BagError(f"ADC cube has shape {cube.shape}, the radar config needs {shape}")
            iq, clipped = complex_to_int16_iq(cube, return_clipped=True)
        elif cube.dtype == np.int16:
            if cube.shape != shape + (2,):
                raise BagError(
                    f"int16 ADC cube has shape {cube.shape}, the radar config needs {shape + (2,)}"
                )
            iq, clipped = cube, 0
        else:
            raise BagError(
                f"ADC cube must be complex (C, V, S) or int16 (C, V, S, 2), got dtype {cube.dtype}"
            )
        stamp = self._stamp(stamp_ns)
        fields = adc_image_fields(iq)
        msg = typestore().types[TYPE_IMAGE](
            header=self._header(stamp, self.config.frame_id), **fields
        )
        self._log(TOPIC_ADC, stamp, msg, TYPE_IMAGE)
        self.frames_written += 1
        self.clipped_values += clipped
        return clipped

    def write_pose(self, stamp_ns: int, position_xyz, quaternion_xyzw) -> None:
        """Write one ``/mocap/pose`` (frame_id ``mocap``) at ``stamp_ns``."""
        self.write_poses(
            [stamp_ns], np.reshape(position_xyz, (1, 3)), np.reshape(quaternion_xyzw, (1, 4))
        )

    def write_poses(self, stamps_ns, positions, quats) -> None:
        """Write N poses: ``stamps_ns`` (N,) int ns, ``positions`` (N, 3) m, ``quats`` (N, 4)
        xyzw."""
        stamps = np.asarray(stamps_ns)
        pos = np.asarray(positions, dtype=np.float64)
        quat = np.asarray(quats, dtype=np.float64)
        n = stamps.shape[0] if stamps.ndim == 1 else -1
        if n < 0 or pos.shape != (n, 3) or quat.shape != (n, 4):
            raise BagError(
                f"poses need stamps (N,), positions (N, 3) and quaternions (N, 4); got"
                f" {stamps.shape}, {pos.shape}, {quat.shape}"
            )
        if n == 0:
            return
        if not (np.isfinite(pos).all() and np.isfinite(quat).all()):
            raise BagError("pose positions and quaternions must be finite")
        if np.any(np.linalg.norm(quat, axis=1) == 0):
            raise BagError("pose quaternions must be non-zero")
        if stamps.dtype.kind not in "iu":
            if not np.all(np.asarray(stamps, dtype=np.float64) % 1 == 0):
                raise BagError("pose stamps must be integer nanoseconds")
            stamps = stamps.astype(np.int64)
        types = typestore().types
        pose_t, point_t, quat_t, msg_t = (
            types["geometry_msgs/msg/Pose"],
            types["geometry_msgs/msg/Point"],
            types["geometry_msgs/msg/Quaternion"],
            types[TYPE_POSE],
        )
        if TOPIC_POSE not in self._connections:
            self._stamp(int(stamps[0]))  # opens the bag and writes the latched topics first
            self._add(TOPIC_POSE)
        for stamp, p, q in zip(stamps.tolist(), pos.tolist(), quat.tolist(), strict=True):
            stamp = self._stamp(stamp)
            msg = msg_t(
                header=self._header(stamp, MOCAP_FRAME_ID),
                pose=pose_t(position=point_t(*p), orientation=quat_t(*q)),
            )
            self._log(TOPIC_POSE, stamp, msg, TYPE_POSE)
        self.poses_written += n
