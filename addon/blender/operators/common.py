# SPDX-License-Identifier: GPL-3.0-or-later
"""What the PPTBF operators share: the properties naming the target node, and reporting."""

from __future__ import annotations

import bpy

from .. import params as node_params_mod

__all__ = ["NodeTarget", "one_line"]


def one_line(ex) -> str:
    msg = " ".join(str(ex).split())
    return msg or type(ex).__name__


class NodeTarget:
    """Mixin: ``material`` / ``node_group`` + ``node`` name the PPTBF node to act on
    (scripts, ``blender -b``); left empty, the operator uses the Shader Editor's active
    PPTBF node (or the active object's material, or the only PPTBF node of the file)."""

    material: bpy.props.StringProperty(
        name="Material", options={'SKIP_SAVE'},
        description="Material holding the PPTBF node (empty: the active node of the "
                    "Shader Editor)")
    node_group: bpy.props.StringProperty(
        name="Node Group", options={'SKIP_SAVE'},
        description="Node group holding the PPTBF node (instead of a material)")
    node: bpy.props.StringProperty(
        name="Node", options={'SKIP_SAVE'},
        description="Name of the PPTBF node (empty: the tree's active or only PPTBF node)")

    def target(self, context):
        """The NodeRef to act on; reports the error and returns None when there is none."""
        try:
            return node_params_mod.find_node(context, self.material, self.node_group, self.node)
        except node_params_mod.NodeNotFound as ex:
            self.report({'ERROR'}, one_line(ex))
            return None

    def remember_target(self, context):
        """Fix the target before a file browser or dialog (its context may differ)."""
        if self.material or self.node_group:
            return
        try:
            ref = node_params_mod.find_node(context, node=self.node)
        except node_params_mod.NodeNotFound:
            return
        if ref.kind == "MATERIAL":
            self.material = ref.owner_name
        elif ref.kind == "NODE_GROUP":
            self.node_group = ref.owner_name
        else:
            return
        self.node = ref.node.name
