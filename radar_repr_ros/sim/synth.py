"""Vectorized FMCW TDM-MIMO ADC synthesis.  Pure numpy, no ROS, no torch.

Signal model (complex baseband, beat signal ``exp(+2j pi f tau)``, conventions of
:mod:`radar_repr_ros.config.radar_config`).  For scatterer ``k`` with complex amplitude
``A_k`` and range ``r_k(t)`` from the radar origin, sample ``n`` of chirp ``m`` of TX ``tx`` on
RX ``rx`` (virtual element ``v = tx * num_rx + rx``) is::

    A_k * exp(4j pi f_c r_k(t_{m,tx}) / c)          # slow time: exact range at each chirp
        * exp(-1j pi v u_y,k)                        # spatial phase of the virtual element
        * exp(2j pi (2 S r_k / c + 2 rdot_k f_c / c) (n - n_c) / fs)   # fast time: beat + Doppler
    n_c = (N - 1) / 2,  f_c = f_start + S * (t_adc_start + n_c / fs)

Everything is referenced to the CENTRE of the sampled sweep: ``t_{m,tx}`` is the time of sample
``n_c`` of that chirp and ``f_c`` the instantaneous carrier there.  Expanding the exact beat phase
``2 pi (2 / c) f(t) r(t)`` about that instant gives the first two lines exactly, so after a range
FFT the chirp-to-chirp phase advances at ``f_c`` (78.58 GHz, the frequency of the config's lambda)
and the measured Doppler scale is exact (``test_doppler_scale_is_exact``).  The Doppler phase
between the two TX slots and the drone's motion (6-DOF, evaluated at each of the 256 chirps) are
exact in slow time.  The fast-time factor uses the range at the frame centre: range migration
within a frame (<= 4 cm at 1.5 m/s, below the 7.3 cm bin) only enters as a phase that is odd in
``n - n_c`` (no net phase, hence no Doppler error), which is what makes each scatterer separable
over samples x chirps x antennas.  ``SimOptions.synthesis="exact"`` computes a frame as two
complex matrix products ``(chirps*rx x K) @ (K x samples)``; the default ``"gridded"`` computes the
same sums of tones as a type-1 NUFFT (:func:`_gridded_tones`: the tones spread on a 512-point grid
as tiled real GEMMs, one 512-point FFT per row), at most ~0.02 counts from ``exact`` (thermal
noise: 9.2 counts rms), i.e. 1 LSB on ~0.2 % of the int16 values.

The first-order IF high-pass filter of the receiver (``config.if_highpass_hz``) multiplies each
tone by its complex gain at the tone's beat frequency (exact in steady state).

Amplitude: radar equation ``P = Pt G(dir)^2 lambda^2 sigma / ((4 pi)^3 R^4)`` (so amplitude
~ sqrt(sigma) / R^2), mapped to ADC counts by ``adc_full_scale_dbm``; thermal noise has power
``k T F fs`` per complex sample; the result is quantized to int16 with clipping.

Real-world errors (``radar_repr_ros.sim.realism``, profile ``lab``) enter as
:class:`FrameImpairments`: chirp-start jitter, LO phase noise, per-channel gain / phase, I/Q
imbalance; geometry errors (mount, reflector phase centre, vibration, range bias) act on the
scatterer geometry in :class:`FrameSimulator`.

Determinism: numpy only (OpenBLAS GEMM, numpy's PCG64 + ziggurat normals), so a seed gives the
same bytes whether torch is installed or not; OpenBLAS's threaded cgemm does not always round
like its serial one, so the GEMMs run on one BLAS thread whatever the process's thread count: 1
or 2 threads give the same bytes too (``test/test_sim_determinism.py``).  The bytes are fixed for
one numpy build and CPU kernel family (OpenBLAS picks its kernels by CPU), which the recipe does
not hide.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from radar_repr_ros.config import SPEED_OF_LIGHT, RadarConfig
from radar_repr_ros.sim.scenarios import CALIBRATION_SCENARIO
from radar_repr_ros.sim.scene import MATERIALS, Plane, Scene
from radar_repr_ros.sim.trajectory import Trajectory

if TYPE_CHECKING:
    from radar_repr_ros.sim.realism import Realism

FULL_SCALE = 32767.0
TWO_PI = 2.0 * math.pi
_ROUND = 1.5 * 2.0**52


@dataclass(frozen=True)
class SimOptions:
    """Which effects to synthesize, and their parameters (SI units, dB where named)."""

    thermal_noise: bool = True
    diffuse: bool = True
    specular: bool = True
    multipath: bool = True  # wall-drone-wall double bounce at twice the range
    leakage: bool = True  # static TX->RX coupling near range zero
    leakage_range_m: float = 0.05
    leakage_power_dbm: float = -40.0
    dc_offset_counts: float = 25.0  # residual offset of the ADC after the IF high-pass filter
    propellers: bool = True
    propeller_rpm: tuple[float, float] = (5400.0, 6600.0)  # hover range, per rotor
    blade_point_rcs_m2: float = 4e-4
    self_coupling_floor_db: float = (
        -15.0
    )  # near-field floor of the element pattern for drone parts
    drone_rcs_m2: float = 0.05  # the drone body seen from a wall mirror
    # Drop scatterers whose coherently integrated SNR over the whole cube is below this
    # (linear): they are invisible under the noise and cost as much as visible ones.
    cull_integrated_snr: float = 1e-2
    quantize: bool = True
    # "gridded": the fast-time sum as a type-1 NUFFT (spreading on a 2x grid as tiled real GEMMs,
    # one 512-point FFT per row, kernel deconvolution), ~1e-6 of the strongest tone away from
    # "exact", the dense (rows x K) @ (K x samples) complex GEMM; see :func:`_gridded_tones`.
    synthesis: str = "gridded"


@dataclass
class ScattererSet:
    """Static scatterers of a scene in the mocap frame, from :func:`discretize_scene`.

    Patches (extended surfaces): RCS = sigma0 * area * cos(incidence)^n.  Points: RCS =
    rcs * max(0, axis . to_radar)^beam_exponent (or isotropic without axis).
    """

    positions: np.ndarray  # (K, 3) m
    normals: np.ndarray  # (K, 3), zero for points
    area_sigma0: np.ndarray  # (K,) m^2: sigma0 * patch area (0 for points)
    exponent: np.ndarray  # (K,) diffuse cos exponent
    two_sided: np.ndarray  # (K,) bool
    point_rcs: np.ndarray  # (K,) m^2 (0 for patches)
    axis: np.ndarray  # (K, 3) boresight of directive points, zero if isotropic
    beam_exponent: np.ndarray  # (K,)
    phase: np.ndarray  # (K,) rad, fixed random phase (speckle)
    names: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.positions)


def discretize_scene(
    scene: Scene, spacing_m: float | dict[str, float] = 0.3, rng: np.random.Generator | None = None
) -> ScattererSet:
    """One scatterer per patch of ``spacing_m`` (per plane kind if a dict), jittered inside its
    patch so that no lattice artefacts appear, each with a fixed random phase."""
    rng = rng if rng is not None else np.random.default_rng(scene.seed)
    pos, nrm, asig, expo, two, prcs, axis, bexp, names = [], [], [], [], [], [], [], [], []
    for plane in scene.planes:
        step = spacing_m.get(plane.kind, 0.3) if isinstance(spacing_m, dict) else float(spacing_m)
        mat = MATERIALS[plane.material]
        nu = max(1, int(round(2 * plane.half_extent[0] / step)))
        nv = max(1, int(round(2 * plane.half_extent[1] / step)))
        du, dv = 2 * plane.half_extent[0] / nu, 2 * plane.half_extent[1] / nv
        iu, iv = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
        u = -plane.half_extent[0] + (iu.ravel() + rng.uniform(0, 1, iu.size)) * du
        v = -plane.half_extent[1] + (iv.ravel() + rng.uniform(0, 1, iv.size)) * dv
        p = plane.center + u[:, None] * plane.u_axis + v[:, None] * plane.v_axis
        k = len(p)
        pos.append(p)
        nrm.append(np.repeat(plane.normal[None], k, 0))
        asig.append(np.full(k, mat.diffuse_sigma0 * du * dv))
        expo.append(np.full(k, mat.diffuse_exponent))
        two.append(np.full(k, plane.two_sided))
        prcs.append(np.zeros(k))
        axis.append(np.zeros((k, 3)))
        bexp.append(np.zeros(k))
        names += [plane.name] * k
    for pt in scene.points:
        pos.append(pt.position[None])
        nrm.append(np.zeros((1, 3)))
        asig.append(np.zeros(1))
        expo.append(np.zeros(1))
        two.append(np.zeros(1, bool))
        prcs.append(np.array([pt.rcs_m2]))
        axis.append(np.zeros((1, 3)) if pt.axis is None else pt.axis[None])
        bexp.append(np.array([pt.beam_exponent]))
        names.append(pt.name)
    k_total = sum(len(p) for p in pos)
    return ScattererSet(
        positions=np.concatenate(pos) if pos else np.zeros((0, 3)),
        normals=np.concatenate(nrm) if nrm else np.zeros((0, 3)),
        area_sigma0=np.concatenate(asig) if asig else np.zeros(0),
        exponent=np.concatenate(expo) if expo else np.zeros(0),
        two_sided=np.concatenate(two) if two else np.zeros(0, bool),
        point_rcs=np.concatenate(prcs) if prcs else np.zeros(0),
        axis=np.concatenate(axis) if axis else np.zeros((0, 3)),
        beam_exponent=np.concatenate(bexp) if bexp else np.zeros(0),
        phase=rng.uniform(0, TWO_PI, k_total),
        names=names,
    )


def element_gain(
    config: RadarConfig, directions: np.ndarray, floor_db: float | None = None
) -> np.ndarray:
    """Linear power gain of one element towards unit ``directions`` (..., 3) in radar_link.

    ``G0 cos(az)^qa cos(el)^qe`` with q chosen so that the pattern is -3 dB at half the stated
    beamwidth, floored at ``backlobe_db`` (or ``floor_db``) relative to the peak; behind the
    radar (x <= 0) only the floor remains.
    """
    d = np.asarray(directions)
    x, y = d[..., 0], d[..., 1]
    qa = math.log(0.5) / math.log(math.cos(math.radians(config.azimuth_beamwidth_deg) / 2))
    qe = math.log(0.5) / math.log(math.cos(math.radians(config.elevation_beamwidth_deg) / 2))
    horiz = np.hypot(x, y)
    cos_az = np.where(horiz > 0, x / np.maximum(horiz, 1e-12), 0.0)
    cos_el = np.clip(horiz, 0.0, 1.0)
    pattern = np.where(x > 0, np.clip(cos_az, 0, 1) ** qa * cos_el**qe, 0.0)
    floor = 10 ** ((config.backlobe_db if floor_db is None else floor_db) / 10)
    return 10 ** (config.antenna_gain_dbi / 10) * np.maximum(pattern, floor)


def received_amplitude_counts(
    config: RadarConfig, rcs_m2: np.ndarray, range_m: np.ndarray, gain_linear: np.ndarray
) -> np.ndarray:
    """ADC amplitude (counts, complex-sample magnitude) of scatterers by the radar equation."""
    pt_mw = 10 ** (config.tx_power_dbm / 10)
    lam = config.wavelength_m
    r = np.maximum(np.asarray(range_m, float), 1e-3)
    pr_mw = pt_mw * gain_linear**2 * lam**2 * np.asarray(rcs_m2) / ((4 * math.pi) ** 3 * r**4)
    return FULL_SCALE * np.sqrt(pr_mw / 10 ** (config.adc_full_scale_dbm / 10))


def scatterer_returns(
    config: RadarConfig,
    options: SimOptions,
    scatterers: ScattererSet,
    origin: np.ndarray,
    rotation: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every scatterer (diffuse patch or point) seen from the radar at ``origin`` (3,) m with
    rotation ``rotation`` (3, 3) (radar_link -> mocap), unculled and without its phase:
    received amplitude (K,) counts, range (K,) m and unit direction (K, 3) in radar_link."""
    sc = scatterers
    rel = sc.positions - origin  # (K, 3)
    dist = np.linalg.norm(rel, axis=1)
    to_radar = -rel / dist[:, None]
    cos_inc = np.einsum("kj,kj->k", sc.normals, to_radar)
    cos_inc = np.where(sc.two_sided, np.abs(cos_inc), cos_inc)
    rcs = np.zeros(len(sc))
    if options.diffuse:
        rcs += np.where(cos_inc > 0, sc.area_sigma0 * np.clip(cos_inc, 0, 1) ** sc.exponent, 0.0)
    axis_dot = np.einsum("kj,kj->k", sc.axis, to_radar)
    directive = np.any(sc.axis != 0, axis=1)
    rcs += sc.point_rcs * np.where(directive, np.clip(axis_dot, 0, 1) ** sc.beam_exponent, 1.0)
    d_radar = rel @ rotation / dist[:, None]  # directions in radar_link
    amp = received_amplitude_counts(config, rcs, dist, element_gain(config, d_radar))
    return amp, dist, d_radar


