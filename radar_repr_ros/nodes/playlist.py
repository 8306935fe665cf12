"""The replay node's bag sequence (pure, no rclpy): open the bags in order (and again with
``loop``), hand out the latched messages and the time-ordered stream of each as recorded CDR
bytes, and describe each bag for the ``/replay/events`` ``bag_start`` event."""

from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence

from .. import interfaces as itf
from ..codec import sec_nsec_to_stamp

STREAM_TOPICS = (itf.TOPIC_ADC, itf.TOPIC_POSE)


def cdr_header_stamp_ns(raw: bytes) -> int:
    """``header.stamp`` (ns) of a serialized message whose first field is a ``std_msgs/Header``
    (Image, PoseStamped, ...), read from the CDR bytes without deserializing: a 4-byte
    encapsulation header (byte 1: 1 = little endian), then ``int32 sec``, ``uint32 nanosec``."""
    if len(raw) < 12:
        raise ValueError(f"a {len(raw)}-byte message has no header stamp")
    return sec_nsec_to_stamp(*struct.unpack_from("<iI" if raw[1] & 1 else ">iI", raw, 4))


def _frame_id_span(raw: bytes) -> tuple[str, int, int]:
    """(byte order, start, end) of the NUL-terminated ``header.frame_id`` string in a serialized
    message whose first field is a ``std_msgs/Header``: after the encapsulation header (4
    bytes) and the stamp (8), a ``uint32`` length with the NUL, then the bytes."""
    if len(raw) < 16:
        raise ValueError(f"a {len(raw)}-byte message has no header frame_id")
    order = "<" if raw[1] & 1 else ">"
    (length,) = struct.unpack_from(order + "I", raw, 12)
    end = 16 + length
    if length < 1 or end > len(raw):
        raise ValueError(f"header frame_id length {length} overruns the {len(raw)}-byte message")
    return order, 16, end


def cdr_header_frame_id(raw: bytes) -> str:
    """``header.frame_id`` of a serialized message, read from the CDR bytes (see
    :func:`cdr_header_stamp_ns`)."""
    _order, start, end = _frame_id_span(raw)
    return bytes(raw[start : end - 1]).decode()


def with_header_frame_id(raw: bytes, frame_id: str) -> bytes:
    """A serialized message whose first field is a ``std_msgs/Header``, with its
    ``header.frame_id`` replaced, without deserializing the rest (the 1 MiB ADC frames).

    CDR layout after the 4-byte encapsulation header: ``int32 sec``, ``uint32 nanosec``, then
    the string (``uint32`` length with the NUL, the bytes, the NUL), padded to the next 4-byte
    boundary.  Every field that follows it in ``sensor_msgs/Image`` (uint32s, a string, a byte,
    a byte sequence) is aligned to at most 4, so the tail moves unchanged to the new 4-aligned
    offset.  Not for messages with 8-byte fields after the header (PoseStamped's doubles)."""
    order, _start, end = _frame_id_span(raw)
    tail = raw[end + (-(end - 4)) % 4 :]  # the next field, at a 4-aligned offset of the payload
    text = frame_id.encode() + b"\0"
    new_end = 16 + len(text)
    padding = b"\0" * ((-(new_end - 4)) % 4)
    return b"".join((raw[:12], struct.pack(order + "I", len(text)), text, padding, tail))


class BagPlaylist:
    """Bags in order; :meth:`next_bag` opens the next readable one (None at the end).

    A bag that cannot be opened is skipped and reported through ``on_skip(path, error)``; with
    ``loop`` the list starts again, unless no bag of a whole round could be opened.
    """

    def __init__(
        self, bags: Sequence[str], *, loop: bool = False, latched: Sequence[str] = (), on_skip=None
    ) -> None:
        self.bags = [str(b) for b in bags if b]
        self.loop = bool(loop)
        self.latched = tuple(latched)
        self.on_skip = on_skip or (lambda path, exc: None)
        self.index = -1  #: position in ``bags`` of the bag playing
        #: bags opened so far, minus one: the bag's identity in the events and the evaluator's
        #: progress.  Unlike ``index`` it never repeats (a loop) or skips (an unreadable bag)
        self.play = -1
        self.reader = None
        self._failures = 0

    def next_bag(self):
        """Open the next bag; returns its reader, or None when the playlist is over."""
        from ..bag.reader import RadarBagReader

        self.close()
        while self._failures < len(self.bags):
            self.index += 1
            if self.index >= len(self.bags):
                if not self.loop:
                    return None
                self.index = 0
            path = self.bags[self.index]
            try:
                self.reader = RadarBagReader(path)
            except ValueError as exc:
                self._failures += 1
                self.on_skip(path, exc)
                continue
            self._failures = 0
            self.play += 1
            return self.reader
        return None

    def latched_messages(self) -> Iterator[tuple[str, bytes]]:
        """``(topic, cdr bytes)`` of the latched topics the current bag has (config, scene, tf)."""
        have = [t for t in self.latched if t in self.reader.topics]
        for topic, _type, _t, raw in self.reader.iter_raw(have):
            yield topic, bytes(raw)

    def stream(self) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, log time ns, cdr bytes)`` of /radar/adc and /mocap/pose in log-time order."""
        for topic, _type, t_ns, raw in self.reader.iter_raw(STREAM_TOPICS):
            yield topic, int(t_ns), bytes(raw)

    def describe(self) -> dict:
        """The ``bag_start`` event of the current bag (counts, scene, config JSON)."""
        r = self.reader
        return {
            "event": "bag_start",
            "index": self.play,
            "bag_index": self.index,
            "path": self.bags[self.index],
            "frames": r.frame_count,
            "poses": r.topics.get(itf.TOPIC_POSE, ("", 0))[1],
            "scene": r.scene,
            "config": r.config.to_json(),
        }

    def close(self) -> None:
        if self.reader is not None:
            self.reader.close()
            self.reader = None
