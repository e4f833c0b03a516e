# SPDX-License-Identifier: GPL-3.0-or-later
"""Bake the OSL PPTBF (``osl/pptbf.osl``) with Cycles into float32 arrays.

``bake_osl`` (one image per call) is used by the tests (OSL against the oracle and the
numpy evaluator) and the benchmarks; ``OslEvaluator`` is the bake engine's evaluator
(``core.evaluators.Evaluator``): one compiled shader and one scene for its life, one bake
per batch of arbitrary points (``PointBaker``, docs/osl.md "Bake-engine evaluator"; three
with the per-cell outputs, ``cells=True``).
Everything happens in the current bpy session, in temporary scenes that are removed
afterwards (the user's scenes are not touched).

Pixel sampling. A Cycles bake evaluates each pixel once per sample at the position the
baker rasterises for it: with 1 sample that is the pixel centre plus a fixed nudge of
(0.001, 0.002) pixel (Blender's bake rasteriser subtracts 0.5 + 0.001 / 0.5 + 0.002 from
the UV-to-pixel mapping so that pixel-aligned UV edges are not hit exactly; measured:
baking the UV gives u = (i + 0.501)/N, v = (j + 0.502)/N at pixel (i, j), no jitter).
The reference samples (u, v) = (i/N, j/N) with no half-pixel offset. To make the bake
sample exactly that point, the UV goes through ``floor(UV * N) / N`` (Vector Math nodes)
before the script node: floor(UV*N) = i robustly (0.5 px margin against interpolation
error), and i/N is then the correctly rounded float32 quotient, i.e. the reference's
fl(i)/fl(N) bit for bit. Returned arrays are indexed [j, i] (row j = v index; Blender
images store row 0 at the bottom, so ``pixels`` reshaped to (N, N, 4) is already [j, i]).
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time

import numpy as np

import bpy

from ..core.evaluators import Evaluator

__all__ = ["bake_osl", "bake_script", "bake_voronoi", "prepare_osl_dir", "OSL_DIR", "PARAM_SOCKETS",
           "PointBaker", "OslEvaluator", "period_inputs", "domain_scale_for"]

OSL_DIR = os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "osl"))
SHADER_FILE = "pptbf.osl"

# The 28 parameter sockets of the script node, in file order (= schema names).
PARAM_SOCKETS = (
    "tiling_type", "jittering", "resolution", "rotation", "aspect_ratio",
    "turbulence_amplitude", "turbulence_gain", "turbulence_frequency", "window_shape",
    "window_arity", "window_larp", "window_norm", "window_smoothness", "window_blend",
    "window_sigwcell", "feature_bombing", "feature_norm", "feature_correlation",
    "feature_aniso", "feature_min_kernels", "feature_max_kernels", "feature_sigcos",
    "feature_sigcosvar", "feature_frequency", "feature_phase", "feature_thickness",
    "feature_curvature", "feature_orientation",
)


def _expose():
    """Make Cycles' OSL compiler and oslquery importable (bpy as a module).

    ``bpy.utils.expose_bundled_modules`` (Blender as a Python module) puts the bundled
    site-packages (oslquery, OpenImageIO) on ``sys.path``; where it is missing, the same
    folder is added by hand. Idempotent and cheap: called before every compilation.
    """
    fn = getattr(bpy.utils, "expose_bundled_modules", None)
    if fn is not None:
        fn()
        return
    if not getattr(bpy.app, "module", False):
        return                  # the Blender executable: already on sys.path
    import sys
    folder = os.path.join(bpy.utils.resource_path('LOCAL'), "python", "lib")
    if sys.platform != "win32":
        folder = os.path.join(folder, "python{:d}.{:d}".format(*sys.version_info[:2]))
    folder = os.path.join(folder, "site-packages")
    if os.path.isdir(folder) and folder not in sys.path:
        sys.path.insert(0, folder)


def prepare_osl_dir(tables=None, osl_dir=None) -> str:
    """The folder holding pptbf.osl and its headers.

    ``tables=None``: ``osl_dir`` (default: the project's ``osl/``) as it is. Otherwise a
    temporary copy whose ``pptbf_tables.h`` holds ``tables`` (e.g. the authors' tables for
    the tests); the caller may delete it (``shutil.rmtree``).
    """
    src = OSL_DIR if osl_dir is None else os.fspath(osl_dir)
    if tables is None:
        return src
    from ..core.osl_tables import tables_header
    dst = tempfile.mkdtemp(prefix="pptbf_osl_")
    for name in os.listdir(src):
        if name.endswith((".osl", ".h")) and name != "pptbf_tables.h":
            shutil.copyfile(os.path.join(src, name), os.path.join(dst, name))
    with open(os.path.join(dst, "pptbf_tables.h"), "w", encoding="ascii") as f:
        f.write(tables_header(tables))
    return dst


def _compile_script_node(node, path):
    _expose()
    import cycles.osl   # noqa: needs the bundled oslquery / OpenImageIO

    messages = []

    def report(kind, msg):
        messages.append((set(kind), msg))

    node.mode = 'EXTERNAL'
    node.filepath = path
    ok = cycles.osl.update_script_node(node, report)
    errors = [m for k, m in messages if 'ERROR' in k]
    if errors or not ok:
        raise RuntimeError(f"OSL compilation of {path} failed: " + "; ".join(errors or ["see stderr"]))


def _plane(name):
    me = bpy.data.meshes.new(name)
    me.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
    uv = me.uv_layers.new(name="UVMap")
    for loop, co in zip(uv.data, ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))):
        loop.uv = co
    me.update()
    return me


def _bake_scene(tag, margin=0):
    """A new scene set up for exact bakes: Cycles on the CPU with OSL, one sample, no
    denoising, a fixed seed and a tiny pixel filter (the pixel is sampled where the baker
    rasterises it), baking into image textures with ``margin`` pixels of margin."""
    scene = bpy.data.scenes.new(tag)
    scene.render.engine = 'CYCLES'
    cyc = scene.cycles
    cyc.device = 'CPU'
    cyc.shading_system = True          # OSL
    cyc.samples = 1
    cyc.use_adaptive_sampling = False
    cyc.use_denoising = False
    cyc.filter_width = 0.01
    cyc.seed = 0
    cyc.use_animated_seed = False
    scene.render.bake.margin = margin
    scene.render.bake.use_clear = True
    scene.render.bake.target = 'IMAGE_TEXTURES'
    return scene


def _bake_material(size, build, margin=0):
    """Bake the emission colour returned by ``build(node_tree, uv_socket)`` into a float image.

    Returns ``(pixels float32 (size, size, 4) [j, i], bake operator seconds)``. Everything
    is created in a temporary scene and removed afterwards.
    """
    size = int(size)
    tag = "PPTBF_bake"
    created = {}
    scene = _bake_scene(tag, margin)
    try:

        me = _plane(tag)
        created["mesh"] = me
        ob = bpy.data.objects.new(tag, me)
        created["object"] = ob
        scene.collection.objects.link(ob)

        mat = bpy.data.materials.new(tag)
        created["material"] = mat
        mat.use_nodes = True
        me.materials.append(mat)
        nt = mat.node_tree
        for n in list(nt.nodes):
            nt.nodes.remove(n)
        out = nt.nodes.new('ShaderNodeOutputMaterial')
        emit = nt.nodes.new('ShaderNodeEmission')
        emit.inputs['Strength'].default_value = 1.0
        tc = nt.nodes.new('ShaderNodeTexCoord')
        color = build(nt, tc.outputs['UV'])
        nt.links.new(color, emit.inputs['Color'])
        nt.links.new(emit.outputs[0], out.inputs['Surface'])

        img = bpy.data.images.new(tag, size, size, alpha=True, float_buffer=True)
        created["image"] = img
        img.colorspace_settings.name = 'Non-Color'
        tex = nt.nodes.new('ShaderNodeTexImage')
        tex.image = img
        tex.select = True
        nt.nodes.active = tex

        view_layer = scene.view_layers[0]
        view_layer.objects.active = ob
        ob.select_set(True, view_layer=view_layer)
        with bpy.context.temp_override(scene=scene, view_layer=view_layer, active_object=ob,
                                       object=ob, selected_objects=[ob],
                                       selected_editable_objects=[ob]):
            t0 = time.perf_counter()
            res = bpy.ops.object.bake(type='EMIT', margin=margin, use_clear=True)
            seconds = time.perf_counter() - t0
        if 'FINISHED' not in res:
            raise RuntimeError(f"bake failed: {res}")
        buf = np.empty(size * size * 4, dtype=np.float32)
        img.pixels.foreach_get(buf)
        return buf.reshape(size, size, 4), seconds
    finally:
        colls = {"object": bpy.data.objects, "mesh": bpy.data.meshes,
                 "material": bpy.data.materials, "image": bpy.data.images}
        for key in ("object", "mesh", "material", "image"):
            block = created.get(key)
            if block is not None:
                colls[key].remove(block)
        bpy.data.scenes.remove(scene)


def _snap_uv(nt, uv, size):
    """floor(uv * size) / size with Vector Math nodes (see the module docstring)."""
    mul = nt.nodes.new('ShaderNodeVectorMath')
    mul.operation = 'MULTIPLY'
    mul.inputs[1].default_value = (size, size, 1.0)
    flo = nt.nodes.new('ShaderNodeVectorMath')
    flo.operation = 'FLOOR'
    div = nt.nodes.new('ShaderNodeVectorMath')
    div.operation = 'DIVIDE'
    div.inputs[1].default_value = (size, size, 1.0)
    nt.links.new(uv, mul.inputs[0])
    nt.links.new(mul.outputs['Vector'], flo.inputs[0])
    nt.links.new(flo.outputs['Vector'], div.inputs[0])
    return div.outputs['Vector']


def bake_script(osl_path, inputs, outputs, size, snap=True, margin=0, link_vector=True):
    """Bake up to three float outputs of the OSL shader at ``osl_path`` on the UV square.

    ``inputs``: {socket name: value} for the script node; ``outputs``: up to 3 output
    socket names, baked into R, G, B. The shader's ``Vector`` input receives the UV,
    snapped to (i/N, j/N) when ``snap`` (see the module docstring); ``link_vector=False``
    leaves it unlinked (the shader's default). Returns
    ``{name: float32 (size, size) [j, i]}`` plus ``"seconds"`` (the bake operator's wall
    time: scene sync, OSL optimisation and JIT, render; image read-back excluded).
    """
    if not 1 <= len(outputs) <= 3:
        raise ValueError("1 to 3 outputs")
    size = int(size)

    def build(nt, uv):
        script = nt.nodes.new('ShaderNodeScript')
        _compile_script_node(script, os.fspath(osl_path))
        for name, value in inputs.items():
            sock = script.inputs[name]
            sock.default_value = int(value) if sock.bl_idname == 'NodeSocketInt' else float(value)
        if link_vector:
            nt.links.new(_snap_uv(nt, uv, size) if snap else uv, script.inputs['Vector'])
        comb = nt.nodes.new('ShaderNodeCombineXYZ')
        for c, name in enumerate(outputs):
            nt.links.new(script.outputs[name], comb.inputs[c])
        return comb.outputs[0]

    px, seconds = _bake_material(size, build, margin)
    result = {name: np.ascontiguousarray(px[:, :, c]) for c, name in enumerate(outputs)}
    result["seconds"] = seconds
    return result


def bake_voronoi(size, scale=10.0):
    """Benchmark baseline: Blender's Voronoi Texture (Smooth F1) baked the same way.

    Returns ``dict(distance=float32 (size, size), seconds=...)``.
    """
    def build(nt, uv):
        vor = nt.nodes.new('ShaderNodeTexVoronoi')
        vor.feature = 'SMOOTH_F1'
        vor.inputs['Scale'].default_value = scale
        nt.links.new(uv, vor.inputs['Vector'])
        return vor.outputs['Distance']

    px, seconds = _bake_material(size, build)
    return {"distance": np.ascontiguousarray(px[:, :, 0]), "seconds": seconds}


def bake_osl(params, size, domain_scale, tables=None, shift=(10.0, 10.0), osl_dir=None):
    """Bake the PPTBF of ``params`` (schema names, file values) at ``size`` x ``size``.

    Pixel (i, j) holds the value at (u, v) = (i/size, j/size), zoom = domain_scale /
    resolution (``domain_scale`` = size for the paper's domain, 400 for the project's "uv"
    domain). ``tables``: None = the project tables (the committed ``osl/pptbf_tables.h``),
    or a tables object (``.perm``, ``.noise``) compiled into a temporary copy of the shader.
    Returns ``dict(pptbf=float32 (size, size), random=..., seconds=bake time)``, [j, i].
    """
    folder = prepare_osl_dir(tables, osl_dir)
    try:
        inputs = {name: params[name] for name in PARAM_SOCKETS}
        inputs.update(domain_scale=float(domain_scale), shift_x=float(shift[0]),
                      shift_y=float(shift[1]))
        res = bake_script(os.path.join(folder, SHADER_FILE), inputs, ("PPTBF", "Random"), size)
        return {"pptbf": res["PPTBF"], "random": res["Random"], "seconds": res["seconds"]}
    finally:
        if tables is not None:
            shutil.rmtree(folder, ignore_errors=True)


# ------------------------------------------------------------------ the bake-engine evaluator

def domain_scale_for(zoom, resolution) -> float:
    """A float32 ``domain_scale`` d with fl(d / R) == zoom (the shader computes the zoom so).

    d = zoom * R is tried first (exact for the engine's zooms fl(W / R) and the integer
    zooms of seamless bakes), then its float32 neighbours.
    """
    z = np.float32(zoom)
    r = np.float32(int(resolution))
    d0 = np.float32(np.float64(z) * np.float64(r))
    cands = [d0]
    lo = hi = d0
    for _ in range(8):
        lo = np.nextafter(lo, np.float32(-np.inf))
        hi = np.nextafter(hi, np.float32(np.inf))
        cands += [lo, hi]
    for d in cands:
        if np.float32(d / r) == z:
            return float(d)
    raise ValueError(f"zoom {float(z)!r} is not reachable as domain_scale / {int(resolution)} in float32")


def period_inputs(period) -> dict:
    """Script-node inputs of the periodic mode for a ``periodic.Period`` (None: not periodic)."""
    out = {"period_x": 0, "period_y": 0, "period_ox": 0, "period_oy": 0}
    for m in range(4):
        out.update({f"noise_l{m}": 0, f"noise_ox{m}": 0, f"noise_oy{m}": 0})
    if period is None:
        return out
    out.update(period_x=int(period.px), period_y=int(period.py), period_ox=int(period.ox),
               period_oy=int(period.oy))
    for m, (L, nox, noy) in enumerate(period.noise or ()):
        out.update({f"noise_l{m}": int(L), f"noise_ox{m}": int(nox), f"noise_oy{m}": int(noy)})
    return out


def _float_image(name, w, h):
    img = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    img.colorspace_settings.name = 'Non-Color'
    img.alpha_mode = 'CHANNEL_PACKED'      # colours are data: never (un)premultiplied
    return img


class PointBaker:
    """One temporary scene whose bake evaluates a shader at arbitrary points.

    ``build(node_tree, vector_socket) -> colour socket``: the material. The points'
    (u, v) go into a float32 coordinate image (Non-Color, channel-packed alpha) sampled
    with 'Closest' interpolation by the bake's own pixel positions, so that bake pixel k
    receives exactly the float32 (u_k, v_k) of point k on its Vector socket. The scene,
    plane and material live until ``close()``; the two images are re-made only when the
    batch shape changes.
    """

    WIDTH = 1024          # image width of big batches (rows of WIDTH points)

    def __init__(self, build, tag="PPTBF_points"):
        self.tag = tag
        self._blocks = []
        self._images = None
        self.scene = scene = _bake_scene(tag, 0)
        me = _plane(tag)
        self._blocks.append((bpy.data.meshes, me))
        self.object = ob = bpy.data.objects.new(tag, me)
        self._blocks.insert(0, (bpy.data.objects, ob))
        scene.collection.objects.link(ob)
        self.material = mat = bpy.data.materials.new(tag)
        self._blocks.append((bpy.data.materials, mat))
        mat.use_nodes = True
        me.materials.append(mat)
        nt = mat.node_tree
        for n in list(nt.nodes):
            nt.nodes.remove(n)
        out = nt.nodes.new('ShaderNodeOutputMaterial')
        emit = nt.nodes.new('ShaderNodeEmission')
        emit.inputs['Strength'].default_value = 1.0
        self.coords = nt.nodes.new('ShaderNodeTexImage')
        self.coords.interpolation = 'Closest'
        self.coords.extension = 'EXTEND'
        nt.links.new(build(nt, self.coords.outputs['Color']), emit.inputs['Color'])
        nt.links.new(emit.outputs[0], out.inputs['Surface'])
        self.target = nt.nodes.new('ShaderNodeTexImage')
        self.target.select = True
        nt.nodes.active = self.target

    def _shape(self, n):
        w = min(self.WIDTH, n)
        h = -(-n // w)
        if self._images is None or self._images[0] != (w, h):
            self._drop_images()
            src = _float_image(self.tag + "_uv", w, h)
            dst = _float_image(self.tag + "_out", w, h)
            self._images = ((w, h), src, dst)
            self.coords.image = src
            self.target.image = dst
        return self._images

    def _drop_images(self):
        if self._images is not None:
            for img in self._images[1:]:
                bpy.data.images.remove(img)
            self._images = None

    def bake(self, u, v):
        """float32 (n, 3): the baked colour at the n points (u, v) (flattened)."""
        u = np.ascontiguousarray(u, dtype=np.float32).reshape(-1)
        v = np.ascontiguousarray(v, dtype=np.float32).reshape(-1)
        n = u.size
        if n == 0:
            return np.zeros((0, 3), np.float32)
        (w, h), src, dst = self._shape(n)
        buf = np.zeros((w * h, 4), np.float32)
        buf[:n, 0] = u
        buf[:n, 1] = v
        buf[:, 3] = 1.0
        src.pixels.foreach_set(buf.reshape(-1))
        src.update()
        del buf
        scene, ob = self.scene, self.object
        view_layer = scene.view_layers[0]
        view_layer.objects.active = ob
        ob.select_set(True, view_layer=view_layer)
        with bpy.context.temp_override(scene=scene, view_layer=view_layer, active_object=ob,
                                       object=ob, selected_objects=[ob],
                                       selected_editable_objects=[ob]):
            res = bpy.ops.object.bake(type='EMIT', margin=0, use_clear=True)
        if 'FINISHED' not in res:
            raise RuntimeError(f"Cycles bake failed: {res}")
        out = np.empty(w * h * 4, np.float32)
        dst.pixels.foreach_get(out)
        return np.ascontiguousarray(out.reshape(-1, 4)[:n, :3])

    def close(self):
        self._drop_images()
        for coll, block in self._blocks:
            try:
                coll.remove(block)
            except ReferenceError:      # already gone (e.g. the file was reset)
                pass
        self._blocks = []
        if self.scene is not None:
            try:
                bpy.data.scenes.remove(self.scene)
            except ReferenceError:
                pass
            self.scene = None


def _script_node(nt, vector, osl_path, inputs):
    """The compiled script node with ``inputs`` set and ``vector`` linked to its Vector."""
    script = nt.nodes.new('ShaderNodeScript')
    _compile_script_node(script, os.fspath(osl_path))
    for name, value in inputs.items():
        sock = script.inputs[name]
        sock.default_value = int(value) if sock.bl_idname == 'NodeSocketInt' else float(value)
    nt.links.new(vector, script.inputs['Vector'])
    return script


def _script_builder(osl_path, inputs, outputs):
    """``build`` for ``PointBaker``: the compiled script node, ``outputs`` -> R, G, B."""
    def build(nt, vector):
        script = _script_node(nt, vector, osl_path, inputs)
        comb = nt.nodes.new('ShaderNodeCombineXYZ')
        for c, name in enumerate(outputs):
            nt.links.new(script.outputs[name], comb.inputs[c])
        return comb.outputs[0]
    return build


# Per-cell outputs (cells=True): the 8 values in three bakes of 3 colour channels each;
# "Name.x" is a component of a point output (Separate XYZ), None an unused channel.
CELL_PASSES = (("PPTBF", "Random", "CellID"),
               ("CellPosition.x", "CellPosition.y", "EdgeDistance"),
               ("CellUV.x", "CellUV.y", None))


class _RoutedScript:
    """``build`` for ``PointBaker`` whose script outputs -> R, G, B are re-linked between
    bakes (``route``): one scene and one compiled shader for every pass. Only the outputs
    of the current pass are linked, so Cycles' OSL optimiser drops the others' code."""

    def __init__(self, osl_path, inputs):
        self._osl_path, self._inputs = osl_path, inputs
        self._nt = self._script = self._comb = None
        self._seps = {}

    def __call__(self, nt, vector):
        self._nt = nt
        self._script = _script_node(nt, vector, self._osl_path, self._inputs)
        self._comb = nt.nodes.new('ShaderNodeCombineXYZ')
        for base in ("CellPosition", "CellUV"):
            self._seps[base] = nt.nodes.new('ShaderNodeSeparateXYZ')
        return self._comb.outputs[0]

    def route(self, names):
        nt = self._nt
        targets = {self._comb} | set(self._seps.values())
        for link in list(nt.links):
            if link.to_node in targets:
                nt.links.remove(link)
        for c, name in enumerate(names):
            if name is None:
                continue
            base, _, comp = name.partition(".")
            src = self._script.outputs[base]
            if comp:
                sep = self._seps[base]
                if not sep.inputs[0].is_linked:
                    nt.links.new(src, sep.inputs[0])
                src = sep.outputs[comp.upper()]
            nt.links.new(src, self._comb.inputs[c])


class OslEvaluator(Evaluator):
    """The OSL PPTBF baked by Cycles in this Blender (``core.evaluators.Evaluator``).

    The shader is compiled once (with ``tables`` compiled in when given) into ONE
    temporary scene kept until ``close()``; every ``points`` call is one bake of an image
    whose pixels are the points (see ``PointBaker``). ``band_pixels``: the per-bake fixed
    cost (scene sync, OSL optimisation and JIT of the specialised shader, ~0.2-0.4 s) is
    amortised over 2^21 points (about 10 % of the CPU time left to it) while the two
    images stay at 32 MB each (docs/osl.md, "Bake-engine evaluator").

    ``cells=True``: ``grid``/``points`` answer ``(value, random, cells)``, ``cells`` float32
    ``(6,) + shape`` in ``CELL_CHANNELS`` order, from three bakes per batch (``CELL_PASSES``;
    docs/osl.md, "Per-cell outputs"); ``cells=False`` bakes exactly PPTBF and Random, once.
    """

    name = "osl"
    band_pixels = 1 << 21

    def __init__(self, params, zoom, tables=None, period=None, shift=(10.0, 10.0), cells=False,
                 osl_dir=None):
        super().__init__(params, zoom, tables, period, shift, cells)
        self._folder = prepare_osl_dir(tables, osl_dir)
        self._own_folder = tables is not None
        self._baker = self._router = None
        try:
            inputs = {name: params[name] for name in PARAM_SOCKETS}
            inputs.update(domain_scale=domain_scale_for(self.zoom, params["resolution"]),
                          shift_x=self.shift[0], shift_y=self.shift[1])
            if period is not None:          # (the defaults mean "not periodic")
                inputs.update(period_inputs(period))
            path = os.path.join(self._folder, SHADER_FILE)
            if self.cells:
                self._router = _RoutedScript(path, inputs)
                self._baker = PointBaker(self._router, "PPTBF_eval")
            else:       # exactly PPTBF, Random linked: nothing else is computed
                self._baker = PointBaker(_script_builder(path, inputs, ("PPTBF", "Random")),
                                         "PPTBF_eval")
        except Exception:
            self.close()
            raise

    def _bake_passes(self, u, v):
        """float32 (n, 8): value, random, then the CELL_CHANNELS (one bake per pass)."""
        if not self.cells:
            return self._baker.bake(u, v)[:, :2]
        out = np.empty((u.size, 3 * len(CELL_PASSES)), np.float32)
        for n, names in enumerate(CELL_PASSES):
            self._router.route(names)
            out[:, 3 * n:3 * n + 3] = self._baker.bake(u, v)
        # PPTBF, Random, CellID | pos x, pos y, edge | uv x, uv y, -  ->  value, random, id,
        # pos x, pos y, uv x, uv y, edge
        return out[:, [0, 1, 2, 3, 4, 6, 7, 5]]

    def points(self, u, v):
        if self._baker is None:
            raise RuntimeError("OSL evaluator is closed")
        u = np.asarray(u, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        shape = np.broadcast(u, v).shape
        u, v = np.broadcast_to(u, shape), np.broadcast_to(v, shape)
        nch = 8 if self.cells else 2
        out = np.empty((int(np.prod(shape, dtype=np.int64)), nch), np.float32)
        uf, vf = u.reshape(-1), v.reshape(-1)
        step = self.band_pixels
        for s in range(0, uf.size, step):
            out[s:s + step] = self._bake_passes(uf[s:s + step], vf[s:s + step])
        value = np.ascontiguousarray(out[:, 0].reshape(shape))
        random = np.ascontiguousarray(out[:, 1].reshape(shape))
        if not self.cells:
            return value, random
        return value, random, np.ascontiguousarray(out[:, 2:].T.reshape((6,) + shape))

    def close(self):
        if self._baker is not None:
            self._baker.close()
            self._baker = None
        if self._own_folder and self._folder:
            shutil.rmtree(self._folder, ignore_errors=True)
            self._folder = None


def main(argv=None) -> int:
    """``python -m addon.blender.osl_bake PARAMS.json SIZE DOMAIN_SCALE OUT.npz [TABLES_DIR]``.

    The CLI's ``--backend osl`` runs this in a bpy process of its own (the CLI process may
    hold the PyPI OpenImageIO, which must not meet Blender's bundled one).
    """
    import sys
    from ..core import params_io, tables as tables_mod
    args = sys.argv[1:] if argv is None else argv
    params = params_io.read_params(args[0])
    tabs = tables_mod.load_tables(args[4]) if len(args) > 4 else None
    res = bake_osl(params, int(args[1]), float(args[2]), tables=tabs)
    np.savez(args[3], pptbf=res["pptbf"], random=res["random"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