@dataclass(frozen=True)
class PlaneReturn:
    """One coherent return of a plane: its mirror image (``bounces`` 1, range d) or the
    wall-drone-wall ghost (``bounces`` 2, range 2 d), d the perpendicular distance (m) from the
    radar; amplitude in counts, direction (3,) towards the foot in radar_link."""

    plane: Plane
    bounces: int
    amplitude: float
    distance_m: float
    direction: np.ndarray


def plane_returns(
    config: RadarConfig,
    options: SimOptions,
    planes: list[Plane],
    origin: np.ndarray,
    rotation: np.ndarray,
) -> list[PlaneReturn]:
    """The specular mirror returns and multipath ghosts (per ``options``) of ``planes`` seen
    from the radar at ``origin`` (3,) m with rotation ``rotation`` (3, 3), unculled."""
    out = []
    lam = config.wavelength_m
    for plane in planes:
        mat = MATERIALS[plane.material]
        d_mid = float(plane.signed_distance(origin))
        if d_mid <= 0 and not plane.two_sided:
            continue
        if not plane.contains_projection(origin) or abs(d_mid) < 0.05:
            continue
        sign = 1.0 if d_mid > 0 else -1.0
        d = abs(d_mid)
        # coherent reflection: Fresnel amplitude times the Rayleigh roughness factor
        gamma = mat.reflectivity * math.exp(-0.5 * (4 * math.pi * mat.roughness_rms_m / lam) ** 2)
        area = 4 * plane.half_extent[0] * plane.half_extent[1]
        direction = -sign * plane.normal @ rotation  # towards the foot, in radar_link
        gain = element_gain(config, direction)
        if options.specular:
            # mirror image of the radar at 2d: equivalent RCS pi Gamma^2 d^2 (capped by the
            # far-field flat-plate RCS 4 pi A^2 / lambda^2)
            rcs = gamma**2 * min(math.pi * d * d, 4 * math.pi * area**2 / lam**2)
            amp = received_amplitude_counts(config, rcs, d, gain)
            out.append(PlaneReturn(plane, 1, amp, d, direction))
        if options.multipath:
            # radar -> wall -> drone -> wall -> radar: a point of RCS sigma_d Gamma^4 at 2d
            rcs = options.drone_rcs_m2 * gamma**4
            amp = received_amplitude_counts(config, rcs, 2 * d, gain)
            out.append(PlaneReturn(plane, 2, amp, d, direction))
    return out


