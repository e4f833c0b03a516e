# SPDX-License-Identifier: GPL-3.0-or-later
"""Where presets live, without bpy: the project's built-in ``presets/`` and the folders where
Blender keeps the presets a user saved from the PPTBF panel.

The panel saves user presets in the extension's user directory,
``bpy.utils.extension_path_user(<package>, path="presets")``, that is
``<Blender user dir>/<version>/extensions/.user/<repository>/pptbf/presets`` (or, for a
legacy add-on install, ``<version>/scripts/presets/pptbf``). A command line without Blender
finds them by looking where Blender would put them:

1. ``$PPTBF_PRESETS`` (folders separated by ``os.pathsep``), first;
2. ``$BLENDER_USER_EXTENSIONS`` and ``$BLENDER_USER_SCRIPTS`` (Blender's own overrides);
3. the platform's Blender user folder -- ``$XDG_CONFIG_HOME/blender`` or ``~/.config/blender``
   (Linux), ``~/Library/Application Support/Blender`` (macOS), ``%APPDATA%/Blender
   Foundation/Blender`` (Windows) -- every version, newest first.

File names are slugs of the preset names (:func:`slug`: ``"My Bricks" -> my_bricks``).
"""

from __future__ import annotations

import glob
import os
import re
import sys

__all__ = ["BUILTIN_DIR", "slug", "blender_user_roots", "user_preset_dirs", "preset_dirs",
           "list_presets", "find", "match_in"]

BUILTIN_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))), "presets")
PACKAGE = "pptbf"

_RESERVED = {"con", "prn", "aux", "nul"} | {f"com{i}" for i in range(10)} | \
    {f"lpt{i}" for i in range(10)}


def slug(name: str) -> str:
    """File name stem of a preset called ``name``; ValueError if nothing is left."""
    s = re.sub(r"[^\w\-]+", "_", str(name).strip()).strip("_").lower()[:64].strip("_")
    if not s:
        raise ValueError(f"preset name {name!r} needs at least one letter or digit")
    if s in _RESERVED:
        s += "_"
    return s


def _version_key(path: str):
    parts = re.findall(r"\d+", os.path.basename(path))
    return tuple(int(p) for p in parts) or (0,)


def blender_user_roots(env=None, platform=None) -> list:
    """Blender's per-version user folders (``.../blender/5.0``), newest version first."""
    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    home = env.get("HOME") or env.get("USERPROFILE") or os.path.expanduser("~")
    if platform.startswith("win"):
        bases = [os.path.join(env.get("APPDATA", os.path.join(home, "AppData", "Roaming")),
                              "Blender Foundation", "Blender")]
    elif platform == "darwin":
        bases = [os.path.join(home, "Library", "Application Support", "Blender")]
    else:
        bases = [os.path.join(env.get("XDG_CONFIG_HOME") or os.path.join(home, ".config"),
                              "blender")]
    roots = []
    for base in bases:
        versions = [d for d in glob.glob(os.path.join(glob.escape(base), "*"))
                    if os.path.isdir(d) and re.fullmatch(r"\d+\.\d+", os.path.basename(d))]
        roots += sorted(versions, key=_version_key, reverse=True)
    return roots


def _extension_presets(extensions_dir: str) -> list:
    pattern = os.path.join(glob.escape(extensions_dir), ".user", "*", PACKAGE, "presets")
    return sorted(d for d in glob.glob(pattern) if os.path.isdir(d))


def user_preset_dirs(env=None, platform=None) -> list:
    """Existing folders that may hold user presets, in search order (see the module doc)."""
    env = os.environ if env is None else env
    out = [d for d in env.get("PPTBF_PRESETS", "").split(os.pathsep) if d]
    if env.get("BLENDER_USER_EXTENSIONS"):
        out += _extension_presets(env["BLENDER_USER_EXTENSIONS"])
    if env.get("BLENDER_USER_SCRIPTS"):
        out.append(os.path.join(env["BLENDER_USER_SCRIPTS"], "presets", PACKAGE))
    for root in blender_user_roots(env, platform):
        out += _extension_presets(os.path.join(root, "extensions"))
        out.append(os.path.join(root, "scripts", "presets", PACKAGE))
    seen, dirs = set(), []
    for d in out:
        key = os.path.normcase(os.path.abspath(d))
        if key not in seen and os.path.isdir(d):
            seen.add(key)
            dirs.append(d)
    return dirs


def preset_dirs(env=None, platform=None) -> list:
    """The built-in folder, then the user folders: the order in which a name is looked up."""
    return [BUILTIN_DIR] + user_preset_dirs(env, platform)


def list_presets(env=None, platform=None) -> list:
    """``(stem, source, path)`` of every preset file, ``source`` "builtin" or "user", in
    lookup order (a user preset with a built-in's name is listed, but the built-in wins)."""
    out = []
    for k, d in enumerate(preset_dirs(env, platform)):
        try:
            names = sorted(os.listdir(d))
        except OSError:
            continue
        for f in names:
            if f.lower().endswith(".json") and os.path.isfile(os.path.join(d, f)):
                out.append((f[:-5], "builtin" if k == 0 else "user", os.path.join(d, f)))
    return out


def _key(name) -> str:
    n = str(name).strip()
    if n.lower().endswith(".json"):
        n = n[:-5]
    return n.casefold()


def _display_name(path: str):
    import json
    try:
        with open(path, encoding="utf-8-sig") as f:
            doc = json.load(f)
    except (OSError, ValueError, RecursionError):
        return None
    name = doc.get("name") if isinstance(doc, dict) else None
    return name if isinstance(name, str) else None


def match_in(folder: str, name: str):
    """Path of the preset ``name`` in ``folder`` or None. One rule everywhere (CLI, jobs files,
    Blender's preset operators): the file stem, its slug or the display name, case-insensitive,
    with or without ``.json``; stems win over display names."""
    key = _key(name)
    if not key:
        return None
    try:
        files = sorted(f for f in os.listdir(folder)
                       if f.lower().endswith(".json") and not f.startswith("."))
    except OSError:
        return None
    try:
        keys = {key, slug(key)}
    except ValueError:
        keys = {key}
    for f in files:
        if f[:-5].casefold() in keys:
            return os.path.join(folder, f)
    for f in files:
        shown = _display_name(os.path.join(folder, f))
        if shown is not None and shown.strip().casefold() == key:
            return os.path.join(folder, f)
    return None


def find(name: str, env=None, platform=None):
    """Path of the preset ``name`` (see :func:`match_in`), or None: the built-in presets
    first, then the user folders in order."""
    for d in preset_dirs(env, platform):
        path = match_in(d, name)
        if path is not None:
            return path
    return None
