# SPDX-License-Identifier: GPL-3.0-or-later
"""The GLSL PPTBF in Blender's ``gpu`` module (compute shader, ``GPUShaderCreateInfo``).

The same library as the standalone harness (``glsl/pptbf_lib.glsl``) behind the entry point
``glsl/pptbf_blender.comp``; the resources are declared here so that Blender emits them for
its backend (OpenGL, Vulkan, Metal):

* the 128-byte parameter block (``core.glsl_params.pack``) in a uniform buffer -- it fills the
  push-constant limit alone, and the band origin, image size and pixel offset are push
  constants;
* the permutation and noise tables as 1024x1 R32F textures (Python uploads float data only;
  the permutation's integers are exact in float32);
* a write-only RG32F image of one band of rows (value, random), read back after each
  dispatch: a band is the unit of work, so a caller can spread a large image over several
  event-loop ticks (:class:`Job`) and the GPU never runs one long dispatch.

Everything here must run in Blender's main thread with a GPU context: in the UI always; in
background mode (``blender -b``, the bpy module) only after the GPU has been initialised --
by any render with a GPU engine, or :func:`ensure_context` (a 4x4 Workbench render).
:func:`available` says whether it can run now.

One shader per compile-time specialisation (``glsl_params.spec_defines``) and one pair of
table textures per table set are kept for the session. Compiling a specialisation takes
0.5-60 s on a CPU rasteriser (Mesa caches it on disk) and well under a second on a GPU.
"""

from __future__ import annotations

import threading
import time

import numpy as np

import bpy

from ..core.glsl_params import (BLENDER_BLOCK_TYPEDEF, BLENDER_LOCAL_SIZE, BLENDER_RESOURCES,
                                 pack, spec_defines, zoom_for)
from .. import gpu_harness

__all__ = ["available", "ensure_context", "Job", "render", "GPUUnavailable", "backend_info",
           "band_pixels_for"]

ENTRY_FILE = "pptbf_blender.comp"
INIT_SCENE = ".PPTBF GPU init"   # the empty scene of ensure_context (render handlers skip it)
LOCAL = BLENDER_LOCAL_SIZE[0]   # local group size (8 x 8 invocations)
BAND_PIXELS = 64 * 1024         # pixels per dispatch: ~20-200 ms on a 2-core llvmpipe

_state = {"ok": None, "shaders": {}, "tables": {}, "rate": None, "broken": None}


class GPUUnavailable(RuntimeError):
    """No GPU context here (background mode before initialisation, or not the main thread)."""


def _gpu():
    import gpu   # Blender's module; imported lazily so that the add-on loads without it
    return gpu


def available() -> bool:
    """Whether the ``gpu`` module can run shaders now (main thread, GPU context)."""
    if threading.current_thread() is not threading.main_thread():
        return False
    if _state["broken"]:
        return False     # a shader failed to compile here: callers use numpy instead
    if _state["ok"]:
        return True
    try:
        gpu = _gpu()
        if not hasattr(gpu, "compute"):
            return False       # Blender without Python compute shaders
        gpu.types.GPUTexture((1, 1), format='R32F')
    except Exception:   # "not available in background mode", no GPU backend
        return False
    _state["ok"] = True
    return True


def ensure_context() -> None:
    """Make :func:`available` true in background mode: render a 4x4 image of an empty
    temporary scene with Workbench (about a second on llvmpipe; the scene is removed)."""
    if available():
        return
    if not bpy.app.background:
        raise GPUUnavailable("the GPU module is not usable here (not in Blender's main thread?)")
    scene = bpy.data.scenes.new(INIT_SCENE)
    cam = bpy.data.cameras.new(INIT_SCENE)
    obj = bpy.data.objects.new(INIT_SCENE, cam)
    try:
        scene.collection.objects.link(obj)
        scene.camera = obj
        scene.render.engine = 'BLENDER_WORKBENCH'
        scene.render.resolution_x = scene.render.resolution_y = 4
        scene.render.resolution_percentage = 100
        bpy.ops.render.render(write_still=False, scene=scene.name)
    finally:
        bpy.data.objects.remove(obj)
        bpy.data.cameras.remove(cam)
        bpy.data.scenes.remove(scene)
    if not available():
        raise GPUUnavailable("the GPU could not be initialised (a Workbench render did not "
                             "create a GPU context)")


