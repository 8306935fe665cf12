"""HDF5 sequences in the dommel FilePool layout (for ``import-h5``)."""

from __future__ import annotations

import h5py
import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

CFG = RadarConfig(num_chirps=8, num_samples=32)
#: frames of :func:`sequence_data`
T = 4


def sequence_data(seed=0):
    """(radar (T, C, V, S) complex64 with one clipping value, pose (T, 7) xyz + xyzw, t (T,) s)."""
    rng = np.random.default_rng(seed)
    shape = (T,) + CFG.cube_shape
    radar = ((rng.normal(size=shape) + 1j * rng.normal(size=shape)) * 3000).astype(np.complex64)
    radar[1, 0, 0, 0] = 50000 + 0j  # clips
    t = 12.5 + 0.2 * np.arange(T)  # seconds
    yaw = 0.1 * np.arange(T)
    pose = np.column_stack(
        [
            np.arange(T) * 0.1,
            np.ones(T),
            np.full(T, 1.5),
            np.zeros(T),
            np.zeros(T),
            np.sin(yaw / 2),
            np.cos(yaw / 2),
        ]
    )
    return radar, pose, t


def write_h5(path, datasets, attrs=None):
    """dommel FilePool style: one gzip dataset per key, time first; scalars for metadata."""
    with h5py.File(path, "w") as f:
        for key, value in datasets.items():
            value = np.asarray(value)
            if value.shape == ():
                f.create_dataset(key, data=value)
            else:
                f.create_dataset(key, data=value, compression="gzip", compression_opts=9)
        for k, v in (attrs or {}).items():
            f.attrs[k] = v


def quantized(cube):
    """The int16 I/Q (..., 2) that the importer writes for a complex ``cube``."""
    iq = np.stack([cube.real, cube.imag], -1)
    return np.clip(np.rint(iq), -32768, 32767).astype(np.int16)
