"""Every DSP entry point rejects bad input with ValueError; the bench CLI dispatches."""

import numpy as np
import pytest
from helpers.dsp_engines import make_dsp

from radar_repr_ros import dsp
from radar_repr_ros.config.radar_config import RadarConfig

CFG = RadarConfig()
GOOD = np.zeros(CFG.cube_shape, np.complex64)


def _on_engine(kind, method):
    """``fn(cube, cfg)`` calling ``RadarDSP(cfg, ...).method(cube)`` (a bad config raises in
    the constructor, as it should)."""

    def fn(cube, cfg):
        return getattr(make_dsp(kind, cfg), method)(cube)

    return fn


ENTRY_POINTS = [
    dsp.range_fft,
    dsp.range_doppler_map,
    dsp.range_azimuth_map,
    dsp.range_doppler_azimuth_maps,
    dsp.detect,
] + [
    _on_engine(kind, method)
    for kind in ("reference", "fused-torch", "fused-numpy")
    for method in ("maps", "rd", "ra", "detect")
]


def _nan():
    c = GOOD.copy()
    c[3, 2, 1] = np.nan
    return c


def _inf_batch():
    c = np.zeros((2, *CFG.cube_shape), np.complex64)
    c[1, 0, 0, 0] = np.inf
    return c


BAD = {
    "real dtype": np.zeros(CFG.cube_shape, np.float32),
    "int dtype": np.zeros(CFG.cube_shape, np.int16),
    "list": [[0j]],
    "2-D": np.zeros((128, 8), np.complex64),
    "5-D": np.zeros((1, 1, *CFG.cube_shape), np.complex64),
    "swapped axes": np.zeros((256, 8, 128), np.complex64),
    "wrong antennas": np.zeros((128, 4, 256), np.complex64),
    "empty batch": np.zeros((0, *CFG.cube_shape), np.complex64),
    "nan": _nan(),
    "inf in batch": _inf_batch(),
}


@pytest.mark.parametrize("fn", ENTRY_POINTS)
@pytest.mark.parametrize("name", list(BAD))
def test_bad_cube_raises(fn, name):
    with pytest.raises(ValueError):
        fn(BAD[name], CFG)


@pytest.mark.parametrize("fn", ENTRY_POINTS)
def test_config_mismatch_raises(fn):
    with pytest.raises(ValueError, match="config"):
        fn(GOOD, {"num_chirps": 128})
    small = CFG.replace(num_chirps=64)
    with pytest.raises(ValueError, match="does not match the radar config"):
        fn(GOOD, small)


def test_messages_are_clear():
    with pytest.raises(ValueError, match="complex"):
        dsp.range_doppler_map(np.zeros(CFG.cube_shape), CFG)
    with pytest.raises(ValueError, match=r"NaN/Inf value\(s\), the first at index \(3, 2, 1\)"):
        dsp.range_doppler_map(_nan(), CFG)
    with pytest.raises(ValueError, match=r"\(chirps per TX, virtual antennas, samples\)"):
        dsp.range_doppler_map(np.zeros((256, 8, 128), np.complex64), CFG)


def test_complex128_accepted_and_other_configs():
    out = dsp.range_doppler_map(GOOD.astype(np.complex128), CFG)
    assert out.dtype == np.float32 and out.shape == (256, 128)
    cfg = CFG.replace(num_chirps=64, num_samples=128, num_angle_bins=64)
    rng = np.random.default_rng(0)
    cube = (rng.standard_normal(cfg.cube_shape) + 1j * rng.standard_normal(cfg.cube_shape)).astype(
        np.complex64
    )
    rd, ra = dsp.range_doppler_azimuth_maps(cube, cfg)
    assert rd.shape == (128, 64) and ra.shape == (128, 64)


def test_map_validation():
    with pytest.raises(ValueError):
        dsp.validate_map(np.zeros((256, 127)), (256, 128), "rd")
    with pytest.raises(ValueError):
        dsp.validate_map(np.zeros((256, 128), complex), (256, 128), "rd")
    with pytest.raises(ValueError):
        dsp.ca_cfar_2d(np.full((256, 128), np.nan, np.float32))


def test_bench_cli_parser():
    from radar_repr_ros.cli.main import build_parser, main

    args = build_parser().parse_args(["bench", "dsp", "--frames", "2", "--repeats", "3"])
    assert args.target == "dsp" and args.frames == 2 and args.repeats == 3
    try:
        import radar_repr_ros.bench.sim_bench  # noqa: F401
    except ModuleNotFoundError:
        assert main(["bench", "sim"]) == 2  # clear one-line error, exit 2
