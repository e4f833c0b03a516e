# SPDX-License-Identifier: GPL-3.0-or-later
"""Import and export of parameter files: the paper's two-line ``.txt`` format and the
project's JSON presets (``addon.core.params_io``). Errors are reported on one line
(``self.report({'ERROR'}, ...)``): the file, the line and the field of a bad value."""

from __future__ import annotations

import os

import bpy
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ...core import params_io
from ...core.errors import OutputError, ParamError
from .. import params as P
from .common import NodeTarget, one_line

__all__ = ["PPTBF_OT_import_params", "PPTBF_OT_export_params", "CLASSES"]

_FORMATS = [
    ('PAPER', "Paper (.txt)", "The paper's two-line format: the threshold, then the 28 "
                              "parameters (read by the authors' generator)"),
    ('JSON', "Preset (.json)", "The extension's JSON preset format"),
]
_EXT = {'PAPER': ".txt", 'JSON': ".json"}


class PPTBF_OT_import_params(NodeTarget, bpy.types.Operator, ImportHelper):
    bl_idname = "pptbf.import_params"
    bl_label = "Import PPTBF Parameters"
    bl_description = ("Set the parameters of the PPTBF Texture node from a parameter file "
                      "(the paper's two-line .txt, or a .json preset)")
    bl_options = {'REGISTER', 'UNDO'}

    filter_glob: bpy.props.StringProperty(default="*.txt;*.json", options={'HIDDEN'})

    def invoke(self, context, event):
        self.remember_target(context)
        return ImportHelper.invoke(self, context, event)

    def execute(self, context):
        ref = self.target(context)
        if ref is None:
            return {'CANCELLED'}
        path = bpy.path.abspath(self.filepath)
        try:
            params = params_io.read_params(path)
            P.apply_params(ref.node, params, path)
        except ParamError as ex:
            self.report({'ERROR'}, one_line(ex))
            return {'CANCELLED'}
        self.report({'INFO'}, f"PPTBF: imported {os.path.basename(path)} into {ref.node.name}")
        return {'FINISHED'}


class PPTBF_OT_export_params(NodeTarget, bpy.types.Operator, ExportHelper):
    bl_idname = "pptbf.export_params"
    bl_label = "Export PPTBF Parameters"
    bl_description = ("Write the parameters of the PPTBF Texture node to a file (the paper's "
                      "two-line .txt, or a .json preset)")
    bl_options = {'REGISTER'}

    filename_ext = ".txt"
    filter_glob: bpy.props.StringProperty(default="*.txt;*.json", options={'HIDDEN'})
    file_format: bpy.props.EnumProperty(
        name="Format", items=_FORMATS, default='PAPER',
        description="File format (when not set, a path ending in .json writes a preset)")

    def invoke(self, context, event):
        self.remember_target(context)
        if not self.filepath:
            try:
                ref = P.find_node(context, self.material, self.node_group, self.node)
                self.filepath = P.default_bake_name(ref) + _EXT[self.file_format]
            except P.NodeNotFound:
                pass
        return ExportHelper.invoke(self, context, event)

    def _wanted_ext(self):
        return _EXT[self.file_format]

    def check(self, context):
        fp = self.filepath
        stem, ext = os.path.splitext(fp)
        base = stem if ext.lower() in (".txt", ".json") else fp
        new = base + self._wanted_ext()
        if os.path.basename(base) and new != fp:
            self.filepath = new
            return True
        return False

    def execute(self, context):
        ref = self.target(context)
        if ref is None:
            return {'CANCELLED'}
        path = bpy.path.abspath(self.filepath)
        if not path or os.path.basename(path) == "":
            self.report({'ERROR'}, "no file name given")
            return {'CANCELLED'}
        if self.properties.is_property_set("file_format"):
            fmt = self.file_format
            stem, ext = os.path.splitext(path)
            if ext.lower() != _EXT[fmt]:
                path = (stem if ext.lower() in (".txt", ".json") else path) + _EXT[fmt]
        else:
            fmt = 'JSON' if path.lower().endswith(".json") else 'PAPER'
            if not os.path.splitext(path)[1]:
                path += _EXT[fmt]
        params = P.node_params(ref.node)
        try:
            if fmt == 'JSON':
                params_io.write_preset(path, params,
                                       name=os.path.splitext(os.path.basename(path))[0])
            else:
                params_io.write_paper(path, params)
        except (ParamError, OutputError, OSError) as ex:
            self.report({'ERROR'}, one_line(ex))
            return {'CANCELLED'}
        self.report({'INFO'}, f"PPTBF: wrote {path}")
        return {'FINISHED'}


CLASSES = (PPTBF_OT_import_params, PPTBF_OT_export_params)
