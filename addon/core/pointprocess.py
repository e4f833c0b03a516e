"""Point process (spec §4.3-§4.5): sub-division, jitter, relaxation.

Everything here depends only on the pavement cell of the evaluation point, so
the evaluator runs it once per distinct cell key and gathers per pixel.
Points are kept in "slots" (up to 4 per cell) with a validity mask; slot order
equals the kernel's emission order, which decides distance ties.
"""
from __future__ import annotations

import numpy as np

from . import prng, tilings

F32 = np.float32
_J0 = F32(0.9)
_K = F32(0.2) * F32(0.9)  # fl(0.2*0.9) = 0.17999999: the compiled kernel folds the two constants (§4.3)
_HALF = F32(0.5)


_FIELDS = ("px", "py", "cx", "cy", "hx", "hy", "valid")


class Points:
    """Point arrays of shape (K, n): position, cell centre, cell half-size, validity.

    ``hpx, hpy``: the positions the window and feature seeds hash (spec §5.1, §6.1);
    None (the default) means ``px, py``. Only the periodic mode sets them (the
    canonical copy of each point, see ``periodic.py``).
    """

    __slots__ = _FIELDS + ("hpx", "hpy")

    def __init__(self, px, py, cx, cy, hx, hy, valid, hpx=None, hpy=None):
        self.px, self.py, self.cx, self.cy, self.hx, self.hy, self.valid = px, py, cx, cy, hx, hy, valid
        self.hpx, self.hpy = hpx, hpy

    def seed_positions(self):
        """(x, y) hashed by the window and feature seeds."""
        if self.hpx is None:
            return self.px, self.py
        return self.hpx, self.hpy

    def arrays(self):
        return (self.px, self.py, self.cx, self.cy, self.hx, self.hy)

    def compact(self) -> "Points":
        """Move valid points to the front, keeping their order; trim to the longest list."""
        order = np.argsort(~self.valid, axis=1, kind="stable")
        n = max(int(self.valid.sum(axis=1).max(initial=1)), 1)
        order = order[:, :n]
        take = lambda a: np.take_along_axis(a, order, axis=1)  # noqa: E731
        return Points(*(take(a) for a in self.arrays()), take(self.valid))


def pointset(perm, cx, cy, hx, hy, psi) -> Points:
    """PP_pointset of spec §4.3 for cells of shape (K, 9) -> Points of shape (K, 36)."""
    psi = F32(psi)
    seed_x = np.floor(F32(15) * cx).astype(np.int32) + np.int32(10)
    seed_y = np.floor(F32(10) * cy).astype(np.int32) + np.int32(3)
    state = prng.seeding(perm, seed_x, seed_y)
    state, d = prng.draws(state, 11)
    zeta = _HALF * d[0] + _HALF
    dh = np.abs(hx - hy)
    sub = zeta < psi
    quad = sub & (dh < F32(0.1))
    splitx = sub & ~quad & (hx > hy + F32(0.1))
    splity = sub & ~quad & ~splitx & (hy > hx + F32(0.1))

    Lx = cx - hx
    By = cy - hy

    def cut(lo, h, chi, omega):
        w1 = ((chi * F32(2)) * h) * _HALF
        w2 = ((omega * F32(2)) * h) * _HALF
        return lo + w1, (lo + (chi * F32(2)) * h) + w2, w1, w2

    # Quad split: cut fractions chi = 0.5 + k*draw, omega = 0.5 - k*draw (compiled forms).
    Yx, Yy = _K * d[1], _K * d[2]
    q_l, q_r, q_w1x, q_w2x = cut(Lx, hx, _HALF + Yx, _HALF - Yx)
    q_b, q_t, q_w1y, q_w2y = cut(By, hy, _HALF + Yy, _HALF - Yy)
    # One-axis split: chi = 0.4 + X, omega = 0.6 - X with X = 0.2 * (0.5 draw + 0.5).
    X = F32(0.2) * (_HALF * d[1] + _HALF)
    s_l, s_r, s_w1x, s_w2x = cut(Lx, hx, F32(0.4) + X, F32(0.6) - X)
    s_b, s_t, s_w1y, s_w2y = cut(By, hy, F32(0.4) + X, F32(0.6) - X)
    # chi = 1 on the other axis: ((1*2)*h)*0.5 = h, centre lo + h.
    ycen = By + hy
    xcen = Lx + hx

    shape = cx.shape + (4,)
    out = [np.zeros(shape, F32) for _ in range(6)]
    valid = np.zeros(shape, bool)

    def emit(mask, slot, ccx, ccy, chx, chy, rx_draw, ry_draw):
        pxv = ccx + (chx * rx_draw) * _J0
        pyv = ccy + (chy * ry_draw) * _J0
        for arr, val in zip(out, (pxv, pyv, ccx, ccy, chx, chy)):
            arr[..., slot] = np.where(mask, val, arr[..., slot])
        valid[..., slot] |= mask

    none = ~(quad | splitx | splity)
    emit(none, 0, cx, cy, hx, hy, d[1], d[2])
    quads = ((q_l, q_b, q_w1x, q_w1y), (q_r, q_b, q_w2x, q_w1y), (q_l, q_t, q_w1x, q_w2y), (q_r, q_t, q_w2x, q_w2y))
    for s, (ccx, ccy, chx, chy) in enumerate(quads):
        emit(quad, s, ccx, ccy, chx, chy, d[3 + 2 * s], d[4 + 2 * s])
    for s, (ccx, chx) in enumerate(((s_l, s_w1x), (s_r, s_w2x))):
        emit(splitx, s, ccx, ycen, chx, hy, d[2 + 2 * s], d[3 + 2 * s])
    for s, (ccy, chy) in enumerate(((s_b, s_w1y), (s_t, s_w2y))):
        emit(splity, s, xcen, ccy, hx, chy, d[2 + 2 * s], d[3 + 2 * s])
    K = cx.shape[0]
    return Points(*(a.reshape(K, -1) for a in out), valid.reshape(K, -1))


