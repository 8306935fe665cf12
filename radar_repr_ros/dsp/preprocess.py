"""Map preprocessing for the networks: log-amplitude, affine rescale, sigmoid squash.

The paper (sec. IV-D): "the range-Doppler and range-azimuth maps are rescaled and squashed
using a Sigmoid function to ensure inputs between 0 and 1".  Here::

    db = gain_db * log10(max(map, floor))     gain_db = 20 (amplitude map) or 10 (power map)
    y  = sigmoid((db - offset_db) / scale_db)          in (0, 1), float32

The parameters live in :class:`MapScaling`, a small frozen dataclass that serialises to a dict /
JSON, so training and the live node apply identical code and numbers; :meth:`MapScaling.inverse`
undoes the transform (up to the floor).

Defaults (:func:`default_scaling`) follow from the radar configuration: the thermal-noise floor
of each map in ADC counts (noise power ``config.noise_power_dbm`` relative to the full-scale
power ``config.adc_full_scale_dbm`` = 32767 counts, the simulator's mapping; windows of
:mod:`range_doppler` with unit coherent gain) is mapped to sigmoid(-3) = 0.047, and the level
``dynamic_range_db`` above it to sigmoid(+3) = 0.953.  RD: mean of V Rayleigh amplitudes
(0.886 sigma) after the 2-D window noise gains, 80 dB span (noise floor ~ -22 dB counts to
~58 dB, a strong specular wall return at < 1 m).  RA: Capon noise floor ``sigma_r^2 / V``
after the range window, 70 dB span (Capon has no Doppler integration gain).  Refit on data
with :func:`fit_from_maps` (percentiles) when the scene statistics differ.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.validation import validate_config
from radar_repr_ros.dsp.windows import noise_gain
from radar_repr_ros.jsonio import load_json

__all__ = ["MapScaling", "default_scaling", "fit_from_maps", "expected_noise_floor_db"]

_Z = 3.0  # low/high reference levels map to sigmoid(-/+3)
_FULL_SCALE = 32767.0


@dataclass(frozen=True)
class MapScaling:
    """Parameters of ``y = sigmoid((gain_db*log10(max(x, floor)) - offset_db) / scale_db)``.

    Attributes:
        modality: "rd" or "ra" (informative; checked by nothing but humans and logs).
        gain_db: 20 for amplitude maps (RD), 10 for power maps (RA Capon).
        offset_db: level mapped to 0.5, dB re 1 ADC count (amplitude) or count^2 (power).
        scale_db: dB per unit of the sigmoid argument (> 0).
        floor: smallest linear value before the log (avoids log(0)).
    """

    modality: str
    gain_db: float
    offset_db: float
    scale_db: float
    floor: float = 1e-12

    def __post_init__(self) -> None:
        for name in ("gain_db", "offset_db", "scale_db", "floor"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueError(f"MapScaling.{name} must be finite, got {getattr(self, name)!r}")
        if self.scale_db <= 0 or self.gain_db <= 0 or self.floor <= 0:
            raise ValueError("MapScaling.scale_db, gain_db and floor must be > 0")

    @classmethod
    def from_levels(
        cls, modality: str, gain_db: float, low_db: float, high_db: float, floor: float = 1e-12
    ) -> MapScaling:
        """Scaling that maps ``low_db`` to sigmoid(-3) and ``high_db`` to sigmoid(+3)."""
        if not high_db > low_db:
            raise ValueError(f"high_db ({high_db}) must exceed low_db ({low_db})")
        return cls(
            modality,
            float(gain_db),
            0.5 * (low_db + high_db),
            (high_db - low_db) / (2 * _Z),
            float(floor),
        )

    def to_db(self, maps: np.ndarray) -> np.ndarray:
        x = np.asarray(maps, dtype=np.float32)
        return np.float32(self.gain_db) * np.log10(np.maximum(x, np.float32(self.floor)))

    def __call__(self, maps: np.ndarray) -> np.ndarray:
        return self.apply(maps)

    def apply(self, maps: np.ndarray) -> np.ndarray:
        """Map(s) (any shape, linear, >= 0) -> float32 in (0, 1)."""
        arr = np.asarray(maps)
        if np.iscomplexobj(arr) or not np.issubdtype(arr.dtype, np.number):
            raise ValueError(f"maps must be real-valued, got dtype {arr.dtype}")
        z = (self.to_db(arr) - np.float32(self.offset_db)) * np.float32(1.0 / self.scale_db)
        # sigmoid(z) = 0.5 * (1 + tanh(z / 2)): no overflow for large |z|
        return (np.float32(0.5) * (np.tanh(np.float32(0.5) * z) + np.float32(1))).astype(
            np.float32
        )

    def inverse(self, y: np.ndarray, eps: float = 1e-7) -> np.ndarray:
        """float in (0, 1) -> linear map (float32); ``y`` is clipped to [eps, 1 - eps]."""
        yy = np.clip(np.asarray(y, dtype=np.float64), eps, 1 - eps)
        db = self.offset_db + self.scale_db * np.log(yy / (1 - yy))
        return (10.0 ** (db / self.gain_db)).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> MapScaling:
        if not isinstance(data, Mapping):
            raise ValueError(f"MapScaling data must be a mapping, got {type(data).__name__}")
        known = {"modality", "gain_db", "offset_db", "scale_db", "floor"}
        unknown = sorted(set(data) - known)
        missing = sorted({"modality", "gain_db", "offset_db", "scale_db"} - set(data))
        if unknown or missing:
            raise ValueError(f"MapScaling keys: unknown {unknown}, missing {missing}")
        return cls(
            str(data["modality"]),
            float(data["gain_db"]),
            float(data["offset_db"]),
            float(data["scale_db"]),
            float(data.get("floor", 1e-12)),
        )

    @classmethod
    def from_json(cls, text: str, source: str = "MapScaling JSON") -> MapScaling:
        """The scaling of a JSON text (the bounded reader,
        :func:`radar_repr_ros.jsonio.load_json`); ValueError naming ``source``."""
        return load_json(text, source, check=cls.from_dict)


def expected_noise_floor_db(modality: str, config: RadarConfig) -> float:
    """Thermal-noise level of a map in dB (see the module docstring), for the default windows."""
    config = validate_config(config)
    sigma = _FULL_SCALE * math.sqrt(
        10 ** ((config.noise_power_dbm - config.adc_full_scale_dbm) / 10)
    )
    sigma_r = sigma * noise_gain(config.num_samples)
    if modality == "rd":
        amp = math.sqrt(math.pi) / 2 * sigma_r * noise_gain(config.num_chirps)
        return 20 * math.log10(amp)
    if modality == "ra":
        return 10 * math.log10(sigma_r**2 / config.num_virtual)
    raise ValueError(f"modality must be 'rd' or 'ra', got {modality!r}")


def default_scaling(
    modality: str, config: RadarConfig | None = None, dynamic_range_db: float | None = None
) -> MapScaling:
    """Per-modality default :class:`MapScaling` from the radar configuration (module docstring)."""
    config = RadarConfig() if config is None else config
    low = expected_noise_floor_db(modality, config)
    span = (
        dynamic_range_db if dynamic_range_db is not None else (80.0 if modality == "rd" else 70.0)
    )
    gain = 20.0 if modality == "rd" else 10.0
    return MapScaling.from_levels(modality, gain, low, low + float(span))


def fit_from_maps(
    maps: np.ndarray,
    modality: str,
    *,
    low_percentile: float = 50.0,
    high_percentile: float = 99.99,
    gain_db: float | None = None,
) -> MapScaling:
    """Fit a :class:`MapScaling` to example maps: the ``low_percentile`` of the dB values
    (median: the noise floor, most cells hold noise) maps to sigmoid(-3), the
    ``high_percentile`` (strong returns) to sigmoid(+3)."""
    if modality not in ("rd", "ra"):
        raise ValueError(f"modality must be 'rd' or 'ra', got {modality!r}")
    if not 0 <= low_percentile < high_percentile <= 100:
        raise ValueError("need 0 <= low_percentile < high_percentile <= 100")
    arr = np.asarray(maps, dtype=np.float32)
    if arr.size == 0 or not np.all(np.isfinite(arr)):
        raise ValueError("maps must be non-empty and finite")
    gain = gain_db if gain_db is not None else (20.0 if modality == "rd" else 10.0)
    db = gain * np.log10(np.maximum(arr.astype(np.float64), 1e-12))
    low, high = np.percentile(db, [low_percentile, high_percentile])
    if not high > low:
        high = low + 1.0
    return MapScaling.from_levels(modality, gain, float(low), float(high))
