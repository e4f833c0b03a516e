# SPDX-License-Identifier: GPL-3.0-or-later
"""Helpers for tests/test_node.py, imported inside fresh bpy subprocesses (never by pytest).

``enable(repo)`` installs the repository as the extension ``bl_ext.user_default.pptbf``
(a symlink in the isolated ``BLENDER_USER_EXTENSIONS``) and enables it through
``addon_utils`` (so its preferences exist). ``BakeScene`` is a plane with UVs (0,0)-(1,1),
a material whose Emission colour is (R, G, B) = three float outputs, and a float bake
target; ``bake()`` returns the (N, N, 4) float32 pixels, [j, i] (row j = v index).

Where a Cycles EMIT bake samples: pixel (i, j) of an N x N bake is evaluated once (1
sample, no jitter) at UV ((i + 0.501)/N, (j + 0.502)/N): the pixel centre plus the
(0.001, 0.002) pixel nudge of Blender's bake rasteriser (see addon/blender/osl_bake.py;
measured again by ``test_node.py``: evaluating numpy at the plain centres (i + 0.5)/N
agrees on only ~25 % of the pixels within 1e-4, at the nudged ones on all of them).
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile

import numpy as np

import bpy
import addon_utils

MODULE = "bl_ext.user_default.pptbf"
NODE = "ShaderNodePPTBFTexture"


def uv_grid(n, offset=(0.501, 0.502)):
    """float32 (u, v) [j, i] at ((i + ox)/n, (j + oy)/n)."""
    u = ((np.arange(n, dtype=np.float64) + offset[0]) / n).astype(np.float32)
    v = ((np.arange(n, dtype=np.float64) + offset[1]) / n).astype(np.float32)
    return np.meshgrid(u, v)


def _raise(ex):
    raise ex


def install(repo):
    ext = os.path.join(os.environ["BLENDER_USER_EXTENSIONS"], "user_default")
    os.makedirs(ext, exist_ok=True)
    link = os.path.join(ext, "pptbf")
    if not os.path.lexists(link):
        os.symlink(repo, link, target_is_directory=True)


def enable(repo=None, preview_resolution=None):
    """Enable the extension; returns its package module."""
    if repo is not None:
        install(repo)
    mod = addon_utils.enable(MODULE, default_set=True, handle_error=_raise)
    assert mod is not None, "addon_utils.enable failed"
    if preview_resolution is not None:
        bpy.context.preferences.addons[MODULE].preferences.preview_resolution = str(preview_resolution)
    return mod


def disable():
    addon_utils.disable(MODULE, default_set=True, handle_error=_raise)


def sub(name):
    """Submodule of the installed extension, e.g. sub('addon.core.evaluator')."""
    return importlib.import_module(f"{MODULE}.{name}")


def set_params(node, params):
    """Write a schema parameter set into a PPTBF node (enums: properties, others: sockets)."""
    schema = sub("addon.core.schema")
    for p in schema.ALL_PARAMS:
        value = params[p.name]
        if p.kind == "enum":
            setattr(node, p.name, p.choice(int(value))[1])
        else:
            node.inputs[p.label].default_value = value


def plane(name="PPTBF test plane"):
    me = bpy.data.meshes.new(name)
    me.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    uv = me.uv_layers.new(name="UVMap")
    for loop, co in zip(uv.data, ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))):
        loop.uv = co
    me.update()
    return me


def emission_material(name):
    """A new material whose tree is only an Emission into the Material Output:
    (material, tree, emission node)."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:   # Blender < 5.0
        mat.use_nodes = True
    tree = mat.node_tree
    for n in list(tree.nodes):
        tree.nodes.remove(n)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    emit = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(emit.outputs[0], out.inputs["Surface"])
    return mat, tree, emit


def cycles_point_sampled(scene, osl):
    """Cycles on the CPU (OSL or SVM), 1 sample, no adaptive sampling or denoising, a
    0.01 px pixel filter, seed 0: each pixel shows the shader at its centre."""
    scene.render.engine = 'CYCLES'
    cyc = scene.cycles
    cyc.device = 'CPU'
    cyc.shading_system = osl
    cyc.samples = 1
    cyc.use_adaptive_sampling = False
    cyc.use_denoising = False
    cyc.filter_width = 0.01
    cyc.seed = 0


def eevee_point_sampled(scene):
    """EEVEE (its identifier of this Blender version), 1 sample, no pixel filter."""
    r = scene.render
    engines = [e.identifier for e in r.bl_rna.properties["engine"].enum_items]
    r.engine = "BLENDER_EEVEE" if "BLENDER_EEVEE" in engines else "BLENDER_EEVEE_NEXT"
    r.filter_size = 0.0
    scene.eevee.taa_render_samples = 1


def ortho_camera(scene, scale, location):
    """An orthographic camera looking down -z from ``location``, the scene's camera."""
    cam = bpy.data.cameras.new("cam")
    cam.type = "ORTHO"
    cam.ortho_scale = scale
    co = bpy.data.objects.new("cam", cam)
    co.location = location
    scene.collection.objects.link(co)
    scene.camera = co
    return co


def raw_view(scene):
    """Raw view transform, no look: the render buffer holds the shader's values."""
    scene.view_settings.view_transform = "Raw"
    scene.view_settings.look = "None"