def _inside(gx, gy, lox, hix, loy, hiy):
    return (lox <= gx) & (gx <= hix) & (loy <= gy) & (gy <= hiy)


def relax(pts: Points, Cx, Cy, Hx, Hy, iterations: int) -> None:
    """Jacobi relaxation of spec §4.4, in place; (C, H): base cell, shape (K, 1)."""
    lox, hix, loy, hiy = Cx - Hx, Cx + Hx, Cy - Hy, Cy + Hy
    step = F32(0.05)
    inf = F32(np.inf)
    valid = pts.valid
    n = valid.shape[1]
    eye = np.eye(n, dtype=bool)[None]
    clo_x = (pts.cx - pts.hx) + step
    chi_x = (pts.cx + pts.hx) - step
    clo_y = (pts.cy - pts.hy) + step
    chi_y = (pts.cy + pts.hy) - step
    gx, gy = pts.px, pts.py
    rows = np.arange(gx.shape[0])[:, None, None]
    for _ in range(iterations):
        moving = valid & _inside(gx, gy, lox, hix, loy, hiy)
        dx = gx[:, None, :] - gx[:, :, None]   # [k, j] = g_j - g_k
        dy = gy[:, None, :] - gy[:, :, None]
        dist = np.sqrt(dx * dx + dy * dy)
        dist = np.where(eye | ~valid[:, None, :], inf, dist)
        nn = np.argsort(dist, axis=2, kind="stable")[:, :, :3]
        kk = np.arange(n)[None, :, None]
        tx = dx[rows, kk, nn]
        ty = dy[rows, kk, nn]
        nt = np.sqrt(tx * tx + ty * ty)
        nt = np.where(nt == 0, F32(1), nt)
        wx = (tx / nt) / nt
        wy = (ty / nt) / nt
        dirx = (wx[..., 0] + wx[..., 1]) + wx[..., 2]
        diry = (wy[..., 0] + wy[..., 1]) + wy[..., 2]
        ln = np.sqrt(dirx * dirx + diry * diry)
        ln = np.where(ln == 0, F32(1), ln)
        nx = gx - (dirx / ln) * step
        ny = gy - (diry / ln) * step
        nx = np.where(nx < clo_x, clo_x, nx)
        nx = np.where(nx > chi_x, chi_x, nx)
        ny = np.where(ny < clo_y, clo_y, ny)
        ny = np.where(ny > hiy, chi_y, ny)  # the kernel tests the base cell's top here (§4.4)
        gx = np.where(moving, nx, gx)
        gy = np.where(moving, ny, gy)
    pts.px, pts.py = gx, gy


