"""``radar-repr bench dsp``: paired, interleaved timing of our DSP against OpenRadar, xwr,
scipy.fft and pyapril, and against this machine's own measured limit.

Why paired: on a shared machine, timing each implementation in its own block gives ratios that
swing 2-4x between runs (another process takes the core during one block and not the other).
Here every stage's implementations are called **frame by frame, interleaved** (ours, peer 1,
peer 2, ours, ... with a rotating order), on the same input, in one process, and each call is
timed by **thread CPU time** (``time.thread_time``: time the core actually spent on us) and by
wall time.  The run is split into ``--blocks`` blocks; a ratio is computed per block (median
of that block's calls) and the table shows the **median over blocks with its spread**
(min..max).

Why a limit: "x peer" only says we beat slow code.  "x limit" compares with what this machine
can do at best, measured in the same process: the FFT throughput of MKL (torch.fft) on
contiguous batches of exactly the stage's transform lengths, the GEMM throughput of a
cache-resident 256x256 sgemm, and the element-wise throughput of a float32 add over one map,
each measured hot (15 calls back to back, median; the add's arrays 64-byte aligned).  They
are measured in every block right before ours is timed warm (best of 3 such measurements), so
that a block's bound and ours come from the same seconds (on a
shared host the speed drifts by tens of per cent during a run), and before every block and
after the last one for the best-of-run rates printed in the header.  A stage's lower bound is
its textbook arithmetic at those rates (the fused engine does about half of it: a real Gram
through the unitary transform, a 15-term quadratic form):

* RD: ``C*V`` range FFTs of length S + ``S*V`` Doppler FFTs of length C (``5 n log2 n`` flops);
* Capon from the range FFT: per range bin the real V x V forward-backward Gram of the ``(V, 2C)``
  snapshots (``2 V^2 2C``), the V x V inverse (``2 V^3``) and the quadratic form over A angles
  (``2 V^2 A``), at the GEMM rate;
* RA from the cube: range FFT + Capon; RD + RA: RD + Capon;
* CA-CFAR: 11 element-wise operations per cell (summed-area table: 2; two box sums: 6; ring,
  scale, compare: 3) at the element-wise rate.

Warm, idle and interleaved.  The limits are measured warm (each kernel called back to back
on the same data), so after each block ours is timed the same way ("warm": 12 calls on one
frame, median): "x limit warm" = ours warm / the bound, like with like.  Two colder
conditions are printed next to it, over the same warm bound:

* "interl.": ours in the paired rotation, after a peer's call (tens of MiB touched: the cube,
  our buffers and the code start cold): what a node sees when other work runs between
  frames;
* "idle": ours after a 5 ms ``time.sleep`` with nothing run in between (12 calls, median):
  a 5 Hz node's thread sleeps between frames.

The limit kernels are not timed cold: a cold library call is no lower bound (tried: in the
rotation, numpy's element-wise add over one map took longer than our whole CA-CFAR, and MKL's
FFT slowed down 2-3x against 1.7x for our RD map), so a cold figure over the warm bound mixes
two conditions.  It is kept (``x_limit``, ``x_limit_idle`` in the JSON) as what a node sees.

Each limit goal gets two verdicts, printed side by side so that neither is read alone: warm
(ours warm over the bound measured right before it in the same block) and, as in earlier
releases, ours interleaved over the best-of-run bound (the strictest: the coldest condition
over the fastest minute).

Threads: one (BLAS/OpenMP pools limited with threadpoolctl, ``torch.set_num_threads(1)``,
scipy.fft ``workers=1``, xwr's FFTW one thread); glibc malloc tuned (``--no-malloc-tuning``
keeps the default).  ``--json OUT`` keeps every figure, every block's medians and ratios.

OpenRadar (``mmwave``) still uses ``np.complex`` (removed in numpy 1.24): the shim
``np.complex = complex`` is set in this benchmark process only, before importing it.
"""
from __future__ import annotations

import json
import math
import platform
import statistics
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig

#: the "x limit" goals: goal key -> (stage key, the most x its lower bound)
LIMIT_GOALS = {"rd_ra_limit": ("rd_ra", 3.0), "capon_limit": ("capon", 4.0),
               "cfar_limit": ("cfar", 4.0)}