def noise_std_counts(config: RadarConfig) -> float:
    """Standard deviation of the complex thermal noise per sample, counts (E|n|^2 = std^2)."""
    return FULL_SCALE * math.sqrt(
        10 ** ((config.noise_power_dbm - config.adc_full_scale_dbm) / 10)
    )


def _cis_cycles(cycles: np.ndarray) -> np.ndarray:
    """exp(2j * pi * cycles) as complex64.

    The whole number of cycles is removed in float64 first (a 10 m range is ~5e3 cycles), so
    the float32 cos/sin only ever see a phase in [-pi, pi]."""
    cycles = np.asarray(cycles, float)
    # x - round(x) by the 1.5 * 2**52 trick: two vector adds, much cheaper than np.floor here;
    # in place in one buffer (fresh temporaries of this size cost page faults, ~3x the time)
    frac = cycles + _ROUND
    frac -= _ROUND
    np.subtract(cycles, frac, out=frac)
    frac *= TWO_PI
    p = frac.astype(np.float32)
    out = np.empty(p.shape, np.complex64)
    np.cos(p, out=out.real)
    np.sin(p, out=out.imag)
    return out


def _cis(phase: np.ndarray) -> np.ndarray:
    """exp(1j * phase) as complex64."""
    return _cis_cycles(np.asarray(phase, float) / TWO_PI)


