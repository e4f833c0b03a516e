# SPDX-License-Identifier: GPL-3.0-or-later
"""Periodic (seamless) mode of the evaluator: the period, its lattice wrap, and the snapping.

The PPTBF is not periodic as specified: every random choice hashes absolute
coordinates (pave seeds §4.2.1, point-set seeds §4.3, window/label seeds §5.1,
feature seeds §6.1, the value-noise lattice §2.5). ``evaluate(..., period=P)``
makes it periodic: every hash input is taken from the *canonical copy* of its
cell, the copy whose lattice index lies in ``[o, o + P)`` (``wrap`` below), while
all geometry (positions, distances, windows, kernels) stays in unwrapped
coordinates, so the function is continuous everywhere and ``f(q + P) = f(q)`` up
to float32 rounding of the geometry.

How a cell gets its canonical copy (the hash must be a function of the physical
cell only, whichever pavement key sees it):

* pave (tilings 0-9): the cell is (column, row) = (X_c, Y_r); the seeds use
  ``wrap(X_c)``, ``wrap(X_c + 1)``, ``wrap(Y_r)``, ``wrap(Y_r + 1)`` and the cell is
  built at the wrapped column/row (the row offset is ``wrap(Y_r) mod D``, so the
  period in y must be a multiple of D);
* deterministic tilings (10-17): each tabulated cell is re-expressed relative to
  its *home* unit square ``a + floor(offset)`` (exact small rationals), which is
  the same for every key that sees the cell; the home is wrapped;
* the point set (§4.3, §4.4 relaxation, §4.5 jitter) is computed from the
  canonical cell, so the window and feature seeds (§5.1, §6.1) hash canonical
  point positions; the points are then translated by the cell's integer shift
  (unwrapped minus wrapped index) into the evaluation frame;
* value noise (§2.5): the lattice indices of every octave are wrapped modulo that
  octave's lattice period.

With ``period=None`` none of this runs and the evaluator is bit for bit the
reference. With a period whose range ``[o, o + P)`` holds every cell a region
touches, the pave tilings give bit-identical values there (the wrap is the
identity); the deterministic tilings may differ in the last bit of cell centres.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kernel_params import PAVE, tiling_info

F32 = np.float32

__all__ = ["Period", "wrap", "uv_period", "snap_seamless", "check_periodic", "tileable"]

_OCTAVES = (0.5, 1.0, 2.0, 4.0)   # turbulence frequency factors k_m (spec §3.2)


@dataclass(frozen=True)
class Period:
    """Lattice periods of the periodic mode.

    px, py : periods of the domain's unit-square lattice (integers >= 1); for the
        deterministic tilings one unit square is one repetition of the tiling, for
        pave one column/row; py must be a multiple of the row offset D (tilings 4, 5).
    ox, oy : origin of the canonical range ``[o, o + p)`` (any integers; keep them
        >= 0 so that no seed argument is negative, spec §9.1).
    noise : per turbulence octave m = 0..3, ``(L, ox, oy)``: the value-noise
        lattice period of that octave (0: not wrapped) and its origins; empty: the
        noise is not wrapped.
    """

    px: int
    py: int
    ox: int = 0
    oy: int = 0
    noise: tuple = ()

    def __post_init__(self):
        for name in ("px", "py"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"period {name} must be an integer >= 1, got {v!r}")
        if self.noise and len(self.noise) != len(_OCTAVES):
            raise ValueError(f"period noise needs {len(_OCTAVES)} octaves, got {len(self.noise)}")

    @classmethod
    def of(cls, period) -> "Period":
        """A ``Period`` from a ``Period`` or a ``(px, py)`` pair (noise not wrapped)."""
        if isinstance(period, Period):
            return period
        px, py = period
        return cls(int(px), int(py))

    def wrap_x(self, n):
        return wrap(n, self.px, self.ox)

    def wrap_y(self, n):
        return wrap(n, self.py, self.oy)

    def noise_wrap(self, m: int):
        """((L, ox, oy) for the +2 x-displacement call, same for the +5 y call) or None."""
        if not self.noise:
            return None
        L, nox, noy = self.noise[m]
        if not L:
            return None
        return (int(L), int(nox) + 2, int(noy)), (int(L), int(nox), int(noy) + 5)


def wrap(n, p: int, o: int = 0):
    """o + ((n - o) mod p): the canonical representative of integer lattice indices n."""
    n = np.asarray(n, dtype=np.int64)
    return np.int64(o) + np.mod(n - np.int64(o), np.int64(p))


# --------------------------------------------------------------------------------- UV period

def _half_turns(rotation: float) -> int:
    """rotation (half-turns) as a whole number of quarter turns, or None."""
    q = float(rotation) * 2.0
    k = math.floor(q + 0.5)
    return k if abs(q - k) < 1e-6 else None


def check_periodic(params, zoom) -> list:
    """Reasons why the UV square is not one period of ``params`` at ``zoom`` (empty: it is)."""
    why = []
    if _half_turns(params["rotation"]) is None:
        why.append(f"rotation {params['rotation']:g} is not a multiple of 0.5 half-turns")
    z = float(zoom)
    if abs(z - round(z)) > 1e-6 * max(1.0, z) or round(z) < 1:
        why.append(f"zoom {z:g} is not a positive integer")
        return why
    Z = int(round(z))
    base, _, D, _, _, _ = tiling_info(params["tiling_type"])
    if base == PAVE and Z % D:
        why.append(f"zoom {Z} is not a multiple of the row offset D = {D}")
    sx = float(F32(params["aspect_ratio"]))
    px = Z / sx
    if abs(px - round(px)) > 1e-4 * max(1.0, px) or round(px) < 1:
        why.append(f"zoom / aspect_ratio = {px:g} is not a positive integer")
    if _turbulent(params):
        L = float(F32(params["turbulence_frequency"])) * Z * 0.5
        if abs(L - round(L)) > 1e-4 * max(1.0, L):
            why.append(f"turbulence_frequency * zoom * 0.5 = {L:g} is not an integer")
    return why


def _turbulent(params) -> bool:
    return float(params["turbulence_amplitude"]) != 0.0 and float(params["turbulence_frequency"]) != 0.0


def uv_period(params, zoom, shift=(10.0, 10.0)) -> Period:
    """The ``Period`` that makes u -> u + 1 and v -> v + 1 periods of the pattern.

    ``params`` must already be periodic at ``zoom`` (see ``snap_seamless``); raises
    ``ValueError`` otherwise. The canonical ranges start at the lattice cell of the
    UV square's lower corner (undistorted), so that a bake of [0, 1)^2 keeps the
    hashes of the non-periodic pattern away from the seam.
    """
    why = check_periodic(params, zoom)
    if why:
        raise ValueError("not periodic: " + "; ".join(why))
    Z = int(round(float(zoom)))
    sx = float(F32(params["aspect_ratio"]))
    px = int(round(Z / sx))
    py = Z
    k = _half_turns(params["rotation"]) % 4
    ca, sa = ((1, 0), (0, -1), (-1, 0), (0, 1))[k]     # cos(-alpha), sin(-alpha), alpha = k pi/2
    xs, ys = [], []
    for X in (shift[0], shift[0] + 1.0):
        for Y in (shift[1], shift[1] + 1.0):
            xs.append(100.0 + (X * ca + Y * sa) * px)
            ys.append(100.0 + (-X * sa + Y * ca) * py)
    ox = math.floor(min(xs) + 1e-6)
    oy = math.floor(min(ys) + 1e-6)
    ox = ox if ox >= 0 else ox % px
    oy = oy if oy >= 0 else oy % py
    noise = ()
    if _turbulent(params):
        f = float(F32(params["turbulence_frequency"]))
        L0 = int(round(f * Z * 0.5))
        noise = tuple((int(round(L0 * km / 0.5)),
                       math.floor(f * shift[0] * Z * km + 1e-6),
                       math.floor(f * shift[1] * Z * km + 1e-6)) for km in _OCTAVES)
    return Period(px, py, int(ox), int(oy), noise)


def _round_half_up(x: float) -> int:
    return int(math.floor(x + 0.5))


def snap_seamless(params, zoom):
    """Nearest parameters for which the UV square is one whole period.

    Returns ``(params2, zoom2, moved)``: a new parameter dict, the integer zoom to
    evaluate at, and ``moved = {name: (old, new)}`` for every quantity that changed
    (``zoom`` among them; the bake adds the effective ``resolution`` this zoom means).

    * rotation -> nearest multiple of 0.5 half-turns (90 degrees);
    * zoom -> nearest integer >= 1 (a multiple of D for the row-offset tilings 4, 5);
    * aspect_ratio s_x -> zoom2 / round(zoom2 / s_x), so that zoom2 / s_x is an integer;
    * turbulence_frequency f -> round(f zoom2 / 2) / (zoom2 / 2) (may become 0, which
      turns the distortion into a constant shift); only when the amplitude is non-zero.
    """
    from .schema import BY_NAME, validate_value

    p = dict(params)
    moved = {}
    rot = float(p["rotation"])
    rot2 = _round_half_up(rot * 2.0) / 2.0
    rot2 = min(max(rot2, BY_NAME["rotation"].min), BY_NAME["rotation"].max)
    if rot2 != rot:
        p["rotation"] = validate_value("rotation", rot2)
        moved["rotation"] = (rot, p["rotation"])

    z = float(zoom)
    base, _, D, _, _, _ = tiling_info(p["tiling_type"])
    step = D if base == PAVE else 1
    Z = max(step, step * _round_half_up(z / step))
    if Z != z:
        moved["zoom"] = (z, float(Z))

    sx = float(F32(p["aspect_ratio"]))
    lo, hi = BY_NAME["aspect_ratio"].min, BY_NAME["aspect_ratio"].max
    n = max(1, _round_half_up(Z / sx))
    while Z / n > hi and n < 10 ** 6:
        n += 1
    while Z / n < lo and n > 1:
        n -= 1
    sx2 = float(F32(Z / n))
    if sx2 != sx:
        p["aspect_ratio"] = validate_value("aspect_ratio", sx2)
        moved["aspect_ratio"] = (sx, p["aspect_ratio"])

    if float(p["turbulence_amplitude"]) != 0.0:
        f = float(F32(p["turbulence_frequency"]))
        L = _round_half_up(f * Z * 0.5)
        f2 = float(F32(L / (Z * 0.5)))
        if f2 != f:
            p["turbulence_frequency"] = validate_value("turbulence_frequency", f2)
            moved["turbulence_frequency"] = (f, p["turbulence_frequency"])
    return p, F32(Z), moved


def tileable(params, zoom, shift=(10.0, 10.0)):
    """The periodic version of ``params`` on the UV square (the node's Tileable mode and the
    seamless bake): ``(params2, zoom2, period, moved)`` -- the snapped parameters, the integer
    zoom to evaluate at, their ``Period`` and ``moved = {name: (old, new)}`` (``snap_seamless``)."""
    params2, zoom2, moved = snap_seamless(params, zoom)
    return params2, zoom2, uv_period(params2, zoom2, shift), moved
