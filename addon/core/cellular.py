"""Cellular window of the nearest cell (spec §5.4).

The boundary distance rho(theta) depends only on the point set, the point and
the angle, so walks are run once per distinct (cell key, point, angle) and
gathered per pixel: in a cell every pixel of a sector shares its three walks.
"""
from __future__ import annotations

import numpy as np

from .mathf import F32, TWO_PI_F, acos_mesa, clamp01, clamp11, first_argmin, fmax_kernel, length

_HALF = F32(0.5)


class _Walker:
    """Boundary searches (spec §5.4.2) against per-key point arrays of shape (K, n).

    The walk only asks "is nearest(z) still the point s0?". A point k can be
    nearer than s0 only if |p_k - p_s0| <= |z - p_s0| + D_c(z, s0) / (1 - larp)
    (D_c >= (1 - larp) * Euclidean when every point lies strictly inside its cell),
    so most queries are answered exactly from the few points closest to s0.
    """

    _CAND = 10          # candidates kept per point (itself included)
    _MARGIN = F32(1e-3)  # absolute slack covering float32 rounding of the distances

    def __init__(self, pts, larp):
        self.pts = pts
        self.larp = larp
        self.fast = None
        P = pts
        self.n = n = P.px.shape[1]
        # One row per point: position and the four distances to its own cell's borders,
        # as D_c divides by them (spec §4.6); a single gather fetches a candidate.
        left, right = (P.px - P.cx) + P.hx, (P.cx + P.hx) - P.px
        below, above = (P.py - P.cy) + P.hy, (P.cy + P.hy) - P.py
        self.rows = np.stack([P.px, P.py, left, right, below, above, P.valid.astype(F32)], -1).reshape(-1, 7)
        with np.errstate(invalid="ignore"):
            inner = (left > 0) & (right > 0) & (below > 0) & (above > 0)
        self.fast_ok = ok_key = np.all(inner | ~P.valid, axis=1)
        if larp < F32(1) and n > self._CAND:
            dx = P.px[:, None, :] - P.px[:, :, None]
            dy = P.py[:, None, :] - P.py[:, :, None]
            dist = np.where(P.valid[:, None, :], length(dx, dy), np.inf)
            srt = np.argsort(dist, axis=2, kind="stable")
            cand = np.sort(srt[:, :, :self._CAND], axis=2)
            radius = np.take_along_axis(dist, srt[:, :, self._CAND:self._CAND + 1], axis=2)[..., 0]
            # candidate rows gathered once: contiguous (K, n, CAND) blocks; invalid slots at infinity
            rows = self.rows.reshape(P.px.shape + (7,))
            k = np.arange(P.px.shape[0])[:, None, None]
            crow = rows[k, cand]
            crow[..., 0] = np.where(crow[..., 6] > 0, crow[..., 0], np.inf)
            self.fast = (ok_key, cand, radius, np.ascontiguousarray(np.moveaxis(crow[..., :6], -1, 0)))

    def _distances(self, kid, zx, zy, cols=None, inner=False):
        """D_c(z, p_k; norm 2, larp) for the points cols (all points if None) of key kid.

        inner=True: every point is known to lie strictly inside its cell, so the
        rectangle term is finite and, for larp = 0, exactly 0 * e = 0.
        """
        if cols is None:
            flat = kid[:, None] * self.n + np.arange(self.n)[None, :]
        else:
            flat = kid[:, None] * self.n + cols
        g = self.rows[flat]
        px, py, left, right, below, above, valid = (g[..., c] for c in range(7))
        dx = zx[:, None] - px
        dy = zy[:, None] - py
        lp = length(dx, dy)
        larp = self.larp
        if inner and larp == 0:
            return np.where(valid > 0, lp, np.inf).astype(F32)
        with np.errstate(divide="ignore", invalid="ignore"):
            ex = np.where(dx < 0, (-dx) / left, dx / right)
            ey = np.where(dy < 0, (-dy) / below, dy / above)
            d = (F32(1) - larp) * lp + larp * fmax_kernel(ex, ey)
        return np.where(valid > 0, d, np.inf).astype(F32)

    def _candidate_distances(self, crow, kid, s0, zx, zy):
        """D_c to the candidates of (kid, s0); all inside their cells (ok_key)."""
        px, py = crow[0][kid, s0], crow[1][kid, s0]
        dx = zx[:, None] - px
        dy = zy[:, None] - py
        lp = length(dx, dy)
        if self.larp == 0:
            return lp
        left, right, below, above = (crow[c][kid, s0] for c in range(2, 6))
        ex = np.where(dx < 0, (-dx) / left, dx / right)
        ey = np.where(dy < 0, (-dy) / below, dy / above)
        return ((F32(1) - self.larp) * lp + self.larp * fmax_kernel(ex, ey)).astype(F32)

    def nearest(self, kid, zx, zy):
        return first_argmin(self._distances(kid, zx, zy))

    def is_own(self, kid, s0, zx, zy):
        """nearest(z) == s0, computed on a candidate subset where that is provably exact."""
        out = np.empty(kid.size, bool)
        slow = np.ones(kid.size, bool)
        if self.fast is not None:
            ok_key, cand, radius, crow = self.fast
            f = np.nonzero(ok_key[kid])[0]
            if f.size:
                kf, sf = kid[f], s0[f]
                cols = cand[kf, sf]
                d = self._candidate_distances(crow, kf, sf, zx[f], zy[f])
                own = d[cols == sf[:, None]]  # s0 is always among its own candidates
                r = length(zx[f] - self.pts.px[kf, sf], zy[f] - self.pts.py[kf, sf])
                with np.errstate(invalid="ignore", divide="ignore"):
                    reach = r + own / (F32(1) - self.larp)
                    reach = reach + reach * F32(1e-4) + self._MARGIN
                exact = reach < radius[kf, sf]
                best = first_argmin(d)
                out[f] = cols[np.arange(f.size), best] == sf
                slow[f] = ~exact
        sl = np.nonzero(slow)[0]
        if sl.size:
            out[sl] = self.nearest(kid[sl], zx[sl], zy[sl]) == s0[sl]
        return out

    def _escapes(self, kid, s0, ct, st):
        """Rays that provably never leave the cell of s0 (its cell is unbounded that way).

        Only for larp = 0 with every point strictly inside its cell, where D_c is the
        Euclidean distance: if every other point k has (p_k - p) . dir < 0 with margin,
        each walk point z = p + t dir (t > 0, off the ideal ray by accumulated rounding
        far below the margin) is strictly nearer to p than to p_k.
        """
        out = np.zeros(kid.size, bool)
        if self.larp != 0 or self.fast_ok is None:
            return out
        P = self.pts
        ok = self.fast_ok[kid]
        if not ok.any():
            return out
        i = np.nonzero(ok)[0]
        k, s = kid[i], s0[i]
        dx = P.px[k].astype(np.float64) - P.px[k, s][:, None]
        dy = P.py[k].astype(np.float64) - P.py[k, s][:, None]
        dot = dx * ct[i, None] + dy * st[i, None]
        dist = np.hypot(dx, dy)
        away = (dot < -1e-3 * dist) & (dist > 0.05)
        me = np.arange(P.px.shape[1])[None, :] == s[:, None]
        out[i] = np.all(away | me | ~P.valid[k], axis=1)
        return out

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
        esc = self._escapes(kid, s0, ct, st)
        if esc.any():
            # all five walks run their 100 steps: only the last (step 0.0125) is kept
            e = np.nonzero(esc)[0]
            scale = F32(0.0125) / d[e]
            vx[e], vy[e] = -(v0x[e] * scale), -(v0y[e] * scale)
            for _ in range(100):
                zx[e] = zx[e] + vx[e]
                zy[e] = zy[e] + vy[e]
            todo[e] = False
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
                walking[w] = self.is_own(kid[idx[w]], s0[idx[w]], zxi[w], zyi[w]) & (count[w] < 100)
            zx[idx], zy[idx] = zxi, zyi
            vx[idx], vy[idx] = vxi, vyi
            step[idx] = step[idx] / F32(2)
            todo[idx] = (count == 100) & (step[idx] >= F32(0.01))
        inx, iny = zx - vx, zy - vy
        outx, outy = zx, zy
        mx, my = (inx + outx) * _HALF, (iny + outy) * _HALF
        for _ in range(5):
            inside = esc | self.is_own(kid, s0, mx, my)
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
        if lc == F32(0):
            # 0 * (1 - rE/ds) is skipped, as GLSL and OSL do: it only matters where d_s is 0/0
            v = F32(1) - rE / lam_p
        elif lc < F32(1):
            v = (F32(1) - lc) * (F32(1) - rE / lam_p) + lc * (F32(1) - rE / ds)
        elif lc < F32(2):
            v = (F32(2) - lc) * (F32(1) - rE / ds) + (lc - F32(1)) * (F32(1) - rE / db)
        else:
            v = F32(1) - rE / db
    cv[sel] = clamp01(v.astype(F32))
    return cv
