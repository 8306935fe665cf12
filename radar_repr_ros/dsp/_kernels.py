"""Compiled (numba) kernels of the fused DSP path, :mod:`radar_repr_ros.dsp._fused`.

Why compiled: after the FFT (MKL through torch, or scipy.fft) the rest of RD + Capon is a
handful of small operations per range bin (windows, |.|, the sum over antennas, an 8 x 8
Gram, an 8 x 8 inverse).  As numpy/torch calls each is one pass over the frame plus ~5-10 us
of call overhead; together they cost 4-10x the FFT.  Here the spectrum is read once, row by
row, and everything is computed from it.

Conventions (shapes per frame, float32 unless stated):

* spectrum: complex64 ``(V, C, S)`` = (virtual antenna, Doppler bin, range bin), the 2-D
  FFT of the range-windowed cube (``window_samples`` writes it antennas outermost), passed as
  its interleaved float32 view; by Parseval ``sum_d Z_d Z_d^H = C sum_c y_c y_c^H`` exactly, so the Capon covariance
  is taken after the Doppler FFT, from the un-windowed Doppler bins;
* the Doppler window of the RD map applied in the frequency domain as a 3-tap circular
  stencil ``X[d] + wd * (X[d-1] + X[d+1])``: exact for the periodic Hann
  ``(1 - cos(2 pi n / N)) / N`` (``wd = -0.5``, times 1/N) and no window (``wd = 0``).  The
  range window stays on the samples: as a stencil (tried) it saved 2-8 % per frame and moved
  the Capon error next to a 55 dB target from 9.6e-5 to 1.0e-4 of the exact power;
* Gram: the real ``V x V`` matrix ``G = Re(Z_t Z_t^H)`` of the snapshots transformed by the
  unitary centro-symmetric matrix (rows ``U_a = y_a + y_{V-1-a}``, ``j E_a`` with
  ``E_a = y_{V-1-a} - y_a``; the forward-backward averaged covariance is ``G * 0.5 / C``):
  in ``fused_rd_gram`` float32 products summed over 4 Doppler bins and a float64 running
  sum, in ``gram_from_kvc`` float32 SIMD sums over the chirps; returned in float64, packed
  (upper triangle, row-major) with one bin per column.

numba specifics that matter for speed: an index such as ``x[m - 2]`` makes numba emit a
negative-index check that stops SIMD (6x slower): shifted slices are used instead; LLVM
vectorises the *inner* loop, so reductions that should stay in registers (the Gram of one
bin) loop over the contiguous axis innermost.

``fastmath`` is limited to re-association, FMA contraction and ignoring the sign of zero (no
finite-math assumption: a NaN/Inf in the input stays NaN/Inf in the output and is reported by
the caller).

Caching: ``cache=True`` when numba finds a writable cache directory (next to this file, or
``NUMBA_CACHE_DIR`` / the user cache); otherwise the kernels compile in every process (a
warning says so) instead of failing to import.
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = ["fused_rd_gram", "gram_from_kvc", "capon_inverse", "reciprocal_f32",
           "trig_coefficients", "ca_cfar_kernel",
           "STATUS_OK", "STATUS_EMPTY", "STATUS_NONFINITE", "STATUS_SINGULAR"]

_FM = {"reassoc", "contract", "nsz"}


def _cache_works() -> bool:
    """numba raises at decoration time when ``cache=True`` finds no writable cache location
    (a read-only install without ``NUMBA_CACHE_DIR``): probe it once."""
    try:
        nb.njit(cache=True)(_probe)
        return True
    except Exception as exc:  # RuntimeError: "cannot cache function ...: no locator available"
        import warnings
        warnings.warn(f"radar_repr_ros: numba cannot cache the DSP kernels here ({exc}); they "
                      f"compile in every process (~8 s): set NUMBA_CACHE_DIR to a writable "
                      f"folder", RuntimeWarning, stacklevel=2)
        return False


def _probe():  # pragma: no cover - only decorated, never called
    return 0


_jit = nb.njit(cache=_cache_works(), nogil=True, fastmath=_FM, error_model="numpy",
               boundscheck=False)
#: helpers called per row or per bin: inlined at numba's IR level, so that the reference
#: counts of the array views they take are pruned with the caller's (as separate functions
#: every view cost an NRT_incref/NRT_decref call pair)
_inline = nb.njit(cache=False, nogil=True, fastmath=_FM, error_model="numpy",
                  boundscheck=False, inline="always")

#: per-bin status of :func:`capon_inverse`
STATUS_OK, STATUS_EMPTY, STATUS_NONFINITE, STATUS_SINGULAR = 0, 1, 2, 3


@_inline
def _snapshot_rows(y, yf, k, w, wc, with_u):
    """The transformed snapshots of bin ``k`` of ``y`` complex64 (K, V, C) (``yf``: its float32
    view) as interleaved float32 rows ``w`` (V, 2 C) (``wc``: its complex64 view): rows
    ``a < V/2`` hold ``U_a = y_a + y_{V-1-a}`` (only when ``with_u``), rows ``V/2 + a`` hold
    ``j E_a`` with ``E_a = y_{V-1-a} - y_a``, i.e. the pairs ``(Im y_a - Im y_b, Re y_b - Re
    y_a)``.  With them every entry of ``Re(Z Z^H)`` is a plain dot product of two rows.
    (Indices into the whole arrays, no row views: a view per row cost a reference-count call
    pair per bin.)"""
    nv, nc = y.shape[1], y.shape[2]
    h = nv // 2
    for a in range(h):
        b = nv - 1 - a
        if with_u:
            for m in range(2 * nc):
                w[a, m] = yf[k, a, m] + yf[k, b, m]
        for c in range(nc):
            xa = y[k, a, c]
            xb = y[k, b, c]
            wc[h + a, c] = complex(xa.imag - xb.imag, xb.real - xa.real)


@_inline
def _dots4(w, base, n):
    """The 10 dot products ``w[base + i] . w[base + j]``, i <= j < 4: one loop with 10 register
    accumulators (SIMD over m), every row chunk loaded once for all of its products."""
    z = np.float32(0.0)
    s00 = s01 = s02 = s03 = s11 = s12 = s13 = s22 = s23 = s33 = z
    for m in range(n):
        a0, a1, a2, a3 = w[base, m], w[base + 1, m], w[base + 2, m], w[base + 3, m]
        s00 += a0 * a0
        s01 += a0 * a1
        s02 += a0 * a2
        s03 += a0 * a3
        s11 += a1 * a1
        s12 += a1 * a2
        s13 += a1 * a3
        s22 += a2 * a2
        s23 += a2 * a3
        s33 += a3 * a3
    return s00, s01, s02, s03, s11, s12, s13, s22, s23, s33


@_inline
def _dots4_u8(yf, k, n):
    """:func:`_dots4` of the rows ``U_a = y_a + y_{7-a}`` of bin ``k`` (V = 8), each U chunk
    formed in registers from the input instead of stored and reloaded (the same float32 sums,
    so the same bits)."""
    z = np.float32(0.0)
    s00 = s01 = s02 = s03 = s11 = s12 = s13 = s22 = s23 = s33 = z
    for m in range(n):
        a0 = yf[k, 0, m] + yf[k, 7, m]
        a1 = yf[k, 1, m] + yf[k, 6, m]
        a2 = yf[k, 2, m] + yf[k, 5, m]
        a3 = yf[k, 3, m] + yf[k, 4, m]
        s00 += a0 * a0
        s01 += a0 * a1
        s02 += a0 * a2
        s03 += a0 * a3
        s11 += a1 * a1
        s12 += a1 * a2
        s13 += a1 * a3
        s22 += a2 * a2
        s23 += a2 * a3
        s33 += a3 * a3
    return s00, s01, s02, s03, s11, s12, s13, s22, s23, s33


@_inline
def _dots2x4_u8(yf, w, k, a, n):
    """``U_a' . w[4 + b]`` for a' = a, a + 1 and b = 0..3 (V = 8; U formed in registers, the
    ``j E`` rows from ``w``): 8 accumulators."""
    z = np.float32(0.0)
    s0 = s1 = s2 = s3 = t0 = t1 = t2 = t3 = z
    for m in range(n):
        x0 = yf[k, a, m] + yf[k, 7 - a, m]
        x1 = yf[k, a + 1, m] + yf[k, 6 - a, m]
        f0, f1, f2, f3 = w[4, m], w[5, m], w[6, m], w[7, m]
        s0 += x0 * f0
        s1 += x0 * f1
        s2 += x0 * f2
        s3 += x0 * f3
        t0 += x1 * f0
        t1 += x1 * f1
        t2 += x1 * f2
        t3 += x1 * f3
    return (s0, s1, s2, s3), (t0, t1, t2, t3)


@_inline
def _gram8(y, yf, w, wc, g, col):
    """V = 8 (2 TX x 4 RX): the 36 packed entries of bin ``col`` from register-blocked loops;
    only the 4 ``j E`` rows go through ``w`` (the swap of re/im needs them), the U rows are
    formed in registers (1.08x faster than storing all 8 rows, paired; the same bits)."""
    n = w.shape[1]
    _snapshot_rows(y, yf, col, w, wc, False)
    uu = _dots4_u8(yf, col, n)
    ee = _dots4(w, 4, n)
    # packed row-major upper triangle of the 8 x 8: row i holds (i, i..7)
    start = (0, 8, 15, 21, 26, 30, 33, 35)  # packed index of (i, i)
    tri = ((0, 1, 2, 3), (1, 4, 5, 6), (2, 5, 7, 8), (3, 6, 8, 9))  # (a, b) -> index in uu
    for a in range(4):
        for b in range(a, 4):
            g[start[a] + (b - a), col] = uu[tri[a][b]]
            g[start[4 + a] + (b - a), col] = ee[tri[a][b]]
    for a in range(0, 4, 2):
        cr, cs = _dots2x4_u8(yf, w, col, a, n)
        for b in range(4):
            g[start[a] + (4 + b - a), col] = cr[b]
            g[start[a + 1] + (3 + b - a), col] = cs[b]


@_inline
def _gram_any(w, g, col):
    """Any V: the packed entries one dot product at a time."""
    nv, n = w.shape
    p = 0
    for a in range(nv):
        for b in range(a, nv):
            s = np.float32(0.0)
            for m in range(n):
                s += w[a, m] * w[b, m]
            g[p, col] = s
            p += 1


@_inline
def _accumulate_pairs(u, cnt, pa, pb, acc, tmp):
    """``acc[p] += sum_t u[t, pa[p]] * u[t, pb[p]]`` over the first ``cnt`` slots: interleaved
    (re, im) products, so ``acc[p, 2k] + acc[p, 2k + 1]`` is the entry of bin k.

    The products and the sum of 4 Doppler bins are float32 (SIMD), the running sum ``acc``
    is float64: a float32 running sum over 128 bins, dominated by the few bins of a strong
    target, is 4x less accurate (3.8e-4 against 9.6e-5 relative Capon error next to a 55 dB
    target; the all-float64 result is the reference).  The float32 sum goes through the
    row ``tmp`` (2 S,) float32 first: a loop that mixes float32 and float64 is vectorised at
    the float64 width (4 lanes), the split one runs its float32 part at 8 (the pass ~10 % faster,
    the same bits).
    """
    n2 = u.shape[2]
    for p in range(pa.shape[0]):
        i = pa[p]
        j = pb[p]
        if cnt == 4:  # the accumulators are read and written once per 4 Doppler bins
            for m in range(n2):
                tmp[m] = ((u[0, i, m] * u[0, j, m] + u[1, i, m] * u[1, j, m])
                          + (u[2, i, m] * u[2, j, m] + u[3, i, m] * u[3, j, m]))
            for m in range(n2):
                acc[p, m] += tmp[m]
        else:
            for t in range(cnt):
                for m in range(n2):
                    acc[p, m] += u[t, i, m] * u[t, j, m]


@_inline
def _doppler_step(src, srcc, dc, dp, dn, j, cnt, wd, gs, u, uc, rdt, do_gram, do_rd):
    """One Doppler bin ``dc``: its transformed rows into slot ``cnt`` of ``u`` (Gram; ``uc`` its
    complex64 view) and its RD contribution (Doppler stencil with the bins ``dp``, ``dn``) into
    row ``j`` of ``rdt``.  ``src`` float32 (V, A0, 2 S) and its complex view ``srcc``.  ``gs``:
    a power of two (an exact factor) applied to the transformed rows and to the RD values
    before squaring, which undoes the Doppler FFT's gain of C so that float32 squares and
    products do not overflow before the torch engine's would.  (Indices into the whole arrays,
    no row views: see :func:`_snapshot_rows`.)"""
    nv = src.shape[0]
    ns = src.shape[2] // 2
    h = nv // 2
    if do_gram:
        for a in range(h):
            b = nv - 1 - a
            for m in range(2 * ns):
                u[cnt, a, m] = (src[a, dc, m] + src[b, dc, m]) * gs
            for c in range(ns):
                xa = srcc[a, dc, c]
                xb = srcc[b, dc, c]
                uc[cnt, h + a, c] = complex((xa.imag - xb.imag) * gs, (xb.real - xa.real) * gs)
    if do_rd:
        for v in range(nv):
            for c in range(ns):  # scaled by gs before squaring: |.| without overflow
                x0 = srcc[v, dc, c]
                xp = srcc[v, dp, c]
                xn = srcc[v, dn, c]
                re = (x0.real + wd * (xp.real + xn.real)) * gs
                im = (x0.imag + wd * (xp.imag + xn.imag)) * gs
                rdt[j, c] += math.sqrt(re * re + im * im)


@_jit
def fused_rd_gram(zf, wd, gs, shift, rd_scale, rd_out, gram_out, do_rd, do_gram, u, acc, rdt,
                  pa, pb):
    """RD map and/or packed raw Capon Grams of one frame, in one pass over its spectrum.

    Args:
        zf: float32 (V, A0, 2 S): the range-windowed, Doppler-un-windowed 2-D spectrum
            (antenna, Doppler bin, range bin as interleaved re/im).
        wd: Doppler-window stencil coefficient (RD only: the Capon covariance is taken from
            the un-windowed Doppler bins).
        gs: exact power-of-two factor of the Gram rows and the RD values (see
            :func:`_doppler_step`); the raw Grams carry ``gs**2``, ``rd_scale`` must hold 1/gs.
        shift: Doppler index shift of the RD map (fftshift: A0 // 2).
        rd_scale: factor of the RD map (window normalisations and 1/V).
        rd_out: float32 (S, A0), written when ``do_rd``.
        gram_out: float64 (V (V + 1) / 2, S) packed raw Grams (no 1/C scaling), one bin per
            column, written when ``do_gram``.
        u: float32 (4, V, 2 S) scratch: transformed rows of 4 consecutive Doppler bins.
        acc: float64 (P, 2 S) scratch; rdt: float32 (A0, S) scratch.
        pa, pb: int64 (P,): the row pairs (i <= j) of the packed Gram.

    Every inner loop runs along the range bins (SIMD lanes): the spectrum is read row by row
    and never transposed.  Gram rows: ``U_a = y_a + y_{V-1-a}``, and for ``j E_a``
    (``E_a = y_{V-1-a} - y_a``) the interleaved pair ``(Im y_a - Im y_b, Re y_b - Re y_a)``:
    with it every entry, ``Re(U U^H)``, ``Re(E E^H)`` and ``Im(U E^H)``, is a plain sum of
    interleaved products.
    """
    nv, na, n2 = zf.shape
    ns = n2 // 2
    zc = zf.view(np.complex64)
    uc = u.view(np.complex64)
    tmp = np.empty(n2, dtype=np.float32)
    if do_gram:
        acc[:, :] = 0.0
    if do_rd:
        rdt[:, :] = 0.0
    cnt = 0
    for d in range(na):
        dp = d - 1 if d > 0 else na - 1
        dn = d + 1 if d + 1 < na else 0
        j = d + shift
        if j >= na:
            j -= na
        _doppler_step(zf, zc, d, dp, dn, j, cnt, wd, gs, u, uc, rdt, do_gram, do_rd)
        if do_gram:
            cnt += 1
            if cnt == 4 or d == na - 1:
                _accumulate_pairs(u, cnt, pa, pb, acc, tmp)
                cnt = 0
    if do_gram:
        accc = acc.view(np.complex128)
        for p in range(pa.shape[0]):
            ap = accc[p]
            g = gram_out[p]
            for k in range(ns):
                g[k] = ap[k].real + ap[k].imag
    if do_rd:
        sc = np.float32(rd_scale)
        for k0 in range(0, ns, 16):  # blocked transpose (A0, S) -> (S, A0)
            k1 = min(k0 + 16, ns)
            for j in range(na):
                rj = rdt[j]
                for k in range(k0, k1):
                    rd_out[k, j] = rj[k] * sc


@_jit
def window_samples(x, w, out):
    """``out[v, c, s] = x[c, v, s] * w[s]``: the range window, complex64 (C, V, S) in,
    (V, C, S) out (the antennas outermost, for the FFT)."""
    nc, nv, ns = x.shape
    for c in range(nc):
        for v in range(nv):
            xr = x[c, v]
            orow = out[v, c]
            for s in range(ns):
                orow[s] = xr[s] * w[s]


@_jit
def gram_from_kvc(y, gram_out):
    """Packed raw Grams (upper triangle, row-major, i <= j) of a range FFT in the public layout
    ``y`` complex64 (K, V, C), C-contiguous, V even (the forward-backward transform pairs the
    rows), into ``gram_out`` float64 (V (V + 1) / 2, K), one bin per column.  The caller
    passes ``np.ascontiguousarray(y)`` (the float32 view needs a contiguous last axis)."""
    nk, nv, nc = y.shape
    w = np.empty((nv, 2 * nc), dtype=np.float32)
    wc = w.view(np.complex64)
    yf = y.view(np.float32)
    for k in range(nk):
        if nv == 8:
            _gram8(y, yf, w, wc, gram_out, k)
        else:
            _snapshot_rows(y, yf, k, w, wc, True)
            _gram_any(w, gram_out, k)


@_jit
def capon_inverse(gram, nv, scale, loading, packed_out, status):
    """Loaded inverse of every raw Gram, vectorised over the bins (structure of arrays).

    Args:
        gram: float64 (P, B), P = V (V + 1) / 2: packed upper triangles (row-major, i <= j)
            of B matrices, one per column (overwritten: scratch).
        nv: V.
        scale: factor that turns a raw Gram into the covariance R.
        loading: ``R + loading * tr(R) / V * I`` (as ``capon._capon_power``).
        packed_out: float64 (P, B): the packed upper triangle of each ``R^-1``.
        status: int8 (B,): STATUS_OK; STATUS_EMPTY (trace <= 0, all-zero data: the identity
            is inverted); STATUS_NONFINITE (NaN/Inf trace); STATUS_SINGULAR (a Cholesky pivot
            <= 0: not positive definite).

    Returns the largest status (STATUS_OK: every bin inverted).

    Cholesky ``R = L L^T``, ``X = L^-1``, ``R^-1 = X^T X``; every step is a loop over the B
    bins (SIMD), each bin's numbers follow the same operations as alone.
    """
    npk, nb_ = gram.shape
    # packed index of (i, j), i <= j
    idx = np.empty((nv, nv), dtype=np.int64)
    q = 0
    for i in range(nv):
        for j in range(i, nv):
            idx[i, j] = q
            idx[j, i] = q
            q += 1
    tr = np.zeros(nb_, dtype=np.float64)
    for i in range(nv):
        gi = gram[idx[i, i]]
        for b in range(nb_):
            tr[b] += gi[b]
    for b in range(nb_):
        t = tr[b] * scale
        if not math.isfinite(t):
            status[b] = STATUS_NONFINITE
        elif not t > 0.0:
            status[b] = STATUS_EMPTY
        else:
            status[b] = STATUS_OK
        tr[b] = t
    # R (scaled, loaded; the identity for empty and non-finite bins) into L's storage
    ell = np.empty((nv, nv, nb_), dtype=np.float64)
    for i in range(nv):
        for j in range(i + 1):
            gij = gram[idx[i, j]]
            lij = ell[i, j]
            for b in range(nb_):
                lij[b] = gij[b] * scale
        lii = ell[i, i]
        for b in range(nb_):
            lii[b] += loading * tr[b] / nv
    for b in range(nb_):
        if status[b] != STATUS_OK:
            for i in range(nv):
                for j in range(i + 1):
                    ell[i, j, b] = 1.0 if i == j else 0.0
    # Cholesky, column by column
    inv_d = np.empty((nv, nb_), dtype=np.float64)
    bad = np.zeros(nb_, dtype=np.bool_)
    for j in range(nv):
        ljj = ell[j, j]
        for p in range(j):
            ljp = ell[j, p]
            for b in range(nb_):
                ljj[b] -= ljp[b] * ljp[b]
        idj = inv_d[j]
        for b in range(nb_):
            d = ljj[b]
            ok = d > 0.0
            bad[b] |= not ok
            d = math.sqrt(d) if ok else 1.0
            ljj[b] = d
            idj[b] = 1.0 / d
        for i in range(j + 1, nv):
            lij = ell[i, j]
            for p in range(j):
                lip = ell[i, p]
                ljp = ell[j, p]
                for b in range(nb_):
                    lij[b] -= lip[b] * ljp[b]
            for b in range(nb_):
                lij[b] *= idj[b]
    # X = L^-1 (lower), column by column: X[j, j] = 1 / L[j, j],
    # X[i, j] = -(sum_{p=j}^{i-1} L[i, p] X[p, j]) / L[i, i]
    x = np.zeros((nv, nv, nb_), dtype=np.float64)
    for j in range(nv):
        xjj = x[j, j]
        idj = inv_d[j]
        for b in range(nb_):
            xjj[b] = idj[b]
        for i in range(j + 1, nv):
            xij = x[i, j]
            for p in range(j, i):
                lip = ell[i, p]
                xpj = x[p, j]
                for b in range(nb_):
                    xij[b] -= lip[b] * xpj[b]
            idi = inv_d[i]
            for b in range(nb_):
                xij[b] *= idi[b]
    # R^-1 = X^T X: (i, j) = sum_{p >= max(i, j)} X[p, i] X[p, j]
    for i in range(nv):
        for j in range(i, nv):
            out = packed_out[idx[i, j]]
            for b in range(nb_):
                out[b] = 0.0
            for p in range(j, nv):
                xpi = x[p, i]
                xpj = x[p, j]
                for b in range(nb_):
                    out[b] += xpi[b] * xpj[b]
    worst = STATUS_OK
    for b in range(nb_):
        if bad[b] and status[b] == STATUS_OK:
            status[b] = STATUS_SINGULAR
        worst = max(worst, status[b])
    return worst


@_jit
def trig_coefficients(packed, nz_p, nz_t, nz_w, coef_out):
    """``coef_out[t, b] = sum_q nz_w[q] packed[nz_p[q], b]`` over the nonzeros ``q`` with
    ``nz_t[q] == t``: the sparse map from the packed ``R^-1`` (P, B) float64 to the
    trigonometric coefficients (T, B) of the quadratic form (``_fused._trig_factorisation``),
    vectorised over the bins (a BLAS GEMM of this size costs ~20x more in call overhead)."""
    coef_out[:, :] = 0.0
    for q in range(nz_p.shape[0]):
        src = packed[nz_p[q]]
        dst = coef_out[nz_t[q]]
        wq = nz_w[q]
        for b in range(src.shape[0]):
            dst[b] += wq * src[b]


@_jit
def reciprocal_f32(denom, out):
    """``out = 1 / float32(denom)``: the Capon power from the quadratic forms, float64
    ``(B, A)`` -> float32 ``(B, A)``.  Rounding to float32 first (<= 1.2e-7 relative with the
    division's own rounding, for q and 1/q in float32's normal range) lets the division run
    at the float32 SIMD width: 3x faster than numpy's float64 reciprocal with a cast.  0 ->
    Inf, NaN -> NaN (``error_model="numpy"``); q above float32's range -> 0."""
    one = np.float32(1.0)
    for i in range(denom.shape[0]):
        d = denom[i]
        o = out[i]
        for j in range(d.shape[0]):
            o[j] = one / np.float32(d[j])


@_jit
def _binary_terms(start, length, nlev, term_level, term_offset, k):
    """Write the terms of the window ``[start, start + length)`` of a row into
    ``term_level``/``term_offset`` from slot ``k``, one per set bit of ``length``, high bit
    first: level b, offset o stands for the sum of the 2^b values from o.  Returns the next
    free slot."""
    off = start
    for b in range(nlev - 1, -1, -1):
        if length & (1 << b):
            term_level[k] = b
            term_offset[k] = off
            off += 1 << b
            k += 1
    return k


@_inline
def _sum4_rows(lev, term_level, term_offset, k, out, first):
    """``out (+)= `` the sum of the 4 terms from slot ``k``: each term a shifted row of ``lev``
    (its row ``term_level``, from column ``term_offset``), one SIMD pass for 4 terms."""
    a = lev[term_level[k], term_offset[k]:]
    b = lev[term_level[k + 1], term_offset[k + 1]:]
    c = lev[term_level[k + 2], term_offset[k + 2]:]
    e = lev[term_level[k + 3], term_offset[k + 3]:]
    if first:
        for d in range(out.shape[0]):
            out[d] = (a[d] + b[d]) + (c[d] + e[d])
    else:
        for d in range(out.shape[0]):
            out[d] += (a[d] + b[d]) + (c[d] + e[d])


@_inline
def _cfar_row_sums(pr, o1, lev, nlev, outer_level, outer_offset, n_outer, side_level,
                   side_offset, n_side, orow, srow):
    """Doppler (circular) window sums of one power row ``pr`` (cols,): ``orow`` = the 2 o1 + 1
    outer columns, ``srow`` = the two training windows beyond the guard columns.

    ``lev`` (nlev + 1, cols + 2 o1) float32 scratch: row 0 the circularly extended row, row b
    its sums of 2^b neighbours (b < nlev, built by doubling: only non-negative terms, no
    cancellation), the last row zeros.  A window is then the sum of one level per set bit of
    its width (``_binary_terms``; 13 = 8 + 4 + 1): 3 doubling passes and 2 term passes per
    row where the direct shifted adds took 17, padded to 4 terms a pass with the zero row.
    Returns the row's float32 sum (NaN/Inf propagate into it) and its count of negative
    values, from a SIMD pass over the L1 row.
    """
    cols = pr.shape[0]
    n = cols + 2 * o1
    ext = lev[0]
    mid = lev[0, o1:]
    tail = lev[0, o1 + cols:]
    for j in range(cols):
        mid[j] = pr[j]
    for j in range(o1):
        ext[j] = pr[cols - o1 + j]
        tail[j] = pr[j]
    total = np.float32(0.0)
    negatives = 0
    for j in range(cols):
        x = pr[j]
        total += x
        negatives += x < 0.0
    for b in range(1, nlev):
        h = 1 << (b - 1)
        lo = lev[b - 1]
        hi = lev[b - 1, h:]
        dst = lev[b]
        for i in range(n - 2 * h + 1):
            dst[i] = lo[i] + hi[i]
    for k in range(0, n_outer, 4):
        _sum4_rows(lev, outer_level, outer_offset, k, orow, k == 0)
    for k in range(0, n_side, 4):
        _sum4_rows(lev, side_level, side_offset, k, srow, k == 0)
    return total, negatives


@_jit
def ca_cfar_kernel(p, g0, g1, t0, t1, inv_counts, alpha, thr_out, noise_out, mask_out):
    """2-D CA-CFAR of one power map ``p`` (rows, cols) float32: Doppler (cols) circular, range
    (rows) truncated; training ring = outer box minus guard box, summed as disjoint
    rectangles of non-negative terms (no cancellation next to strong targets).

    ``inv_counts``, ``alpha``: float32 (rows,) per-row 1/(training cells) and multiplier.
    Writes ``noise_out`` (mean of the ring), ``thr_out`` = alpha * noise, ``mask_out`` =
    p > thr.  The Doppler sums (``_cfar_row_sums``) of the 2 o0 + 1 rows a cell needs live in
    a ring buffer (2 o0 + 1 rows of outer sums, as many of side sums and one zero row: 2 (2 o0
    + 1) + 1 rows, ~14 KiB at 128 columns, L1), so the map is read once and the outputs
    written once; a cell's ring is the sum of 2 t0 outer rows and 2 g0 + 1 side rows, 4 rows
    a SIMD pass (rows beyond the map: the zero row).  Needs 2 o1 + 1 <= cols (checked by
    ``cfar.ca_cfar_2d``).

    Returns ``(sum, negatives)`` of the map: the caller's value check (a non-finite sum:
    NaN/Inf somewhere, or a sum beyond float32; a negative count) without a second pass.
    """
    rows, cols = p.shape
    o0 = g0 + t0
    o1 = g1 + t1
    nring = 2 * o0 + 1
    nlev = 1  # levels 0 .. nlev - 1: up to the highest bit of the widest window
    while (1 << nlev) <= 2 * o1 + 1:
        nlev += 1
    lev = np.zeros((nlev + 1, cols + 2 * o1), dtype=np.float32)
    zero_level = nlev
    pad = 4 * (nlev + 1)  # room for the terms of two windows and their padding
    outer_level = np.full(pad, zero_level, np.int64)
    outer_offset = np.zeros(pad, np.int64)
    n_outer = _binary_terms(0, 2 * o1 + 1, nlev, outer_level, outer_offset, 0)
    side_level = np.full(2 * pad, zero_level, np.int64)
    side_offset = np.zeros(2 * pad, np.int64)
    n_side = _binary_terms(0, t1, nlev, side_level, side_offset, 0)
    n_side = _binary_terms(o1 + g1 + 1, t1, nlev, side_level, side_offset, n_side)
    n_outer = (n_outer + 3) // 4 * 4
    n_side = (n_side + 3) // 4 * 4
    # ring slots: outer sums [0, nring), side sums [nring, 2 nring), the zero row 2 nring
    ring = np.zeros((2 * nring + 1, cols), dtype=np.float32)
    zero_slot = 2 * nring
    n_terms = 2 * t0 + 2 * g0 + 1
    slots = np.full((n_terms + 3) // 4 * 4, zero_slot, np.int64)
    acc = np.empty(cols, dtype=np.float32)
    total = 0.0
    negatives = 0
    for r in range(-o0, rows):
        q = r + o0  # the row that enters the ring
        if q < rows:
            s = q % nring
            t, m = _cfar_row_sums(p[q], o1, lev, nlev, outer_level, outer_offset, n_outer,
                                  side_level, side_offset, n_side, ring[s], ring[nring + s])
            total += t
            negatives += m
        if r < 0:
            continue
        k = 0
        for i in range(t0):  # t0 rows above and below the guard rows (outer width)
            qa = r - o0 + i
            slots[k] = qa % nring if qa >= 0 else zero_slot
            qb = r + g0 + 1 + i
            slots[k + 1] = qb % nring if qb < rows else zero_slot
            k += 2
        for i in range(2 * g0 + 1):  # the guard rows (side windows)
            qs = r - g0 + i
            slots[k] = nring + qs % nring if 0 <= qs < rows else zero_slot
            k += 1
        for k in range(0, slots.shape[0], 4):
            a = ring[slots[k]]
            b = ring[slots[k + 1]]
            c = ring[slots[k + 2]]
            e = ring[slots[k + 3]]
            if k == 0:
                for d in range(cols):
                    acc[d] = (a[d] + b[d]) + (c[d] + e[d])
            else:
                for d in range(cols):
                    acc[d] += (a[d] + b[d]) + (c[d] + e[d])
        ic = inv_counts[r]
        al = alpha[r]
        pr = p[r]
        nr = noise_out[r]
        tr = thr_out[r]
        mr = mask_out[r]
        for d in range(cols):
            n = acc[d] * ic
            t = n * al
            nr[d] = n
            tr[d] = t
            mr[d] = pr[d] > t
    return total, negatives
