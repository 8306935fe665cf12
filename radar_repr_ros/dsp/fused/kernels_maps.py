"""Compiled RD + Gram kernels of the fused engine: the range window and one pass over each
frame's 2-D spectrum that yields the RD map and the packed raw Capon Grams.

Conventions (shapes per frame, float32 unless stated):

* spectrum: complex64 ``(V, C, S)`` = (virtual antenna, Doppler bin, range bin), the 2-D
  FFT of the range-windowed cube (``window_samples`` writes it antennas outermost), passed as
  its interleaved float32 view.  By Parseval ``sum_d Z_d Z_d^H = C sum_c y_c y_c^H`` exactly,
  so the Capon covariance is taken after the Doppler FFT, from the un-windowed Doppler bins;
* the Doppler window of the RD map is applied in the frequency domain as a 3-tap circular
  stencil ``X[d] + wd * (X[d-1] + X[d+1])``: exact for the periodic Hann
  ``(1 - cos(2 pi n / N)) / N`` (``wd = -0.5``, times 1/N) and no window (``wd = 0``).  The
  range window stays on the samples (as a stencil it moves the Capon error next to a strong
  target above the engine's tolerance);
* Gram: float32 products summed over 4 Doppler bins, then a float64 running sum.
"""

from __future__ import annotations

import math

import numpy as np

from radar_repr_ros.dsp.fused.jit import inline_kernel, kernel

__all__ = ["fused_rd_gram", "window_samples"]


@inline_kernel
def _accumulate_pairs(u, cnt, pa, pb, acc, tmp):
    """``acc[p] += sum_t u[t, pa[p]] * u[t, pb[p]]`` over the first ``cnt`` slots: interleaved
    (re, im) products, so ``acc[p, 2k] + acc[p, 2k + 1]`` is the entry of bin k.

    The products and the sum of 4 Doppler bins are float32 (SIMD), the running sum ``acc``
    is float64: a float32 running sum over 128 bins, dominated by the few bins of a strong
    target, breaks the engine's Capon tolerance next to a 55 dB target (the all-float64
    reference is the yardstick).  The float32 sum goes through the
    row ``tmp`` (2 S,) float32 first: a loop that mixes float32 and float64 is vectorised at
    the float64 width (4 lanes), the split one runs its float32 part at 8 (same bits).
    """
    n2 = u.shape[2]
    for p in range(pa.shape[0]):
        i = pa[p]
        j = pb[p]
        if cnt == 4:  # the accumulators are read and written once per 4 Doppler bins
            for m in range(n2):
                tmp[m] = (u[0, i, m] * u[0, j, m] + u[1, i, m] * u[1, j, m]) + (
                    u[2, i, m] * u[2, j, m] + u[3, i, m] * u[3, j, m]
                )
            for m in range(n2):
                acc[p, m] += tmp[m]
        else:
            for t in range(cnt):
                for m in range(n2):
                    acc[p, m] += u[t, i, m] * u[t, j, m]


@inline_kernel
def _doppler_step(src, srcc, dc, dp, dn, j, cnt, wd, gs, u, uc, rdt, do_gram, do_rd):
    """One Doppler bin ``dc``: its transformed rows into slot ``cnt`` of ``u`` (Gram; ``uc`` its
    complex64 view) and its RD contribution (Doppler stencil with the bins ``dp``, ``dn``) into
    row ``j`` of ``rdt``.  ``src`` float32 (V, A0, 2 S) and its complex view ``srcc``.  ``gs``:
    a power of two (an exact factor) applied to the transformed rows and to the RD values
    before squaring, which undoes the Doppler FFT's gain of C so that float32 squares and
    products do not overflow for any cube the reference accepts.  (Indices into the whole
    arrays, no row views: a view per row costs a reference-count call pair per bin.)"""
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


@kernel
def fused_rd_gram(
    zf, wd, gs, shift, rd_scale, rd_out, gram_out, do_rd, do_gram, u, acc, rdt, pa, pb
):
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


@kernel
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
