"""The compiled kernels (numba) and the fused engine of RadarDSP, against independent numpy
and the float64 reference."""

import math

import numpy as np
import pytest
from helpers.cubes import point_cube, reference_rd

from radar_repr_ros import dsp
from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import RadarDSP

pytest.importorskip("numba")
from radar_repr_ros.dsp import fused as fused_pkg  # noqa: E402
from radar_repr_ros.dsp.fused import jit, kernels_capon  # noqa: E402
from radar_repr_ros.dsp.fused.engine import trig_factorisation  # noqa: E402
from radar_repr_ros.dsp.reference import fb_quadratic_form_weights  # noqa: E402

CFG = RadarConfig()


def _spd(rng, b, v, rank=None):
    """b random symmetric positive (semi-)definite v x v matrices, (b, v, v) float64."""
    a = rng.standard_normal((b, v, rank or 2 * v))
    return a @ a.swapaxes(1, 2)


def _pack(m):
    iu, ju = np.triu_indices(m.shape[-1])
    return np.ascontiguousarray(m[:, iu, ju].T)  # (P, B)


def test_capon_inverse_equals_numpy_inverse_and_flags_bad_bins():
    rng = np.random.default_rng(0)
    v, b = 8, 37  # an odd number of bins: the SIMD tail runs
    r = _spd(rng, b, v)
    r[3] = 0.0  # empty bin: all-zero data
    r[5, 2, 2] = np.nan  # non-finite
    r[7] = _spd(rng, 1, v, rank=3)[0]  # rank 3: singular without loading
    scale, loading = 0.25, 1e-2
    g = _pack(r)
    packed = np.empty_like(g)
    status = np.empty(b, np.int8)
    worst = kernels_capon.capon_inverse(g.copy(), v, scale, loading, packed, status)
    assert worst == jit.STATUS_NONFINITE  # the largest status of all bins
    want = np.full(b, jit.STATUS_OK)
    want[3], want[5] = jit.STATUS_EMPTY, jit.STATUS_NONFINITE
    np.testing.assert_array_equal(status, want)  # rank 3 is fine *with* loading
    for i in range(b):
        if want[i] != jit.STATUS_OK:
            continue
        rs = r[i] * scale
        ref = np.linalg.inv(rs + loading * np.trace(rs) / v * np.eye(v))
        np.testing.assert_allclose(
            _pack(ref[None])[:, 0], packed[:, i], rtol=1e-9, atol=1e-12 * np.abs(ref).max()
        )
    np.testing.assert_array_equal(packed[:, 3], _pack(np.eye(v)[None])[:, 0])
    # without loading the rank-3 bin is not positive definite
    kernels_capon.capon_inverse(g.copy(), v, scale, 0.0, packed, status)
    assert status[7] == jit.STATUS_SINGULAR and status[0] == jit.STATUS_OK
    good = np.delete(np.arange(b), [3, 5, 7])
    assert (
        kernels_capon.capon_inverse(
            g[:, good].copy(), v, scale, 0.0, packed[:, : good.size], status[: good.size]
        )
        == jit.STATUS_OK
    )


def test_reciprocal_f32_rounds_once_more_than_float64():
    """1 / float32(q) within 2 float32 ulps of the float64 reciprocal; 0 -> Inf, NaN stays."""
    rng = np.random.default_rng(3)
    q = np.exp(rng.uniform(-60, 60, size=(37, 19)))  # 1e-26 .. 1e26, an odd SIMD tail
    q[0, 0], q[1, 1], q[2, 2] = 0.0, np.nan, 4.0
    out = np.empty(q.shape, np.float32)
    kernels_capon.reciprocal_f32(q, out)
    ref = 1.0 / q[3:]
    assert np.max(np.abs(out[3:] / ref - 1.0)) <= 2.0**-23
    assert out[0, 0] == np.inf and np.isnan(out[1, 1]) and out[2, 2] == 0.25
    # outside float32's range: q above it rounds to Inf (power 0), q below its normal range
    # still within 2e-7 of the float64 reciprocal where that is representable
    edge = np.array([[3.5e38, 1e300, 3e-39, -2.0, -np.inf]])
    out = np.empty(edge.shape, np.float32)
    kernels_capon.reciprocal_f32(edge, out)
    assert out[0, 0] == 0.0 and out[0, 1] == 0.0 and out[0, 3] == -0.5 and out[0, 4] == 0.0
    assert abs(out[0, 2] / (1.0 / 3e-39) - 1.0) < 2e-7


