"""RadarDSP and its two engines: the reference gives exactly the module functions' numbers
(every option), the fused float32 engine stays within its documented tolerance of it (RD
<= 2e-7 of the frame's peak; Capon <= 1.5e-4 relative, <= 5e-5 below 40 dB of dynamic range),
with either FFT backend; a frame gives the same bytes alone or in a batch."""

import subprocess
import sys
import time
import warnings

import numpy as np
import pytest
from helpers.cubes import point_cube, reference_rd
from helpers.dsp_engines import ENGINE_KINDS, make_dsp

from radar_repr_ros import dsp
from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import RadarDSP

CFG = RadarConfig()
POINTS = point_cube(
    CFG, [(2.0, 0.5, 0.4, 30.0), (6.0, -1.5, -0.7, 10.0), (9.5, 2.0, 1.0, 50.0)], noise=1.0, seed=4
)


def _batch(n, seed=5):
    rng = np.random.default_rng(seed)
    x = (
        rng.standard_normal((n, *CFG.cube_shape)) + 1j * rng.standard_normal((n, *CFG.cube_shape))
    ).astype(np.complex64) * 3
    x[0] += POINTS
    return x


@pytest.mark.parametrize(
    "options",
    [
        {},
        dict(forward_backward=False, diagonal_loading=0.05),
        dict(doppler_compensation=True, clutter_removal=True),
        dict(diagonal_loading=0.0),
    ],
)
def test_reference_engine_equals_module_function(options):
    proc = RadarDSP(CFG, engine="reference", **options)
    for cubes in (POINTS, _batch(3)):
        rd, ra = proc.maps(cubes)
        rd0, ra0 = dsp.range_doppler_azimuth_maps(cubes, CFG, **options)
        assert (
            rd.dtype == ra.dtype == np.float32 and rd.shape == rd0.shape and ra.shape == ra0.shape
        )
        np.testing.assert_array_equal(rd, rd0)
        np.testing.assert_array_equal(ra, ra0)


@pytest.mark.parametrize("kind", ENGINE_KINDS)
def test_maps_match_hand_reference_and_reuse(kind):
    """Against the plain-numpy RD reference, and repeated calls (buffer reuse) stay equal."""
    proc = make_dsp(kind, CFG)
    batch = _batch(4, seed=9)
    first = [a.copy() for a in proc.maps(batch)]
    single = proc.maps(batch[0])
    again = proc.maps(batch)
    np.testing.assert_array_equal(again[0], first[0])
    np.testing.assert_array_equal(again[1], first[1])
    # one frame alone == the same frame in a batch
    np.testing.assert_array_equal(single[0], first[0][0])
    np.testing.assert_array_equal(single[1], first[1][0])
    ref = reference_rd(batch[0])
    np.testing.assert_allclose(first[0][0], ref, rtol=1e-3, atol=1e-5 * ref.max())
    # the strongest target (9.5 m, +2 m/s, +1 rad, amplitude 50) peaks where it should
    rd, ra = proc.maps(POINTS)
    k, d = np.unravel_index(np.argmax(rd), rd.shape)
    assert abs(CFG.range_bins_m[k] - 9.5) <= CFG.range_resolution_m
    assert abs(CFG.doppler_bins_mps[d] - 2.0) <= abs(
        CFG.doppler_bins_mps[1] - CFG.doppler_bins_mps[0]
    )
    j = int(np.argmax(ra[k]))
    # without Doppler compensation the TDM phase of 2 m/s biases the angle by ~0.07 rad
    assert abs(CFG.angle_bins_rad[j] - 1.0) <= 0.1


@pytest.mark.parametrize("kind", ENGINE_KINDS)
@pytest.mark.parametrize("method", ["ca", "os"])
def test_detect_equals_module_detect(kind, method, monkeypatch):
    proc = make_dsp(kind, CFG)
    a = proc.detect(POINTS, method=method, pfa=1e-4)
    b = dsp.detect(POINTS, CFG, method=method, pfa=1e-4)
    assert len(a) >= 3  # the three planted targets at least
    for field in ("frame", "range_bin", "doppler_bin", "angle_bin"):
        np.testing.assert_array_equal(a[field], b[field])
    np.testing.assert_allclose(a["power"], b["power"], rtol=1e-5)
    # with the maps passed in, nothing is computed again (the DSP node's path)
    rd, ra = proc.maps(POINTS)

    def no_maps(*args, **kwargs):
        raise AssertionError("detect() recomputed a map it was given")

    for name in ("maps", "rd", "ra"):
        monkeypatch.setattr(proc, name, no_maps)
    c = proc.detect(POINTS, method=method, pfa=1e-4, rd_map=rd, ra_map=ra)
    np.testing.assert_array_equal(c, a)


