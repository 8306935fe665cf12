"""Compiled Capon kernels of the fused engine: the forward-backward Gram of the transformed
snapshots, the loaded 8 x 8 (any V) inverse, the quadratic form's trigonometric coefficients
and the float32 reciprocal.

Conventions (float32 unless stated):

* Gram: the real ``V x V`` matrix ``G = Re(Z_t Z_t^H)`` of the snapshots transformed by the
  unitary centro-symmetric matrix (rows ``U_a = y_a + y_{V-1-a}``, ``j E_a`` with
  ``E_a = y_{V-1-a} - y_a``; the forward-backward averaged covariance is ``G * 0.5 / C``),
  returned in float64, packed (upper triangle, row-major, i <= j) with one bin per column;
* the inverse and the quadratic form run in float64: at a strong target's angle the terms
  cancel to about 1/SNR of their size.
"""

from __future__ import annotations

import math

import numpy as np

from radar_repr_ros.dsp.fused.jit import (
    STATUS_EMPTY,
    STATUS_NONFINITE,
    STATUS_OK,
    STATUS_SINGULAR,
    inline_kernel,
    kernel,
)

__all__ = [
    "snapshot_rows",
    "gram8",
    "gram_any",
    "gram_from_kvc",
    "capon_inverse",
    "trig_coefficients",
    "reciprocal_f32",
]


@inline_kernel
def snapshot_rows(y, yf, k, w, wc, with_u):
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


@inline_kernel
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


@inline_kernel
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


@inline_kernel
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


@inline_kernel
def gram8(y, yf, w, wc, g, col):
    """V = 8 (2 TX x 4 RX): the 36 packed entries of bin ``col`` from register-blocked loops;
    only the 4 ``j E`` rows go through ``w`` (the swap of re/im needs them), the U rows are
    formed in registers (faster than storing all 8 rows; the same bits)."""
    n = w.shape[1]
    snapshot_rows(y, yf, col, w, wc, False)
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


@inline_kernel
def gram_any(w, g, col):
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


@kernel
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
            gram8(y, yf, w, wc, gram_out, k)
        else:
            snapshot_rows(y, yf, k, w, wc, True)
            gram_any(w, gram_out, k)


@kernel
def capon_inverse(gram, nv, scale, loading, packed_out, status):
    """Loaded inverse of every raw Gram, vectorised over the bins (structure of arrays).

    Args:
        gram: float64 (P, B), P = V (V + 1) / 2: packed upper triangles (row-major, i <= j)
            of B matrices, one per column (overwritten: scratch).
        nv: V.
        scale: factor that turns a raw Gram into the covariance R.
        loading: ``R + loading * tr(R) / V * I`` (as :mod:`radar_repr_ros.dsp.reference`).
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


@kernel
def trig_coefficients(packed, nz_p, nz_t, nz_w, coef_out):
    """``coef_out[t, b] = sum_q nz_w[q] packed[nz_p[q], b]`` over the nonzeros ``q`` with
    ``nz_t[q] == t``: the sparse map from the packed ``R^-1`` (P, B) float64 to the
    trigonometric coefficients (T, B) of the quadratic form
    (:func:`radar_repr_ros.dsp.fused.engine.trig_factorisation`), vectorised over the bins (a
    BLAS GEMM of this size costs more in call overhead than it computes)."""
    coef_out[:, :] = 0.0
    for q in range(nz_p.shape[0]):
        src = packed[nz_p[q]]
        dst = coef_out[nz_t[q]]
        wq = nz_w[q]
        for b in range(src.shape[0]):
            dst[b] += wq * src[b]


@kernel
def reciprocal_f32(denom, out):
    """``out = 1 / float32(denom)``: the Capon power from the quadratic forms, float64
    ``(B, A)`` -> float32 ``(B, A)``.  Rounding to float32 first (<= 1.2e-7 relative with the
    division's own rounding, for q and 1/q in float32's normal range) lets the division run
    at the float32 SIMD width.  0 ->
    Inf, NaN -> NaN (``error_model="numpy"``); q above float32's range -> 0."""
    one = np.float32(1.0)
    for i in range(denom.shape[0]):
        d = denom[i]
        o = out[i]
        for j in range(d.shape[0]):
            o[j] = one / np.float32(d[j])
