# SPDX-License-Identifier: GPL-3.0-or-later
"""Parameter packing for the GLSL library (``glsl/pptbf_lib.glsl``).

The GLSL entry points receive *kernel values* (spec §1.2), packed as 8 ``vec4``
(32 float32, 128 bytes). The same 128 bytes serve as a std140 uniform block, a
push-constant block or a plain ``uniform vec4 u[8]`` (std140 and std430 agree for
an array of ``vec4``). Layout (``pptbf_params_unpack`` in the library):

====  ===================  ===================  ===================  ===================
slot  .x                   .y                   .z                   .w
====  ===================  ===================  ===================  ===================
0     tiling (int)         jitter               zoom                 alpha = fl(v3·π)
1     aspect ratio s_x     turbulence A         turbulence gain g    turbulence freq f
2     window shape (int)   arity                larp λ               window norm p_w
3     smoothness l_c       blend ω              sigwcell σ_w         bombing (int)
4     feature norm p_f     correlation w_c      aniso η              J_min (int)
5     J_max (int)          sigcos σ_f           sigcosvar σ_v        frequency (int)
6     phase = fl(v24·π/2)  thickness τ          curvature κ          θ = fl(v27·π)
7     shift x              shift y              0 (reserved)         0 (reserved)
====  ===================  ===================  ===================  ===================

Per-cell outputs (the library built with ``PPTBF_CELLS 1``): no parameters; the entries write
two more images / a wider result (``BLENDER_CELLS_RESOURCES``, glsl/README.md).

Periodic mode (``pack(..., period=Period)``, the library built with ``PPTBF_PERIODIC 1``): 5
more ``vec4`` follow the 128 bytes (the harness's ``uPeriod``, Blender's second uniform buffer):
slot 8 = (px, py, ox, oy) of the domain lattice, slot 9 + m = (L, ox, oy, 0) of the value-noise
lattice of turbulence octave m (L = 0: not wrapped); all integers, stored as exact floats.

Integers are truncated on the host (C++ ``static_cast<int>``) and stored as exact
float values; the angle products are computed in double and rounded once
(``kernel_params.to_kernel``). The resolution ``R`` is not passed: the kernel
only uses ``zoom = fl(W)/fl(R)`` ("paper" domain, ``W`` the image width) or
``fl(400)/fl(R)`` ("uv" domain: the pattern fixed on UV [0,1]^2, identical to the
paper's 400×400 images).

No bpy / moderngl import here (core).
"""

from __future__ import annotations

import numpy as np

from .kernel_params import tiling_info, to_kernel

__all__ = ["SLOTS", "NBYTES", "PERIOD_SLOTS", "period_values", "zoom_for", "kernel_values", "pack",
           "pack_bytes", "uniform_vec4s", "spec_defines", "GENERIC_SPEC", "BLENDER_BLOCK_TYPEDEF",
           "BLENDER_RESOURCES", "blender_resources"]

SLOTS = 8
NBYTES = SLOTS * 16
PERIOD_SLOTS = 5   # periodic mode: slots 8 - 12 after the block
UV_WIDTH = 400   # "uv" domain: the pattern of the paper's 400x400 images on [0,1]^2

_F32 = np.float32


def zoom_for(params: dict, size: int, domain: str = "uv") -> np.float32:
    """``zoom`` of the kernel: ``fl(W)/fl(R)``, ``W = size`` ("paper") or 400 ("uv")."""
    if domain == "paper":
        width = int(size)
    elif domain == "uv":
        width = UV_WIDTH
    else:
        raise ValueError(f"domain must be 'uv' or 'paper', not {domain!r}")
    res = to_kernel(params).resolution
    if res == 0:
        raise ValueError("resolution must not be 0")
    return _F32(_F32(width) / _F32(res))


def kernel_values(params: dict, zoom, shift=(10.0, 10.0)) -> dict:
    """The 32 packed values by name (float32 / int), in slot order."""
    k = to_kernel(params)
    return {
        "tt": k.tiling, "jitter": k.jitter, "zoom": _F32(zoom), "alpha": k.alpha,
        "sx": k.rescale_x, "turbA": k.turb_a, "turbG": k.turb_g, "turbF": k.turb_f,
        "winshape": k.window_shape, "arity": k.arity, "larp": k.larp, "pw": k.window_norm,
        "lc": k.smoothness, "omega": k.blend, "sigw": k.sigwcell, "bomb": k.bomb,
        "pf": k.feature_norm, "wc": k.correlation, "eta": k.aniso, "jmin": k.jmin,
        "jmax": k.jmax, "sigf": k.sigcos, "sigv": k.sigcosvar, "freq": k.freq,
        "phase": k.phase, "tau": k.thickness, "kappa": k.curvature, "theta": k.orientation,
        "shiftX": _F32(shift[0]), "shiftY": _F32(shift[1]), "reserved0": _F32(0.0),
        "reserved1": _F32(0.0),
    }


def period_values(period) -> list:
    """The 20 integers of the period slots (layout above) of a ``periodic.Period`` (or a
    ``(px, py)`` pair: noise not wrapped)."""
    from .periodic import Period
    period = Period.of(period)
    vals = [period.px, period.py, period.ox, period.oy]
    octaves = list(period.noise) or [(0, 0, 0)] * 4
    for L, ox, oy in octaves:
        vals += [L, ox, oy, 0]
    return [int(v) for v in vals]


def _exact(v) -> np.float32:
    f = _F32(int(v))
    if int(f) != int(v):
        raise ValueError(f"integer parameter {int(v)} not exactly representable")
    return f