class BakeScene:
    """Plane + material (Emission of three float outputs) + bake image, Cycles CPU."""

    def __init__(self, size=128, osl=True, scene=None):
        self.size = int(size)
        self.scene = scene or bpy.context.scene
        sc = self.scene
        cycles_point_sampled(sc, osl)
        sc.render.bake.margin = 0
        sc.render.bake.use_clear = True
        sc.render.bake.target = 'IMAGE_TEXTURES'
        self.mesh = plane()
        self.object = bpy.data.objects.new("PPTBF test plane", self.mesh)
        sc.collection.objects.link(self.object)
        self.material, tree, self.emit = emission_material("PPTBF test material")
        self.mesh.materials.append(self.material)
        self.tree = tree
        self.emit.inputs['Strength'].default_value = 1.0
        self.comb = tree.nodes.new('ShaderNodeCombineXYZ')
        tree.links.new(self.comb.outputs[0], self.emit.inputs['Color'])
        self.image = bpy.data.images.new("PPTBF test bake", self.size, self.size, alpha=True,
                                         float_buffer=True)
        self.image.colorspace_settings.name = 'Non-Color'
        self.tex = tree.nodes.new('ShaderNodeTexImage')
        self.tex.image = self.image
        tree.nodes.active = self.tex

    @classmethod
    def reopened(cls, size):
        """The BakeScene of a .blend saved with one (the current file, after open_mainfile)."""
        self = cls.__new__(cls)
        self.size = int(size)
        self.scene = bpy.context.scene
        self.object = bpy.data.objects["PPTBF test plane"]
        self.mesh = self.object.data
        self.material = bpy.data.materials["PPTBF test material"]
        self.tree = self.material.node_tree
        self.comb = next(n for n in self.tree.nodes if n.bl_idname == "ShaderNodeCombineXYZ")
        self.tex = next(n for n in self.tree.nodes if n.bl_idname == "ShaderNodeTexImage")
        self.image = self.tex.image
        return self

    def add_node(self):
        return self.tree.nodes.new(NODE)

    def connect(self, *sockets):
        """Link up to three float sockets to R, G, B (the others are unlinked, 0)."""
        for inp in self.comb.inputs:
            for link in list(inp.links):
                self.tree.links.remove(link)
        for c, sock in enumerate(sockets):
            if sock is not None:
                self.tree.links.new(sock, self.comb.inputs[c])

    def bake(self):
        sc = self.scene
        vl = sc.view_layers[0]
        vl.objects.active = self.object
        self.object.select_set(True, view_layer=vl)
        self.tree.nodes.active = self.tex
        with bpy.context.temp_override(scene=sc, view_layer=vl, active_object=self.object,
                                       object=self.object, selected_objects=[self.object],
                                       selected_editable_objects=[self.object]):
            res = bpy.ops.object.bake(type='EMIT', margin=0, use_clear=True)
        assert 'FINISHED' in res, res
        n = self.size
        buf = np.empty(n * n * 4, dtype=np.float32)
        self.image.pixels.foreach_get(buf)
        return buf.reshape(n, n, 4)


def eevee_scene(size, scene=None):
    """A plane (UV 0..1) whose Emission shows (PPTBF, Random, Mask) of one new PPTBF node,
    an orthographic camera framing it, EEVEE with 1 sample, no filter, Raw view, and no
    anisotropic filtering (llvmpipe's blurs even a 1:1 texture lookup; a user preference,
    not the node's). Returns (scene, node)."""
    scene = scene or bpy.context.scene
    bpy.context.preferences.system.anisotropic_filter = "FILTER_0"
    me = plane()
    ob = bpy.data.objects.new("plane", me)
    scene.collection.objects.link(ob)
    mat, tree, emit = emission_material("m")
    me.materials.append(mat)
    comb = tree.nodes.new("ShaderNodeCombineXYZ")
    node = tree.nodes.new(NODE)
    for c, name in enumerate(("PPTBF", "Random", "Mask")):
        tree.links.new(node.outputs[name], comb.inputs[c])
    tree.links.new(comb.outputs[0], emit.inputs["Color"])
    ortho_camera(scene, 2.0, (0, 0, 5))
    eevee_point_sampled(scene)
    r = scene.render
    r.resolution_x = r.resolution_y = int(size)
    r.resolution_percentage = 100
    raw_view(scene)
    return scene, node


def image_pixels(img):
    w, h = img.size
    buf = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(buf)
    return buf.reshape(h, w, 4)


def render_result_pixels(scene):
    """Save the Render Result as a float EXR and read it back: (H, W, 4) float32."""
    path = os.path.join(tempfile.mkdtemp(prefix="pptbf_render_"), "render.exr")
    settings = scene.render.image_settings
    settings.file_format = 'OPEN_EXR'
    settings.color_depth = '32'
    bpy.data.images['Render Result'].save_render(filepath=path, scene=scene)
    img = bpy.data.images.load(path)
    img.colorspace_settings.name = 'Non-Color'
    px = image_pixels(img)
    bpy.data.images.remove(img)
    return px


def datablock_counts():
    """Numbers of datablocks of the kinds the node creates, plus their names."""
    return {
        "node_groups": sorted(g.name for g in bpy.data.node_groups),
        "images": sorted(i.name for i in bpy.data.images),
        "texts": sorted(t.name for t in bpy.data.texts),
    }


def pptbf_nodes():
    out = []
    colls = (bpy.data.materials, bpy.data.node_groups)
    for coll in colls:
        for idb in coll:
            tree = idb if isinstance(idb, bpy.types.NodeTree) else idb.node_tree
            if tree is None:
                continue
            out += [n for n in tree.nodes if n.bl_idname == NODE]
    return out


if __name__ == "__main__":   # pragma: no cover
    sys.exit("imported by tests/test_node.py subprocesses")