def build(perm, kp_tiling, jitter, a, b, qx, qy, period=None) -> Points:
    """All points around unit squares (a, b) / sub-squares (qx, qy): compacted, jitter-blended.

    ``period`` (a ``periodic.Period``): the periodic mode, see ``_build_periodic``.
    """
    if period is not None:
        return _build_periodic(perm, kp_tiling, jitter, a, b, qx, qy, period)
    base, psi, D, N, nrelax, rxy = kp_tiling
    cx, cy, hx, hy = tilings.pavement(perm, base, D, N, rxy, a, b, qx, qy)
    if nrelax == 0:
        pts = pointset(perm, cx, cy, hx, hy, psi)
    else:
        parts = []
        for k in range(9):
            Cx, Cy, Hx, Hy = (t[:, k:k + 1] for t in (cx, cy, hx, hy))
            ak, bk, qxk, qyk = tilings.cell_class(base, N, Cx[:, 0], Cy[:, 0])
            sub = pointset(perm, *tilings.pavement(perm, base, D, N, rxy, ak, bk, qxk, qyk), psi)
            relax(sub, Cx, Cy, Hx, Hy, nrelax)
            sub.valid = sub.valid & _inside(sub.px, sub.py, Cx - Hx, Cx + Hx, Cy - Hy, Cy + Hy)
            parts.append(sub)
        pts = Points(*(np.concatenate([getattr(p, f) for p in parts], axis=1) for f in _FIELDS))
    pts = pts.compact()
    j = F32(jitter)
    one_minus = F32(1) - j
    pts.px = pts.px * j + pts.cx * one_minus
    pts.py = pts.py * j + pts.cy * one_minus
    return pts


def _build_periodic(perm, kp_tiling, jitter, a, b, qx, qy, period) -> Points:
    """``build`` with every hash taken from the canonical copy of its cell (periodic.py).

    Point sets, relaxation and the jitter blend run on canonical cells (relaxation in
    the canonical frame of the relaxed cell), the blended canonical positions become
    the seed positions ``hpx, hpy``, and the geometry is translated by each cell's
    integer shift into the frame of the key.
    """
    base, psi, D, N, nrelax, rxy = kp_tiling
    cx, cy, hx, hy, tx, ty = tilings.pavement_periodic(perm, base, D, N, rxy, a, b, qx, qy, period)
    if nrelax == 0:
        pts = pointset(perm, cx, cy, hx, hy, psi)
        sx = np.repeat(tx, 4, axis=1)
        sy = np.repeat(ty, 4, axis=1)
    else:
        parts, sxs, sys_ = [], [], []
        for k in range(9):
            Cx, Cy, Hx, Hy = (t[:, k:k + 1] for t in (cx, cy, hx, hy))
            ak, bk, qxk, qyk = tilings.cell_class(base, N, Cx[:, 0], Cy[:, 0])
            scx, scy, shx, shy, stx, sty = tilings.pavement_periodic(perm, base, D, N, rxy, ak, bk,
                                                                     qxk, qyk, period)
            sub = pointset(perm, scx, scy, shx, shy, psi)
            # sub-cells' canonical copies -> the canonical frame of cell k
            rx_, ry_ = np.repeat(stx, 4, axis=1), np.repeat(sty, 4, axis=1)
            sub.px, sub.cx = sub.px + rx_, sub.cx + rx_
            sub.py, sub.cy = sub.py + ry_, sub.cy + ry_
            relax(sub, Cx, Cy, Hx, Hy, nrelax)
            sub.valid = sub.valid & _inside(sub.px, sub.py, Cx - Hx, Cx + Hx, Cy - Hy, Cy + Hy)
            parts.append(sub)
            sxs.append(np.broadcast_to(tx[:, k:k + 1], sub.px.shape))
            sys_.append(np.broadcast_to(ty[:, k:k + 1], sub.px.shape))
        pts = Points(*(np.concatenate([getattr(p, f) for p in parts], axis=1) for f in _FIELDS))
        sx = np.concatenate(sxs, axis=1)
        sy = np.concatenate(sys_, axis=1)
    order = np.argsort(~pts.valid, axis=1, kind="stable")
    n = max(int(pts.valid.sum(axis=1).max(initial=1)), 1)
    order = order[:, :n]
    take = lambda arr: np.take_along_axis(arr, order, axis=1)  # noqa: E731
    px, py, pcx, pcy, phx, phy = (take(arr) for arr in pts.arrays())
    valid, sx, sy = take(pts.valid), take(sx), take(sy)
    j = F32(jitter)
    one_minus = F32(1) - j
    hpx = px * j + pcx * one_minus
    hpy = py * j + pcy * one_minus
    return Points(hpx + sx, hpy + sy, pcx + sx, pcy + sy, phx, phy, valid, hpx, hpy)
