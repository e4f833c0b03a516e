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
  event-loop ticks (:class:`Job`) and the GPU never runs one long dispatch;
* variants (``glsl_params.blender_resources``): points mode (``PPTBF_POINTS``: the (u, v) of
  a band of points in an RG32F texture), the periodic mode (``PPTBF_PERIODIC``: the period
  slots in a second uniform buffer) and the per-cell outputs (``PPTBF_CELLS``: two more
  write-only images, RGBA32F and RG32F, read back with the band).

:class:`BlenderGpuEvaluator` is the bake engine's evaluator (``core.evaluators.Evaluator``)
on top of these; :class:`Job` and :func:`render` are the banded preview / CLI renders.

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

from ..core.evaluators import Evaluator, empty_band
from ..core.glsl_params import (BLENDER_LOCAL_SIZE, SLOTS, blender_resources, pack,
                                 spec_defines, zoom_for)
from .. import gpu_harness

__all__ = ["available", "ensure_context", "Job", "render", "GPUUnavailable", "backend_info",
           "band_pixels_for", "BlenderGpuEvaluator"]

ENTRY_FILE = "pptbf_blender.comp"
INIT_SCENE = ".PPTBF GPU init"   # the empty scene of ensure_context (render handlers skip it)
LOCAL = BLENDER_LOCAL_SIZE[0]   # local group size (8 x 8 invocations)
BAND_PIXELS = 64 * 1024         # pixels per dispatch: ~20-200 ms on a 2-core llvmpipe
POINTS_WIDTH = 256              # points mode: a band of points is a 256-wide RG32F image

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
        typedef, resources = blender_resources("PPTBF_POINTS" in defines,
                                               defines.get("PPTBF_PERIODIC") == "1",
                                               defines.get("PPTBF_CELLS") == "1")
        info.typedef_source(typedef)
        for kind, *args in resources:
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


def _uniform_buf(values):
    gpu = _gpu()
    data = np.asarray(values, dtype=np.float32).ravel()
    return gpu.types.GPUUniformBuf(gpu.types.Buffer('FLOAT', data.size, data.tolist()))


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


def _read_rg(tex, rows: int, width: int, channels: int = 2) -> np.ndarray:
    """(rows, width, channels) float32 of an RG32F (RGBA32F: channels 4) texture. The Buffer
    that ``read()`` returns is C-ordered in memory but reports reversed strides to numpy
    (Blender 4.5, 5.0), so the memory is viewed with the strides it really has."""
    buf = tex.read()
    a = np.asarray(buf)
    if a.size != rows * width * channels:
        raise RuntimeError(f"GPU read-back has {a.size} values, expected "
                           f"{rows * width * channels}")
    c = np.lib.stride_tricks.as_strided(a, shape=(rows, width, channels),
                                        strides=(width * 4 * channels, 4 * channels, 4))
    return np.array(c, dtype=np.float32, copy=True)


