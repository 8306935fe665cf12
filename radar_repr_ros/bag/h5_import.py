"""Import the public HDF5 dataset (IDLab "dommel" FilePool layout) into radar bags.

What is inferred about the public format
----------------------------------------
The paper's dataset (thesmartrobot.github.io/datasets) is distributed as a zip of HDF5 files,
one file per recorded sequence, written by the IDLab ``dommel`` library's ``FilePool``.  From
that library's public code we infer, and the importer assumes:

* A sequence is one ``*.h5`` file in a directory (FilePool names them ``1.h5``, ``2.h5``, ...,
  and lists them in sorted order).  ``DIR`` may hold several; ``--sequence NAME`` picks one by
  file name or stem.  A path to a single ``.h5`` file is accepted too.
* Each sensor is one top-level dataset, gzip-compressed, with **time as the first axis**, and
  all sensors of a sequence share that time axis (FilePool indexes every key with the same
  indices).  0-d (scalar) datasets are metadata, not sensors; they are copied into the bag's
  ``/scene`` JSON under ``h5_scalars``, together with the file attributes (``h5_attrs``).
* The key names are unpublished.  Defaults (first match wins): radar ``radar``, ``adc``,
  ``radar_adc``, ``mmwave``, ``iq``; pose ``pose``, ``mocap``, ``mocap_pose``, ``poses``;
  time stamps ``timestamp``, ``timestamps``, ``time``, ``stamp``, ``stamps``, ``t``.  Override with
  ``--keys radar=NAME,pose=NAME,stamp=NAME[,pose_stamp=NAME]``.  ``pose=`` (empty) imports
  without poses; ``stamp=`` (empty) synthesizes stamps at the config's frame rate, which is
  also what happens (with a warning) when no default stamp key exists.
* Radar ADC, for a config of C chirps, V = TX x RX virtual antennas and S samples, per time
  step: complex ``(C, V, S)``; I/Q ``(C, V, S, 2)`` (any integer or float type); complex or I/Q
  with the rows flattened chirp-major ``(C*V, S[, 2])``; or with the antennas split
  ``(C, TX, RX, S[, 2])``.  Values are ADC counts (int16 scale); ``--scale`` multiplies them
  first.  Any other shape is refused rather than guessed (give ``--config`` with the right
  sizes).  Samples are rounded and clipped to int16, and clipped values are counted.
* Pose per time step: ``(7,)`` = position x, y, z (m) then a quaternion, ``xyzw`` by default
  (``--pose-layout wxyz`` for scalar-first); ``(3,)`` = position only (identity orientation);
  or a ``(4, 4)`` homogeneous transform.  Rows with NaN (MOCAP drop-outs) are skipped.
* Stamps: floating point = seconds, integers = nanoseconds (``--stamp-unit`` overrides).  They
  must be non-negative and strictly increasing.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..config.radar_config import RadarConfig
from ..geometry import rotation_matrix_to_quat_xyzw  # noqa: F401 (re-exported)
from .errors import BagError
from .writer import RadarBagWriter

ROLES = ("radar", "pose", "stamp", "pose_stamp")
DEFAULT_KEYS: dict[str, tuple[str, ...]] = {
    "radar": ("radar", "adc", "radar_adc", "mmwave", "iq"),
    "pose": ("pose", "mocap", "mocap_pose", "poses"),
    "stamp": ("timestamp", "timestamps", "time", "stamp", "stamps", "t"),
    "pose_stamp": (),
}
STAMP_UNITS = {"s": 1e9, "ms": 1e6, "us": 1e3, "ns": 1.0}
H5_SUFFIXES = (".h5", ".hdf5")
_MAX_BLOCK_BYTES = 256 * 2**20
_MAX_STAMP_NS = 2**31 * 10**9  # builtin_interfaces/Time holds int32 seconds


def parse_keys(text: str | None) -> dict[str, str]:
    """Parse ``radar=NAME,pose=NAME,stamp=NAME`` into a dict (an empty NAME means "none")."""
    keys: dict[str, str] = {}
    if not text:
        return keys
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        role, sep, name = item.partition("=")
        role = role.strip()
        if not sep:
            raise BagError(f"--keys entry {item!r} is not ROLE=NAME (roles: {', '.join(ROLES)})")
        if role not in ROLES:
            raise BagError(f"--keys role {role!r} is unknown (roles: {', '.join(ROLES)})")
        keys[role] = name.strip()
    return keys


def find_sequences(src: str | Path) -> list[Path]:
    """The HDF5 sequence files of ``src`` (a FilePool directory or one file), sorted."""
    src = Path(src)
    if not src.exists():
        raise BagError(f"{src} does not exist")
    if src.is_file():
        return [src]
    files = sorted(p for p in src.iterdir() if p.is_file() and p.suffix.lower() in H5_SUFFIXES)
    if not files:
        raise BagError(f"{src} holds no .h5 files")
    return files


def select_sequence(src: str | Path, sequence: str | None = None) -> Path:
    """Pick the sequence file: the only one, or the one named ``sequence`` (name or stem)."""
    files = find_sequences(src)
    if sequence is None:
        if len(files) == 1:
            return files[0]
        names = ", ".join(p.stem for p in files[:10]) + (", ..." if len(files) > 10 else "")
        raise BagError(
            f"{src} holds {len(files)} sequences ({names}); choose one with --sequence NAME"
        )
    for p in files:
        if sequence in (p.name, p.stem):
            return p
    raise BagError(
        f"sequence {sequence!r} not found in {src} (available: "
        f"{', '.join(p.stem for p in files[:20])}{', ...' if len(files) > 20 else ''})"
    )


def _datasets(h5) -> dict[str, Any]:
    """All datasets of an open h5py file, by path (top-level names have no slash)."""
    import h5py

    found: dict[str, Any] = {}

    def visit(name, obj):
        if isinstance(obj, h5py.Dataset):
            found[name] = obj

    h5.visititems(visit)
    return found


def _shape_text(d) -> str:
    """A dataset's shape for a message; an ``h5py.Empty`` (null) dataspace has ``shape`` None."""
    return "(empty dataspace)" if d.shape is None else str(tuple(d.shape))


