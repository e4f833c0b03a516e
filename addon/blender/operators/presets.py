# SPDX-License-Identifier: GPL-3.0-or-later
"""Preset operators: apply a built-in or user preset, save the node's parameters as a user
preset, remove a user preset (``addon.blender.preset_library``)."""

from __future__ import annotations

import bpy

from ...core import params_io
from ...core.errors import OutputError, ParamError
from .. import params as P
from .. import preset_library as lib
from .common import NodeTarget, one_line

__all__ = ["PPTBF_OT_preset_apply", "PPTBF_OT_preset_add", "PPTBF_OT_preset_remove",
           "last_applied", "CLASSES"]

_SOURCES = [(lib.BUILTIN, "Built-in", "A preset shipped with the extension (presets/*.json)"),
            (lib.USER, "User", "A preset saved in the extension's user directory")]

# inner group name of a node -> display name of the preset last applied to it (the preset
# menu's label while the node's parameters still equal the preset's)
_last = {}


def last_applied(node):
    """Display name of the preset last applied to ``node`` if its parameters still match."""
    tree = node.node_tree
    entry = _last.get(tree.name) if tree is not None else None
    if entry is None:
        return None
    name, params = entry
    return name if P.node_params(node) == params else None


class PPTBF_OT_preset_apply(NodeTarget, bpy.types.Operator):
    bl_idname = "pptbf.preset_apply"
    bl_label = "Apply PPTBF Preset"
    bl_description = "Set every parameter of the PPTBF Texture node from a preset"
    bl_options = {'REGISTER', 'UNDO'}

    source: bpy.props.EnumProperty(name="Source", items=_SOURCES, default=lib.BUILTIN,
                                   description="Where the preset comes from: shipped with "
                                               "the extension, or saved by you")
    preset: bpy.props.StringProperty(name="Preset",
                                     description="File name of the preset, without .json")

    @classmethod
    def description(cls, context, properties):
        try:
            pr = lib.get_preset(properties.source, properties.preset)
        except LookupError:
            return cls.bl_description
        return pr.error or pr.description or pr.name

    def execute(self, context):
        ref = self.target(context)
        if ref is None:
            return {'CANCELLED'}
        try:
            pr = lib.get_preset(self.source, self.preset)
            params = lib.load(pr)
            tileable = params_io.read_tileable(pr.path)
            values = P.apply_params(ref.node, params, pr.path)
        except (LookupError, ParamError) as ex:
            self.report({'ERROR'}, one_line(ex))
            return {'CANCELLED'}
        if tileable and not ref.node.tileable:     # a preset made to tile turns Tileable on
            ref.node.tileable = True
        if ref.node.node_tree is not None:
            _last[ref.node.node_tree.name] = (pr.name, values)
        self.report({'INFO'}, f"PPTBF: applied preset '{pr.name}' to {ref.node.name}")
        return {'FINISHED'}


class PPTBF_OT_preset_add(NodeTarget, bpy.types.Operator):
    bl_idname = "pptbf.preset_add"
    bl_label = "Save PPTBF Preset"
    bl_description = ("Save the parameters of the PPTBF Texture node as a user preset (JSON in "
                      "the extension's user directory)")
    bl_options = {'REGISTER'}

    name: bpy.props.StringProperty(name="Name", default="My Preset",
                                   description="Name of the preset (also gives its file name)")
    preset_description: bpy.props.StringProperty(name="Description", default="",
                                                 description="One line about the structure")

    def invoke(self, context, event):
        self.remember_target(context)
        return context.window_manager.invoke_props_dialog(self)

    def draw(self, context):
        col = self.layout.column()
        col.prop(self, "name")
        col.prop(self, "preset_description")

    def execute(self, context):
        ref = self.target(context)
        if ref is None:
            return {'CANCELLED'}
        params = P.node_params(ref.node)
        try:
            pr = lib.save_user_preset(params, self.name, self.preset_description)
            if ref.node.tileable:     # the preset remembers the option ("tileable": true)
                params_io.write_preset(pr.path, params, name=pr.name,
                                       description=self.preset_description, tileable=True)
        except (ValueError, OutputError, OSError) as ex:
            self.report({'ERROR'}, one_line(ex))
            return {'CANCELLED'}
        if ref.node.node_tree is not None:
            _last[ref.node.node_tree.name] = (pr.name, params)
        self.report({'INFO'}, f"PPTBF: saved user preset '{pr.name}' ({pr.path})")
        return {'FINISHED'}


class PPTBF_OT_preset_remove(bpy.types.Operator):
    bl_idname = "pptbf.preset_remove"
    bl_label = "Remove PPTBF Preset"
    bl_description = "Delete a user preset (built-in presets cannot be removed)"
    bl_options = {'REGISTER'}

    preset: bpy.props.StringProperty(name="Preset",
                                     description="File name of the user preset, without .json")

    def invoke(self, context, event):
        return context.window_manager.invoke_confirm(self, event)

    def execute(self, context):
        try:
            lib.get_preset(lib.USER, self.preset)
        except LookupError as ex:
            builtin = [p.stem for p in lib.list_presets(lib.BUILTIN)]
            if self.preset in builtin:
                self.report({'ERROR'}, f"'{self.preset}' is a built-in preset: only user "
                                       f"presets can be removed")
            else:
                self.report({'ERROR'}, one_line(ex))
            return {'CANCELLED'}
        try:
            path = lib.remove_user_preset(self.preset)
        except OSError as ex:
            self.report({'ERROR'}, f"cannot remove preset '{self.preset}': {one_line(ex)}")
            return {'CANCELLED'}
        self.report({'INFO'}, f"PPTBF: removed user preset '{self.preset}' ({path})")
        return {'FINISHED'}


CLASSES = (PPTBF_OT_preset_apply, PPTBF_OT_preset_add, PPTBF_OT_preset_remove)


def unregister_extra():
    _last.clear()