def backend_info() -> dict:
    gpu = _gpu()
    return {"backend": gpu.platform.backend_type_get(), "vendor": gpu.platform.vendor_get(),
            "renderer": gpu.platform.renderer_get(), "version": gpu.platform.version_get()}


def _source(defines: dict) -> str:
    entry = gpu_harness._read(ENTRY_FILE)
    return gpu_harness.assemble(entry, defines, version=None)


def _defines(params, specialize: bool) -> dict:
    gpu = _gpu()
    defs = {}
    if gpu.platform.backend_type_get() == 'METAL':
        # MSL has no `precise`; Metal keeps IEEE semantics without fast-math (glsl/README.md).
        defs.update({"PPTBF_PRECISE": "", "PPTBF_EXACT": ""})
    if specialize:
        defs.update(spec_defines(params))
    return defs


def shader(defines: dict):
    """The compute shader of a specialisation (compiled once per session)."""
    key = tuple(sorted(defines.items()))
    sh = _state["shaders"].get(key)
    if sh is None:
        gpu = _gpu()
        info = gpu.types.GPUShaderCreateInfo()
        info.typedef_source(BLENDER_BLOCK_TYPEDEF)
        for kind, *args in BLENDER_RESOURCES:
            if kind == "image":
                info.image(*args, qualifiers={'WRITE'})
            else:
                getattr(info, kind)(*args)
        info.local_group_size(*BLENDER_LOCAL_SIZE)
        info.compute_source(_source(defines))
        try:
            sh = gpu.shader.create_from_info(info)
        except Exception as ex:
            # A driver that rejects the shader: say it once, then never try again this
            # session (available() turns False, the preview falls back to numpy).
            _state["broken"] = f"{type(ex).__name__}: {ex}"
            print(f"PPTBF: the GLSL shader does not compile on this GPU ({_state['broken']}); "
                  f"previews use the CPU reference")
            raise GPUUnavailable(_state["broken"]) from ex
        _state["shaders"][key] = sh
    return sh


def _float_texture(values):
    gpu = _gpu()
    data = np.asarray(values, dtype=np.float32).ravel()
    buf = gpu.types.Buffer('FLOAT', data.size, data.tolist())
    return gpu.types.GPUTexture((data.size, 1), format='R32F', data=buf)


def _table_textures(tables):
    perm = np.asarray(tables.perm, np.int32)
    noise = np.asarray(tables.noise, np.float32)
    key = perm.tobytes() + noise.tobytes()
    tex = _state["tables"].get(key)
    if tex is None:
        tex = (_float_texture(perm.astype(np.float32)), _float_texture(noise))
        _state["tables"][key] = tex
    return tex


def band_pixels_for(seconds: float) -> int:
    """Pixels per band so that one band takes about ``seconds`` on this GPU (from the
    throughput of the bands rendered so far; :data:`BAND_PIXELS` before any)."""
    rate = _state["rate"]
    if rate is None:
        return BAND_PIXELS
    return int(min(4 * 1024 * 1024, max(LOCAL * LOCAL * 16, rate * seconds)))


def _record_rate(pixels: int, seconds: float) -> None:
    if seconds <= 0:
        return
    r = pixels / seconds
    old = _state["rate"]
    _state["rate"] = r if old is None else 0.7 * old + 0.3 * r


def _read_rg(tex, rows: int, width: int) -> np.ndarray:
    """(rows, width, 2) float32 of an RG32F texture. The Buffer that ``read()`` returns is
    C-ordered in memory but reports reversed strides to numpy (Blender 4.5, 5.0), so the
    memory is viewed with the strides it really has."""
    buf = tex.read()
    a = np.asarray(buf)
    if a.size != rows * width * 2:
        raise RuntimeError(f"GPU read-back has {a.size} values, expected {rows * width * 2}")
    c = np.lib.stride_tricks.as_strided(a, shape=(rows, width, 2),
                                        strides=(width * 8, 8, 4))
    return np.array(c, dtype=np.float32, copy=True)


