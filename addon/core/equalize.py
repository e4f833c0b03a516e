# SPDX-License-Identifier: GPL-3.0-or-later
"""Equalisation curve of a PPTBF structure: raw value -> rank in its value distribution.

The Blender node's ``Equalized`` output is ``E(x)``, the fraction of the structure's area
whose value is *strictly smaller* than ``x`` (so a background of zeros stays 0), and its
``Mask`` output is ``E(x) > 1 - coverage``. A shader cannot sort, so the add-on samples the
distribution with the numpy reference (a ``SAMPLE_SIZE``² render of the UV square at the
pixel centres) and builds a monotone piecewise-linear ``E`` through at most ``MAX_POINTS``
knots (:func:`curve_points`). The node evaluates it exactly (up to float32 rounding) as a
sum of clamped linear ramps, one per segment (:func:`segments`, Map Range nodes; emulated
by :func:`apply`).

Knots, for the ascending sorted sample ``s[0..n-1]`` (NaN dropped):

* a *cut* ``j`` (0 < j < n, ``s[j-1] < s[j]``) is the knot ``(x, j/n)`` with ``x`` the
  float32 midpoint of ``s[j-1]`` and ``s[j]``: every sample below it has ``E <= j/n``,
  every sample above ``E > j/n``. Cuts are spread uniformly in rank;
* the *coverage cut* ``j = n - round(coverage·n)`` gets the ordinate ``1 - coverage``
  (in float32, as the shader computes it): the mask of the sample at that coverage is
  then exactly the quantile rule of :mod:`threshold` (``round(coverage·n)`` largest
  values white), unless the cut falls inside a run of equal values (an *atom*);
* an atom ``a`` (a value repeated in the sample) hit by a cut, or at the minimum or the
  maximum, is a vertical step: knots ``(a, lo/n)`` and ``(a⁺, hi/n)`` with ``lo``/``hi``
  the first index of ``a`` and one past its last, ``a⁺ = a + δ`` with ``δ`` about 1e-6 of
  the value scale (less than half the gap to the next sample; never a denormal, which
  GPUs flush to zero — denormal samples are taken as 0 for the same reason). An atom
  cannot be split, so a coverage that falls inside one gives a white fraction of ``1 - hi/n``;
* the ends: ``(s[0], 0)`` and ``(s[n-1], 1)`` (or the atom steps there). ``E`` is 0
  below the first knot and 1 above the last.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_POINTS", "SAMPLE_SIZE", "curve_points", "segments", "apply", "mask",
           "sample_grid"]

MAX_POINTS = 64     # knots of the piecewise-linear curve
SAMPLE_SIZE = 128   # the distribution sample: SAMPLE_SIZE² pixel centres of the UV square

_F = np.float32


def sample_grid(size: int):
    """(u, v) float32 of the pixel centres ((i + 0.5)/size, (j + 0.5)/size), [j, i]."""
    t = (np.arange(size, dtype=np.float64) + 0.5).astype(_F) / _F(size)
    return np.meshgrid(t, t)


_TINY = _F(np.finfo(np.float32).tiny)     # smallest normal float32
_MIN_STEP = 1e-30                           # step widths stay far from denormals (GPU FTZ)


def _next_up(a: np.float32) -> np.float32:
    return np.nextafter(_F(a), _F(np.inf))


def _step_end(a, nxt, scale):
    """The end ``a⁺`` of the vertical step of an atom at ``a`` (next sample ``nxt``)."""
    a = float(a)
    d = 1e-6 * max(abs(a), scale)
    if nxt is not None:
        d = min(d, (float(nxt) - a) * 0.5)
    d = max(d, _MIN_STEP, abs(a) * 2.0 ** -22)
    x = _F(a + d)
    return x if x > a else _next_up(_F(a))


def _midpoint(lo: np.float32, hi: np.float32) -> np.float32:
    """A float32 ``x`` with ``lo <= x < hi`` (the midpoint when representable)."""
    x = _F((float(lo) + float(hi)) * 0.5)
    if not (lo <= x < hi):
        x = _F(lo)
    return x


def _cut_y(j: int, n: int) -> float:
    return j / n


def curve_points(sample, coverage=None, max_points: int = MAX_POINTS):
    """Knots ``(xs, ys)`` (float32, ``xs`` strictly increasing, ``ys`` non-decreasing,
    ``ys[0] = 0``, ``ys[-1] = 1``) of the equalisation curve of ``sample``.

    ``coverage`` (0..1 or None) adds the coverage cut (see the module docstring).
    A constant or empty sample gives a single step at its value (or at 0).
    """
    if max_points < 4:
        raise ValueError("max_points must be at least 4")
    s = np.asarray(sample, dtype=_F).ravel()
    s = s[~np.isnan(s)]
    s = np.where(np.abs(s) < _TINY, _F(0), s)     # GPUs flush denormals to zero
    s = np.sort(s, kind="stable")
    n = int(s.size)
    if n == 0:
        return np.array([0.0, _step_end(0.0, None, 1.0)], _F), np.array([0.0, 1.0], _F)
    scale = max(abs(float(s[0])), abs(float(s[-1])), 1e-20)
    if s[0] == s[-1]:
        a = s[0]
        return np.array([a, _step_end(a, None, scale)], _F), np.array([0.0, 1.0], _F)

    cov_cut = None
    cov_y = None
    if coverage is not None:
        c = float(coverage)
        if not (0.0 <= c <= 1.0):
            raise ValueError(f"coverage {coverage!r} outside [0, 1]")
        n_white = int(math.floor(c * n + 0.5))
        cov_cut = n - n_white
        cov_y = float(_F(1.0) - _F(c))

    def atom_bounds(j):
        """(lo, hi) of the run of values equal to s[j]."""
        a = s[j]
        return int(np.searchsorted(s, a, "left")), int(np.searchsorted(s, a, "right"))

    def build(n_uniform):
        pts = {}       # x (float32 bits as python float) -> y

        def add(x, y):
            key = float(x)
            pts[key] = max(pts.get(key, -1.0), y)

        def add_atom(lo, hi):
            a = s[lo]
            add(a, _cut_y(lo, n))
            add(_step_end(a, s[hi] if hi < n else None, scale), _cut_y(hi, n))

        # ends
        lo0, hi0 = atom_bounds(0)
        if hi0 - lo0 > 1:
            add_atom(lo0, hi0)
        else:
            add(s[0], 0.0)
        loN, hiN = atom_bounds(n - 1)
        if hiN - loN > 1:
            add_atom(loN, hiN)
        else:
            add(s[-1], 1.0)
        cuts = [int(round(k * n / (n_uniform + 1))) for k in range(1, n_uniform + 1)]
        extra = [] if cov_cut is None else [cov_cut]
        for j in cuts + extra:
            if j <= 0 or j >= n:
                continue
            y = cov_y if (cov_cut is not None and j == cov_cut) else _cut_y(j, n)
            if s[j - 1] < s[j]:
                add(_midpoint(s[j - 1], s[j]), y)
            else:
                lo, hi = atom_bounds(j)
                add_atom(lo, hi)
        xs = np.array(sorted(pts), dtype=np.float64)
        ys = np.array([pts[x] for x in xs], dtype=np.float64)
        return xs, ys

    # The most uniform cuts whose knots (cuts inside atoms merge, atoms add two) fit.
    lo_u, hi_u = 1, max(1, min(n - 1, 8 * max_points))
    best = build(lo_u)
    while lo_u < hi_u:
        mid = (lo_u + hi_u + 1) // 2
        cand = build(mid)
        if cand[0].size <= max_points:
            lo_u, best = mid, cand
        else:
            hi_u = mid - 1
    xs, ys = best
    ys = np.maximum.accumulate(np.clip(ys, 0.0, 1.0))
    return xs.astype(_F), ys.astype(_F)


def segments(xs, ys):
    """The ramps of the curve: float32 array (k, 3) of (x0, x1, dy), x0 < x1.

    ``E(x) = sum(clamp((x - x0)/(x1 - x0), 0, 1) * dy)`` (plus ``ys[0]``, which is 0).
    """
    xs = np.asarray(xs, _F)
    ys = np.asarray(ys, _F)
    out = np.empty((max(xs.size - 1, 0), 3), _F)
    out[:, 0] = xs[:-1]
    out[:, 1] = xs[1:]
    out[:, 2] = ys[1:] - ys[:-1]
    return out


def apply(segs, values):
    """E(values) in float32, as the node computes it.

    Each ramp is a Map Range ``to_min + ((v - x0)/(x1 - x0))·(to_max - to_min)`` with
    ``to_min = 0, to_max = dy``, then clamped to [0, dy] (vector Maximum, Minimum); three
    ramps per vector node, summed by vector additions in order and finally by a dot
    product with (1, 1, 1) (``(x + y) + z``).
    """
    v = np.asarray(values, _F)
    segs = np.asarray(segs, _F)
    k = segs.shape[0]
    pad = (-k) % 3
    if pad:
        segs = np.concatenate([segs, np.tile(np.array([[0.0, 1.0, 0.0]], _F), (pad, 1))])
    acc = None
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        for g in range(0, segs.shape[0], 3):
            lanes = []
            for x0, x1, dy in segs[g:g + 3]:
                f = (v - x0) / (x1 - x0)
                r = _F(0) + f * (dy - _F(0))
                r = np.clip(r, min(_F(0), dy), max(_F(0), dy)).astype(_F)
                lanes.append(r)
            lanes = np.stack(lanes)
            acc = lanes if acc is None else (acc + lanes).astype(_F)
    if acc is None:
        return np.zeros_like(v)
    return ((acc[0] + acc[1]).astype(_F) + acc[2]).astype(_F)


def mask(equalized, coverage):
    """Mask output: 1.0 where ``equalized > 1 - coverage`` (float32), else 0.0."""
    e = np.asarray(equalized, _F)
    return np.where(e > _F(1.0) - _F(coverage), _F(1), _F(0))
