"""Classical baselines on synthetic maps with planted peaks at known bins."""

import math

import numpy as np
import pytest

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.tasks.baselines import (
    classical_baselines,
    forward_velocity,
    peak_bins,
    range_gate,
    target_angle,
    target_distance,
    target_peak,
    wall_distance,
)

CFG = RadarConfig()
DR = CFG.range_resolution_m  # 0.0731 m
DV = CFG.velocity_resolution_mps  # 0.069 m/s


def floor_map(seed=0, n=None):
    rng = np.random.default_rng(seed)
    shape = (256, 128) if n is None else (n, 256, 128)
    return rng.uniform(0.0, 1.0, shape).astype(np.float32)


def test_axes_by_hand():
    # B = 50e12 * 256 / 6.24e6 = 2.0513 GHz; dR = c / 2B
    assert DR == pytest.approx(0.0730744, rel=1e-6)
    assert 27 * DR == pytest.approx(1.973, abs=5e-4)


def test_wall_distance_planted_peak():
    m = floor_map()
    m[27, 80] = 50.0
    assert wall_distance(m, CFG) == pytest.approx(27 * DR, abs=1e-12)
    assert np.asarray(wall_distance(m, CFG)).shape == ()


def test_forward_velocity_sign():
    m = floor_map()
    m[40, 64 + 10] = 50.0  # receding at +10 dv -> moving backwards: forward velocity -10 dv
    assert forward_velocity(m, CFG) == pytest.approx(-10 * DV, abs=1e-12)
    assert forward_velocity(m, CFG) == pytest.approx(-CFG.doppler_bins_mps[74], abs=1e-12)
    m2 = floor_map(1)
    m2[40, 64 - 10] = 50.0  # a wall approaching at 0.69 m/s: flying forward at +0.69 m/s
    assert forward_velocity(m2, CFG) == pytest.approx(10 * DV, abs=1e-12)
    m3 = floor_map(2)
    m3[40, 64] = 50.0
    assert forward_velocity(m3, CFG) == 0.0


def test_target_distance_and_angle():
    m = floor_map()
    m[27, 80] = 50.0
    d, a = target_peak(m, CFG)
    assert d == pytest.approx(27 * DR) and a == pytest.approx(16 * math.pi / 128)  # pi / 8, left
    assert a == pytest.approx(CFG.angle_bins_rad[80])
    m[27, 80] = 0.0
    m[27, 40] = 50.0  # 24 bins right of boresight: -3 pi / 16
    assert target_angle(m, CFG) == pytest.approx(-3 * math.pi / 16)


def test_range_gate_excludes_leakage_bins():
    m = floor_map()
    m[27, 80] = 50.0
    m[2, 64] = 1000.0  # self-leakage / DC at 0.15 m, much stronger
    assert wall_distance(m, CFG) == pytest.approx(27 * DR)
    assert target_distance(m, CFG) == pytest.approx(27 * DR)
    assert forward_velocity(m, CFG) == pytest.approx(-16 * DV)  # RD-shaped map: col 80
    # a smaller gate lets it through: it is the highest peak
    assert wall_distance(m, CFG, min_range_m=0.1) == pytest.approx(2 * DR)
    # boundaries with the default 0.3 m gate: bin 4 (0.292 m) out, bin 5 (0.365 m) in
    gate = range_gate(CFG)
    assert not gate[4] and gate[5]
    # mirrored at the top (bin N - k is beat frequency -k): 256 dR - r >= 0.3 m keeps bin 251
    # (18.34 m) and drops 252 (18.41 m), where the wrapped DC / leakage main lobe sits
    assert gate[251] and not gate[252] and not gate[255]
    wrapped = m.copy()
    wrapped[254, 64] = 900.0
    assert wall_distance(wrapped, CFG) == pytest.approx(27 * DR)
    m[4, 10] = 500.0
    assert wall_distance(m, CFG) == pytest.approx(27 * DR)
    m[5, 10] = 400.0
    assert wall_distance(m, CFG) == pytest.approx(5 * DR)


def test_target_window_ignores_stronger_peak_beyond_5m():
    m = floor_map()
    m[27, 80] = 50.0
    m[100, 30] = 200.0  # 7.31 m, stronger
    assert wall_distance(m, CFG) == pytest.approx(100 * DR)  # (i) searches all ranges
    assert target_distance(m, CFG) == pytest.approx(27 * DR)
    assert target_angle(m, CFG) == pytest.approx(CFG.angle_bins_rad[80])
    # window edge: bin 68 = 4.969 m inside, bin 69 = 5.042 m outside
    m[69, 0] = 150.0
    assert target_distance(m, CFG) == pytest.approx(27 * DR)
    m[68, 0] = 100.0
    assert target_distance(m, CFG) == pytest.approx(68 * DR)
    assert target_angle(m, CFG) == pytest.approx(-math.pi / 2)


