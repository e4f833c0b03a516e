# SPDX-License-Identifier: GPL-3.0-or-later
"""The "PPTBF Texture" shader node (Add > Texture), see docs/node.md.

A ``ShaderNodeCustomGroup``: its sockets and inner group come from the schema
(``node_tree.build_inner_group``), the enum parameters are dropdowns in the node body,
the preview image and the equalisation curve are kept up to date by ``preview``.
"""

from __future__ import annotations

import threading
import traceback

import bpy
from bpy.app.handlers import persistent

from . import node_tree as nt
from . import preview

__all__ = ["ShaderNodePPTBFTexture", "draw_status", "register", "unregister"]


def _on_enum(self, context):
    try:
        if self.node_tree is None:
            return
        if _shared(self):
            preview.make_single_user(self)
        params = preview.node_params(self)
        nt.set_enum_inputs(self.node_tree, {p.name: params[p.name] for p in nt.ENUM_PARAMS})
        preview.mark_dirty()
        if not preview.ui_mode():
            preview.request(self, sync=True, full=False)
    except Exception:
        traceback.print_exc()


def _on_tileable(self, context):
    try:
        if self.node_tree is None:
            return
        if _shared(self):
            preview.make_single_user(self)
        nt.apply_tileable(self.node_tree, preview.node_params(self), self.tileable)
        preview.mark_dirty()
        if not preview.ui_mode():
            preview.request(self, sync=True, full=False)
    except Exception:
        traceback.print_exc()


TILEABLE_TOOLTIP = ("Make the pattern periodic on UV [0,1]^2 (seamless when the UV is "
                    "repeated, the same in every engine): snaps the rotation to quarter "
                    "turns, the zoom (400 / Cell Size) to an integer, and the aspect ratio and "
                    "distortion frequency to match; what moved is shown below")


def _enum_property(p):
    items = [(ident, label, desc, value) for value, ident, label, desc in p.choices]
    return bpy.props.EnumProperty(name=p.label, description=p.description, items=items,
                                  default=p.choice(int(p.default))[1], update=_on_enum)


def _local_node(node):
    """``node`` with its owning tree (a Node pointer without one can't be edited safely):
    the same node found in local data, or None (e.g. linked from a library)."""
    ptr = node.as_pointer()
    for _t, other in preview.iter_nodes():
        if other.as_pointer() == ptr:
            return other
    return None


def _shared(node) -> bool:
    """Whether another PPTBF node uses the same inner group."""
    tree = node.node_tree
    if tree is None:
        return False
    count = 0
    for _t, other in preview.iter_nodes():
        if other.node_tree == tree:
            count += 1
            if count > 1:
                return True
    return False


class ShaderNodePPTBFTexture(bpy.types.ShaderNodeCustomGroup):
    """Point Process Texture Basis Function (Guehl et al. 2020): cellular, stochastic and
    structured patterns from a point process, windows and feature kernels"""

    bl_idname = preview.NODE_IDNAME
    bl_label = "PPTBF Texture"
    bl_width_default = 200
    bl_width_min = 140

    preview_signature: bpy.props.StringProperty(
        name="Preview Signature", options={'HIDDEN'},
        description="Parameters (and size) the preview image was rendered with")
    curve_signature: bpy.props.StringProperty(
        name="Curve Signature", options={'HIDDEN'},
        description="Parameters and coverage the equalisation curve was built for")

    tileable: bpy.props.BoolProperty(name="Tileable", default=False,
                                     description=TILEABLE_TOOLTIP, update=_on_tileable)

    @classmethod
    def poll(cls, ntree):
        return ntree.bl_idname == "ShaderNodeTree"

    def init(self, context):
        image = preview.new_image()
        cells = preview.new_cells_image() if hasattr(preview, "new_cells_image") else None
        tree = nt.build_inner_group(image, cells)
        self.node_tree = tree
        nt.set_enum_inputs(tree, {p.name: int(p.default) for p in nt.ENUM_PARAMS})
        # The sample, curve and quick preview now: never pink, never black.
        preview.request(self, sync=True, full=False)
        preview.mark_dirty()

    def copy(self, node):
        tree = node.node_tree
        if tree is None:
            return
        new = tree.copy()
        for get, put in ((nt.inner_image, nt.set_inner_image),
                         (nt.inner_cells_image, nt.set_inner_cells_image)):
            img = get(tree)
            if img is not None:
                put(new, img.copy())
        # The copy gets its own inner group. When a whole data-block is copied (material,
        # node group), Blender calls this before it counts the copy's ID users: re-pointing
        # ``self`` would take from ``tree`` a user it was never given (4.x: the original's
        # group drops to 0 users and is left out of the saved file) and count ``new``
        # twice. Re-pointing the source node instead is counted right in every case (the
        # source is counted already; ``self`` keeps ``tree`` and is counted with the rest
        # of the copy, or already was, for a node copied within a tree). ``node`` comes
        # without its owner, so the source is looked up in the file's data.
        src = _local_node(node)
        if src is not None and src != self:
            src.node_tree = new
        else:
            self.node_tree = new

    def free(self):
        tree = self.node_tree
        if tree is None or tree.library is not None:
            return
        for _t, other in preview.iter_nodes():
            if other != self and other.node_tree == tree:
                return            # still used elsewhere
        # (user counts are not reliable here: a custom group node assigned in init() counts
        # twice, so what still uses the group or image is looked up)
        images = nt.fallback_images(tree)
        self.node_tree = None
        if tree.get(nt.TAG) == "inner":
            bpy.data.node_groups.remove(tree)
        used = {i.name for g in bpy.data.node_groups if g.get(nt.TAG) == "inner"
                for i in nt.fallback_images(g)}
        for img in images:
            if img.library is None and img.get(nt.TAG) in nt.IMAGE_ROLES and img.name not in used:
                bpy.data.images.remove(img)
        nt.collect_garbage()

    def update(self):
        owner = self.id_data
        if owner is None or getattr(owner, "is_runtime_data", False) or owner.is_evaluated:
            # A render engine's private copy of the tree (4.x: EEVEE flattens a copy of the
            # material's tree and runs this on it after linking constants to every unlinked
            # group input, Vector included): never rewire it, that would route the constant
            # to the script and the preview instead of the UV.
            return
        tree = self.node_tree
        vec = self.inputs.get("Vector")
        if tree is None or vec is None:
            return
        linked = vec.is_linked
        if nt.vector_is_linked(tree) != linked:
            nt.set_vector_linked(tree, linked)
            _rewired.add(tree.name)
        if self.tileable and tree.library is None:
            # a snapped parameter (un)linked: it is held as a constant only while unlinked
            socks = {p.name: self.inputs.get(p.label) for p in nt.SOCKET_PARAMS
                     if p.name in nt.SNAPPED}
            names = {n for n, s in socks.items() if s is not None and s.is_linked}
            if nt.held_constants(tree) != set(nt.SNAPPED) - names:
                nt.apply_tileable(tree, preview.node_params(self), True,
                                  linked=names)
                _rewired.add(tree.name)

    def draw_buttons(self, context, layout):
        col = layout.column(align=True)
        for p in nt.ENUM_PARAMS:
            col.prop(self, p.name, text="")
        draw_status(self, layout)

    def draw_buttons_ext(self, context, layout):
        col = layout.column()
        for p in nt.ENUM_PARAMS:
            col.prop(self, p.name)
        draw_status(self, layout)
        size = preview._preview_size_of(self)
        if size:
            layout.label(text=f"Preview: {size} x {size}", icon='IMAGE_DATA')


