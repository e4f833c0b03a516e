"""The PPTBF in numpy: the project's executable specification.

It computes, in float32, the function of the authors' GPU kernel as specified in
docs of the model (spec sections cited inline). Vectorised over pixels; the
point process and the cellular-window walks depend only on the pavement cell,
so they run once per distinct cell (key) and are gathered per pixel.
"""
from __future__ import annotations

import numpy as np

from . import cells as cells_mod, periodic, pointprocess, prng, tilings
from .cellular import cellular_value
from .kernel_params import KernelParams, tiling_info, to_kernel
from .mathf import F32, PI_F, cell_distance, clamp01, first_argmin, window_norm

CHUNK = 16384          # pixels per evaluation chunk (bounds memory for big bakes)
MAX_NEIGHBOURS = 18    # npp = min(nc, 18) (spec §4.7)
MAX_KERNELS = 20       # the kernel's arrays hold 20 feature kernels (spec §9.8)
_HALF = F32(0.5)


def _tables(tables):
    if tables is None:
        from .tables import project_tables
        tables = project_tables()
    return np.ascontiguousarray(tables.perm, dtype=np.int32), np.ascontiguousarray(tables.noise, dtype=F32)


# --- §2.5 value noise, §3 domain transform ---------------------------------------------------------

def _cnoise2d(perm, noise, x, y, wrap=None):
    """Value noise (spec §2.5); ``wrap = (L, ox, oy)``: lattice indices taken mod L (periodic mode)."""
    fx = np.floor(x)
    fy = np.floor(y)
    i = fx.astype(np.int32)
    j = fy.astype(np.int32)
    x = x - i.astype(F32)
    y = y - j.astype(F32)
    tx = (x * x) * (F32(3) - F32(2) * x)
    ty = (y * y) * (F32(3) - F32(2) * y)
    p0 = np.int32(5) * perm[0]

    def inoise(a, b):
        return noise[(prng.phi(perm, a) + np.int32(3) * prng.phi(perm, b) + p0) & 1023]

    def mix(p, q, w):  # llvmpipe evaluates mix as p + w (q - p) (spec §2.5)
        return p + w * (q - p)

    if wrap is None:
        i0, i1, j0, j1 = i, i + 1, j, j + 1
    else:
        L, ox, oy = wrap
        i0, i1 = (periodic.wrap(k, L, ox).astype(np.int32) for k in (i, i.astype(np.int64) + 1))
        j0, j1 = (periodic.wrap(k, L, oy).astype(np.int32) for k in (j, j.astype(np.int64) + 1))
    a0 = mix(inoise(i0, j0), inoise(i0, j1), ty)
    a1 = mix(inoise(i1, j0), inoise(i1, j1), ty)
    return mix(a0, a1, tx)


def transform(kp: KernelParams, perm, noise, u, v, zoom, shift, period=None):
    """(u, v) -> domain point q (spec §3): shift, turbulence, rotation, x-rescale, zoom, +100."""
    zoom = F32(zoom)
    x0 = u + F32(shift[0])
    y0 = v + F32(shift[1])
    amp = kp.turb_a
    X, Y = x0, y0
    for m, k in enumerate((F32(0.5), None, F32(2), F32(4))):
        nx = (kp.turb_f * x0) * zoom
        ny = (kp.turb_f * y0) * zoom
        if k is not None:
            nx, ny = nx * k, ny * k
        if m > 0:
            amp = amp * kp.turb_g
        wx, wy = (None, None) if period is None else (period.noise_wrap(m) or (None, None))
        X = X + amp * _cnoise2d(perm, noise, nx + F32(2), ny, wx)
        Y = Y + amp * _cnoise2d(perm, noise, nx, ny + F32(5), wy)
    ca = np.cos(-kp.alpha)
    sa = np.sin(-kp.alpha)
    x = F32(100) + ((X * ca + Y * sa) / kp.rescale_x) * zoom
    y = F32(100) + ((-X) * sa + Y * ca) * zoom
    return x.astype(F32), y.astype(F32)


# --- per-point draws (§5.1, §6.1) ----------------------------------------------------------------

def _window_draws(perm, px, py):
    U = prng.to_u32_bits
    state = prng.seeding(perm, U(px * F32(12) + F32(7)), U(py * F32(12) + F32(1)))
    state, (d1, d2) = prng.draws(state, 2)
    return state, d1, d2


