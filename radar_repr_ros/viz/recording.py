"""Read back what the view served, from its MCAP recording (``viz_node`` ``record``, or
``radar-repr pipeline --view --record-view FILE``): every message decoded with its channel's
own schema, the way Foxglove decodes it (protobuf from the recorded FileDescriptorSet, JSON as
JSON).  Pure Python (``mcap``, ``protobuf``); no rclpy, no foxglove."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

from ..jsonio import load_json

#: the bytes an MCAP file starts and ends with (the writer adds the trailing one on close)
MCAP_MAGIC = b"\x89MCAP0\r\n"


def recording_complete(path: str | Path) -> bool:
    """True when ``path`` is an MCAP file its writer closed: it starts and ends with
    :data:`MCAP_MAGIC`.  A write that failed part way (a full disk) leaves no closing magic."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
            size = f.seek(0, 2)
            if size < 2 * len(MCAP_MAGIC):
                return False
            f.seek(size - len(MCAP_MAGIC))
            return head == MCAP_MAGIC and f.read() == MCAP_MAGIC
    except OSError:
        return False


def _message_class(schema):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def read_view(
    path: str | Path, topics: set[str] | None = None
) -> dict[str, list[tuple[int, Any]]]:
    """``{topic: [(log_time_ns, message)]}`` in log-time order; protobuf messages as their
    generated classes (fields by name, ``bytes`` for image data), JSON ones as dicts.  ValueError
    for a file that is not an MCAP or a channel of an unknown encoding."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    classes: dict[int, Any] = {}
    try:
        with open(path, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages(
                topics=sorted(topics) if topics else None, log_time_order=True
            ):
                if channel.message_encoding == "json":
                    decoded: Any = load_json(message.data, f"{path}: {channel.topic}", expect=None)
                elif channel.message_encoding == "protobuf" and schema is not None:
                    if schema.id not in classes:
                        classes[schema.id] = _message_class(schema)
                    decoded = classes[schema.id].FromString(message.data)
                else:
                    raise ValueError(
                        f"{path}: channel {channel.topic} has encoding "
                        f"{channel.message_encoding!r}, not json or protobuf"
                    )
                out[channel.topic].append((int(message.log_time), decoded))
    except McapError as exc:
        raise ValueError(f"{path}: not a readable MCAP file: {exc}") from None
    return dict(out)
