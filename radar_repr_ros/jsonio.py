"""The one bounded JSON reader for every JSON the package accepts (bag topics, live topics,
files): a size limit checked before parsing, a nesting-depth limit checked without recursion,
an optional schema check, and one error type naming the source.

Python's :func:`json.loads` recurses once per nesting level and raises ``RecursionError`` (not a
``ValueError``) on a document nested a few thousand levels deep, so the depth is measured first
by a linear scan of the brackets outside strings.  Pure Python, no ROS.

Usage::

    scene = load_json(msg.data, "/scene", check=check_scene_dict)      # topic
    cfg = load_json(text, f"{bag}: /radar/config", check=RadarConfig.from_dict)
    meta = load_json_file(root / "meta.json")                          # file: size before read
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

__all__ = [
    "JSONInputError",
    "MAX_JSON_BYTES",
    "MAX_JSON_DEPTH",
    "json_depth",
    "load_json",
    "load_json_file",
]

#: the largest JSON document read, bytes (the largest simulated scene is under 100 kB)
MAX_JSON_BYTES = 4 * 1024 * 1024
#: the deepest nesting read (the package's own documents nest at most 6 levels)
MAX_JSON_DEPTH = 64

T = TypeVar("T")

#: every character but a quote or a bracket (a run of them is one match: linear, no backtracking)
_NOT_QUOTE_OR_BRACKET = re.compile(r'[^"\[\]{}]+')


class JSONInputError(ValueError):
    """A JSON input that is too large, too deeply nested, not JSON, or not of the schema its
    consumer reads; the message (one sentence) starts with the source (a file, a topic, or a bag
    path and topic)."""


def json_depth(text: str) -> int:
    """Deepest bracket nesting of ``text`` outside JSON strings, without recursion.

    Linear in ``len(text)`` with no regex backtracking (a forged text of escaped quotes once
    made a string regex quadratic: 80 kB took 35 s): escaped backslashes (``\\\\``), then
    escaped quotes (``\\"``) are cut out by :meth:`str.replace`, every character but quotes
    and brackets by one character-class regex, and numpy counts what is left: a bracket after
    an even number of quotes is outside a string.  For text that is not valid JSON the result
    bounds the depth that :func:`json.loads` reaches before it fails (up to its first error the
    text is valid JSON, where a backslash only appears inside a string).
    """
    kept = _NOT_QUOTE_OR_BRACKET.sub("", text.replace("\\\\", "").replace('\\"', ""))
    chars = np.frombuffer(kept.encode("ascii"), dtype=np.uint8)
    if chars.size == 0:
        return 0
    quote = chars == ord('"')
    outside = (np.cumsum(quote, dtype=np.int64) & 1) == 0
    step = np.where((chars == ord("[")) | (chars == ord("{")), 1, -1)
    return int(np.cumsum(np.where(outside & ~quote, step, 0), dtype=np.int64).max(initial=0))


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip() or exc.__class__.__name__
    return text.splitlines()[0].rstrip(".")


def load_json(
    data: str | bytes | bytearray | memoryview,
    source: str,
    *,
    check: Callable[[Any], T] | None = None,
    expect: type | tuple[type, ...] | None = dict,
    max_bytes: int = MAX_JSON_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
) -> Any:
    """Parse ``data`` (str, or UTF-8 bytes) as JSON from ``source`` within the bounds.

    ``expect``: the type the top level must have (default a JSON object; None: any).
    ``check``: the consumer's schema, called with the parsed value; its ``ValueError`` or
    ``TypeError`` becomes a :class:`JSONInputError`, and its return value is returned (so a
    ``from_dict`` constructor can be the check).  Raises :class:`JSONInputError` naming
    ``source`` for every failure; never ``RecursionError``.
    """
    size = len(data)  # characters of a str (each at least one byte), else bytes
    if size > max_bytes:
        unit = "characters" if isinstance(data, str) else "bytes"
        raise JSONInputError(f"{source}: JSON of {size} {unit}, over the {max_bytes}-byte limit")
    if isinstance(data, str):
        text = data
    else:
        try:
            text = bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise JSONInputError(f"{source}: not UTF-8 text ({exc.reason})") from None
    depth = json_depth(text)
    if depth > max_depth:
        raise JSONInputError(
            f"{source}: JSON nested {depth} levels deep, over the {max_depth}-level limit"
        )
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise JSONInputError(
            f"{source}: not valid JSON ({exc.msg}: line {exc.lineno} column {exc.colno})"
        ) from None
    except ValueError as exc:  # e.g. an integer over Python's 4300-digit conversion limit
        raise JSONInputError(f"{source}: not valid JSON ({_first_line(exc)})") from None
    if expect is not None and not isinstance(value, expect):
        names = (expect,) if isinstance(expect, type) else expect
        wanted = " or ".join(_JSON_NAMES.get(t, t.__name__) for t in names)
        got = _JSON_NAMES.get(type(value), type(value).__name__)
        raise JSONInputError(f"{source}: expected a JSON {wanted}, got a JSON {got}")
    if check is None:
        return value
    try:
        return check(value)
    except JSONInputError:
        raise
    except (ValueError, TypeError, KeyError) as exc:
        reason = f"missing key {exc}" if isinstance(exc, KeyError) else _first_line(exc)
        raise JSONInputError(f"{source}: {reason}") from None


_JSON_NAMES = {
    dict: "object",
    list: "array",
    str: "string",
    int: "number",
    float: "number",
    bool: "boolean",
    type(None): "null",
}


def load_json_file(
    path: str | os.PathLike,
    source: str | None = None,
    *,
    check: Callable[[Any], T] | None = None,
    expect: type | tuple[type, ...] | None = dict,
    max_bytes: int = MAX_JSON_BYTES,
    max_depth: int = MAX_JSON_DEPTH,
) -> Any:
    """:func:`load_json` of the file at ``path`` (``source`` defaults to the path); its size is
    checked before it is read.  ``OSError`` of an unreadable file propagates."""
    path = Path(path)
    source = str(path) if source is None else source
    size = path.stat().st_size
    if size > max_bytes:
        raise JSONInputError(f"{source}: JSON of {size} bytes, over the {max_bytes}-byte limit")
    with open(path, "rb") as fh:
        data = fh.read(max_bytes + 1)  # a file that grew since stat is still bounded
    return load_json(
        data, source, check=check, expect=expect, max_bytes=max_bytes, max_depth=max_depth
    )
