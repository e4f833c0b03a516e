"""Per-cell outputs of the PPTBF (issue 12; the definition: docs/cells.md).

Six float32 channels, in ``evaluators.CELL_CHANNELS`` order, of the cell sigma0 whose
window seed gives the Random output (the nearest point by D_c with the window norm):

* ``cell_id``: ``(Ux & 4095) + 4096 (Uy & 4095)`` of sigma0's two window-seed arguments;
* ``cell_position``: sigma0's seed position taken back through the domain transform;
* ``cell_uv``: ``0.5 + (q - p) / L``, ``L = 2 max(h_x, h_y)`` of sigma0's rectangle;
* ``edge_distance``: the first-order distance to the nearest bisector ``D_k = D_0`` over
  every other valid point, in Cell UV units (exact for p_w = 2, lambda = 0).

All arithmetic float32 in the order of docs/cells.md, which GLSL and OSL follow too.
The evaluator calls ``cell_channels`` only when cells are asked for.
"""
from __future__ import annotations

import numpy as np

from . import prng

F32 = np.float32
_MASK = np.int64(4095)


def cell_id(hpx, hpy):
    """Integer id (< 2^24, exact in float32) from sigma0's seed position."""
    U = prng.to_u32_bits
    ux = U(hpx * F32(12) + F32(7)).astype(np.int64) & _MASK
    uy = U(hpy * F32(12) + F32(1)).astype(np.int64) & _MASK
    return (ux + np.int64(4096) * uy).astype(F32)


def cell_position(kp, hpx, hpy, zoom, shift):
    """sigma0's seed position in (u, v) space: the inverse of spec §3.3 (no turbulence)."""
    zoom = F32(zoom)
    ca = np.cos(-kp.alpha)
    sa = np.sin(-kp.alpha)
    x1 = ((hpx - F32(100)) / zoom) * kp.rescale_x
    y1 = (hpy - F32(100)) / zoom
    X = x1 * ca - y1 * sa
    Y = x1 * sa + y1 * ca
    return (X - F32(shift[0])).astype(F32), (Y - F32(shift[1])).astype(F32)


def _grad_lp(dx, dy, p):
    """Gradient of (|dx|^p + |dy|^p)^(1/p); 0 at the point and for a zero component."""
    ax, ay = np.abs(dx), np.abs(dy)
    lp = np.power(np.power(ax, p) + np.power(ay, p), F32(1) / p)
    pm1 = p - F32(1)
    pos = lp > 0
    safe = np.where(pos, lp, F32(1))
    gx = np.where(pos & (dx != 0), np.sign(dx).astype(F32) * np.power(ax / safe, pm1), F32(0))
    gy = np.where(pos & (dy != 0), np.sign(dy).astype(F32) * np.power(ay / safe, pm1), F32(0))
    return gx, gy


def _grad_m(dx, dy, px, py, cx, cy, hx, hy):
    """Gradient of the rectangle-relative term max(e_x, e_y) of spec §4.6."""
    ex = np.where(dx < 0, (-dx) / ((px - cx) + hx), dx / ((cx + hx) - px))
    ey = np.where(dy < 0, (-dy) / ((py - cy) + hy), dy / ((cy + hy) - py))
    dex = np.where(dx < 0, F32(-1) / ((px - cx) + hx), F32(1) / ((cx + hx) - px))
    dey = np.where(dy < 0, F32(-1) / ((py - cy) + hy), F32(1) / ((cy + hy) - py))
    xwins = ex >= ey
    return np.where(xwins, dex, F32(0)), np.where(xwins, F32(0), dey)


def _grad_d(kp, dx, dy, px, py, cx, cy, hx, hy):
    """(1 - lambda) grad Lp + lambda grad M (0 * inf stays NaN, as in D_c itself)."""
    lam = kp.larp
    one_lam = F32(1) - lam
    lx, ly = _grad_lp(dx, dy, kp.window_norm)
    mx, my = _grad_m(dx, dy, px, py, cx, cy, hx, hy)
    return one_lam * lx + lam * mx, one_lam * ly + lam * my


def edge_distance(kp, qx, qy, P, s0, D, L):
    """min over valid k != sigma0 of the first-order distance to D_k = D_0, over L.

    ``P``: per-pixel point arrays (px, py, cx, cy, hx, hy, valid), each (npix, n);
    ``D``: D_c of every point (inf where invalid), before the ordering overwrote it.
    """
    px, py, cx, cy, hx, hy, valid = P
    rows = np.arange(qx.size)
    q_x, q_y = qx[:, None], qy[:, None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        gx, gy = _grad_d(kp, q_x - px, q_y - py, px, py, cx, cy, hx, hy)
        d0 = D[rows, s0][:, None]
        g0x = gx[rows, s0][:, None]
        g0y = gy[rows, s0][:, None]
        kx = F32(2) * (D * gx - d0 * g0x)
        ky = F32(2) * (D * gy - d0 * g0y)
        nk = np.sqrt(kx * kx + ky * ky)
        t = (D * D - d0 * d0) / nk
        other = valid.copy()
        other[rows, s0] = False
        # n_k > 0 (NaN fails it too) and a finite-or-inf t: a NaN t is skipped like n_k = 0
        ok = other & (nk > 0) & ~np.isnan(t)
        t = np.where(ok, t, F32(np.inf)).min(axis=1, initial=F32(np.inf))
        t = np.where(np.isfinite(t), np.where(t < 0, F32(0), t), F32(0))
        return (t / L).astype(F32)


def cell_channels(kp, qx, qy, pts, kid, s0, D, zoom, shift):
    """The six channels ``(6, npix)`` for pixels at domain points (qx, qy).

    ``pts``: the chunk's ``pointprocess.Points`` (K, n), ``kid``: pixel -> key row,
    ``s0``: sigma0's slot per pixel, ``D``: (npix, n) D_c values (see ``edge_distance``).
    """
    flat = kid * pts.px.shape[1] + s0
    hpx, hpy = (a.reshape(-1)[flat] for a in pts.seed_positions())
    G = lambda arr: arr[kid]  # noqa: E731
    P = tuple(G(a) for a in pts.arrays()) + (G(pts.valid),)
    px0, py0, hx0, hy0 = (a.reshape(-1)[flat] for a in (pts.px, pts.py, pts.hx, pts.hy))
    L = F32(2) * np.maximum(hx0, hy0)
    out = np.empty((6, qx.size), F32)
    out[0] = cell_id(hpx, hpy)
    out[1], out[2] = cell_position(kp, hpx, hpy, zoom, shift)
    with np.errstate(divide="ignore", invalid="ignore"):
        out[3] = F32(0.5) + (qx - px0) / L
        out[4] = F32(0.5) + (qy - py0) / L
    out[5] = edge_distance(kp, qx, qy, P, s0, D, L)
    return out
