# SPDX-License-Identifier: GPL-3.0-or-later
"""The "PPTBF" tab of the Shader Editor's sidebar (N panel), for the active PPTBF node.

* **PPTBF Texture** — a live thumbnail of the structure (raw value, and the mask at the
  node's Coverage, made from the node's preview image), the preset menu (built-in and
  user presets, save +, remove −) and import / export of parameter files.
* one sub-panel per schema group (``schema.GROUPS``: Point process, Window, Feature,
  Transform and turbulence, Threshold) with every parameter of the node, in schema order.
* **Bake** — the settings of ``pptbf.bake`` (kept in ``scene.pptbf_bake``) and its button.

The parameters are drawn through ``node.pptbf_ui``, a property group whose properties are
generated from the schema (label, tooltip = description + the paper's symbol, hard and
soft range) and read / write the node itself (enum properties, socket values): nothing is
stored twice. Sockets that are linked are shown as such.
"""

from __future__ import annotations

import numpy as np

import bpy
import bpy.utils.previews

from ..core import schema
from ..core import threshold as thr
from . import node_tree as nt
from . import preferences, preview
from .node import ShaderNodePPTBFTexture, draw_status
from .operators import bake as bake_op
from .operators import presets as presets_op
from . import preset_library as lib
from .params import active_pptbf_node, node_params

__all__ = ["PPTBF_PG_node_ui", "PPTBF_PG_bake_settings", "PPTBF_PT_node", "GROUP_PANELS",
           "PPTBF_PT_bake", "PPTBF_MT_presets", "PPTBF_MT_preset_remove", "panel_rows",
           "thumbnail_arrays", "thumbnail_icons", "param_tooltip", "poll_context",
           "CLASSES", "register", "unregister"]

THUMB_SIZE = 128
UI_PROP = "pptbf_ui"


def param_tooltip(p) -> str:
    """The tooltip of a parameter: the schema description and the paper's symbol."""
    return p.description + (f" (paper: {p.symbol})" if p.symbol else "")


# --- the node's parameters as UI properties --------------------------------------------------

def _owner(group):
    """The PPTBF node owning the property group ``group`` (None if not found)."""
    tree = group.id_data
    ptr = group.as_pointer()
    nodes = getattr(tree, "nodes", None)
    if nodes is None:
        return None
    for n in nodes:
        if n.bl_idname == preview.NODE_IDNAME and getattr(n, UI_PROP).as_pointer() == ptr:
            return n
    return None


def _socket_prop(p):
    def getter(self):
        node = _owner(self)
        sock = node.inputs.get(p.label) if node is not None else None
        if sock is None:
            return int(p.default) if p.kind == "int" else float(p.default)
        return sock.default_value

    def setter(self, value):
        node = _owner(self)
        sock = node.inputs.get(p.label) if node is not None else None
        if sock is not None:       # the schema's hard range (Python writes are not clamped)
            lo, hi = (int(p.min), int(p.max)) if p.kind == "int" else (p.min, p.max)
            sock.default_value = min(max(value, lo), hi)

    kw = dict(name=p.label, description=param_tooltip(p), get=getter, set=setter,
              options=set())
    if p.kind == "int":
        return bpy.props.IntProperty(min=int(p.min), max=int(p.max), soft_min=int(p.soft_min),
                                     soft_max=int(p.soft_max), **kw)
    sub = 'FACTOR' if (p.min == 0.0 and p.max == 1.0) else 'NONE'
    return bpy.props.FloatProperty(min=float(p.min), max=float(p.max),
                                   soft_min=float(p.soft_min), soft_max=float(p.soft_max),
                                   subtype=sub, precision=3, step=1, **kw)


def _enum_prop(p):
    def getter(self):
        node = _owner(self)
        if node is None:
            return int(p.default)
        ident = getattr(node, p.name)
        for value, i, _l, _d in p.choices:
            if i == ident:
                return value
        return int(p.default)

    def setter(self, value):
        node = _owner(self)
        if node is not None:
            ident = p.choice(int(value))[1]
            if getattr(node, p.name) != ident:
                setattr(node, p.name, ident)

    items = [(ident, label, desc, value) for value, ident, label, desc in p.choices]
    return bpy.props.EnumProperty(name=p.label, description=param_tooltip(p), items=items,
                                  get=getter, set=setter, options=set())


