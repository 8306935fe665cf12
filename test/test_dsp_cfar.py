"""CFAR: thresholds, planted targets, false-alarm rate on noise-only cubes, detection list."""

import numpy as np
import pytest
from helpers.cubes import point_cube

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import (
    DETECTION_DTYPE,
    ca_cfar_2d,
    ca_cfar_alpha,
    detect,
    detections_to_pointcloud_fields,
    os_cfar_2d,
    os_cfar_alpha,
    range_doppler_map,
)

CFG = RadarConfig()


def noise_cubes(n, seed=0):
    rng = np.random.default_rng(seed)
    shape = (n, *CFG.cube_shape)
    return ((rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) * 9.0).astype(
        np.complex64
    )


def test_alpha_formulas():
    n, pfa = np.array([16, 48, 144]), 1e-4
    np.testing.assert_allclose(ca_cfar_alpha(n, pfa), n * (pfa ** (-1.0 / n) - 1))
    # the Beta form at L = 1 equals the closed form
    from scipy import special

    t = 1 / special.betaincinv(n * 1.0, 1.0, pfa) - 1
    np.testing.assert_allclose(n * t, ca_cfar_alpha(n, pfa), rtol=1e-8)
    # OS, L = 1: prod (N-i)/(N-i+alpha) = Pfa
    a = os_cfar_alpha(40, 30, 1e-3)
    i = np.arange(30)
    assert abs(np.prod((40 - i) / (40 - i + a)) - 1e-3) < 1e-9
    # numeric (general L) branch agrees with the closed form at L = 1 when forced through quad:
    # L one ulp above 1 takes the quadrature branch, and Pfa is continuous in L
    a1 = os_cfar_alpha(40, 30, 1e-3, float(np.nextafter(1.0, 2.0)))
    assert a1 == pytest.approx(a, rel=1e-6)
    # more looks per cell: less spread in the cells, so a lower multiplier, still above 1
    a8 = os_cfar_alpha(40, 30, 1e-3, 8.0)
    assert 1.0 < a8 < a


def test_exponential_noise_false_alarm_rate():
    rng = np.random.default_rng(3)
    power = rng.exponential(size=(8, 256, 128)).astype(np.float32)
    for pfa in (1e-3, 1e-2):
        fa = ca_cfar_2d(power, guard=(1, 1), train=(3, 3), pfa=pfa).mask.mean()
        assert pfa / 2 < fa < 2 * pfa, (pfa, fa)
        fa = os_cfar_2d(power, guard=(1, 1), train=(3, 3), pfa=pfa).mask.mean()
        assert pfa / 2 < fa < 2 * pfa, (pfa, fa)


@pytest.mark.parametrize("method", ["ca", "os"])
def test_false_alarm_rate_on_noise_only_cubes(method):
    cubes = noise_cubes(6, seed=1)
    power = range_doppler_map(cubes, CFG) ** 2
    pfa = 1e-3
    if method == "ca":
        mask = ca_cfar_2d(
            power, guard=(2, 2), train=(4, 4), pfa=pfa, num_looks=CFG.num_virtual
        ).mask
    else:
        mask = os_cfar_2d(
            power, guard=(2, 2), train=(3, 3), pfa=pfa, num_looks=CFG.num_virtual
        ).mask
    fa = mask.mean()
    assert pfa / 2 < fa < 2 * pfa, f"{method}: false-alarm rate {fa:.2e} vs design {pfa:.0e}"


@pytest.mark.parametrize("method", ["ca", "os"])
def test_planted_targets_found(method):
    targets = [(2.0, 0.0, 0.3, 5.0), (6.0, 1.5, -0.5, 3.0), (11.0, -2.5, 0.9, 4.0)]
    cube = point_cube(CFG, targets, noise=9.0, seed=2)
    det = detect(cube, CFG, method=method, pfa=1e-5, doppler_compensation=True)
    assert det.dtype == DETECTION_DTYPE
    for r, v, th, _ in targets:
        k = round(r / CFG.range_resolution_m)
        d = CFG.num_chirps // 2 + round(v / CFG.velocity_resolution_mps)
        hit = det[(abs(det["range_bin"] - k) <= 1) & (abs(det["doppler_bin"] - d) <= 1)]
        assert hit.size >= 1, (method, r, v)
        best = hit[np.argmax(hit["snr_db"])]
        assert abs(best["angle_rad"] - th) <= CFG.angle_bins_rad[1] - CFG.angle_bins_rad[0] + 1e-6
        assert best["snr_db"] > 10
        assert abs(best["range_m"] - r) <= CFG.range_resolution_m
    assert det.size <= len(targets) + 3  # peak grouping: few extra cells
    # batched: frame index set, same detections per frame
    batch = detect(np.stack([cube, cube]), CFG, method=method, pfa=1e-5)
    assert set(batch["frame"]) == {0, 1} and (batch["frame"] == 1).sum() == det.size


