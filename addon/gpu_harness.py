# SPDX-License-Identifier: GPL-3.0-or-later
"""Offscreen GLSL evaluation of the PPTBF through moderngl (optional dependency).

``render_glsl(params, size, domain="uv", tables=None, shift=(10, 10))`` runs the
GLSL library ``glsl/pptbf_lib.glsl`` through the compute entry point
``glsl/pptbf_harness.comp`` in a standalone OpenGL 4.3+ context (EGL first, so
that it works headless, e.g. on Mesa llvmpipe) and returns
``dict(pptbf=..., random=...)``: float32 arrays (size, size), ``[j, i]`` = the
value at ``(u, v) = (i/size, j/size)``. ``HarnessEvaluator`` is the same as a bake-engine
evaluator (``core.evaluators.Evaluator``: bands at a pixel offset, arbitrary points, the
periodic mode, the per-cell outputs with ``cells=True``: the ``PPTBF_CELLS`` build).

moderngl is imported lazily (the rest of the add-on does not need it); one
context, one program per source and one pair of table textures per table set
are cached per process. Large images are dispatched in bands of rows so that no
single dispatch runs for long.
"""

from __future__ import annotations

import os
import threading

import numpy as np

from .core.evaluators import Evaluator, empty_band

__all__ = ["GLSL_DIR", "assemble", "render_glsl", "context", "compute_program", "gl_info",
           "HarnessError", "HarnessEvaluator"]

GLSL_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "glsl")
LIB_FILE = "pptbf_lib.glsl"
HARNESS_FILE = "pptbf_harness.comp"
LIB_MARKER = "#pragma pptbf_lib"
GLSL_VERSION = "#version 430"

# A dispatch covers at most this many pixels (about 0.1-1 s on a 2-core llvmpipe).
BAND_PIXELS = 128 * 1024

_lock = threading.RLock()
_state = {"ctx": None, "programs": {}, "tables": {}}


class HarnessError(RuntimeError):
    """moderngl missing, no OpenGL 4.3 context, or a shader that does not compile."""


def _read(name: str) -> str:
    with open(os.path.join(GLSL_DIR, name), encoding="utf-8") as f:
        return f.read()


def assemble(entry: str, defines: dict | None = None, version: str = GLSL_VERSION,
             lib: str | None = None) -> str:
    """``#version`` + ``#define``s + ``entry`` with the line ``#pragma pptbf_lib`` replaced by the
    library. ``entry`` is GLSL source text (not a path); ``version`` None: no ``#version`` line
    (Blender's ``GPUShaderCreateInfo`` writes its own)."""
    lines = entry.split("\n")
    at = [n for n, ln in enumerate(lines) if ln.strip() == LIB_MARKER]
    if len(at) != 1:
        raise ValueError(f"entry point must have exactly one line {LIB_MARKER!r}")
    lib = _read(LIB_FILE) if lib is None else lib
    head = [] if version is None else [version]
    for k, v in (defines or {}).items():
        head.append(f"#define {k} {v}".rstrip())
    lines[at[0]] = lib
    return "\n".join(head + lines)


def harness_source(defines: dict | None = None) -> str:
    return assemble(_read(HARNESS_FILE), defines)


def context():
    """The process-wide standalone moderngl context (created on first use)."""
    with _lock:
        if _state["ctx"] is None:
            try:
                import moderngl
            except ImportError as ex:   # pragma: no cover - depends on the environment
                raise HarnessError("moderngl is not installed (pip install moderngl)") from ex
            errors = []
            ctx = None
            for kwargs in ({"backend": "egl"}, {}):
                try:
                    ctx = moderngl.create_context(standalone=True, require=430, **kwargs)
                    break
                except Exception as ex:   # noqa: BLE001 - report every backend tried
                    errors.append(f"{kwargs or 'default'}: {ex}")
            if ctx is None:
                raise HarnessError("no OpenGL 4.3 context: " + "; ".join(errors))
            _state["ctx"] = ctx
        return _state["ctx"]


def gl_info() -> dict:
    ctx = context()
    return {k: ctx.info[k] for k in ("GL_VENDOR", "GL_RENDERER", "GL_VERSION")}


def compute_program(source: str):
    """Compile (once per source text) a compute shader."""
    with _lock:
        prog = _state["programs"].get(source)
        if prog is None:
            ctx = context()
            try:
                prog = ctx.compute_shader(source)
            except Exception as ex:   # moderngl.Error
                raise HarnessError(f"compute shader does not compile: {ex}") from ex
            _state["programs"][source] = prog
        return prog


