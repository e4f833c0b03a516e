# SPDX-License-Identifier: GPL-3.0-or-later
"""Offscreen GLSL evaluation of the PPTBF through moderngl (optional dependency).

``render_glsl(params, size, domain="uv", tables=None, shift=(10, 10))`` runs the
GLSL library ``glsl/pptbf_lib.glsl`` through the compute entry point
``glsl/pptbf_harness.comp`` in a standalone OpenGL 4.3+ context (EGL first, so
that it works headless, e.g. on Mesa llvmpipe) and returns
``dict(pptbf=..., random=...)``: float32 arrays (size, size), ``[j, i]`` = the
value at ``(u, v) = (i/size, j/size)``.

moderngl is imported lazily (the rest of the add-on does not need it); one
context, one program per source and one pair of table textures per table set
are cached per process. Large images are dispatched in bands of rows so that no
single dispatch runs for long.
"""

from __future__ import annotations

import os
import threading

import numpy as np

__all__ = ["GLSL_DIR", "assemble", "render_glsl", "context", "compute_program", "gl_info",
           "HarnessError"]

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
    from .core.glsl_params import pack, spec_defines, zoom_for

    size = int(size)
    if size < 1:
        raise ValueError("size must be >= 1")
    zoom = zoom_for(params, size, domain)
    block = pack(params, zoom, shift)
    tables = _default_tables() if tables is None else tables
    defs = {} if precise else {"PPTBF_PRECISE": ""}
    if specialize:
        defs.update(spec_defines(params))
    defs.update(defines or {})
    with _lock:
        ctx = context()
        prog = compute_program(harness_source(defs))
        if "PPTBF_TABLES_TEXTURE" in defs:
            perm_tex, noise_tex = _table_textures(tables)
            perm_tex.use(location=0)
            noise_tex.use(location=1)
        else:
            perm_buf, noise_buf = _table_buffers(tables)
            perm_buf.bind_to_storage_buffer(0)
            noise_buf.bind_to_storage_buffer(1)
        out_v = ctx.texture((size, size), 1, dtype="f4")
        out_r = ctx.texture((size, size), 1, dtype="f4")
        try:
            out_v.bind_to_image(0, read=False, write=True)
            out_r.bind_to_image(1, read=False, write=True)
            if "uParams" in prog:   # unused trailing vec4s may be optimised away
                uparams = prog["uParams"]
                uparams.write(block[:4 * uparams.array_length].tobytes())
            prog["uSize"].value = (size, size)
            rows = max(8, (BAND_PIXELS // size) // 8 * 8)
            gx = (size + 7) // 8
            for y0 in range(0, size, rows):
                h = min(rows, size - y0)
                prog["uOrigin"].value = (0, y0)
                prog.run(gx, (h + 7) // 8, 1)
                ctx.finish()
            ctx.memory_barrier()
            v = np.frombuffer(out_v.read(), dtype=np.float32).reshape(size, size).copy()
            r = np.frombuffer(out_r.read(), dtype=np.float32).reshape(size, size).copy()
        finally:
            out_v.release()
            out_r.release()
    return {"pptbf": v, "random": r}
