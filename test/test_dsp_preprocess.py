"""Map preprocessing: sigmoid squash, inverse, serialisation, fitting, defaults."""

import json

import numpy as np
import pytest

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import (
    MapScaling,
    default_scaling,
    expected_noise_floor_db,
    fit_from_maps,
    range_azimuth_map,
    range_doppler_map,
)

CFG = RadarConfig()


def test_roundtrip_and_range():
    s = default_scaling("rd", CFG)
    x = np.logspace(-3, 4, 200).astype(np.float32)
    y = s(x)
    assert y.dtype == np.float32 and np.all((y > 0) & (y < 1)) and np.all(np.diff(y) > 0)
    np.testing.assert_allclose(s.inverse(y), x, rtol=2e-3)
    assert s(np.zeros(3)).min() >= 0 and s(np.full(3, 1e30)).max() <= 1


def test_serialisation():
    s = default_scaling("ra", CFG)
    d = s.to_dict()
    assert set(d) == {"modality", "gain_db", "offset_db", "scale_db", "floor"}
    assert MapScaling.from_dict(d) == s
    assert MapScaling.from_json(s.to_json()) == s
    json.loads(s.to_json())
    with pytest.raises(ValueError):
        MapScaling.from_dict({"modality": "rd"})
    with pytest.raises(ValueError):
        MapScaling.from_json("{bad")
    with pytest.raises(ValueError):
        MapScaling("rd", 20.0, 0.0, -1.0)


def test_defaults_match_simulated_noise_floor():
    """The noise floor of noise-only maps (sim noise level) lands near sigmoid(-3)."""
    sigma = 32767 * np.sqrt(10 ** ((CFG.noise_power_dbm - CFG.adc_full_scale_dbm) / 10))
    rng = np.random.default_rng(0)
    cube = (
        (rng.standard_normal(CFG.cube_shape) + 1j * rng.standard_normal(CFG.cube_shape))
        * sigma
        / np.sqrt(2)
    ).astype(np.complex64)
    for modality, m in (
        ("rd", range_doppler_map(cube, CFG)),
        ("ra", range_azimuth_map(cube, CFG)),
    ):
        s = default_scaling(modality, CFG)
        gain = 20 if modality == "rd" else 10
        measured = gain * np.log10(np.mean(m))
        assert abs(measured - expected_noise_floor_db(modality, CFG)) < 1.0, modality
        assert 0.02 < float(np.median(s(m))) < 0.1


def test_fit_from_maps():
    rng = np.random.default_rng(1)
    maps = rng.exponential(size=(4, 256, 128)).astype(np.float32)
    maps[:, 10, 10] = 1e4
    s = fit_from_maps(maps, "ra")
    y = s(maps)
    assert abs(np.median(y) - 1 / (1 + np.exp(3))) < 0.01
    assert y[:, 10, 10].min() > 0.9
    with pytest.raises(ValueError):
        fit_from_maps(maps, "xx")
    with pytest.raises(ValueError):
        fit_from_maps(np.array([np.nan]), "rd")
