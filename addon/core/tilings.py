"""Base tilings (spec §4.2): 9 rectangular cells (centre, half-size) around a point.

The deterministic tilings (CROSS, BISQUARE, APAVEMENT) depend only on the unit
square (a, b) and a sub-square class, so their 9 cells are tabulated once per
class in float32 exactly as the kernel sums them; pave() draws jittered borders.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import prng
from .kernel_params import PAVE, PAVED, PAVEB, PAVEC

F32 = np.float32


def _cls_tables(rows):
    """rows: list over classes of 9 tuples (x1, x2, y1, y2, hx, hy) -> (6, ncls, 9) float32."""
    return np.array(rows, dtype=F32).transpose(2, 0, 1)


@lru_cache(maxsize=None)
def _paved_table(N: int):
    """CROSS tiling (spec §4.2.2) for every sub-square (q_x, q_y) of the M x M grid."""
    M = 2 * N
    fM = F32(M)
    n2 = F32(N) * F32(0.5)
    rows = []
    for qy in range(M):
        for qx in range(M):
            cells = []
            if (qy <= qx <= qy + N - 1) or (qy - M <= qx <= qy + N - 1 - M):
                ry = qy
                rx = qy if qy <= qx <= qy + N - 1 else qy - M
                for i in range(3):
                    t = i - 1
                    cells.append(((F32(rx) + F32(t)) + n2, (F32(ry) + F32(t)) + F32(0.5), n2, F32(0.5)))
                    cells.append(((F32(rx) + F32(i - 2)) + F32(0.5), (F32(ry) + F32(t)) + n2, F32(0.5), n2))
                    cells.append((((F32(rx) + F32(t)) + F32(N)) + F32(0.5), (F32(ry) + F32(i)) - n2, F32(0.5), n2))
            else:
                rx = qx
                ry = qx + 1 if qx + 1 <= qy <= qx + N else qx + 1 - M
                for i in range(3):
                    t = i - 1
                    cells.append(((F32(rx) + F32(t)) + F32(0.5), (F32(ry) + F32(t)) + n2, F32(0.5), n2))
                    cells.append(((F32(rx) + F32(t)) + n2, (F32(ry) + F32(i - 2)) + F32(0.5), n2, F32(0.5)))
                    cells.append(((F32(rx) + F32(t)) - n2, ((F32(ry) + F32(t)) + F32(N - 1)) + F32(0.5), n2, F32(0.5)))
            rows.append([(cx / fM, F32(0), cy / fM, F32(0), hx / fM, hy / fM) for cx, cy, hx, hy in cells])
    return _cls_tables(rows), M


@lru_cache(maxsize=None)
def _paveb_table():
    """BISQUARE tiling (spec §4.2.3) for each of the 5 x 5 sub-squares."""
    big, small = F32(0.2), F32(0.1)
    rows = []
    for qy in range(5):
        for qx in range(5):
            cells = None
            for i in range(3):
                for j in range(3):
                    bx, by = -2 + 2 * i + j, 1 - i + 2 * j
                    if cells is None and bx <= qx <= bx + 1 and by <= qy <= by + 1:
                        cells = [((bx - 3 + 2 * ii + jj, by - 1 + 2 * jj - ii), big)
                                 for ii, jj in ((0, 1), (1, 0), (1, 1), (1, 2), (2, 1))]
                        cells += [(m, small) for m in ((bx - 1, by), (bx, by + 2), (bx + 2, by + 1), (bx + 1, by - 1))]
            if cells is None:
                for i in range(3):
                    for j in range(2):
                        if cells is None and qx == 2 * i + j and qy == 2 + 2 * j - i:
                            cells = [((qx, qy), small), ((qx - 2, qy + 1), small), ((qx + 1, qy + 2), small),
                                     ((qx - 1, qy - 2), small), ((qx + 2, qy - 1), small)]
                            cells += [(m, big) for m in ((qx - 2, qy - 1), (qx - 1, qy + 1), (qx + 1, qy), (qx, qy - 2))]
            assert cells is not None  # the partition is complete (spec §4.2.3)
            rows.append([(F32(m[0]) / F32(5), d, F32(m[1]) / F32(5), d, d, d) for m, d in cells])
    return _cls_tables(rows), 5


# APAVEMENT tables (spec §4.2.4), quarter units, rows = class qq, columns = cell n.
_SX = [[1.0, 1.5, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 1.0], [1.5, 0.5, 0.5, 1.0, 0.5, 1.0, 0.5, 1.0, 1.0],
       [0.5, 1.5, 1.0, 1.0, 0.5, 0.5, 1.5, 1.0, 1.0], [1.0, 1.0, 1.5, 0.5, 1.5, 1.0, 0.5, 0.5, 0.5],
       [0.5, 1.0, 1.0, 0.5, 0.5, 1.0, 1.5, 1.5, 1.5], [0.5, 1.0, 0.5, 0.5, 1.5, 1.0, 1.0, 1.5, 1.0],
       [1.0, 0.5, 1.0, 0.5, 0.5, 1.5, 1.0, 1.0, 1.0], [0.5, 1.0, 1.0, 1.0, 1.5, 0.5, 0.5, 0.5, 1.0],
       [1.0, 1.0, 1.5, 0.5, 1.5, 1.0, 0.5, 0.5, 0.5]]
_SY = [[1.0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 1.0, 0.5], [0.5, 1.0, 1.0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5],
       [1.0, 0.5, 0.5, 1.0, 0.5, 1.0, 0.5, 0.5, 1.0], [0.5, 1.0, 0.5, 1.0, 0.5, 1.0, 1.0, 0.5, 1.0],
       [0.5, 1.0, 0.5, 1.0, 1.0, 0.5, 0.5, 0.5, 0.5], [1.0, 1.0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 0.5],
       [0.5, 1.0, 1.0, 0.5, 1.0, 0.5, 0.5, 0.5, 0.5], [1.0, 0.5, 1.0, 0.5, 0.5, 1.0, 0.5, 1.0, 0.5],
       [0.5, 1.0, 0.5, 1.0, 0.5, 1.0, 1.0, 0.5, 1.0]]
_OX = [[1, 0, 3, 3, 3, 3, 1, 0, -1], [0, -1, 0, 1, 3, 3, 3, 1, -1], [3, 0, 1, 1, 3, 4, 4, 3, 1],
       [3, 1, 0, 3, 4, 5, 4, 3, 4], [3, 1, 3, 4, 3, 1, 0, 4, 0], [3, 1, 3, 4, 4, 3, 1, 0, 1],
       [1, 0, 1, 3, 3, 0, -1, 3, 3], [0, -1, 1, 1, 0, -1, -1, -1, -1], [-1, -3, -4, -1, 0, 1, 0, -1, -1]]
_OY = [[1, 3, 3, 2, 1, -1, 0, 0, 2], [3, 3, 4, 4, 3, 2, 1, 1, 2], [3, 3, 4, 5, 5, 4, 3, 2, 1],
       [2, 1, 3, 3, 3, 1, 0, 1, 4], [1, 1, 2, 1, -1, 0, 3, 3, -1], [-1, 1, 1, 0, -1, -2, -3, -1, 0],
       [0, 0, 1, 1, -1, -1, -2, -2, 2], [0, 2, 1, 0, -1, -1, 1, 3, -2], [2, 1, 3, 3, 3, 1, 0, 1, -1]]


def _pavec_class(qx: int, qy: int) -> int:
    if 1 <= qx <= 2 and 1 <= qy <= 2:
        return 0
    if 0 <= qx <= 2 and qy == 3:
        return 1
    for cls, q in ((2, (3, 3)), (3, (3, 2)), (4, (3, 1)), (5, (3, 0))):
        if (qx, qy) == q:
            return cls
    if 1 <= qx <= 2 and qy == 0:
        return 6
    if qx == 0 and 0 <= qy <= 1:
        return 7
    if (qx, qy) == (0, 2):
        return 8
    return 0


@lru_cache(maxsize=None)
def _pavec_table():
    four = F32(4)
    rows = []
    for qy in range(4):
        for qx in range(4):
            qq = _pavec_class(qx, qy)
            rows.append([(F32(_OX[qq][n]) / four, F32(_SX[qq][n]) / four, F32(_OY[qq][n]) / four,
                          F32(_SY[qq][n]) / four, F32(_SX[qq][n]) / four, F32(_SY[qq][n]) / four)
                         for n in range(9)])
    return _cls_tables(rows), 4


def subdivisions(base: int, N: int) -> int:
    """Sub-squares per unit side of a deterministic tiling (1 for pave)."""
    return {PAVE: 1, PAVED: 2 * N, PAVEB: 5, PAVEC: 4}[base]


def cell_class(base: int, N: int, x: np.ndarray, y: np.ndarray):
    """(a, b, qx, qy) int arrays: unit square and sub-square of each point."""
    fa = np.floor(x)
    fb = np.floor(y)
    a = fa.astype(np.int64)
    b = fb.astype(np.int64)
    m = subdivisions(base, N)
    if m == 1:
        z = np.zeros_like(a)
        return a, b, z, z
    fm = F32(m)
    # f < 1 always, but f * m may round up to m for |x| < 1: clamp to stay in the table.
    qx = np.clip(((x - fa.astype(F32)) * fm).astype(np.int64), 0, m - 1)
    qy = np.clip(((y - fb.astype(F32)) * fm).astype(np.int64), 0, m - 1)
    return a, b, qx, qy


def pavement(perm, base, D, N, rxy, a, b, qx, qy):
    """9 cells around the unit squares (a, b) (int arrays, shape (K,)).

    Returns cx, cy, hx, hy of shape (K, 9) float32 in the kernel's cell order.
    """
    if base == PAVE:
        return _pave(perm, D, rxy, a, b)
    table, m = {PAVED: lambda: _paved_table(N), PAVEB: _paveb_table, PAVEC: _pavec_table}[base]()
    cls = (qy * m + qx).astype(np.intp)
    x1, x2, y1, y2, hx, hy = (t[cls] for t in table)
    af = a.astype(F32)[:, None]
    bf = b.astype(F32)[:, None]
    return (af + x1) + x2, (bf + y1) + y2, hx, hy


def _nu(perm, sa, sb):
    state = prng.seeding(perm, sa, sb)
    return prng.next_draw(state)[1]


def _borders(perm, rx, ry, xc, yr, xr, yt):
    """Jittered borders of pave cells (spec §4.2.1): (e_L, e_B, h_x, h_y).

    xc, yr: the cell's column and row; xr, yt: the next column and row (as the seeds see them).
    """
    half = F32(0.5)
    if rx == 0 and ry == 0:
        # REGULAR: the draws are multiplied by 0 and seeding has no side effect.
        zero = np.zeros_like(xc)
        eL = eB = eR = eT = zero
    else:
        U = prng.to_u32_bits
        y10 = U(yr + F32(10))
        eL = (_nu(perm, U(xc + F32(5)), y10) * rx) * half
        eB = (_nu(perm, np.full_like(y10, 3), y10) * ry) * half
        eR = (_nu(perm, U(xr + F32(5)), y10) * rx) * half
        eT = (_nu(perm, np.full_like(y10, 3), U(yt + F32(10))) * ry) * half
    hx = half * ((eR + F32(1)) - eL)
    hy = half * ((eT + F32(1)) - eB)
    return eL, eB, hx, hy


def _pave(perm, D, rxy, a, b):
    rx, ry = F32(rxy[0]), F32(rxy[1])
    ii = np.array([-1, 0, 1] * 3, dtype=F32)
    jj = np.repeat(np.array([-1, 0, 1], dtype=F32), 3)
    xc = a.astype(F32)[:, None] + ii[None, :]
    yr = b.astype(F32)[:, None] + jj[None, :]
    # Row offset with the reference's unsigned remainder of negative rows (spec §9.2).
    rows = yr.astype(np.int64)
    o = (((rows % (1 << 32)) % D).astype(F32)) / F32(D)
    eL, eB, hx, hy = _borders(perm, rx, ry, xc, yr, xc + F32(1), yr + F32(1))
    cx = ((xc + o) + eL) + hx
    cy = (yr + eB) + hy
    return cx, cy, hx, hy


# --- periodic mode (addon/core/periodic.py) -------------------------------------------------------

def _home_rows(table, den: int):
    """Re-express tabulated offsets relative to each cell's home unit square.

    ``table[0]`` (x1) is ``fl(num / den)`` with ``num`` a small half-integer; the home
    offset is ``k = floor(num / den)`` and the local offset ``fl((num - k den) / den)``,
    so every key that sees a cell gets the same (home, local offset).
    """
    x1 = table.astype(np.float64)
    num = np.round(x1 * den * 2) / 2
    if not np.array_equal((num.astype(F32) / F32(den)).astype(F32), table):
        raise AssertionError("tiling table offsets are not small rationals")  # pragma: no cover
    k = np.floor(num / den)
    local = ((num - k * den).astype(F32) / F32(den)).astype(F32)
    return k.astype(np.int64), local


@lru_cache(maxsize=None)
def _periodic_table(base: int, N: int):
    """(kx, lx, x2, ky, ly, y2, hx, hy), each (ncls, 9), and the sub-division m."""
    if base == PAVED:
        (x1, x2, y1, y2, hx, hy), m = _paved_table(N)
        den = 2 * N
    elif base == PAVEB:
        (x1, x2, y1, y2, hx, hy), m = _paveb_table()
        den = 5
    else:
        (x1, x2, y1, y2, hx, hy), m = _pavec_table()
        den = 4
    kx, lx = _home_rows(x1, den)
    ky, ly = _home_rows(y1, den)
    return (kx, lx, x2, ky, ly, y2, hx, hy), m


def pavement_periodic(perm, base, D, N, rxy, a, b, qx, qy, period):
    """``pavement`` of the periodic mode: canonical cells and their integer shifts.

    Returns cx, cy, hx, hy (K, 9) of the canonical copy of each cell (hash inputs
    and point sets are computed there) and tx, ty (K, 9), float32 integers: the
    cell in the frame of the key (a, b) is the canonical one translated by (tx, ty).
    """
    if base == PAVE:
        return _pave_periodic(perm, D, rxy, a, b, period)
    (kx, lx, x2, ky, ly, y2, hx, hy), m = _periodic_table(base, N)
    cls = (qy * m + qx).astype(np.intp)
    hxi = a.astype(np.int64)[:, None] + kx[cls]
    hyi = b.astype(np.int64)[:, None] + ky[cls]
    wx = period.wrap_x(hxi)
    wy = period.wrap_y(hyi)
    cx = (wx.astype(F32) + lx[cls]) + x2[cls]
    cy = (wy.astype(F32) + ly[cls]) + y2[cls]
    return cx, cy, hx[cls], hy[cls], (hxi - wx).astype(F32), (hyi - wy).astype(F32)


def _pave_periodic(perm, D, rxy, a, b, period):
    rx, ry = F32(rxy[0]), F32(rxy[1])
    ii = np.array([-1, 0, 1] * 3, dtype=np.int64)
    jj = np.repeat(np.array([-1, 0, 1], dtype=np.int64), 3)
    Xc = a.astype(np.int64)[:, None] + ii[None, :]
    Yr = b.astype(np.int64)[:, None] + jj[None, :]
    Xw, Xw1 = period.wrap_x(Xc), period.wrap_x(Xc + 1)
    Yw, Yw1 = period.wrap_y(Yr), period.wrap_y(Yr + 1)
    xc = Xw.astype(F32)
    yr = Yw.astype(F32)
    # the canonical row index is >= 0 (origins >= 0): its offset is the plain remainder
    o = (np.mod(Yw, D).astype(F32)) / F32(D)
    eL, eB, hx, hy = _borders(perm, rx, ry, xc, yr, Xw1.astype(F32), Yw1.astype(F32))
    cx = ((xc + o) + eL) + hx
    cy = (yr + eB) + hy
    return cx, cy, hx, hy, (Xc - Xw).astype(F32), (Yr - Yw).astype(F32)
