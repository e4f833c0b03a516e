# SPDX-License-Identifier: GPL-3.0-or-later
"""The PPTBF parameter schema: the one source of truth for names, ranges and defaults.

A parameter set is a plain ``dict`` name -> value with the 28 parameters of the
paper's file format (file values, e.g. rotation in half-turns) plus ``threshold``
(the target white fraction). Integer and enum parameters are Python ``int``, the
others Python ``float`` holding float32 values (see ``validate``).

Ranges
------
``min``/``max`` are the hard accepted range: they contain every value found in
the 147 parameter files published with the paper and stay inside the region
where the kernel is finite (e.g. ``window_sigwcell > 0``, norms in [1, 3],
at most 20 feature kernels per cell). ``soft_min``/``soft_max`` are the ranges
documented by the authors' file format (``PPTBF_file_format.txt``), used for UI
sliders; where the documented range reaches a value the kernel cannot evaluate
(norm 0), the soft range is clipped to the hard one.

References: spec ``docs/pptbf-model.md`` §1.2 (table), §4.1 (tiling codes),
§5.2 (window shapes), §6.3 (mixture modes), §10 (paper symbols).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as _dc_field
from numbers import Integral, Real

import numpy as np

from .errors import ParamError, token as _token

__all__ = [
    "Param", "PARAMS", "THRESHOLD", "ALL_PARAMS", "BY_NAME", "NAMES", "FILE_NAMES",
    "GROUPS", "defaults", "validate", "validate_value", "format_float32", "ParamError",
]

# Enum choices are tuples (value, identifier, label, description).
Choice = tuple


@dataclass(frozen=True)
class Param:
    name: str
    index: int | None          # position 0..27 in the paper file; None for threshold
    kind: str                  # "int" | "float" | "enum"
    min: float
    max: float
    soft_min: float
    soft_max: float
    default: float
    symbol: str
    label: str
    description: str
    group: str
    choices: tuple = _dc_field(default=())

    @property
    def is_integer(self) -> bool:
        return self.kind in ("int", "enum")

    @property
    def choice_values(self) -> tuple:
        return tuple(c[0] for c in self.choices)

    def choice(self, value: int) -> Choice:
        for c in self.choices:
            if c[0] == value:
                return c
        raise KeyError(value)


G_PP = "Point process"
G_WIN = "Window"
G_FEAT = "Feature"
G_TRANS = "Transform and turbulence"
G_THR = "Threshold"
GROUPS = (G_PP, G_WIN, G_FEAT, G_TRANS, G_THR)

# Tiling codes, spec §4.1: base tiling, sub-division probability psi, row offset D, size N,
# relaxation. "_SUB" = the same tiling with sub-division probability 0.5.
TILING_CHOICES = (
    (0, "REGULAR", "Regular squares", "Regular grid of unit squares"),
    (1, "REGULAR_SUB", "Regular squares, sub-divided",
     "Regular squares, each split into 2 or 4 rectangles with probability 0.5"),
    (2, "RELAXED", "Relaxed, all sub-divided",
     "Every square sub-divided, points relaxed (5 iterations)"),
    (3, "RELAXED_SUB", "Relaxed, sub-divided",
     "Squares sub-divided with probability 0.5, points relaxed (5 iterations)"),
    (4, "REGULAR_OFFSET_2", "Rows offset by 1/2",
     "Regular squares, each row shifted by half a cell (running bond bricks)"),
    (5, "REGULAR_OFFSET_3", "Rows offset by 1/3",
     "Regular squares, rows shifted by thirds of a cell"),
    (6, "IRREGULAR", "Irregular",
     "Rows of random heights, cells of random widths"),
    (7, "IRREGULAR_SUB", "Irregular, sub-divided",
     "Irregular cells, sub-divided with probability 0.5"),
    (8, "IRREGULARX", "Irregular in x",
     "Cells of random widths in rows of unit height"),
    (9, "IRREGULARX_SUB", "Irregular in x, sub-divided",
     "Cells of random widths, sub-divided with probability 0.5"),
    (10, "CROSS_2", "Cross, N = 2", "Basket pattern of 2x1 bars"),
    (11, "CROSS_2_SUB", "Cross, N = 2, sub-divided",
     "Basket pattern of 2x1 bars, sub-divided with probability 0.5"),
    (12, "CROSS_3", "Cross, N = 3", "Basket pattern of 3x1 bars"),
    (13, "CROSS_3_SUB", "Cross, N = 3, sub-divided",
     "Basket pattern of 3x1 bars, sub-divided with probability 0.5"),
    (14, "BISQUARE", "Bi-square", "Big and small squares (pinwheel of 2x2 and 1x1 squares)"),
    (15, "BISQUARE_SUB", "Bi-square, sub-divided",
     "Big and small squares, sub-divided with probability 0.5"),
    (16, "APAVEMENT", "Pavement", "Fixed pattern of rectangles of 1x1 to 3x2 quarter cells"),
    (17, "APAVEMENT_SUB", "Pavement, sub-divided",
     "Pavement of rectangles, sub-divided with probability 0.5"),
)

# Window shapes, spec §5.2 (the kernel's macro names are misleading).
WINDOW_SHAPE_CHOICES = (
    (0, "EXP_NORMALIZED", "Exponential, normalised",
     "Clamped exponential, the result normalised by the sum of the window weights"),
    (1, "EXP", "Exponential", "Clamped exponential (decay rate 2), no normalisation"),
    (2, "TRIANGULAR", "Triangular", "1 - r/F, clamped to [0, 1]"),
    (3, "RECTANGULAR", "Rectangular", "Indicator: 1 inside the footprint F, 0 outside"),
)

# Feature mixture modes ("bombing"), spec §6.3.
FEATURE_CHOICES = (
    (0, "CONSTANT", "Constant", "Feature 1 in every cell: the window alone"),
    (1, "SIGNED_SUM", "Signed sum", "Sum of kernels with random signed amplitudes"),
    (2, "SUM", "Sum", "Sum of kernels divided by max(J_max / 2, 1)"),
    (3, "PRIORITY", "Priority", "The kernel of highest random priority wins (window ignored)"),
    (4, "MAXIMUM", "Maximum", "Maximum over all kernels of all cells (window ignored)"),
    (5, "CONSTANT_PHASE", "Constant with phase",
     "Constant feature cos^2(phase) in every cell"),
)


def _p(name, index, kind, lo, hi, slo, shi, default, symbol, label, desc, group, choices=()):
    return Param(name=name, index=index, kind=kind, min=lo, max=hi, soft_min=slo, soft_max=shi,
                 default=default, symbol=symbol, label=label, description=desc, group=group,
                 choices=choices)


PARAMS = (
    _p("tiling_type", 0, "enum", 0, 17, 0, 17, 0, "v_T", "Tiling",
       "Tiling type of the point process (18 codes)", G_PP, TILING_CHOICES),
    _p("jittering", 1, "float", 0.0, 1.0, 0.0, 1.0, 0.8, "jit", "Jitter",
       "Blend of the random point (1) and its cell centre (0)", G_PP),
    _p("resolution", 2, "int", 1, 1000, 1, 1000, 40, "R", "Cell Size",
       "Size of the cells (paper: R; file field 'resolution'): larger values make bigger "
       "cells; zoom = 400 / R on UV, image width / R in the paper's images",
       G_TRANS),
    _p("rotation", 3, "float", -2.0, 2.0, 0.0, 2.0, 0.0, "", "Rotation",
       "Rotation of the domain, in half-turns", G_TRANS),
    _p("aspect_ratio", 4, "float", 0.01, 100.0, 0.01, 10.0, 1.0, "", "Aspect Ratio",
       "Divides the x coordinate (stretches the pattern in x)", G_TRANS),
    _p("turbulence_amplitude", 5, "float", 0.0, 1.0, 0.0, 0.25, 0.0, "", "Distortion Amplitude",
       "Amplitude of the first of 4 octaves of noise displacing the domain", G_TRANS),
    _p("turbulence_gain", 6, "float", 0.0, 4.0, 0.0, 4.0, 0.5, "", "Distortion Gain",
       "Amplitude multiplier from one octave to the next", G_TRANS),
    _p("turbulence_frequency", 7, "float", 0.0, 16.0, 0.0, 1.0, 0.5, "", "Distortion Frequency",
       "Base frequency of the displacement noise (0 gives a constant shift)", G_TRANS),
    _p("window_shape", 8, "enum", 0, 3, 0, 3, 1, "", "Window Shape",
       "Shape of the classical window", G_WIN, WINDOW_SHAPE_CHOICES),
    _p("window_arity", 9, "float", 2.0, 12.0, 2.0, 10.0, 10.0, "n_v", "Arity",
       "Cellular window polygon: 2^round(arity) vertices", G_WIN),
    _p("window_larp", 10, "float", 0.0, 1.0, 0.0, 1.0, 0.0, "λ", "Anisotropy",
       "Weight of the cell-relative distance in the cellular metric", G_WIN),
    _p("window_norm", 11, "float", 1.0, 3.0, 1.0, 3.0, 2.0, "‖·‖_c", "Window Norm",
       "Norm of the window distance: 1 = L1, 2 = L2, 3 = L-infinity", G_WIN),
    _p("window_smoothness", 12, "float", 0.0, 4.0, 0.0, 2.0, 0.0, "l_c", "Smoothness",
       "Cell border: 0 polygon, 1 chamfered polygon, 2 Bezier curve", G_WIN),
    _p("window_blend", 13, "float", 0.0, 1.0, 0.0, 1.0, 1.0, "ω", "Window Blend",
       "Blend of the cellular (1) and classical (0) windows", G_WIN),
    _p("window_sigwcell", 14, "float", 0.01, 10.0, 0.01, 4.0, 1.0, "σ_j", "Cellular Decay",
       "Decay rate of the cellular window", G_WIN),
    _p("feature_bombing", 15, "enum", 0, 5, 0, 5, 0, "f_t", "Feature Mode",
       "Mixture model of the feature kernels", G_FEAT, FEATURE_CHOICES),
    _p("feature_norm", 16, "float", 1.0, 3.0, 1.0, 3.0, 2.0, "‖·‖_f", "Feature Norm",
       "Norm of the feature kernel distance: 1 = L1, 2 = L2, 3 = L-infinity", G_FEAT),
    _p("feature_correlation", 17, "float", 0.0, 1.0, 0.0, 1.0, 0.0, "correl", "Correlation",
       "Pull of the kernel centres towards the cell's point", G_FEAT),
    _p("feature_aniso", 18, "float", 0.0, 10.0, 0.0, 5.0, 0.0, "η", "Kernel Anisotropy",
       "Kernel y axis divided by 2^aniso", G_FEAT),
    _p("feature_min_kernels", 19, "int", 0, 20, 0, 8, 1, "J_min", "Min Kernels",
       "Minimum number of feature kernels per cell", G_FEAT),
    _p("feature_max_kernels", 20, "int", 0, 20, 0, 8, 1, "J_max", "Max Kernels",
       "Maximum number of feature kernels per cell", G_FEAT),
    _p("feature_sigcos", 21, "float", 0.0, 20.0, 0.0, 10.0, 1.0, "σ_f", "Kernel Size",
       "Sigma of the Gabor-like kernels", G_FEAT),
    _p("feature_sigcosvar", 22, "float", 0.0, 4.0, 0.0, 1.0, 0.0, "σ_fvar", "Kernel Size Variation",
       "Random variation of the kernel sigma", G_FEAT),
    _p("feature_frequency", 23, "int", 0, 32, 0, 16, 0, "ϕ", "Stripe Frequency",
       "Frequency of the kernels' stripes (0: no stripes)", G_FEAT),
    _p("feature_phase", 24, "float", -2.0, 2.0, 0.0, 1.0, 0.0, "", "Phase",
       "Phase shift of the feature in quarter-turns (1 inverts it)", G_FEAT),
    _p("feature_thickness", 25, "float", 0.0, 4.0, 0.001, 1.0, 0.5, "τ", "Stripe Thickness",
       "Thickness of the stripes", G_FEAT),
    _p("feature_curvature", 26, "float", 0.0, 1.0, 0.0, 1.0, 0.0, "κ", "Stripe Curvature",
       "Curvature of the stripes", G_FEAT),
    _p("feature_orientation", 27, "float", 0.0, 1.0, 0.0, 0.5, 0.0, "θ", "Stripe Orientation",
       "Random orientation range of the kernels, in half-turns", G_FEAT),
)

THRESHOLD = _p("threshold", None, "float", 0.0, 1.0, 0.0, 1.0, 0.7, "", "Coverage",
               "Target white fraction of the binary structure (the file's first line)", G_THR)

ALL_PARAMS = PARAMS + (THRESHOLD,)
BY_NAME = {p.name: p for p in ALL_PARAMS}
FILE_NAMES = tuple(p.name for p in PARAMS)   # the 28 file parameters, in file order
NAMES = tuple(p.name for p in ALL_PARAMS)    # + "threshold"

assert len(PARAMS) == 28 and all(p.index == i for i, p in enumerate(PARAMS))


def format_float32(x, trim: str = "0") -> str:
    """Shortest decimal that reads back as the same float32 (``trim='0'`` keeps ``'0.0'``)."""
    return np.format_float_positional(np.float32(x), unique=True, trim=trim)


def _fmt_bound(x) -> str:
    return format(float(x), "g")


def _err(p: Param, reason: str, source: str, line=None) -> ParamError:
    return ParamError(reason, file=source, line=line, field=p.name, index=p.index)


def _describe(value) -> str:
    if isinstance(value, (float, np.floating)):
        if math.isfinite(value):
            return format_float32(value)
        return repr(float(value))
    return _token(value)


def validate_value(p: Param | str, value, source: str = "<params>", line: int | None = None):
    """Check and normalise one value: ``int`` for int/enum, float32-rounded ``float`` otherwise."""
    if isinstance(p, str):
        p = BY_NAME[p]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (Real, np.number)):
        raise _err(p, f"expected a number, got {_describe(value)} ({type(value).__name__})",
                   source, line)
    if isinstance(value, (Integral, np.integer)):
        ivalue = int(value)
        # an integer beyond the float range (JSON 10**400) is out of every range, not an OverflowError
        fvalue = float(ivalue) if abs(ivalue) < 2 ** 1000 else (math.inf if ivalue > 0 else -math.inf)
    else:
        fvalue = float(value)
        if math.isnan(fvalue) or math.isinf(fvalue):
            raise _err(p, f"value {_describe(fvalue)} is not a finite number", source, line)
        ivalue = None
    if p.is_integer:
        if ivalue is None:
            if fvalue != math.floor(fvalue):
                raise _err(p, f"value {_describe(fvalue)} is not an integer", source, line)
            ivalue = int(fvalue)
        if p.kind == "enum":
            if ivalue not in p.choice_values:
                raise _err(p, f"value {_describe(ivalue)} is not one of the codes "
                              f"{p.choice_values[0]}..{p.choice_values[-1]}", source, line)
        elif not (p.min <= ivalue <= p.max):
            raise _err(p, f"value {_describe(ivalue)} outside [{_fmt_bound(p.min)}, {_fmt_bound(p.max)}]",
                       source, line)
        return ivalue
    with np.errstate(over="ignore"):
        f32 = np.float32(fvalue)
    if not np.isfinite(f32):
        raise _err(p, f"value {_token(value)} is outside the float32 range", source, line)
    lo, hi = np.float32(p.min), np.float32(p.max)   # compare in float32: '0.01' is accepted
    if not (lo <= f32 <= hi):
        raise _err(p, f"value {format_float32(f32)} outside [{_fmt_bound(p.min)}, "
                      f"{_fmt_bound(p.max)}]", source, line)
    return float(f32)


def validate(params: dict, source: str = "<params>") -> dict:
    """Return a normalised copy of ``params`` (file order, then ``threshold``).

    Raises ``ParamError`` (naming ``source`` and the field) for unknown or missing
    keys, non-numbers, NaN/inf, out-of-range values, non-integers where an integer
    is required and enum codes that are not among the choices.
    """
    if not isinstance(params, dict):
        raise ParamError(f"expected a mapping of parameter names to values, got "
                         f"{type(params).__name__}", file=source)
    for key in params:
        if key not in BY_NAME:
            raise ParamError("unknown parameter", file=source, field=_token(str(key)).strip("'\""))
    missing = [n for n in NAMES if n not in params]
    if missing:
        p = BY_NAME[missing[0]]
        more = f" (and {len(missing) - 1} more: {', '.join(missing[1:])})" if len(missing) > 1 else ""
        raise ParamError("missing" + more, file=source, field=p.name, index=p.index)
    return {n: validate_value(BY_NAME[n], params[n], source) for n in NAMES}


def defaults() -> dict:
    """The default parameter set (jittered square cells with a cellular window)."""
    return validate({p.name: p.default for p in ALL_PARAMS}, "<defaults>")
