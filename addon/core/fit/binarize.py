# SPDX-License-Identifier: GPL-3.0-or-later
"""Exemplar image -> square binary structure at the working size (no bpy).

Steps: luminance (alpha ignored), central square crop, area resampling to ``size`` x
``size`` (the UV square of the fit), then a threshold: a mask is taken as is (> 0.5),
otherwise Otsu's threshold (``auto``) or a given one, followed by a 3 x 3 majority
filter that removes isolated pixels of photo noise. Every refusal is a ``ParamError``
naming the image: unreadable, blank/uniform, or a structure that is all one colour.
"""
from __future__ import annotations

import numpy as np

from ..errors import ParamError

__all__ = ["grey", "square", "resample", "otsu", "binarize", "prepare", "read_exemplar"]

LUMA = np.array([0.2126, 0.7152, 0.0722])
MIN_FRACTION = 0.005   # a structure with less than 0.5 % of either colour is "blank"


def grey(pixels, channels=()) -> np.ndarray:
    """float64 luminance in [0, 1] of ``pixels`` [j, i, c] (integer types scaled by their max)."""
    a = np.asarray(pixels)
    if np.issubdtype(a.dtype, np.integer):
        a = a.astype(np.float64) / float(np.iinfo(a.dtype).max)
    else:
        a = np.nan_to_num(a.astype(np.float64), nan=0.0, posinf=1.0, neginf=0.0)
    if a.ndim == 2:
        return a
    names = [str(c).upper() for c in channels] or ["R", "G", "B", "A"][:a.shape[2]]
    colour = [i for i, n in enumerate(names[:a.shape[2]]) if n not in ("A", "ALPHA")]
    if len(colour) >= 3:
        return a[..., colour[:3]] @ LUMA
    return a[..., colour[0] if colour else 0]


def square(a: np.ndarray) -> np.ndarray:
    """Central square crop (the UV square of the fit)."""
    h, w = a.shape[:2]
    n = min(h, w)
    j0, i0 = (h - n) // 2, (w - n) // 2
    return a[j0:j0 + n, i0:i0 + n]


def resample(a: np.ndarray, size: int) -> np.ndarray:
    """Area-average (down) or nearest (up) resampling of a square image to size x size."""
    n = a.shape[0]
    if n == size:
        return a.astype(np.float64)
    if n > size:
        edges = np.linspace(0, n, size + 1)
        s = np.zeros((n + 1, n + 1))
        s[1:, 1:] = np.cumsum(np.cumsum(a, 0), 1)
        # integral image sampled at fractional edges (bilinear) -> exact box means
        def at(y, x):
            y0 = np.clip(np.floor(y).astype(int), 0, n - 1)
            x0 = np.clip(np.floor(x).astype(int), 0, n - 1)   # s has n + 1 rows: y0 + 1 <= n
            fy, fx = (y - y0)[:, None], (x - x0)[None, :]
            return (s[y0][:, x0] * (1 - fy) * (1 - fx) + s[y0 + 1][:, x0] * fy * (1 - fx)
                    + s[y0][:, x0 + 1] * (1 - fy) * fx + s[y0 + 1][:, x0 + 1] * fy * fx)
        tot = at(edges, edges)
        box = tot[1:, 1:] - tot[:-1, 1:] - tot[1:, :-1] + tot[:-1, :-1]
        return box / (n / size) ** 2
    idx = np.minimum((np.arange(size) * n) // size, n - 1)
    return a[np.ix_(idx, idx)].astype(np.float64)


def otsu(g: np.ndarray) -> float:
    """Otsu's threshold on a 256-bin histogram of values in [0, 1]."""
    hist, edges = np.histogram(g, bins=256, range=(0.0, 1.0))
    p = hist.astype(np.float64) / max(hist.sum(), 1)
    w0 = np.cumsum(p)
    mu = np.cumsum(p * (edges[:-1] + edges[1:]) / 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        between = (mu[-1] * w0 - mu) ** 2 / (w0 * (1 - w0))
    between[~np.isfinite(between)] = -1
    return float(edges[int(np.argmax(between)) + 1])


def _majority(m: np.ndarray) -> np.ndarray:
    """3 x 3 majority vote (edge pixels replicated): removes specks and pin holes."""
    p = np.pad(m.astype(np.int32), 1, mode="edge")
    n = m.shape
    votes = sum(p[dj:dj + n[0], di:di + n[1]] for dj in range(3) for di in range(3))
    return votes >= 5


def binarize(g: np.ndarray, threshold="auto", mask: bool = False, where: str = "<image>"):
    """Boolean structure (white = True) and the threshold used."""
    lo, hi = float(g.min()), float(g.max())
    if not hi - lo > 1e-6:
        raise ParamError(f"the image is uniform (every pixel {lo:.4g}): no structure to fit",
                         file=where)
    if mask:
        t = 0.5 if hi > 0.5 >= lo else (lo + hi) / 2
        b = g > t
    else:
        t = otsu(g) if threshold in (None, "auto") else float(threshold)
        b = _majority(g > t)
    frac = float(b.mean())
    if not MIN_FRACTION <= frac <= 1 - MIN_FRACTION:
        raise ParamError(f"the binarised image is {'white' if frac > 0.5 else 'black'} at "
                         f"{100 * max(frac, 1 - frac):.1f} % (threshold {t:.4g}): blank, no "
                         f"structure to fit", file=where)
    return b, t


def prepare(pixels, size: int, threshold="auto", mask: bool = False, channels=(),
            where: str = "<image>"):
    """(grey at size, binary at size, threshold) of an exemplar's pixels [j, i(, c)]."""
    g = grey(pixels, channels)
    if min(g.shape[:2]) < 8:
        raise ParamError(f"the image is {g.shape[1]}x{g.shape[0]} pixels: too small to fit "
                         f"(8 x 8 at least)", file=where)
    g = resample(square(g), size)
    b, t = binarize(g, threshold, mask, where)
    return g, b, t


def read_exemplar(path):
    """(pixels [j, i, c], channel names) of an image file; ``ParamError`` if unreadable."""
    import os
    from .. import image_io
    path = os.fspath(path)
    if not os.path.isfile(path):
        why = "is a folder" if os.path.isdir(path) else "does not exist"
        raise ParamError(f"cannot read the exemplar: it {why}", file=path)
    try:
        return image_io.read_image(path)
    except Exception as ex:   # noqa: BLE001 - OpenImageIO's errors: one line
        msg = " ".join(str(ex).split())
        raise ParamError(f"cannot read the exemplar as an image ({msg[:200]})", file=path) from None