def _table_textures(tables):
    """1024 x 1 textures (R32I permutation, R32F noise) of a table set (cached)."""
    import moderngl
    key = ("tex", np.asarray(tables.perm, np.int32).tobytes(),
           np.asarray(tables.noise, np.float32).tobytes())
    with _lock:
        tex = _state["tables"].get(key)
        if tex is None:
            ctx = context()
            perm = ctx.texture((1024, 1), 1, key[1], dtype="i4")
            noise = ctx.texture((1024, 1), 1, key[2], dtype="f4")
            for t in (perm, noise):
                t.filter = (moderngl.NEAREST, moderngl.NEAREST)
                t.repeat_x = False
                t.repeat_y = False
            tex = (perm, noise)
            _state["tables"][key] = tex
        return tex


def _table_buffers(tables):
    """Storage buffers (int32[1024] permutation, float32[1024] noise) of a table set (cached)."""
    key = ("ssbo", np.asarray(tables.perm, np.int32).tobytes(),
           np.asarray(tables.noise, np.float32).tobytes())
    with _lock:
        buf = _state["tables"].get(key)
        if buf is None:
            ctx = context()
            buf = (ctx.buffer(key[1]), ctx.buffer(key[2]))
            _state["tables"][key] = buf
        return buf


def _default_tables():
    from .core.tables import project_tables
    return project_tables()


