# SPDX-License-Identifier: GPL-3.0-or-later
"""The preset library of the PPTBF panel: built-in presets and the user's own.

* **Built-in**: ``presets/*.json`` of the extension (read only).
* **User**: JSON presets in the extension's user directory,
  ``bpy.utils.extension_path_user(<package>, path="presets")`` (e.g.
  ``~/.config/blender/4.2/extensions/.user/user_default/pptbf/presets/``); when the code
  does not run as an extension package (``bl_ext.*``, e.g. installed as a legacy add-on)
  the folder is ``<user scripts>/presets/pptbf/``
  (``bpy.utils.user_resource('SCRIPTS', path="presets/pptbf")``), and a temporary folder
  if even that is unavailable.

Presets are data: JSON read and written by ``addon.core.params_io`` (validated against
the schema), never executed. A user preset's file name is a slug of its name
(``"My Bricks" -> my_bricks.json``); the display name is the preset's ``name`` field.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass

import bpy

from ..core import params_io, preset_paths
from ..core.errors import ParamError
from . import preferences

__all__ = ["Preset", "BUILTIN_DIR", "builtin_dir", "user_dir", "list_presets", "get_preset",
           "save_user_preset", "remove_user_preset", "preset_stem", "load", "BUILTIN", "USER"]

BUILTIN = "BUILTIN"
USER = "USER"

BUILTIN_DIR = preset_paths.BUILTIN_DIR


@dataclass(frozen=True)
class Preset:
    source: str          # BUILTIN | USER
    stem: str            # file name without .json (the operators' ``preset``)
    name: str            # display name (the file's "name", else the stem)
    description: str
    path: str
    error: str = ""      # a user file that does not read (listed, cannot be applied)

    @property
    def is_user(self) -> bool:
        return self.source == USER


def builtin_dir() -> str:
    return BUILTIN_DIR


def user_dir(create: bool = False) -> str:
    """The folder of the user's presets (see the module doc)."""
    pkg = preferences.ADDON_ID
    if pkg.startswith("bl_ext."):
        try:
            path = bpy.utils.extension_path_user(pkg, path="presets", create=create)
            if path:
                return path
        except (ValueError, RuntimeError, OSError):
            pass
    try:
        path = bpy.utils.user_resource('SCRIPTS', path=os.path.join("presets", "pptbf"),
                                       create=create)
    except (ValueError, RuntimeError, OSError):
        path = ""
    if not path:
        path = os.path.join(tempfile.gettempdir(), "pptbf-presets")
        if create:
            os.makedirs(path, exist_ok=True)
    return path


def preset_stem(name: str) -> str:
    """File name stem of a user preset called ``name``; ValueError if nothing is left."""
    return preset_paths.slug(name)


_cache = {}   # path -> ((mtime_ns, size), Preset)


def _read(source, path) -> Preset:
    stem = os.path.splitext(os.path.basename(path))[0]
    try:
        st = os.stat(path)
        key = (st.st_mtime_ns, st.st_size)
    except OSError:
        key = None
    hit = _cache.get(path)
    if hit is not None and hit[0] == key and hit[1].source == source:
        return hit[1]
    try:
        doc = params_io.load_preset(path)
        pr = Preset(source, stem, doc["name"] or stem, doc["description"] or "", path)
    except ParamError as ex:
        pr = Preset(source, stem, stem, "", path, error=str(ex))
    _cache[path] = (key, pr)
    return pr


def _list_dir(source, folder):
    if not folder or not os.path.isdir(folder):
        return []
    try:
        names = sorted(f for f in os.listdir(folder)
                       if f.lower().endswith(".json") and not f.startswith("."))
    except OSError:
        return []
    return [_read(source, os.path.join(folder, f)) for f in names]


def list_presets(source=None) -> list:
    """Presets of ``source`` (BUILTIN, USER; None: both, built-in first), sorted by name."""
    out = []
    if source in (None, BUILTIN):
        out += sorted(_list_dir(BUILTIN, builtin_dir()), key=lambda p: p.name.lower())
    if source in (None, USER):
        out += sorted(_list_dir(USER, user_dir()), key=lambda p: p.name.lower())
    return out


def get_preset(source: str, stem: str) -> Preset:
    """The preset ``stem`` of ``source`` (file stem or display name, case-insensitive:
    ``preset_paths.match_in``); LookupError naming what exists."""
    folder = builtin_dir() if source == BUILTIN else user_dir()
    bad = not stem or any(sep in stem for sep in ("/", "\\", os.sep))
    path = None if bad else preset_paths.match_in(folder, stem)
    if path is None:
        known = ", ".join(p.stem for p in list_presets(source)) or "none"
        kind = "built-in" if source == BUILTIN else "user"
        raise LookupError(f"no {kind} preset '{stem}' (available: {known})")
    return _read(source, path)


def load(preset: Preset) -> dict:
    """The validated parameter set of ``preset`` (ParamError for a bad file)."""
    return params_io.read_preset(preset.path)


def save_user_preset(params, name: str, description: str = "") -> Preset:
    """Write ``params`` as the user preset ``name`` (replacing one of the same file name)."""
    stem = preset_stem(name)
    folder = user_dir(create=True)
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"{stem}.json")
    params_io.write_preset(path, params, name=str(name).strip(), description=description or "")
    _cache.pop(path, None)
    return _read(USER, path)


def remove_user_preset(stem: str) -> str:
    """Delete the user preset ``stem``; returns its path. Built-in presets cannot be removed."""
    pr = get_preset(USER, stem)
    os.remove(pr.path)
    _cache.pop(pr.path, None)
    return pr.path