class PPTBF_PG_node_ui(bpy.types.PropertyGroup):
    """The node's parameters for the sidebar (see the module doc); stores nothing."""


PPTBF_PG_node_ui.__annotations__ = {
    p.name: (_enum_prop(p) if p.kind == "enum" else _socket_prop(p)) for p in schema.ALL_PARAMS}


def panel_rows(node) -> list:
    """What the parameter panels show: ``[(group, [(param, linked), ...]), ...]`` for every
    schema group, parameters in schema order; ``linked``: the socket is linked (its value
    comes from the link, the field is not drawn)."""
    out = []
    for group in schema.GROUPS:
        rows = []
        for p in schema.ALL_PARAMS:
            if p.group != group:
                continue
            linked = False
            if p.kind != "enum":
                sock = node.inputs.get(p.label)
                linked = bool(sock is not None and sock.is_linked)
            rows.append((p, linked))
        out.append((group, rows))
    return out


# --- thumbnail -------------------------------------------------------------------------------

def thumbnail_arrays(raw, coverage, size=THUMB_SIZE):
    """(value, mask) RGBA float32 (s, s, 4) thumbnails of a raw PPTBF array [j, i] (rows
    bottom-up, as image pixels): the value divided by its maximum, and the quantile mask
    at ``coverage`` (exactly round(coverage * s²) white pixels)."""
    raw = np.asarray(raw, dtype=np.float32)
    h, w = raw.shape
    step = max(1, min(h, w) // size)
    small = raw[::step, ::step][:size, :size]
    finite = np.isfinite(small)
    top = float(small[finite].max()) if finite.any() else 0.0
    grey = np.where(finite, small, 0.0) / top if top > 0 else np.zeros_like(small)
    grey = np.clip(grey, 0.0, 1.0).astype(np.float32)
    mask = (thr.binary_quantile(small, float(coverage)) > 0).astype(np.float32)
    out = []
    for a in (grey, mask):
        rgba = np.empty(a.shape + (4,), np.float32)
        rgba[..., 0] = rgba[..., 1] = rgba[..., 2] = a
        rgba[..., 3] = 1.0
        out.append(rgba)
    return out[0], out[1]


_previews = None
_thumb_sig = {}      # inner group name -> signature of its thumbnails


def _image_raw(img):
    w, h = img.size
    if w == 0 or h == 0:
        return None
    buf = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(buf)
    return buf.reshape(h, w, 4)[..., 0]


def thumbnail_icons(node):
    """(value icon id, mask icon id) of the node's thumbnails, updated from its preview
    image when its parameters or Coverage changed; (0, 0) when there is nothing to show."""
    if _previews is None or node.node_tree is None:
        return 0, 0
    img = nt.inner_image(node.node_tree)
    if img is None:
        return 0, 0
    key = node.node_tree.name
    coverage = float(node_params(node)["threshold"])
    sig = (node.preview_signature, schema.format_float32(coverage), tuple(img.size))
    names = (key + "|value", key + "|mask")
    if _thumb_sig.get(key) != sig or any(n not in _previews for n in names):
        raw = _image_raw(img)
        if raw is None:
            return 0, 0
        arrays = thumbnail_arrays(raw, coverage)
        for name, arr in zip(names, arrays):
            pv = _previews.get(name) or _previews.new(name)
            pv.image_size = (arr.shape[1], arr.shape[0])
            pv.image_pixels_float.foreach_set(arr.ravel())
        _thumb_sig[key] = sig
    return _previews[names[0]].icon_id, _previews[names[1]].icon_id


def _preview_pending(node) -> bool:
    """Whether the node's preview image is not yet the full-resolution one of its current
    parameters (the UI renders it in a thread; the sidebar then redraws to show it)."""
    if not preview._editable(node):          # linked data: never refreshed here
        return False
    sig = preview.params_signature(node_params(node))
    return (preview._preview_sig_of(node) != sig
            or preview._preview_size_of(node) != preferences.preview_resolution())


def _redraw_sidebars():
    wm = bpy.context.window_manager
    for win in getattr(wm, "windows", ()):
        for area in win.screen.areas:
            if area.type == 'NODE_EDITOR':
                for region in area.regions:
                    if region.type == 'UI':
                        region.tag_redraw()
    return None


def _schedule_redraw():
    if not bpy.app.background and not bpy.app.timers.is_registered(_redraw_sidebars):
        bpy.app.timers.register(_redraw_sidebars, first_interval=0.4)


# --- panels ----------------------------------------------------------------------------------

def poll_context(context) -> bool:
    """A shader editor whose active node is a PPTBF Texture node."""
    space = getattr(context, "space_data", None)
    if space is None or space.type != 'NODE_EDITOR' or space.tree_type != 'ShaderNodeTree':
        return False
    return active_pptbf_node(context) is not None


class _Base:
    bl_space_type = 'NODE_EDITOR'
    bl_region_type = 'UI'
    bl_category = "PPTBF"

    @classmethod
    def poll(cls, context):
        return poll_context(context)


class PPTBF_PT_node(_Base, bpy.types.Panel):
    bl_idname = "PPTBF_PT_node"
    bl_label = "PPTBF Texture"

    def draw(self, context):
        layout = self.layout
        node = active_pptbf_node(context)
        layout.label(text=node.label or node.name, icon='NODE_TEXTURE')

        v_icon, m_icon = thumbnail_icons(node)
        if v_icon:
            grid = layout.grid_flow(columns=2, even_columns=True, align=True)
            for icon, text in ((v_icon, "PPTBF"), (m_icon, "Mask")):
                col = grid.column(align=True)
                col.template_icon(icon_value=icon, scale=6.0)
                col.label(text=text)
        if _preview_pending(node):
            layout.label(text="Updating preview...", icon='TIME')
            _schedule_redraw()
        draw_status(node, layout)        # Tileable, what it moved, linked-parameter warning

        row = layout.row(align=True)
        row.menu(PPTBF_MT_presets.bl_idname, text=presets_op.last_applied(node) or "Presets",
                 icon='PRESET')
        row.operator("pptbf.preset_add", text="", icon='ADD')
        row.menu(PPTBF_MT_preset_remove.bl_idname, text="", icon='REMOVE')

        row = layout.row(align=True)
        row.operator("pptbf.import_params", text="Import", icon='IMPORT')
        row.operator("pptbf.export_params", text="Export", icon='EXPORT')
        layout.operator("pptbf.fit_image", text="Fit to Image", icon='IMAGE_DATA')


class _GroupPanel(_Base):
    bl_parent_id = "PPTBF_PT_node"
    group = ""

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        node = active_pptbf_node(context)
        ui = getattr(node, UI_PROP)
        col = layout.column()
        for group, rows in panel_rows(node):
            if group != self.group:
                continue
            for p, linked in rows:
                if linked:
                    row = col.row()
                    row.active = False
                    row.label(text=f"{p.label}: linked (Cycles OSL only)", icon='LINKED')
                else:
                    col.prop(ui, p.name)


def _group_panel(index, group):
    ident = "PPTBF_PT_group_" + "".join(c if c.isalnum() else "_" for c in group.lower())
    return type(ident, (_GroupPanel, bpy.types.Panel), {
        "bl_idname": ident, "bl_label": group, "group": group, "bl_order": index + 1,
        "bl_options": {'DEFAULT_CLOSED'} if group != schema.G_THR else set(),
        "__doc__": f"PPTBF parameters: {group}"})


GROUP_PANELS = tuple(_group_panel(i, g) for i, g in enumerate(schema.GROUPS))


class PPTBF_PG_bake_settings(bpy.types.PropertyGroup):
    """The Bake panel's settings (the arguments of ``pptbf.bake``)."""


PPTBF_PG_bake_settings.__annotations__ = bake_op.bake_settings_annotations()


class PPTBF_PT_bake(_Base, bpy.types.Panel):
    bl_idname = "PPTBF_PT_bake"
    bl_label = "Bake"
    bl_parent_id = "PPTBF_PT_node"
    bl_order = len(schema.GROUPS) + 1
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        s = context.scene.pptbf_bake
        col = layout.column(heading="Outputs", align=True)
        col.prop(s, "use_mask")
        col.prop(s, "use_mask_aa")
        col.prop(s, "use_equalized")
        col.prop(s, "use_pptbf")
        col.prop(s, "use_random")
        col = layout.column(heading="Cells", align=True)
        col.prop(s, "use_cell_id")
        col.prop(s, "use_cell_position")
        col.prop(s, "use_cell_uv")
        col.prop(s, "use_edge_distance")
        sub = layout.column()
        sub.active = s.use_mask or s.use_mask_aa
        sub.prop(s, "mask_coverages")
        sub = layout.column()
        sub.active = s.use_mask_aa
        sub.prop(s, "aa_samples")
        col = layout.column()
        col.prop(s, "resolution")
        col.prop(s, "file_format")
        col.prop(s, "seamless")
        col = layout.column()
        col.prop(s, "directory")
        col.prop(s, "filename_template")
        col.prop(s, "bake_name")
        col.prop(s, "load_images")
        jobs = bake_op.running_jobs()
        if jobs:
            job = jobs[0]
            where = " on the GPU" if isinstance(job, bake_op.GpuBakeJob) else ""
            layout.label(text=f"Baking {job.request.name}{where}: {int(job.fraction * 100)}% "
                              f"(Esc to cancel)", icon='RENDER_STILL')
            _schedule_redraw()
        row = layout.row()
        row.scale_y = 1.4
        row.enabled = not jobs
        op = row.operator("pptbf.bake", text="Bake", icon='RENDER_STILL')
        for name in bake_op.SETTINGS:
            setattr(op, name, getattr(s, name))


class PPTBF_MT_presets(bpy.types.Menu):
    bl_idname = "PPTBF_MT_presets"
    bl_label = "PPTBF Presets"

    def draw(self, context):
        layout = self.layout
        layout.label(text="Built-in")
        for pr in lib.list_presets(lib.BUILTIN):
            _preset_entry(layout, pr)
        layout.separator()
        layout.label(text="User")
        user = lib.list_presets(lib.USER)
        for pr in user:
            _preset_entry(layout, pr)
        if not user:
            row = layout.row()
            row.active = False
            row.label(text="None yet: save one with +")


def _preset_entry(layout, pr):
    row = layout.row()
    if pr.error:
        row.active = False
        row.label(text=f"{pr.name} (unreadable)", icon='ERROR')
        return
    op = row.operator("pptbf.preset_apply", text=pr.name)
    op.source = pr.source
    op.preset = pr.stem


class PPTBF_MT_preset_remove(bpy.types.Menu):
    bl_idname = "PPTBF_MT_preset_remove"
    bl_label = "Remove User Preset"

    def draw(self, context):
        layout = self.layout
        user = lib.list_presets(lib.USER)
        for pr in user:
            op = layout.operator("pptbf.preset_remove", text=pr.name, icon='X')
            op.preset = pr.stem
        if not user:
            row = layout.row()
            row.active = False
            row.label(text="No user presets (built-in ones cannot be removed)")


CLASSES = (PPTBF_PG_node_ui, PPTBF_PG_bake_settings, PPTBF_MT_presets, PPTBF_MT_preset_remove,
           PPTBF_PT_node) + GROUP_PANELS + (PPTBF_PT_bake,)


def register():
    global _previews
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    setattr(ShaderNodePPTBFTexture, UI_PROP, bpy.props.PointerProperty(
        type=PPTBF_PG_node_ui, name="PPTBF Parameters",
        description="The node's parameters as shown in the PPTBF sidebar tab"))
    bpy.types.Scene.pptbf_bake = bpy.props.PointerProperty(
        type=PPTBF_PG_bake_settings, name="PPTBF Bake",
        description="Settings of the PPTBF sidebar tab's Bake panel")
    _previews = bpy.utils.previews.new()


def unregister():
    global _previews
    if _previews is not None:
        bpy.utils.previews.remove(_previews)
        _previews = None
    _thumb_sig.clear()
    if bpy.app.timers.is_registered(_redraw_sidebars):
        bpy.app.timers.unregister(_redraw_sidebars)
    if hasattr(bpy.types.Scene, "pptbf_bake"):
        del bpy.types.Scene.pptbf_bake
    if UI_PROP in ShaderNodePPTBFTexture.__dict__ or hasattr(ShaderNodePPTBFTexture, UI_PROP):
        try:
            delattr(ShaderNodePPTBFTexture, UI_PROP)
        except AttributeError:
            pass
    for cls in reversed(CLASSES):
        if cls.is_registered:
            bpy.utils.unregister_class(cls)
