"""Read radar bags written by :class:`~radar_repr_ros.bag.writer.RadarBagWriter` (or any rosbag2
bag that follows the topic contract of docs/design.md section 2), with rosbags only.

Every failure is a :class:`~radar_repr_ros.bag.errors.BagError` with one clear sentence: missing
path, a directory that is not a bag, a truncated or corrupt MCAP file, a contract topic with the
wrong message type, a missing ``/radar/config``, an ADC image that does not match the config.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ..config.radar_config import RadarConfig
from ..jsonio import JSONInputError, load_json
from ..sim.scene import check_scene_dict
from .codec import adc_from_image_fields, int16_iq_to_complex, sec_nsec_to_stamp
from .errors import BagError
from .writer import (
    TOPIC_ADC,
    TOPIC_CONFIG,
    TOPIC_POSE,
    TOPIC_SCENE,
    TOPIC_SPECS,
    TOPIC_TF_STATIC,
    TYPE_STRING,
    typestore,
)

#: contract topic -> the message type it must carry
EXPECTED_TYPES = {topic: spec[0] for topic, spec in TOPIC_SPECS.items()}


def _reason(exc: BaseException) -> str:
    text = str(exc).strip() or exc.__class__.__name__
    return text.splitlines()[0].rstrip(".")


class RadarBagReader:
    """Read a radar bag directory (or a bare ``.mcap`` file).

    The bag is opened, its topics are type-checked and ``/radar/config`` is parsed in the
    constructor, so a bad bag fails early.  Use as a context manager (or call :meth:`close`).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if not (self.path.exists() or self.path.is_symlink()):
            raise BagError(f"bag {self.path} does not exist")
        if self.path.is_dir():
            if not (self.path / "metadata.yaml").is_file():
                raise BagError(
                    f"{self.path} is not a rosbag2 bag (no metadata.yaml in the directory)"
                )
        elif self.path.suffix != ".mcap":
            raise BagError(
                f"{self.path} is not a rosbag2 bag (expected a bag directory or an .mcap file)"
            )

        from rosbags.rosbag2 import Reader

        self._reader = None
        try:
            reader = Reader(self.path)
            reader.open()
        except Exception as exc:  # rosbags raises ReaderError, OSError, struct/zstd errors ...
            raise BagError(
                f"bag {self.path} is unreadable (truncated or corrupt?): {_reason(exc)}"
            ) from None
        self._reader = reader
        try:
            self._load()
        except BaseException:
            self.close()
            raise

    # --- opening -------------------------------------------------------------------------
    def _load(self) -> None:
        self._index_topics()
        self._check_counts()
        self._config = self._read_config()
        self._scene = self._read_scene()
        self._radar_mount = self._read_radar_mount()

    def _index_topics(self) -> None:
        """Connections and ``(message type, count)`` per topic; one type per topic, counts that
        are non-negative integers, contract topics with their contract type."""
        self._conns: dict[str, list[Any]] = {}
        for conn in self._reader.connections:
            self._conns.setdefault(conn.topic, []).append(conn)
        self._topics: dict[str, tuple[str, int]] = {}
        for topic, conns in self._conns.items():
            types = sorted({c.msgtype for c in conns})
            if len(types) > 1:
                raise BagError(
                    f"bag {self.path}: topic {topic} carries several message types "
                    f"({', '.join(types)})"
                )
            counts = [c.msgcount for c in conns]
            if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in counts):
                raise BagError(
                    f"bag {self.path} is corrupt or was edited: topic {topic} states a message"
                    f" count that is not a non-negative integer ({counts[0]!r})"
                )
            self._topics[topic] = (types[0], sum(counts))
        for topic, expected in EXPECTED_TYPES.items():
            if topic in self._topics and self._topics[topic][0] != expected:
                raise BagError(
                    f"bag {self.path}: topic {topic} has type {self._topics[topic][0]}, "
                    f"expected {expected}"
                )

    def _read_config(self) -> RadarConfig:
        """The bag's one ``/radar/config`` (identical repeats are warned about and allowed)."""
        if self._topics.get(TOPIC_CONFIG, ("", 0))[1] == 0:
            raise BagError(
                f"bag {self.path} has no {TOPIC_CONFIG} message, "
                "so its radar configuration is unknown"
            )
        texts = [
            self.deserialize(raw, TYPE_STRING, TOPIC_CONFIG).data
            for _, _, raw in self._messages([TOPIC_CONFIG])
        ]
        if len(set(texts)) > 1:
            raise BagError(
                f"bag {self.path} has {len(texts)} {TOPIC_CONFIG} messages that differ;"
                " one bag must carry one radar configuration"
            )
        if len(texts) > 1:
            warnings.warn(
                f"bag {self.path} has {len(texts)} identical {TOPIC_CONFIG} messages; "
                "using the first",
                stacklevel=4,  # the caller of RadarBagReader(...)
            )
        try:
            return RadarConfig.from_json(texts[0], source=f"{self.path}: {TOPIC_CONFIG}")
        except ValueError as exc:
            raise BagError(_reason(exc)) from None

    def _read_scene(self) -> dict | None:
        """The ``/scene`` JSON object (bounded, its schema checked:
        :func:`~radar_repr_ros.sim.scene.check_scene_dict`), None without one."""
        if not self._topics.get(TOPIC_SCENE, ("", 0))[1]:
            return None
        try:
            return load_json(
                self._first(TOPIC_SCENE).data,
                f"{self.path}: {TOPIC_SCENE}",
                check=check_scene_dict,
            )
        except JSONInputError as exc:
            raise BagError(str(exc)) from None

    def _read_radar_mount(self) -> dict | None:
        """The radar mounting: the ``/tf_static`` transform of the config's frame (else its first
        transform), else the scene's ``radar_mount``, else None."""
        if self._topics.get(TOPIC_TF_STATIC, ("", 0))[1]:
            transforms = list(self._first(TOPIC_TF_STATIC).transforms)
            if transforms:
                chosen = next(
                    (t for t in transforms if t.child_frame_id == self._config.frame_id),
                    transforms[0],
                )
                tr, rot = chosen.transform.translation, chosen.transform.rotation
                return {
                    "parent": chosen.header.frame_id,
                    "child": chosen.child_frame_id,
                    "translation": [tr.x, tr.y, tr.z],
                    "rotation_xyzw": [rot.x, rot.y, rot.z, rot.w],
                }
        if self._scene is not None and isinstance(self._scene.get("radar_mount"), dict):
            return dict(self._scene["radar_mount"])
        return None

    def _check_counts(self) -> None:
        """Cross-check the message counts every index of the bag states, per topic.

        metadata.yaml (``topics_with_message_count``, ``message_count``, our ``custom_data``
        ``radar_repr_ros.frames``), the MCAP Statistics record and the MCAP chunk indexes each
        say how many messages a topic holds; a corrupt or edited summary makes them disagree, and
        a reader that trusted one of them would silently yield fewer frames.  The agreed counts
        become :attr:`expected_counts`, which every full read compares with what it decoded.
        """
        sources: dict[str, dict[str, int]] = {
            "metadata.yaml": {t: n for t, (_, n) in self._topics.items()},
            **self._mcap_counts(),
        }
        for topic in sorted(set().union(*sources.values())):
            counts = {name: counts.get(topic, 0) for name, counts in sources.items()}
            if len(set(counts.values())) > 1:
                said = ", ".join(f"{n} in {name}" for name, n in counts.items())
                raise BagError(
                    f"bag {self.path} is corrupt or was edited: its indexes disagree on the"
                    f" number of {topic} messages ({said})"
                )
        self._check_summary_fields()
        self._check_writer_frames()
        self.expected_counts = {t: n for t, (_, n) in self._topics.items()}

    def _mcap_counts(self) -> dict[str, dict[str, int]]:
        """Messages per topic in the MCAP Statistics records and in the MCAP chunk indexes (over
        every storage file), each only where every file has it."""
        storages = getattr(self._reader.storage, "storages", None) or [self._reader.storage]
        stats: dict[str, int] = {}
        chunked: dict[str, int] = {}
        have_stats = have_chunks = True
        for storage in storages:
            channels = getattr(storage, "channels", None)
            statistics = getattr(storage, "statistics", None)
            chunks = getattr(storage, "chunks", None)
            if not isinstance(channels, dict):
                have_stats = have_chunks = False
                break
            topic_of = {cid: ch.topic for cid, ch in channels.items()}
            if statistics is None or not hasattr(statistics, "channel_message_counts"):
                have_stats = False
            else:
                for cid, n in statistics.channel_message_counts.items():
                    topic = topic_of.get(cid, f"<channel {cid}>")
                    stats[topic] = stats.get(topic, 0) + int(n)
            if chunks is None:
                have_chunks = False
            else:
                for chunk in chunks:
                    for cid, n in chunk.channel_count.items():
                        topic = topic_of.get(cid, f"<channel {cid}>")
                        chunked[topic] = chunked.get(topic, 0) + int(n)
        sources: dict[str, dict[str, int]] = {}
        if have_stats:
            sources["the MCAP statistics"] = stats
        if have_chunks:
            sources["the MCAP chunk index"] = chunked
        return sources

    def _check_summary_fields(self) -> None:
        """The bag's total message count matches its topics'; its start and end times are
        integer nanoseconds."""
        total = getattr(self._reader, "message_count", None)
        listed = sum(n for _, n in self._topics.values())
        if not isinstance(total, int) or isinstance(total, bool) or total != listed:
            raise BagError(
                f"bag {self.path} is corrupt or was edited: it states {total!r} messages in all"
                f" but {listed} over its topics"
            )
        for name in ("start_time", "end_time"):
            value = getattr(self._reader, name, 0)
            if not isinstance(value, int) or isinstance(value, bool):
                raise BagError(
                    f"bag {self.path} is corrupt or was edited: its {name.replace('_', ' ')} is"
                    f" {value!r}, not integer nanoseconds"
                )

    def _check_writer_frames(self) -> None:
        """The frame count our writer left in metadata.yaml (``radar_repr_ros.frames``), when
        there is one, matches the indexed ADC messages."""
        frames = self.custom_data.get("radar_repr_ros.frames")
        if frames is not None:
            try:
                frames = int(str(frames))
            except ValueError:
                raise BagError(
                    f"bag {self.path} has a non-integer radar_repr_ros.frames ({frames!r})"
                    " in metadata.yaml"
                ) from None
            have = self._topics.get(TOPIC_ADC, ("", 0))[1]
            if frames != have:
                raise BagError(
                    f"bag {self.path} is corrupt or was edited: metadata.yaml says the writer "
                    f"wrote {frames} frames, but {have} {TOPIC_ADC} messages are indexed"
                )

    def _first(self, topic: str):
        for _, _, raw in self._messages([topic]):
            return self.deserialize(raw, self._topics[topic][0], topic)
        raise BagError(f"bag {self.path} has no {topic} message")

    # --- raw access ------------------------------------------------------------------------
    def _messages(self, topics: Iterable[str]) -> Iterator[tuple[Any, int, bytes]]:
        """Raw messages of ``topics`` in log-time order; a read that runs to the end checks that it
        got exactly :attr:`expected_counts` of each topic (no message is ever silently lost)."""
        topics = list(dict.fromkeys(topics))
        conns = [c for t in topics for c in self._conns.get(t, [])]
        if not conns:
            return
        got = dict.fromkeys(topics, 0)
        it = self._reader.messages(connections=conns)
        while True:
            try:
                item = next(it)
            except StopIteration:
                break
            except Exception as exc:  # corrupt chunk, bad record, zstd error ...
                raise BagError(f"bag {self.path} is corrupt: {_reason(exc)}") from None
            got[item[0].topic] = got.get(item[0].topic, 0) + 1
            yield item
        for topic in topics:
            want = self.expected_counts.get(topic, 0)
            if got.get(topic, 0) != want:
                raise BagError(
                    f"bag {self.path} is corrupt: read {got.get(topic, 0)} of the {want} {topic}"
                    " messages its index lists"
                )

    def iter_raw(
        self, topics: Iterable[str] | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """Yield ``(topic, msgtype, log_time_ns, cdr_bytes)`` in log-time order (all topics by
        default).

        The bytes are the serialized CDR message, ready for ``rclpy`` ``publish`` of a
        serialized message (the replay node) or for :meth:`deserialize`.
        """
        selected = list(self._conns) if topics is None else list(topics)
        for conn, stamp, raw in self._messages(selected):
            yield conn.topic, conn.msgtype, int(stamp), raw

    def deserialize(self, raw: bytes, msgtype: str, topic: str = "") -> Any:
        """Deserialize CDR bytes into a rosbags message object."""
        try:
            return typestore().deserialize_cdr(raw, msgtype)
        except Exception as exc:
            where = f" on {topic}" if topic else ""
            raise BagError(
                f"bag {self.path} has a corrupt {msgtype} message{where}: {_reason(exc)}"
            ) from None

    # --- properties ----------------------------------------------------------------------
    @property
    def config(self) -> RadarConfig:
        return self._config

    @property
    def scene(self) -> dict | None:
        return self._scene

    @property
    def radar_mount(self) -> dict | None:
        return self._radar_mount

    @property
    def topics(self) -> dict[str, tuple[str, int]]:
        """topic -> (message type, message count)."""
        return dict(self._topics)

    @property
    def frame_count(self) -> int:
        return self._topics.get(TOPIC_ADC, ("", 0))[1]

    @property
    def message_count(self) -> int:
        return int(self._reader.message_count)

    @property
    def start_ns(self) -> int | None:
        return int(self._reader.start_time) if self.message_count else None

    @property
    def end_ns(self) -> int | None:
        """Log time of the last message (inclusive)."""
        return int(self._reader.end_time) - 1 if self.message_count else None

    @property
    def duration_s(self) -> float:
        """Time from the first to the last message, s."""
        return (self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0

    @property
    def custom_data(self) -> dict[str, str]:
        """metadata.yaml ``custom_data`` (empty for a bare .mcap file)."""
        metadata = getattr(self._reader.storage, "metadata", None)
        return dict(getattr(metadata, "custom", None) or {})

    def qos(self, topic: str) -> list[Any]:
        """The offered QoS profiles (rosbags ``Qos``) recorded for ``topic``."""
        return [q for c in self._conns.get(topic, []) for q in c.ext.offered_qos_profiles]

    def chunk_compression(self) -> list[str]:
        """The MCAP chunk compressions in use (e.g. ``['zstd']``); empty when unknown."""
        storages = getattr(self._reader.storage, "storages", None) or [self._reader.storage]
        found = set()
        for storage in storages:
            for chunk in getattr(storage, "chunks", []) or []:
                found.add(chunk.compression or "none")
        return sorted(found)

    # --- frames and poses ----------------------------------------------------------------
    def iter_frames(self, complex_: bool = True) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(stamp_ns, cube)`` for every ``/radar/adc`` frame, in order.

        ``cube`` is complex64 ``(C, V, S)`` (a new array), or with ``complex_=False`` the int16
        I/Q ``(C, V, S, 2)`` as a read-only zero-copy view of the message.  ``stamp_ns`` is the
        ``header.stamp``.  Each frame is checked against :attr:`config`.
        """
        if TOPIC_ADC not in self._topics:
            raise BagError(f"bag {self.path} has no {TOPIC_ADC} topic")
        msgtype = self._topics[TOPIC_ADC][0]
        for _, _, raw in self._messages([TOPIC_ADC]):
            msg = self.deserialize(raw, msgtype, TOPIC_ADC)
            try:
                iq = adc_from_image_fields(
                    msg.height,
                    msg.width,
                    msg.encoding,
                    msg.step,
                    msg.data,
                    self._config,
                    is_bigendian=msg.is_bigendian,
                )
            except BagError as exc:
                raise BagError(f"bag {self.path}: {exc}") from None
            stamp = sec_nsec_to_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec)
            yield stamp, (int16_iq_to_complex(iq) if complex_ else iq)

    def frame_log_times(self) -> np.ndarray:
        """Log times (ns, int64) of the ``/radar/adc`` messages, without decoding the images."""
        return np.array([t for _, t, _ in self._messages([TOPIC_ADC])], dtype=np.int64)

    def check_frames(self) -> np.ndarray:
        """Deserialize every ``/radar/adc`` message and check its image against the config
        (without converting to complex); return their log times (ns, int64).  Raises
        :class:`BagError` at the first frame that does not decode, or when frames are missing."""
        if TOPIC_ADC not in self._topics:
            return np.zeros(0, np.int64)
        msgtype = self._topics[TOPIC_ADC][0]
        times = []
        for index, (_, stamp, raw) in enumerate(self._messages([TOPIC_ADC])):
            msg = self.deserialize(raw, msgtype, TOPIC_ADC)
            try:
                adc_from_image_fields(
                    msg.height,
                    msg.width,
                    msg.encoding,
                    msg.step,
                    msg.data,
                    self._config,
                    is_bigendian=msg.is_bigendian,
                )
            except BagError as exc:
                raise BagError(f"bag {self.path}: frame {index} does not decode: {exc}") from None
            times.append(int(stamp))
        return np.array(times, dtype=np.int64)

    def read_poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All ``/mocap/pose`` messages: stamps int64 (N,), positions float64 (N, 3), quats xyzw
        (N, 4)."""
        stamps, pos, quat = [], [], []
        if TOPIC_POSE in self._topics:
            msgtype = self._topics[TOPIC_POSE][0]
            for _, _, raw in self._messages([TOPIC_POSE]):
                msg = self.deserialize(raw, msgtype, TOPIC_POSE)
                stamps.append(sec_nsec_to_stamp(msg.header.stamp.sec, msg.header.stamp.nanosec))
                p, q = msg.pose.position, msg.pose.orientation
                pos.append((p.x, p.y, p.z))
                quat.append((q.x, q.y, q.z, q.w))
        return (
            np.array(stamps, dtype=np.int64),
            np.array(pos, dtype=np.float64).reshape(-1, 3),
            np.array(quat, dtype=np.float64).reshape(-1, 4),
        )

    # --- lifecycle -----------------------------------------------------------------------
    def close(self) -> None:
        reader, self._reader = getattr(self, "_reader", None), None
        if reader is not None:
            try:
                reader.close()
            except Exception:  # closing a broken reader must not mask the real error
                pass

    def __enter__(self) -> RadarBagReader:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:  # never swallows the exception
        self.close()


# --- summary for `radar-repr info` ----------------------------------------------------------

_PLANE_KEYS = ("planes", "walls")
_POINT_KEYS = ("points", "point_targets", "reflectors", "targets")


def _count(scene: dict, keys: tuple[str, ...]) -> int | None:
    for key in keys:
        value = scene.get(key)
        if isinstance(value, (list, tuple, dict)):
            return len(value)
    return None


def scene_summary(scene: dict | None) -> dict | None:
    """Name, seed and numbers of planes / point reflectors of a scene dict (None if no scene)."""
    if scene is None:
        return None
    return {
        "name": scene.get("name"),
        "seed": scene.get("seed"),
        "num_planes": _count(scene, _PLANE_KEYS),
        "num_points": _count(scene, _POINT_KEYS),
        "keys": sorted(scene),
    }


def _qos_text(q) -> str:
    reliability, durability = q.reliability.name.lower(), q.durability.name.lower()
    return f"{reliability}, {durability}, {q.history.name.lower()} {q.depth}"


def _size_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def bag_summary(path: str | os.PathLike) -> dict[str, Any]:
    """A JSON-ready description of a bag: topics, timing, radar config + derived values, scene."""
    with RadarBagReader(path) as bag:
        cfg = bag.config
        stamps = bag.check_frames()  # every frame decodes, and none is missing, or BagError
        rate = None
        if stamps.size >= 2 and stamps[-1] > stamps[0]:
            rate = float((stamps.size - 1) / ((stamps[-1] - stamps[0]) / 1e9))
        topics = {
            topic: {"type": msgtype, "count": count, "qos": [_qos_text(q) for q in bag.qos(topic)]}
            for topic, (msgtype, count) in sorted(bag.topics.items())
        }
        return {
            "path": str(bag.path),
            "size_bytes": _size_bytes(bag.path),
            "storage": "mcap",
            "chunk_compression": bag.chunk_compression(),
            "message_count": bag.message_count,
            "start_ns": bag.start_ns,
            "end_ns": bag.end_ns,
            "duration_s": bag.duration_s,
            "frame_count": bag.frame_count,
            "frames_decoded": int(stamps.size),
            "frame_rate_hz": rate,
            "topics": topics,
            "config": cfg.to_dict(),
            "cube_shape": list(cfg.cube_shape),
            "derived": cfg.derived(),
            "scene": scene_summary(bag.scene),
            "radar_mount": bag.radar_mount,
            "custom_data": bag.custom_data,
        }