class _PointData:
    """Per-key, per-point quantities that do not depend on the pixel."""

    def __init__(self, kp: KernelParams, perm, pts, need_features: bool):
        _, d1, d2 = _window_draws(perm, *pts.seed_positions())
        self.rho = _HALF * d1 + _HALF
        span = F32(kp.jmax - kp.jmin)
        self.J = np.int32(kp.jmin) + np.trunc(span * (_HALF * d2 + _HALF)).astype(np.int32)
        self.J = np.where(pts.valid, self.J, 0)
        self.jcap = int(min(max(int(self.J.max(initial=0)), 0), MAX_KERNELS))
        self.kernels = None
        if need_features and self.jcap > 0:
            self.kernels = self._feature_draws(kp, perm, pts, self.jcap)

    @staticmethod
    def _feature_draws(kp, perm, pts, jcap):
        U = prng.to_u32_bits
        spx, spy = pts.seed_positions()
        state = prng.seeding(perm, U(spx * F32(15) + F32(2)), U(spy * F32(15) + F32(5)))
        shape = pts.px.shape + (jcap,)
        a, pr, lx, ly, cg, sg, b = (np.zeros(shape, F32) for _ in range(7))
        wc = kp.correlation
        one_wc = F32(1) - wc
        for i in range(jcap):
            state, d = prng.draws(state, 6)
            a[..., i] = d[0]
            pr[..., i] = d[1] * _HALF + _HALF
            lxi = pts.cx + (d[2] * F32(0.99)) * pts.hx
            lyi = pts.cy + (d[3] * F32(0.99)) * pts.hy
            lx[..., i] = wc * pts.px + one_wc * lxi
            ly[..., i] = wc * pts.py + one_wc * lyi
            gamma = kp.orientation * d[4]
            cg[..., i] = np.cos(-gamma)
            sg[..., i] = np.sin(-gamma)
            b[..., i] = kp.sigcos * (F32(1) + ((d[5] + F32(1)) / F32(2)) * kp.sigcosvar)
        return a, pr, lx, ly, cg, sg, b


# --- main evaluation ------------------------------------------------------------------------------

def _footprint(kp: KernelParams):
    F = F32([1.5, 1.0, 1.0, 1.0][kp.window_shape]) if 0 <= kp.window_shape <= 3 else F32(1.0)
    return F * F32(0.4) if kp.tiling >= 10 else F


def _classical_window(kp, F, rN):
    with np.errstate(divide="ignore", invalid="ignore"):
        if kp.window_shape in (0, 1):
            e = np.exp(F32(-2) * F)
            G = (np.exp(F32(-2) * rN) - e) / (F32(1) - e)
        elif kp.window_shape == 3:
            G = np.where(rN > F, F32(0), F32(1))
        else:
            G = F32(1) - rN / F
    return clamp01(G.astype(F32))