class Job:
    """A banded render: ``step()`` evaluates the next band of rows (one dispatch + read-back);
    ``done`` when every row is filled; ``pptbf`` and ``random`` are the float32 (H, W)
    results, ``[j, i]`` = value at ``((i + offset)/W, (j + offset)/H)``.

    ``domain``: "uv" (zoom = 400/R: the pattern on UV [0,1]^2) or "paper" (zoom = size/R).
    ``offset``: 0 = the kernel's pixel positions i/W (CLI, bake, oracle); 0.5 = pixel centres
    (the node's preview image). ``tables``: ``.perm``/``.noise``; None = the project tables.
    """

    def __init__(self, params, size, domain="uv", tables=None, shift=(10.0, 10.0),
                 offset=0.0, specialize=True, band_pixels=BAND_PIXELS):
        if not available():
            raise GPUUnavailable("Blender's GPU module is not available here "
                                 "(background mode before GPU initialisation?)")
        self.size = int(size)
        if self.size < 1:
            raise ValueError("size must be >= 1")
        if tables is None:
            from ..core.tables import project_tables
            tables = project_tables()
        gpu = _gpu()
        self._shader = shader(_defines(params, specialize))
        self._perm, self._noise = _table_textures(tables)
        block = pack(params, zoom_for(params, self.size, domain), shift)
        self._ubo = gpu.types.GPUUniformBuf(gpu.types.Buffer('FLOAT', block.size, block.tolist()))
        self._offset = (float(offset), float(offset))
        self.rows = max(LOCAL, (max(1, band_pixels // self.size)) // LOCAL * LOCAL)
        self.rows = min(self.rows, (self.size + LOCAL - 1) // LOCAL * LOCAL)
        self._band = gpu.types.GPUTexture((self.size, self.rows), format='RG32F')
        self.pptbf = np.empty((self.size, self.size), np.float32)
        self.random = np.empty((self.size, self.size), np.float32)
        self.next_row = 0

    @property
    def done(self) -> bool:
        return self.next_row >= self.size

    @property
    def progress(self) -> float:
        return min(1.0, self.next_row / self.size)

    def step(self) -> bool:
        """Render the next band; returns ``done``."""
        if self.done:
            return True
        gpu = _gpu()
        t0 = time.perf_counter()
        y0 = self.next_row
        h = min(self.rows, self.size - y0)
        sh = self._shader
        sh.bind()
        sh.uniform_block("pptbf_block", self._ubo)
        sh.uniform_sampler("pptbf_perm_tex", self._perm)
        sh.uniform_sampler("pptbf_noise_tex", self._noise)
        sh.image("pptbf_out", self._band)
        sh.uniform_int("pptbf_origin", (0, y0))
        sh.uniform_int("pptbf_size", (self.size, self.size))
        sh.uniform_float("pptbf_offset", self._offset)
        gpu.compute.dispatch(sh, (self.size + LOCAL - 1) // LOCAL, (h + LOCAL - 1) // LOCAL, 1)
        rg = _read_rg(self._band, self.rows, self.size)   # waits for the dispatch
        self.pptbf[y0:y0 + h] = rg[:h, :, 0]
        self.random[y0:y0 + h] = rg[:h, :, 1]
        self.next_row = y0 + h
        _record_rate(self.size * h, time.perf_counter() - t0)
        return self.done

    def run(self, cancelled=None):
        while not self.step():
            if cancelled is not None and cancelled():
                return None
        return self.pptbf, self.random


def render(params, size, domain="uv", tables=None, shift=(10.0, 10.0), offset=0.0,
           specialize=True) -> dict:
    """Evaluate the PPTBF on a size x size grid in Blender's GPU module (main thread).
    Returns ``dict(pptbf, random)`` like ``gpu_harness.render_glsl`` (with offset 0)."""
    job = Job(params, size, domain, tables, shift, offset, specialize)
    job.run()
    return {"pptbf": job.pptbf, "random": job.random}


def release() -> None:
    """Drop the shaders and table textures (unregister); forget a compile failure."""
    _state["shaders"].clear()
    _state["tables"].clear()
    _state["broken"] = None
