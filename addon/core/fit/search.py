# SPDX-License-Identifier: GPL-3.0-or-later
"""Retrieval of database candidates and CMA-ES refinement of their continuous parameters.

The objective of both stages is the structural distance (``descriptors.distance``)
between the exemplar's binary structure and the candidate's, rendered in the uv domain
and thresholded to the exemplar's white fraction (quantile rule), at the refinement size.
The discrete parameters (tiling, window shape, feature mode, kernel counts, stripe
frequency) stay those of the retrieved entry; CMA-ES moves the continuous ones (and
the resolution, rounded) inside boxes mapped to [0, 1] (log scale where the parameter
acts multiplicatively).
"""
from __future__ import annotations

import math
import time

import numpy as np

from .. import schema
from ..evaluator import domain_zoom
from ..threshold import binary_quantile
from . import descriptors

__all__ = ["FitCancelled", "render_mask", "describe_params", "retrieve", "Refiner", "SPACE"]


class FitCancelled(Exception):
    """The caller's cancel flag was set."""


# name, low, high, log scale; which are active depends on the feature mode (``space``)
WINDOW = (("resolution", 8.0, 600.0, True), ("rotation", 0.0, 1.0, False),
          ("aspect_ratio", 0.2, 5.0, True), ("jittering", 0.0, 1.0, False),
          ("turbulence_amplitude", 0.0, 0.25, False), ("turbulence_gain", 0.0, 1.0, False),
          ("turbulence_frequency", 0.0, 4.0, False), ("window_arity", 2.0, 10.0, False),
          ("window_larp", 0.0, 1.0, False), ("window_norm", 1.0, 3.0, False),
          ("window_smoothness", 0.0, 2.0, False), ("window_blend", 0.0, 1.0, False),
          ("window_sigwcell", 0.01, 4.0, True))
FEATURE = (("feature_norm", 1.0, 3.0, False), ("feature_correlation", 0.0, 1.0, False),
           ("feature_aniso", 0.0, 5.0, False), ("feature_sigcos", 0.1, 10.0, True),
           ("feature_sigcosvar", 0.0, 1.0, False), ("feature_phase", 0.0, 1.0, False),
           ("feature_thickness", 0.01, 1.0, False), ("feature_curvature", 0.0, 1.0, False),
           ("feature_orientation", 0.0, 0.5, False))
SPACE = WINDOW + FEATURE


def space(params: dict) -> tuple:
    """The refined dimensions: the feature kernel's only where there are kernels."""
    return WINDOW if params["feature_bombing"] == 0 else SPACE


def render_mask(params, size, coverage, cls, shift=(10.0, 10.0), domain="uv"):
    """Boolean structure of ``params`` at ``size`` (row j = v index), white fraction ``coverage``."""
    ev = cls(params, domain_zoom(params, size, domain), None, None, shift)
    try:
        with np.errstate(all="ignore"):
            value = ev.grid(size, 0, size)[0]
    finally:
        ev.close()
    return binary_quantile(value, coverage) > 0


def describe_params(params, size, coverage, cls, shift=(10.0, 10.0), domain="uv"):
    return descriptors.describe(render_mask(params, size, coverage, cls, shift, domain), size / 2)


def retrieve(db, target, coverage, k=6):
    """Indices of the ``k`` nearest entries, at most one per discrete combination."""
    d = descriptors.distances(target, db.at_coverage(coverage))
    picked, seen = [], set()
    for i in np.argsort(d, kind="stable"):
        key = db.discrete(int(i))
        if key in seen:
            continue
        seen.add(key)
        picked.append((int(i), float(d[i])))
        if len(picked) == k:
            break
    return picked


def _encode(params, dims):
    x = []
    for name, lo, hi, log in dims:
        v = float(params[name])
        if name == "rotation":
            v = v % 1.0                         # a half-turn leaves the structure's spectra alike
        if log:
            v = (math.log(max(v, lo)) - math.log(lo)) / (math.log(hi) - math.log(lo))
        else:
            v = (v - lo) / (hi - lo)
        x.append(min(max(v, 0.0), 1.0))
    return np.array(x)


def _decode(x, base, dims):
    p = dict(base)
    for xi, (name, lo, hi, log) in zip(np.clip(x, 0.0, 1.0), dims):
        v = math.exp(math.log(lo) + xi * (math.log(hi) - math.log(lo))) if log else lo + xi * (hi - lo)
        p[name] = int(round(v)) if schema.BY_NAME[name].is_integer else float(v)
    return schema.validate(p, "<fit candidate>")


class Refiner:
    """Objective evaluations against one target, with a deadline and a cancel flag."""

    def __init__(self, target, size, coverage, cls, deadline, cancel=None, progress=None,
                 max_evals=None):
        self.target, self.size, self.coverage, self.cls = target, size, coverage, cls
        self.deadline, self.cancel, self.progress = deadline, cancel, progress
        self.max_evals = max_evals
        self.evaluations = 0
        self.best = (math.inf, None)
        self.slowest = 0.0        # the longest render so far (s)

    def out_of(self, until=None) -> bool:
        """Out of evaluations, or the next render (as slow as the slowest so far) would end
        past ``until`` (default the deadline): the budget is kept, not overrun by one render."""
        if self.max_evals is not None and self.evaluations >= self.max_evals:
            return True
        return time.monotonic() + self.slowest >= (self.deadline if until is None else until)

    def score(self, params) -> float:
        if self.cancel is not None and self.cancel():
            raise FitCancelled("cancelled")
        t0 = time.monotonic()
        d = descriptors.distance(self.target, describe_params(params, self.size,
                                                              self.coverage, self.cls))
        self.slowest = max(self.slowest, time.monotonic() - t0)
        self.evaluations += 1
        if d < self.best[0]:
            self.best = (d, params)
        return d

    def scale_scan(self, start: dict, d0: float, until: float, steps=(-3, -2, -1, 1, 2, 3)):
        """Best resolution among start's x 2^(k/3): the scale matters most and CMA-ES starts
        too close to find it when the retrieved entry is off by an octave."""
        best = (d0, start)
        for k in steps:
            if self.out_of(until):
                break
            r = int(round(start["resolution"] * 2.0 ** (k / 3.0)))
            if not 1 <= r <= 1000 or r == start["resolution"]:
                continue
            p = dict(start, resolution=r)
            d = self.score(p)
            if d < best[0]:
                best = (d, p)
        return best

    def cma(self, start: dict, d0: float, until: float, seed: int, sigma: float = 0.12):
        """CMA-ES from ``start`` (distance ``d0``) until ``until`` / max_evals."""
        import warnings
        with warnings.catch_warnings():      # cma warns that matplotlib (plots) is missing
            warnings.simplefilter("ignore")
            import cma
        dims = space(start)
        x0 = _encode(start, dims)
        best = (d0, start)
        es = cma.CMAEvolutionStrategy(x0, sigma, {"bounds": [0.0, 1.0], "seed": seed + 1,
                                                  "verbose": -9, "maxiter": 10 ** 6})
        while not es.stop() and not self.out_of(until):
            xs = es.ask()
            fs = []
            for x in xs:
                p = _decode(x, start, dims)
                f = self.score(p)
                fs.append(f)
                if f < best[0]:
                    best = (f, p)
                if self.out_of(until):
                    break
            if len(fs) < len(xs):
                break
            es.tell(xs, fs)
            if self.progress:
                self.progress(best[0])
        return best