def draw_status(node, layout):
    """Tileable (and what its snapping moved) and the linked-parameter warning; the node
    body, its sidebar and the PPTBF panel draw this."""
    col = layout.column(align=True)
    col.prop(node, "tileable")
    if node.tileable:
        try:
            moved = nt.tileable_params(preview.node_params(node))[3]
        except ValueError as ex:        # not reachable by snapping (should not happen)
            col.label(text=str(ex), icon='ERROR')
            moved = {}
        for line in nt.moved_text(moved):
            col.label(text=line, icon='SNAP_ON')
    for line in nt.linked_warning(node):
        col.label(text=line, icon='ERROR')


ShaderNodePPTBFTexture.__annotations__.update(
    {p.name: _enum_property(p) for p in nt.ENUM_PARAMS})


# --- links changed during a node-tree update -----------------------------------------------
# update() runs inside Blender's node-tree update pass. Blender 4.x does not pass on the
# links changed there in *another* tree (the inner group): the group reads right from
# Python, but renders (Cycles) keep using its previous wiring until its links change
# again. So the inner groups rewired by update() are relinked once more from outside the
# pass: before a bake or render, and after the next depsgraph update (UI, viewport).
_rewired = set()          # names of inner groups rewired by update()


def commit_rewired():
    """Relink (same wiring) the inner groups that update() rewired; see above."""
    if not _rewired or threading.current_thread() is not threading.main_thread():
        return
    names = list(_rewired)
    _rewired.clear()
    for name in names:
        tree = bpy.data.node_groups.get(name)
        if tree is not None and tree.library is None and tree.get(nt.TAG) == "inner":
            try:
                nt.relink_vector(tree)
            except Exception:
                traceback.print_exc()


@persistent
def _on_commit(*_args):
    commit_rewired()


@persistent
def _on_save_pre(*_args):
    """Before a save: each node's values also into its inner group (see
    ``node_tree.store_socket_values``), so that the file renders the same without the add-on."""
    commit_rewired()
    for _tree, node in preview.iter_nodes():
        tree = node.node_tree
        if tree is None or tree.library is not None:
            continue
        try:
            nt.ensure_param_nodes(tree)
            nt.store_socket_values(tree, node)
        except Exception:
            traceback.print_exc()


_HANDLERS = (("depsgraph_update_post", _on_commit), ("object_bake_pre", _on_commit),
             ("render_pre", _on_commit), ("save_pre", _on_save_pre))


def _menu_draw(self, context):
    tree = getattr(context.space_data, "edit_tree", None) if context.space_data else None
    if tree is not None and tree.bl_idname != "ShaderNodeTree":
        return
    op_id = getattr(self, "main_operator_id", "node.add_node")
    props = self.layout.operator(op_id, text="PPTBF Texture")
    props.type = preview.NODE_IDNAME
    if hasattr(props, "use_transform"):
        props.use_transform = getattr(self, "use_transform", True)


# Add menu (4.2 .. 5.x) and, where it exists, the Swap menu (5.0).
_MENUS = ("NODE_MT_category_shader_texture", "NODE_MT_shader_node_texture_swap")
_appended = []


def register():
    bpy.utils.register_class(ShaderNodePPTBFTexture)
    for name, fn in _HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        if fn not in lst:
            lst.append(fn)
    for name in _MENUS:
        menu = getattr(bpy.types, name, None)
        if menu is not None:
            menu.append(_menu_draw)
            _appended.append(menu)


def unregister():
    for name, fn in _HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        while fn in lst:
            lst.remove(fn)
    _rewired.clear()
    while _appended:
        menu = _appended.pop()
        try:
            menu.remove(_menu_draw)
        except Exception:
            pass
    bpy.utils.unregister_class(ShaderNodePPTBFTexture)
