"""The DSP engines under test: every physics test runs on the float64 reference and on the
fused float32 engine with each FFT backend, through the one public object, ``RadarDSP``."""

from __future__ import annotations

from typing import Any

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import RadarDSP

#: (engine, FFT backend) pairs, as pytest ids "reference", "fused-torch", "fused-numpy"
ENGINE_KINDS = ("reference", "fused-torch", "fused-numpy")


def make_dsp(kind: str, config: RadarConfig, **options: Any) -> RadarDSP:
    """A ``RadarDSP`` of the given kind; asserts that the requested engine really runs."""
    engine, _, backend = kind.partition("-")
    dsp = RadarDSP(config, engine=engine, backend=backend or "auto", **options)
    assert dsp.engine == engine, (kind, dsp.engine)
    if backend:
        assert dsp.backend == backend
    return dsp
