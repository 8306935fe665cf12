"""``radar-repr bench dsp``: our DSP core against OpenRadar, xwr, scipy.fft and pyapril.

Everything runs in this one process on the same synthetic cubes, single-threaded: BLAS/OpenMP
pools limited to 1 thread with threadpoolctl, scipy.fft with ``workers=1``, xwr's FFTW plans
with one thread (its default), torch with ``torch.set_num_threads(1)`` (set here, in the
benchmark; the library never touches torch's threads).  Each figure is the median over
``repeats x frames`` single-frame calls (after one warm-up call), in ms per frame.

Our RD map, Capon and RD+RA rows are timed for both backends (``ours-numpy``, ``ours-torch``,
see :mod:`radar_repr_ros.dsp.backend`); the goals are judged on the default backend
(``backend="auto"``: torch when importable).

OpenRadar (``mmwave``) still uses ``np.complex`` (removed in numpy 1.24): the shim
``np.complex = complex`` is set here, in the benchmark process only, before importing it.
"""
from __future__ import annotations

import json
import math
import platform
import statistics
import time
from typing import Any, Callable

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

GOALS = {
    "rd_vs_xwr": "RD map time <= xwr doppler_range + mean|.| time",
    "capon_speedup": "Capon RA >= 8x faster than OpenRadar aoa_capon loop",
    "rd_ra_ms": "RD + RA together <= 4 ms/frame",
    "cfar_speedup": "2-D CA-CFAR >= 5x faster than pyapril CA_CFAR",
}


