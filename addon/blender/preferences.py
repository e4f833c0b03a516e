# SPDX-License-Identifier: GPL-3.0-or-later
"""Add-on preferences: resolution and renderer of the PPTBF Texture node's preview image, and
the backend of the panel's bake."""

from __future__ import annotations

import bpy

from ..core.discontinuities import jumps_inside_cells

__all__ = ["PPTBFPreferences", "ADDON_ID", "preview_resolution", "auto_resolution", "scene_resolution",
           "pattern_resolution", "preview_backend", "bake_backend", "get", "register", "unregister"]

# The extension's package (``bl_ext.<repository>.pptbf``, or ``pptbf`` when imported directly).
ADDON_ID = __package__.rsplit(".addon.blender", 1)[0] if __package__ else "pptbf"

RESOLUTIONS = (256, 512, 1024, 2048, 4096)
AUTO = 'AUTO'
DEFAULT_RESOLUTION = 1024        # Auto without a scene; the old fixed default
AUTO_RANGE = (1024, 4096)


def auto_resolution(resolution_x: int, resolution_y: int, percentage: int = 100) -> int:
    """Preview size for a render of ``resolution_x`` x ``resolution_y`` at ``percentage``:
    the next power of two >= the larger rendered dimension, clamped to [1024, 4096].

    A plane filling the frame then gets at least one preview texel per rendered pixel (up
    to 4096), so the lookup is not visibly softer than the OSL render; 1024 below that
    keeps close-ups usable, 4096 bounds memory (4096² x 2 float RGBA images = 512 MiB)."""
    px = max(int(resolution_x), int(resolution_y)) * max(1, int(percentage)) / 100.0
    size = 1
    while size < px:
        size *= 2
    return min(max(size, AUTO_RANGE[0]), AUTO_RANGE[1])


def _on_resolution(self, context):
    from . import preview
    preview.request_all()


class PPTBFPreferences(bpy.types.AddonPreferences):
    bl_idname = ADDON_ID

    preview_resolution: bpy.props.EnumProperty(
        name="Preview Resolution",
        description="Size of the preview images of the PPTBF Texture node: what EEVEE, the "
                    "viewport and Cycles without OSL show (a quick 128x128 preview is shown "
                    "first after every change)",
        items=[(AUTO, "Auto", "From the scene's render resolution: the next power of two "
                "at or above the larger rendered dimension (x percentage), 1024 to 4096; twice "
                "that for patterns with sharp steps inside their cells (priority bombing, "
                "indicator window)")]
        + [(str(r), f"{r} x {r}", f"{r} x {r} pixels") for r in RESOLUTIONS],
        default=AUTO,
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


def scene_resolution(scene) -> int:
    """:func:`auto_resolution` of ``scene``'s render settings (None: the default)."""
    r = getattr(scene, "render", None)
    if r is None:
        return DEFAULT_RESOLUTION
    return auto_resolution(r.resolution_x, r.resolution_y, r.resolution_percentage)


def _preference() -> str:
    prefs = get()
    return getattr(prefs, "preview_resolution", AUTO) if prefs is not None else AUTO


def preview_resolution(scene=None) -> int:
    """The preview size: the preference, or with Auto that of ``scene`` (default: the
    context's scene)."""
    value = _preference()
    if value != AUTO:
        try:
            return int(value)
        except (TypeError, ValueError):
            pass
    if scene is None:
        scene = getattr(bpy.context, "scene", None)
    return scene_resolution(scene)


def pattern_resolution(size: int, params: dict) -> int:
    """The preview size of a node with ``params`` where the scene's is ``size``: with Auto,
    one power of two finer (up to 4096) for a pattern that jumps inside its cells (its
    filtered lookup errs within about a texel of each jump; pebbles at 1024²: 0.990 of the
    pixels within 2 %, at 2048²: 0.995, numpy model); otherwise ``size``."""
    if _preference() == AUTO and jumps_inside_cells(params):
        return max(int(size), min(2 * int(size), AUTO_RANGE[1]))
    return int(size)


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