class HarnessEvaluator(Evaluator):
    """The GLSL library as a bake-engine evaluator (``core.evaluators.Evaluator``) on the
    standalone context: one program per specialisation (compiled once per process, shared by
    ``grid`` and ``points``), the table buffers cached per table set.

    ``grid`` = one dispatch per at most :data:`BAND_PIXELS` pixels into a band image, read
    back; ``points`` = the same program in points mode (coordinates from a storage buffer).
    ``period`` (a ``periodic.Period``) builds the library with ``PPTBF_PERIODIC 1``; ``cells``
    with ``PPTBF_CELLS 1``: ``grid`` and ``points`` also return the six per-cell channels
    (``core.evaluators.CELL_CHANNELS``), float32 ``(6,) + shape``.
    ``precise`` / ``specialize`` / ``defines``: as :func:`render_glsl`.
    """

    name = "glsl"
    band_pixels = BAND_PIXELS

    def __init__(self, params, zoom, tables=None, period=None, shift=(10.0, 10.0), cells=False,
                 precise: bool = True, specialize: bool = True, defines: dict | None = None):
        from .core.glsl_params import SLOTS, pack, spec_defines
        super().__init__(params, zoom, tables, period, shift, cells)
        block = pack(params, self.zoom, self.shift, period)
        self._params = block[:4 * SLOTS]
        self._period = block[4 * SLOTS:]
        defs = {} if precise else {"PPTBF_PRECISE": ""}
        if specialize:
            defs.update(spec_defines(params))
        if period is not None:
            defs["PPTBF_PERIODIC"] = "1"
        if self.cells:
            defs["PPTBF_CELLS"] = "1"
        defs.update(defines or {})
        self._textures = "PPTBF_TABLES_TEXTURE" in defs
        self._tabs = _default_tables() if tables is None else tables
        self._prog = compute_program(harness_source(defs))

    def _bind(self, size, offset, count):
        """Tables and uniforms of this evaluator (the program may be shared with others)."""
        prog = self._prog
        if self._textures:
            for loc, tex in enumerate(_table_textures(self._tabs)):
                tex.use(location=loc)
        else:
            for loc, buf in enumerate(_table_buffers(self._tabs)):
                buf.bind_to_storage_buffer(loc)
        _set(prog, "uParams", self._params)
        _set(prog, "uPeriod", self._period)
        for name, value in (("uSize", (size, size)), ("uOffset", (offset, offset)),
                            ("uPoints", count), ("uOrigin", (0, 0))):
            if name in prog:   # unused uniforms are optimised away
                prog[name].value = value

    def grid(self, size: int, j0: int, j1: int, offset: float = 0.0):
        size, j0, j1, value, random, *cells = empty_band(size, j0, j1, self.cells)
        out = (value, random, *cells)
        if j1 == j0:
            return out
        rows = min(j1 - j0, max(8, (BAND_PIXELS // size) // 8 * 8))
        with _lock:
            ctx = context()
            self._bind(size, float(np.float32(offset)), 0)
            # value, random (r32f); with cells (id, x, y, cell uv x) rgba32f, (uv y, edge) rg32f
            images = [ctx.texture((size, rows), n, dtype="f4")
                      for n in ((1, 1, 4, 2) if self.cells else (1, 1))]
            try:
                for unit, tex in enumerate(images):
                    tex.bind_to_image(unit, read=False, write=True)
                for y0 in range(j0, j1, rows):
                    h = min(rows, j1 - y0)
                    self._prog["uOrigin"].value = (0, y0)
                    self._prog.run((size + 7) // 8, (h + 7) // 8, 1)
                    ctx.memory_barrier()
                    band = slice(y0 - j0, y0 - j0 + h)
                    value[band] = _rows(images[0], size, h)
                    random[band] = _rows(images[1], size, h)
                    if self.cells:
                        c0, c1 = _rows(images[2], size, h, 4), _rows(images[3], size, h, 2)
                        cells[0][:, band] = np.concatenate([c0, c1], axis=2).transpose(2, 0, 1)
            finally:
                for tex in images:
                    tex.release()
        return out

    def points(self, u, v):
        u = np.asarray(u, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        if u.shape != v.shape:
            raise ValueError(f"points: u and v shapes differ ({u.shape}, {v.shape})")
        uv = np.ascontiguousarray(np.stack([u.ravel(), v.ravel()], axis=1))
        out = np.empty_like(uv)
        cells = np.empty((len(uv), 8), np.float32) if self.cells else None
        with _lock:
            ctx = context()
            for s0 in range(0, len(uv), BAND_PIXELS):
                chunk = uv[s0:s0 + BAND_PIXELS]
                n = len(chunk)
                self._bind(1, 0.0, n)
                bufs = [ctx.buffer(chunk.tobytes()), ctx.buffer(reserve=chunk.nbytes)]
                if self.cells:   # two vec4 per point: cell0, (cell1, 0, 0)
                    bufs.append(ctx.buffer(reserve=n * 32))
                try:
                    for binding, buf in enumerate(bufs, start=2):
                        buf.bind_to_storage_buffer(binding)
                    self._prog.run((n + 63) // 64, 1, 1)
                    ctx.memory_barrier()
                    out[s0:s0 + n] = np.frombuffer(bufs[1].read(), np.float32).reshape(n, 2)
                    if self.cells:
                        cells[s0:s0 + n] = np.frombuffer(bufs[2].read(), np.float32).reshape(n, 8)
                finally:
                    for buf in bufs:
                        buf.release()
        value, random = out[:, 0].reshape(u.shape).copy(), out[:, 1].reshape(u.shape).copy()
        if cells is None:
            return value, random
        return value, random, np.ascontiguousarray(cells[:, :6].T).reshape((6,) + u.shape)


def _set(prog, name, values):
    """Write float32 ``values`` to the vec4 array uniform ``name`` (trailing unused vec4s may
    be optimised away; an absent uniform is skipped)."""
    if name in prog and len(values):
        arr = prog[name]
        arr.write(np.asarray(values, np.float32)[:4 * arr.array_length].tobytes())


def _rows(tex, width, h, channels=1):
    """The first h rows of a band image: (h, width) for r32f, (h, width, channels) else."""
    data = np.frombuffer(tex.read(), dtype=np.float32)
    if channels == 1:
        return data.reshape(-1, width)[:h]
    return data.reshape(-1, width, channels)[:h]


def render_glsl(params: dict, size: int, domain: str = "uv", tables=None, shift=(10.0, 10.0),
                precise: bool = True, specialize: bool = True, defines: dict | None = None) -> dict:
    """Evaluate the PPTBF on a size x size grid with the GLSL library.

    ``params``: parameter dict (schema names, file values). ``domain``: "uv" (zoom = 400/R) or
    "paper" (zoom = size/R). ``tables``: object with ``.perm`` (int32 (1024,)) and ``.noise``
    (float32 (1024,)); None = the project tables. Returns ``dict(pptbf, random)``, float32
    (size, size), ``[j, i]`` = value at (i/size, j/size).

    ``precise``: False defines PPTBF_PRECISE empty (no ``precise`` on the seed arithmetic; the
    library's other exact parts, PPTBF_EXACT, stay). On llvmpipe both give the same image (it
    never contracts a*b + c). ``specialize``: compile the library for the class of
    ``params`` (``glsl_params.spec_defines``: same function, less code, ~2x faster on llvmpipe;
    one program per class, cached); False: the generic build. ``defines``: extra ``#define``s.
    """
    from .core.glsl_params import zoom_for

    size = int(size)
    if size < 1:
        raise ValueError("size must be >= 1")
    ev = HarnessEvaluator(params, zoom_for(params, size, domain), tables, None, shift, False,
                          precise=precise, specialize=specialize, defines=defines)
    v, r = ev.grid(size, 0, size, 0.0)
    return {"pptbf": v, "random": r}
