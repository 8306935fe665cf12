"""The stages of ``radar-repr bench dsp`` and the implementations timed in each: ours
(``RadarDSP``) and the peers (scipy.fft, xwr, OpenRadar, pyapril), on seeded point-target
frames.

OpenRadar (``mmwave``) still uses ``np.complex`` (removed in numpy 1.24): the shim
``np.complex = complex`` is set in this benchmark process only, before importing it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from radar_repr_ros.bench.timing import Impl
from radar_repr_ros.config.radar_config import RadarConfig

if TYPE_CHECKING:
    from radar_repr_ros.dsp import RadarDSP

__all__ = ["synthesize_cube", "bench_cubes", "build_stages", "StageInputs"]


def synthesize_cube(
    config: RadarConfig,
    targets: list[tuple[float, float, float, float]],
    noise_std: float = 1.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Point targets in complex white noise, with the package conventions.

    ``targets``: ``(range_m, radial_velocity_mps, azimuth_rad, amplitude)``; the signal of a
    target at virtual element v, TX chirp m, sample s is
    ``A exp(j (2 pi f_b s/fs + 2 pi f_D t_{m,tx} - pi v sin(theta)))`` with ``f_b = 2 S R / c``,
    ``f_D = 2 v / lambda`` (receding positive) and the TDM chirp start ``t_{m,tx}``.
    Returns complex64 ``config.cube_shape``.
    """
    rng = rng or np.random.default_rng(0)
    c, nv, s = config.cube_shape
    t_fast = np.arange(s) / config.sample_rate_hz
    t_chirp = config.chirp_start_times_s()  # (C, num_tx)
    tx_of_v = np.arange(nv) // config.num_rx
    t_slow = t_chirp[:, tx_of_v]  # (C, V)
    v_idx = np.arange(nv)
    k_el = 2 * np.pi * config.element_spacing_m / config.wavelength_m
    cube = np.zeros((c, nv, s), dtype=np.complex128)
    for rng_m, vel, theta, amp in targets:
        fb = config.beat_frequency_hz(rng_m)
        fd = 2 * vel / config.wavelength_m
        ph_slow = 2 * np.pi * fd * t_slow - k_el * v_idx[None, :] * math.sin(theta)
        cube += (
            amp
            * np.exp(1j * ph_slow)[:, :, None]
            * np.exp(2j * np.pi * fb * t_fast)[None, None, :]
        )
    if noise_std > 0:
        cube += (rng.standard_normal(cube.shape) + 1j * rng.standard_normal(cube.shape)) * (
            noise_std / math.sqrt(2)
        )
    return cube.astype(np.complex64)


def bench_cubes(config: RadarConfig, frames: int, seed: int = 0) -> np.ndarray:
    """``frames`` cubes: scenes of 3-5 point targets in noise, the last one pure random."""
    rng = np.random.default_rng(seed)
    out = np.empty((frames, *config.cube_shape), dtype=np.complex64)
    vmax = config.max_velocity_mps
    for i in range(frames):
        if i == frames - 1 and frames > 1:
            out[i] = (
                rng.standard_normal(config.cube_shape)
                + 1j * rng.standard_normal(config.cube_shape)
            ) * 10
            continue
        targets = [
            (
                rng.uniform(0.5, 15.0),
                rng.uniform(-0.8, 0.8) * vmax,
                rng.uniform(-1.0, 1.0),
                10 ** rng.uniform(0.5, 2.0),
            )
            for _ in range(int(rng.integers(3, 6)))
        ]
        out[i] = synthesize_cube(config, targets, noise_std=9.0, rng=rng)
    return out


def _import_openradar(notes: dict[str, str]):
    try:
        if not hasattr(np, "complex"):
            np.complex = complex  # noqa: NPY001 - the alias OpenRadar needs (this process only)
        import mmwave.dsp  # noqa: F401

        return mmwave
    except Exception as exc:  # pragma: no cover
        notes["openradar"] = f"OpenRadar unavailable: {exc}"
        return None


@dataclass
class StageInputs:
    """What every stage builder shares: the config, ours (the object every entry point uses,
    default options), the frames, their range FFTs and the peers' callables that a later
    stage reuses (``peers``: name -> function of one cube)."""

    config: RadarConfig
    ours: RadarDSP
    cubes: list[np.ndarray]
    range_ffts: list[np.ndarray]
    notes: dict[str, str]
    peers: dict[str, Callable[[np.ndarray], Any]] = field(default_factory=dict)


