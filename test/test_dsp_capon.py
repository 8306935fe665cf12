"""Capon RA map: agreement with OpenRadar's aoa_capon and a per-bin numpy Capon, angle
placement, options; the reference for every option, the fused engine where it applies."""

import numpy as np
import pytest
from helpers.cubes import point_cube
from helpers.dsp_engines import ENGINE_KINDS, make_dsp
from helpers.openradar import OPENRADAR_MATRIX

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import (
    RadarDSP,
    capon_from_range_fft,
    estimate_tx_doppler_phase,
    range_azimuth_map,
    range_fft,
    steering_matrix,
)

CFG = RadarConfig()


def _scenes():
    rng = np.random.default_rng(5)
    yield (
        "random",
        (rng.standard_normal(CFG.cube_shape) + 1j * rng.standard_normal(CFG.cube_shape)).astype(
            np.complex64
        ),
    )
    yield (
        "points",
        point_cube(
            CFG,
            [
                (2.0, 0.0, 0.4, 30.0),
                (5.0, 1.0, -0.7, 10.0),
                (5.0, -2.0, 0.1, 8.0),
                (9.0, 0.5, 1.2, 20.0),
            ],
            noise=1.0,
            seed=1,
        ),
    )
    yield (
        "strong",
        point_cube(CFG, [(3.0, 0.3, -0.2, 300.0), (3.3, 0.0, 0.5, 100.0)], noise=0.5, seed=2),
    )


@OPENRADAR_MATRIX
@pytest.mark.parametrize(
    "name,cube", list(_scenes()), ids=lambda v: v if isinstance(v, str) else ""
)
def test_matches_openradar_aoa_capon(openradar, name, cube):
    # loading 0 (OpenRadar has none): the reference engine only
    ours = range_azimuth_map(cube, CFG, forward_backward=True, diagonal_loading=0.0)
    # OpenRadar gets our range FFT (its input): this compares the Capon stages alone
    ref = openradar(range_fft(cube, CFG))
    assert ours.shape == ref.shape == (256, 128)
    rel = np.abs(ours - ref) / np.abs(ref)
    assert rel.max() < 1e-3, f"{name}: max relative error {rel.max():.2e}"
    np.testing.assert_array_equal(np.argmax(ours, axis=1), np.argmax(ref, axis=1))


@pytest.mark.parametrize("kind", ENGINE_KINDS)
@pytest.mark.parametrize("theta", [-1.2, -0.6, -0.2, 0.0, 0.35, 0.8, 1.3])
def test_static_target_angle_bin(theta, kind):
    r = 4.0
    cube = point_cube(CFG, [(r, 0.0, theta, 10.0)], noise=0.5, seed=3)
    ra = make_dsp(kind, CFG).ra(cube)
    k = int(np.argmax(ra.max(axis=1)))
    assert k == round(r / CFG.range_resolution_m)
    j = int(np.argmax(ra[k]))
    expect = int(np.argmin(np.abs(CFG.angle_bins_rad - theta)))
    assert abs(j - expect) <= 1


@pytest.mark.parametrize("v,theta", [(2.0, 0.3), (-3.0, -0.5), (3.5, 0.0), (1.0, -1.0)])
def test_moving_target_needs_doppler_compensation(v, theta):
    r = 6.0
    cube = point_cube(CFG, [(r, v, theta, 10.0)], noise=0.3, seed=4)
    k = round(r / CFG.range_resolution_m)
    expect = int(np.argmin(np.abs(CFG.angle_bins_rad - theta)))
    ra = range_azimuth_map(cube, CFG, doppler_compensation=True)
    # RadarDSP with the same option runs the reference: the same array
    dsp = make_dsp("reference", CFG, doppler_compensation=True)
    assert RadarDSP(CFG, doppler_compensation=True).engine == "reference"
    np.testing.assert_array_equal(dsp.ra(cube), ra)
    assert abs(int(np.argmax(ra[k])) - expect) <= 1
    # the estimated phase step is 2 pi f_D T_same
    phi = estimate_tx_doppler_phase(range_fft(cube, CFG))[k]
    want = 2 * np.pi * (2 * v / CFG.wavelength_m) * CFG.same_tx_period_s
    assert abs(np.angle(np.exp(1j * (phi - want)))) < 0.05