def pack(params: dict, zoom, shift=(10.0, 10.0), period=None) -> np.ndarray:
    """float32 array (32,) = 8 vec4 in the layout above; with a ``periodic.Period``,
    (52,) = the 8 vec4 and the 5 period slots."""
    vals = kernel_values(params, zoom, shift)
    out = np.empty(SLOTS * 4, dtype=np.float32)
    for i, v in enumerate(vals.values()):
        out[i] = _exact(v) if isinstance(v, (int, np.integer)) else _F32(v)
    if period is None:
        return out
    extra = np.array([_exact(v) for v in period_values(period)], dtype=np.float32)
    return np.concatenate([out, extra])


def pack_bytes(params: dict, zoom, shift=(10.0, 10.0)) -> bytes:
    """The 128 bytes (little-endian float32) of the packed block."""
    return pack(params, zoom, shift).astype("<f4").tobytes()


def uniform_vec4s(params: dict, zoom, shift=(10.0, 10.0)) -> list:
    """The packed block as 8 tuples of 4 Python floats (for APIs taking vec4 values)."""
    a = pack(params, zoom, shift)
    return [tuple(float(x) for x in a[4 * i:4 * i + 4]) for i in range(SLOTS)]


# The generic build (no specialisation): every parameter set.
GENERIC_SPEC = {"PPTBF_SPEC_TILING": "-1", "PPTBF_SPEC_RELAX": "1", "PPTBF_SPEC_SUBDIV": "1",
                "PPTBF_SPEC_CELLULAR": "1", "PPTBF_SPEC_BOMB": "-1"}


def spec_defines(params: dict) -> dict:
    """``#define``s of the smallest compile-time specialisation of the library that evaluates
    ``params`` (see the PPTBF_SPEC_* macros of glsl/pptbf_lib.glsl). Same function, less code:
    the tiling family, relaxation, sub-division, the cellular window, the mixture family."""
    k = to_kernel(params)
    base, psi, _d, _n, nrelax, _rxy = tiling_info(k.tiling)
    classic = k.bomb not in (3, 4)
    fam = 1 if k.bomb in (1, 2) else (k.bomb if k.bomb in (3, 4) else 0)
    return {
        "PPTBF_SPEC_TILING": str(int(base)),
        "PPTBF_SPEC_RELAX": "1" if nrelax > 0 else "0",
        "PPTBF_SPEC_SUBDIV": "1" if float(psi) != 0.0 else "0",
        "PPTBF_SPEC_CELLULAR": "1" if (classic and float(k.blend) != 0.0) else "0",
        "PPTBF_SPEC_BOMB": str(int(fam)),
    }


# The resources of the Blender entry point glsl/pptbf_blender.comp, in the terms of
# gpu.types.GPUShaderCreateInfo (addon/blender/gpu_glsl.py declares them from this table; the
# glslang tests write the equivalent GLSL declarations for OpenGL and Vulkan). The parameter
# block is a uniform buffer because it fills the 128-byte push-constant limit by itself.
BLENDER_BLOCK_TYPEDEF = "struct PptbfBlock {\n" + "".join(
    f"  vec4 p{i};\n" for i in range(SLOTS)) + "};\n"
BLENDER_RESOURCES = (
    ("uniform_buf", 0, "PptbfBlock", "pptbf_block"),
    ("sampler", 0, "FLOAT_2D", "pptbf_perm_tex"),     # R32F 1024 x 1 (exact integers)
    ("sampler", 1, "FLOAT_2D", "pptbf_noise_tex"),    # R32F 1024 x 1
    ("image", 2, "RG32F", "FLOAT_2D", "pptbf_out"),   # write-only: (value, random) of a band
    ("push_constant", "IVEC2", "pptbf_origin"),       # first pixel of the band
    ("push_constant", "IVEC2", "pptbf_size"),         # W x H of the whole image
    ("push_constant", "VEC2", "pptbf_offset"),        # pixel offset: 0 (i/W) or 0.5 (centres)
)
BLENDER_LOCAL_SIZE = (8, 8, 1)

# The variants' extra resources (glsl/pptbf_blender.comp): points mode, periodic mode.
BLENDER_PERIOD_TYPEDEF = "struct PptbfPeriod {\n" + "".join(
    f"  vec4 q{i};\n" for i in range(PERIOD_SLOTS)) + "};\n"
BLENDER_POINTS_RESOURCES = (
    ("sampler", 2, "FLOAT_2D", "pptbf_coords"),       # RG32F: (u, v) of a band of points
)
BLENDER_PERIODIC_RESOURCES = (
    ("uniform_buf", 1, "PptbfPeriod", "pptbf_period"),  # slots 8 - 12 of pack(..., period)
)
# PPTBF_CELLS: the six per-cell channels (evaluators.CELL_CHANNELS) of each pptbf_out texel
BLENDER_CELLS_RESOURCES = (
    ("image", 3, "RGBA32F", "FLOAT_2D", "pptbf_cell0"),   # id, position x, y, cell uv x
    ("image", 4, "RG32F", "FLOAT_2D", "pptbf_cell1"),     # cell uv y, edge distance
)


def blender_resources(points: bool = False, periodic: bool = False, cells: bool = False) -> tuple:
    """(typedef source, resources) of a variant of the Blender entry."""
    typedef = BLENDER_BLOCK_TYPEDEF + (BLENDER_PERIOD_TYPEDEF if periodic else "")
    res = BLENDER_RESOURCES + (BLENDER_POINTS_RESOURCES if points else ()) \
        + (BLENDER_PERIODIC_RESOURCES if periodic else ()) \
        + (BLENDER_CELLS_RESOURCES if cells else ())
    return typedef, res
