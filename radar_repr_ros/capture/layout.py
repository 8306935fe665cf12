"""DCA1000EVM raw frame bytes <-> the package's int16 I/Q cube (pure numpy).

The package's raw layout (:mod:`radar_repr_ros.codec`) is int16 I/Q of shape ``(C, V, S, 2)``:
chirp loop ``m`` (per TX), virtual antenna ``v = tx * num_rx + rx``, fast-time sample, then
``(I, Q)``.  What the DCA1000 streams for one frame is the radar's LVDS output in the order the
chirps were transmitted: chirp loop ``m``, within it TX0, TX1, ... (the chirp order of a TDM
``.cfg``: ``chirpCfg`` 0 on TX0, ``chirpCfg`` 1 on TX1, ``frameCfg`` looping them ``C`` times), so
device chirp ``m * num_tx + tx`` is row block ``(m, tx)`` of the cube.  Within one chirp the
bytes depend on the device family (TI SWRA581 "mmWave Radar Device ADC Raw Data Capture",
complex 16-bit ADC output, little-endian int16):

``xwr14xx`` (4 LVDS lanes, one per RX; IWR1443/AWR1243/AWR1443)
    per sample ``s``: I of RX0..RX(R-1), then Q of RX0..RX(R-1); i.e. int16 axes
    ``(chirp, sample, IQ, rx)``.
``xwr16xx`` / ``xwr18xx`` (2 LVDS lanes; IWR1642/IWR1843/IWR6843)
    RX after RX; within one RX the samples in pairs ``I(s) I(s+1) Q(s) Q(s+1)``; i.e. int16 axes
    ``(chirp, rx, sample // 2, IQ, sample % 2)`` (``S`` must be even).

Both assume the ``adcbufCfg`` I/Q order of SWRA581's figures (I before Q).  The ``.cfg``'s
``adcbufCfg`` sample-swap field can put Q first (RadarML ``xwr`` documents its
``MSB_LSB_IQ`` setting as giving ``Q I`` order); a capture with swapped I/Q would show mirrored
range-Doppler/angle maps, so it is the first thing to check on new hardware.

The same facts are in OpenRadar ``mmwave/dataloader/adc.py`` (``DCA1000.organize``, models
'1443' and '1642') and RadarML ``xwr`` 0.5.1 ``xwr/capture/types.py`` (``RadarFrame``); this
module is written from the layout above, not from their code.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

#: Device families and their LVDS lane count (the DCA1000's CONFIG_FPGA_GEN ``lvds_mode``).
DEVICE_LANES: dict[str, int] = {"xwr14xx": 4, "xwr16xx": 2, "xwr18xx": 2}
DEVICES: tuple[str, ...] = tuple(DEVICE_LANES)

__all__ = [
    "DEVICES",
    "DEVICE_LANES",
    "check_device",
    "device_bytes_from_frame",
    "frame_bytes",
    "frame_from_device_bytes",
]


def check_device(device: str, config: RadarConfig | None = None) -> str:
    """``device`` if it is a known family (and ``config`` fits its layout), else ``ValueError``."""
    if device not in DEVICE_LANES:
        raise ValueError(f"device must be one of {', '.join(DEVICES)}, got {device!r}")
    if config is not None and device != "xwr14xx" and config.num_samples % 2:
        raise ValueError(
            f"{device} sends samples in I I Q Q pairs: num_samples must be even, "
            f"got {config.num_samples}"
        )
    return device


def frame_bytes(config: RadarConfig) -> int:
    """Bytes of one complex int16 frame: ``C * V * S * 2 (I, Q) * 2 (int16)``."""
    c, v, s = config.cube_shape
    return c * v * s * 4


def _device_axes(config: RadarConfig, device: str) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(device int16 shape, permutation from the package's 6-D view to the device order).

    The package's cube viewed as ``(C, T, R, S, 2)`` (or ``(C, T, R, S/2, 2 pair, 2 IQ)``) is
    transposed by the permutation into the device's memory order."""
    c, t, r, s = config.num_chirps, config.num_tx, config.num_rx, config.num_samples
    if device == "xwr14xx":
        # ours (c, t, r, s, iq) -> device (c, t, s, iq, r)
        return (c, t, s, 2, r), (0, 1, 3, 4, 2)
    # ours (c, t, r, p, j, iq) with s = 2p + j -> device (c, t, r, p, iq, j)
    return (c, t, r, s // 2, 2, 2), (0, 1, 2, 3, 5, 4)


def frame_from_device_bytes(raw: Any, config: RadarConfig, device: str) -> np.ndarray:
    """int16 I/Q cube ``(C, V, S, 2)`` (new, contiguous) from one frame of device bytes.

    ``raw``: ``frame_bytes(config)`` bytes (bytes, bytearray, memoryview or a uint8 array) in
    the ``device``'s LVDS order (module docstring).  ``ValueError`` on a wrong size or device.
    """
    check_device(device, config)
    buf = np.frombuffer(raw, dtype=np.uint8) if not isinstance(raw, np.ndarray) else raw
    n = frame_bytes(config)
    if buf.size != n:
        raise ValueError(f"a frame of {config.cube_shape} is {n} bytes, got {buf.size}")
    shape, perm = _device_axes(config, device)
    dev = buf.reshape(-1).view("<i2").reshape(shape)
    inverse = tuple(int(i) for i in np.argsort(perm))
    ours = dev.transpose(inverse)  # back to the package's axis order
    c, v, s = config.cube_shape
    return np.ascontiguousarray(ours).reshape(c, v, s, 2)


def device_bytes_from_frame(iq: np.ndarray, config: RadarConfig, device: str) -> np.ndarray:
    """The ``device``'s LVDS byte order (flat uint8, ``frame_bytes(config)``) for an int16 I/Q
    cube ``(C, V, S, 2)``: the inverse of :func:`frame_from_device_bytes` (what the fake
    DCA1000 streams)."""
    check_device(device, config)
    iq = np.asarray(iq)
    expected = config.cube_shape + (2,)
    if iq.shape != expected or iq.dtype != np.int16:
        raise ValueError(f"expected int16 I/Q of shape {expected}, got {iq.dtype} {iq.shape}")
    c, t, r, s = config.num_chirps, config.num_tx, config.num_rx, config.num_samples
    if device == "xwr14xx":
        ours = iq.reshape(c, t, r, s, 2)
    else:
        ours = iq.reshape(c, t, r, s // 2, 2, 2)
    _, perm = _device_axes(config, device)
    dev = np.ascontiguousarray(ours.transpose(perm), dtype="<i2")
    return dev.reshape(-1).view(np.uint8)
