"""RadarConfig: every derived quantity against the numbers derived by hand in docs/design.md
section 3."""

import json
import math

import numpy as np
import pytest

from radar_repr_ros.config import ConfigError, RadarConfig

C = 299_792_458.0


def test_derived_values_match_hand_derivation():
    cfg = RadarConfig()
    # sampling time = 256 / 6.24 Msps
    assert cfg.sampling_time_s == pytest.approx(41.03e-6, abs=0.01e-6)
    # sampled bandwidth = 50e12 Hz/s * 41.03 us
    assert cfg.sampled_bandwidth_hz == pytest.approx(2.051e9, rel=1e-3)
    assert cfg.range_resolution_m == pytest.approx(0.0731, abs=1e-4)
    assert cfg.max_range_m == pytest.approx(18.71, abs=0.01)
    # centre of the sampled sweep: 77 GHz + 50e12 * (11 us + 41.03 us / 2)
    assert cfg.center_frequency_hz == pytest.approx(78.58e9, rel=1e-4)
    assert cfg.wavelength_m == pytest.approx(3.815e-3, abs=1e-6)
    assert cfg.chirp_period_s == pytest.approx(108e-6)
    assert cfg.same_tx_period_s == pytest.approx(216e-6)
    assert cfg.active_frame_time_s == pytest.approx(27.6e-3, abs=0.1e-3)
    assert cfg.max_velocity_mps == pytest.approx(4.42, abs=0.01)
    assert cfg.velocity_resolution_mps == pytest.approx(0.069, abs=0.001)
    assert cfg.num_virtual == 8
    assert cfg.angular_resolution_rad == pytest.approx(0.25)
    assert cfg.cube_shape == (128, 8, 256)


def test_axes_and_grids():
    cfg = RadarConfig()
    # a target at 2.0 m lands in range bin round(2.0 / dR) = 27
    assert round(2.0 / cfg.range_resolution_m) == 27
    assert cfg.range_bins_m[27] == pytest.approx(27 * 0.07307, abs=1e-3)
    assert cfg.doppler_bins_mps[64] == 0.0
    assert cfg.doppler_bins_mps[0] == pytest.approx(-64 * cfg.velocity_resolution_mps)
    ang = cfg.angle_bins_rad
    assert len(ang) == 128 and ang[64] == 0.0
    assert ang[0] == pytest.approx(-math.pi / 2) and np.all(np.diff(ang) > 0)
    assert cfg.virtual_positions_m[4] == pytest.approx(
        2 * cfg.wavelength_m
    )  # TX1 sits 2 lambda away
    assert cfg.beat_frequency_hz(2.0) == pytest.approx(2 * 50e12 * 2.0 / C)
    t = cfg.chirp_start_times_s()
    assert (
        t.shape == (128, 2)
        and t[1, 0] == pytest.approx(216e-6)
        and t[0, 1] == pytest.approx(108e-6)
    )
    # thermal noise per complex sample: kT0 (-173.98 dBm/Hz) + 10 log10(6.24e6) + NF 15 dB
    assert cfg.noise_power_dbm == pytest.approx(-173.98 + 10 * math.log10(6.24e6) + 15.0, abs=0.02)


@pytest.mark.parametrize(
    "changes, words",
    [
        ({"num_samples": 400}, "beyond the ramp end"),
        ({"adc_start_time_s": 30e-6}, "beyond the ramp end"),
        ({"slope_hz_per_s": 0.0}, "slope_hz_per_s must be positive"),
        ({"slope_hz_per_s": -50e12}, "slope_hz_per_s must be positive"),
        ({"num_chirps": 0}, "num_chirps must be a positive integer"),
        ({"num_rx": 2.5}, "num_rx must be a positive integer"),
        ({"sample_rate_hz": float("nan")}, "sample_rate_hz must be a positive finite"),
        ({"frame_rate_hz": 50.0}, "exceeds the frame period"),
        # issue 34 row 15: bounded memory, stated up front (each evaluation stream keeps a
        # history of frames: 100 maps of 256 x 65536 float32 cells would be 6.4 GB)
        ({"num_angle_bins": 65536}, r"range-azimuth map of 256 x 65536 cells .* 1048576 cells"),
        ({"num_chirps": 8192, "num_tx": 1, "num_rx": 1}, "range-Doppler map of 256 x 8192"),
        ({"num_chirps": 2048, "num_tx": 4, "num_rx": 4}, "larger than the supported 4194304"),
    ],
)
def test_impossible_configs_are_rejected(changes, words):
    with pytest.raises(ConfigError, match=words):
        RadarConfig(**changes)


def test_json_and_yaml_round_trip():
    cfg = RadarConfig(noise_figure_db=12.5, num_chirps=64)
    assert RadarConfig.from_json(cfg.to_json()) == cfg
    assert RadarConfig.from_yaml(cfg.to_yaml()) == cfg
    assert json.loads(cfg.to_json())["num_chirps"] == 64


def test_bad_serialized_configs():
    with pytest.raises(ConfigError, match="unknown radar config key"):
        RadarConfig.from_dict({"num_chrips": 128})
    with pytest.raises(ConfigError, match="not valid JSON"):
        RadarConfig.from_json("{nope")
    with pytest.raises(ConfigError, match="must be a mapping"):
        RadarConfig.from_yaml("- 1\n- 2\n")