def test_pointcloud_fields():
    det = np.zeros(2, DETECTION_DTYPE)
    det["range_m"] = [2.0, 3.0]
    det["angle_rad"] = [0.0, np.pi / 6]
    det["radial_velocity_mps"] = [1.0, -1.0]
    det["snr_db"] = [20.0, 12.0]
    pc = detections_to_pointcloud_fields(det)
    assert pc.dtype.names == ("x", "y", "z", "velocity", "snr")
    assert all(pc.dtype[n] == np.float32 for n in pc.dtype.names)
    np.testing.assert_allclose(pc["x"], [2.0, 3.0 * np.cos(np.pi / 6)], rtol=1e-6)
    np.testing.assert_allclose(pc["y"], [0.0, 1.5], atol=1e-6)
    np.testing.assert_array_equal(pc["z"], 0)
    with pytest.raises(ValueError):
        detections_to_pointcloud_fields(np.zeros(3))


def test_cfar_bad_arguments():
    p = np.ones((256, 128), np.float32)
    for kwargs in (
        dict(pfa=0.0),
        dict(pfa=1.5),
        dict(guard=(-1, 0)),
        dict(train=(0, 0)),
        dict(num_looks=0),
    ):
        with pytest.raises(ValueError):
            ca_cfar_2d(p, **kwargs)
    with pytest.raises(ValueError):
        ca_cfar_2d(-p)
    with pytest.raises(ValueError):
        ca_cfar_2d(np.ones(5))
    with pytest.raises(ValueError):
        os_cfar_2d(p, rank_fraction=0)
    with pytest.raises(ValueError):
        detect(noise_cubes(1)[0], CFG, method="xx")


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize(
    "guard,train,cols",
    [
        ((2, 2), (4, 4), 17),
        ((0, 1), (3, 0), 17),
        ((1, 0), (0, 2), 17),
        ((3, 1), (2, 5), 17),
        ((0, 0), (1, 1), 17),
        ((1, 4), (6, 11), 41),
    ],
)
def test_ca_noise_equals_brute_force_ring_mean(guard, train, cols, compiled, monkeypatch):
    """Noise estimate = mean of the training ring, cell by cell (Doppler wraps, range is
    truncated), on a map with 60 dB outliers (a cancellation trap for running sums); the
    compiled kernel and the numpy path (without numba) alike.  (1, 4) / (6, 11): a 31-column
    window (5 binary terms: 2 passes of 4), 11-wide sides (3 terms each) and a 15-row ring
    (4 passes of 4 rows, the last padded)."""
    from radar_repr_ros.dsp import fused

    if compiled:
        pytest.importorskip("numba")
    else:
        monkeypatch.setattr(fused, "_numba_ok", False)
    rng = np.random.default_rng(3)
    rows = 23
    p = rng.exponential(size=(2, rows, cols)) * np.where(
        rng.random((2, rows, cols)) < 0.05, 1e6, 1
    )
    res = ca_cfar_2d(p.astype(np.float32), guard=guard, train=train, pfa=1e-3, num_looks=2.0)
    p32 = p.astype(np.float32).astype(np.float64)
    (g0, g1), (t0, t1) = guard, train
    o0, o1 = g0 + t0, g1 + t1
    for f in range(2):
        for k in range(rows):
            for d in range(cols):
                cells = [
                    p32[f, r, dd % cols]
                    for r in range(max(0, k - o0), min(rows, k + o0 + 1))
                    for dd in range(d - o1, d + o1 + 1)
                    if abs(r - k) > g0 or abs(dd - d) > g1
                ]
                mean = sum(cells) / len(cells)
                assert abs(res.noise[f, k, d] - mean) <= 1e-6 * mean, (f, k, d)
                alpha = ca_cfar_alpha(len(cells), 1e-3, 2.0)
                assert abs(res.threshold[f, k, d] - alpha * mean) <= 1e-6 * alpha * mean
                assert (
                    res.mask[f, k, d] == (p32[f, k, d] > alpha * mean)
                    or abs(p32[f, k, d] - alpha * mean) <= 1e-6 * alpha * mean
                )


@pytest.mark.parametrize("side", [-1, 1])
def test_target_at_the_doppler_wrap_is_one_detection(side):
    """A target between the last and the first Doppler bin (|v| just above v_max aliases
    there): its main lobe straddles columns C-1 and 0, which are neighbours on the circular
    Doppler axis, so the 3x3 local-maximum grouping must keep exactly one cell, the larger.
    (Grouping with the Doppler edge treated as an edge keeps both.)"""
    dv, c = CFG.velocity_resolution_mps, CFG.num_chirps
    v_max = c // 2 * dv
    # 0.4 bin beyond the edge: the peak is 0.4 bin from column 0 (side -1) or column C-1
    v = -v_max - 0.4 * dv if side < 0 else v_max - 0.6 * dv
    r = 3.0
    cube = point_cube(CFG, [(r, v, 0.1, 30.0)], noise=1.0, seed=11)
    det = detect(cube, CFG, pfa=1e-4)
    k = round(r / CFG.range_resolution_m)
    near = det[np.abs(det["range_bin"] - k) <= 1]
    assert len(near) == 1, near[["range_bin", "doppler_bin"]]
    assert near["doppler_bin"][0] == (0 if side < 0 else c - 1)
    assert abs(near["range_bin"][0] - k) <= 1
