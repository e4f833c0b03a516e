"""float32 helpers shared by the evaluator stages (spec §4.6, §5.3, §5.4.1, §9.5)."""
from __future__ import annotations

import numpy as np

F32 = np.float32
PI_F = F32(np.pi)
TWO_PI_F = PI_F * F32(2)
_HALF_PI = F32(np.pi / 2)
_QUARTER_PI_M1 = F32(np.pi / 4 - 1)
_C1 = F32(0.08132463)
_C2 = F32(-0.02363318)


def acos_mesa(x):
    """GLSL acos as Mesa computes it (spec §5.4.1): a fixed polynomial, not arccos."""
    ax = np.abs(x)
    t = _C1 + ax * _C2
    t = _QUARTER_PI_M1 + ax * t
    t = _HALF_PI + ax * t
    r = _HALF_PI - np.sqrt(F32(1) - ax) * t
    return _HALF_PI - np.sign(x).astype(F32) * r


def clamp11(x):
    """clamp(x, -1, 1) keeping NaN (explicit comparisons, spec §9.5)."""
    x = np.where(x < F32(-1), F32(-1), x)
    return np.where(x > F32(1), F32(1), x)


def clamp01(x):
    """if x < 0: 0, else if x > 1: 1 (NaN passes through)."""
    x = np.where(x < F32(0), F32(0), x)
    return np.where(x > F32(1), F32(1), x)


def length(x, y):
    return np.sqrt(x * x + y * y)


def fmax_kernel(a, b):
    """The kernel's max(a, b) = a if a > b else b."""
    return np.where(a > b, a, b)


def pnorm(dx, dy, p):
    """(|dx|^p + |dy|^p)^(1/p) (pure power norm)."""
    return np.power(np.power(np.abs(dx), p) + np.power(np.abs(dy), p), F32(1) / p)


def window_norm(dx, dy, p):
    """Norm of spec §5.3: Lp, blended towards L-infinity for p > 2."""
    n = pnorm(dx, dy, p)
    if p > F32(2):
        w = p - F32(2)
        n = w * fmax_kernel(np.abs(dx), np.abs(dy)) + (F32(1) - w) * n
    return n


def cell_distance(x1, y1, px, py, cx, cy, hx, hy, p, larp, euclid=False):
    """Cell-aware distance D_c of spec §4.6 (pure Lp part, plus larp * rectangle-relative term)."""
    dx = x1 - px
    dy = y1 - py
    with np.errstate(divide="ignore", invalid="ignore"):
        ex = np.where(dx < 0, (-dx) / ((px - cx) + hx), dx / ((cx + hx) - px))
        ey = np.where(dy < 0, (-dy) / ((py - cy) + hy), dy / ((cy + hy) - py))
        lp = length(dx, dy) if euclid else pnorm(dx, dy, p)
        # 0 * inf = NaN for a point on its cell border, as on the GPU (spec §9.5)
        return (F32(1) - larp) * lp + larp * fmax_kernel(ex, ey)


def first_argmin(d):
    """Index chosen by the kernel's scan: start at 0, replace only if strictly smaller.

    NaN never wins except as the initial candidate; ties go to the lowest index.
    """
    d2 = d.copy()
    tail = d2[:, 1:]
    tail[np.isnan(tail)] = np.inf
    idx = np.argmin(d2, axis=1)
    return np.where(np.isnan(d[:, 0]), 0, idx)
