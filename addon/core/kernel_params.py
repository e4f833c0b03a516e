"""File values -> the values the authors' kernel receives (spec §1.2).

Kept separate from the evaluator so that every backend (numpy, OSL, GLSL) gets
identical numbers: the host computes the angle products in double and rounds
once to float32, exactly as the authors' generator does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

F32 = np.float32


def _f(x) -> np.float32:
    return np.float32(x)


def _i(x) -> int:
    """C++ static_cast<int> of a float: truncation toward zero."""
    return int(math.trunc(float(np.float32(x))))


@dataclass(frozen=True)
class KernelParams:
    tiling: int
    jitter: np.float32
    resolution: int
    alpha: np.float32          # rotation, radians
    rescale_x: np.float32
    turb_a: np.float32
    turb_g: np.float32
    turb_f: np.float32
    window_shape: int
    arity: np.float32
    larp: np.float32
    window_norm: np.float32
    smoothness: np.float32
    blend: np.float32
    sigwcell: np.float32
    bomb: int
    feature_norm: np.float32
    correlation: np.float32
    aniso: np.float32
    jmin: int
    jmax: int
    sigcos: np.float32
    sigcosvar: np.float32
    freq: int
    phase: np.float32          # radians
    thickness: np.float32
    curvature: np.float32
    orientation: np.float32    # radians


def to_kernel(p: dict) -> KernelParams:
    """Convert a parameter dict (schema names, file values) to kernel values."""
    g = lambda name: float(np.float32(p[name]))  # noqa: E731 - file values are float32
    return KernelParams(
        tiling=_i(p["tiling_type"]),
        jitter=_f(g("jittering")),
        resolution=_i(p["resolution"]),
        alpha=_f(g("rotation") * math.pi),
        rescale_x=_f(g("aspect_ratio")),
        turb_a=_f(g("turbulence_amplitude")),
        turb_g=_f(g("turbulence_gain")),
        turb_f=_f(g("turbulence_frequency")),
        window_shape=_i(p["window_shape"]),
        arity=_f(g("window_arity")),
        larp=_f(g("window_larp")),
        window_norm=_f(g("window_norm")),
        smoothness=_f(g("window_smoothness")),
        blend=_f(g("window_blend")),
        sigwcell=_f(g("window_sigwcell")),
        bomb=_i(p["feature_bombing"]),
        feature_norm=_f(g("feature_norm")),
        correlation=_f(g("feature_correlation")),
        aniso=_f(g("feature_aniso")),
        jmin=_i(p["feature_min_kernels"]),
        jmax=_i(p["feature_max_kernels"]),
        sigcos=_f(g("feature_sigcos")),
        sigcosvar=_f(g("feature_sigcosvar")),
        freq=_i(p["feature_frequency"]),
        phase=_f(g("feature_phase") * math.pi * 0.5),
        thickness=_f(g("feature_thickness")),
        curvature=_f(g("feature_curvature")),
        orientation=_f(g("feature_orientation") * math.pi),
    )


# Tiling code -> (base tiling, sub-division probability psi, row offset D, size N, relaxation iterations)
# (spec §4.1). Base tilings: pave (with jitter amplitudes), paved (CROSS), paveb (BISQUARE), pavec.
PAVE, PAVED, PAVEB, PAVEC = 0, 1, 2, 3
_TILINGS = {
    0: (PAVE, 0.0, 1, 0, 0, (0.0, 0.0)),
    1: (PAVE, 0.5, 1, 0, 0, (0.0, 0.0)),
    2: (PAVE, 1.0, 1, 0, 5, (0.0, 0.0)),
    3: (PAVE, 0.5, 1, 0, 5, (0.0, 0.0)),
    4: (PAVE, 0.0, 2, 0, 0, (0.0, 0.0)),
    5: (PAVE, 0.0, 3, 0, 0, (0.0, 0.0)),
    6: (PAVE, 0.0, 1, 0, 0, (0.8, 0.8)),
    7: (PAVE, 0.5, 1, 0, 0, (0.8, 0.8)),
    8: (PAVE, 0.0, 1, 0, 0, (0.8, 0.0)),
    9: (PAVE, 0.5, 1, 0, 0, (0.8, 0.0)),
    10: (PAVED, 0.0, 0, 2, 0, None),
    11: (PAVED, 0.5, 0, 2, 0, None),
    12: (PAVED, 0.0, 0, 3, 0, None),
    13: (PAVED, 0.5, 0, 3, 0, None),
    14: (PAVEB, 0.0, 0, 1, 0, None),
    15: (PAVEB, 0.5, 0, 1, 0, None),
    16: (PAVEC, 0.0, 0, 1, 0, None),
    17: (PAVEC, 0.5, 0, 1, 0, None),
}


def tiling_info(code: int):
    """(base, psi, D, N, nrelax, (r_x, r_y)) for a tiling code; unknown codes act as 0."""
    return _TILINGS.get(int(code), _TILINGS[0])