def _evaluate_chunk(kp: KernelParams, perm, noise, u, v, zoom, shift, period=None, cells=False):
    qx, qy = transform(kp, perm, noise, u, v, zoom, shift, period)
    tinfo = tiling_info(kp.tiling)
    base, N = tinfo[0], tinfo[3]
    a, b, sx, sy = tilings.cell_class(base, N, qx, qy)
    key = ((a + (1 << 23)) << 40) | ((b + (1 << 23)) << 16) | (sx << 8) | sy
    _, first, kid = np.unique(key, return_index=True, return_inverse=True)
    kid = kid.reshape(-1).astype(np.intp)
    pts = pointprocess.build(perm, tinfo, kp.jitter, a[first], b[first], sx[first], sy[first], period)
    bomb = kp.bomb
    need_features = bomb in (1, 2, 3, 4)
    pdata = _PointData(kp, perm, pts, need_features)
    n = pts.px.shape[1]
    nc = pts.valid.sum(axis=1)[kid]
    npp = np.minimum(nc, MAX_NEIGHBOURS)

    # §4.7 neighbour order by D_c with the window norm
    G = lambda arr: arr[kid]  # noqa: E731
    d = cell_distance(qx[:, None], qy[:, None], G(pts.px), G(pts.py), G(pts.cx), G(pts.cy),
                      G(pts.hx), G(pts.hy), kp.window_norm, kp.larp)
    d = np.where(G(pts.valid), d, np.inf).astype(F32)
    d_all = d.copy() if cells else None   # the ordering below overwrites d
    rmax = int(npp.max())
    order = np.zeros((qx.size, rmax), np.intp)
    rows = np.arange(qx.size)
    for r in range(rmax):
        mu = first_argmin(d)
        order[:, r] = mu
        d[rows, mu] = F32(100000)

    F = _footprint(kp)
    omega = kp.blend
    one_omega = F32(1) - omega
    vv = np.zeros(qx.size, F32)
    wsum = np.zeros(qx.size, F32)
    pr_max = np.full(qx.size, F32(-1))
    m_max = np.full(qx.size, F32(-100))
    s0 = order[:, 0]
    rho0 = pdata.rho[kid, s0]
    random = np.where(rho0 > 0, rho0, F32(0)).astype(F32)

    # cellular window (nearest cell only); skipped where it cannot change the value:
    # bomb 3/4 ignore window weights, omega = 0 multiplies it by 0 (§6.5 notes a, b)
    coeff1_0 = None
    if omega != 0 and bomb not in (3, 4):
        cv = cellular_value(pts, kid, s0, rho0, qx, qy, kp)
        sw = kp.sigwcell
        with np.errstate(invalid="ignore", divide="ignore"):
            e1 = np.exp(F32(-1) * sw)
            coeff1_0 = (omega * (np.exp((cv - F32(1)) * sw) - e1)) / (F32(1) - e1)

    pf = kp.feature_norm
    pow2eta = np.power(F32(2), kp.aniso)
    stripe = PI_F * F32(kp.freq)
    expo = F32(1) / (F32(0.0001) + kp.thickness)
    kappa = kp.curvature
    cphi, sphi = np.cos(kp.phase), np.sin(kp.phase)
    bomb2_div = F32(max(kp.jmax // 2, 1))

    for r in range(rmax):
        live = r < npp
        sr = order[:, r]
        flat = kid * n + sr
        px = pts.px.reshape(-1)[flat]
        py = pts.py.reshape(-1)[flat]
        dx, dy = qx - px, qy - py
        rN = window_norm(dx, dy, kp.window_norm)
        W = one_omega * _classical_window(kp, F, rN)
        if r == 0 and coeff1_0 is not None:
            W = coeff1_0 + W
        W = np.where(live, W, F32(0)).astype(F32)
        wsum = np.where(live, wsum + W, wsum)

        if bomb in (0, 5) or not need_features:
            # feat = 1 for bomb 0 (no phase) and 5 (phase applies); other codes: 1 iff J_r > 0
            if bomb == 0:
                feat = np.ones_like(W)
            else:
                f0 = F32(1) if bomb == 5 else np.where(pdata.J.reshape(-1)[flat] > 0, F32(1), F32(0))
                f0 = np.broadcast_to(f0, W.shape).astype(F32)
                feat = (f0 * cphi) * cphi + ((F32(1) - f0) * sphi) * sphi
            vv = np.where(live, vv + W * feat, vv)
            continue

        J = pdata.J.reshape(-1)[flat]
        if bomb in (1, 2):
            # W_r = 0 contributes W_r * feat_r = 0: evaluate kernels only where the window is non-zero
            sel = np.nonzero(live & (W != 0) & (J > 0))[0]
        else:
            sel = np.nonzero(live & (J > 0))[0]
        feat = np.zeros(qx.size, F32)
        done = np.zeros(qx.size, bool)
        done[sel] = True
        if sel.size:
            fs = flat[sel]
            ka, kpr, klx, kly, kcg, ksg, kb = (arr.reshape(-1, arr.shape[-1])[fs] for arr in pdata.kernels)
            hx = pts.hx.reshape(-1)[fs][:, None]
            hy = pts.hy.reshape(-1)[fs][:, None]
            ddx = (qx[sel][:, None] - klx) / hx
            ddy = (qy[sel][:, None] - kly) / hy
            xi_x = ddx * kcg + ddy * ksg
            xi_y = ((-ddx) * ksg + ddy * kcg) / pow2eta
            df = window_norm(xi_x, xi_y, pf)
            s = _HALF + _HALF * np.cos(stripe * np.sqrt(((xi_x * xi_x) * kappa) * kappa + xi_y * xi_y))
            s = np.power(s, expo)
            with np.errstate(divide="ignore", invalid="ignore"):
                dd = df / (F / kb)
            w = F32(1) - dd
            w = np.where(w < 0, F32(0), w)
            ed = np.exp(-dd)
            Jsel = J[sel]
            fsel = np.zeros(sel.size, F32)
            prm = pr_max[sel]
            mm = m_max[sel]
            vsel = vv[sel]
            for i in range(ka.shape[1]):
                act = i < Jsel
                if bomb == 1:
                    A = np.where(ka[:, i] < 0, F32(-0.25) + F32(0.75) * ka[:, i], F32(0.25) + F32(0.75) * ka[:, i])
                    fsel = np.where(act, fsel + (s[:, i] * A) * ed[:, i], fsel)
                elif bomb == 2:
                    fsel = np.where(act, fsel + s[:, i] * ed[:, i], fsel)
                elif bomb == 3:
                    win = act & (prm < kpr[:, i]) & (w[:, i] > 0) & (s[:, i] > _HALF)
                    prm = np.where(win, kpr[:, i], prm)
                    vsel = np.where(win, (F32(2) * (s[:, i] - _HALF)) * ed[:, i], vsel)
                else:
                    mi = s[:, i] * ed[:, i]
                    win = act & (mm < mi)
                    vsel = np.where(win, mi, vsel)
                    mm = np.where(win, mi, mm)
            if bomb == 1:
                fsel = _HALF * fsel + _HALF
            elif bomb == 2:
                fsel = fsel / bomb2_div
            if bomb in (3, 4):
                pr_max[sel], m_max[sel], vv[sel] = prm, mm, vsel
            feat[sel] = (fsel * cphi) * cphi + ((F32(1) - fsel) * sphi) * sphi
        if bomb in (1, 2):
            # cells without kernels still get the per-cell normalisation and phase of feat = 0
            rest = live & ~done
            if rest.any():
                f0 = F32(0.5) if bomb == 1 else F32(0)
                feat[rest] = (f0 * cphi) * cphi + ((F32(1) - f0) * sphi) * sphi
            vv = np.where(live, vv + W * feat, vv)

    if bomb not in (3, 4) and kp.window_shape == 0:
        with np.errstate(invalid="ignore", divide="ignore"):
            vv = np.where(wsum > 0, vv / wsum, vv)
    # NaN (0/0 of a degenerate cell, spec §9.5) -> 0: llvmpipe compiles the final clamp to a max
    # that drops NaN, so GLSL and OSL give 0 there; finite values are untouched (-0 stays -0)
    vv = np.where((vv < 0) | np.isnan(vv), F32(0), vv).astype(F32)
    if cells:
        return vv, random, cells_mod.cell_channels(kp, qx, qy, pts, kid, s0, d_all, zoom, shift)
    return vv, random


def evaluate(params, u, v, zoom, tables=None, shift=(10.0, 10.0), period=None, cells=False):
    """PPTBF and per-cell random value at normalised coordinates (u, v) (float32 arrays).

    ``cells``: also return the per-cell channels (``cells.py``), ``(value, random, ch)``
    with ``ch`` float32 ``(6,) + shape`` in ``evaluators.CELL_CHANNELS`` order.

    ``period``: None (the reference, bit for bit), or a ``periodic.Period`` (or a
    ``(px, py)`` pair of domain-lattice periods): every hash input is wrapped onto the
    canonical copy of its cell, the geometry is not, so the result is continuous and
    periodic in the domain (see ``periodic.py``; ``periodic.uv_period`` gives the
    period that makes the UV square tile).
    """
    kp = params if isinstance(params, KernelParams) else to_kernel(params)
    if period is not None:
        period = periodic.Period.of(period)
    perm, noise = _tables(tables)
    u = np.asarray(u, dtype=F32)
    v = np.asarray(v, dtype=F32)
    shape = np.broadcast(u, v).shape
    uf = np.broadcast_to(u, shape).reshape(-1)
    vf = np.broadcast_to(v, shape).reshape(-1)
    out_v = np.empty(uf.size, F32)
    out_r = np.empty(uf.size, F32)
    if cells:
        out_c = np.empty((6, uf.size), F32)
        for start in range(0, uf.size, CHUNK):
            sl = slice(start, start + CHUNK)
            out_v[sl], out_r[sl], out_c[:, sl] = _evaluate_chunk(kp, perm, noise, uf[sl], vf[sl],
                                                                 zoom, shift, period, True)
        return out_v.reshape(shape), out_r.reshape(shape), out_c.reshape((6,) + shape)
    for start in range(0, uf.size, CHUNK):
        sl = slice(start, start + CHUNK)
        out_v[sl], out_r[sl] = _evaluate_chunk(kp, perm, noise, uf[sl], vf[sl], zoom, shift, period)
    return out_v.reshape(shape), out_r.reshape(shape)


def domain_zoom(params, size: int, domain: str = "uv") -> np.float32:
    """zoom = W / R ("paper": pattern depends on the image size) or 400 / R ("uv": fixed on UV)."""
    R = to_kernel(params).resolution if not isinstance(params, KernelParams) else params.resolution
    if domain == "paper":
        return F32(size) / F32(R)
    if domain == "uv":
        return F32(400) / F32(R)
    raise ValueError(f"unknown domain {domain!r} (expected 'uv' or 'paper')")


def pixel_grid(size: int):
    """(u, v) of pixel (i, j) = (i/size, j/size): no half-pixel offset, row j = v index."""
    t = np.arange(size, dtype=F32) / F32(size)
    return np.meshgrid(t, t)


def render(params, size: int, domain: str = "uv", tables=None, shift=(10.0, 10.0)) -> dict:
    """(size, size) float32 maps 'pptbf' and 'random'; row j, column i = value at (i/size, j/size)."""
    u, v = pixel_grid(size)
    value, random = evaluate(params, u, v, domain_zoom(params, size, domain), tables, shift)
    return {"pptbf": value, "random": random}
