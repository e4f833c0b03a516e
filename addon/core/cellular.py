"""Cellular window of the nearest cell (spec §5.4).

The boundary distance rho(theta) depends only on the point set, the point and
the angle, so walks are run once per distinct (cell key, point, angle) and
gathered per pixel: in a cell every pixel of a sector shares its three walks.
"""
from __future__ import annotations

import numpy as np

from .mathf import (F32, TWO_PI_F, acos_mesa, cell_distance, clamp01, clamp11, first_argmin, length)

_HALF = F32(0.5)


class _Walker:
    """Boundary searches (spec §5.4.2) against per-key point arrays of shape (K, n)."""

    def __init__(self, pts, larp):
        self.pts = pts
        self.larp = larp

    def nearest(self, kid, zx, zy):
        P = self.pts
        d = cell_distance(zx[:, None], zy[:, None], P.px[kid], P.py[kid], P.cx[kid], P.cy[kid],
                          P.hx[kid], P.hy[kid], F32(2), self.larp, euclid=True)
        d = np.where(P.valid[kid], d, np.inf).astype(F32)
        return first_argmin(d)

    def rho(self, kid, s0, theta):
        """Distance from point s0 of key kid to its cell border along theta (all arrays (Q,))."""
        P = self.pts
        px, py = P.px[kid, s0], P.py[kid, s0]
        ct, st = np.cos(theta), np.sin(theta)
        z0x = px + F32(0.1) * ct
        z0y = py + F32(0.1) * st
        v0x, v0y = px - z0x, py - z0y
        d = length(v0x, v0y)
        q = kid.shape[0]
        zx, zy = z0x.copy(), z0y.copy()
        vx = np.zeros(q, F32)
        vy = np.zeros(q, F32)
        step = np.full(q, F32(0.2), F32)
        todo = np.ones(q, bool)
        while todo.any():
            idx = np.nonzero(todo)[0]
            scale = step[idx] / d[idx]
            vxi = -(v0x[idx] * scale)
            vyi = -(v0y[idx] * scale)
            zxi, zyi = z0x[idx].copy(), z0y[idx].copy()
            count = np.zeros(idx.size, np.int32)
            walking = np.ones(idx.size, bool)
            for _ in range(100):
                w = np.nonzero(walking)[0]
                if w.size == 0:
                    break
                zxi[w] = zxi[w] + vxi[w]
                zyi[w] = zyi[w] + vyi[w]
                count[w] += 1
                n = self.nearest(kid[idx[w]], zxi[w], zyi[w])
                walking[w] = (n == s0[idx[w]]) & (count[w] < 100)
            zx[idx], zy[idx] = zxi, zyi
            vx[idx], vy[idx] = vxi, vyi
            step[idx] = step[idx] / F32(2)
            todo[idx] = (count == 100) & (step[idx] >= F32(0.01))
        inx, iny = zx - vx, zy - vy
        outx, outy = zx, zy
        mx, my = (inx + outx) * _HALF, (iny + outy) * _HALF
        for _ in range(5):
            inside = self.nearest(kid, mx, my) == s0
            inx, iny = np.where(inside, mx, inx), np.where(inside, my, iny)
            outx, outy = np.where(inside, outx, mx), np.where(inside, outy, my)
            mx, my = (inx + outx) * _HALF, (iny + outy) * _HALF
        r = length(px - mx, py - my)
        return np.where(d < F32(0.001), F32(0), r)

    def rho_unique(self, kid, s0, theta):
        """rho for many pixels, computed once per distinct (kid, s0, theta)."""
        key = (kid.astype(np.int64) << 38) | (s0.astype(np.int64) << 32) | theta.view(np.uint32).astype(np.int64)
        uniq, first, inv = np.unique(key, return_index=True, return_inverse=True)
        r = self.rho(kid[first], s0[first], theta[first])
        return r[inv]


def _ray(ox_a, oy_a, ux, uy, ax, ay, bx, by):
    """Signed distance along unit ray u from O to line AB; (ox_a, oy_a) = O - A."""
    ex, ey = bx - ax, by - ay
    ln = length(ex, ey)
    ex, ey = ex / ln, ey / ln
    return (ex * oy_a - ey * ox_a) / (ux * ey - uy * ex)


def _bez(t, p0, p1, p2):
    q0 = t * p1 + (F32(1) - t) * p0
    q1 = t * p2 + (F32(1) - t) * p1
    return t * q1 + (F32(1) - t) * q0


