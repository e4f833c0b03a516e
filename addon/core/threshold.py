# SPDX-License-Identifier: GPL-3.0-or-later
"""Threshold rules: PPTBF values -> binary masks (uint8 0/255).

Two rules, both driven by the parameter ``threshold`` = the target white fraction:

* ``binary_quantile(values, coverage)`` — the project's rule ("Coverage" in Blender):
  exactly ``round(coverage · N)`` pixels are white (the largest values; ties go to
  the lower buffer index; NaN pixels are black and never counted).
* ``binary_paper(values, t)`` — the authors' generator post-processing, literally
  (spec §1.5): max normalisation, ``w = 255·V/m``, mean-centred piecewise-linear
  remap, 100-bin histogram, the threshold search with its off-by-one bin, ``e > ρ``.
  Everything in float32, running sums in buffer order ``n = j·W + i`` (the arrays
  here are ``[j, i]``, so buffer order is C order).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["binary_quantile", "threshold_for_coverage", "binary_paper", "RULES", "binary_mask"]

RULES = ("quantile", "paper")

_F = np.float32


def _check_coverage(coverage) -> float:
    c = float(coverage)
    if not (0.0 <= c <= 1.0):   # also rejects NaN
        raise ValueError(f"coverage {coverage!r} outside [0, 1]")
    return c


def _white_order(values: np.ndarray, coverage: float):
    """(flat values, indices of the white pixels in rank order)."""
    v = np.asarray(values, dtype=np.float32).ravel()
    c = _check_coverage(coverage)
    n_white = int(math.floor(c * v.size + 0.5))
    valid = np.flatnonzero(~np.isnan(v))
    n_white = min(n_white, valid.size)
    # Stable sort on the negated value: largest first, ties by increasing buffer index.
    order = valid[np.argsort(-v[valid], kind="stable")]
    return v, order[:n_white]


def binary_quantile(values, coverage) -> np.ndarray:
    """uint8 mask (0/255, shape of ``values``) with ``round(coverage·N)`` white pixels.

    The white pixels are those with the largest values; ties are broken by buffer
    (C) order, the lower flat index first; NaN is black (when there are fewer
    non-NaN pixels than requested, all of them are white).
    """
    values = np.asarray(values)
    v, white = _white_order(values, coverage)
    out = np.zeros(v.size, dtype=np.uint8)
    out[white] = 255
    return out.reshape(values.shape)


def threshold_for_coverage(values, coverage) -> float:
    """The value ``t`` of the quantile rule: the smallest value among the white pixels.

    ``values >= t`` gives the mask of ``binary_quantile`` except for pixels tied
    with ``t`` (which the quantile rule splits by index). ``+inf`` when no pixel is
    white.
    """
    v, white = _white_order(values, coverage)
    if white.size == 0:
        return math.inf
    return float(v[white[-1]])


def binary_paper(values, t):
    """The authors' generator thresholding (spec §1.5), literally, in float32.

    Returns ``(binary, info)``: ``binary`` uint8 0/255 of the shape of ``values``;
    ``info`` with ``max_value`` (m), ``avg``, ``lo``, ``hi``, ``count_finite``,
    ``percent`` (1 − t), ``hist_stop_index`` (k), ``ratio``, ``rangea`` (ρ) and
    ``hist`` (the 100 float32 bins).

    The histogram search reads ``h[k]`` — the bin *after* the one that crossed
    ``percent`` (the authors' off-by-one) — and ``h[100]`` (read out of bounds by the
    authors' code) is taken as 0. A constant image gives 0/0 in the remap; such
    NaN remapped values are left out of the histogram and are black, like NaN input.
    """
    values = np.asarray(values)
    shape = values.shape
    V = values.astype(np.float32, copy=False).ravel()
    if V.size == 0:
        raise ValueError("empty image")
    W_H = V.size
    with np.errstate(all="ignore"):
        # 2. running max from V[0] with '>' comparisons: NaN never replaces, a NaN V[0] stays.
        m = V[0] if np.isnan(V[0]) else np.nanmax(V)
        m = _F(m)
        # 3. normalise, then scale by 255 in place.
        w = (V / m).astype(np.float32) * _F(255.0)
        finite = np.isfinite(w)
        wf = w[finite]
        count = int(wf.size)
        # 4. sequential float32 statistics over the finite pixels, in buffer order.
        if count:
            total = np.add.accumulate(wf, dtype=np.float32)[-1]
        else:
            total = _F(0.0)
        avg = _F(total / _F(count)) if count else _F(np.nan)
        init = w[0] if np.isfinite(w[0]) else _F(0.0)
        lo = _F(min(init, wf.min())) if count else init
        hi = _F(max(init, wf.max())) if count else init
        # 5. piecewise-linear remap (mean -> 0.5).
        below = wf < avg
        e_f = np.where(below,
                       ((wf - lo) / (avg - lo)) * _F(0.5),
                       ((wf - avg) / (hi - avg)) * _F(0.5) + _F(0.5)).astype(np.float32)
        e = w.copy()
        e[finite] = e_f
        # 6. 100-bin histogram, h[b] += 1/(W*H) in float32 (all increments are equal, so
        #    each bin is the float32 running sum of its count of increments).
        ok = np.isfinite(e_f)
        bins = np.minimum((e_f[ok] * _F(100.0)).astype(np.int64), 99)
        counts = np.bincount(bins, minlength=100)
        inc = _F(1.0) / _F(W_H)
        steps = np.add.accumulate(np.full(max(int(counts.max()), 1), inc, dtype=np.float32),
                                  dtype=np.float32)
        hist = np.zeros(101, dtype=np.float32)          # hist[100] = 0 (read past the end)
        nz = counts > 0
        hist[:100][nz] = steps[counts[nz] - 1]
        # 7. threshold search (off-by-one h[k] reproduced).
        pct = _F(_F(1.0) - _F(t))
        s = _F(0.0)
        k = 0
        while k < 100 and s < pct:
            s = _F(s + hist[k])
            k += 1
        hk = hist[k]
        ratio = _F(_F(pct - _F(s - hk)) / hk) if hk > 0 else _F(0.0)
        rangea = _F(_F(_F(k - 1) / _F(100.0)) + _F(ratio / _F(100.0)))
        # 8. binary: e > rho, NaN -> 0.
        binary = np.where(e > rangea, 255, 0).astype(np.uint8).reshape(shape)
    info = {
        "max_value": float(m), "count_finite": count, "avg": float(avg), "lo": float(lo),
        "hi": float(hi), "percent": float(pct), "hist_stop_index": int(k),
        "ratio": float(ratio), "rangea": float(rangea), "hist": hist[:100].copy(),
    }
    return binary, info


def binary_mask(values, coverage, rule: str = "quantile") -> np.ndarray:
    """Dispatch on ``rule`` (``"quantile"`` or ``"paper"``); returns the uint8 mask."""
    if rule == "quantile":
        return binary_quantile(values, coverage)
    if rule == "paper":
        return binary_paper(values, coverage)[0]
    raise ValueError(f"unknown threshold rule {rule!r} (expected one of {', '.join(RULES)})")
