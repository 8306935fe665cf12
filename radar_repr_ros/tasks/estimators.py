"""One interface for every downstream-task estimator: classical radar processing and learned heads.

``radar-repr evaluate``, the task node and the baseline node treat every Table II row alike
("radar", "RDVAE", "RAVAE", "CVAE", "CVAE+FFT", "RD+RAVAE": :data:`radar_repr_ros.rows.ROW_NAMES`):
each is an :class:`Estimator` that declares which inputs it needs (``cubes``, ``rd``, ``ra``) and
maps a :class:`FrameBatch` to per-task estimates.  The caller computes only the inputs some
estimator needs, once per batch.  Pure numpy here; the learned estimators live in
:mod:`radar_repr_ros.models` (torch) and are imported lazily.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.rows import CALIBRATED_ROW, ROW_NAMES, ROWS
from radar_repr_ros.tasks.baselines import (
    DEFAULT_MIN_RANGE_M,
    TARGET_MAX_RANGE_M,
    classical_baselines,
)
from radar_repr_ros.tasks.ground_truth import TASKS

if TYPE_CHECKING:  # annotation only: the DSP is imported where the estimator runs
    from radar_repr_ros.dsp.calibration import ArrayCalibration

__all__ = [
    "TASKS",
    "INPUTS",
    "FrameBatch",
    "Estimator",
    "ClassicalEstimator",
    "CalibratedClassicalEstimator",
    "LEARNED_ROWS",
    "ROW_NAMES",
]

#: Inputs an estimator may need; ``FrameBatch`` fields of the same names.
INPUTS = frozenset({"cubes", "rd", "ra"})
#: Row names of the learned models, keyed by model kind (:mod:`radar_repr_ros.rows`).
LEARNED_ROWS = ROWS


@dataclass
class FrameBatch:
    """N radar frames and whatever has been computed from them.

    Attributes:
        config: radar configuration of the frames.
        stamps_ns: (N,) int64 frame header stamps (start of the first chirp).
        cubes: (N, C, V, S) complex64 ADC cubes, or None.
        rd: (N, R, D) float32 raw RD maps (mean amplitude, ADC counts; ``RadarDSP.maps``), or None.
        ra: (N, R, A) float32 raw Capon RA maps (power, counts^2), or None.
    """

    config: RadarConfig
    stamps_ns: np.ndarray
    cubes: np.ndarray | None = None
    rd: np.ndarray | None = None
    ra: np.ndarray | None = None

    def __len__(self) -> int:
        return int(np.asarray(self.stamps_ns).shape[0])

    def require(self, needs: frozenset[str], who: str) -> None:
        """ValueError naming ``who`` when an input it needs is missing or has the wrong length."""
        n = len(self)
        for name in sorted(needs):
            value = getattr(self, name)
            if value is None:
                raise ValueError(
                    f"estimator {who!r} needs {name!r} in the FrameBatch, which has none"
                )
            if np.asarray(value).shape[0] != n:
                raise ValueError(
                    f"FrameBatch.{name} has {np.asarray(value).shape[0]} frames, stamps {n}"
                )


@runtime_checkable
class Estimator(Protocol):
    """Anything that turns a :class:`FrameBatch` into per-task estimates."""

    name: str  # Table II row: one of rows.ROW_NAMES ("radar", "RDVAE", ...), or a "+FT"/"+cal" one
    needs: frozenset[str]  # subset of INPUTS

    def estimate(self, batch: FrameBatch) -> dict[str, np.ndarray]:
        """``{task: (N,) float64}`` in SI units (m, m/s, m, rad); NaN = no estimate."""
        ...


class ClassicalEstimator:
    """The paper's classical radar processing (row "radar"): highest gated peak of the RA map
    for the distances and the angle, of the RD map for the forward velocity
    (:func:`radar_repr_ros.tasks.baselines.classical_baselines`)."""

    name = "radar"
    needs = frozenset({"rd", "ra"})

    def __init__(
        self,
        min_range_m: float = DEFAULT_MIN_RANGE_M,
        target_max_range_m: float = TARGET_MAX_RANGE_M,
        subbin: bool = False,
    ) -> None:
        self.min_range_m = float(min_range_m)
        self.target_max_range_m = float(target_max_range_m)
        self.subbin = bool(subbin)

    def __repr__(self) -> str:
        return (
            f"ClassicalEstimator(min_range_m={self.min_range_m}, "
            f"target_max_range_m={self.target_max_range_m}, subbin={self.subbin})"
        )

    def estimate(self, batch: FrameBatch) -> dict[str, np.ndarray]:
        batch.require(self.needs, self.name)
        return self._from_maps(batch.config, batch.rd, batch.ra, len(batch))

    def _from_maps(
        self, config: RadarConfig, rd: Any, ra: Any, n: int, range_bias_m: float = 0.0
    ) -> dict[str, np.ndarray]:
        """The four estimates (n,) of the maps; ``range_bias_m`` (what the board adds to every
        range) moves the range gate onto the true range and is taken off the distances."""
        est = classical_baselines(
            config,
            rd,
            ra,
            min_range_m=self.min_range_m + range_bias_m,
            target_max_range_m=self.target_max_range_m + range_bias_m,
            subbin=self.subbin,
        )
        out = {t: np.asarray(est[t], np.float64).reshape(n) for t in TASKS if t in est}
        if range_bias_m:
            for task in ("distance", "target_distance"):
                if task in out:
                    out[task] = out[task] - range_bias_m
        return out


class CalibratedClassicalEstimator(ClassicalEstimator):
    """Row "radar+cal": the paper's classical processing on the maps of a calibrated array.

    Its own :class:`radar_repr_ros.dsp.RadarDSP` corrects every cube's channels with
    ``calibration`` (so it needs the cubes, not the shared maps), and the board's range bias is
    removed: from the distances it reports, and from the range gate, which applies to the true
    range (``min_range_m`` and ``target_max_range_m`` as for "radar")."""

    name = CALIBRATED_ROW
    needs = frozenset({"cubes"})

    def __init__(
        self,
        calibration: ArrayCalibration,
        min_range_m: float = DEFAULT_MIN_RANGE_M,
        target_max_range_m: float = TARGET_MAX_RANGE_M,
        subbin: bool = False,
        backend: str = "auto",
    ) -> None:
        super().__init__(min_range_m, target_max_range_m, subbin)
        self.calibration = calibration
        self.backend = backend
        self._dsp: dict[str, Any] = {}  # one RadarDSP per config (JSON)

    def __repr__(self) -> str:
        return (
            f"CalibratedClassicalEstimator(range_bias_m={self.calibration.range_bias_m:.4f}, "
            f"min_range_m={self.min_range_m}, target_max_range_m={self.target_max_range_m})"
        )

    def estimate(self, batch: FrameBatch) -> dict[str, np.ndarray]:
        from radar_repr_ros.dsp import RadarDSP

        batch.require(self.needs, self.name)
        key = batch.config.to_json()
        if key not in self._dsp:
            self._dsp[key] = RadarDSP(
                batch.config, backend=self.backend, calibration=self.calibration
            )
        rd, ra = self._dsp[key].maps(batch.cubes)
        return self._from_maps(batch.config, rd, ra, len(batch), self.calibration.range_bias_m)