def synthesize_cube(config: RadarConfig, targets: list[tuple[float, float, float, float]],
                    noise_std: float = 1.0, rng: np.random.Generator | None = None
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
        cube += amp * np.exp(1j * ph_slow)[:, :, None] * np.exp(2j * np.pi * fb * t_fast)[None, None, :]
    if noise_std > 0:
        cube += (rng.standard_normal(cube.shape) + 1j * rng.standard_normal(cube.shape)) * (noise_std / math.sqrt(2))
    return cube.astype(np.complex64)


def bench_cubes(config: RadarConfig, frames: int, seed: int = 0) -> np.ndarray:
    """``frames`` cubes: scenes of 3-5 point targets in noise, the last one pure random."""
    rng = np.random.default_rng(seed)
    out = np.empty((frames, *config.cube_shape), dtype=np.complex64)
    vmax = config.max_velocity_mps
    for i in range(frames):
        if i == frames - 1 and frames > 1:
            out[i] = (rng.standard_normal(config.cube_shape) + 1j * rng.standard_normal(config.cube_shape)) * 10
            continue
        targets = [(rng.uniform(0.5, 15.0), rng.uniform(-0.8, 0.8) * vmax, rng.uniform(-1.0, 1.0),
                    10 ** rng.uniform(0.5, 2.0)) for _ in range(int(rng.integers(3, 6)))]
        out[i] = synthesize_cube(config, targets, noise_std=9.0, rng=rng)
    return out


def _median_ms(fn: Callable[[Any], Any], inputs: list[Any], repeats: int) -> float:
    fn(inputs[0])  # warm-up (plans, caches)
    samples = []
    for _ in range(repeats):
        for item in inputs:
            t0 = time.perf_counter()
            fn(item)
            samples.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(samples)


def run(args) -> int:
    from threadpoolctl import threadpool_limits

    from radar_repr_ros.dsp.allocator import tune_malloc

    tuned = False if getattr(args, "no_malloc_tuning", False) else tune_malloc()
    frames = int(getattr(args, "frames", 4))
    repeats = int(getattr(args, "repeats", 20))
    if frames < 1 or repeats < 1:
        raise ValueError("--frames and --repeats must be >= 1")
    from radar_repr_ros.dsp.backend import resolve_backend, torch_available
    torch_threads = None
    if torch_available():
        import torch
        torch_threads = torch.get_num_threads()
        torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            results = _run(frames, repeats, resolve_backend("auto"))
    finally:
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
    results["malloc_tuned"] = tuned
    results["notes"]["malloc"] = (
        "glibc mmap/trim thresholds raised for the whole process (all implementations)"
        if tuned else "default glibc malloc: large temporaries page-fault in on every call")
    _print_table(results)
    out = getattr(args, "json", None)
    if out:
        with open(out, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=2, sort_keys=True)
        print(f"wrote {out}")
    return 0


def _run(frames: int, repeats: int, default_backend: str) -> dict[str, Any]:
    import scipy
    import scipy.fft as sfft

    from radar_repr_ros import dsp
    from radar_repr_ros.dsp.backend import torch_available
    from radar_repr_ros.dsp.capon import capon_from_range_fft

    config = RadarConfig()
    cubes = bench_cubes(config, frames)
    cube_list = list(cubes)
    c, nv, s = config.cube_shape
    times: dict[str, float | None] = {}
    notes: dict[str, str] = {}

    backends = ["numpy"] + (["torch"] if torch_available() else [])
    if "torch" not in backends:
        notes["torch"] = "torch unavailable: ours-torch rows skipped"

    def ours(key: str, fn: Callable[[str], Callable[[Any], Any]], inputs: list[Any]) -> None:
        """Time ``fn(backend)`` for each backend; ``key`` = the default backend's figure."""
        for be in ("numpy", "torch"):
            times[f"{key}_{be}"] = (_median_ms(fn(be), inputs, repeats) if be in backends
                                    else None)
        times[key] = times[f"{key}_{default_backend}"]

    # --- RD map ----------------------------------------------------------------------------
    ours("rd_ours", lambda be: lambda x: dsp.range_doppler_map(x, config, backend=be), cube_list)
    w_r = np.hanning(s).astype(np.float32)
    w_d = np.hanning(c).astype(np.float32)
    w2 = (w_d[:, None, None] * w_r[None, None, :]).astype(np.float32)

    def rd_scipy(x):
        spec = sfft.fftn(x * w2, axes=(0, 2), workers=1, overwrite_x=True)
        return np.abs(sfft.fftshift(spec, axes=0)).mean(axis=1).T

    times["rd_scipy"] = _median_ms(rd_scipy, cube_list, repeats)

    try:
        import xwr.rsp.numpy as xrsp
        rsp = xrsp.AWR1642Boost(window=True)

        def rd_xwr(x):
            rd = rsp.doppler_range(x.reshape(1, c, config.num_tx, config.num_rx, s))
            return np.abs(rd).mean(axis=(2, 3))[0].T

        times["rd_xwr"] = _median_ms(rd_xwr, cube_list, repeats)
    except Exception as exc:  # pragma: no cover - peer missing
        times["rd_xwr"] = None
        notes["xwr"] = f"xwr unavailable: {exc}"

    mm = _import_openradar(notes)
    if mm is not None:
        from mmwave.dsp.doppler_processing import doppler_processing
        from mmwave.dsp.range_processing import range_processing
        from mmwave.dsp.utils import Window

        def rd_openradar(x):
            rc = range_processing(x, window_type_1d=Window.HANNING)
            _, aoa_in = doppler_processing(
                rc, num_tx_antennas=config.num_tx, interleaved=False,
                window_type_2d=Window.HANNING, accumulate=False)
            return np.abs(np.fft.fftshift(aoa_in, axes=2)).mean(axis=1)

        times["rd_openradar"] = _median_ms(rd_openradar, cube_list, repeats)
    else:
        times["rd_openradar"] = None

    # --- Capon RA ------------------------------------------------------------------------------
    rfft_list = [dsp.range_fft(x, config, backend="numpy") for x in cube_list]  # (S, V, C)
    ours("capon_ours", lambda be: lambda y: capon_from_range_fft(y, config, backend=be),
         rfft_list)
    ours("ra_ours_from_cube", lambda be: lambda x: dsp.range_azimuth_map(x, config, backend=be),
         cube_list)
    if mm is not None:
        from mmwave.dsp import angle_estimation as ae
        _, steer = ae.gen_steering_vec(90, 180.0 / config.num_angle_bins, nv)
        steer = steer[:config.num_angle_bins]  # grid -90 deg + j*180/128 deg == angle_bins_rad

        def capon_openradar(y):
            out = np.empty((s, config.num_angle_bins), dtype=np.float32)
            for k in range(s):
                out[k], _ = ae.aoa_capon(y[k], steer, magnitude=True)
            return out

        times["capon_openradar"] = _median_ms(capon_openradar, rfft_list,
                                              max(3, repeats // 4))
        notes["capon_openradar"] = f"median over {max(3, repeats // 4)} x {frames} calls"
    else:
        times["capon_openradar"] = None

    # --- RD + RA -------------------------------------------------------------------------------
    ours("rd_ra_ours",
         lambda be: lambda x: dsp.range_doppler_azimuth_maps(x, config, backend=be), cube_list)

    # --- CA-CFAR -----------------------------------------------------------------------------
    rd_maps = [dsp.range_doppler_map(x, config) for x in cube_list]
    power_maps = [m.astype(np.float32) ** 2 for m in rd_maps]
    guard, train, pfa = (2, 2), (4, 4), 1e-4
    times["cfar_ours"] = _median_ms(
        lambda p: dsp.ca_cfar_2d(p, guard=guard, train=train, pfa=pfa), power_maps, repeats)
    try:
        from pyapril.caCfar import CA_CFAR
        # win_param = [est. window width, height, guard width, height] (half sizes)
        cfar_pa = CA_CFAR([guard[1] + train[1], guard[0] + train[0], guard[1], guard[0]],
                          10 * math.log10(5.0), (s, c))
        times["cfar_pyapril"] = _median_ms(cfar_pa, rd_maps, repeats)
    except Exception as exc:  # pragma: no cover
        times["cfar_pyapril"] = None
        notes["pyapril"] = f"pyapril unavailable: {exc}"
    try:
        import xwr.rsp.numpy as xrsp
        cfar_x = xrsp.CACFAR(guard=guard, train=train, snr_thresh=5.0, discard_range=(0, 0))
        times["cfar_xwr"] = _median_ms(lambda m: cfar_x(m.T[None]), rd_maps, repeats)
    except Exception as exc:  # pragma: no cover
        times["cfar_xwr"] = None
        notes["xwr_cfar"] = f"xwr CACFAR unavailable: {str(exc).splitlines()[0]}"

    def ratio(a, b):
        ta, tb = times.get(a), times.get(b)
        return None if not ta or not tb else tb / ta

    pairs = {
        "rd_vs_openradar": ("rd_ours", "rd_openradar"),
        "rd_vs_xwr": ("rd_ours", "rd_xwr"),
        "rd_vs_scipy": ("rd_ours", "rd_scipy"),
        "capon_vs_openradar": ("capon_ours", "capon_openradar"),
        "ra_from_cube_vs_openradar_capon": ("ra_ours_from_cube", "capon_openradar"),
    }
    speedups = {}
    for name, (a, b) in pairs.items():
        speedups[name] = ratio(a, b)  # default backend
        for be in ("numpy", "torch"):
            speedups[f"{name}_{be}"] = ratio(f"{a}_{be}", b)
    speedups["cfar_vs_pyapril"] = ratio("cfar_ours", "cfar_pyapril")
    speedups["cfar_vs_xwr"] = ratio("cfar_ours", "cfar_xwr")
    goals = {
        "rd_vs_xwr": _goal(speedups["rd_vs_xwr"], 1.0),
        "capon_speedup": _goal(speedups["capon_vs_openradar"], 8.0),
        "rd_ra_ms": None if times["rd_ra_ours"] is None else bool(times["rd_ra_ours"] <= 4.0),
        "cfar_speedup": _goal(speedups["cfar_vs_pyapril"], 5.0),
    }
    versions = f"numpy {np.__version__} scipy {scipy.__version__}"
    if "torch" in backends:
        import torch
        versions += f" torch {torch.__version__}"
    return {
        "frames": frames, "repeats": repeats, "cube_shape": list(config.cube_shape),
        "threads": "1 (threadpoolctl BLAS/OpenMP limit, scipy.fft workers=1, FFTW 1 thread, "
                   "torch.set_num_threads(1))",
        "default_backend": default_backend, "backends": backends,
        "machine": f"{platform.machine()} {platform.processor() or ''} python "
                   f"{platform.python_version()} {versions}",
        "ms_per_frame": times, "speedup": speedups, "goals": goals,
        "goal_text": GOALS, "notes": notes,
    }


def _goal(value: float | None, target: float) -> bool | None:
    return None if value is None else bool(value >= target)


def _import_openradar(notes: dict[str, str]):
    try:
        if not hasattr(np, "complex"):
            np.complex = complex  # OpenRadar shim, this benchmark process only
        import mmwave.dsp  # noqa: F401
        return mmwave
    except Exception as exc:  # pragma: no cover
        notes["openradar"] = f"OpenRadar unavailable: {exc}"
        return None


def _fmt(v: float | None, spec: str = "8.3f") -> str:
    return " " * 6 + "n/a" if v is None else format(v, spec)


def _print_table(r: dict[str, Any]) -> None:
    t, sp = r["ms_per_frame"], r["speedup"]
    default = r.get("default_backend", "numpy")
    print(f"radar-repr bench dsp: {r['frames']} frame(s) x {r['repeats']} repeats, cube "
          f"{tuple(r['cube_shape'])} complex64, threads {r['threads']}")
    print(f"  {r['machine']}")
    print(f"  default backend (goals): ours-{default}")
    # (stage, implementation, time key, speedup key or None); peer rows show how much faster
    # ours-numpy and ours-torch are than that peer.
    rows = [
        ("RD map", "ours-numpy (blocked 2-D scipy.fft)", "rd_ours_numpy", None),
        ("", "ours-torch (MKL FFT, strided Doppler)", "rd_ours_torch", None),
        ("", "xwr doppler_range + mean|.|", "rd_xwr", "rd_vs_xwr"),
        ("", "scipy.fft fftn + mean|.|", "rd_scipy", "rd_vs_scipy"),
        ("", "OpenRadar range+doppler", "rd_openradar", "rd_vs_openradar"),
        ("Capon RA", "ours-numpy, from range FFT", "capon_ours_numpy", None),
        ("", "ours-torch, from range FFT", "capon_ours_torch", None),
        ("", "OpenRadar aoa_capon x 256 bins", "capon_openradar", "capon_vs_openradar"),
        ("", "ours-numpy, from cube (incl. range FFT)", "ra_ours_from_cube_numpy", None),
        ("", "ours-torch, from cube (incl. range FFT)", "ra_ours_from_cube_torch", None),
        ("", "OpenRadar aoa_capon (vs ours from cube)", "capon_openradar",
         "ra_from_cube_vs_openradar_capon"),
        ("RD + RA", "ours-numpy, shared range FFT", "rd_ra_ours_numpy", None),
        ("", "ours-torch, shared range FFT", "rd_ra_ours_torch", None),
        ("CA-CFAR", "ours (box sums, numpy)", "cfar_ours", None),
        ("", "pyapril CA_CFAR", "cfar_pyapril", "cfar_vs_pyapril"),
        ("", "xwr CACFAR", "cfar_xwr", "cfar_vs_xwr"),
    ]

    def fx(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.2f}x"

    print(f"  {'stage':<10}{'implementation':<42}{'ms/frame':>10}{'numpy faster':>14}"
          f"{'torch faster':>14}")
    for stage, name, key, skey in rows:
        if skey is None:
            a = b = ""
        elif skey.startswith("cfar"):
            a, b = fx(sp.get(skey)), ""
        else:
            a, b = fx(sp.get(f"{skey}_numpy")), fx(sp.get(f"{skey}_torch"))
        print(f"  {stage:<10}{name:<42}{_fmt(t.get(key)):>10}{a:>14}{b:>14}")
    print(f"  goals (ours-{default}):")
    for key, text in r["goal_text"].items():
        ok = r["goals"].get(key)
        word = "n/a " if ok is None else ("PASS" if ok else "MISS")
        print(f"    {word}  {text}")
    for k, v in r["notes"].items():
        print(f"  note ({k}): {v}")