def test_bad_options():
    with pytest.raises(TypeError, match="Capon option"):
        RadarDSP(CFG, loading=0.1)
    with pytest.raises(ValueError, match="diagonal_loading"):
        RadarDSP(CFG, diagonal_loading=-1.0)
    with pytest.raises(ValueError, match="backend"):
        RadarDSP(CFG, backend="cuda")
    with pytest.raises(ValueError, match="RadarConfig"):
        RadarDSP("cfg")
    with pytest.raises(ValueError, match="shape"):
        RadarDSP(CFG).maps(np.zeros((3, 8, 256), np.complex64))


def _capon_exact(cube):
    """Capon power of one cube with every step in float64/complex128 (the defaults: Hann range
    window, forward-backward, loading 1e-2), written out here independently of the package."""
    c, v, s = CFG.cube_shape
    n = np.arange(s)
    w = (1.0 - np.cos(2 * np.pi * n / s)) / s  # periodic Hann, unit sum
    y = np.fft.fft(cube.astype(np.complex128) * w, axis=-1)  # (C, V, S)
    snaps = y.transpose(2, 1, 0)  # (S, V, C)
    r = snaps @ snaps.conj().swapaxes(-1, -2) / c  # (S, V, V)
    j = np.eye(v)[::-1]
    r = 0.5 * (r + j @ r.conj() @ j)
    r = r + 1e-2 * np.trace(r, axis1=-2, axis2=-1).real[:, None, None] / v * np.eye(v)
    theta = CFG.angle_bins_rad
    spacing = CFG.element_spacing_m / CFG.wavelength_m
    a = np.exp(-2j * np.pi * spacing * np.sin(theta)[:, None] * np.arange(v)[None, :])  # (A, V)
    q = np.einsum("av,kvw,aw->ka", a.conj(), np.linalg.inv(r), a).real
    return (1.0 / q).astype(np.float32)