def test_quadratic_form_trig_factorisation_is_exact():
    """On the ULA the 36 packed steering products are an exact integer map of the 15 terms
    (1, cos k psi, sin k psi), psi = pi sin(theta): worked out by hand for two entries."""
    v, a = CFG.num_virtual, CFG.num_angle_bins
    w = np.asarray(fb_quadratic_form_weights(CFG)).reshape(v, v, a)
    iu, ju = np.triu_indices(v)
    w_packed = w[iu, ju] * np.where(iu != ju, 2.0, 1.0)[:, None]
    qf_map, basis = trig_factorisation(w_packed, CFG)
    assert qf_map.shape == (36, 15) and basis.shape == (15, a)
    np.testing.assert_allclose(qf_map @ basis, w_packed, atol=1e-13)
    np.testing.assert_array_equal(qf_map, np.round(qf_map))  # small integers
    # (0, 0): b_0^2 = 2 cos^2(3.5 psi) = 1 + cos(7 psi): basis rows 0 and 7
    np.testing.assert_array_equal(np.flatnonzero(qf_map[0]), [0, 7])
    np.testing.assert_array_equal(qf_map[0, [0, 7]], [1.0, 1.0])
    psi = np.pi * np.sin(CFG.angle_bins_rad)
    np.testing.assert_allclose(basis[7], np.cos(7 * psi), atol=1e-15)
    # the kernel's sparse product equals the dense map
    packed = np.random.default_rng(4).standard_normal((36, 21))
    nz_p, nz_t = np.nonzero(qf_map)
    coef = np.empty((15, 21))
    kernels_capon.trig_coefficients(
        packed, nz_p.astype(np.int64), nz_t.astype(np.int64), qf_map[nz_p, nz_t].copy(), coef
    )
    np.testing.assert_allclose(coef, qf_map.T @ packed, rtol=1e-13, atol=1e-13)
    # fewer angles than terms (underdetermined) or no fewer terms (V = 2): the one GEMM
    few = RadarConfig(num_angle_bins=8)
    w_few = (
        np.asarray(fb_quadratic_form_weights(few)).reshape(v, v, 8)[iu, ju]
        * np.where(iu != ju, 2.0, 1.0)[:, None]
    )
    assert trig_factorisation(w_few, few) == (None, None)
    # the steering outer products of a non-uniform array are not such a map: no factorisation
    bent = w_packed.copy()
    bent[1] += 0.01 * np.sin(np.linspace(0, 40, a) ** 2)
    assert trig_factorisation(bent, CFG) == (None, None)


