# SPDX-License-Identifier: GPL-3.0-or-later
"""Add-on preferences: resolution and renderer of the PPTBF Texture node's preview image, and
the backend of the panel's bake."""

from __future__ import annotations

import bpy

__all__ = ["PPTBFPreferences", "ADDON_ID", "preview_resolution", "preview_backend", "bake_backend",
           "get", "register", "unregister"]

# The extension's package (``bl_ext.<repository>.pptbf``, or ``pptbf`` when imported directly).
ADDON_ID = __package__.rsplit(".addon.blender", 1)[0] if __package__ else "pptbf"

RESOLUTIONS = (256, 512, 1024, 2048)
DEFAULT_RESOLUTION = 1024


def _on_resolution(self, context):
    from . import preview
    preview.request_all()


class PPTBFPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    preview_resolution: bpy.props.EnumProperty(
        name="Preview Resolution",
        description="Size of the preview image of the PPTBF Texture node: what EEVEE, the "
                    "viewport and Cycles without OSL show (a quick 128x128 preview is shown "
                    "first after every change)",
        items=[(str(r), f"{r} x {r}", f"{r} x {r} pixels") for r in RESOLUTIONS],
        default=str(DEFAULT_RESOLUTION),
        update=_on_resolution,
    )

    preview_backend: bpy.props.EnumProperty(
        name="Preview Renderer",
        description="What renders the preview image",
        items=[
            ('AUTO', "GPU (GLSL)", "The GLSL version of the PPTBF in Blender's GPU module, "
             "refreshed band by band in the main thread; the numpy reference where no GPU "
             "context exists (background mode before the GPU is initialised)"),
            ('NUMPY', "CPU (numpy)", "The numpy reference in a background thread (slower; for "
             "GPU drivers that fail to compile the shader)"),
        ],
        default='AUTO',
        update=_on_resolution,
    )

    bake_backend: bpy.props.EnumProperty(
        name="Bake Backend",
        description="What evaluates the maps of the Bake operator",
        items=[
            ('AUTO', "Auto (GPU where available)", "The GLSL version of the PPTBF in Blender's "
             "GPU module, band by band in the main thread (the interface stays usable); the "
             "numpy reference in a background thread where no GPU context exists, or when the "
             "GPU fails"),
            ('NUMPY', "CPU (numpy)", "The numpy reference in a background thread (slower; "
             "bit-identical to the command line's numpy bake)"),
        ],
        default='AUTO',
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "preview_resolution")
        layout.prop(self, "preview_backend")
        layout.prop(self, "bake_backend")


def get():
    """The preferences, or None when the add-on is not enabled through the preferences."""
    addon = bpy.context.preferences.addons.get(ADDON_ID)
    return getattr(addon, "preferences", None) if addon is not None else None


def preview_resolution() -> int:
    prefs = get()
    if prefs is None:
        return DEFAULT_RESOLUTION
    try:
        return int(prefs.preview_resolution)
    except (TypeError, ValueError):
        return DEFAULT_RESOLUTION


def preview_backend() -> str:
    prefs = get()
    return getattr(prefs, "preview_backend", "AUTO") if prefs is not None else "AUTO"


def bake_backend() -> str:
    prefs = get()
    return getattr(prefs, "bake_backend", "AUTO") if prefs is not None else "AUTO"


def register():
    bpy.utils.register_class(PPTBFPreferences)


def unregister():
    bpy.utils.unregister_class(PPTBFPreferences)
