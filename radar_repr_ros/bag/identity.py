"""A recording's identity: the same radar data under another path, a symlink or a copy.

Training, head fitting, fine-tuning and the protocols split recordings into roles (training,
validation, test, report).  A recording given twice, by two paths or as a copy, would put its
own frames on both sides of a split, and the figures would measure memory, not generalisation.
Paths cannot tell: a symlink, a copy and a second simulation of the same seed all have other
paths.  :func:`recording_id` hashes what the models learn from: the serialized ``/radar/adc``
messages (header stamps and I/Q bytes), in log-time order.  File names, ``metadata.yaml`` and
the MCAP container (chunking, compression) do not enter it.

Cost: one streaming read of the ADC messages (SHA-256 runs at about 1 GB/s, faster than the
DSP that follows by orders of magnitude); nothing is held beyond one message.  The result is
memoised per process on the bag's resolved path, file sizes and modification times.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from radar_repr_ros.interfaces import TOPIC_ADC

from .errors import BagError

_MEMO: dict[tuple, str] = {}


def _stat_key(path: Path) -> tuple:
    """The resolved path with the size and mtime of its files: what invalidates the memo."""
    resolved = path.resolve()
    files = sorted(p for p in resolved.rglob("*") if p.is_file()) if resolved.is_dir() else []
    files = files or [resolved]
    return (str(resolved), tuple((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in files))


def recording_id(path: str | os.PathLike) -> str:
    """SHA-256 (hex) of the bag's ``/radar/adc`` messages: each message's length (8 bytes) and
    its CDR bytes, in log-time order.  Two bags have the same id exactly when they hold the same
    radar frames, whatever their paths, names or MCAP chunking.  BagError when the bag cannot
    be read or has no ADC message."""
    from radar_repr_ros.bag.reader import RadarBagReader

    path = Path(path)
    key = _stat_key(path) if path.exists() else None
    if key is not None and key in _MEMO:
        return _MEMO[key]
    digest = hashlib.sha256()
    count = 0
    with RadarBagReader(path) as reader:
        for _topic, _type, _t, raw in reader.iter_raw([TOPIC_ADC]):
            digest.update(len(raw).to_bytes(8, "little"))
            digest.update(raw)
            count += 1
    if count == 0:
        raise BagError(f"bag {path} has no {TOPIC_ADC} message: it holds no recording")
    ident = digest.hexdigest()
    if key is not None:
        _MEMO[key] = ident
    return ident


def repeated_recordings(
    roles: Mapping[str, Sequence[str | os.PathLike]],
) -> list[tuple[str, str, str, str]]:
    """Every input that repeats an earlier one, as ``(role, path, earlier role, earlier path)``;
    ``roles`` maps a role ("training bag", "validation bag", ...) to its paths, in order."""
    seen: dict[str, tuple[str, str]] = {}
    repeats = []
    for role, paths in roles.items():
        for p in paths:
            ident = recording_id(p)
            if ident in seen:
                repeats.append((role, str(p), *seen[ident]))
            else:
                seen[ident] = (role, str(p))
    return repeats


def same_recording_message(role: str, path: str, earlier_role: str, earlier_path: str) -> str:
    """One sentence saying that two inputs are one recording."""
    if role == earlier_role:
        return (
            f"{role}s {earlier_path} and {path} are the same recording (identical {TOPIC_ADC} "
            "messages): give each recording once"
        )
    return (
        f"{role} {path} is the same recording as {earlier_role} {earlier_path} (identical "
        f"{TOPIC_ADC} messages): a recording belongs to one role only"
    )


def check_distinct_recordings(roles: Mapping[str, Sequence[str | os.PathLike]]) -> None:
    """ValueError naming both paths when an input of ``roles`` repeats a recording
    (:func:`recording_id`), within a role or across roles."""
    repeats = repeated_recordings(roles)
    if repeats:
        raise ValueError(same_recording_message(*repeats[0]))