@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_fused_engine_within_tolerance_of_the_reference_and_batch_invariant(backend):
    """The fused engine (float32 products, buffers reused frame by frame) against the float64
    reference and an independent all-float64 Capon, and a frame gives bit-identical maps alone
    or anywhere in a batch (live node == offline)."""
    fast = make_dsp(f"fused-{backend}", CFG)
    batch = _batch(5, seed=21)
    batch[3] = point_cube(
        CFG, [(3.0, 0.3, -0.2, 300.0), (3.3, 0.0, 0.5, 100.0)], noise=0.5, seed=2
    )  # 55 dB above the noise: high dynamic range in R
    rd, ra = fast.maps(batch)
    rd64, ra64 = dsp.range_doppler_azimuth_maps(batch, CFG)
    assert rd.dtype == ra.dtype == np.float32
    assert np.abs(rd - rd64).max() <= 2e-7 * rd64.max()
    # the reference is float64 after the input: it equals the independent all-float64 Capon
    # to the float32 rounding of its output; the fused engine takes its covariance from a
    # complex64 FFT, which on the 55 dB frame alone costs ~1e-4 of the power: its tolerance
    exact = np.stack([_capon_exact(b) for b in batch])
    np.testing.assert_allclose(ra64, exact, rtol=1e-6)
    np.testing.assert_allclose(ra, exact, rtol=1.5e-4)
    np.testing.assert_allclose(ra, ra64, rtol=1.5e-4)
    quiet = [0, 1, 2, 4]  # below 40 dB of dynamic range the float32 paths are within 5e-5
    np.testing.assert_allclose(ra[quiet], exact[quiet], rtol=5e-5)
    np.testing.assert_array_equal(
        np.argmax(ra, axis=-1)[ra64.max(-1) > 10 * np.median(ra64)],
        np.argmax(ra64, axis=-1)[ra64.max(-1) > 10 * np.median(ra64)],
    )
    for i in (0, 3, 4):
        one = fast.maps(batch[i])
        np.testing.assert_array_equal(one[0], rd[i])
        np.testing.assert_array_equal(one[1], ra[i])
    # read-only and non-contiguous inputs (other numba specialisations): the same numbers,
    # and no warning (torch warns on non-writable arrays it wraps)
    ro = batch.copy()
    ro.setflags(write=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_array_equal(fast.maps(ro)[1], ra)
    np.testing.assert_array_equal(fast.maps(np.stack([batch, batch], -1)[..., 1])[1], ra)
    # loading below the float32 threshold: the reference, exactly the module function
    low = RadarDSP(CFG, diagonal_loading=0.0)
    assert low.engine == "reference"
    np.testing.assert_array_equal(
        low.maps(batch)[1], dsp.range_doppler_azimuth_maps(batch, CFG, diagonal_loading=0.0)[1]
    )


def test_fft_backends_agree_to_float32_rounding():
    """The fused engine's two FFT primitives (MKL through torch, pocketfft) give the same maps
    to float32 rounding; "auto" picks torch where it imports."""
    from radar_repr_ros.dsp import resolve_fft_backend

    assert resolve_fft_backend("auto") == "torch"  # torch is a core dependency
    assert resolve_fft_backend("NumPy") == "numpy"
    for bad in ("jax", "", None, 1):
        with pytest.raises(ValueError, match="backend"):
            resolve_fft_backend(bad)
    batch = _batch(2, seed=12)
    rd_t, ra_t = make_dsp("fused-torch", CFG).maps(batch)
    rd_n, ra_n = make_dsp("fused-numpy", CFG).maps(batch)
    assert np.abs(rd_t - rd_n).max() <= 1e-6 * rd_t.max()
    np.testing.assert_allclose(ra_n, ra_t, rtol=2e-5)


def test_odd_antenna_count_runs_the_reference_complex_fb_path():
    """V = 5: no unitary transform, so FB averaging runs on the complex covariance (reference
    engine), checked against a per-bin numpy Capon."""
    cfg = CFG.replace(num_tx=1, num_rx=5, num_chirps=32, num_samples=64, num_angle_bins=32)
    rng = np.random.default_rng(3)
    shape = cfg.cube_shape
    cube = (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)).astype(np.complex64)
    assert RadarDSP(cfg).engine == "reference"
    y = dsp.range_fft(cube, cfg)
    a = dsp.steering_matrix(cfg, np.complex128)
    for fb in (True, False):
        ref = np.empty((64, 32))
        for k in range(64):
            r = y[k] @ y[k].conj().T / y.shape[-1]
            if fb:
                r = 0.5 * (r + r[::-1, ::-1].conj())
            r = r + 1e-2 * np.trace(r).real / 5 * np.eye(5)
            ref[k] = 1 / np.einsum("jv,vw,jw->j", a.conj(), np.linalg.inv(r), a).real
        out = RadarDSP(cfg, forward_backward=fb).ra(cube)
        np.testing.assert_allclose(out, ref, rtol=1e-6)


def test_single_stage_methods_equal_maps():
    """rd(), ra() and capon_from_range_fft() give maps()'s numbers (the bench times them)."""
    fast = RadarDSP(CFG)
    batch = _batch(3, seed=41)
    rd, ra = fast.maps(batch)
    np.testing.assert_array_equal(fast.rd(batch), rd)
    np.testing.assert_array_equal(fast.ra(batch), ra)
    np.testing.assert_array_equal(fast.rd(batch[2]), fast.rd(batch)[2])
    ro = batch.copy()
    ro.setflags(write=False)
    np.testing.assert_array_equal(fast.rd(ro), fast.rd(batch))
    y = dsp.range_fft(batch, CFG)  # (N, S, V, C)
    p = fast.capon_from_range_fft(y)
    np.testing.assert_allclose(p, dsp.capon_from_range_fft(y, CFG), rtol=1e-4)
    # from the chirps (range FFT) here, from the Doppler spectrum (Parseval) in maps()
    np.testing.assert_allclose(p, ra, rtol=1e-4)
    exact = RadarDSP(CFG, engine="reference")
    np.testing.assert_array_equal(exact.rd(batch), dsp.range_doppler_map(batch, CFG))
    np.testing.assert_array_equal(exact.capon_from_range_fft(y), dsp.capon_from_range_fft(y, CFG))


