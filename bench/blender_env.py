# SPDX-License-Identifier: GPL-3.0-or-later
"""Set-up shared by the benchmarks that run the add-on inside bpy: a throwaway Blender user
directory (set before bpy is imported, so never the user's own) and the extension enabled
from this checkout."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULE = "bl_ext.user_default.pptbf"
_DIRS = (("BLENDER_USER_RESOURCES", "resources"), ("BLENDER_USER_CONFIG", "config"),
         ("BLENDER_USER_SCRIPTS", "scripts"), ("BLENDER_USER_EXTENSIONS", "extensions"),
         ("BLENDER_USER_DATAFILES", "datafiles"))


def isolate_user() -> None:
    """Point Blender's user directories at a new temporary folder (call before ``import bpy``)."""
    user = tempfile.mkdtemp(prefix="pptbf_bench_user_")
    for var, sub in _DIRS:
        os.makedirs(os.path.join(user, sub), exist_ok=True)
        os.environ[var] = os.path.join(user, sub)


def enable_addon(bpy) -> str:
    """Factory settings, this checkout linked as the user extension and enabled; its module."""
    import addon_utils
    ext = os.path.join(os.environ["BLENDER_USER_EXTENSIONS"], "user_default")
    os.makedirs(ext, exist_ok=True)
    os.symlink(str(ROOT), os.path.join(ext, "pptbf"), target_is_directory=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    addon_utils.enable(MODULE, default_set=True)
    return MODULE
