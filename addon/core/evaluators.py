# SPDX-License-Identifier: GPL-3.0-or-later
"""The one evaluator interface of the bake engine (no bpy).

An *evaluator* is the PPTBF of one parameter set at one zoom (and, in seamless mode,
one ``periodic.Period``), bound to a backend. The bake engine (``bake.py``) asks it for

* ``grid(size, j0, j1, offset)`` -- the values of the pixel rows ``j0 <= j < j1`` of a
  ``size`` x ``size`` image, sampled at ``(u, v) = ((i + offset) / size, (j + offset) / size)``;
  two float32 arrays ``(j1 - j0, size)`` indexed ``[j - j0, i]`` (row j = v index);
* ``points(u, v)`` -- the values at arbitrary float32 coordinates (same shape as ``u``),
  e.g. the supersamples of ``mask_aa``;
* ``close()`` -- release what it holds (GPU buffers, a worker process).

Every backend implements this class: numpy here, GLSL in ``addon/gpu_harness.py`` (moderngl)
and ``addon/blender/gpu_glsl.py`` (Blender's ``gpu`` module), OSL in ``addon/osl_client.py``
(Cycles bakes in a worker process) and ``addon/blender/osl_bake.py`` (in this Blender).
``addon/backends.py`` maps backend names (numpy, glsl, osl, auto) to these classes.

``band_pixels`` is the evaluator's preferred number of pixels per ``grid`` call: the engine
sizes its bands from it unless the caller fixes the rows per band.
"""
from __future__ import annotations

import numpy as np

F32 = np.float32

__all__ = ["Evaluator", "NumpyEvaluator", "grid_coords", "check_result", "render_grid", "empty_band"]


def grid_coords(size: int, j0: int, j1: int, offset: float = 0.0):
    """float32 (u, v) of rows j0..j1-1: ``u = fl(fl(i + offset) / size)``, likewise v.

    With ``offset = 0`` this is bitwise the kernel's ``i / W`` (``evaluator.pixel_grid``);
    with 0.5 the pixel centres that Blender's bake and image lookup use.
    """
    off = F32(offset)
    n = F32(size)
    t = (np.arange(size, dtype=F32) + off) / n
    j = (np.arange(j0, j1, dtype=F32) + off) / n
    u = np.broadcast_to(t[None, :], (j1 - j0, size))
    v = np.broadcast_to(j[:, None], (j1 - j0, size))
    return u, v


def check_result(name: str, shape, value, random):
    """float32 views of an evaluator's answer, checked against the shape asked for."""
    value = np.asarray(value, dtype=F32)
    random = np.asarray(random, dtype=F32)
    if value.shape != tuple(shape) or random.shape != tuple(shape):
        raise RuntimeError(f"backend '{name}' returned shapes {value.shape}, {random.shape}; "
                           f"expected {tuple(shape)}")
    return value, random


def empty_band(size: int, j0: int, j1: int):
    """Checked ``(size, j0, j1)`` and two uninitialised float32 ``(j1 - j0, size)`` arrays for
    the answer of ``grid`` (for evaluators that fill a band piece by piece)."""
    size, j0, j1 = int(size), int(j0), int(j1)
    if size < 1 or not 0 <= j0 <= j1 <= size:
        raise ValueError(f"bad grid rows {j0}..{j1} of size {size}")
    shape = (j1 - j0, size)
    return size, j0, j1, np.empty(shape, F32), np.empty(shape, F32)


class Evaluator:
    """Base class: ``grid`` through ``points``; subclasses override either or both."""

    name = "evaluator"
    band_pixels = 1 << 18

    def __init__(self, params, zoom, tables=None, period=None, shift=(10.0, 10.0)):
        self.params = params
        self.zoom = F32(zoom)
        self.tables = tables
        self.period = period
        self.shift = (float(shift[0]), float(shift[1]))

    def points(self, u, v):
        raise NotImplementedError

    def grid(self, size: int, j0: int, j1: int, offset: float = 0.0):
        u, v = grid_coords(size, j0, j1, offset)
        return check_result(self.name, u.shape, *self.points(u, v))

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class NumpyEvaluator(Evaluator):
    """The executable specification (``evaluator.evaluate``)."""

    name = "numpy"

    def __init__(self, params, zoom, tables=None, period=None, shift=(10.0, 10.0)):
        from .kernel_params import to_kernel
        super().__init__(params, zoom, tables, period, shift)
        self._kp = to_kernel(params)

    def points(self, u, v):
        from . import evaluator
        return evaluator.evaluate(self._kp, u, v, self.zoom, self.tables, self.shift,
                                  period=self.period)


def render_grid(ev: Evaluator, size: int, offset: float = 0.0) -> dict:
    """The whole ``size`` x ``size`` image of ``ev`` in bands of ``ev.band_pixels``:
    ``dict(pptbf, random)`` float32 ``[j, i]`` (the CLI's ``render`` with offset 0)."""
    value = np.empty((size, size), F32)
    random = np.empty((size, size), F32)
    rows = max(1, int(getattr(ev, "band_pixels", 1 << 18)) // size)
    for j0 in range(0, size, rows):
        j1 = min(size, j0 + rows)
        value[j0:j1], random[j0:j1] = check_result(ev.name, (j1 - j0, size),
                                                   *ev.grid(size, j0, j1, offset))
    return {"pptbf": value, "random": random}