def test_nan_input_and_threads_restored():
    torch = pytest.importorskip("torch")
    fast = RadarDSP(CFG)
    bad = _batch(2)
    bad[1, 5, 2, 7] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        fast.maps(bad)
    before = torch.get_num_threads()
    fast.maps(bad[0])
    assert torch.get_num_threads() == before
    with pytest.raises(ValueError, match="threads"):
        RadarDSP(CFG, threads=0)
    with pytest.raises(ValueError, match="engine"):
        RadarDSP(CFG, engine="float16")


@pytest.mark.parametrize("workers", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_iter_maps_in_order_equal_to_maps(workers):
    """Batches of different sizes (and a single cube) come back in order, equal to maps();
    with workers=2 the worker process takes batches as soon as it has started."""
    with RadarDSP(CFG) as proc:
        batches = [_batch(n, seed=30 + n) for n in (2, 3, 1, 2, 4, 2, 3)] + [POINTS]
        if workers == 2:
            list(proc.iter_maps(batches[:1], workers=2))  # starts the worker
            deadline = time.time() + 60
            while not proc._worker._poll_ready(0.5) and time.time() < deadline:
                pass
            assert proc._worker.ready
        out = list(proc.iter_maps(iter(batches), workers=workers))
        assert len(out) == len(batches)
        for b, (rd, ra) in zip(batches, out, strict=True):
            ref = proc.maps(b)
            np.testing.assert_array_equal(rd, ref[0])
            np.testing.assert_array_equal(ra, ref[1])
        # items that carry more than cubes come back with their maps
        items = [{"id": i, "cubes": b} for i, b in enumerate(batches)]
        got = list(proc.iter_maps(items, workers=workers, cubes=lambda it: it["cubes"]))
        assert [it["id"] for it, _, _ in got] == list(range(len(batches)))
        for (_, rd, ra), (rd0, ra0) in zip(got, out, strict=True):
            np.testing.assert_array_equal(rd, rd0)
            np.testing.assert_array_equal(ra, ra0)
        if workers == 2:
            bad = _batch(2)
            bad[0, 0, 0, 0] = np.inf
            with pytest.raises(ValueError):
                list(proc.iter_maps([_batch(2), bad, _batch(1), bad], workers=2))
        if workers == 2:  # a worker that dies costs speed only: its batch is redone here
            proc._worker.proc.kill()
            proc._worker.proc.join(10)
            again = list(proc.iter_maps(iter(batches), workers=2))
            for (rd, ra), (rd0, ra0) in zip(again, out, strict=True):
                np.testing.assert_array_equal(rd, rd0)
                np.testing.assert_array_equal(ra, ra0)
    with pytest.raises(ValueError, match="workers"):
        list(RadarDSP(CFG).iter_maps([POINTS], workers=0))


def test_hann_without_scipy_signal_equals_get_window():
    from scipy.signal import get_window

    for n in (2, 7, 8, 31, 64, 100, 128, 255, 256, 1000, 1024):
        ref = get_window("hann", n, fftbins=True)
        np.testing.assert_array_equal(dsp.window("hann", n), (ref / ref.sum()).astype(np.float32))
    ham = get_window("hamming", 256, fftbins=True)  # other names still go through scipy
    np.testing.assert_array_equal(dsp.window("hamming", 256), (ham / ham.sum()).astype(np.float32))


def test_import_dsp_is_light():
    code = (
        "import sys, radar_repr_ros.dsp as d; d.window('hann', 256); "
        "heavy = [m for m in ('torch', 'numba', 'scipy.signal', 'scipy.fft', 'scipy.ndimage', "
        "'scipy.optimize', 'scipy.integrate') if m in sys.modules]; print('heavy', heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "heavy []" in out.stdout, out.stdout