def test_clutter_removal_and_batch():
    static = point_cube(CFG, [(3.0, 0.0, 0.5, 50.0)])
    mover = point_cube(CFG, [(3.0, 1.5, -0.4, 5.0)], noise=0.2, seed=6)
    cube = static + mover
    k = round(3.0 / CFG.range_resolution_m)
    plain = range_azimuth_map(cube, CFG)
    clean = range_azimuth_map(cube, CFG, clutter_removal=True, doppler_compensation=True)

    def near(th):
        return int(np.argmin(np.abs(CFG.angle_bins_rad - th)))

    assert abs(int(np.argmax(plain[k])) - near(0.5)) <= 1
    assert abs(int(np.argmax(clean[k])) - near(-0.4)) <= 1
    batch = np.stack([cube, static + 0.1])
    out = range_azimuth_map(batch, CFG)
    np.testing.assert_array_equal(out[0], plain)
    # the same options from a (batched) range FFT
    y = range_fft(batch, CFG)
    both = capon_from_range_fft(y, CFG, clutter_removal=True, doppler_compensation=True)
    np.testing.assert_array_equal(both[0], clean)


@pytest.mark.parametrize("kind", ENGINE_KINDS)
def test_loading_and_empty_bins(kind):
    dsp = make_dsp(kind, CFG, diagonal_loading=1e-2)
    cube = point_cube(CFG, [(2.0, 0.0, 0.0, 10.0)])  # noise-free: rank-1 covariances
    ra = dsp.ra(cube)
    assert np.all(np.isfinite(ra)) and ra.dtype == np.float32
    zero = np.zeros(CFG.cube_shape, np.complex64)
    assert np.all(dsp.ra(zero) == 0)
    with pytest.raises(ValueError):
        capon_from_range_fft(range_fft(cube, CFG), CFG, diagonal_loading=-1.0)
    with pytest.raises(ValueError, match="diagonal_loading"):
        range_azimuth_map(cube, CFG, diagonal_loading=float("nan"))
    with pytest.raises(ValueError, match="diagonal_loading"):
        RadarDSP(CFG, diagonal_loading=-1.0)


@pytest.mark.parametrize(
    "fb,kind", [(False, "reference")] + [(True, kind) for kind in ENGINE_KINDS]
)
def test_matches_plain_numpy_capon(fb, kind):
    """Both covariance paths (complex, and the real unitary-transformed FB one) against a
    direct per-bin numpy Capon with loading."""
    cube = point_cube(CFG, [(3.0, 0.5, 0.3, 20.0), (8.0, -1.0, -0.9, 5.0)], noise=1.0, seed=9)
    y = range_fft(cube, CFG).astype(np.complex128)
    a = steering_matrix(CFG, np.complex128)
    ref = np.empty((256, 128))
    for k in range(256):
        r = y[k] @ y[k].conj().T / y.shape[-1]
        if fb:
            r = 0.5 * (r + r[::-1, ::-1].conj())
        r = r + 0.05 * np.trace(r).real / 8 * np.eye(8)
        ri = np.linalg.inv(r)
        ref[k] = 1 / np.einsum("jv,vw,jw->j", a.conj(), ri, a).real
    dsp = make_dsp(kind, CFG, forward_backward=fb, diagonal_loading=0.05)
    # float64 throughout: the reference agrees to the float32 rounding of its output
    rtol = 1e-7 if kind == "reference" else 1e-4
    np.testing.assert_allclose(dsp.ra(cube), ref, rtol=rtol)
    # and from the range FFT (the (K, V, C) entry point)
    np.testing.assert_allclose(dsp.capon_from_range_fft(range_fft(cube, CFG)), ref, rtol=rtol)