def _available(datasets: Mapping[str, Any]) -> str:
    items = [f"{name} {_shape_text(d)} {d.dtype}" for name, d in sorted(datasets.items())]
    return ", ".join(items) if items else "none"


def _check_array_dataset(d, role: str, name: str, fname: str) -> None:
    """A sensor dataset must have a real dataspace with a time axis and a numeric dtype."""
    if d.shape is None:
        raise BagError(
            f"{fname}: {role} dataset {name!r} has an empty (null) dataspace, so it holds no data;"
            f" name another with --keys {role}=NAME"
        )
    if d.shape == ():
        raise BagError(f"{fname}: {role} dataset {name!r} is a scalar; it needs a time axis first")
    if role != "radar" and not (
        np.issubdtype(d.dtype, np.integer) or np.issubdtype(d.dtype, np.floating)
    ):
        raise BagError(
            f"{fname}: {role} dataset {name!r} has dtype {d.dtype}; expected plain integers or"
            " floats"
            " (a compound or string dtype cannot be read as numbers)"
        )


def _resolve(
    role: str, keys: Mapping[str, str], datasets: Mapping[str, Any], fname: str
) -> str | None:
    """Dataset name for ``role``: explicit key (must exist), '' = none, else the first default."""
    if role in keys:
        name = keys[role]
        if name == "":
            return None
        if name not in datasets:
            raise BagError(
                f"{fname}: no dataset {name!r} for {role}; available: {_available(datasets)}"
            )
        _check_array_dataset(datasets[name], role, name, fname)
        return name
    for name in DEFAULT_KEYS[role]:
        if name in datasets and datasets[name].shape != ():  # scalars are metadata, skipped
            _check_array_dataset(datasets[name], role, name, fname)
            return name
    return None


