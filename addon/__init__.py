# SPDX-License-Identifier: GPL-3.0-or-later
"""PPTBF: Point Process Texture Basis Functions (Guehl et al., CGF 39(4), EGSR 2020).

``addon.core`` is pure Python/numpy (no ``bpy``); ``addon.blender`` holds the
Blender integration; ``python -m addon`` runs the command line interface.
Modules inside this package use relative imports only, so that it works both as
the top-level package ``addon`` (CLI, tests) and inside the extension package
``bl_ext.<repository>.pptbf.addon``.
"""
