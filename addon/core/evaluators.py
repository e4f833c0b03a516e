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

Per-cell outputs (``docs/cells.md``): an evaluator constructed with ``cells=True`` answers
``grid`` and ``points`` with a 3-tuple ``(value, random, cells)``, ``cells`` float32 of
shape ``(6,) + shape`` in ``CELL_CHANNELS`` order; with ``cells=False`` (the default) the
answer is the 2-tuple ``(value, random)``, bit-identical and as fast as without the option.
"""
from __future__ import annotations

import numpy as np

F32 = np.float32

__all__ = ["Evaluator", "NumpyEvaluator", "CELL_CHANNELS", "grid_coords", "check_result", "render_grid",
           "empty_band"]

# the per-cell channels, in this order everywhere (the spec: docs/cells.md)
CELL_CHANNELS = ("cell_id", "cell_position_x", "cell_position_y", "cell_uv_x", "cell_uv_y", "edge_distance")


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


def check_result(name: str, shape, value, random, cells=None):
    """float32 views of an evaluator's answer, checked against the shape asked for:
    ``(value, random)``, or ``(value, random, cells)`` when ``cells`` is given."""
    value = np.asarray(value, dtype=F32)
    random = np.asarray(random, dtype=F32)
    if value.shape != tuple(shape) or random.shape != tuple(shape):
        raise RuntimeError(f"backend '{name}' returned shapes {value.shape}, {random.shape}; "
                           f"expected {tuple(shape)}")
    if cells is None:
        return value, random
    cells = np.asarray(cells, dtype=F32)
    want = (len(CELL_CHANNELS),) + tuple(shape)
    if cells.shape != want:
        raise RuntimeError(f"backend '{name}' returned cell channels of shape {cells.shape}; "
                           f"expected {want}")
    return value, random, cells


def empty_band(size: int, j0: int, j1: int, cells: bool = False):
    """Checked ``(size, j0, j1)`` and two uninitialised float32 ``(j1 - j0, size)`` arrays for
    the answer of ``grid`` (for evaluators that fill a band piece by piece); with ``cells``
    a third, ``(6, j1 - j0, size)``, for the cell channels."""
    size, j0, j1 = int(size), int(j0), int(j1)
    if size < 1 or not 0 <= j0 <= j1 <= size:
        raise ValueError(f"bad grid rows {j0}..{j1} of size {size}")
    shape = (j1 - j0, size)
    if cells:
        return size, j0, j1, np.empty(shape, F32), np.empty(shape, F32), \
            np.empty((len(CELL_CHANNELS),) + shape, F32)
    return size, j0, j1, np.empty(shape, F32), np.empty(shape, F32)


class Evaluator:
    """Base class: ``grid`` through ``points``; subclasses override either or both."""

    name = "evaluator"
    band_pixels = 1 << 18

    def __init__(self, params, zoom, tables=None, period=None, shift=(10.0, 10.0), cells=False):
        self.params = params
        self.zoom = F32(zoom)
        self.tables = tables
        self.period = period
        self.shift = (float(shift[0]), float(shift[1]))
        self.cells = bool(cells)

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

    def __init__(self, params, zoom, tables=None, period=None, shift=(10.0, 10.0), cells=False):
        from .kernel_params import to_kernel
        super().__init__(params, zoom, tables, period, shift, cells)
        self._kp = to_kernel(params)

    def points(self, u, v):
        from . import evaluator
        return evaluator.evaluate(self._kp, u, v, self.zoom, self.tables, self.shift,
                                  period=self.period, cells=self.cells)


def render_grid(ev: Evaluator, size: int, offset: float = 0.0) -> dict:
    """The whole ``size`` x ``size`` image of ``ev`` in bands of ``ev.band_pixels``:
    ``dict(pptbf, random)`` float32 ``[j, i]`` (the CLI's ``render`` with offset 0), plus
    one entry per ``CELL_CHANNELS`` name when ``ev.cells``."""
    want_cells = bool(getattr(ev, "cells", False))
    value = np.empty((size, size), F32)
    random = np.empty((size, size), F32)
    cells = np.empty((len(CELL_CHANNELS), size, size), F32) if want_cells else None
    rows = max(1, int(getattr(ev, "band_pixels", 1 << 18)) // size)
    for j0 in range(0, size, rows):
        j1 = min(size, j0 + rows)
        got = ev.grid(size, j0, j1, offset)
        if want_cells and len(got) != 3:
            raise RuntimeError(f"backend '{ev.name}' was asked for cell channels but returned "
                               f"{len(got)} arrays")
        got = check_result(ev.name, (j1 - j0, size), *got)
        value[j0:j1], random[j0:j1] = got[0], got[1]
        if want_cells:
            cells[:, j0:j1] = got[2]
    out = {"pptbf": value, "random": random}
    if want_cells:
        out.update(zip(CELL_CHANNELS, cells))
    return out