def radar_layout(shape: tuple[int, ...], dtype: np.dtype, config: RadarConfig) -> str:
    """Name of the unambiguous per-frame layout of a (T, ...) radar dataset, or raise BagError."""
    c, v, s = config.cube_shape
    tx, rx = config.num_tx, config.num_rx
    frame = tuple(shape[1:])
    if np.issubdtype(dtype, np.complexfloating):
        candidates = {
            "complex": (c, v, s),
            "complex_rows": (c * v, s),
            "complex_txrx": (c, tx, rx, s),
        }
    elif np.issubdtype(dtype, np.integer) or np.issubdtype(dtype, np.floating):
        candidates = {"iq": (c, v, s, 2), "iq_rows": (c * v, s, 2), "iq_txrx": (c, tx, rx, s, 2)}
    else:
        raise BagError(
            f"radar dataset has dtype {dtype}, expected complex, integer or float samples"
        )
    matches = [name for name, want in candidates.items() if frame == want]
    if len(shape) < 2 or not matches:
        raise BagError(
            f"radar dataset has shape {tuple(shape)} {dtype}, which does not fit the radar config"
            f" (C={c} chirps, V={v}={tx}x{rx} antennas, S={s} samples): expected (T, C, V, S)"
            " complex, (T, C, V, S, 2) I/Q, (T, C*V, S[, 2]) or (T, C, TX, RX, S[, 2]); pass"
            " --config with the right sizes"
        )
    if len(matches) > 1:  # pragma: no cover - the candidate shapes differ for any valid config
        raise BagError(f"radar dataset shape {tuple(shape)} is ambiguous ({', '.join(matches)})")
    return matches[0]


def _frames_to_writer_input(
    block: np.ndarray, layout: str, config: RadarConfig, scale: float
) -> np.ndarray:
    """(B, ...) block -> complex (B, C, V, S) or int16 (B, C, V, S, 2), as RadarBagWriter
    accepts."""
    b = block.shape[0]
    c, v, s = config.cube_shape
    if layout.startswith("complex"):
        out = block.reshape(b, c, v, s)
        return out * scale if scale != 1.0 else out
    iq = block.reshape(b, c, v, s, 2)
    if iq.dtype == np.int16 and scale == 1.0:
        return iq
    cplx = np.empty((b, c, v, s), dtype=np.complex64 if iq.dtype.itemsize <= 4 else np.complex128)
    real = cplx.view(cplx.real.dtype).reshape(b, c, v, s, 2)
    real[...] = iq
    if scale != 1.0:
        cplx *= scale
    return cplx