GOALS = {
    "rd_ra_limit": "RD + RA <= 3x its lower bound",
    "capon_limit": "Capon (from the range FFT) <= 4x its lower bound",
    "cfar_limit": "CA-CFAR <= 4x its lower bound",
    "capon_peer": "Capon >= 8x faster than OpenRadar aoa_capon",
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


# --- paired, interleaved timing ---------------------------------------------------------------

@dataclass
class Impl:
    """One implementation of a stage: ``fn(inputs[k])`` for frame k."""

    label: str
    fn: Callable[[Any], Any]
    inputs: list
    ours: bool = False
    cpu: list = field(default_factory=list)   # per block: list of seconds
    wall: list = field(default_factory=list)
    warm: list = field(default_factory=list)  # ours only: per block, back-to-back median
    idle: list = field(default_factory=list)  # ours only: per block, median after a sleep


def _median_call(im: Impl, calls: int, sleep_s: float) -> float:
    """Median thread CPU time of ``calls`` calls of ``im`` on its first frame, each after
    ``sleep_s`` of sleep (0: back to back), nothing else run in between."""
    x = im.inputs[0]
    ts = []
    for _ in range(calls):
        if sleep_s:
            time.sleep(sleep_s)
        c0 = time.thread_time()
        im.fn(x)
        ts.append(time.thread_time() - c0)
    return statistics.median(ts)


def warm_block(im: Impl, calls: int = 12) -> None:
    """Ours called back to back on one frame (caches warm, as when the limits are measured):
    appends the block's median thread CPU time to ``im.warm``."""
    im.fn(im.inputs[0])
    im.warm.append(_median_call(im, calls, 0.0))


def idle_block(im: Impl, calls: int = 12, sleep_s: float = 0.005) -> None:
    """Ours after ``sleep_s`` of sleep before every call (a node at 5 Hz sleeps between
    frames): appends the block's median thread CPU time to ``im.idle``."""
    im.idle.append(_median_call(im, calls, sleep_s))


def start_blocks(impls: list[Impl], blocks: int) -> None:
    """Warm every implementation up (plans, caches, buffers) and empty its per-block samples."""
    for im in impls:
        im.fn(im.inputs[0])
        im.cpu, im.wall = [[] for _ in range(blocks)], [[] for _ in range(blocks)]


def paired_block(impls: list[Impl], b: int, repeats: int) -> None:
    """Block ``b``: ``repeats`` rounds over the frames, the implementations interleaved call by
    call in a rotating order."""
    frames = len(impls[0].inputs)
    turn = b * repeats * frames
    for _ in range(repeats):
        for k in range(frames):
            order = impls[turn % len(impls):] + impls[:turn % len(impls)]
            turn += 1
            for im in order:
                x = im.inputs[k]
                w0, c0 = time.perf_counter(), time.thread_time()
                im.fn(x)
                c1, w1 = time.thread_time(), time.perf_counter()
                im.cpu[b].append(c1 - c0)
                im.wall[b].append(w1 - w0)


def _block_medians(samples: list[list[float]]) -> list[float]:
    return [statistics.median(s) for s in samples]


def _spread(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def summarize(impls: list[Impl], lower_bound_s: float | None,
              block_bounds_s: list[float] | None = None) -> dict[str, Any]:
    """Medians (ms) of ours and each peer, per-block ratios, and "x peer" / "x limit" as
    median with min..max over blocks (CPU time; wall time kept alongside).

    ``lower_bound_s``: the stage's bound at the best rates of the whole run;
    ``block_bounds_s``: per block, the bound at the rates measured right before ours was
    timed warm in that block.  "x limit" per block is ours (warm: ``x_limit_warm``, the goals;
    interleaved: ``x_limit``; after a sleep: ``x_limit_idle``) over that block's bound;
    ``x_limit_warm_vs_best`` is ours' fastest warm block over the best-of-run bound and
    ``x_limit_interleaved_vs_best`` ours interleaved over it (the earlier releases' criterion).
    Every "x limit" is a median of per-block ratios (not the ratio of the printed medians)."""
    ours = next(im for im in impls if im.ours)
    ours_cpu = _block_medians(ours.cpu)
    ours_wall = _block_medians(ours.wall)
    rows = []
    for im in impls:
        cpu = _block_medians(im.cpu)
        wall = _block_medians(im.wall)
        row: dict[str, Any] = {
            "label": im.label, "ours": im.ours,
            "cpu_ms": 1e3 * statistics.median([x for blk in im.cpu for x in blk]),
            "wall_ms": 1e3 * statistics.median([x for blk in im.wall for x in blk]),
            "cpu_ms_blocks": [1e3 * v for v in cpu], "wall_ms_blocks": [1e3 * v for v in wall],
        }
        if not im.ours:
            row["x_peer"] = _spread([p / o for p, o in zip(cpu, ours_cpu)])
            row["x_peer_wall"] = _spread([p / o for p, o in zip(wall, ours_wall)])
        rows.append(row)
    out: dict[str, Any] = {"rows": rows}
    if lower_bound_s:
        per_block = list(block_bounds_s) if block_bounds_s else [lower_bound_s] * len(ours_cpu)
        out["lower_bound_best_ms"] = 1e3 * lower_bound_s
        out["lower_bound_ms"] = 1e3 * statistics.median(per_block)
        out["lower_bound_ms_blocks"] = [1e3 * v for v in per_block]
        out["x_limit"] = _spread([o / lb for o, lb in zip(ours_cpu, per_block)])
        if ours.warm:
            out["warm_ms"] = 1e3 * statistics.median(ours.warm)
            out["x_limit_warm"] = _spread([w / lb for w, lb in zip(ours.warm, per_block)])
            out["x_limit_warm_vs_best"] = min(ours.warm) / lower_bound_s
        # the criterion of the earlier releases: ours interleaved over the best-of-run bound
        out["x_limit_interleaved_vs_best"] = _spread([o / lower_bound_s for o in ours_cpu])
        if ours.idle:
            out["idle_ms"] = 1e3 * statistics.median(ours.idle)
            out["x_limit_idle"] = _spread([w / lb for w, lb in zip(ours.idle, per_block)])
    return out


# --- this machine's limits ------------------------------------------------------------------------

def fft_flops(n: int, batch: int) -> float:
    """Conventional complex FFT flop count ``5 n log2 n`` per transform."""
    return 5.0 * n * math.log2(n) * batch


def _aligned(shape: tuple[int, ...], align: int = 64) -> np.ndarray:
    """An uninitialised float32 array whose data start on an ``align``-byte boundary."""
    n = int(np.prod(shape))
    raw = np.empty(n + align // 4, dtype=np.float32)
    skip = (-raw.ctypes.data % align) // 4
    return raw[skip:skip + n].reshape(shape)


def limit_kernels(config: RadarConfig) -> dict[str, tuple[Callable[[], Any], float]]:
    """The kernels the limits are measured with: rate key -> (call, flops or element operations
    per call): FFT (MKL via torch, and scipy), GEMM (sgemm 256^3: torch, numpy) and a float32
    add over one map."""
    import scipy.fft as sfft
    c, v, s = config.cube_shape
    rng = np.random.default_rng(1)
    a_r = (rng.standard_normal((c * v, s)) + 1j * rng.standard_normal((c * v, s))).astype(np.complex64)
    a_d = (rng.standard_normal((s * v, c)) + 1j * rng.standard_normal((s * v, c))).astype(np.complex64)
    g = rng.standard_normal((256, 256)).astype(np.float32)
    # 64-byte aligned: numpy's 16-byte alignment halves the add's rate (split cache-line
    # loads; measured 4.1-4.7 against 8.2 Gop/s), and the bound is the machine's best
    m1, m2, m3 = (_aligned((s, c)) for _ in range(3))
    m1[:] = rng.standard_normal((s, c))
    m2[:] = rng.standard_normal((s, c))
    fns: dict[str, tuple[Callable[[], Any], float]] = {}
    try:
        import torch
        tr, td, tg = torch.from_numpy(a_r), torch.from_numpy(a_d), torch.from_numpy(g)
        fns["fft_range_torch"] = (lambda: torch.fft.fft(tr, dim=-1), fft_flops(s, c * v))
        fns["fft_doppler_torch"] = (lambda: torch.fft.fft(td, dim=-1), fft_flops(c, s * v))
        fns["gemm_torch"] = (lambda: torch.mm(tg, tg), 2.0 * 256 ** 3)
    except ImportError:  # pragma: no cover - torch is a core dependency
        pass
    fns["fft_range_scipy"] = (lambda: sfft.fft(a_r, axis=-1, workers=1), fft_flops(s, c * v))
    fns["fft_doppler_scipy"] = (lambda: sfft.fft(a_d, axis=-1, workers=1), fft_flops(c, s * v))
    fns["gemm_numpy"] = (lambda: g @ g, 2.0 * 256 ** 3)
    fns["elementwise"] = (lambda: np.add(m1, m2, out=m3), float(s * c))
    return fns


def measure_limits(config: RadarConfig, blocks: int,
                   fns: dict[str, tuple[Callable[[], Any], float]] | None = None
                   ) -> dict[str, Any]:
    """FFT, GEMM and element-wise throughput of :func:`limit_kernels` (15 calls back to back,
    median), best block of ``blocks`` blocks, in this process."""
    fns = fns or limit_kernels(config)
    rates: dict[str, list[float]] = {k: [] for k in fns}
    for fn, _ in fns.values():
        fn()
    for _ in range(blocks):
        for key, (fn, work) in fns.items():
            ts = []
            for _ in range(15):
                t0 = time.thread_time()
                fn()
                ts.append(time.thread_time() - t0)
            rates[key].append(work / max(statistics.median(ts), 1e-9))
    best = {k: max(v) for k, v in rates.items()}

    def pick(prefix: str) -> tuple[float, str]:
        cands = {k: r for k, r in best.items() if k.startswith(prefix)}
        key = max(cands, key=cands.get)
        return cands[key], key.rsplit("_", 1)[-1]

    fft_r, fft_r_by = pick("fft_range")
    fft_d, fft_d_by = pick("fft_doppler")
    gemm, gemm_by = pick("gemm")
    return {
        "fft_range_gflops": fft_r / 1e9, "fft_range_by": fft_r_by,
        "fft_doppler_gflops": fft_d / 1e9, "fft_doppler_by": fft_d_by,
        "gemm_gflops": gemm / 1e9, "gemm_by": gemm_by,
        "elementwise_gops": best["elementwise"] / 1e9,
        "all_gflops_blocks": {k: [r / 1e9 for r in v] for k, v in rates.items()},
    }


def lower_bounds(config: RadarConfig, lim: dict[str, Any]) -> dict[str, float]:
    """Seconds per frame of each stage at the measured rates (module docstring)."""
    c, v, s = config.cube_shape
    a = config.num_angle_bins
    t_range = fft_flops(s, c * v) / (lim["fft_range_gflops"] * 1e9)
    t_dopp = fft_flops(c, s * v) / (lim["fft_doppler_gflops"] * 1e9)
    capon_flops = s * (2 * v * v * 2 * c + 2 * v ** 3 + 2 * v * v * a)
    t_capon = capon_flops / (lim["gemm_gflops"] * 1e9)
    t_cfar = 11.0 * s * c / (lim["elementwise_gops"] * 1e9)
    return {"rd": t_range + t_dopp, "capon": t_capon, "ra": t_range + t_capon,
            "rd_ra": t_range + t_dopp + t_capon, "cfar": t_cfar}


# --- the stages ---------------------------------------------------------------------------------

def _import_openradar(notes: dict[str, str]):
    try:
        if not hasattr(np, "complex"):
            np.complex = complex  # OpenRadar shim, this benchmark process only
        import mmwave.dsp  # noqa: F401
        return mmwave
    except Exception as exc:  # pragma: no cover
        notes["openradar"] = f"OpenRadar unavailable: {exc}"
        return None


def build_stages(config: RadarConfig, cubes: np.ndarray, notes: dict[str, str]
                 ) -> dict[str, tuple[str, list[Impl], int]]:
    """stage key -> (title, implementations (ours first), repeat divisor for slow peers)."""
    import scipy.fft as sfft

    from radar_repr_ros import dsp
    from radar_repr_ros.dsp import RadarDSP

    c, nv, s = config.cube_shape
    cube_list = list(cubes)
    ours = RadarDSP(config)  # the object every entry point uses (default options)
    prev = RadarDSP(config, engine="torch")  # the float32 torch engine (before the kernels)
    rfft_list = [dsp.range_fft(x, config, backend="numpy") for x in cube_list]  # (S, V, C)
    stages: dict[str, tuple[str, list[Impl], int]] = {}

    # RD map
    rd_impls = [Impl(f"ours ({ours.engine}, RadarDSP.rd)", ours.rd, cube_list, ours=True),
                Impl("ours, torch engine", prev.rd, cube_list)]
    w_r = np.hanning(s).astype(np.float32)
    w_d = np.hanning(c).astype(np.float32)
    w2 = (w_d[:, None, None] * w_r[None, None, :]).astype(np.float32)

    def rd_scipy(x):
        spec = sfft.fftn(x * w2, axes=(0, 2), workers=1, overwrite_x=True)
        return np.abs(sfft.fftshift(spec, axes=0)).mean(axis=1).T

    rd_impls.append(Impl("scipy.fft fftn + mean|.|", rd_scipy, cube_list))
    try:
        import xwr.rsp.numpy as xrsp
        rsp = xrsp.AWR1642Boost(window=True)

        def rd_xwr(x):
            rd = rsp.doppler_range(x.reshape(1, c, config.num_tx, config.num_rx, s))
            return np.abs(rd).mean(axis=(2, 3))[0].T

        rd_impls.append(Impl("xwr doppler_range + mean|.|", rd_xwr, cube_list))
    except Exception as exc:  # pragma: no cover - peer missing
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

        rd_impls.append(Impl("OpenRadar range + doppler_processing", rd_openradar, cube_list))
    stages["rd"] = ("RD map", rd_impls, 1)

    # Capon from the range FFT, RA from the cube
    capon_impls = [Impl(f"ours ({ours.engine}, capon_from_range_fft)",
                        ours.capon_from_range_fft, rfft_list, ours=True),
                   Impl("ours, torch engine", prev.capon_from_range_fft, rfft_list)]
    ra_impls = [Impl(f"ours ({ours.engine}, RadarDSP.ra)", ours.ra, cube_list, ours=True),
                Impl("ours, torch engine", prev.ra, cube_list)]
    if mm is not None:
        from mmwave.dsp import angle_estimation as ae
        from mmwave.dsp.range_processing import range_processing
        from mmwave.dsp.utils import Window
        _, steer = ae.gen_steering_vec(90, 180.0 / config.num_angle_bins, nv)
        steer = steer[:config.num_angle_bins]  # grid -90 deg + j*180/128 deg == angle_bins_rad

        def capon_openradar(y):
            out = np.empty((s, config.num_angle_bins), dtype=np.float32)
            for k in range(s):
                out[k], _ = ae.aoa_capon(y[k], steer, magnitude=True)
            return out

        def ra_openradar(x):
            rc = range_processing(x, window_type_1d=Window.HANNING)  # (C, V, S)
            return capon_openradar(np.ascontiguousarray(rc.transpose(2, 1, 0)))

        capon_impls.append(Impl("OpenRadar aoa_capon x 256 bins", capon_openradar, rfft_list))
        ra_impls.append(Impl("OpenRadar range_processing + aoa_capon", ra_openradar, cube_list))
    stages["capon"] = ("Capon RA from range FFT", capon_impls, 4)
    stages["ra"] = ("RA map from cube", ra_impls, 4)

    # RD + RA (shared range FFT)
    exact = RadarDSP(config, precision="float64")
    on_numpy = RadarDSP(config, backend="numpy")
    both = [Impl(f"ours ({ours.engine}, RadarDSP.maps)", ours.maps, cube_list, ours=True),
            Impl("ours, torch engine", prev.maps, cube_list),
            Impl("ours, float64 (module function)", exact.maps, cube_list),
            Impl(f"ours, numpy backend ({on_numpy.engine}, scipy.fft)", on_numpy.maps,
                 cube_list),
            Impl("ours, separate RD and RA calls", lambda x: (ours.rd(x), ours.ra(x)), cube_list)]
    if mm is not None and "xwr" not in notes:
        both.append(Impl("xwr RD + OpenRadar Capon", lambda x: (rd_xwr(x), ra_openradar(x)),
                         cube_list))
    stages["rd_ra"] = ("RD + RA", both, 4)

    # CA-CFAR
    rd_maps = [dsp.range_doppler_map(x, config) for x in cube_list]
    power_maps = [m.astype(np.float32) ** 2 for m in rd_maps]
    guard, train, pfa = (2, 2), (4, 4), 1e-4
    cfar = [Impl("ours (ca_cfar_2d)",
                 lambda p: dsp.ca_cfar_2d(p, guard=guard, train=train, pfa=pfa), power_maps,
                 ours=True)]
    from radar_repr_ros.dsp import cfar as cfar_mod
    if cfar_mod._ca_kernel() is not None:
        def ca_numpy(p):  # ca_cfar_2d's path without numba, with its value check
            q = p[None]
            cfar_mod._check_power_values(q)
            return cfar_mod._ca_numpy(q, guard, train,
                                      *cfar_mod._ca_counts_alpha(s, c, guard, train, pfa, 1.0))
        cfar.append(Impl("ours, numpy path (no numba)", ca_numpy, power_maps))
    try:
        from pyapril.caCfar import CA_CFAR
        # win_param = [est. window width, height, guard width, height] (half sizes)
        cfar_pa = CA_CFAR([guard[1] + train[1], guard[0] + train[0], guard[1], guard[0]],
                          10 * math.log10(5.0), (s, c))
        cfar.append(Impl("pyapril CA_CFAR", cfar_pa, rd_maps))
    except Exception as exc:  # pragma: no cover
        notes["pyapril"] = f"pyapril unavailable: {exc}"
    try:
        import xwr.rsp.numpy as xrsp
        cfar_x = xrsp.CACFAR(guard=guard, train=train, snr_thresh=5.0, discard_range=(0, 0))
        cfar.append(Impl("xwr CACFAR", lambda m: cfar_x(m.T[None]), rd_maps))
    except Exception as exc:  # pragma: no cover
        notes["xwr_cfar"] = f"xwr CACFAR unavailable: {str(exc).splitlines()[0]}"
    stages["cfar"] = ("CA-CFAR", cfar, 1)
    return stages


def scaling(config: RadarConfig, sizes=(1, 16, 64), repeats: int = 3,
            stream_batches: int = 8) -> dict[str, Any]:
    """Per-frame RD + RA cost against batch size N and the caller's thread count (torch
    intra-op + BLAS), wall time per call / N, median of ``repeats`` interleaved calls:

    * ``module``: :func:`range_doppler_azimuth_maps` (the pre-RadarDSP path, whole batch at
      once, runs with the caller's threads);
    * ``RadarDSP(threads=None)``: our pipeline with the caller's threads;
    * ``RadarDSP()`` (default ``threads=1``): pinned to one thread during its calls;
    * ``iter_maps(workers=2)``: a stream of ``stream_batches`` batches of 16 through
      the second core (worker started and warmed before timing).
    """
    from threadpoolctl import threadpool_limits

    from radar_repr_ros.dsp import RadarDSP, range_doppler_azimuth_maps
    from radar_repr_ros.dsp.backend import _import_torch
    torch = _import_torch()
    base = bench_cubes(config, 4, seed=3)
    rows = []
    pinned, free = RadarDSP(config), RadarDSP(config, threads=None)
    impls = {"module": lambda x: range_doppler_azimuth_maps(x, config),
             "RadarDSP(threads=None)": free.maps, "RadarDSP(threads=1)": pinned.maps}
    for threads in (1, 2):
        with threadpool_limits(limits=threads):
            if torch is not None:
                torch.set_num_threads(threads)
            for n in sizes:
                x = np.ascontiguousarray(np.resize(base, (n, *config.cube_shape)))
                for fn in impls.values():
                    fn(x)  # warm-up
                samples = {k: [] for k in impls}
                for r in range(repeats):
                    keys = list(impls)[r % len(impls):] + list(impls)[:r % len(impls)]
                    for k in keys:
                        t0 = time.perf_counter()
                        impls[k](x)
                        samples[k].append((time.perf_counter() - t0) / n)
                rows.append({"threads": threads, "N": n,
                             **{k: 1e3 * statistics.median(v) for k, v in samples.items()}})
    if torch is not None:
        torch.set_num_threads(1)
    stream = [np.ascontiguousarray(np.resize(base, (16, *config.cube_shape)))] * stream_batches
    with RadarDSP(config) as dsp2:
        list(dsp2.iter_maps(stream[:1], workers=2))
        deadline = time.time() + 60
        while not dsp2._worker._poll_ready(0.2) and time.time() < deadline:
            pass
        one, two = [], []
        for _ in range(max(1, repeats - 1)):
            t0 = time.perf_counter()
            for _ in dsp2.iter_maps(stream, workers=1):
                pass
            one.append((time.perf_counter() - t0) / (16 * stream_batches))
            t0 = time.perf_counter()
            for _ in dsp2.iter_maps(stream, workers=2):
                pass
            two.append((time.perf_counter() - t0) / (16 * stream_batches))
    return {"rows": rows, "stream_frames": 16 * stream_batches,
            "stream_workers1_ms": 1e3 * statistics.median(one),
            "stream_workers2_ms": 1e3 * statistics.median(two)}


def _print_scaling(sc: dict[str, Any]) -> None:
    keys = [k for k in sc["rows"][0] if k not in ("threads", "N")]
    print("  scaling: RD + RA wall ms per frame, median of interleaved calls "
          "(caller's torch+BLAS threads x batch N)")
    print(f"  {'threads':>8}{'N':>5}" + "".join(f"{k:>26}" for k in keys))
    for row in sc["rows"]:
        print(f"  {row['threads']:>8}{row['N']:>5}" + "".join(f"{row[k]:>26.2f}" for k in keys))
    print(f"  stream of {sc['stream_frames']} frames in batches of 16: iter_maps workers=1 "
          f"{sc['stream_workers1_ms']:.2f} ms/frame ({1e3 / sc['stream_workers1_ms']:.0f} "
          f"frames/s), workers=2 {sc['stream_workers2_ms']:.2f} ms/frame "
          f"({1e3 / sc['stream_workers2_ms']:.0f} frames/s)")


def run(args) -> int:
    from threadpoolctl import threadpool_limits

    from radar_repr_ros.dsp.allocator import tune_malloc

    tuned = False if getattr(args, "no_malloc_tuning", False) else tune_malloc()
    frames = int(getattr(args, "frames", 4))
    repeats = int(getattr(args, "repeats", 8))
    blocks = int(getattr(args, "blocks", 5) or 5)
    if frames < 1 or repeats < 1 or blocks < 3:
        raise ValueError("--frames and --repeats must be >= 1 and --blocks >= 3")
    from radar_repr_ros.dsp.backend import torch_available
    torch_threads = None
    if torch_available():
        import torch
        torch_threads = torch.get_num_threads()
        torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            results = _run(frames, repeats, blocks)
    finally:
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
    results["malloc_tuned"] = tuned
    if getattr(args, "scaling", False):
        results["scaling"] = scaling(RadarConfig(), repeats=max(3, min(repeats, 5)))
    _print_table(results)
    if "scaling" in results:
        _print_scaling(results["scaling"])
    out = getattr(args, "json", None)
    if out:
        with open(out, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=2, sort_keys=True)
        print(f"wrote {out}")
    return 0


def _run(frames: int, repeats: int, blocks: int) -> dict[str, Any]:
    import scipy

    config = RadarConfig()
    cubes = bench_cubes(config, frames)
    notes: dict[str, str] = {}
    stages = build_stages(config, cubes, notes)
    for _, impls, _ in stages.values():
        start_blocks(impls, blocks)
    # The machine's FFT/GEMM/element-wise rates are measured before every block and after the
    # last one; the limit is the best rate of all of them (the machine's speed drifts by tens
    # of per cent over a run on a shared host: a single measurement may catch a slow minute).
    # Like with like: right before ours is timed warm in a block, the limit kernels are timed
    # warm too (the same seconds of a drifting machine): that block's bound of the stage.
    kernels = limit_kernels(config)
    limits_blocks = []
    warm_bounds: dict[str, list[float]] = {key: [] for key in stages}
    for b in range(blocks):
        limits_blocks.append(measure_limits(config, 1, kernels))
        for key, (_, impls, slow) in stages.items():
            paired_block(impls, b, max(1, repeats // slow))
            ours_impl = next(im for im in impls if im.ours)
            lim = measure_limits(config, 3, kernels)  # best of 3: a 4 us add is noisy
            warm_bounds[key].append(lower_bounds(config, lim)[key])
            warm_block(ours_impl)
            idle_block(ours_impl)
    limits_blocks.append(measure_limits(config, 1, kernels))
    rate_keys = [k for k in limits_blocks[0] if k.endswith("_gflops") or k.endswith("_gops")]
    best = {k: max(lb[k] for lb in limits_blocks) for k in rate_keys}
    by = {k: limits_blocks[0][k] for k in limits_blocks[0] if k.endswith("_by")}
    for key in ("fft_range", "fft_doppler", "gemm"):  # which library gave the best rate
        by[f"{key}_by"] = next(lb[f"{key}_by"] for lb in limits_blocks
                               if lb[f"{key}_gflops"] == best[f"{key}_gflops"])
    limits = {**best, **by}
    bounds = lower_bounds(config, limits)
    out_stages = {key: {"title": title, **summarize(impls, bounds.get(key), warm_bounds[key])}
                  for key, (title, impls, _) in stages.items()}
    goals = {key: _goal_le(out_stages[stage].get("x_limit_warm"), target)
             for key, (stage, target) in LIMIT_GOALS.items()}
    goals["capon_peer"] = _goal_peer(out_stages["capon"], "OpenRadar", 8.0)
    # the same goals by the earlier releases' criterion (ours interleaved / the best-of-run
    # bound): printed next to the warm verdict, so that neither is read alone
    goals_interleaved = {
        key: _goal_le(out_stages[stage].get("x_limit_interleaved_vs_best"), target)
        for key, (stage, target) in LIMIT_GOALS.items()}
    versions = f"numpy {np.__version__} scipy {scipy.__version__}"
    try:
        import torch
        versions += f" torch {torch.__version__}"
    except ImportError:  # pragma: no cover
        pass
    return {
        "frames": frames, "repeats": repeats, "blocks": blocks,
        "cube_shape": list(config.cube_shape),
        "timing": "paired: implementations interleaved call by call (rotating order) on the "
                  "same frames; thread CPU time; ratios per block, median [min..max] over blocks",
        "threads": "1 (threadpoolctl BLAS/OpenMP limit, torch.set_num_threads(1), scipy.fft "
                   "workers=1, FFTW 1 thread)",
        "machine": f"{platform.machine()} {platform.processor() or ''} python "
                   f"{platform.python_version()} {versions}",
        "limits": limits,
        "limits_blocks": [{k: lb[k] for k in rate_keys} for lb in limits_blocks],
        "lower_bounds_ms": {k: 1e3 * v for k, v in bounds.items()},
        "stages": out_stages, "goals": goals, "goals_interleaved": goals_interleaved,
        "goal_text": GOALS, "notes": notes,
        "goal_basis": "x_limit_warm: ours warm / the bound at the warm rates (like with like)",
    }


def _goal_le(spread: dict | None, target: float) -> bool | None:
    return None if not spread else bool(spread["median"] <= target)


def _goal_peer(stage: dict, peer: str, target: float) -> bool | None:
    for row in stage["rows"]:
        if peer in row["label"] and "x_peer" in row:
            return bool(row["x_peer"]["median"] >= target)
    return None


def _range_of(r: dict[str, Any], key: str) -> str:
    vals = [lb[key] for lb in r["limits_blocks"]]
    return f"{min(vals):.1f}-{max(vals):.1f}"


def _fmt_spread(sp: dict | None) -> str:
    if not sp:
        return ""
    return f"{sp['median']:.2f}x [{sp['min']:.2f}-{sp['max']:.2f}]"


def _print_table(r: dict[str, Any]) -> None:
    lim = r["limits"]
    print(f"radar-repr bench dsp: {r['frames']} frame(s) x {r['repeats']} repeats x "
          f"{r['blocks']} blocks, cube {tuple(r['cube_shape'])} complex64, threads {r['threads']}")
    print(f"  {r['machine']}")
    print(f"  timing: {r['timing']}")
    print(f"  measured limits: FFT {lim['fft_range_gflops']:.1f} GFLOP/s (n=256, "
          f"{lim['fft_range_by']}), {lim['fft_doppler_gflops']:.1f} GFLOP/s (n=128, "
          f"{lim['fft_doppler_by']}), GEMM {lim['gemm_gflops']:.1f} GFLOP/s ({lim['gemm_by']}), "
          f"element-wise {lim['elementwise_gops']:.2f} Gop/s (best of {len(r['limits_blocks'])} "
          f"measurements, one before each block and one after: FFT n=256 "
          f"{_range_of(r, 'fft_range_gflops')}, GEMM {_range_of(r, 'gemm_gflops')})")
    print(f"  {'stage':<24}{'implementation':<40}{'CPU ms':>8}{'wall ms':>9}"
          f"{'x peer [spread]':>22}{'bound ms':>10}{'warm ms':>9}{'x limit warm':>22}"
          f"{'interl.':>9}{'idle':>8}")
    for st in r["stages"].values():
        first = True
        for row in st["rows"]:
            stage = st["title"] if first else ""
            peer = _fmt_spread(row.get("x_peer")) if not row["ours"] else ""
            bound = warm = xl = xi = xd = ""
            if row["ours"] and "lower_bound_ms" in st:
                bound = f"{st['lower_bound_ms']:.3f}"
                warm = f"{st['warm_ms']:.3f}" if "warm_ms" in st else ""
                xl = _fmt_spread(st.get("x_limit_warm"))
                xi = f"{st['x_limit']['median']:.2f}x"
                xd = f"{st['x_limit_idle']['median']:.2f}x" if "x_limit_idle" in st else ""
            print(f"  {stage:<24}{row['label'][:39]:<40}{row['cpu_ms']:>8.3f}"
                  f"{row['wall_ms']:>9.3f}{peer:>22}{bound:>10}{warm:>9}{xl:>22}{xi:>9}{xd:>8}")
            first = False
    print("  x peer = peer CPU time / ours (>1: ours faster), interleaved; x limit warm = ours "
          "called back to back on one frame / the lower bound at the rates measured warm right "
          "before, per block; interl. = ours interleaved (CPU ms column) / the same bound; idle "
          "= ours after a 5 ms sleep / the same bound; every x limit is the median of per-block "
          "ratios")
    print("  over the header's best-of-run bound: ours' fastest warm block " + "; ".join(
        f"{st['title']} {st['x_limit_warm_vs_best']:.2f}x" for st in r["stages"].values()
        if "x_limit_warm_vs_best" in st))
    print("  goals: warm (like with like) | interleaved over the best-of-run bound (the "
          "criterion of earlier releases):")
    def word(ok):
        return "n/a " if ok is None else ("PASS" if ok else "MISS")

    for key, text in r["goal_text"].items():
        st = r["stages"].get(LIMIT_GOALS.get(key, ("",))[0], {})
        if "x_limit_warm" in st:
            inter = st["x_limit_interleaved_vs_best"]
            print(f"    {word(r['goals'].get(key))} warm {_fmt_spread(st['x_limit_warm'])} | "
                  f"{word(r['goals_interleaved'].get(key))} interleaved "
                  f"{_fmt_spread(inter)}  {text}")
        else:
            print(f"    {word(r['goals'].get(key))}  {text}")
    for k, v in r["notes"].items():
        print(f"  note ({k}): {v}")
