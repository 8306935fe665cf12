"""Radar configuration: the paper's Table I plus the layout, and every quantity derived from it.

Pure Python + numpy, no ROS import.  One :class:`RadarConfig` travels in every bag
(``/radar/config``, JSON) so that every consumer derives the same axes.

Conventions (used by the simulator, the DSP and the nodes alike):

* ADC cube: complex, shape ``(num_chirps, num_virtual, num_samples)`` = (slow time per TX,
  virtual antenna ``v = tx * num_rx + rx``, fast time).  Chirps are transmitted TDM:
  TX0, TX1, TX0, TX1, ... so chirp ``m`` of TX ``tx`` starts at
  ``(m * num_tx + tx) * chirp_period_s`` after the frame start.
* Radar frame ``radar_link`` (REP 103): x forward (boresight), y left, z up.
  Azimuth ``theta`` is positive to the left (counter-clockwise about z).
* Virtual element ``v`` sits at ``y = v * element_spacing_m`` (spacing lambda/2 at the
  centre frequency); the spatial phase of a target at azimuth ``theta`` is
  ``exp(-1j * pi * v * sin(theta))`` (round-trip path shorter by ``y sin(theta)``).
* Beat signal: ``exp(+2j*pi*f*tau)``, so range bin ``k`` is ``k * range_resolution_m``
  and a receding target (range increasing) has positive Doppler.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from ..jsonio import MAX_JSON_BYTES, JSONInputError, load_json

SPEED_OF_LIGHT = 299_792_458.0  # m/s
BOLTZMANN = 1.380649e-23  # J/K


#: Upper bounds that keep the memory of a run bounded and stated up front.  The evaluation graph
#: is lossless: each stream keeps a history of frames for a stage that lags (interfaces.py:
#: 30 ADC frames, 100 maps per map topic), so one frame's size times that depth is what a
#: stream may hold.  A 2**22-sample frame is 16 MiB as int16 I/Q (30 of them: 480 MiB); a
#: 2**20-cell map is 4 MiB as float32 (100 of them: 400 MiB).  Table I: 2**18 samples, 2**15
#: cells.
MAX_CUBE_SAMPLES = 2**22
MAX_MAP_CELLS = 2**20
MAX_ANGLE_BINS = 2**16
#: The fields the maps depend on: the waveform (start frequency, slope, sampling, chirp timing)
#: and the map geometry (chirps, antennas, samples, angle bins), which set the range, velocity
#: and angle axes.  Weights trained for one config refuse data whose config differs in one of
#: these; the other fields (transmit power, antenna gain and beams, noise figure, temperature,
#: IF high-pass, ADC full scale, frame rate, frame id) change what the simulator synthesizes or
#: how the bag is stamped, not the maps' axes, and only warn.  (The network's input scaling is
#: stored in the weights, never re-derived from the data's config.)
MAP_FIELDS: tuple[str, ...] = (
    "num_chirps",
    "num_tx",
    "num_rx",
    "num_samples",
    "start_frequency_hz",
    "slope_hz_per_s",
    "sample_rate_hz",
    "adc_start_time_s",
    "ramp_end_time_s",
    "idle_time_s",
    "num_angle_bins",
)


class ConfigError(ValueError):
    """A radar configuration that cannot exist (one clear message)."""


@dataclass(frozen=True)
class RadarConfig:
    """TI IWR1443 chirp configuration (paper Table I) plus RF and layout parameters.

    All values in SI units (Hz, s, Hz/s) unless the name says otherwise (dBm, dBi, dB, deg).
    """

    # --- paper Table I -------------------------------------------------------------------
    num_chirps: int = 128  # chirps per TX antenna per frame
    num_tx: int = 2
    num_rx: int = 4
    num_samples: int = 256  # fast-time samples per chirp (complex I/Q)
    start_frequency_hz: float = 77e9
    slope_hz_per_s: float = 50e12
    sample_rate_hz: float = 6.24e6
    adc_start_time_s: float = 11e-6
    ramp_end_time_s: float = 68e-6
    idle_time_s: float = 40e-6
    # --- frame and processing layout -----------------------------------------------------
    frame_rate_hz: float = 5.0
    num_angle_bins: int = 128
    # --- RF front end (IWR1443 data-sheet order of magnitude) ----------------------------
    tx_power_dbm: float = 12.0
    antenna_gain_dbi: float = 9.0  # peak gain of one TX or RX element
    azimuth_beamwidth_deg: float = 60.0  # one-way half-power beamwidth of an element
    elevation_beamwidth_deg: float = 28.0
    backlobe_db: float = -30.0  # floor of the element pattern behind the radar
    noise_figure_db: float = 15.0
    temperature_k: float = 290.0
    # First-order IF high-pass filter of the receive chain (IWR1443 HPF1 corner: 175, 235, 350
    # or 700 kHz); it suppresses DC and the near-range leakage. 0 disables it.
    if_highpass_hz: float = 175e3
    # Power (dBm) at the mixer output that maps to a full-scale int16 amplitude (32767).
    adc_full_scale_dbm: float = -20.0
    frame_id: str = "radar_link"
    extra: Mapping[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        self._check_types()
        self.validate()

    def _check_types(self) -> None:
        """Type check (and normalize to plain int/float/str) every field before any arithmetic.

        A value read from JSON/YAML may be a string ("5"), a bool, a list or None; each field
        of the wrong kind is a :class:`ConfigError` naming it, never a ``TypeError`` later.
        numpy scalars are accepted and stored as plain Python numbers (JSON-serializable).
        """
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "extra":
                if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
                    raise ConfigError(
                        f"extra must be a mapping with string keys, got {_short(value)}"
                    )
                try:
                    json.dumps(dict(value), allow_nan=False)
                except (TypeError, ValueError) as exc:
                    raise ConfigError(f"extra must hold JSON values only: {exc}") from None
                object.__setattr__(self, f.name, dict(value))
            elif f.name == "frame_id":
                if not isinstance(value, str):
                    raise ConfigError(f"frame_id must be a string, got {_short(value)}")
            elif isinstance(f.default, int):
                if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                    raise ConfigError(f"{f.name} must be a positive integer, got {_short(value)}")
                object.__setattr__(self, f.name, int(value))
            else:
                if isinstance(value, (bool, np.bool_)) or not isinstance(
                    value, (int, float, np.integer, np.floating)
                ):
                    raise ConfigError(f"{f.name} must be a number, got {_short(value)}")
                try:
                    object.__setattr__(self, f.name, float(value))
                except OverflowError:
                    raise ConfigError(
                        f"{f.name} is too large for a float, got {_short(value)}"
                    ) from None

    # --- validation -------------------------------------------------------------------------
    def validate(self) -> None:
        """Raise :class:`ConfigError` with one clear sentence if the configuration is
        impossible."""
        for name in ("num_chirps", "num_tx", "num_rx", "num_samples", "num_angle_bins"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value <= 0:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if self.num_chirps * self.num_virtual * self.num_samples > MAX_CUBE_SAMPLES:
            raise ConfigError(
                f"an ADC frame of {self.num_chirps} x {self.num_virtual} x {self.num_samples} "
                f"samples is larger than the supported {MAX_CUBE_SAMPLES} samples"
            )
        if self.num_angle_bins > MAX_ANGLE_BINS:
            raise ConfigError(
                f"num_angle_bins must be at most {MAX_ANGLE_BINS}, got {self.num_angle_bins}"
            )
        for name, columns in (
            ("range-Doppler", "num_chirps"),
            ("range-azimuth", "num_angle_bins"),
        ):
            cells = self.num_samples * getattr(self, columns)
            if cells > MAX_MAP_CELLS:
                raise ConfigError(
                    f"a {name} map of {self.num_samples} x {getattr(self, columns)} cells "
                    f"(num_samples x {columns}) is larger than the supported {MAX_MAP_CELLS} "
                    f"cells ({MAX_MAP_CELLS * 4 // 2**20} MiB as float32: the evaluation graph "
                    "keeps 100 maps per stream)"
                )
        if self.num_chirps % 2:
            # The Doppler fftshift (dsp.reference) and doppler_bins_mps put 0 m/s at bin C // 2
            # only for an even chirp count; an odd count would silently mislabel every velocity.
            raise ConfigError(
                "num_chirps must be even (the Doppler axis puts 0 m/s at bin C/2), "
                f"got {self.num_chirps}"
            )
        for name in (
            "start_frequency_hz",
            "sample_rate_hz",
            "ramp_end_time_s",
            "frame_rate_hz",
            "temperature_k",
            "azimuth_beamwidth_deg",
            "elevation_beamwidth_deg",
        ):
            value = getattr(self, name)
            if not _finite(value) or value <= 0:
                raise ConfigError(f"{name} must be a positive finite number, got {value!r}")
        if not _finite(self.slope_hz_per_s) or self.slope_hz_per_s <= 0:
            raise ConfigError(f"slope_hz_per_s must be positive, got {self.slope_hz_per_s!r}")
        for name in ("adc_start_time_s", "idle_time_s"):
            value = getattr(self, name)
            if not _finite(value) or value < 0:
                raise ConfigError(f"{name} must be a non-negative finite number, got {value!r}")
        for name in (
            "tx_power_dbm",
            "antenna_gain_dbi",
            "noise_figure_db",
            "adc_full_scale_dbm",
            "backlobe_db",
        ):
            if not _finite(getattr(self, name)):
                raise ConfigError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not _finite(self.if_highpass_hz) or self.if_highpass_hz < 0:
            raise ConfigError(f"if_highpass_hz must be >= 0, got {self.if_highpass_hz!r}")
        if self.noise_figure_db < 0:
            raise ConfigError(f"noise_figure_db must be >= 0 dB, got {self.noise_figure_db!r}")
        if self.azimuth_beamwidth_deg >= 180 or self.elevation_beamwidth_deg >= 180:
            raise ConfigError("element beamwidths must be below 180 degrees")
        sampling_end = self.adc_start_time_s + self.sampling_time_s
        if sampling_end > self.ramp_end_time_s * (1 + 1e-12):
            raise ConfigError(
                f"sampling ends at {sampling_end * 1e6:.2f} us (ADC start "
                f"{self.adc_start_time_s * 1e6:.2f} us + {self.num_samples} samples at "
                f"{self.sample_rate_hz / 1e6:.3f} Msps), beyond the ramp end time "
                f"{self.ramp_end_time_s * 1e6:.2f} us"
            )
        if self.active_frame_time_s > self.frame_period_s:
            raise ConfigError(
                f"active frame time {self.active_frame_time_s * 1e3:.2f} ms exceeds the frame "
                f"period {self.frame_period_s * 1e3:.2f} ms at {self.frame_rate_hz} FPS"
            )
        if not isinstance(self.frame_id, str) or not self.frame_id:
            raise ConfigError("frame_id must be a non-empty string")
        try:
            with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                derived = self.derived()
        except (ValueError, OverflowError, ZeroDivisionError):  # log10(0) after an underflow
            derived = {"noise_power_dbm": float("nan")}
        bad = [
            name
            for name, value in derived.items()
            if not math.isfinite(value) or (value == 0 and not name.endswith("_dbm"))
        ]
        if bad:  # e.g. sample_rate_hz 1e300: each field finite, the axes they span are not
            raise ConfigError(
                f"the configuration gives a non-finite or zero {bad[0]} ({derived[bad[0]]!r});"
                " some value is far outside any radar's range"
            )

    # --- derived quantities (docs/design.md section 3) -----------------------------------------
    @property
    def num_virtual(self) -> int:
        """Number of virtual antennas of the TDM-MIMO array (TX x RX)."""
        return self.num_tx * self.num_rx

    @property
    def cube_shape(self) -> tuple[int, int, int]:
        """Shape of one complex ADC cube: (chirps per TX, virtual antennas, samples)."""
        return (self.num_chirps, self.num_virtual, self.num_samples)

    @property
    def sampling_time_s(self) -> float:
        """Duration of the sampled part of one chirp, s (41.03 us)."""
        return self.num_samples / self.sample_rate_hz

    @property
    def sampled_bandwidth_hz(self) -> float:
        """Bandwidth swept while sampling, Hz (2.051 GHz)."""
        return self.slope_hz_per_s * self.sampling_time_s

    @property
    def range_resolution_m(self) -> float:
        """Range bin width c / (2 B), m (0.0731 m)."""
        return SPEED_OF_LIGHT / (2.0 * self.sampled_bandwidth_hz)

    @property
    def max_range_m(self) -> float:
        """Maximum range with complex sampling, fs c / (2 S), m (18.71 m)."""
        return self.sample_rate_hz * SPEED_OF_LIGHT / (2.0 * self.slope_hz_per_s)

    @property
    def center_frequency_hz(self) -> float:
        """Carrier at the middle of the sampled part of the sweep, Hz (78.58 GHz)."""
        return self.start_frequency_hz + self.slope_hz_per_s * (
            self.adc_start_time_s + self.sampling_time_s / 2
        )

    @property
    def wavelength_m(self) -> float:
        """Wavelength at the centre frequency, m (3.815 mm)."""
        return SPEED_OF_LIGHT / self.center_frequency_hz

    @property
    def chirp_period_s(self) -> float:
        """Time from one chirp start to the next (idle + ramp end), s (108 us)."""
        return self.idle_time_s + self.ramp_end_time_s

    @property
    def same_tx_period_s(self) -> float:
        """Time between two chirps of the same TX under TDM, s (216 us): the Doppler sampling
        period."""
        return self.num_tx * self.chirp_period_s

    @property
    def active_frame_time_s(self) -> float:
        """Duration of all chirps of one frame, s (27.65 ms)."""
        return self.num_chirps * self.same_tx_period_s

    @property
    def frame_period_s(self) -> float:
        """Time between frame starts, s (0.2 s at 5 FPS)."""
        return 1.0 / self.frame_rate_hz

    @property
    def max_velocity_mps(self) -> float:
        """Maximum unambiguous radial velocity lambda / (4 T_same), m/s (+-4.42 m/s)."""
        return self.wavelength_m / (4.0 * self.same_tx_period_s)

    @property
    def velocity_resolution_mps(self) -> float:
        """Doppler bin width lambda / (2 N T_same), m/s (0.069 m/s)."""
        return self.wavelength_m / (2.0 * self.num_chirps * self.same_tx_period_s)

    @property
    def element_spacing_m(self) -> float:
        """Virtual element spacing: lambda / 2 at the centre frequency, m."""
        return self.wavelength_m / 2.0

    @property
    def angular_resolution_rad(self) -> float:
        """Broadside Rayleigh resolution 2 / N_virtual in sin(theta) (0.25 rad for 8 elements)."""
        return 2.0 / self.num_virtual

    @property
    def virtual_positions_m(self) -> np.ndarray:
        """y position of each virtual element in radar_link, m, shape (num_virtual,)."""
        return np.arange(self.num_virtual) * self.element_spacing_m

    @property
    def range_bins_m(self) -> np.ndarray:
        """Range of each range bin, m, shape (num_samples,): bin k is k * range_resolution_m."""
        return np.arange(self.num_samples) * self.range_resolution_m

    @property
    def doppler_bins_mps(self) -> np.ndarray:
        """Radial velocity of each fftshifted Doppler bin, m/s, shape (num_chirps,); positive =
        receding."""
        return (np.arange(self.num_chirps) - self.num_chirps // 2) * self.velocity_resolution_mps

    @property
    def angle_bins_rad(self) -> np.ndarray:
        """Azimuth grid of the RA map, rad, shape (num_angle_bins,): uniform in theta over
        [-pi/2, pi/2), bin j at (j - N/2) * pi / N, so bin N/2 is boresight, positive = left."""
        n = self.num_angle_bins
        return (np.arange(n) - n // 2) * (math.pi / n)

    @property
    def noise_power_dbm(self) -> float:
        """Thermal noise power of one complex sample, k T F fs, dBm (about -91 dBm)."""
        watts = BOLTZMANN * self.temperature_k * self.sample_rate_hz
        return 10 * math.log10(watts * 1e3) + self.noise_figure_db

    def beat_frequency_hz(self, range_m: float | np.ndarray) -> float | np.ndarray:
        """Beat frequency 2 S R / c of a target at ``range_m``, Hz."""
        return 2.0 * self.slope_hz_per_s * np.asarray(range_m) / SPEED_OF_LIGHT

    def if_highpass_response(self, beat_hz: float | np.ndarray) -> np.ndarray:
        """Complex gain of the first-order IF high-pass filter at (signed) beat frequencies, Hz:
        ``H(f) = (j f / fc) / (1 + j f / fc)``; -3 dB at the corner, 1 when disabled."""
        f = np.asarray(beat_hz, float)
        if self.if_highpass_hz <= 0:
            return np.ones_like(f, dtype=complex)
        x = 1j * f / self.if_highpass_hz
        return x / (1 + x)

    def chirp_start_times_s(self) -> np.ndarray:
        """Start time of every chirp relative to the frame start, s, shape (num_chirps, num_tx)."""
        m = np.arange(self.num_chirps)[:, None]
        tx = np.arange(self.num_tx)[None, :]
        return (m * self.num_tx + tx) * self.chirp_period_s

    def sample_times_s(self) -> np.ndarray:
        """Sample times within a chirp, from the chirp start, s, shape (num_samples,)."""
        return self.adc_start_time_s + np.arange(self.num_samples) / self.sample_rate_hz

    # --- serialization ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain dict of the settable fields (derived values are not stored: they are
        recomputed)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extra"}
        if self.extra:
            out["extra"] = dict(self.extra)
        return out

    def derived(self) -> dict[str, float]:
        """The derived quantities of docs/design.md section 3, for reports and ``radar-repr
        info``."""
        return {
            "sampling_time_s": self.sampling_time_s,
            "sampled_bandwidth_hz": self.sampled_bandwidth_hz,
            "range_resolution_m": self.range_resolution_m,
            "max_range_m": self.max_range_m,
            "center_frequency_hz": self.center_frequency_hz,
            "wavelength_m": self.wavelength_m,
            "chirp_period_s": self.chirp_period_s,
            "same_tx_period_s": self.same_tx_period_s,
            "active_frame_time_s": self.active_frame_time_s,
            "max_velocity_mps": self.max_velocity_mps,
            "velocity_resolution_mps": self.velocity_resolution_mps,
            "angular_resolution_rad": self.angular_resolution_rad,
            "noise_power_dbm": self.noise_power_dbm,
        }

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def to_yaml(self) -> str:
        import yaml

        return yaml.safe_dump(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RadarConfig:
        if not isinstance(data, Mapping):
            raise ConfigError(f"radar config must be a mapping, got {type(data).__name__}")
        bad_keys = [k for k in data if not isinstance(k, str)]
        if bad_keys:
            raise ConfigError(
                f"radar config keys must be strings, got {bad_keys[0]!r}"
                f" ({type(bad_keys[0]).__name__})"
            )
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise ConfigError(f"unknown radar config key(s): {', '.join(unknown)}")
        kwargs = {}
        for name, value in data.items():
            default = known[name].default
            if isinstance(default, bool):
                kwargs[name] = value
            elif isinstance(default, int) and isinstance(value, float) and value.is_integer():
                kwargs[name] = int(value)
            else:
                kwargs[name] = value
        return cls(**kwargs)

    @classmethod
    def from_json(cls, text: str | bytes, source: str = "radar config") -> RadarConfig:
        """The config of a JSON text read by the bounded reader
        (:func:`radar_repr_ros.jsonio.load_json`); ConfigError naming ``source`` (a file, a
        topic, a bag and topic) for one that is too large or deep, not JSON, or not a config."""
        try:
            return load_json(text, source, check=cls.from_dict)
        except JSONInputError as exc:
            raise ConfigError(str(exc)) from None

    @classmethod
    def from_yaml(cls, text: str) -> RadarConfig:
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            # PyYAML's message spans several lines (context, a caret); keep problem and place
            problem = getattr(exc, "problem", None) or str(exc).strip().splitlines()[0]
            mark = getattr(exc, "problem_mark", None)
            where = (
                f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            )
            raise ConfigError(f"radar config is not valid YAML: {problem}{where}") from None
        except RecursionError:  # PyYAML composes nested nodes recursively (pure Python)
            raise ConfigError("radar config YAML is nested too deeply") from None
        return cls.from_dict(data)

    @classmethod
    def from_file(cls, path: str) -> RadarConfig:
        """The config of a JSON (``.json``) or YAML file; its size is checked before it is read
        (:data:`radar_repr_ros.jsonio.MAX_JSON_BYTES`)."""
        size = os.stat(path).st_size
        if size > MAX_JSON_BYTES:
            raise ConfigError(
                f"radar config {path}: {size} bytes, over the {MAX_JSON_BYTES}-byte limit"
            )
        with open(path, "rb") as fh:
            data = fh.read(MAX_JSON_BYTES + 1)
        if str(path).endswith(".json"):
            return cls.from_json(data, source=f"radar config {path}")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            raise ConfigError(f"radar config {path} is not UTF-8 text") from None
        return cls.from_yaml(text)

    def replace(self, **changes: Any) -> RadarConfig:
        return dataclasses.replace(self, **changes)


def _short(value: Any) -> str:
    """``repr`` of a bad value with its type, cut to one short phrase for an error message."""
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{text} ({type(value).__name__})"


def _finite(value: Any) -> bool:
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False