Stage = tuple[str, list[Impl], int]


def rd_stage(inp: StageInputs) -> Stage:
    """RD map: ours, scipy.fft's fftn, xwr's doppler_range and OpenRadar's processing."""
    import scipy.fft as sfft

    config, cube_list = inp.config, inp.cubes
    c, _, s = config.cube_shape
    ours = inp.ours
    impls = [Impl(f"ours ({ours.engine}, RadarDSP.rd)", ours.rd, cube_list, ours=True)]
    w_r = np.hanning(s).astype(np.float32)
    w_d = np.hanning(c).astype(np.float32)
    w2 = (w_d[:, None, None] * w_r[None, None, :]).astype(np.float32)

    def rd_scipy(x):
        spec = sfft.fftn(x * w2, axes=(0, 2), workers=1, overwrite_x=True)
        return np.abs(sfft.fftshift(spec, axes=0)).mean(axis=1).T

    impls.append(Impl("scipy.fft fftn + mean|.|", rd_scipy, cube_list))
    try:
        import xwr.rsp.numpy as xrsp

        rsp = xrsp.AWR1642Boost(window=True)

        def rd_xwr(x):
            rd = rsp.doppler_range(x.reshape(1, c, config.num_tx, config.num_rx, s))
            return np.abs(rd).mean(axis=(2, 3))[0].T

        impls.append(Impl("xwr doppler_range + mean|.|", rd_xwr, cube_list))
        inp.peers["xwr_rd"] = rd_xwr
    except Exception as exc:  # pragma: no cover - peer missing
        inp.notes["xwr"] = f"xwr unavailable: {exc}"
    if _import_openradar(inp.notes) is not None:
        from mmwave.dsp.doppler_processing import doppler_processing
        from mmwave.dsp.range_processing import range_processing
        from mmwave.dsp.utils import Window

        def rd_openradar(x):
            rc = range_processing(x, window_type_1d=Window.HANNING)
            _, aoa_in = doppler_processing(
                rc,
                num_tx_antennas=config.num_tx,
                interleaved=False,
                window_type_2d=Window.HANNING,
                accumulate=False,
            )
            return np.abs(np.fft.fftshift(aoa_in, axes=2)).mean(axis=1)

        impls.append(Impl("OpenRadar range + doppler_processing", rd_openradar, cube_list))
    return "RD map", impls, 1


def capon_stages(inp: StageInputs) -> tuple[Stage, Stage]:
    """Capon from the range FFT, and the RA map from the cube: ours and OpenRadar's
    aoa_capon (one call per range bin)."""
    config, cube_list, ours = inp.config, inp.cubes, inp.ours
    s, nv = config.num_samples, config.num_virtual
    capon_impls = [
        Impl(
            f"ours ({ours.engine}, capon_from_range_fft)",
            ours.capon_from_range_fft,
            inp.range_ffts,
            ours=True,
        ),
    ]
    ra_impls = [Impl(f"ours ({ours.engine}, RadarDSP.ra)", ours.ra, cube_list, ours=True)]
    if _import_openradar(inp.notes) is not None:
        from mmwave.dsp import angle_estimation as ae
        from mmwave.dsp.range_processing import range_processing
        from mmwave.dsp.utils import Window

        _, steer = ae.gen_steering_vec(90, 180.0 / config.num_angle_bins, nv)
        steer = steer[: config.num_angle_bins]  # grid -90 deg + j*180/128 deg == angle_bins_rad

        def capon_openradar(y):
            out = np.empty((s, config.num_angle_bins), dtype=np.float32)
            for k in range(s):
                out[k], _ = ae.aoa_capon(y[k], steer, magnitude=True)
            return out

        def ra_openradar(x):
            rc = range_processing(x, window_type_1d=Window.HANNING)  # (C, V, S)
            return capon_openradar(np.ascontiguousarray(rc.transpose(2, 1, 0)))

        capon_impls.append(Impl("OpenRadar aoa_capon x 256 bins", capon_openradar, inp.range_ffts))
        ra_impls.append(Impl("OpenRadar range_processing + aoa_capon", ra_openradar, cube_list))
        inp.peers["openradar_ra"] = ra_openradar
    return ("Capon RA from range FFT", capon_impls, 4), ("RA map from cube", ra_impls, 4)