def test_batched_db_invariance_and_dict():
    maps = floor_map(n=3)
    peaks = [(27, 80), (60, 10), (200, 127)]
    for i, (r, c) in enumerate(peaks):
        maps[i, r, c] = 50.0
    d = wall_distance(maps, CFG)
    assert d.shape == (3,)
    np.testing.assert_allclose(d, [27 * DR, 60 * DR, 200 * DR])
    np.testing.assert_allclose(wall_distance(10 * np.log10(maps + 1e-6), CFG), d)  # dB: same bins
    t = target_distance(maps, CFG)
    assert t[0] == pytest.approx(27 * DR) and t[1] == pytest.approx(60 * DR)
    assert t[2] < 5.0  # the 14.6 m peak is out of the window: the best floor bin inside wins
    res = classical_baselines(CFG, rd_maps=maps, ra_maps=maps)
    assert set(res) == {"distance", "velocity", "target_distance", "target_angle"}
    np.testing.assert_allclose(res["velocity"], -(np.array([80, 10, 127]) - 64) * DV)
    assert set(classical_baselines(CFG, rd_maps=maps)) == {"velocity"}


def test_constant_map_has_no_peak():
    m = np.ones((2, 256, 128), np.float32)
    m[1, 30, 70] = 2.0
    d = wall_distance(m, CFG)
    assert math.isnan(d[0]) and d[1] == pytest.approx(30 * DR)
    _r, _c, found = peak_bins(m, CFG, "RA")
    np.testing.assert_array_equal(found, [False, True])


def test_subbin_parabolic_option():
    k = np.arange(256)[:, None]
    j = np.arange(128)[None, :]
    m = (100.0 - (k - 27.3) ** 2 - (j - 80.25) ** 2).astype(np.float64)  # an exact parabola (dB)
    assert wall_distance(m, CFG) == pytest.approx(27 * DR)  # default OFF: bin centre
    assert wall_distance(m, CFG, subbin=True) == pytest.approx(27.3 * DR, abs=1e-9)
    assert target_angle(m, CFG, subbin=True) == pytest.approx(16.25 * math.pi / 128, abs=1e-9)
    assert forward_velocity(m, CFG, subbin=True) == pytest.approx(-16.25 * DV, abs=1e-9)


def test_bad_input_raises():
    good = floor_map()
    with pytest.raises(ValueError, match="shape"):
        wall_distance(good[:, :64], CFG)
    with pytest.raises(ValueError, match="shape"):
        wall_distance(good[0], CFG)
    with pytest.raises(ValueError, match="shape"):
        forward_velocity(good.T, CFG)
    bad = good.copy()
    bad[3, 3] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        forward_velocity(bad, CFG)
    with pytest.raises(ValueError, match="real"):
        wall_distance(good.astype(np.complex64), CFG)
    with pytest.raises(ValueError):
        wall_distance(good, CFG, min_range_m=-0.1)
    with pytest.raises(ValueError, match="keeps no range bin"):
        wall_distance(good, CFG, min_range_m=30.0)
    with pytest.raises(ValueError):
        target_distance(good, CFG, min_range_m=2.0, max_range_m=1.0)
    with pytest.raises(ValueError):
        peak_bins(good, CFG, "AD")
    # RA and RD column counts come from different config fields
    cfg64 = CFG.replace(num_angle_bins=64)
    m64 = good[:, :64].copy()
    m64[27, 40] = 50.0
    assert target_angle(m64, cfg64) == pytest.approx(8 * math.pi / 64)
    with pytest.raises(ValueError, match="Doppler"):
        forward_velocity(good[:, :64], cfg64)


def test_end_to_end_against_ground_truth_geometry():
    """Maps planted at the true wall range / Doppler: the baseline error is the bin
    quantization."""
    from radar_repr_ros.tasks.metrics import error_stats

    rng = np.random.default_rng(5)
    truth_d = rng.uniform(0.5, 15.0, 20)
    truth_v = rng.uniform(-3.0, 3.0, 20)
    ra = floor_map(n=20)
    rd = floor_map(seed=1, n=20)
    for i in range(20):
        ra[i, int(round(truth_d[i] / DR)), 64] = 50.0
        rd[i, int(round(truth_d[i] / DR)), 64 - int(round(truth_v[i] / DV))] = 50.0  # radial = -v
    res = classical_baselines(CFG, rd_maps=rd, ra_maps=ra)
    sd = error_stats(res["distance"], truth_d)
    sv = error_stats(res["velocity"], truth_v)
    assert sd.count == 20 and np.max(np.abs(res["distance"] - truth_d)) <= DR / 2 + 1e-12
    assert np.max(np.abs(res["velocity"] - truth_v)) <= DV / 2 + 1e-12
    assert sd.rmse < DR / 2 and sv.rmse < DV / 2
