"""numpy and torch backends: selection, agreement to float32 rounding, torch hygiene."""
import subprocess
import sys
import warnings

import numpy as np
import pytest

from radar_repr_ros import dsp
from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.backend import resolve_backend
from test_dsp_range_doppler import point_cube

torch = pytest.importorskip("torch")
CFG = RadarConfig()


def _random(n=None, seed=11):
    rng = np.random.default_rng(seed)
    shape = CFG.cube_shape if n is None else (n, *CFG.cube_shape)
    return ((rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) * 9).astype(np.complex64)


CUBES = {
    "random": _random(),
    "points": point_cube(CFG, [(2.0, 0.5, 0.4, 30.0), (6.0, -1.5, -0.7, 10.0),
                               (9.5, 2.0, 1.0, 50.0)], noise=1.0, seed=4),
    "batch": _random(2, seed=12),
}


def _both(fn, cube, **kw):
    return fn(cube, CFG, backend="numpy", **kw), fn(cube, CFG, backend="torch", **kw)


def test_resolve_backend():
    assert resolve_backend("auto") == "torch"  # torch is installed with the package
    assert resolve_backend("NumPy") == "numpy"
    for bad in ("jax", "", None, 1):
        with pytest.raises(ValueError, match="backend"):
            resolve_backend(bad)
    with pytest.raises(ValueError, match="backend"):
        dsp.range_doppler_map(CUBES["random"], CFG, backend="cuda")


@pytest.mark.parametrize("name", list(CUBES))
def test_backends_agree_to_float32_rounding(name):
    cube = CUBES[name]
    # range FFT: complex64 values agree to float32 rounding relative to the frame's peak
    a, b = _both(dsp.range_fft, cube)
    assert a.shape == b.shape and a.dtype == b.dtype == np.complex64
    assert np.abs(a - b).max() <= 1e-6 * np.abs(a).max()
    # RD map (amplitude): same relative-to-peak criterion, plus tight elementwise
    a, b = _both(dsp.range_doppler_map, cube)
    assert a.dtype == b.dtype == np.float32
    assert np.abs(a - b).max() <= 1e-6 * a.max()
    np.testing.assert_allclose(b, a, rtol=1e-3, atol=1e-6 * a.max())
    # Capon power (default loading): the FFT rounding (~1e-7 of the peak) reaches P through
    # R^-1, bounded by the loaded condition number; observed <= 2e-6 relative.
    a, b = _both(dsp.range_azimuth_map, cube)
    np.testing.assert_allclose(b, a, rtol=2e-5)
    # from the same range FFT, the Capon stages alone agree to float32 rounding
    y = dsp.range_fft(cube, CFG, backend="numpy")
    pa = dsp.capon_from_range_fft(y, CFG, backend="numpy")
    pb = dsp.capon_from_range_fft(y, CFG, backend="torch")
    np.testing.assert_allclose(pb, pa, rtol=2e-6)
    # shared pipeline == separate calls, per backend
    rd, ra = dsp.range_doppler_azimuth_maps(cube, CFG, backend="torch")
    np.testing.assert_allclose(rd, dsp.range_doppler_map(cube, CFG, backend="torch"),
                               rtol=1e-6, atol=1e-7 * rd.max())
    np.testing.assert_allclose(ra, dsp.range_azimuth_map(cube, CFG, backend="torch"), rtol=1e-6)


@pytest.mark.parametrize("options", [dict(forward_backward=False), dict(diagonal_loading=0.0),
                                     dict(doppler_compensation=True, clutter_removal=True)])
def test_backends_agree_with_capon_options(options):
    cube = CUBES["points"]
    a, b = _both(dsp.range_azimuth_map, cube, **options)
    np.testing.assert_allclose(b, a, rtol=1e-4)
    np.testing.assert_array_equal(np.argmax(a, axis=1), np.argmax(b, axis=1))


def test_odd_antenna_count_complex_fb_path():
    cfg = CFG.replace(num_tx=1, num_rx=5, num_chirps=32, num_samples=64, num_angle_bins=32)
    rng = np.random.default_rng(3)
    cube = (rng.standard_normal(cfg.cube_shape) + 1j * rng.standard_normal(cfg.cube_shape)).astype(np.complex64)
    y = dsp.range_fft(cube, cfg, backend="numpy")  # V = 5: FB on the complex covariance
    for fb in (True, False):
        pa = dsp.capon_from_range_fft(y, cfg, forward_backward=fb, backend="numpy")
        pb = dsp.capon_from_range_fft(y, cfg, forward_backward=fb, backend="torch")
        np.testing.assert_allclose(pb, pa, rtol=1e-6)
    a = dsp.range_azimuth_map(cube, cfg, backend="numpy")
    b = dsp.range_azimuth_map(cube, cfg, backend="torch")
    np.testing.assert_allclose(b, a, rtol=2e-5)


def test_detect_backends_agree():
    cube = CUBES["points"]
    a = dsp.detect(cube, CFG, backend="numpy")
    b = dsp.detect(cube, CFG, backend="torch")
    assert len(a) == len(b) > 0
    np.testing.assert_array_equal(a["range_bin"], b["range_bin"])
    np.testing.assert_array_equal(a["angle_bin"], b["angle_bin"])


def test_read_only_and_strided_inputs():
    cube = CUBES["points"].copy()
    ref = dsp.range_doppler_azimuth_maps(cube, CFG, backend="torch")
    ro = cube.copy()
    ro.setflags(write=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # e.g. torch's "non-writable NumPy array" UserWarning
        out = dsp.range_doppler_azimuth_maps(ro, CFG, backend="torch")
        y = dsp.range_fft(ro, CFG, backend="numpy")
        y.setflags(write=False)
        dsp.capon_from_range_fft(y, CFG, backend="torch")
        dsp.range_doppler_from_range_fft(y, CFG, backend="torch")
    for o, r in zip(out, ref):
        np.testing.assert_array_equal(o, r)
    strided = np.stack([cube, cube], axis=-1)[..., 0]  # non-contiguous view
    np.testing.assert_allclose(dsp.range_doppler_map(strided, CFG, backend="torch"), ref[0],
                               rtol=1e-6, atol=1e-7 * ref[0].max())


def test_torch_threads_untouched_and_import_is_light():
    before = torch.get_num_threads()
    dsp.range_doppler_azimuth_maps(CUBES["random"], CFG, backend="torch")
    assert torch.get_num_threads() == before
    code = ("import sys, radar_repr_ros.dsp as d; assert 'torch' not in sys.modules; "
            "d.range_doppler_map; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr
