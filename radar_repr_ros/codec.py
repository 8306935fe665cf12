"""Message <-> numpy codec shared by the bag layer and the ROS 2 nodes.

Pure numpy: no rclpy and no rosbags import, so the same functions serve rosbags messages
(offline) and rclpy messages (live).  Every helper works on the *fields* of a message
(``height``, ``width``, ``encoding``, ``step``, ``data``), which both libraries expose under
the same names.

ADC cube layout (the topic contract, :mod:`radar_repr_ros.interfaces`)
-------------------------------------
A complex cube of shape ``(C, V, S)`` = (chirps per TX, virtual antennas ``v = tx * num_rx + rx``,
fast-time samples) travels as a ``sensor_msgs/msg/Image`` with encoding ``16SC2``:
``height = C * V`` (chirp-major rows), ``width = S``, ``step = S * 4``, ``is_bigendian = 0`` and
``data`` = little-endian int16 interleaved ``I, Q``.  A 128 x 8 x 256 frame is exactly 1 MiB.

Maps (range-Doppler, range-azimuth, latent) travel as ``32FC1`` images, row-major.

Zero-copy: :func:`adc_image_fields` / :func:`map_image_fields` return ``data`` as a uint8 view
of the (contiguous, little-endian) input, and :func:`adc_from_image_fields` /
:func:`map_from_image_fields` return ``np.frombuffer`` views of the message buffer (read-only
when the buffer is read-only).

The ``*_from_msg`` / :func:`decode_latent` / :func:`fill_image` helpers take any object with
those fields (an rclpy or a rosbags ``sensor_msgs/msg/Image``).  No path goes through Python
lists: decoding is ``np.frombuffer`` on ``msg.data`` and encoding is one memcpy into an
``array.array('B')`` (``radar-repr bench graph`` measures both against a list path).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from radar_repr_ros.interfaces import RANGE_RADIATION_TYPE


class CodecError(ValueError):
    """A message whose fields do not decode into the expected array (one clear sentence)."""


ADC_ENCODING = "16SC2"
MAP_ENCODING = "32FC1"
INT16_MIN = -32768
INT16_MAX = 32767

__all__ = [
    "ADC_ENCODING",
    "MAP_ENCODING",
    "complex_to_int16_iq",
    "count_clipped",
    "int16_iq_to_complex",
    "adc_image_fields",
    "adc_from_image_fields",
    "map_image_fields",
    "map_from_image_fields",
    "stamp_to_sec_nsec",
    "sec_nsec_to_stamp",
    "to_byte_array",
    "CodecError",
    "LATENT_DIM",
    "latent_image_fields",
    "latent_from_image_fields",
    "adc_from_msg",
    "map_from_msg",
    "decode_latent",
    "fill_image",
]


# --- time ----------------------------------------------------------------------------------


def stamp_to_sec_nsec(stamp_ns: int) -> tuple[int, int]:
    """Split a stamp in integer nanoseconds into ``builtin_interfaces/Time`` (sec, nanosec)."""
    stamp_ns = int(stamp_ns)
    if stamp_ns < 0:
        raise ValueError(f"stamps must be non-negative nanoseconds, got {stamp_ns}")
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    if sec > 2**31 - 1:
        raise ValueError(
            f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time (int32 seconds)"
        )
    return sec, nsec


def sec_nsec_to_stamp(sec: int, nanosec: int) -> int:
    """Join ``builtin_interfaces/Time`` (sec, nanosec) into integer nanoseconds."""
    return int(sec) * 1_000_000_000 + int(nanosec)


def to_byte_array(data: Any):
    """``array.array('B')`` copy of a byte buffer, in one memcpy.

    rclpy's (Jazzy) setter for ``uint8[]`` fields copies an ``array.array('B')`` or ``bytes``
    at once but walks a numpy array element by element (two orders of magnitude slower for a
    1 MiB frame: ``radar-repr bench graph`` prints both), so set
    ``msg.data = to_byte_array(fields["data"])``, never the numpy view itself.
    """
    import array

    out = array.array("B")
    out.frombytes(np.ascontiguousarray(_as_byte_array(data)).data)  # the array's memoryview
    return out


# --- ADC cube --------------------------------------------------------------------------------


def _as_float_iq(cube: np.ndarray) -> np.ndarray:
    """View a complex array (..., S) as real (..., S, 2) without copying when possible."""
    cube = np.asarray(cube)
    if not np.iscomplexobj(cube):
        raise ValueError(f"expected a complex ADC cube, got dtype {cube.dtype}")
    if cube.dtype not in (np.complex64, np.complex128):
        cube = cube.astype(np.complex128)
    cube = np.ascontiguousarray(cube)
    real_dtype = np.float32 if cube.dtype == np.complex64 else np.float64
    return cube.view(real_dtype).reshape(cube.shape + (2,))


def count_clipped(cube: np.ndarray) -> int:
    """Number of I or Q values of a complex cube that fall outside int16 after rounding."""
    iq = _as_float_iq(cube)
    return int(np.count_nonzero((iq < INT16_MIN - 0.5) | (iq >= INT16_MAX + 0.5)))


def complex_to_int16_iq(cube: np.ndarray, *, return_clipped: bool = False):
    """Quantize a complex cube ``(C, V, S)`` to int16 I/Q ``(C, V, S, 2)``.

    Values are rounded to the nearest integer (ties to even, ``np.rint``) and clipped to
    ``[-32768, 32767]``.  With ``return_clipped=True`` the result is ``(iq, n_clipped)`` where
    ``n_clipped`` counts the I and Q components that were clipped.  Non-finite values raise
    ``ValueError``.  Works for any leading shape, not only 3-D cubes.
    """
    iq = _as_float_iq(cube)
    if not np.isfinite(iq).all():
        raise ValueError("ADC cube contains NaN or infinite values")
    rounded = np.rint(iq)
    n_clipped = int(np.count_nonzero((rounded < INT16_MIN) | (rounded > INT16_MAX)))
    np.clip(rounded, INT16_MIN, INT16_MAX, out=rounded)
    out = rounded.astype("<i2")
    return (out, n_clipped) if return_clipped else out


def int16_iq_to_complex(iq: np.ndarray) -> np.ndarray:
    """Convert int16 I/Q ``(..., 2)`` to complex64 ``(...)`` (a new, writeable array)."""
    iq = np.asarray(iq)
    if iq.ndim < 1 or iq.shape[-1] != 2:
        raise ValueError(f"expected int16 I/Q with a last axis of length 2, got shape {iq.shape}")
    out = np.empty(iq.shape[:-1], dtype=np.complex64)
    pairs = out.view(np.float32).reshape(iq.shape)
    pairs[...] = iq  # one pass: int16 -> float32 straight into the complex buffer
    return out


def adc_image_fields(iq_int16: np.ndarray) -> dict[str, Any]:
    """``sensor_msgs/msg/Image`` fields for an int16 I/Q cube ``(C, V, S, 2)``.

    Returns ``dict(height=C*V, width=S, encoding='16SC2', is_bigendian=0, step=S*4, data=...)``
    with ``data`` a flat ``np.uint8`` view of the (little-endian, contiguous) samples.
    """
    iq = np.asarray(iq_int16)
    if iq.ndim != 4 or iq.shape[-1] != 2:
        raise ValueError(f"expected int16 I/Q of shape (C, V, S, 2), got shape {iq.shape}")
    if iq.dtype != np.int16:
        raise ValueError(f"expected int16 I/Q samples, got dtype {iq.dtype}")
    iq = np.ascontiguousarray(iq, dtype="<i2")
    c, v, s, _ = iq.shape
    return {
        "height": c * v,
        "width": s,
        "encoding": ADC_ENCODING,
        "is_bigendian": 0,
        "step": s * 4,
        "data": iq.reshape(-1).view(np.uint8),
    }


def _as_byte_array(data: Any) -> np.ndarray:
    """Flat uint8 view of a message ``data`` field (numpy array, bytes, array.array, list)."""
    try:
        if isinstance(data, np.ndarray):
            return (
                data.reshape(-1).view(np.uint8)
                if data.dtype.itemsize == 1
                else data.view(np.uint8).reshape(-1)
            )
        try:
            return np.frombuffer(data, dtype=np.uint8)
        except TypeError:
            return np.asarray(data, dtype=np.uint8).reshape(-1)
    except (
        TypeError,
        ValueError,
        OverflowError,
    ):  # None, str, ragged or out-of-range lists, strided views
        raise CodecError(
            f"image data must be a buffer of bytes, got {type(data).__name__}"
        ) from None


def _size_field(value: Any, name: str, what: str) -> int:
    """A height/width/step/is_bigendian field as a non-negative int, or CodecError (never
    TypeError)."""
    if not isinstance(value, (int, np.integer)) or value < 0:
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:37] + "..."
        raise CodecError(
            f"{what}: {name} must be a non-negative integer, got {shown} ({type(value).__name__})"
        )
    return int(value)


def _rows(
    height: int, width: int, step: int, bytes_per_pixel: int, data: Any, what: str
) -> np.ndarray:
    """(height, width * bytes_per_pixel) uint8 view of an image buffer, honouring row padding."""
    height, width, step = (
        _size_field(v, n, what) for v, n in ((height, "height"), (width, "width"), (step, "step"))
    )
    row_bytes = width * bytes_per_pixel
    if step < row_bytes:
        raise CodecError(
            f"{what}: step {step} is smaller than width {width} x {bytes_per_pixel} bytes"
        )
    buf = _as_byte_array(data)
    if buf.size != height * step:
        raise CodecError(
            f"{what}: data has {buf.size} bytes, expected height {height} x step {step}"
            f" = {height * step}"
        )
    rows = buf.reshape(height, step)
    return rows if step == row_bytes else rows[:, :row_bytes]


def adc_from_image_fields(
    height: int, width: int, encoding: str, step: int, data: Any, config, *, is_bigendian: int = 0
) -> np.ndarray:
    """Decode ``16SC2`` image fields into int16 I/Q ``(C, V, S, 2)``, validated against ``config``.

    Raises :class:`CodecError` (a ``ValueError``) when the encoding, the size or the byte order
    does not match the :class:`~radar_repr_ros.config.radar_config.RadarConfig`.  The result is a
    view of ``data`` when the rows carry no padding.
    """
    c, v, s = config.cube_shape
    if encoding != ADC_ENCODING:
        raise CodecError(f"ADC image has encoding {encoding!r}, expected {ADC_ENCODING!r}")
    if is_bigendian:
        raise CodecError("ADC image is big-endian; only little-endian 16SC2 is supported")
    if height != c * v or width != s:
        raise CodecError(
            f"ADC image is {height} x {width}, but the radar config needs {c * v} x {s}"
            f" ({c} chirps x {v} virtual antennas, {s} samples)"
        )
    rows = _rows(height, width, step, 4, data, "ADC image")
    if not rows.flags.c_contiguous:  # padded rows: one copy
        rows = np.ascontiguousarray(rows)
    return rows.reshape(-1).view("<i2").reshape(c, v, s, 2)


# --- 32FC1 maps -----------------------------------------------------------------------------


def map_image_fields(array2d: np.ndarray) -> dict[str, Any]:
    """``sensor_msgs/msg/Image`` fields (``32FC1``) for a 2-D float array (rows = height)."""
    arr = np.asarray(array2d)
    if arr.ndim != 2:
        raise ValueError(f"expected a 2-D map, got shape {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype="<f4")
    h, w = arr.shape
    return {
        "height": h,
        "width": w,
        "encoding": MAP_ENCODING,
        "is_bigendian": 0,
        "step": w * 4,
        "data": arr.reshape(-1).view(np.uint8),
    }


def map_from_image_fields(
    height: int,
    width: int,
    encoding: str,
    step: int,
    data: Any,
    *,
    is_bigendian: int = 0,
    expected_shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """Decode ``32FC1`` image fields into a float32 array ``(height, width)`` (a view if
    unpadded)."""
    if encoding != MAP_ENCODING:
        raise CodecError(f"map image has encoding {encoding!r}, expected {MAP_ENCODING!r}")
    if is_bigendian:
        raise CodecError("map image is big-endian; only little-endian 32FC1 is supported")
    if expected_shape is not None and (height, width) != tuple(expected_shape):
        raise CodecError(
            f"map image is {height} x {width}, expected {expected_shape[0]} x {expected_shape[1]}"
        )
    rows = _rows(height, width, step, 4, data, "map image")
    if not rows.flags.c_contiguous:
        rows = np.ascontiguousarray(rows)
    return rows.reshape(-1).view("<f4").reshape(height, width)


# --- latent (2 x D image: row 0 mean, row 1 std) --------------------------------------------

LATENT_DIM = 32


def latent_image_fields(mean: np.ndarray, std: np.ndarray) -> dict[str, Any]:
    """``32FC1`` image fields (height 2, width D) for one latent: row 0 ``mean`` (D,), row 1
    ``std`` (D,)."""
    mean = np.asarray(mean, dtype=np.float32).reshape(-1)
    std = np.asarray(std, dtype=np.float32).reshape(-1)
    if mean.shape != std.shape or mean.size == 0:
        raise CodecError(
            "latent mean and std must be equal, non-empty vectors; "
            f"got {mean.shape} and {std.shape}"
        )
    return map_image_fields(np.stack([mean, std]))


def latent_from_image_fields(
    height: int,
    width: int,
    encoding: str,
    step: int,
    data: Any,
    *,
    is_bigendian: int = 0,
    dim: int | None = LATENT_DIM,
) -> tuple[np.ndarray, np.ndarray]:
    """Decode a latent image into ``(mean (D,), std (D,))`` float32 views; ``dim`` None accepts
    any D."""
    if height != 2:
        raise CodecError(f"latent image has {height} rows, expected 2 (mean, std)")
    arr = map_from_image_fields(
        height,
        width,
        encoding,
        step,
        data,
        is_bigendian=is_bigendian,
        expected_shape=None if dim is None else (2, dim),
    )
    return arr[0], arr[1]


def _fields(msg: Any) -> tuple[int, int, str, int, Any, int]:
    what = "image message"
    encoding = msg.encoding
    if not isinstance(encoding, str):
        raise CodecError(f"{what}: encoding must be a string, got {type(encoding).__name__}")
    return (
        _size_field(msg.height, "height", what),
        _size_field(msg.width, "width", what),
        encoding,
        _size_field(msg.step, "step", what),
        msg.data,
        _size_field(getattr(msg, "is_bigendian", 0), "is_bigendian", what),
    )


def adc_from_msg(msg: Any, config) -> np.ndarray:
    """int16 I/Q ``(C, V, S, 2)`` view of an ADC ``Image`` message, validated against ``config``.

    Raises :class:`CodecError` for a wrong encoding, size, dimensions or empty data.
    """
    h, w, enc, step, data, big = _fields(msg)
    return adc_from_image_fields(h, w, enc, step, data, config, is_bigendian=big)


def map_from_msg(msg: Any, expected_shape: tuple[int, int] | None = None) -> np.ndarray:
    """float32 ``(height, width)`` view of a ``32FC1`` map ``Image`` message."""
    h, w, enc, step, data, big = _fields(msg)
    return map_from_image_fields(
        h, w, enc, step, data, is_bigendian=big, expected_shape=expected_shape
    )


def decode_latent(msg: Any, dim: int | None = LATENT_DIM) -> tuple[np.ndarray, np.ndarray]:
    """``(mean (D,), std (D,))`` float32 of a ``/radar/latent`` message (the package's decode
    helper)."""
    h, w, enc, step, data, big = _fields(msg)
    return latent_from_image_fields(h, w, enc, step, data, is_bigendian=big, dim=dim)


def fill_image(msg: Any, fields: dict[str, Any]) -> Any:
    """Copy image ``fields`` (from ``*_image_fields``) into ``msg`` in one memcpy; returns
    ``msg``."""
    msg.height = int(fields["height"])
    msg.width = int(fields["width"])
    msg.encoding = fields["encoding"]
    msg.is_bigendian = int(fields["is_bigendian"])
    msg.step = int(fields["step"])
    msg.data = to_byte_array(fields["data"])
    return msg


# --- PointCloud2 ----------------------------------------------------------------------------

#: numpy dtype -> sensor_msgs/msg/PointField datatype constant
POINTFIELD_TYPES = {
    np.dtype("int8"): 1,
    np.dtype("uint8"): 2,
    np.dtype("int16"): 3,
    np.dtype("uint16"): 4,
    np.dtype("int32"): 5,
    np.dtype("uint32"): 6,
    np.dtype("float32"): 7,
    np.dtype("float64"): 8,
}


def pointcloud_fields(points: np.ndarray) -> dict[str, Any]:
    """``sensor_msgs/msg/PointCloud2`` fields of a 1-D structured array (one point per element).

    ``fields`` is a list of ``(name, offset, datatype, count)``; ``data`` a uint8 view.  An
    unorganized cloud: ``height = 1``, ``width = N``.
    """
    pts = np.ascontiguousarray(points)
    if pts.dtype.names is None or pts.ndim != 1:
        raise CodecError("a point cloud needs a 1-D structured array")
    fields = []
    field_types = pts.dtype.fields
    assert field_types is not None  # a structured dtype (names checked above)
    for name in pts.dtype.names:
        dt, offset = field_types[name][:2]
        base = np.dtype(dt.base).newbyteorder("=")
        if base not in POINTFIELD_TYPES:
            raise CodecError(f"point field {name!r} has dtype {dt}, which PointField cannot carry")
        fields.append((name, int(offset), POINTFIELD_TYPES[base], int(np.prod(dt.shape) or 1)))
    return {
        "height": 1,
        "width": int(pts.shape[0]),
        "fields": fields,
        "is_bigendian": False,
        "point_step": int(pts.dtype.itemsize),
        "row_step": int(pts.dtype.itemsize * pts.shape[0]),
        "data": pts.view(np.uint8).reshape(-1),
        "is_dense": True,
    }


_POINTFIELD_DTYPES: dict[int, Any] = {code: dtype for dtype, code in POINTFIELD_TYPES.items()}


def pointcloud_from_msg(msg: Any) -> np.ndarray:
    """A 1-D structured array of a ``PointCloud2`` message (the inverse of
    :func:`pointcloud_fields`): one field per ``PointField`` of count 1, little-endian.
    Raises :class:`CodecError` for a big-endian cloud, an unknown datatype, a field outside the
    point or data that does not hold ``height * width`` points."""
    if msg.is_bigendian:
        raise CodecError("point cloud is big-endian; only little-endian clouds are supported")
    step = _size_field(msg.point_step, "point_step", "point cloud")
    n = _size_field(msg.height, "height", "point cloud") * _size_field(
        msg.width, "width", "point cloud"
    )
    names, formats, offsets = [], [], []
    for f in msg.fields:
        dtype = _POINTFIELD_DTYPES.get(int(f.datatype))
        if dtype is None or int(f.count) != 1:
            raise CodecError(f"point field {f.name!r}: datatype {f.datatype} x {f.count}")
        if int(f.offset) + dtype.itemsize > step:
            raise CodecError(f"point field {f.name!r} lies outside the {step}-byte point")
        names.append(str(f.name))
        formats.append(dtype.newbyteorder("<"))
        offsets.append(int(f.offset))
    data = _as_byte_array(msg.data)
    if data.size != n * step or (n and step == 0):
        raise CodecError(f"point cloud holds {data.size} bytes, expected {n} x {step}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    return np.frombuffer(data, dtype=dtype, count=n)


# --- estimates (sensor_msgs/Range, geometry_msgs/TwistStamped, geometry_msgs/PointStamped) ----


def fill_estimate(
    task: str,
    msg: Any,
    value: float,
    *,
    max_range_m: float = float("inf"),
    min_range_m: float = 0.0,
    field_of_view_rad: float = 0.0,
) -> Any:
    """Write one task estimate into its message (types of ``interfaces.ESTIMATE_TOPICS``).

    ``distance`` / ``target_distance`` -> ``Range.range`` (m), with ``min_range`` /
    ``max_range`` (m: the range gate and the radar's maximum range), ``field_of_view`` (rad:
    the azimuth arc the estimate searches) and ``radiation_type``
    (``interfaces.RANGE_RADIATION_TYPE``, see there why);
    ``velocity`` -> ``TwistStamped.twist.linear.x`` (m/s, forward along radar_link x);
    ``target_angle`` -> ``PointStamped.point`` = unit bearing ``(cos a, sin a, 0)`` (a in rad).
    NaN (no estimate) travels as NaN.  Returns ``msg``.
    """
    value = float(value)
    if task in ("distance", "target_distance"):
        msg.range = value
        msg.min_range = float(min_range_m)
        msg.max_range = float(max_range_m)
        msg.field_of_view = float(field_of_view_rad)
        msg.radiation_type = RANGE_RADIATION_TYPE
    elif task == "velocity":
        msg.twist.linear.x = value
    elif task == "target_angle":
        msg.point.x, msg.point.y, msg.point.z = float(np.cos(value)), float(np.sin(value)), 0.0
    else:
        raise CodecError(f"unknown task {task!r}")
    return msg


def estimate_from_msg(task: str, msg: Any) -> float:
    """The task estimate (SI, float64) carried by ``msg``: the inverse of :func:`fill_estimate`."""
    if task in ("distance", "target_distance"):
        return float(msg.range)
    if task == "velocity":
        return float(msg.twist.linear.x)
    if task == "target_angle":
        return float(np.arctan2(msg.point.y, msg.point.x))
    raise CodecError(f"unknown task {task!r}")