def cellular_value(pts, kid, s0, rho0, qx, qy, kp):
    """cv of the nearest cell for each pixel (spec §5.4); kid, s0: key and point index per pixel."""
    px, py = pts.px[kid, s0], pts.py[kid, s0]
    dx, dy = qx - px, qy - py
    rE = length(dx, dy)
    cv = np.ones_like(rE)
    far = rE >= F32(0.0001)
    if not far.any():
        return cv
    sel = np.nonzero(far)[0]
    kid, s0, px, py, dx, dy, rE, rho0 = (a[sel] for a in (kid, s0, px, py, dx, dy, rE, rho0))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ux, uy = dx / rE, dy / rE
        aq = acos_mesa(clamp11(ux))
        aq = np.where(uy < 0, TWO_PI_F - aq, aq)
        nexp = int(np.trunc(kp.arity + F32(0.5))) if kp.arity + F32(0.5) > F32(-1) else 0xFFFFFFFF
        delta = TWO_PI_F / F32(2.0 ** nexp)
        two_delta = F32(2) * delta
        beta = delta * rho0
        a1 = aq - beta
        a1 = np.where(a1 < 0, a1 + TWO_PI_F, a1)
        j = np.trunc(a1 / delta).astype(np.int32).astype(F32)
        dj = delta * j
        th0 = dj + beta
        th1 = (dj + delta) + beta
        walker = _Walker(pts, kp.larp)
        r0 = walker.rho_unique(kid, s0, th0)
        r1 = walker.rho_unique(kid, s0, th1)
        c0, s0_, c1, s1 = np.cos(th0), np.sin(th0), np.cos(th1), np.sin(th1)
        Sx, Sy = px + r0 * c0, py + r0 * s0_
        Ex, Ey = px + r1 * c1, py + r1 * s1
        Mx, My = (Sx + Ex) / F32(2), (Sy + Ey) / F32(2)
        mux, muy = Mx - px, My - py
        mlen = length(mux, muy)
        mux, muy = mux / mlen, muy / mlen
        aM = acos_mesa(clamp11(mux))
        aM = np.where(muy < 0, TWO_PI_F - aM, aM)
        da = np.abs(aq - aM)
        wrap_lo = (da > two_delta) & (aq < two_delta)
        wrap_hi = ~wrap_lo & (da > two_delta) & (aq > TWO_PI_F - two_delta)
        aM = np.where(wrap_lo, aM - TWO_PI_F, np.where(wrap_hi, aM + TWO_PI_F, aM))
        upper = aq > aM
        th2 = np.where(upper, (dj + two_delta) + beta, (dj - delta) + beta)
        r2 = walker.rho_unique(kid, s0, th2)
        Nx, Ny = px + r2 * np.cos(th2), py + r2 * np.sin(th2)
        # upper half: N' = (N + E)/2, ray to line M-N', Bezier (M, E, N'); else N' = (N + S)/2, line N'-M, (N', S, M)
        Npx = np.where(upper, (Nx + Ex) / F32(2), (Nx + Sx) / F32(2))
        Npy = np.where(upper, (Ny + Ey) / F32(2), (Ny + Sy) / F32(2))
        Ax, Ay = np.where(upper, Mx, Npx), np.where(upper, My, Npy)
        Bx, By = np.where(upper, Npx, Mx), np.where(upper, Npy, My)
        lam_s = _ray(-(Ax - px), -(Ay - py), ux, uy, Ax, Ay, Bx, By)
        Bsx, Bsy = ux * lam_s + px, uy * lam_s + py
        t = length(Bsx - Ax, Bsy - Ay) / length(Bx - Ax, By - Ay)
        Ctx = _bez(t, Ax, np.where(upper, Ex, Sx), Bx)
        Cty = _bez(t, Ay, np.where(upper, Ey, Sy), By)
        # lambda_p: O - A is the polar offset itself (the compiled kernel's (a + b) - a -> b rewrite, §5.4.3)
        lam_p = _ray(-(r0 * c0), -(r0 * s0_), ux, uy, Sx, Sy, Ex, Ey)
        ds = length(Bsx - px, Bsy - py)
        db = length(Ctx - px, Cty - py)
        lc = kp.smoothness
        if lc < F32(1):
            v = (F32(1) - lc) * (F32(1) - rE / lam_p) + lc * (F32(1) - rE / ds)
        elif lc < F32(2):
            v = (F32(2) - lc) * (F32(1) - rE / ds) + (lc - F32(1)) * (F32(1) - rE / db)
        else:
            v = F32(1) - rE / db
    cv[sel] = clamp01(v.astype(F32))
    return cv