def _tone(freq_cycles_per_sample: np.ndarray, num: int) -> np.ndarray:
    """exp(2j pi f n) for n < num, shape (K, num): two short exponentials and one outer product
    (n = 16 a + b) instead of K * num sin/cos."""
    f = np.asarray(freq_cycles_per_sample, float)[:, None]
    block = 16 if num % 16 == 0 else 1
    fine = _cis_cycles(f * np.arange(block)[None, :])  # (K, 16)
    coarse = _cis_cycles(f * (block * np.arange(num // block))[None, :])  # (K, num/16)
    return (coarse[:, :, None] * fine[:, None, :]).reshape(len(f), num)


# --- gridded (NUFFT type-1) synthesis of sums of tones -------------------------------------------
# x[r, n] = sum_k c[k, r] exp(2j pi f_k n), n < N: each tone is spread onto a grid of G = 2N
# frequencies with the "exponential of semicircle" kernel phi(z) = exp(beta (sqrt(1 - z^2) - 1))
# of W grid points (Barnett, Magland, af Klinteberg 2019, the FINUFFT kernel; beta = 2.30 W at 2x
# oversampling gives ~10^-(W-1) relative error), one inverse FFT of G points per row gives the
# samples convolved with the kernel's transform, and dividing by that transform gives x.  The
# spreading is done per tile of TILE grid columns as one dense real GEMM (kernel weights are real,
# so they act on interleaved re/im alike).
_NUFFT_W = 8
_NUFFT_BETA = 2.30 * _NUFFT_W
_NUFFT_TILE = 24


def _es_kernel(z: np.ndarray) -> np.ndarray:
    return np.exp(_NUFFT_BETA * (np.sqrt(np.maximum(1.0 - z * z, 0.0)) - 1.0)) * (np.abs(z) <= 1.0)


_DECONV: dict[int, np.ndarray] = {}


def _nufft_deconvolution(num: int) -> np.ndarray:
    """G / phi_hat(n') for n' = -num/2 .. num/2 - 1 (float64, (num,)), phi_hat the kernel's
    continuous Fourier transform at n' / G cycles per grid step (Gauss-Legendre quadrature)."""
    if num not in _DECONV:
        g = 2 * num
        x, w = np.polynomial.legendre.leggauss(200)
        half = _NUFFT_W / 2
        n = np.arange(num) - num // 2
        phi_hat = (
            w[None, :]
            * half
            * _es_kernel(x)[None, :]
            * np.cos(2 * np.pi * n[:, None] * x[None, :] * half / g)
        ).sum(axis=1)
        _DECONV[num] = g / phi_hat
    return _DECONV[num]


def _gridded_order(freq: np.ndarray, num: int) -> np.ndarray:
    """Order of the tones along the spreading grid (stable): tones given in this order are
    spread from contiguous slices of their coefficients, without a gather."""
    u = np.mod(np.asarray(freq, float), 1.0) * (2 * num)
    return np.argsort(np.floor(u - _NUFFT_W / 2).astype(np.int64), kind="stable")


def _gridded_tones(coef_t, freq: np.ndarray, num: int, rows: int | None = None) -> np.ndarray:
    """sum_k coef_t[k, r] exp(2j pi freq_k (n - num/2)) for n < num: (R, num) complex64.

    ``coef_t`` (K, R) complex64, or a function ``(a, b) -> (b - a, R)`` complex64 giving the
    coefficients of tones a..b-1 (then ``rows`` = R, and ``freq`` must be in
    :func:`_gridded_order`): each tile's block is then made where it is used, in cache.
    ``freq`` (K,) cycles per sample (any real value; aliased mod 1).  The centred sample index
    keeps every output inside the kernel's flat passband."""
    block = coef_t if callable(coef_t) else None
    k = len(freq)
    rows = rows if block is not None else coef_t.shape[1]
    g, w, tile = 2 * num, _NUFFT_W, _NUFFT_TILE
    u = np.mod(np.asarray(freq, float), 1.0) * g  # grid coordinate in [0, G)
    j0 = np.floor(u - w / 2).astype(np.int64) + 1  # first grid point of each tone's support
    weights = _es_kernel((j0[:, None] + np.arange(w)[None, :] - u[:, None]) / (w / 2)).astype(
        np.float32
    )
    c = j0 + w  # shifted column (>= 1), folded back mod G at the end
    order = _gridded_order(freq, num)
    c_sorted = c[order]
    in_order = bool(np.all(order == np.arange(k)))  # the caller sorted: tiles are plain slices
    if block is not None and not in_order:
        raise ValueError("coefficient blocks need the tones in _gridded_order")
    tile_of = c_sorted // tile
    ntiles = int((g + 2 * w) // tile + 2)
    grid = np.zeros((ntiles * tile + w, 2 * rows), np.float32)
    real = None if block is not None else coef_t.view(np.float32)  # (K, 2R) interleaved re/im
    bounds = np.searchsorted(tile_of, np.arange(ntiles + 1))
    prod = np.empty((tile + w, 2 * rows), np.float32)
    for t in range(ntiles):
        a, b = bounds[t], bounds[t + 1]
        if a == b:
            continue
        idx = slice(a, b) if in_order else order[a:b]
        local = np.zeros((b - a, tile + w), np.float32)
        off = c_sorted[a:b] - t * tile
        local[np.arange(b - a)[:, None], off[:, None] + np.arange(w)[None, :]] = weights[idx]
        rhs = block(a, b).view(np.float32) if block is not None else real[idx]
        # into one reused buffer: a fresh (tile + W, 2R) result per tile is an mmap + page faults
        np.matmul(local.T, rhs, out=prod)
        grid[t * tile : (t + 1) * tile + w] += prod
    # fold the padded columns back onto grid points 0..G-1 (column c holds grid point c - W)
    full = grid[w : w + g]
    tail = grid[w + g :]
    if len(tail) <= g and w <= g:
        full[: len(tail)] += tail
        full[g - w :] += grid[:w]
    else:  # a grid shorter than the kernel (a few samples per chirp) wraps more than once
        np.add.at(full, np.arange(len(tail)) % g, tail)
        np.add.at(full, (np.arange(w) - w) % g, grid[:w])
    import scipy.fft  # pocketfft in single precision: half the time of numpy.fft's here

    # (G, R): sum_j full[j] exp(+2j pi j n / G) / G, along the grid axis in place of a transpose
    spec = scipy.fft.ifft(full.view(np.complex64), axis=0, workers=1, overwrite_x=True)
    half = num // 2
    out = np.empty((rows, num), np.complex64)
    deconv = _nufft_deconvolution(num).astype(np.float32)[:, None]
    out[:, :half] = (spec[g - half :] * deconv[:half]).T  # n' = -num/2 .. -1
    out[:, half:] = (spec[: num - half] * deconv[half:]).T  # n' = 0 .. num/2 - 1
    return out


@dataclass
class FrameScatterers:
    """Per-frame scatterer contributions ready for synthesis.

    amplitude (K,) complex counts at the frame centre; ranges (K, num_chirps, num_tx) m at the
    centre of each chirp's sampled sweep (:func:`sweep_centre_offsets_s`); u_y (K,) direction
    cosine along radar y at the frame centre."""

    amplitude: np.ndarray
    ranges: np.ndarray
    u_y: np.ndarray


@dataclass
class FrameImpairments:
    """Receiver errors of one frame (``radar_repr_ros.sim.realism``); None fields are off.

    channel_gain (V,) complex: uncalibrated gain and phase of each virtual channel;
    chirp_delay_s (C*TX,): late start of each chirp's ramp against the ADC, s;
    frequency_noise (C*TX, S) float32: LO frequency error at each sample, rad/s;
    iq (mu, nu), each (RX,): I/Q imbalance ``y = mu x + nu conj(x)``."""

    channel_gain: np.ndarray | None = None
    chirp_delay_s: np.ndarray | None = None
    frequency_noise: np.ndarray | None = None
    iq: tuple[np.ndarray, np.ndarray] | None = None


def sweep_centre_offsets_s(config: RadarConfig) -> np.ndarray:
    """Time of the centre sample ``n_c = (N - 1) / 2`` of every chirp after the frame start, s,
    (num_chirps, num_tx): the instant the synthesis references each chirp's phase to."""
    n_c = (config.num_samples - 1) / 2
    return config.chirp_start_times_s() + config.adc_start_time_s + n_c / config.sample_rate_hz


def sweep_centre_frequency_hz(config: RadarConfig) -> float:
    """Instantaneous carrier at the centre sample of the sampled sweep, Hz (78.58 GHz)."""
    n_c = (config.num_samples - 1) / 2
    return config.start_frequency_hz + config.slope_hz_per_s * (
        config.adc_start_time_s + n_c / config.sample_rate_hz
    )


# A strong scatterer's phase-noise skirt is synthesized when its rms exceeds this fraction of the
# thermal noise rms (the rest would change the noise power by < 0.25 %).
PHASE_NOISE_SKIRT_FRACTION = 0.05


def synthesize_cube(
    config: RadarConfig,
    scat: FrameScatterers,
    rng: np.random.Generator | None,
    options: SimOptions = SimOptions(),
    impairments: FrameImpairments | None = None,
) -> np.ndarray:
    """Complex ADC cube (num_chirps, num_virtual, num_samples), counts, before quantization.

    Noise, leakage and DC are added when ``rng`` is given (and enabled in ``options``)."""
    c_, ntx, nrx, s_ = config.num_chirps, config.num_tx, config.num_rx, config.num_samples
    imp = impairments or FrameImpairments()
    cube = np.zeros((c_, ntx, nrx, s_), np.complex64)
    if len(scat.amplitude):
        _synthesize_scatterers(cube, config, scat, rng, options, imp)
    cube = cube.reshape(c_, ntx * nrx, s_)
    if rng is not None:
        if options.leakage:
            _add_leakage_and_dc(cube, config, options, rng)
        if options.thermal_noise:
            _add_thermal_noise(cube, config, rng)
    if imp.iq is not None:
        cube = _iq_imbalance(cube, imp.iq, ntx)
    return cube


def _synthesize_scatterers(
    cube: np.ndarray,
    config: RadarConfig,
    scat: FrameScatterers,
    rng: np.random.Generator | None,
    options: SimOptions,
    imp: FrameImpairments,
) -> None:
    """The K scatterers' tones into ``cube`` (C, TX, RX, S) complex64 counts, by
    ``options.synthesis``; the LO phase-noise skirts of the strong ones need ``rng``."""
    c_, ntx, nrx, s_ = cube.shape
    k = len(scat.amplitude)
    f_c = sweep_centre_frequency_hz(config)
    n_c = (s_ - 1) / 2
    ranges = scat.ranges.reshape(k, c_ * ntx)
    r_mid = ranges.mean(axis=1)
    t_chirp = config.chirp_start_times_s().ravel()
    span = t_chirp[-1] - t_chirp[0]
    rdot = (ranges[:, -1] - ranges[:, 0]) / span if span > 0 else np.zeros(k)
    beat_hz = 2 * config.slope_hz_per_s * r_mid / SPEED_OF_LIGHT + 2 * rdot * f_c / SPEED_OF_LIGHT
    # each scatterer is a steady tone, so the IF high-pass filter is one complex gain per tone;
    # the fast-time tone starts at n = 0, so its phase at the centre sample is taken back here
    gain = (
        scat.amplitude
        * config.if_highpass_response(beat_hz)
        * np.exp(-2j * np.pi * beat_hz * n_c / config.sample_rate_hz)
    )
    cycles = ranges * (2 * f_c / SPEED_OF_LIGHT)  # (K, C*TX)
    if imp.chirp_delay_s is not None:
        # a ramp starting dt late meets the ADC at a frequency S dt lower: phase -2 pi f_IF dt
        cycles -= beat_hz[:, None] * imp.chirp_delay_s[None, :]
    v = np.arange(ntx * nrx).reshape(ntx, nrx)
    spatial = _cis_cycles(-0.5 * v[:, :, None] * scat.u_y[None, None, :])  # (TX, RX, K)
    if imp.channel_gain is not None:
        spatial *= imp.channel_gain.reshape(ntx, nrx, 1).astype(np.complex64)
    skirt = None
    if imp.frequency_noise is not None and rng is not None:
        skirt = _phase_noise_skirt(config, scat.amplitude, r_mid, imp.frequency_noise)
    f_norm = beat_hz / config.sample_rate_hz  # cycles per sample
    if options.synthesis == "exact":
        _dense_tones(cube, cycles, gain, f_norm, spatial, skirt, imp.frequency_noise)
    elif options.synthesis == "gridded":
        _gridded_cube(cube, cycles, gain, f_norm, spatial, skirt, imp.frequency_noise)
    else:
        raise ValueError(f"unknown synthesis {options.synthesis!r}; use 'gridded' or 'exact'")


def _phase_noise_skirt(
    config: RadarConfig,
    amplitude: np.ndarray,
    r_mid: np.ndarray,
    frequency_noise: np.ndarray,
) -> tuple[np.ndarray, np.ndarray] | None:
    """The scatterers whose LO phase-noise skirt matters: (their indices (J,), their round-trip
    delays (J,) float32 s), or None.  ``amplitude`` (K,) counts, ``r_mid`` (K,) m,
    ``frequency_noise`` (C*TX, S) rad/s."""
    # the beat sees phi(t) - phi(t - tau) ~ tau * w(t), w the white frequency noise common to
    # all channels; only strong scatterers' skirts rise above the thermal noise
    tau = 2 * r_mid / SPEED_OF_LIGHT
    sigma_w = float(np.std(frequency_noise)) or 1.0
    strong = np.flatnonzero(
        np.abs(amplitude) * tau * sigma_w > PHASE_NOISE_SKIRT_FRACTION * noise_std_counts(config)
    )
    if len(strong):
        return strong, tau[strong].astype(np.float32)
    return None


def _gridded_cube(cube, cycles, gain, f_norm, spatial, skirt, frequency_noise) -> None:
    """The gridded synthesis into ``cube`` (C, TX, RX, S): the same sums of tones as
    :func:`_dense_tones` by :func:`_gridded_tones`, with rows in (tx, rx, chirp) order."""
    c_, ntx, nrx, s_ = cube.shape
    k = len(gain)
    # tones in grid order (so the spreading reads contiguous slices); the sum is the same
    order = _gridded_order(f_norm, s_)
    f_sorted = f_norm[order]
    # rows in (tx, rx, chirp) order: the per-tile product then runs along 128 chirps
    slow = _cis_cycles(
        np.ascontiguousarray(cycles[order].reshape(k, c_, ntx).transpose(0, 2, 1))
    )  # (K, TX, C)
    # _gridded_tones' samples are n - N/2: exp(2j pi f N/2) puts them back at n
    slow *= (gain[order] * _cis_cycles(f_sorted * (s_ // 2))).astype(np.complex64)[:, None, None]
    slow = slow[:, :, None, :]  # (K, TX, 1, C)
    spatial_k = np.ascontiguousarray(np.moveaxis(spatial, 2, 0)[order])[
        ..., None
    ]  # (K, TX, RX, 1)
    rows = c_ * ntx * nrx

    buf = []  # one reused block buffer (a fresh one per tile is an mmap + page faults)

    def coef(a, b):  # (b - a, TX*RX*C): slow time x spatial phase of tones a..b-1
        if not buf or len(buf[0]) < b - a:
            buf[:] = [np.empty((2 * (b - a), ntx, nrx, c_), np.complex64)]
        block = buf[0][: b - a]
        np.multiply(slow[a:b], spatial_k[a:b], out=block)
        return block.reshape(b - a, rows)

    out = _gridded_tones(coef, f_sorted, s_, rows).reshape(ntx, nrx, c_, s_)
    if skirt is not None:
        rank = np.empty(k, np.int64)
        rank[order] = np.arange(k)
        idx, tau_s = rank[skirt[0]], skirt[1]
        coef_s = (slow[idx] * spatial_k[idx] * tau_s[:, None, None, None]).reshape(len(idx), rows)
        pn = _gridded_tones(coef_s, f_sorted[idx], s_).reshape(ntx, nrx, c_, s_)
        w = frequency_noise.reshape(c_, ntx, s_).transpose(1, 0, 2)[:, None]  # (TX, 1, C, S)
        out += 1j * w * pn  # exp(j dphi) - 1 ~ j dphi for dphi << 1 rad
    cube[:] = out.transpose(2, 0, 1, 3)


def _add_leakage_and_dc(
    cube: np.ndarray, config: RadarConfig, options: SimOptions, rng: np.random.Generator
) -> None:
    """Add to ``cube`` (C, V, S) counts the static TX->RX coupling (a tone at
    ``options.leakage_range_m`` of random phase per channel) and the ADC's DC offset per RX."""
    ntx, nrx = config.num_tx, config.num_rx
    n = np.arange(config.num_samples) / config.sample_rate_hz
    amp = received_leakage_counts(config, options)
    lk_phase = rng.uniform(0, TWO_PI, ntx * nrx)
    f_b = 2 * config.slope_hz_per_s * options.leakage_range_m / SPEED_OF_LIGHT
    leak = (
        amp
        * config.if_highpass_response(f_b)
        * _cis(lk_phase[:, None] + TWO_PI * f_b * n[None, :])
    )
    cube += leak[None]
    dc = options.dc_offset_counts * _cis(rng.uniform(0, TWO_PI, nrx))
    cube += np.tile(dc, ntx)[None, :, None]


def _add_thermal_noise(cube: np.ndarray, config: RadarConfig, rng: np.random.Generator) -> None:
    """Add complex white Gaussian noise of :func:`noise_std_counts` to ``cube`` (C, V, S)."""
    std = noise_std_counts(config) / math.sqrt(2)
    noise = rng.standard_normal(cube.shape + (2,), dtype=np.float32)
    noise *= np.float32(std)
    cube += noise.view(np.complex64)[..., 0]


def _iq_imbalance(cube: np.ndarray, iq: tuple[np.ndarray, np.ndarray], ntx: int) -> np.ndarray:
    """``mu x + nu conj(x)`` per RX (``iq`` = (mu, nu), each (RX,)) of ``cube`` (C, V, S)."""
    # the mixer's I/Q imbalance acts on everything it passes: signal, leakage, noise
    mu, nu = (np.tile(x, ntx).astype(np.complex64)[None, :, None] for x in iq)
    return mu * cube + nu * np.conj(cube)


def _dense_tones(cube, cycles, gain, f_norm, spatial, skirt, frequency_noise) -> None:
    """The exact synthesis into ``cube`` (C, TX, RX, S): per TX one complex GEMM
    ``(chirps*rx, K) @ (K, samples)``; the spatial phase rides on the smaller operand."""
    c_, ntx, nrx, s_ = cube.shape
    k = len(gain)
    slow = _cis_cycles(cycles.T)  # (C*TX, K), the GEMM operand's layout
    slow *= gain.astype(np.complex64)[None, :]
    slow = slow.reshape(c_, ntx, k)
    fast = _tone(f_norm, s_)  # (K, S)
    for tx in range(ntx):
        lhs = (slow[:, tx, None, :] * spatial[None, tx]).reshape(c_ * nrx, k)
        cube[:, tx] = np.matmul(lhs, fast).reshape(c_, nrx, s_)
        if skirt is not None:
            idx, tau_s = skirt
            lhs_s = lhs.reshape(c_, nrx, k)[:, :, idx] * tau_s[None, None, :]
            pn = np.matmul(lhs_s.reshape(c_ * nrx, len(idx)), fast[idx]).reshape(c_, nrx, s_)
            w = frequency_noise.reshape(c_, ntx, s_)[:, tx, None, :]
            cube[:, tx] += 1j * w * pn  # exp(j dphi) - 1 ~ j dphi for dphi << 1 rad


def received_leakage_counts(config: RadarConfig, options: SimOptions) -> float:
    return FULL_SCALE * math.sqrt(
        10 ** ((options.leakage_power_dbm - config.adc_full_scale_dbm) / 10)
    )


def quantize_iq(cube: np.ndarray, overwrite: bool = False) -> tuple[np.ndarray, int]:
    """Round a complex cube to int16 I/Q (..., 2) with clipping; returns (iq, number of clipped
    values).

    Works on a float view of the complex64 data (I and Q interleaved), so no stacked copy is made;
    ``overwrite=True`` rounds ``cube`` itself (the simulator's own buffer) instead of a copy."""
    iq = np.ascontiguousarray(cube, dtype=np.complex64).view(np.float32).reshape(cube.shape + (2,))
    if not (overwrite and np.shares_memory(iq, cube)):
        iq = iq.copy()
    np.rint(iq, out=iq)
    clipped = 0
    if iq.max() > 32767 or iq.min() < -32768:  # two reductions; the masks only when needed
        clipped = int(np.count_nonzero(iq > 32767) + np.count_nonzero(iq < -32768))
        np.clip(iq, -32768, 32767, out=iq)
    return iq.astype(np.int16), clipped


_BLAS = []


def _one_blas_thread():
    """Context that runs numpy's BLAS on one thread.  OpenBLAS's threaded cgemm rounds some
    shapes differently from its serial one (seen: wall seed 2, frame 0), and one thread is also
    the faster here (the GEMMs are small)."""
    if not _BLAS:
        from threadpoolctl import ThreadpoolController

        _BLAS.append(ThreadpoolController())
    return _BLAS[0].limit(limits=1, user_api="blas")


class FrameSimulator:
    """Synthesizes ADC frames of one scene along one trajectory.

    ``frame(k)`` returns (int16 I/Q cube (C, V, S, 2), number of clipped values, stats dict).
    Deterministic: the noise of frame ``k`` comes from ``default_rng([seed, k])``.
    """

    def __init__(
        self,
        config: RadarConfig,
        scene: Scene,
        trajectory: Trajectory,
        *,
        options: SimOptions = SimOptions(),
        start_time_s: float = 0.0,
        spacing_m: float | dict[str, float] | None = None,
        propeller_layout: PropellerLayout | None = None,
        realism: Realism | str = "ideal",
        seed: int | None = None,
    ) -> None:
        from radar_repr_ros.sim.realism import realism_profile

        self.config = config
        self.realism = realism_profile(realism)
        self.scene = scene
        self.trajectory = trajectory
        self.options = options
        self.start_time_s = start_time_s
        spacing = (
            spacing_m
            if spacing_m is not None
            else {"wall": 0.3, "floor": 0.45, "ceiling": 0.45, "shelf": 0.25, "clutter": 0.15}
        )
        scene_rng = np.random.default_rng([scene.seed, 7])
        self.scatterers = discretize_scene(scene, spacing, scene_rng)
        self.propellers = propeller_layout or PropellerLayout.default(scene_rng, options)
        self._chirp_offsets = sweep_centre_offsets_s(config)  # (C, TX)
        self._noise_var = noise_std_counts(config) ** 2
        self._n_total = config.num_chirps * config.num_virtual * config.num_samples
        # the mounting the physics uses; the scene (and so the ground truth) keeps the nominal one
        self.mount = scene.radar_mount
        self._seed = scene.seed if seed is None else int(seed)
        # a calibration bench (``sim.scenarios``): the drone on a jig with its motors off, so no
        # mount or reflector placement error, no vibration and no spinning propellers; the
        # radar's own errors (channels, range bias, I/Q, jitter, phase noise) stay
        self.on_bench = scene.name == CALIBRATION_SCENARIO
        if not self.realism.is_ideal and not self.on_bench:
            self._apply_bag_errors(np.random.default_rng([self._seed, 77]))

    def _apply_bag_errors(self, rng: np.random.Generator) -> None:
        """Per-bag geometry errors of the realism profile: mount misalignment, reflector phase
        centre (split over facets).  Drawn once, unknown to the scene the bag records."""
        from radar_repr_ros.geometry import rotation_matrix_to_quat_xyzw
        from radar_repr_ros.sim.realism import rotation_from_euler_deg
        from radar_repr_ros.sim.scene import RadarMount

        rl = self.realism
        err = rng.normal(0.0, rl.mount_error_deg, 3)
        rot = self.mount.rotation @ rotation_from_euler_deg(*err)
        q = rotation_matrix_to_quat_xyzw(rot[None])[0]
        self.mount = RadarMount(
            translation=self.mount.translation + rng.normal(0, rl.mount_translation_error_m, 3),
            rotation_xyzw=q,
            parent=self.mount.parent,
            child=self.mount.child,
        )
        self.mount_error_deg = err
        target = self.scene.target
        sc = self.scatterers
        if target is None or target not in sc.names or rl.reflector_offset_m == 0:
            return
        i = sc.names.index(target)
        axis = sc.axis[i] if np.any(sc.axis[i]) else np.array([1.0, 0.0, 0.0])
        # the apex sits behind the aperture (along -axis), where the MOCAP origin is taken
        centre = (
            sc.positions[i]
            - rl.reflector_offset_m * axis
            + rng.normal(0, rl.reflector_offset_std_m, 3)
        )
        f = max(1, rl.reflector_facets)
        depth = rng.uniform(-0.5, 0.5, f) * rl.reflector_depth_m
        depth[0] = 0.0
        lateral = rng.normal(0, rl.reflector_depth_m / 4, (f, 3))
        lateral[0] = 0.0
        lateral -= np.outer(lateral @ axis, axis)
        pos = centre[None] + depth[:, None] * axis[None] + lateral
        # the apex (the true trihedral return) keeps most of the RCS, crumpled facets the rest
        weights = np.full(f, 0.45 / max(f - 1, 1))
        weights[0] = 0.55 if f > 1 else 1.0
        keep = [j for j in range(len(sc)) if j != i]

        def cat(arr, new):
            return np.concatenate([arr[keep], new])

        self.scatterers = ScattererSet(
            positions=cat(sc.positions, pos),
            normals=cat(sc.normals, np.zeros((f, 3))),
            area_sigma0=cat(sc.area_sigma0, np.zeros(f)),
            exponent=cat(sc.exponent, np.zeros(f)),
            two_sided=cat(sc.two_sided, np.zeros(f, bool)),
            point_rcs=cat(sc.point_rcs, sc.point_rcs[i] * weights),
            axis=cat(sc.axis, np.repeat(axis[None], f, 0)),
            beam_exponent=cat(sc.beam_exponent, np.full(f, sc.beam_exponent[i])),
            phase=cat(sc.phase, np.concatenate([[sc.phase[i]], rng.uniform(0, TWO_PI, f - 1)])),
            names=[sc.names[j] for j in keep] + [target] * f,
        )

    def impairments(self, k: int, rng: np.random.Generator) -> FrameImpairments:
        """Receiver errors of frame ``k`` (None fields under ``ideal``)."""
        rl, cfg = self.realism, self.config
        if rl.is_ideal:
            return FrameImpairments()
        n_chirps = cfg.num_chirps * cfg.num_tx
        delay = None
        if rl.chirp_jitter_s:
            delay = (rng.uniform(size=n_chirps) < rl.chirp_jitter_probability) * rl.chirp_jitter_s
        freq = None
        sigma_w = rl.frequency_noise_std_rad_s(cfg.sample_rate_hz)
        if sigma_w > 0:
            freq = rng.standard_normal((n_chirps, cfg.num_samples), dtype=np.float32) * np.float32(
                sigma_w
            )
        return FrameImpairments(
            channel_gain=rl.channel_gains(cfg.num_tx, cfg.num_rx),
            chirp_delay_s=delay,
            frequency_noise=freq,
            iq=rl.iq_coefficients(cfg.num_rx),
        )

    def vibration_m(self, t_chirps: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
        """Radar displacement (C*TX, 3) m by drone vibration at the chirp times, or None."""
        rl = self.realism
        if (
            rl.is_ideal
            or self.on_bench
            or not (rl.vibration_rotor_m or rl.vibration_bracket_m or rl.vibration_white_m)
        ):
            return None
        rotor_hz = float(np.mean(np.abs(self.propellers.rates_rad_s))) / TWO_PI
        out = rng.normal(0.0, rl.vibration_white_m, (len(t_chirps), 3))
        for amp, hz in (
            (rl.vibration_rotor_m, rotor_hz),
            (rl.vibration_bracket_m, rl.vibration_bracket_hz),
        ):
            # a line of random direction and phase per frame (its phase wanders between frames)
            direction = rng.normal(size=3)
            direction /= np.linalg.norm(direction)
            out += (
                amp
                * np.sin(TWO_PI * hz * t_chirps + rng.uniform(0, TWO_PI))[:, None]
                * direction[None]
            )
        return out

    def frame_time_s(self, k: int) -> float:
        return self.start_time_s + k * self.config.frame_period_s

    def frame_scatterers(
        self, k: int, rng: np.random.Generator | None = None
    ) -> tuple[FrameScatterers, dict]:
        """Scatterers of frame ``k``; ``rng`` drives the per-frame realism draws (vibration)."""
        cfg, opt = self.config, self.options
        t_chirps, t_mid, o_mid, r_mid, o_ch = self.radar_track(k, rng)
        amps, ranges, uys = [], [], []
        stats = {"scatterers": len(self.scatterers)}
        # --- static scatterers: walls, floor, ceiling, shelves, points ------------------------
        if len(self.scatterers):
            a, r, u, stats["visible"] = self._static_returns(o_mid, r_mid, o_ch)
            amps += a
            ranges += r
            uys += u
        # --- specular mirror returns and wall-drone-wall ghosts --------------------------------
        if opt.specular or opt.multipath:
            a, r, u = self._specular(o_mid, r_mid, o_ch)
            amps += a
            ranges += r
            uys += u
        # --- the drone itself: propellers (micro-Doppler near range zero) ------------------------
        if opt.propellers and not self.on_bench:
            a, r, u = self.propellers.contributions(cfg, self.mount, t_chirps.ravel(), t_mid, opt)
            amps.append(a)
            ranges.append(r)
            uys.append(u)
        scat = self._stacked(amps, ranges, uys)
        stats["synthesized"] = len(scat.amplitude)
        return scat, stats

    def radar_track(self, k: int, rng: np.random.Generator | None = None):
        """The radar's motion in frame ``k``: chirp times (C, TX) s, the frame centre time s, the
        radar origin (3,) m and rotation (3, 3) (radar_link -> mocap) at that centre, and the
        origin at each chirp (C*TX, 3) m, with the vibration of ``rng`` when given."""
        cfg, mount = self.config, self.mount
        t0 = self.frame_time_s(k)
        t_chirps = t0 + self._chirp_offsets  # (C, TX)
        t_mid = t0 + cfg.active_frame_time_s / 2
        base_pos = self.trajectory.position(np.append(t_chirps.ravel(), t_mid))
        base_rot = self.trajectory.rotation(np.append(t_chirps.ravel(), t_mid))
        origins = base_pos + base_rot @ mount.translation  # (C*TX+1, 3)
        rots = base_rot @ mount.rotation  # radar -> mocap
        o_mid, r_mid = origins[-1], rots[-1]
        o_ch = origins[:-1]
        vib = self.vibration_m(t_chirps.ravel(), rng) if rng is not None else None
        if vib is not None:
            o_ch = o_ch + vib
        return t_chirps, t_mid, o_mid, r_mid, o_ch

    def _static_returns(self, o_mid: np.ndarray, r_mid: np.ndarray, o_ch: np.ndarray):
        """Diffuse patches and points of the scene seen from the radar origin ``o_mid`` (3,) m
        with rotation ``r_mid`` (3, 3): lists of complex amplitudes (K,) counts, ranges
        (K, C*TX) m from the chirp origins ``o_ch`` (C*TX, 3) and u_y (K,), and the number K of
        scatterers above the culling SNR."""
        opt, sc = self.options, self.scatterers
        amp, _, d_radar = scatterer_returns(self.config, opt, sc, o_mid, r_mid)
        keep = amp**2 * self._n_total / self._noise_var >= opt.cull_integrated_snr
        idx = np.flatnonzero(keep)
        if not len(idx):
            return [], [], [], int(keep.sum())
        p = sc.positions[idx]
        # |p - o|^2 for every chirp, as one GEMM
        # (in place: fresh temporaries of (K, 256) float64 cost page faults)
        r2 = 2 * p @ o_ch.T
        np.subtract((p * p).sum(1)[:, None], r2, out=r2)
        r2 += (o_ch * o_ch).sum(1)[None, :]
        np.maximum(r2, 0, out=r2)
        ranges = np.sqrt(r2, out=r2)
        return [amp[idx] * np.exp(1j * sc.phase[idx])], [ranges], [d_radar[idx, 1]], len(idx)

    def _stacked(self, amps: list, ranges: list, uys: list) -> FrameScatterers:
        """One :class:`FrameScatterers` from the per-source lists, with the range bias."""
        cfg = self.config
        if not amps:
            return FrameScatterers(
                np.zeros(0, complex), np.zeros((0, cfg.num_chirps, cfg.num_tx)), np.zeros(0)
            )
        rng_all = np.concatenate(ranges).reshape(-1, cfg.num_chirps, cfg.num_tx)
        if self.realism.range_bias_m:
            rng_all = rng_all + self.realism.range_bias_m  # the feed lines lengthen every path
        return FrameScatterers(np.concatenate(amps), rng_all, np.concatenate(uys))

    def _specular(self, o_mid, r_mid, o_ch):
        """The :func:`plane_returns` at ``o_mid``, ``r_mid`` (ghosts culled by SNR), ranges at
        each chirp origin ``o_ch``: lists of amplitudes, ranges (1, C*TX) m and u_y."""
        opt = self.options
        amps, ranges, uys = [], [], []
        for ret in plane_returns(self.config, opt, self.scene.planes, o_mid, r_mid):
            snr = ret.amplitude**2 * self._n_total / self._noise_var
            if ret.bounces == 2 and not snr >= opt.cull_integrated_snr:
                continue
            d_ch = np.abs(ret.plane.signed_distance(o_ch))  # perpendicular distance at each chirp
            amps.append(np.atleast_1d(ret.amplitude).astype(complex))
            ranges.append(d_ch[None] if ret.bounces == 1 else 2 * d_ch[None])
            uys.append(np.atleast_1d(ret.direction[1]))
        return amps, ranges, uys

    def frame(self, k: int) -> tuple[np.ndarray, int, dict]:
        with _one_blas_thread():
            return self._frame(k)

    def _frame(self, k: int) -> tuple[np.ndarray, int, dict]:
        real_rng = None if self.realism.is_ideal else np.random.default_rng([self._seed, 3000 + k])
        scat, stats = self.frame_scatterers(k, real_rng)
        imp = self.impairments(k, real_rng) if real_rng is not None else None
        rng = np.random.default_rng([self.scene.seed, 1000 + k])
        cube = synthesize_cube(self.config, scat, rng, self.options, imp)
        if not self.options.quantize:
            return cube, 0, stats
        iq, clipped = quantize_iq(cube, overwrite=True)
        stats["clipped"] = clipped
        return iq, clipped, stats


@dataclass
class PropellerLayout:
    """Rotors of a quadrotor in base_link: centres (4, 3) m, rates (4,) rad/s (signed), blade
    point radii (P,) m, initial blade angles (4,) rad.  Two blades per rotor."""

    centers: np.ndarray
    rates_rad_s: np.ndarray
    radii: np.ndarray
    phase0: np.ndarray

    @classmethod
    def default(cls, rng: np.random.Generator, options: SimOptions) -> PropellerLayout:
        arm = 0.16
        centers = np.array(
            [[arm, -arm, 0.06], [arm, arm, 0.06], [-arm, arm, 0.06], [-arm, -arm, 0.06]]
        )
        rpm = rng.uniform(*options.propeller_rpm, 4)
        rates = np.array([1, -1, 1, -1]) * rpm * TWO_PI / 60
        return cls(centers, rates, np.array([0.04, 0.08, 0.12]), rng.uniform(0, TWO_PI, 4))

    def contributions(
        self, cfg: RadarConfig, mount, t_chirps: np.ndarray, t_mid: float, opt: SimOptions
    ):
        """Blade points: complex amplitudes (K,), ranges (K, C*TX) at each chirp, u_y (K,)."""
        radar_pos, radar_rot = mount.translation, mount.rotation
        amps, ranges, uys = [], [], []
        times = np.append(t_chirps, t_mid)
        for blade in range(2):
            ang = (
                self.phase0[:, None] + blade * math.pi + self.rates_rad_s[:, None] * times[None, :]
            )  # (4, T)
            for radius in self.radii:
                pts = self.centers[:, None, :] + radius * np.stack(
                    [np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=-1
                )  # (4, T, 3) base_link
                rel = (pts - radar_pos) @ radar_rot  # radar_link
                dist = np.linalg.norm(rel, axis=-1)  # (4, T)
                direction = rel[:, -1] / dist[:, -1:]
                gain = element_gain(cfg, direction, floor_db=opt.self_coupling_floor_db)
                amp = received_amplitude_counts(cfg, opt.blade_point_rcs_m2, dist[:, -1], gain)
                amps.append(amp.astype(complex))
                ranges.append(dist[:, :-1])
                uys.append(direction[:, 1])
        return np.concatenate(amps), np.concatenate(ranges), np.concatenate(uys)
