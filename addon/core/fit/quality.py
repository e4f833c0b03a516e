# SPDX-License-Identifier: GPL-3.0-or-later
"""How good a fit is, relative to what is achievable (bench/bench_fit.py, tests; no bpy).

For an exemplar made from known parameters (the shared oracle binaries: the authors'
generator, paper domain, shift (10, 10), the paper's threshold rule) the *floor* is the
structural distance from the exemplar to a second realization of its own true
parameters: the same parameters with the shift ``SECOND_SHIFT`` instead of (10, 10),
rendered and thresholded like the exemplar. ``ratio = distance(fit) / floor``.
The *preset baseline* is the smallest distance of the project's built-in presets, each
rendered in the uv domain at the exemplar's size with the exemplar's white fraction.
"""
from __future__ import annotations

import numpy as np

from ..evaluator import domain_zoom
from ..evaluators import NumpyEvaluator
from ..threshold import binary_paper
from . import database, descriptors, search

__all__ = ["SECOND_SHIFT", "floor", "structure_distance", "best_preset"]

SECOND_SHIFT = (37.0, 53.0)


def structure_distance(a, b) -> float:
    """Structural distance of two square boolean structures of one size."""
    n = a.shape[0]
    return descriptors.distance(descriptors.describe(a, n / 2), descriptors.describe(b, n / 2))


def second_realization(params, size, cls=NumpyEvaluator):
    """The true parameters' structure at SECOND_SHIFT, made like the oracle (paper domain)."""
    ev = cls(params, domain_zoom(params, size, "paper"), None, None, SECOND_SHIFT)
    try:
        with np.errstate(all="ignore"):
            value = ev.grid(size, 0, size)[0]
    finally:
        ev.close()
    return binary_paper(value, params["threshold"])[0] > 0


def floor(params, exemplar, cls=NumpyEvaluator) -> float:
    return structure_distance(exemplar, second_realization(params, exemplar.shape[0], cls))


def best_preset(exemplar, cls=NumpyEvaluator):
    """(distance, name) of the closest built-in preset at the exemplar's coverage."""
    n, c = exemplar.shape[0], float(exemplar.mean())
    target = descriptors.describe(exemplar, n / 2)
    best = (np.inf, "")
    for name, p in database.presets():
        d = descriptors.distance(target, search.describe_params(dict(p, threshold=c), n, c, cls))
        best = min(best, (d, name))
    return best