def rd_ra_stage(inp: StageInputs) -> Stage:
    """RD + RA (one shared range FFT): ours, the float64 reference engine, the fused engine on
    scipy.fft, separate RD and RA calls, and xwr's RD with OpenRadar's Capon."""
    from radar_repr_ros.dsp import RadarDSP

    config, cube_list, ours = inp.config, inp.cubes, inp.ours
    exact = RadarDSP(config, engine="reference")
    on_numpy = RadarDSP(config, backend="numpy")
    impls = [
        Impl(f"ours ({ours.engine}, RadarDSP.maps)", ours.maps, cube_list, ours=True),
        Impl("ours, float64 reference engine", exact.maps, cube_list),
        Impl(f"ours, numpy backend ({on_numpy.engine}, scipy.fft)", on_numpy.maps, cube_list),
        Impl("ours, separate RD and RA calls", lambda x: (ours.rd(x), ours.ra(x)), cube_list),
    ]
    rd_xwr, ra_openradar = inp.peers.get("xwr_rd"), inp.peers.get("openradar_ra")
    if rd_xwr is not None and ra_openradar is not None:
        impls.append(
            Impl("xwr RD + OpenRadar Capon", lambda x: (rd_xwr(x), ra_openradar(x)), cube_list)
        )
    return "RD + RA", impls, 4


def cfar_stage(inp: StageInputs) -> Stage:
    """CA-CFAR on the RD power map: ours (compiled, and the numpy sliding sums), pyapril's
    CA_CFAR and xwr's CACFAR."""
    from radar_repr_ros import dsp
    from radar_repr_ros.dsp.fused import numba_available

    config = inp.config
    c, s = config.num_chirps, config.num_samples
    rd_maps = [dsp.range_doppler_map(x, config) for x in inp.cubes]
    power_maps = [m.astype(np.float32) ** 2 for m in rd_maps]
    guard, train, pfa = (2, 2), (4, 4), 1e-4
    impls = [
        Impl(
            "ours (ca_cfar_2d)",
            lambda p: dsp.ca_cfar_2d(p, guard=guard, train=train, pfa=pfa),
            power_maps,
            ours=True,
        )
    ]
    if numba_available():

        def ca_numpy(p):  # ca_cfar_2d's path without numba, with its value check
            return dsp.ca_cfar_2d(p, guard=guard, train=train, pfa=pfa, engine="numpy")

        impls.append(Impl("ours, numpy path (no numba)", ca_numpy, power_maps))
    try:
        from pyapril.caCfar import CA_CFAR

        # win_param = [est. window width, height, guard width, height] (half sizes)
        cfar_pa = CA_CFAR(
            [guard[1] + train[1], guard[0] + train[0], guard[1], guard[0]],
            10 * math.log10(5.0),
            (s, c),
        )
        impls.append(Impl("pyapril CA_CFAR", cfar_pa, rd_maps))
    except Exception as exc:  # pragma: no cover
        inp.notes["pyapril"] = f"pyapril unavailable: {exc}"
    try:
        import xwr.rsp.numpy as xrsp

        cfar_x = xrsp.CACFAR(guard=guard, train=train, snr_thresh=5.0, discard_range=(0, 0))
        impls.append(Impl("xwr CACFAR", lambda m: cfar_x(m.T[None]), rd_maps))
    except Exception as exc:  # pragma: no cover
        inp.notes["xwr_cfar"] = f"xwr CACFAR unavailable: {str(exc).splitlines()[0]}"
    return "CA-CFAR", impls, 1


def build_stages(
    config: RadarConfig, cubes: np.ndarray, notes: dict[str, str]
) -> dict[str, Stage]:
    """stage key -> (title, implementations (ours first), repeat divisor for slow peers)."""
    from radar_repr_ros import dsp
    from radar_repr_ros.dsp import RadarDSP

    cube_list = list(cubes)
    inp = StageInputs(
        config=config,
        ours=RadarDSP(config),
        cubes=cube_list,
        # (S, V, C) complex64: the range FFT as a float32 pipeline hands it on
        range_ffts=[dsp.range_fft(x, config).astype(np.complex64) for x in cube_list],
        notes=notes,
    )
    stages = {"rd": rd_stage(inp)}
    stages["capon"], stages["ra"] = capon_stages(inp)
    stages["rd_ra"] = rd_ra_stage(inp)
    stages["cfar"] = cfar_stage(inp)
    return stages