class BlenderGpuEvaluator(Evaluator):
    """The GLSL library in Blender's ``gpu`` module as a bake-engine evaluator
    (``core.evaluators.Evaluator``): ``grid`` = one dispatch + read-back per band of at most
    ``band_pixels`` pixels, ``points`` = the ``PPTBF_POINTS`` variant (compiled on first use),
    ``period`` = the ``PPTBF_PERIODIC`` variants, ``cells`` = the ``PPTBF_CELLS`` variants
    (``grid`` / ``points`` also return the six ``CELL_CHANNELS``). Main thread only, with a
    GPU context (:func:`ensure_context` in background mode). Shaders and table textures are cached for the
    session; the band textures for the evaluator."""

    name = "glsl"
    band_pixels = BAND_PIXELS

    def __init__(self, params, zoom, tables=None, period=None, shift=(10.0, 10.0), cells=False,
                 specialize: bool = True, band_pixels: int | None = None):
        if not available():
            raise GPUUnavailable("Blender's GPU module is not available here "
                                 "(background mode before GPU initialisation?)")
        super().__init__(params, zoom, tables, period, shift, cells)
        if tables is None:
            from ..core.tables import project_tables
            tables = project_tables()
        if band_pixels is not None:
            self.band_pixels = int(band_pixels)
        self._defs = _defines(params, specialize)
        if period is not None:
            self._defs["PPTBF_PERIODIC"] = "1"
        if self.cells:
            self._defs["PPTBF_CELLS"] = "1"
        self._shaders = {False: shader(self._defs)}
        self._perm, self._noise = _table_textures(tables)
        block = pack(params, self.zoom, self.shift, period)
        self._ubo = _uniform_buf(block[:4 * SLOTS])
        self._period_ubo = _uniform_buf(block[4 * SLOTS:]) if period is not None else None
        self._bands = {}

    def _shader(self, points: bool):
        sh = self._shaders.get(points)
        if sh is None:
            sh = self._shaders[points] = shader(dict(self._defs, PPTBF_POINTS="1"))
        return sh

    def _band(self, width: int, rows: int):
        """The band's images: pptbf_out (RG32F), with cells pptbf_cell0 / 1 (RGBA32F, RG32F)."""
        texs = self._bands.get((width, rows))
        if texs is None:
            formats = ('RG32F', 'RGBA32F', 'RG32F') if self.cells else ('RG32F',)
            texs = self._bands[(width, rows)] = tuple(
                _gpu().types.GPUTexture((width, rows), format=f) for f in formats)
        return texs

    def _dispatch(self, sh, band, origin, size, offset, w, h, rows, coords=None):
        """One band: bind, dispatch (w x h invocations), read back (rows x w x 2; with cells
        rows x w x 8: value, random and the six cell channels)."""
        gpu = _gpu()
        sh.bind()
        if coords is not None:
            sh.uniform_sampler("pptbf_coords", coords)
        sh.uniform_block("pptbf_block", self._ubo)
        if self._period_ubo is not None:
            sh.uniform_block("pptbf_period", self._period_ubo)
        sh.uniform_sampler("pptbf_perm_tex", self._perm)
        sh.uniform_sampler("pptbf_noise_tex", self._noise)
        sh.image("pptbf_out", band[0])
        if self.cells:
            sh.image("pptbf_cell0", band[1])
            sh.image("pptbf_cell1", band[2])
        sh.uniform_int("pptbf_origin", origin)
        sh.uniform_int("pptbf_size", size)
        if offset is not None:   # the points variant has no pixel offset
            sh.uniform_float("pptbf_offset", offset)
        gpu.compute.dispatch(sh, (w + LOCAL - 1) // LOCAL, (h + LOCAL - 1) // LOCAL, 1)
        out = _read_rg(band[0], rows, size[0])   # waits for the dispatch
        if not self.cells:
            return out
        return np.concatenate([out, _read_rg(band[1], rows, size[0], 4),
                               _read_rg(band[2], rows, size[0])], axis=2)

    def grid(self, size: int, j0: int, j1: int, offset: float = 0.0):
        size, j0, j1, value, random, *cells = empty_band(size, j0, j1, self.cells)
        if j1 == j0:
            return (value, random, *cells)
        rows = max(LOCAL, (max(1, self.band_pixels // size)) // LOCAL * LOCAL)
        rows = min(rows, (j1 - j0 + LOCAL - 1) // LOCAL * LOCAL)
        sh = self._shader(False)
        off = (float(offset), float(offset))
        for y0 in range(j0, j1, rows):
            h = min(rows, j1 - y0)
            t0 = time.perf_counter()
            rg = self._dispatch(sh, self._band(size, rows), (0, y0), (size, size), off,
                                size, h, rows)
            value[y0 - j0:y0 - j0 + h] = rg[:h, :, 0]
            random[y0 - j0:y0 - j0 + h] = rg[:h, :, 1]
            if self.cells:
                cells[0][:, y0 - j0:y0 - j0 + h] = rg[:h, :, 2:].transpose(2, 0, 1)
            _record_rate(size * h, time.perf_counter() - t0)
        return (value, random, *cells)

    def points(self, u, v):
        u = np.asarray(u, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        if u.shape != v.shape:
            raise ValueError(f"points: u and v shapes differ ({u.shape}, {v.shape})")
        uv = np.stack([u.ravel(), v.ravel()], axis=1)
        n = len(uv)
        out = np.empty((n, 8 if self.cells else 2), np.float32)
        width = POINTS_WIDTH
        rows = max(1, min(self.band_pixels // width, (n + width - 1) // width))
        sh = self._shader(True)
        gpu = _gpu()
        band = self._band(width, rows)
        for s0 in range(0, n, width * rows):
            chunk = np.zeros((rows * width, 2), np.float32)   # padding: (0, 0), discarded
            m = min(width * rows, n - s0)
            chunk[:m] = uv[s0:s0 + m]
            coords = gpu.types.GPUTexture((width, rows), format='RG32F', data=gpu.types.Buffer(
                'FLOAT', chunk.size, chunk.ravel().tolist()))
            rg = self._dispatch(sh, band, (0, 0), (width, rows), None, width, rows, rows, coords)
            out[s0:s0 + m] = rg.reshape(-1, out.shape[1])[:m]
        value, random = out[:, 0].reshape(u.shape), out[:, 1].reshape(u.shape)
        if not self.cells:
            return value, random
        return value, random, np.ascontiguousarray(out[:, 2:].T).reshape((6,) + u.shape)

    def close(self) -> None:
        self._bands.clear()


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
        self.size = int(size)
        if self.size < 1:
            raise ValueError("size must be >= 1")
        self._ev = BlenderGpuEvaluator(params, zoom_for(params, self.size, domain), tables,
                                       None, shift, specialize=specialize,
                                       band_pixels=band_pixels)
        self._offset = float(offset)
        self.rows = max(LOCAL, (max(1, band_pixels // self.size)) // LOCAL * LOCAL)
        self.rows = min(self.rows, (self.size + LOCAL - 1) // LOCAL * LOCAL)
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
        y0 = self.next_row
        h = min(self.rows, self.size - y0)
        v, r = self._ev.grid(self.size, y0, y0 + h, self._offset)
        self.pptbf[y0:y0 + h] = v
        self.random[y0:y0 + h] = r
        self.next_row = y0 + h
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
