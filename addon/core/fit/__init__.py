# SPDX-License-Identifier: GPL-3.0-or-later
"""Fit PPTBF parameters to an exemplar image (no bpy; docs/fitting.md).

``fit(pixels, ...)``: binarise the exemplar (``binarize``), describe it
(``descriptors``), retrieve the nearest entries of the database (``database``, one per
discrete combination), score them at the refinement size and refine the best with CMA-ES
(``search``) until the time budget, then keep the candidate closest at the working size.
The result is a schema parameter set whose uv-domain render over UV [0, 1]^2 shows the
exemplar's structure, with the exemplar's white fraction as ``threshold`` (Coverage).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParamError
from . import binarize, database, descriptors, search
from .search import FitCancelled

__all__ = ["fit", "FitResult", "FitCancelled", "evaluator_class", "REFINE_SIZE"]

REFINE_SIZE = 128      # CMA-ES renders at most this size (the spectra up to 64 cycles per UV)
CANDIDATES = 6         # retrieved entries (distinct discrete combinations) scored at refine size
REFINED = 2            # of which this many are refined


@dataclass
class FitResult:
    params: dict
    distance: float                   # structural distance at the working size
    binary: np.ndarray                # the exemplar's structure, bool (size, size), row j = v
    fitted: np.ndarray                # the fit's structure, same layout
    coverage: float
    threshold: float                  # the binarisation threshold used (grey level)
    backend: str
    evaluations: int = 0
    seconds: float = 0.0
    candidates: list = field(default_factory=list)   # (distance, params) per refined start


def _software_gl(cls) -> bool:
    """The standalone GLSL context is a software rasteriser (Mesa llvmpipe, softpipe)."""
    if cls.__module__.rsplit(".", 1)[-1] != "gpu_harness":
        return False
    import sys
    renderer = sys.modules[cls.__module__].gl_info().get("GL_RENDERER", "").lower()
    return any(w in renderer for w in ("llvmpipe", "softpipe", "swrast"))


def evaluator_class(backend: str = "auto"):
    """(evaluator class, name): ``auto`` is GLSL on a hardware GPU, else numpy.

    On a software rasteriser the fit's many small renders of ever new specialisations cost
    more in shader compiles than they save (measured: docs/fitting.md), so ``auto`` takes
    numpy there; ``glsl`` asks for it regardless.
    """
    from ...backends import BackendUnavailable, resolve
    from ..evaluators import NumpyEvaluator
    name = str(backend or "auto").strip().lower()
    if name not in ("auto", "numpy", "glsl"):
        raise ParamError(f"unknown backend '{backend}' (choose from auto, numpy, glsl)",
                         file="--backend")
    try:
        cls, chosen = resolve(name)
        if name == "auto" and chosen == "glsl" and _software_gl(cls):
            return NumpyEvaluator, "numpy"
        return cls, chosen
    except (BackendUnavailable, ImportError, AttributeError) as ex:
        if name == "auto":
            return NumpyEvaluator, "numpy"
        raise ParamError(f"backend '{name}' is not available ({ex})", file="--backend") from None


def subsample(mask: np.ndarray, n: int) -> np.ndarray:
    """Nearest samples at (i / n, j / n): the grid an n-pixel render evaluates."""
    idx = (np.arange(n) * mask.shape[0]) // n
    return mask[np.ix_(idx, idx)]


def _say(progress, fraction, message):
    if progress:
        progress(min(max(fraction, 0.0), 1.0), message)


def fit(pixels, channels=(), size=256, mask=False, threshold="auto", backend="auto",
        time_budget=60.0, seed=0, db=None, progress=None, cancel=None, max_evals=None,
        where="<image>") -> FitResult:
    """Fit an exemplar's pixels [j, i(, c)] (row j = v index: bottom row first).

    ``db``: a ``database.Database``, a path, or None for the shipped database.
    ``progress(fraction, message)``; ``cancel()`` -> True stops with ``FitCancelled``.
    ``max_evals``: a cap on the refinement renders (a result independent of the machine's
    speed when the time budget is not reached first).
    """
    t0 = time.monotonic()
    deadline = t0 + float(time_budget)
    _, binary, t = binarize.prepare(pixels, size, threshold, mask, channels, where)
    coverage = float(binary.mean())
    if not isinstance(db, database.Database):
        db = database.load(db)
    cls, name = evaluator_class(backend)
    n_ref = min(size, REFINE_SIZE)
    target_db = descriptors.describe(subsample(binary, db.size), db.size / 2)
    target = descriptors.describe(subsample(binary, n_ref), n_ref / 2)
    _say(progress, 0.02, f"exemplar: coverage {coverage:.3f}, {len(db)} database entries")

    ref = search.Refiner(target, n_ref, coverage, cls, deadline, cancel, max_evals=max_evals)
    scored = []
    t_scored = time.monotonic()
    for k, (i, _) in enumerate(search.retrieve(db, target_db, coverage, CANDIDATES)):
        p = dict(db.entry(i), threshold=coverage)
        scored.append((ref.score(p), k, p))
        _say(progress, 0.05 + 0.1 * (k + 1) / CANDIDATES, f"candidate {k + 1}: {scored[-1][0]:.4f}")
        if ref.out_of():
            break
    scored.sort(key=lambda s: (s[0], s[1]))

    # keep time for the final render at full size: (size / n_ref)^2 refinement renders
    per_render = (time.monotonic() - t_scored) / max(len(scored), 1)
    final_reserve = 1.5 * per_render * (size / n_ref) ** 2
    starts = scored[:REFINED]
    results = []
    total = max_evals
    for r, (d0, _, p) in enumerate(starts):
        now = time.monotonic()
        until = now + (deadline - final_reserve - now) / (len(starts) - r)
        if total is not None:
            ref.max_evals = ref.evaluations + (total - ref.evaluations) // (len(starts) - r)
        ref.progress = lambda best, r=r: _say(
            progress, 0.15 + 0.75 * (time.monotonic() - t0) / max(time_budget, 1e-9),
            f"refining {r + 1}/{len(starts)}: distance {best:.4f}")
        d1, p1 = ref.scale_scan(p, d0, until)
        results.append(ref.cma(p1, d1, until, seed + r))
    results += [(d, p) for d, _, p in scored[REFINED:REFINED + 1]]

    best = None
    full = descriptors.describe(binary, size / 2)
    for d_ref, p in sorted(results, key=lambda x: x[0])[:1]:   # the best, at full size
        if cancel is not None and cancel():
            raise FitCancelled("cancelled")
        m = search.render_mask(p, size, coverage, cls)
        d = descriptors.distance(full, descriptors.describe(m, size / 2))
        if best is None or d < best[0]:
            best = (d, p, m)
    _say(progress, 1.0, f"fit: distance {best[0]:.4f} ({ref.evaluations} renders, "
                        f"{time.monotonic() - t0:.1f} s)")
    return FitResult(params=best[1], distance=best[0], binary=binary, fitted=best[2],
                     coverage=coverage, threshold=t, backend=name, evaluations=ref.evaluations,
                     seconds=time.monotonic() - t0, candidates=results)
