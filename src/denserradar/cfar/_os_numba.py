"""numba kernel of the exact OS-CFAR: a sliding two-level rank histogram (Huang's algorithm in 3-D).

Imported lazily by :func:`denserradar.cfar.detectors.os_cfar` (numba is optional).

The rank array comes transposed to ``(X, Z, Y)`` so that one x-plane is contiguous. Per output row
(fixed z, y) the training window slides along x. Moving the centre from ``c − 1`` to ``c`` changes the
training status only of cells in four x-planes (leaving / entering the outer box, leaving / entering
the guard box). Each plane's (z, y) cells are classed as *none* (plane outside the outer box in x),
*ring* (plane inside the guard box in x: only the (z, y) ring outside the guard box trains) or *full*
(all (z, y) cells of the outer box train); the classes are nested, so a move touches only the
difference of two classes. The order statistics are found by scanning the coarse histogram (bins of
``2**shift`` ranks) then the fine one, both wanted ranks in one pass.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, inline="always")
def _category(d, g, m):
    a = abs(d)
    if a > m:
        return 0
    if a <= g:
        return 1
    return 2


@numba.njit(cache=True)
def _apply_plane(ranks_t, h, hb, shift, iz, iy, px, old, new, mz, my, gz, gy):
    """Move the (z, y) cells of x-plane ``px`` from class ``old`` to ``new``."""
    if old == new:
        return
    lo = min(old, new)
    hi = max(old, new)
    sign = 1 if new > old else -1
    plane = ranks_t[px]
    if lo == 1 and hi == 2:
        # ring <-> full: only the guard block's (z, y) cells change
        for dz in range(-gz, gz + 1):
            for dy in range(-gy, gy + 1):
                r = plane[iz + dz, iy + dy]
                h[r] += sign
                hb[r >> shift] += sign
        return
    skip_guard = hi == 1  # none <-> ring
    for dz in range(-mz, mz + 1):
        guard_z = abs(dz) <= gz
        for dy in range(-my, my + 1):
            if skip_guard and guard_z and abs(dy) <= gy:
                continue
            r = plane[iz + dz, iy + dy]
            h[r] += sign
            hb[r >> shift] += sign


@numba.njit(cache=True)
def _two_from_top(h, hb, shift, n_ranks, k1, k2):
    """Ranks of the k1-th and k2-th largest counted elements (0-based, k1 <= k2): coarse bins are
    skipped whole, fine bins scanned only inside the bin that holds the wanted element."""
    out1 = -1
    cum = 0  # elements with rank above the current bin / position
    b = hb.size - 1
    while True:
        k = k1 if out1 < 0 else k2
        while b > 0 and cum + hb[b] <= k:  # skip whole bins
            cum += hb[b]
            b -= 1
        r = min(n_ranks - 1, ((b + 1) << shift) - 1)
        stop = b << shift
        while r >= stop:
            c = h[r]
            if out1 < 0 and cum + c > k1:
                out1 = r
            if cum + c > k2:
                return out1, r
            cum += c
            r -= 1
        if b == 0:
            return max(out1, 0), 0
        b -= 1


@numba.njit(cache=True)
def _two_from_bottom(h, hb, shift, n_ranks, k1, k2):
    """Ranks of the k1-th and k2-th smallest counted elements (0-based, k1 <= k2)."""
    out1 = -1
    cum = 0
    b = 0
    nb = hb.size
    while True:
        k = k1 if out1 < 0 else k2
        while b < nb - 1 and cum + hb[b] <= k:
            cum += hb[b]
            b += 1
        r = b << shift
        stop = min(n_ranks, (b + 1) << shift)
        while r < stop:
            c = h[r]
            if out1 < 0 and cum + c > k1:
                out1 = r
            if cum + c > k2:
                return out1, r
            cum += c
            r += 1
        if b == nb - 1:
            last = n_ranks - 1
            return (out1 if out1 >= 0 else last), last
        b += 1


@numba.njit(cache=True, nogil=True)
def os_rank_kernel(ranks_t, n_ranks, shift, mz, my, mx, gz, gy, gx, k_small, k_large, from_top, row_start,
                   row_stop, out_a, out_b):
    """For every centre of output rows ``row_start:row_stop`` (row = z * QY + y over the output grid) whose
    window lies inside ``ranks_t`` ``(X, Z, Y)`` int32, write the ranks of two order statistics of its
    training cells into ``out_a`` / ``out_b`` ``(Z − 2mz, Y − 2my, X − 2mx)``: the ``k_small``-th and
    ``k_large``-th largest (``from_top``) or smallest, 0-based. Releases the GIL: callers split the rows
    over threads."""
    nx, nz, ny = ranks_t.shape
    qy = ny - 2 * my
    n_blocks = ((n_ranks - 1) >> shift) + 1
    h = np.zeros(n_ranks, dtype=np.int16)
    hb = np.zeros(n_blocks, dtype=np.int32)
    for row in range(row_start, row_stop):
        iz = row // qy + mz
        iy = row % qy + my
        for px in range(2 * mx + 1):  # window of the first centre (x = mx)
            _apply_plane(ranks_t, h, hb, shift, iz, iy, px, 0, _category(px - mx, gx, mx), mz, my, gz, gy)
        for cx in range(mx, nx - mx):
            if cx > mx:
                # the planes whose class changes when the centre moves from cx - 1 to cx
                p1 = cx - 1 - mx
                p2 = cx - 1 - gx
                p3 = cx + gx
                p4 = cx + mx
                _apply_plane(ranks_t, h, hb, shift, iz, iy, p1, _category(p1 - cx + 1, gx, mx),
                             _category(p1 - cx, gx, mx), mz, my, gz, gy)
                if p2 != p1:
                    _apply_plane(ranks_t, h, hb, shift, iz, iy, p2, _category(p2 - cx + 1, gx, mx),
                                 _category(p2 - cx, gx, mx), mz, my, gz, gy)
                if p3 != p2 and p3 != p1:
                    _apply_plane(ranks_t, h, hb, shift, iz, iy, p3, _category(p3 - cx + 1, gx, mx),
                                 _category(p3 - cx, gx, mx), mz, my, gz, gy)
                if p4 != p3 and p4 != p2 and p4 != p1:
                    _apply_plane(ranks_t, h, hb, shift, iz, iy, p4, _category(p4 - cx + 1, gx, mx),
                                 _category(p4 - cx, gx, mx), mz, my, gz, gy)
            if from_top:
                a, b = _two_from_top(h, hb, shift, n_ranks, k_small, k_large)
            else:
                a, b = _two_from_bottom(h, hb, shift, n_ranks, k_small, k_large)
            out_a[iz - mz, iy - my, cx - mx] = a
            out_b[iz - mz, iy - my, cx - mx] = b
        last = nx - mx - 1  # empty the histograms: remove the last window
        for px in range(last - mx, last + mx + 1):
            _apply_plane(ranks_t, h, hb, shift, iz, iy, px, _category(px - last, gx, mx), 0, mz, my, gz, gy)
    return 0