def test_gram_from_kvc_is_the_forward_backward_covariance():
    """Packed raw Gram * 0.5 / C == Re(Q^H R_fb Q), R_fb written out from its definition."""
    rng = np.random.default_rng(1)
    k, v, c = 5, 8, 16
    y = (rng.standard_normal((k, v, c)) + 1j * rng.standard_normal((k, v, c))).astype(np.complex64)
    g = np.empty((v * (v + 1) // 2, k))
    kernels_capon.gram_from_kvc(y, g)
    y64 = y.astype(np.complex128)
    r = y64 @ y64.conj().swapaxes(1, 2) / c
    j = np.eye(v)[::-1]
    r_fb = 0.5 * (r + j @ r.conj() @ j)
    h = v // 2
    q = np.zeros((v, v), complex)  # unitary centro-symmetric Q = [[I, jI], [J, -jJ]] / sqrt(2)
    q[:h, :h], q[:h, h:] = np.eye(h), 1j * np.eye(h)
    q[h:, :h], q[h:, h:] = np.eye(h)[::-1], -1j * np.eye(h)[::-1]
    q /= math.sqrt(2)
    real = q.conj().T @ r_fb @ q
    assert np.abs(real.imag).max() < 1e-9 * np.abs(real).max()  # real, as the theory says
    # the kernel's rows U_a = y_a + y_{V-1-a}, j E_a = j (y_{V-1-a} - y_a) are sqrt(2) Q^H y
    want = _pack(real.real)
    got = g * 0.5 / c
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-6 * np.abs(want).max())


def test_fused_capon_from_the_doppler_spectrum_equals_capon_from_the_chirps():
    """Parseval: the covariance taken after the Doppler FFT (maps) is the chirps' one
    (capon_from_range_fft), and both match the reference path."""
    rng = np.random.default_rng(2)
    cube = (rng.standard_normal(CFG.cube_shape) + 1j * rng.standard_normal(CFG.cube_shape)) * 2
    cube = (cube + point_cube(CFG, [(4.0, 1.2, 0.5, 40.0), (7.0, -0.7, -0.3, 15.0)])).astype(
        np.complex64
    )
    fused = RadarDSP(CFG)
    assert fused.engine == "fused"
    _, ra = fused.maps(cube)
    y = dsp.range_fft(cube, CFG)
    np.testing.assert_allclose(fused.capon_from_range_fft(y), ra, rtol=5e-5)
    np.testing.assert_allclose(ra, dsp.range_azimuth_map(cube, CFG), rtol=5e-5)


@pytest.mark.parametrize("doppler_window", ["hann", None])
def test_fused_rd_with_frequency_domain_doppler_window(doppler_window):
    """The Doppler window applied as a spectral stencil equals the window on the chirps, and
    the targets land on the bins derived by hand."""
    targets = [(2.0, 0.0, 0.0, 20.0), (6.0, 1.5, 0.3, 10.0)]
    cube = point_cube(CFG, targets, noise=0.3, seed=3)
    fused = RadarDSP(CFG, doppler_window=doppler_window)
    assert fused.engine == "fused"
    rd = fused.rd(cube)
    ref = dsp.range_doppler_map(cube, CFG, doppler_window=doppler_window)
    assert np.abs(rd - ref).max() <= 2e-7 * ref.max()
    if doppler_window == "hann":
        assert np.abs(rd - reference_rd(cube)).max() <= 1e-6 * ref.max()
    k = int(np.argmax(rd.max(axis=1)))
    assert k == round(2.0 / CFG.range_resolution_m)  # 2.0 m in bin round(2.0 / dR)
    assert int(np.argmax(rd[k])) == CFG.num_chirps // 2  # 0 m/s in the centre bin
    k6 = round(6.0 / CFG.range_resolution_m)
    d6 = int(np.argmax(rd[k6 - 1 : k6 + 2].max(axis=0)))
    dv = CFG.doppler_bins_mps[1] - CFG.doppler_bins_mps[0]
    assert abs(CFG.doppler_bins_mps[d6] - 1.5) <= dv
    np.testing.assert_array_equal(rd, fused.maps(cube)[0])  # rd() is maps()' RD, exactly


def test_fused_zero_cube_gives_zero_maps_like_the_reference():
    zero = np.zeros(CFG.cube_shape, np.complex64)
    rd, ra = RadarDSP(CFG).maps(zero)
    rd0, ra0 = dsp.range_doppler_azimuth_maps(zero, CFG)
    assert not rd.any() and not ra.any() and not rd0.any() and not ra0.any()


def test_engine_choice_and_fallbacks(monkeypatch):
    assert RadarDSP(CFG).engine == "fused"
    assert RadarDSP(CFG, doppler_window="hamming").engine == "reference"  # no 3-tap spectrum
    assert RadarDSP(CFG, range_window="blackman").engine == "fused"  # any range window
    assert RadarDSP(CFG, diagonal_loading=0.0).engine == "reference"
    assert RadarDSP(CFG, clutter_removal=True).engine == "reference"
    assert RadarDSP(CFG, engine="reference").engine == "reference"
    with pytest.raises(ValueError, match="engine='fused' does not apply"):
        RadarDSP(CFG, engine="fused", doppler_window="hamming")
    with pytest.raises(ValueError, match="engine must be"):
        RadarDSP(CFG, engine="gpu")
    cube = point_cube(CFG, [(5.0, 0.5, 0.2, 30.0)], noise=1.0, seed=4)
    fused = RadarDSP(CFG).maps(cube)
    power = fused[0].astype(np.float32) ** 2
    with_kernel = dsp.ca_cfar_2d(power, pfa=1e-3)
    # without numba: the reference engine and the numpy CFAR, the same numbers to rounding
    monkeypatch.setattr(fused_pkg, "_numba_ok", False)
    dsp_no_numba = RadarDSP(CFG)
    assert dsp_no_numba.engine == "reference"
    rd, ra = dsp_no_numba.maps(cube)
    assert np.abs(rd - fused[0]).max() <= 2e-7 * rd.max()
    np.testing.assert_allclose(ra, fused[1], rtol=1e-4)
    without = dsp.ca_cfar_2d(power, pfa=1e-3)
    np.testing.assert_allclose(without.noise, with_kernel.noise, rtol=1e-6)
    np.testing.assert_array_equal(without.mask, with_kernel.mask)
    assert with_kernel.mask.sum() >= 1


@pytest.mark.parametrize("bad", [np.nan, np.inf, -1.0])
def test_cfar_kernel_checks_values_in_its_own_pass(bad):
    p = np.random.default_rng(5).exponential(size=(2, 64, 32)).astype(np.float32)
    p[1, 10, 3] = bad
    with pytest.raises(ValueError, match="NaN/Inf|non-negative"):
        dsp.ca_cfar_2d(p)
    dsp.ca_cfar_2d(p[:1])  # the clean map alone passes


@pytest.mark.slow
def test_fused_engine_on_the_numpy_backend_needs_no_torch(tmp_path):
    """backend="numpy": the same kernels after a scipy.fft 2-D FFT (pocketfft), the same numbers
    to float32 rounding; in a process where torch cannot be imported it still runs fused."""
    import subprocess
    import sys

    cube = point_cube(CFG, [(3.0, 0.8, 0.2, 25.0)], noise=1.0, seed=6)
    on_numpy = RadarDSP(CFG, backend="numpy")
    assert on_numpy.engine == "fused"
    rd, ra = on_numpy.maps(cube)
    rd_t, ra_t = RadarDSP(CFG).maps(cube)
    assert np.abs(rd - rd_t).max() <= 2e-7 * rd_t.max()
    np.testing.assert_allclose(ra, ra_t, rtol=1e-4)
    np.testing.assert_array_equal(on_numpy.maps(cube[None])[1][0], ra)  # batch == alone
    with pytest.raises(ValueError, match="engine='fused' does not apply"):
        RadarDSP(CFG, engine="fused", diagonal_loading=0.0)
    with pytest.raises(ValueError, match="backend must be"):
        RadarDSP(CFG, backend="cuda")
    np.save(tmp_path / "cube.npy", cube)
    code = (
        "import sys; sys.modules['torch'] = None\n"  # import torch raises ImportError
        "import numpy as np\n"
        "from radar_repr_ros.config.radar_config import RadarConfig\n"
        "from radar_repr_ros.dsp import RadarDSP\n"
        "d = RadarDSP(RadarConfig())\n"
        f"rd, ra = d.maps(np.load({str(tmp_path / 'cube.npy')!r}))\n"
        f"np.savez({str(tmp_path / 'maps.npz')!r}, rd=rd, ra=ra)\n"
        "print(d.backend, d.engine)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["numpy", "fused"]
    saved = np.load(tmp_path / "maps.npz")  # the same bytes as this process's numpy backend
    np.testing.assert_array_equal(saved["rd"], rd)
    np.testing.assert_array_equal(saved["ra"], ra)


@pytest.mark.compile
def test_warm_up_compiles_the_kernels_before_the_first_frame_and_changes_nothing():
    """In a fresh process no kernel has a compiled signature until warm_up() runs one zero
    frame (maps and, with detect=True, the CFAR); the maps of the next real frame are those
    of an object that was never warmed up."""
    import subprocess
    import sys

    code = (
        "import numpy as np\n"
        "from radar_repr_ros.config.radar_config import RadarConfig\n"
        "from radar_repr_ros.dsp import RadarDSP\n"
        "from radar_repr_ros.dsp.fused import kernels_capon, kernels_cfar, kernels_maps\n"
        "fns = [kernels_maps.window_samples, kernels_maps.fused_rd_gram,\n"
        "       kernels_capon.capon_inverse, kernels_cfar.ca_cfar_kernel]\n"
        "before = [len(f.signatures) for f in fns]\n"
        "RadarDSP(RadarConfig()).warm_up(detect=True)\n"
        "after = [len(f.signatures) for f in fns]\n"
        "print(before, after)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    before, after = out.stdout.strip().split("] [")
    assert before == "[0, 0, 0, 0" and all(int(n) >= 1 for n in after.strip("]").split(","))
    cube = point_cube(CFG, [(4.0, 0.5, 0.1, 20.0)], noise=1.0, seed=7)
    first = RadarDSP(CFG).maps(cube)
    warm = RadarDSP(CFG)
    warm.warm_up()
    again = warm.maps(cube)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])


def test_other_array_sizes_take_the_generic_paths():
    """V = 12 (3 TX: the generic Gram, not the V = 8 one), C = 32, S = 64, and a range FFT of
    300 bins (not a multiple of the block of S bins) against the float64 module functions."""
    cfg = RadarConfig(num_tx=3, num_chirps=32, num_samples=64)
    rng = np.random.default_rng(8)
    cube = (
        (rng.standard_normal(cfg.cube_shape) + 1j * rng.standard_normal(cfg.cube_shape))
        + point_cube(cfg, [(1.5, 0.4, 0.3, 20.0)])
    ).astype(np.complex64)
    fused = RadarDSP(cfg)
    assert fused.engine == "fused"
    rd, ra = fused.maps(cube)
    rd64, ra64 = dsp.range_doppler_azimuth_maps(cube, cfg)
    assert np.abs(rd - rd64).max() <= 2e-7 * rd64.max()
    np.testing.assert_allclose(ra, ra64, rtol=5e-5)
    y = (rng.standard_normal((300, 12, 32)) + 1j * rng.standard_normal((300, 12, 32))).astype(
        np.complex64
    )
    np.testing.assert_allclose(
        fused.capon_from_range_fft(y), dsp.capon_from_range_fft(y, cfg), rtol=5e-5
    )
    assert fused._engine().qf_map.shape == (78, 23)  # 12 elements: 2 * 12 - 1 terms


def test_two_elements_and_a_coarse_angle_grid_keep_the_one_gemm():
    """V = 2 (3 terms for 3 packed products) and 8 angles (fewer than 15 terms): the
    quadratic form is the plain GEMM, and the maps still match the float64 module path."""
    rng = np.random.default_rng(9)
    for cfg in (
        RadarConfig(num_tx=1, num_rx=2, num_chirps=16, num_samples=32),
        RadarConfig(num_angle_bins=8, num_chirps=16, num_samples=32),
    ):
        cube = (
            (rng.standard_normal(cfg.cube_shape) + 1j * rng.standard_normal(cfg.cube_shape))
            + point_cube(cfg, [(1.0, 0.2, -0.4, 15.0)])
        ).astype(np.complex64)
        fused = RadarDSP(cfg)
        assert fused.engine == "fused"
        rd, ra = fused.maps(cube)
        assert fused._engine().qf_map is None
        rd64, ra64 = dsp.range_doppler_azimuth_maps(cube, cfg)
        assert np.abs(rd - rd64).max() <= 2e-7 * rd64.max()
        np.testing.assert_allclose(ra, ra64, rtol=5e-5)


def test_huge_finite_input_scales_like_the_maps_or_fails_with_the_right_message():
    """The Gram rows and the RD values carry an exact 1/C before squaring, so cubes of ~1e16
    counts stay finite, as with the float64 reference (without that factor the fused RD
    overflowed at this scale); far beyond, the error says the values are too large, not NaN/Inf."""
    cube = point_cube(CFG, [(5.0, 0.5, 0.2, 30.0)], noise=1.0, seed=9)
    fused = RadarDSP(CFG)
    rd, ra = fused.maps(cube)
    big = (cube.astype(np.complex128) * 1e16).astype(np.complex64)
    rd_big, ra_big = fused.maps(big)  # ~3e17 counts in RD, ~1e35 counts^2 in RA
    np.testing.assert_allclose(
        rd_big, rd * np.float32(1e16), rtol=1e-5, atol=1e-7 * float(rd.max()) * 1e16
    )
    np.testing.assert_allclose(ra_big, ra * np.float32(1e32), rtol=1e-4)
    with pytest.raises(ValueError, match="too large"):
        fused.maps((cube.astype(np.complex128) * 1e30).astype(np.complex64))


@pytest.mark.compile
def test_no_writable_numba_cache_still_runs_the_kernels_with_a_warning():
    """A read-only install without NUMBA_CACHE_DIR: numba's cache probe fails (simulated by
    a TemporaryFile that cannot be created); the kernels then compile per process, with one
    warning, instead of the package silently falling back to the slower paths."""
    import os
    import subprocess
    import sys

    code = (
        "import tempfile\n"
        "def deny(*a, **k):\n"
        "    raise PermissionError(13, 'read-only (simulated)')\n"
        "tempfile.TemporaryFile = deny\n"
        "import numpy as np\n"
        "from radar_repr_ros.config.radar_config import RadarConfig\n"
        "from radar_repr_ros.dsp import RadarDSP, ca_cfar_2d, cfar\n"
        "p = np.random.default_rng(0).exponential(size=(64, 32)).astype(np.float32)\n"
        "ca_cfar_2d(p)\n"
        "print(RadarDSP(RadarConfig()).engine, cfar._ca_kernel() is not None)\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300, env=env
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["fused", "True"]
    assert out.stderr.count("numba cannot cache the DSP kernels") == 1
