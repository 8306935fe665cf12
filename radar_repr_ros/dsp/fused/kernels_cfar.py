"""Compiled 2-D CA-CFAR kernel: one pass per power map, Doppler circular, range truncated,
the training ring summed as disjoint rectangles of non-negative float32 terms (no
cancellation next to a strong target).  :func:`radar_repr_ros.dsp.cfar.ca_cfar_2d` calls it
when numba imports; its numpy sliding sums are the reference."""

from __future__ import annotations

import numpy as np

from radar_repr_ros.dsp.fused.jit import inline_kernel, kernel

__all__ = ["ca_cfar_kernel"]


@kernel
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


@inline_kernel
def _sum4_rows(lev, term_level, term_offset, k, out, first):
    """``out (+)= `` the sum of the 4 terms from slot ``k``: each term a shifted row of ``lev``
    (its row ``term_level``, from column ``term_offset``), one SIMD pass for 4 terms."""
    a = lev[term_level[k], term_offset[k] :]
    b = lev[term_level[k + 1], term_offset[k + 1] :]
    c = lev[term_level[k + 2], term_offset[k + 2] :]
    e = lev[term_level[k + 3], term_offset[k + 3] :]
    if first:
        for d in range(out.shape[0]):
            out[d] = (a[d] + b[d]) + (c[d] + e[d])
    else:
        for d in range(out.shape[0]):
            out[d] += (a[d] + b[d]) + (c[d] + e[d])


@inline_kernel
def _cfar_row_sums(
    pr,
    o1,
    lev,
    nlev,
    outer_level,
    outer_offset,
    n_outer,
    side_level,
    side_offset,
    n_side,
    orow,
    srow,
):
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
    tail = lev[0, o1 + cols :]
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


@kernel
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
            t, m = _cfar_row_sums(
                p[q],
                o1,
                lev,
                nlev,
                outer_level,
                outer_offset,
                n_outer,
                side_level,
                side_offset,
                n_side,
                ring[s],
                ring[nring + s],
            )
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
