# SPDX-License-Identifier: GPL-3.0-or-later
"""Backend names -> evaluators (``core.evaluators.Evaluator``) for the bake engine and the CLI.

``numpy``  the executable specification (always available);
``glsl``   the GLSL library: Blender's ``gpu`` module inside Blender, else a standalone
           OpenGL 4.3 context (moderngl + EGL; ``PPTBF_GLSL=harness`` forces it);
``osl``    the OSL shader baked by Cycles: in this Blender when running inside one, else in a
           bpy worker process of its own (the PyPI OpenImageIO of the CLI must not meet
           Blender's bundled one);
``auto``   glsl where an OpenGL 4.3 context (or Blender's ``gpu``) is available, else numpy.

No bpy or moderngl import at module level: each backend is loaded when asked for.
"""
from __future__ import annotations

import os
import sys

from .core.evaluators import NumpyEvaluator

__all__ = ["NAMES", "BackendUnavailable", "factory", "resolve", "open_evaluator", "inside_blender"]

NAMES = ("auto", "numpy", "glsl", "osl")


class BackendUnavailable(RuntimeError):
    """The backend cannot run here (module missing, no GPU context): one line."""


def inside_blender() -> bool:
    return "bpy" in sys.modules


def _glsl():
    if inside_blender() and os.environ.get("PPTBF_GLSL", "").lower() != "harness":
        from .blender import gpu_glsl
        try:
            gpu_glsl.ensure_context()
        except Exception as ex:   # noqa: BLE001 - no GPU backend in this Blender
            raise BackendUnavailable(f"Blender's gpu module has no context ({ex})") from None
        return gpu_glsl.BlenderGpuEvaluator
    from . import gpu_harness
    try:
        gpu_harness.context()
    except gpu_harness.HarnessError as ex:
        raise BackendUnavailable(str(ex)) from None
    return gpu_harness.HarnessEvaluator


def _osl():
    if inside_blender():
        from .blender import osl_bake
        return osl_bake.OslEvaluator
    import importlib.util
    if importlib.util.find_spec("bpy") is None:
        raise BackendUnavailable("the bpy module (Blender as a Python module) is not installed")
    from . import osl_client
    return osl_client.OslWorkerEvaluator


_LOADERS = {"numpy": lambda: NumpyEvaluator, "glsl": _glsl, "osl": _osl}


def factory(name: str):
    """The evaluator class of backend ``name`` (not auto); ``BackendUnavailable`` if it can't run."""
    n = str(name).strip().lower()
    if n not in _LOADERS:
        raise BackendUnavailable(f"unknown backend '{name}' (choose from {', '.join(NAMES)})")
    try:
        return _LOADERS[n]()
    except ImportError as ex:
        raise BackendUnavailable(f"backend '{n}' is not available ({ex})") from None


def resolve(name: str | None):
    """``(evaluator class, backend name)``; ``auto`` (and None) picks glsl, else numpy."""
    n = "auto" if name is None else str(name).strip().lower()
    if n != "auto":
        return factory(n), n
    try:
        return factory("glsl"), "glsl"
    except BackendUnavailable:
        return NumpyEvaluator, "numpy"


def open_evaluator(name, params, zoom, tables=None, period=None, shift=(10.0, 10.0)):
    cls, _ = resolve(name)
    return cls(params, zoom, tables, period, shift)
