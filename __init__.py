# SPDX-License-Identifier: GPL-3.0-or-later
"""PPTBF Textures: Blender extension entry point.

Blender imports this file as the package ``bl_ext.<repository>.pptbf``.
Everything that needs ``bpy`` lives in ``addon.blender``; the command line
interface (``python -m addon``) never imports this file.
"""


def register():
    from .addon import blender

    blender.register()


def unregister():
    from .addon import blender

    blender.unregister()
