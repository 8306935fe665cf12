"""Array calibration as TI's mmWave SDK does it: one complex correction per virtual channel and
a range bias, measured on a corner reflector at a known range on the radar's boresight.

An uncalibrated xWR board has tens of degrees of phase and a fraction of a dB of gain between
its TX and RX chains (feed lines, package, mixers) and an extra electrical path that adds a few
cm to every range.  The SDK's ``measureRangeBiasAndRxChanPhase`` measures both on a reflector
at boresight; ``compRangeBiasAndRxChanPhase`` then applies them on the chip.  This module is
the same procedure offline (:func:`estimate_calibration`), the result as a JSON-ready object
(:class:`ArrayCalibration`) that :class:`radar_repr_ros.dsp.RadarDSP` applies to every cube,
and the ``compRangeBiasAndRxChanPhase`` line that puts the same numbers on the chip.

The measurement (all on the zero-Doppler profile of a static scene)::

    xbar_v[n] = mean over frames and chirps of cube[:, :, v, n]        (V, S) counts
    P(f)      = sum_v |sum_n w[n] xbar_v[n] exp(-2j pi f n / S)|^2      f in range bins
    f*        = argmax P near the reflector's range (16x zero-padded, then a parabola on
                log P through the three samples around the maximum)
    bias      = f* * range_resolution_m - reflector_range_m             m
    x_v       = sum_n w[n] xbar_v[n] exp(-2j pi f* n / S)               the reflector, per channel
    c_v       = conj(x_v) * min_u |x_u| / |x_v|^2                       TI's coefficients, |c| <= 1

so that ``c_v x_v = min_u |x_u|`` on every channel: equal gain, zero phase at boresight.  A map
of a calibrated cube (``c_v`` times virtual channel ``v``) then sees the array TI's steering
vector assumes; the range bias is subtracted from every range the estimators report.

Pure numpy, no ROS.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.windows import DEFAULT_WINDOW, window

__all__ = [
    "ArrayCalibration",
    "CalibrationError",
    "estimate_calibration",
    "CALIBRATION_FORMAT",
    "MIN_PEAK_TO_FLOOR_DB",
]

CALIBRATION_FORMAT = "radar_repr_ros/array-calibration/1"
#: the reflector must stand this far above the median of the zero-Doppler profile
MIN_PEAK_TO_FLOOR_DB = 30.0
ZERO_PAD = 16  # zero-padding factor of the peak search (1/16 bin = 4.6 mm at the paper's config)
#: TX antennas of the chips whose SDK CLI takes the coefficients of every TX, enabled or not
#: (xWR14xx / xWR18xx: 3; xWR16xx: 2)
CHIP_NUM_TX = {"IWR1443": 3, "AWR1443": 3, "IWR1843": 3, "AWR1843": 3, "IWR1642": 2, "AWR1642": 2}
#: The chip TX of each of this array's TDM TX, in order: on the 3-TX boards the azimuth pair is
#: TX0 and TX2 (TX1 sits half a wavelength up, for elevation), as in configs/iwr1443_table1.cfg
CHIP_AZIMUTH_TX = {
    "IWR1443": (0, 2),
    "AWR1443": (0, 2),
    "IWR1843": (0, 2),
    "AWR1843": (0, 2),
    "IWR1642": (0, 1),
    "AWR1642": (0, 1),
}


class CalibrationError(ValueError):
    """The recording cannot calibrate the array (no reflector, wrong config, bad file)."""


@dataclass(frozen=True)
class ArrayCalibration:
    """Per-virtual-channel complex correction and range bias of one radar board.

    Attributes:
        channel_correction: ``(num_tx * num_rx,)`` complex128, multiplies virtual channel
            ``v = tx * num_rx + rx`` of every cube; TI's convention, ``|c_v| <= 1`` with 1 on
            the weakest channel.
        range_bias_m: m, subtracted from every measured range (positive: the board reads long).
        num_tx, num_rx: the array the correction is for.
        source: how it was measured (bag, reflector range, frames, peak-to-floor dB...).
    """

    channel_correction: np.ndarray
    range_bias_m: float
    num_tx: int
    num_rx: int
    source: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        c = np.asarray(self.channel_correction, dtype=np.complex128).reshape(-1)
        if self.num_tx < 1 or self.num_rx < 1 or c.shape != (self.num_tx * self.num_rx,):
            raise CalibrationError(
                f"calibration has {c.size} channel coefficients for {self.num_tx} TX x "
                f"{self.num_rx} RX"
            )
        if not np.all(np.isfinite(c)) or np.any(c == 0):
            raise CalibrationError("calibration coefficients must be finite and non-zero")
        if not math.isfinite(self.range_bias_m) or abs(self.range_bias_m) > 1.0:
            raise CalibrationError(
                f"range bias {self.range_bias_m!r} m is not a board's bias (|bias| <= 1 m)"
            )
        object.__setattr__(self, "channel_correction", c)
        object.__setattr__(self, "range_bias_m", float(self.range_bias_m))

    # -- applying it ---------------------------------------------------------------------------
    @property
    def num_virtual(self) -> int:
        return self.num_tx * self.num_rx

    def check_config(self, config: RadarConfig) -> None:
        """Raise :class:`CalibrationError` when ``config``'s array is not this one."""
        if (config.num_tx, config.num_rx) != (self.num_tx, self.num_rx):
            raise CalibrationError(
                f"calibration is for {self.num_tx} TX x {self.num_rx} RX, the radar config has "
                f"{config.num_tx} x {config.num_rx}"
            )

    def apply(self, cubes: np.ndarray, axis: int = -2) -> np.ndarray:
        """``cubes`` with virtual channel ``v`` (along ``axis``, default the ``V`` of ``(..., C,
        V, S)``) multiplied by ``channel_correction[v]``: a new complex64 array."""
        x = np.asarray(cubes)
        if x.shape[axis] != self.num_virtual:
            raise CalibrationError(
                f"calibration is for {self.num_virtual} virtual channels, the cube has "
                f"{x.shape[axis]} on axis {axis}"
            )
        shape = [1] * x.ndim
        shape[axis] = self.num_virtual
        c = self.channel_correction.astype(np.complex64).reshape(shape)
        return np.multiply(x, c, dtype=np.complex64)

    def corrected_range_m(self, measured_m: Any) -> Any:
        """A range the board measured, with the bias removed (m, same shape)."""
        return np.asarray(measured_m, dtype=np.float64) - self.range_bias_m

    # -- the chip ------------------------------------------------------------------------------
    def ti_cli_line(self, chip: str = "IWR1443") -> str:
        """The mmWave SDK command that applies these numbers on the chip::

            compRangeBiasAndRxChanPhase <rangeBias> <Re(0,0)> <Im(0,0)> ... <Re(T-1,R-1)> ...

        with one (Re, Im) pair per TX x RX of the chip, TX-major (``chip``'s TX count: the
        CLI takes the coefficients of every TX).  This array's TX go to the chip's azimuth TX
        (:data:`CHIP_AZIMUTH_TX`: TX0 and TX2 on the IWR1443); a TX it does not use gets 1 0."""
        chip_tx = CHIP_NUM_TX.get(chip.upper())
        if chip_tx is None:
            raise CalibrationError(
                f"unknown chip {chip!r}; choose one of {', '.join(CHIP_NUM_TX)}"
            )
        if chip_tx < self.num_tx:
            raise CalibrationError(f"{chip} has {chip_tx} TX, the calibration {self.num_tx}")
        slots = CHIP_AZIMUTH_TX[chip.upper()][: self.num_tx]
        grid = np.ones((chip_tx, self.num_rx), np.complex128)
        grid[list(slots)] = self.channel_correction.reshape(self.num_tx, self.num_rx)
        coeff = grid.reshape(-1)
        # the CLI parses each value as Q15 in [-1, 1): keep the weakest channel's 1.0 inside
        coeff = np.clip(coeff.real, -1.0, 0.99997) + 1j * np.clip(coeff.imag, -1.0, 0.99997)
        values = " ".join(f"{v.real:.5f} {v.imag:.5f}" for v in coeff)
        return f"compRangeBiasAndRxChanPhase {self.range_bias_m:.4f} {values}"

    # -- files ---------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        gains = np.abs(self.channel_correction)
        return {
            "format": CALIBRATION_FORMAT,
            "num_tx": self.num_tx,
            "num_rx": self.num_rx,
            "range_bias_m": self.range_bias_m,
            "channel_correction": [
                [float(c.real), float(c.imag)] for c in self.channel_correction
            ],
            # the same numbers as a person reads them (derived; ignored when loading)
            "channel_correction_db": [round(float(20 * np.log10(g)), 4) for g in gains],
            "channel_correction_deg": [
                round(float(d), 4) for d in np.degrees(np.angle(self.channel_correction))
            ],
            "ti_cli": self.ti_cli_line("IWR1443"),
            "source": dict(self.source),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str = "calibration") -> ArrayCalibration:
        if not isinstance(d, Mapping) or d.get("format") != CALIBRATION_FORMAT:
            raise CalibrationError(f"{source} is not a calibration file ({CALIBRATION_FORMAT})")
        try:
            pairs = np.asarray(d["channel_correction"], dtype=np.float64)
            if pairs.ndim != 2 or pairs.shape[1] != 2:
                raise ValueError("channel_correction must be a list of [re, im] pairs")
            return cls(
                channel_correction=pairs[:, 0] + 1j * pairs[:, 1],
                range_bias_m=float(d["range_bias_m"]),
                num_tx=int(d["num_tx"]),
                num_rx=int(d["num_rx"]),
                source=dict(d.get("source") or {}),
            )
        except CalibrationError as exc:
            raise CalibrationError(f"{source}: {exc}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"{source}: invalid calibration file ({exc})") from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> ArrayCalibration:
        """Read a file :meth:`save` wrote; :class:`CalibrationError` naming it otherwise."""
        from radar_repr_ros.jsonio import JSONInputError, load_json_file

        path = Path(path)
        source = f"calibration file {path}"
        if not path.is_file():
            raise CalibrationError(f"{source} is not a regular file")
        try:
            d = load_json_file(path, source, max_bytes=1 << 20)
        except JSONInputError as exc:
            raise CalibrationError(f"cannot read {exc}") from None
        except OSError as exc:
            raise CalibrationError(f"cannot read {source}: {exc.strerror or exc}") from None
        return cls.from_dict(d, source=source)


def _zero_doppler_profile(
    cubes: Iterable[np.ndarray], config: RadarConfig
) -> tuple[np.ndarray, int]:
    """Mean over frames and chirps of complex ADC cubes ``(C, V, S)`` (or batches): ``(V, S)``
    complex128 counts, and the number of frames."""
    total = np.zeros((config.num_virtual, config.num_samples), np.complex128)
    frames = 0
    for cube in cubes:
        x = np.asarray(cube)
        if x.ndim == 3:
            x = x[None]
        if x.shape[1:] != config.cube_shape:
            raise CalibrationError(
                f"cube shape {x.shape[1:]} does not match the radar config {config.cube_shape}"
            )
        total += x.mean(axis=1, dtype=np.complex128).sum(axis=0)
        frames += x.shape[0]
    if frames == 0:
        raise CalibrationError("no frames to calibrate from")
    return total / frames, frames


def estimate_calibration(
    cubes: Iterable[np.ndarray],
    config: RadarConfig,
    reflector_range_m: float,
    *,
    search_window_m: float = 0.5,
    source: Mapping[str, Any] | None = None,
) -> ArrayCalibration:
    """Measure the channel correction and range bias on a static reflector at boresight.

    Args:
        cubes: complex ADC cubes ``(C, V, S)`` or batches ``(N, C, V, S)`` of a static scene
            (the radar and the reflector still), counts.
        config: their radar configuration.
        reflector_range_m: surveyed range from the radar origin to the reflector's phase centre.
        search_window_m: the peak is searched within this distance of ``reflector_range_m``
            (TI's ``searchWin``; a board's bias is a few cm).
        source: recorded in the result (bag name, ...).

    Raises:
        CalibrationError: no frames, a range outside the radar's, or no reflector: the peak
            is less than :data:`MIN_PEAK_TO_FLOOR_DB` above the profile's median.
    """
    if not (0.0 < reflector_range_m < config.max_range_m):
        raise CalibrationError(
            f"reflector range {reflector_range_m!r} m is outside the radar's (0, "
            f"{config.max_range_m:.2f}) m"
        )
    xbar, frames = _zero_doppler_profile(cubes, config)
    s = config.num_samples
    w = window(DEFAULT_WINDOW, s, np.float64)
    xw = xbar * w[None]
    n_fft = ZERO_PAD * s
    power = (np.abs(np.fft.fft(xw, n=n_fft, axis=1)) ** 2).sum(axis=0)  # (n_fft,)
    bins = np.arange(n_fft) / ZERO_PAD  # in range bins
    dr = config.range_resolution_m
    lo = max(reflector_range_m - search_window_m, dr) / dr
    hi = min(reflector_range_m + search_window_m, config.max_range_m - dr) / dr
    inside = np.flatnonzero((bins >= lo) & (bins <= hi))
    k = int(inside[np.argmax(power[inside])])
    floor = float(np.median(power[: n_fft // 2]))
    peak_to_floor_db = 10 * math.log10(power[k] / floor) if floor > 0 else math.inf
    if not peak_to_floor_db >= MIN_PEAK_TO_FLOOR_DB:
        raise CalibrationError(
            f"no calibration reflector near {reflector_range_m:.2f} m: the strongest return "
            f"within {search_window_m:g} m is {peak_to_floor_db:.1f} dB above the floor (needs "
            f">= {MIN_PEAK_TO_FLOOR_DB:g} dB)"
        )
    # parabola through log P at k-1, k, k+1 (a Gaussian fit of the Hann main lobe)
    a, b, c = np.log(power[[k - 1, k, k + 1]])
    delta = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) < 0 else 0.0
    f_star = (k + delta) / ZERO_PAD
    # the reflector's value per channel at the peak, as an exact DTFT
    x = xw @ np.exp(-2j * np.pi * f_star * np.arange(s) / s)  # (V,)
    mag = np.abs(x)
    correction = np.conj(x) * mag.min() / mag**2
    measured = f_star * dr
    info = dict(source or {})
    info.update(
        frames=frames,
        reflector_range_m=float(reflector_range_m),
        measured_range_m=float(measured),
        peak_to_floor_db=round(float(peak_to_floor_db), 2),
        method="zero-Doppler peak, 16x zero-padded, log-parabola; TI coefficient convention",
    )
    return ArrayCalibration(
        correction, measured - reflector_range_m, config.num_tx, config.num_rx, info
    )
