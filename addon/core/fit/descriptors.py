# SPDX-License-Identifier: GPL-3.0-or-later
"""Statistics of a binary structure that need no learned weights (no bpy).

A descriptor is one float32 vector: the log radial power spectrum (``RADIAL_BINS``
log-spaced bands of spatial frequency, in cycles per UV unit, from 1.5 to ``f_max``),
the angular power spectrum (``ANGULAR_BINS`` orientations over a half-turn, normalised
to sum 1) and the white fraction (coverage). Frequencies are absolute (cycles over the
UV square), so the descriptors of one structure sampled at different sizes agree on the
bands both sizes resolve: every descriptor is computed up to one fixed ``f_max``.

``distance`` is the *structural distance* of the fit report (docs/fitting.md): RMS of
the log10 radial spectra + L1 of the angular spectra + |coverage difference|.
"""
from __future__ import annotations

import functools

import numpy as np

RADIAL_BINS = 20
ANGULAR_BINS = 12
F_MIN = 1.5
EPS = 1e-9           # floor of the normalised band power (log of a blank band)

__all__ = ["RADIAL_BINS", "ANGULAR_BINS", "describe", "distance", "distances", "SIZE"]


SIZE = RADIAL_BINS + ANGULAR_BINS + 1


@functools.lru_cache(maxsize=8)
def _bands(n: int, f_max: float):
    """Per FFT cell of an n x n image: radial band index (-1 outside) and angular band."""
    k = np.fft.fftfreq(n, 1.0 / n)             # integer frequencies in cycles per UV unit
    fx, fy = np.meshgrid(k, k)
    r = np.hypot(fx, fy)
    edges = np.geomspace(F_MIN, f_max, RADIAL_BINS + 1)
    radial = np.searchsorted(edges, r, side="right") - 1
    radial[(r < F_MIN) | (r >= f_max)] = -1
    theta = np.mod(np.arctan2(fy, fx), np.pi)
    angular = np.minimum((theta / np.pi * ANGULAR_BINS).astype(int), ANGULAR_BINS - 1)
    angular[(r < 2.0) | (r >= f_max)] = -1     # the lowest bands have too few directions
    counts = np.bincount(radial[radial >= 0], minlength=RADIAL_BINS).astype(np.float64)
    return radial.ravel(), angular.ravel(), counts


def describe(mask, f_max: float) -> np.ndarray:
    """Descriptor of a square binary mask (bool or 0/255), row j = v index."""
    m = np.asarray(mask) > 0
    n = m.shape[0]
    if m.ndim != 2 or m.shape[1] != n:
        raise ValueError(f"describe needs a square 2-D mask, got shape {m.shape}")
    if f_max > n / 2:
        raise ValueError(f"f_max {f_max} beyond the Nyquist frequency of a {n}-pixel mask")
    cov = float(m.mean())
    x = m.astype(np.float64) - cov
    p = (np.abs(np.fft.fft2(x)) ** 2).ravel() / float(n) ** 4   # sums to the variance
    radial, angular, counts = _bands(n, float(f_max))
    var = max(cov * (1.0 - cov), 1e-12)
    band = np.bincount(radial[radial >= 0], weights=p[radial >= 0], minlength=RADIAL_BINS)
    # mean power per band relative to the variance: independent of n for a fixed structure
    rad = np.log10(band / np.maximum(counts, 1) / var + EPS)
    ang = np.bincount(angular[angular >= 0], weights=p[angular >= 0], minlength=ANGULAR_BINS)
    total = ang.sum()
    ang = ang / total if total > 0 else np.full(ANGULAR_BINS, 1.0 / ANGULAR_BINS)
    return np.concatenate([rad, ang, [cov]]).astype(np.float32)


def distances(d, many) -> np.ndarray:
    """Structural distance of descriptor ``d`` to each row of ``many`` (..., D)."""
    d = np.asarray(d, dtype=np.float64)
    many = np.asarray(many, dtype=np.float64)
    r = slice(0, RADIAL_BINS)
    a = slice(RADIAL_BINS, RADIAL_BINS + ANGULAR_BINS)
    rad = np.sqrt(np.mean((many[..., r] - d[r]) ** 2, axis=-1))
    ang = np.sum(np.abs(many[..., a] - d[a]), axis=-1)
    cov = np.abs(many[..., -1] - d[-1])
    return rad + ang + cov


def distance(d1, d2) -> float:
    return float(distances(d1, np.asarray(d2)[None])[0])