def _to_ns(values: np.ndarray, unit: str, what: str, fname: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim == 2 and arr.shape[1] == 1:
        arr = arr[:, 0]
    if arr.ndim != 1:
        raise BagError(f"{fname}: {what} must be one value per time step, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise BagError(f"{fname}: {what} must be numeric, got dtype {arr.dtype}")
    if unit == "auto":
        unit = "ns" if np.issubdtype(arr.dtype, np.integer) else "s"
    if unit not in STAMP_UNITS:
        raise BagError(f"stamp unit {unit!r} is unknown (use auto, {', '.join(STAMP_UNITS)})")
    if np.issubdtype(arr.dtype, np.integer) and unit == "ns":
        if arr.size and int(arr.max()) >= _MAX_STAMP_NS:
            raise BagError(
                f"{fname}: {what} reach {int(arr.max())} ns, beyond ROS time (int32 seconds,"
                f" below {_MAX_STAMP_NS // 10**9} s)"
            )
        ns = arr.astype(np.int64)
    else:
        f = arr.astype(np.float64)
        if not np.isfinite(f).all():
            raise BagError(f"{fname}: {what} contain NaN or infinite values")
        scaled = f * STAMP_UNITS[unit]
        # Range check before the int64 cast: 1e12 s would wrap around and look negative.
        if scaled.size and scaled.max() >= _MAX_STAMP_NS:
            raise BagError(
                f"{fname}: {what} reach {f.max():.6g} {unit}, beyond ROS time (int32 seconds,"
                f" below {_MAX_STAMP_NS // 10**9} s)"
            )
        ns = np.rint(scaled).astype(np.int64)
    if ns.size and ns.min() < 0:
        raise BagError(
            f"{fname}: {what} must be non-negative (got {ns.min()} ns); ROS time starts at 0"
        )
    if ns.size > 1 and np.any(np.diff(ns) <= 0):
        i = int(np.argmax(np.diff(ns) <= 0))
        raise BagError(
            f"{fname}: {what} must be strictly increasing (step {i} -> {i + 1}: {ns[i]} ->"
            f" {ns[i + 1]} ns)"
        )
    return ns


def parse_poses(
    arr: np.ndarray, layout: str, fname: str, key: str
) -> tuple[np.ndarray, np.ndarray]:
    """(T, 7) / (T, 3) / (T, 4, 4) pose array -> positions (T, 3), quaternions xyzw (T, 4)."""
    arr = np.asarray(arr, dtype=np.float64)
    if layout not in ("xyzw", "wxyz"):
        raise BagError(f"pose layout {layout!r} is unknown (use xyzw or wxyz)")
    if arr.ndim == 2 and arr.shape[1] == 7:
        pos = arr[:, :3]
        quat = arr[:, 3:7] if layout == "xyzw" else arr[:, [4, 5, 6, 3]]
    elif arr.ndim == 2 and arr.shape[1] == 3:
        pos = arr
        quat = np.tile([0.0, 0.0, 0.0, 1.0], (arr.shape[0], 1))
    elif arr.ndim == 3 and arr.shape[1:] == (4, 4):
        pos = arr[:, :3, 3]
        quat = np.full((arr.shape[0], 4), np.nan)
        ok = np.isfinite(arr[:, :3, :3]).all(axis=(1, 2))
        if ok.any():
            quat[ok] = rotation_matrix_to_quat_xyzw(arr[ok, :3, :3])
    else:
        raise BagError(
            f"{fname}: pose dataset {key!r} has shape {arr.shape}; expected (T, 7) position +"
            f" quaternion, (T, 3) position or (T, 4, 4) transforms"
        )
    return np.ascontiguousarray(pos), np.ascontiguousarray(quat)


def _json_safe(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray):
        return (
            _json_safe(value.tolist())
            if value.size <= 64
            else f"<array {value.shape} {value.dtype}>"
        )
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


@dataclass
class _Sequence:
    """An open HDF5 sequence: its datasets by path, the ``--keys`` overrides (role -> name) and
    the file name that prefixes every message."""

    fname: str
    datasets: dict[str, Any]
    keys: dict[str, str]

    def resolve(self, role: str) -> str | None:
        return _resolve(role, self.keys, self.datasets, self.fname)


@dataclass
class _Poses:
    """The MOCAP poses to write: stamps (P,) int64 ns, positions (P, 3) m, quaternions xyzw
    (P, 4); the datasets they came from (None: none) and the count of unusable rows skipped."""

    key: str | None = None
    stamp_key: str | None = None
    stamps_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    quats: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    skipped: int = 0


def import_h5(
    src: str | Path,
    out_bag: str | Path,
    *,
    keys: Mapping[str, str] | None = None,
    config: RadarConfig | None = None,
    sequence: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
    stamp_unit: str = "auto",
    pose_layout: str = "xyzw",
    scale: float = 1.0,
    radar_mount: dict | None = None,
) -> dict[str, Any]:
    """Convert one HDF5 sequence (see the module docstring) into a radar bag at ``out_bag``.

    Returns a summary dict: ``file``, ``sequence``, ``keys`` (role -> dataset used), ``layout``,
    ``frames``, ``poses``, ``poses_skipped``, ``clipped_values``, ``warnings`` (list of strings).
    """
    import h5py  # first, so that a missing h5py is reported before any other problem

    config = config if config is not None else RadarConfig()
    keys = _checked_arguments(keys, scale)
    path = select_sequence(src, sequence)
    # fails on an existing output before any reading
    RadarBagWriter(out_bag, config, None, overwrite=overwrite)
    with _open_h5(h5py.File, path) as h5:
        seq = _Sequence(path.name, _datasets(h5), keys)
        radar_key, layout = _radar_dataset(seq, config)
        radar = seq.datasets[radar_key]
        stamp_key, frame_ns, warnings_out = _frame_stamps(seq, radar_key, config, stamp_unit)
        poses = _read_poses(seq, radar_key, frame_ns, stamp_unit, pose_layout)
        if poses.skipped:
            warnings_out.append(
                f"{seq.fname}: skipped {poses.skipped} pose(s) with NaN or zero quaternion"
            )
        warnings_out += _normalized_radar_warning(seq, radar, scale)
        scene = _scene_record(seq, h5, sequence or path.stem, layout, radar_key, stamp_key, poses)
        writer = RadarBagWriter(
            out_bag, config, scene, radar_mount=radar_mount, overwrite=overwrite
        )
        blocks = _radar_blocks(radar, layout, config, scale)
        with writer, _progress_bar(frame_ns.size, path.stem, progress) as bar:
            _write_sequence(writer, bar, seq.fname, blocks, frame_ns, poses)
    return {
        "file": str(path),
        "sequence": scene["name"],
        "bag": str(out_bag),
        "keys": scene["keys"],
        "layout": layout,
        "frames": writer.frames_written,
        "poses": writer.poses_written,
        "poses_skipped": poses.skipped,
        "clipped_values": writer.clipped_values,
        "warnings": warnings_out,
    }


def _checked_arguments(keys: Mapping[str, str] | None, scale: float) -> dict[str, str]:
    """The ``keys`` overrides as a dict, or BagError for an unknown role or an unusable scale."""
    keys = dict(keys or {})
    unknown = sorted(set(keys) - set(ROLES))
    if unknown:
        raise BagError(f"unknown key role(s) {', '.join(unknown)} (roles: {', '.join(ROLES)})")
    if not np.isfinite(scale) or scale == 0:
        raise BagError(f"scale must be a finite non-zero number, got {scale!r}")
    return keys


def _open_h5(h5_file, path: Path):
    """``path`` opened read-only by ``h5_file`` (``h5py.File``), or BagError when it is not a
    readable HDF5 file."""
    try:
        return h5_file(path, "r")
    except OSError as exc:
        raise BagError(f"{path} is not a readable HDF5 file: {exc}") from None


def _radar_dataset(seq: _Sequence, config: RadarConfig) -> tuple[str, str]:
    """(name, :func:`radar_layout`) of the radar dataset, which must hold a time step."""
    radar_key = seq.resolve("radar")
    if radar_key is None:
        raise BagError(
            f"{seq.fname}: no radar dataset found (tried {', '.join(DEFAULT_KEYS['radar'])});"
            f" available: {_available(seq.datasets)}; pass --keys radar=NAME"
        )
    radar = seq.datasets[radar_key]
    layout = radar_layout(radar.shape, radar.dtype, config)
    if int(radar.shape[0]) == 0:
        raise BagError(
            f"{seq.fname}: radar dataset {radar_key!r} has 0 time steps; there is nothing to"
            " import"
        )
    return radar_key, layout


def _frame_stamps(
    seq: _Sequence, radar_key: str, config: RadarConfig, stamp_unit: str
) -> tuple[str | None, np.ndarray, list[str]]:
    """(stamp dataset or None, stamp of every radar time step (T,) int64 ns, warnings): read,
    or synthesized at the config's frame rate when there is no stamp dataset."""
    n = int(seq.datasets[radar_key].shape[0])
    stamp_key = seq.resolve("stamp")
    if stamp_key is None:
        frame_ns = np.rint(np.arange(n) * 1e9 / config.frame_rate_hz).astype(np.int64)
        warnings_out = []
        if "stamp" not in seq.keys:  # not asked for (by stamp=): say so
            warnings_out.append(
                f"{seq.fname}: no time stamp dataset found (tried"
                f" {', '.join(DEFAULT_KEYS['stamp'])}); stamps synthesized at"
                f" {config.frame_rate_hz:g} Hz"
            )
        return None, frame_ns, warnings_out
    what = f"stamps {stamp_key!r}"
    frame_ns = _to_ns(seq.datasets[stamp_key][()], stamp_unit, what, seq.fname)
    if frame_ns.size != n:
        raise BagError(
            f"{seq.fname}: stamps {stamp_key!r} have {frame_ns.size} values but radar"
            f" {radar_key!r} has {n} time steps"
        )
    return stamp_key, frame_ns, []


def _read_poses(
    seq: _Sequence, radar_key: str, frame_ns: np.ndarray, stamp_unit: str, pose_layout: str
) -> _Poses:
    """The usable poses of the pose dataset, stamped by their own dataset or, row for row, by
    the radar's ``frame_ns`` (T,) int64 ns; no poses for ``--keys pose=``."""
    fname, n = seq.fname, frame_ns.size
    pose_key = seq.resolve("pose")
    if pose_key is None:
        if "pose" not in seq.keys:
            raise BagError(
                f"{fname}: no pose dataset found (tried {', '.join(DEFAULT_KEYS['pose'])});"
                f" available: {_available(seq.datasets)}; pass --keys pose=NAME, or pose= for"
                " none"
            )
        return _Poses()
    positions, quats = parse_poses(seq.datasets[pose_key][()], pose_layout, fname, pose_key)
    pose_stamp_key = seq.resolve("pose_stamp")
    if pose_stamp_key is not None:
        what = f"pose stamps {pose_stamp_key!r}"
        pose_ns = _to_ns(seq.datasets[pose_stamp_key][()], stamp_unit, what, fname)
        if pose_ns.size != positions.shape[0]:
            raise BagError(
                f"{fname}: pose stamps {pose_stamp_key!r} have {pose_ns.size} values but"
                f" pose {pose_key!r} has {positions.shape[0]}"
            )
    elif positions.shape[0] == n:
        pose_ns = frame_ns
    else:
        raise BagError(
            f"{fname}: pose {pose_key!r} has {positions.shape[0]} time steps but radar"
            f" {radar_key!r} has {n}; give their own stamps with --keys pose_stamp=NAME"
        )
    good = (
        np.isfinite(positions).all(axis=1)
        & np.isfinite(quats).all(axis=1)
        & (np.linalg.norm(np.nan_to_num(quats), axis=1) > 0)
    )
    skipped = int((~good).sum())
    if skipped:
        pose_ns, positions, quats = pose_ns[good], positions[good], quats[good]
    return _Poses(pose_key, pose_stamp_key, pose_ns, positions, quats, skipped)


def _normalized_radar_warning(seq: _Sequence, radar, scale: float) -> list[str]:
    """A warning when float samples of the first time step look like fractions of full scale."""
    if np.issubdtype(radar.dtype, np.floating) and radar.shape[0] and scale == 1.0:
        peak = float(np.nanmax(np.abs(radar[0])))
        if peak <= 1.0:
            return [
                f"{seq.fname}: radar samples look normalized (|x| <= {peak:.3g}); they quantize"
                " to a few int16 levels; pass --scale 32767 if they are fractions of full scale"
            ]
    return []


def _scene_record(
    seq: _Sequence,
    h5,
    sequence_name: str,
    layout: str,
    radar_key: str,
    stamp_key: str | None,
    poses: _Poses,
) -> dict[str, Any]:
    """The bag's ``/scene`` JSON: provenance, the datasets used and the file's metadata."""
    return {
        "name": sequence_name,
        "source": "import-h5",
        "source_file": seq.fname,
        "keys": {
            "radar": radar_key,
            "pose": poses.key,
            "stamp": stamp_key,
            "pose_stamp": poses.stamp_key,
        },
        "radar_layout": layout,
        "h5_scalars": {
            name: _json_safe(d[()]) for name, d in sorted(seq.datasets.items()) if d.shape == ()
        },
        "h5_attrs": {str(k): _json_safe(v) for k, v in h5.attrs.items()},
    }


def _progress_bar(total: int, stem: str, progress: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        desc=f"import {stem}",
        unit="frame",
        file=sys.stderr,
        disable=not progress,
        leave=False,
    )


def _radar_blocks(radar, layout: str, config: RadarConfig, scale: float):
    """(first time step, frames as :class:`RadarBagWriter` accepts them) per block of time steps
    of the ``radar`` dataset read at once: its HDF5 chunk (16 unchunked), at most
    ``_MAX_BLOCK_BYTES``."""
    frame_bytes = max(1, int(np.prod(radar.shape[1:])) * radar.dtype.itemsize)
    block = radar.chunks[0] if radar.chunks else 16
    block = int(max(1, min(block, _MAX_BLOCK_BYTES // frame_bytes)))
    for start in range(0, int(radar.shape[0]), block):
        yield start, _frames_to_writer_input(radar[start : start + block], layout, config, scale)


def _write_sequence(writer, bar, fname: str, blocks, frame_ns: np.ndarray, poses: _Poses) -> None:
    """Write the radar frames of ``blocks`` (:func:`_radar_blocks`) at ``frame_ns`` (T,) int64
    ns, each preceded by the poses stamped up to it, then the poses after the last frame."""
    pose_ns, positions, quats = poses.stamps_ns, poses.positions, poses.quats
    written_poses = 0
    for start, frames in blocks:
        for j in range(frames.shape[0]):
            stamp = int(frame_ns[start + j])
            upto = int(np.searchsorted(pose_ns, stamp, side="right"))
            if upto > written_poses:
                writer.write_poses(
                    pose_ns[written_poses:upto],
                    positions[written_poses:upto],
                    quats[written_poses:upto],
                )
                written_poses = upto
            try:
                writer.write_frame(stamp, frames[j])
            except ValueError as exc:
                raise BagError(f"{fname}: radar time step {start + j}: {exc}") from None
            bar.update(1)
    if written_poses < pose_ns.size:
        writer.write_poses(
            pose_ns[written_poses:], positions[written_poses:], quats[written_poses:]
        )
