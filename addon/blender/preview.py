# SPDX-License-Identifier: GPL-3.0-or-later
"""Preview images and equalisation curves of the "PPTBF Texture" nodes.

Every node owns two float images (packed into the .blend) that EEVEE, the viewport and
Cycles without OSL show -- "Preview" RGBA = (PPTBF, Cell UV x, Cell UV y, Edge Distance),
filtered by the group itself (four Closest lookups with bilinear weights; taps across a
jump of the PPTBF or a cell border dropped, ``node_tree``), and "Cells" RGBA = (Random,
Cell ID, Cell Position x, y), looked up Closest so that per-cell values are never blended
across cell borders -- and an
equalisation curve built from the structure's value distribution. With the node's
``tileable`` option they show the periodic version of the pattern (``periodic.tileable``),
the same function the OSL computes then. All are computed from the node's parameters by

* the GLSL PPTBF in Blender's ``gpu`` module (:mod:`.gpu_glsl`) wherever a GPU context exists
  (the UI; background mode once the GPU is initialised), in the main thread: the 128² sample
  at once, the full image band by band from the timer, so the UI keeps running;
* otherwise (or with the preference "CPU (numpy)") the numpy reference evaluator in a worker
  thread;
* or a renderer set by :func:`set_renderer` (tests, scripts), in the worker thread:

    renderer(params, size) -> (pptbf, random[, cells])

two float32 (size, size) arrays indexed [j, i] holding the values at the *pixel centres*
(u, v) = ((i + 0.5)/size, (j + 0.5)/size) of the UV square, in the project's "uv" domain
(zoom = 400 / resolution), project tables, and optionally the (6, size, size) cell channels
(``evaluators.CELL_CHANNELS``; zeros when left out). A renderer may take keyword arguments
``cancelled`` (a callable returning True when the result is no longer wanted; it may raise
:class:`Cancelled`), ``zoom`` and ``period`` (tileable nodes: the snapped zoom and the
``periodic.Period``; ``params`` are then the snapped parameters).

Refresh. A ``depsgraph_update_post`` handler notices parameter changes (signatures of
the parameters are kept on the node); after a short debounce (``bpy.app.timers``) the
128² distribution sample (also shown as a quick preview) and then the full-resolution
preview (add-on preferences) are rendered -- by GPU bands in timer ticks of about
:data:`TICK_BUDGET_S`, or by the worker thread whose results the timer applies in the main
thread. Without a UI (``bpy.app.background``) the sample and curve are updated
synchronously at every change, and the full previews before a render that shows them
(``render_pre``: any engine but Cycles with OSL) -- only those of the nodes the rendered
scene uses (``scene_nodes``), with a log line for each of them with linked parameters.
Before every save (``save_pre``, UI and background) every node gets its full-resolution
previews, so a saved file never carries the 128² sample. The resolution is the preference,
or with Auto one that follows the scene's render size (``preferences.auto_resolution``).
:func:`flush` does everything now.
:func:`simulate_ui` runs the UI path without a UI (tests and the latency benchmark drive
:func:`tick` themselves).
"""

from __future__ import annotations

import collections
import inspect
import threading
import time
import traceback

import numpy as np

import bpy
from bpy.app.handlers import persistent

from ..core import equalize, evaluator, evaluators, schema
from ..core.discontinuities import jumps_inside_cells
from . import gpu_glsl
from . import node_tree as nt
from . import preferences
from . import scene_nodes

__all__ = [
    "NODE_IDNAME", "Cancelled", "Spec", "preview_spec", "numpy_preview", "set_renderer",
    "render_preview", "node_params", "params_signature", "node_signature", "iter_nodes",
    "request", "request_all", "flush", "sync_all", "new_image", "new_cells_image",
    "write_image", "SAMPLE_SIZE", "uses_gpu", "simulate_ui", "ui_mode", "tick", "pending",
    "render_counts", "linked_warning", "prepare_render", "prepare_save",
]

NODE_IDNAME = "ShaderNodePPTBFTexture"
SAMPLE_SIZE = equalize.SAMPLE_SIZE
DEBOUNCE_S = 0.15
TICK_BUDGET_S = 0.05    # GPU work per timer tick in the UI (then the event loop runs again)
N_CELLS = len(evaluators.CELL_CHANNELS)
_C = {name: k for k, name in enumerate(evaluators.CELL_CHANNELS)}
_F = np.float32


class Cancelled(Exception):
    """Raised by a renderer whose result is no longer wanted."""


# --- renderer -------------------------------------------------------------------------------

class Spec(tuple):
    """What a node's preview shows: ``(params, zoom, period)`` -- the evaluated parameter set,
    its uv-domain zoom (400 / resolution) and, for a tileable node, the snapped parameters,
    integer zoom and ``periodic.Period`` of ``periodic.tileable`` (else period None)."""

    __slots__ = ()

    def __new__(cls, params, zoom, period=None):
        return super().__new__(cls, (params, _F(zoom), period))

    params = property(lambda self: self[0])
    zoom = property(lambda self: self[1])
    period = property(lambda self: self[2])


def preview_spec(params, tileable=False) -> Spec:
    """The :class:`Spec` of a node's parameter set (``tileable``: its Tileable option)."""
    if not tileable:
        return Spec(params, evaluator.domain_zoom(params, SAMPLE_SIZE, "uv"))
    params2, zoom2, period, _moved = nt.tileable_params(params)   # periodic.tileable on UV
    return Spec(params2, zoom2, period)


def _as_spec(spec) -> Spec:
    return spec if isinstance(spec, Spec) else preview_spec(spec)


def numpy_preview(params, size, cancelled=None, *, zoom=None, period=None, cells=False):
    """The numpy reference at the pixel centres of a size x size image (uv domain):
    ``(pptbf, random)``, or ``(pptbf, random, cells)`` with ``cells`` (6, size, size).
    ``zoom`` / ``period``: a tileable node's (default: 400 / resolution, not periodic)."""
    size = int(size)
    if zoom is None:
        zoom = evaluator.domain_zoom(params, size, "uv")
    ev = evaluators.NumpyEvaluator(params, zoom, period=period, cells=cells)
    out_v = np.empty((size, size), _F)
    out_r = np.empty((size, size), _F)
    out_c = np.empty((N_CELLS, size, size), _F) if cells else None
    rows = max(1, evaluator.CHUNK // size)
    with np.errstate(all="ignore"):
        for j0 in range(0, size, rows):
            if cancelled is not None and cancelled():
                raise Cancelled()
            j1 = min(size, j0 + rows)
            got = ev.grid(size, j0, j1, 0.5)
            out_v[j0:j1], out_r[j0:j1] = got[0], got[1]
            if cells:
                out_c[:, j0:j1] = got[2]
    return (out_v, out_r, out_c) if cells else (out_v, out_r)


_renderer = None
render_counts = collections.Counter()   # renders per backend ("glsl", "numpy", "custom") and
                                        # full-size renders per inner group ("full:<name>")


def set_renderer(fn=None):
    """Replace the preview renderer (None: back to :func:`numpy_preview`)."""
    global _renderer
    _renderer = fn
    _samples.clear()
    request_all()


def _keywords(fn) -> set:
    try:
        return set(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        return set()


def uses_gpu() -> bool:
    """Whether previews are rendered by GLSL in Blender's GPU module now (main thread only)."""
    return (_renderer is None and preferences.preview_backend() != 'NUMPY'
            and gpu_glsl.available())


class GpuJob:
    """A banded GPU render of a preview at ``size``² pixel centres: ``step()`` renders the next
    band of rows; ``pptbf``, ``random`` (size, size) and ``cells`` (6, size, size) float32."""

    def __init__(self, spec, size, band_pixels=None):
        spec = _as_spec(spec)
        self.size = size = int(size)
        bp = gpu_glsl.band_pixels_for(TICK_BUDGET_S) if band_pixels is None else int(band_pixels)
        self._ev = gpu_glsl.BlenderGpuEvaluator(spec.params, spec.zoom, None, spec.period,
                                                cells=True, band_pixels=bp)
        local = gpu_glsl.LOCAL
        self.rows = min(max(local, bp // size // local * local), -(-size // local) * local)
        self.pptbf = np.empty((size, size), _F)
        self.random = np.empty((size, size), _F)
        self.cells = np.empty((N_CELLS, size, size), _F)
        self.next_row = 0

    @property
    def done(self) -> bool:
        return self.next_row >= self.size

    def step(self) -> bool:
        if self.done:
            return True
        y0 = self.next_row
        y1 = min(self.size, y0 + self.rows)
        self.pptbf[y0:y1], self.random[y0:y1], self.cells[:, y0:y1] = \
            self._ev.grid(self.size, y0, y1, 0.5)
        self.next_row = y1
        return self.done

    def run(self):
        while not self.step():
            pass
        return self.pptbf, self.random, self.cells


def glsl_job(spec, size):
    """A banded GPU render of the preview at ``size``² pixel centres (uv domain)."""
    return GpuJob(spec, size)


def render_preview(spec, size, cancelled=None, gpu=False):
    """(pptbf, random, cells) of ``spec`` (a :class:`Spec`, or a parameter set: not tileable)
    at ``size``² pixel centres: GLSL in the GPU module when ``gpu`` (main thread), else the
    current CPU renderer."""
    spec = _as_spec(spec)
    if gpu:
        render_counts["glsl"] += 1
        return glsl_job(spec, size).run()
    size = int(size)
    fn = _renderer
    if fn is None:
        render_counts["numpy"] += 1
        return numpy_preview(spec.params, size, cancelled, zoom=spec.zoom, period=spec.period,
                             cells=True)
    render_counts["custom"] += 1
    names = _keywords(fn)
    kw = {k: v for k, v in (("cancelled", cancelled), ("zoom", spec.zoom),
                            ("period", spec.period)) if k in names and v is not None}
    res = fn(spec.params, size, **kw)
    pptbf, random = (np.asarray(a, dtype=_F).reshape(size, size) for a in res[:2])
    cells = (np.asarray(res[2], dtype=_F).reshape(N_CELLS, size, size) if len(res) > 2
             else np.zeros((N_CELLS, size, size), _F))
    return pptbf, random, cells


# --- node parameters ------------------------------------------------------------------------

_ENUM_VALUES = {p.name: {c[1]: c[0] for c in p.choices} for p in nt.ENUM_PARAMS}


def node_params(node) -> dict:
    """The schema parameter set of a node (enums from its properties, the rest from the
    values of its input sockets)."""
    vals = {}
    for p in schema.ALL_PARAMS:
        if p.kind == "enum":
            vals[p.name] = _ENUM_VALUES[p.name].get(getattr(node, p.name), int(p.default))
            continue
        sock = node.inputs.get(p.label)
        v = p.default if sock is None else sock.default_value
        if p.kind == "int":
            v = int(v)
        else:
            v = float(v)
        vals[p.name] = min(max(v, p.min), p.max)
    try:
        return schema.validate(vals, "<PPTBF node>")
    except schema.ParamError:
        return schema.defaults()


def params_signature(params) -> str:
    """The 28 file parameters as a string (what the preview depends on)."""
    return " ".join(str(params[n]) if isinstance(params[n], int) else schema.format_float32(params[n])
                    for n in schema.FILE_NAMES)


def is_tileable(node) -> bool:
    return bool(getattr(node, "tileable", False))


def node_signature(node, params=None) -> str:
    """What the node's preview and curve depend on: its parameters and the Tileable option."""
    sig = params_signature(node_params(node) if params is None else params)
    return sig + " tileable" if is_tileable(node) else sig


def curve_signature(sig: str, coverage: float) -> str:
    return f"{sig} @{schema.format_float32(coverage)}"


def _data_collections():
    return (bpy.data.materials, bpy.data.node_groups, bpy.data.worlds, bpy.data.lights,
            bpy.data.linestyles)


def iter_trees():
    """Every local shader node tree (materials, worlds, lights, line styles, groups)."""
    for coll in _data_collections():
        for idb in coll:
            if idb.library is not None:
                continue
            tree = idb if isinstance(idb, bpy.types.NodeTree) else getattr(idb, "node_tree", None)
            if tree is not None and tree.bl_idname == "ShaderNodeTree":
                yield tree


def iter_nodes():
    """(tree, node) of every PPTBF Texture node in local data."""
    for tree in iter_trees():
        if tree.get(nt.TAG) is not None:
            continue          # our own groups hold no PPTBF node
        for node in tree.nodes:
            if node.bl_idname == NODE_IDNAME:
                yield tree, node


# --- images ---------------------------------------------------------------------------------

def new_image(size=SAMPLE_SIZE):
    return nt.new_fallback_image(".PPTBF Preview", size, "preview")


def new_cells_image(size=SAMPLE_SIZE):
    return nt.new_fallback_image(".PPTBF Cells", size, "cells")


def _fill(img, size, channels):
    """Write four (size, size) channels as the RGBA of ``img`` (resized) and pack it."""
    if tuple(img.size) != (size, size):
        img.scale(size, size)
    buf = np.empty((size, size, 4), _F)
    for c, a in enumerate(channels):
        buf[..., c] = np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0)
    img.pixels.foreach_set(buf.ravel())
    img.update()
    img.pack()
    return img


def _own_image(tree, get, put, make, size):
    img = get(tree)
    if img is None or img.library is not None:
        img = make(size)
        put(tree, img)
    return img


def write_image(node, pptbf, random, cells=None):
    """Fill the node's two images (see the module docstring; ``cells`` None: zeros) and pack
    them."""
    tree = node.node_tree
    size = int(pptbf.shape[0])
    if cells is None:
        cells = np.zeros((N_CELLS, size, size), _F)
    img = _own_image(tree, nt.inner_image, nt.set_inner_image, new_image, size)
    _fill(img, size, (pptbf, cells[_C["cell_uv_x"]], cells[_C["cell_uv_y"]],
                      cells[_C["edge_distance"]]))
    nt.set_preview_size(tree, size)     # the node filters the image itself
    nt.set_preview_jump(tree, float(np.max(pptbf, initial=0.0, where=np.isfinite(pptbf))),
                        jumps_inside_cells(node_params(node)))
    cimg = _own_image(tree, nt.inner_cells_image, nt.set_inner_cells_image, new_cells_image, size)
    _fill(cimg, size, (random, cells[_C["cell_id"]], cells[_C["cell_position_x"]],
                       cells[_C["cell_position_y"]]))
    return img


def _apply_curve(node, sample, coverage, csig):
    xs, ys = equalize.curve_points(sample, coverage)
    nt.set_curve(node.node_tree, equalize.segments(xs, ys))
    node.curve_signature = csig


# --- worker thread --------------------------------------------------------------------------

class _Worker:
    def __init__(self):
        self._cv = threading.Condition()
        self._requests = collections.OrderedDict()   # key -> (sig, spec, need_sample, full)
        self._results = collections.deque()
        self._active = None
        self._stop = False
        self._thread = None

    def submit(self, key, sig, spec, need_sample, full):
        with self._cv:
            self._requests[key] = (sig, spec, need_sample, full)
            self._requests.move_to_end(key)
            if self._thread is None or not self._thread.is_alive():
                self._stop = False
                self._thread = threading.Thread(target=self._run, name="PPTBF preview",
                                                daemon=True)
                self._thread.start()
            self._cv.notify_all()

    def _wanted(self, key, sig):
        with self._cv:
            if self._stop:
                return False
            req = self._requests.get(key)
            return req is None or req[0] == sig

    def _run(self):
        while True:
            with self._cv:
                while not self._requests and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                key, (sig, spec, need_sample, full) = self._requests.popitem(last=False)
                self._active = key
            cancelled = lambda: not self._wanted(key, sig)  # noqa: E731
            try:
                if need_sample:
                    sample = render_preview(spec, SAMPLE_SIZE, cancelled)
                    self._results.append(("sample", key, sig, sample))
                if full and not cancelled():
                    image = render_preview(spec, full, cancelled)
                    self._results.append(("full", key, sig, image))
                self._results.append(("done", key, sig, None))
            except Cancelled:
                self._results.append(("done", key, sig, None))
            except Exception:
                traceback.print_exc()
                self._results.append(("done", key, sig, None))
            finally:
                with self._cv:
                    self._active = None
                    self._cv.notify_all()

    def pop_results(self):
        out = []
        while self._results:
            out.append(self._results.popleft())
        return out

    def idle(self):
        with self._cv:
            return not self._requests and self._active is None

    def has_results(self):
        return bool(self._results)

    def wait_idle(self, timeout=None):
        end = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while self._requests or self._active is not None:
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def stop(self):
        with self._cv:
            self._stop = True
            self._requests.clear()
            self._cv.notify_all()
        t = self._thread
        if t is not None:
            t.join(timeout=10)
        self._thread = None
        self._results.clear()


_worker = _Worker()
_samples = collections.OrderedDict()   # node signature -> (pptbf, random, cells) SAMPLE_SIZE²
_SAMPLES_MAX = 32
_submitted = {}                        # inner group name -> params signature in flight
_gpu_jobs = collections.OrderedDict()  # inner group name -> ((sig, size), GpuJob)
_dirty = False
_dirty_time = 0.0
_simulated_ui = False


def ui_mode() -> bool:
    """The UI refresh path (debounced, asynchronous) rather than background's synchronous one."""
    return _simulated_ui or not bpy.app.background


def simulate_ui(on=True):
    """Run the UI refresh path in background mode (no timers: the caller calls :func:`tick`)."""
    global _simulated_ui
    _simulated_ui = bool(on)


def pending() -> bool:
    """Whether any refresh is waiting or running."""
    return _dirty or bool(_gpu_jobs) or not _worker.idle() or _worker.has_results()


def _finish_gpu_job(key, sig_size, job):
    sig, size = sig_size
    for node in _owners().get(key, ()):
        if not _editable(node) or node_signature(node) != sig:
            continue
        try:
            write_image(node, job.pptbf, job.random, job.cells)
            node.preview_signature = f"{sig}|{size}"
        except Exception:
            traceback.print_exc()


def pump_gpu(budget_s=TICK_BUDGET_S):
    """Advance the GPU preview jobs by bands for about ``budget_s`` seconds (None: finish
    them); apply the finished ones. Returns whether jobs remain."""
    end = None if budget_s is None else time.monotonic() + budget_s
    while _gpu_jobs:
        key, (sig_size, job) = next(iter(_gpu_jobs.items()))
        try:
            done = job.step()
        except Exception:
            traceback.print_exc()
            _gpu_jobs.pop(key, None)
            continue
        if done:
            _gpu_jobs.pop(key, None)
            _finish_gpu_job(key, sig_size, job)
        if end is not None and time.monotonic() >= end:
            break
    return bool(_gpu_jobs)


def _cache_sample(sig, sample):
    _samples[sig] = sample
    _samples.move_to_end(sig)
    while len(_samples) > _SAMPLES_MAX:
        _samples.popitem(last=False)


def _preview_size_of(node):
    s = node.preview_signature
    return int(s.rsplit("|", 1)[1]) if "|" in s else 0


def _preview_sig_of(node):
    s = node.preview_signature
    return s.rsplit("|", 1)[0] if "|" in s else ""


def _editable(node):
    tree = node.node_tree
    return tree is not None and tree.library is None and node.id_data is not None \
        and node.id_data.library is None


def request(node, *, sync=False, full=None, size=None):
    """Bring the curve and preview of ``node`` up to date.

    ``sync``: compute what is missing now (the sample, and the full preview when ``full``);
    otherwise missing renders go to the worker thread. ``full``: whether the
    full-resolution preview is wanted (default: yes in the UI, no in background mode).
    ``size``: its resolution (default: the preference, Auto from the context's scene;
    with Auto, finer for patterns with jumps, ``preferences.pattern_resolution``).
    """
    if not _editable(node):
        return
    if full is None:
        full = ui_mode()
    tree = node.node_tree
    params = node_params(node)
    tileable = is_tileable(node)
    nt.apply_tileable(tree, params, tileable)   # the OSL side of Tileable follows the sockets
    sig = node_signature(node, params)
    csig = curve_signature(sig, params["threshold"])
    size = preferences.pattern_resolution(
        preferences.preview_resolution() if size is None else size, params)
    spec = None
    sample = _samples.get(sig)
    gpu = uses_gpu()
    if sample is None and (sync or gpu):
        # on the GPU the 128² sample takes milliseconds (once the shader is compiled)
        spec = preview_spec(params, tileable)
        sample = render_preview(spec, SAMPLE_SIZE, gpu=gpu)
        _cache_sample(sig, sample)
    if sample is not None:
        if node.curve_signature != csig:
            _apply_curve(node, sample[0], params["threshold"], csig)
        if _preview_sig_of(node) != sig:
            write_image(node, *sample)
            node.preview_signature = f"{sig}|{SAMPLE_SIZE}"
    need_full = full and size != SAMPLE_SIZE and node.preview_signature != f"{sig}|{size}"
    key = tree.name
    if need_full and spec is None:
        spec = preview_spec(params, tileable)
    if sync and need_full:
        _gpu_jobs.pop(key, None)
        render_counts[f"full:{key}"] += 1
        image = render_preview(spec, size, gpu=gpu)
        write_image(node, *image)
        node.preview_signature = f"{sig}|{size}"
        need_full = False
    if gpu and need_full:
        job = _gpu_jobs.get(key)
        if job is None or job[0] != (sig, size):
            render_counts["glsl"] += 1
            render_counts[f"full:{key}"] += 1
            _gpu_jobs[key] = ((sig, size), glsl_job(spec, size))
            _gpu_jobs.move_to_end(key)
        _ensure_timer(0.0)
        need_full = False
    elif key in _gpu_jobs and _gpu_jobs[key][0] != (sig, size):
        del _gpu_jobs[key]      # stale: the parameters moved on
    if sample is None or need_full:
        if _submitted.get(key) != sig:
            _submitted[key] = sig
            if need_full:
                render_counts[f"full:{key}"] += 1
            _worker.submit(key, sig, spec or preview_spec(params, tileable), sample is None,
                           size if need_full else 0)
            _ensure_timer(0.05)


def _owners():
    """inner group name -> [nodes]; gives nodes that share an inner group their own copy."""
    owners = collections.defaultdict(list)
    for _tree, node in iter_nodes():
        if node.node_tree is not None:
            owners[node.node_tree.name].append(node)
    for name, nodes in list(owners.items()):
        for node in nodes[1:]:
            if _editable(node):
                make_single_user(node)
                owners[node.node_tree.name].append(node)
        owners[name] = nodes[:1]
    return owners


def make_single_user(node):
    """Give ``node`` its own inner group and preview image (copies)."""
    tree = node.node_tree
    copy = tree.copy()
    img = nt.inner_image(tree)
    if img is not None:
        nt.set_inner_image(copy, img.copy())
    cimg = nt.inner_cells_image(tree)
    if cimg is not None:
        nt.set_inner_cells_image(copy, cimg.copy())
    node.node_tree = copy


def scan(sync=None, full=None, size=None):
    """Check every node; request what is stale."""
    if sync is None:
        sync = not ui_mode()
    owners = _owners()
    if not owners:
        nt.collect_garbage()
    for nodes in owners.values():
        for node in nodes:
            try:
                request(node, sync=sync, full=full, size=size)
            except Exception:
                traceback.print_exc()


def apply_results():
    results = _worker.pop_results()
    if not results:
        return
    owners = None
    for kind, key, sig, data in results:
        if kind == "done":
            if _submitted.get(key) == sig:
                del _submitted[key]
            continue
        if kind == "sample":
            _cache_sample(sig, data)
        if owners is None:
            owners = _owners()
        for node in owners.get(key, ()):
            if not _editable(node):
                continue
            params = node_params(node)
            if node_signature(node, params) != sig:
                continue
            try:
                if kind == "sample":
                    csig = curve_signature(sig, params["threshold"])
                    if node.curve_signature != csig:
                        _apply_curve(node, data[0], params["threshold"], csig)
                    if _preview_sig_of(node) != sig:
                        write_image(node, *data)
                        node.preview_signature = f"{sig}|{SAMPLE_SIZE}"
                elif kind == "full":
                    write_image(node, *data)
                    node.preview_signature = f"{sig}|{data[0].shape[0]}"
            except Exception:
                traceback.print_exc()
    # nodes that changed again while rendering
    mark_dirty()


def _settle(timeout=None):
    """Finish the worker's and the GPU's pending renders and apply them."""
    _worker.wait_idle(timeout)
    apply_results()
    if gpu_glsl.available():
        pump_gpu(None)
    else:
        _gpu_jobs.clear()


def flush(timeout=None, full=True, size=None):
    """Compute and apply everything pending now (scripts, background renders, tests)."""
    _settle(timeout)
    scan(sync=True, full=full, size=size)
    global _dirty
    _dirty = False


def linked_warning(path, node):
    """The render-log line for a node whose linked parameters the fallback cannot follow
    (None when no parameter socket is linked)."""
    labels = nt.linked_params(node)
    if not labels:
        return None
    return (f"PPTBF: {path}: linked {', '.join(labels)} -- evaluated only by Cycles with OSL; "
            f"this render uses their unlinked values")


def prepare_render(scene):
    """Before a render of ``scene``: the curves of the nodes it uses, and where the engine
    shows the previews, their full-resolution previews (at the scene's size) and a log
    line for each one with linked parameters. Nodes the scene does not use are left alone."""
    _settle()
    _owners()               # nodes sharing an inner group get their own first
    shows = engine_shows_preview(scene)
    size = preferences.preview_resolution(scene)
    for path, node in scene_nodes.used_nodes(scene, NODE_IDNAME):
        try:
            request(node, sync=True, full=shows, size=size)
            line = linked_warning(path, node) if shows else None
            if line:
                print(line)
        except Exception:
            traceback.print_exc()


def _print_linked_warnings(scene):
    """The linked-parameter lines of a render of ``scene``, reading only (sockets'
    ``is_linked``; no writes: safe outside the main thread)."""
    try:
        if not engine_shows_preview(scene):
            return
        for path, node in scene_nodes.used_nodes(scene, NODE_IDNAME):
            line = linked_warning(path, node)
            if line:
                print(line)
    except Exception:
        traceback.print_exc()


def prepare_save():
    """Before a save: every node's full-resolution previews (never the 128² sample)."""
    flush(full=True)


def sync_all(full=True):
    flush(full=full)


def request_all():
    mark_dirty()


# --- timers and handlers --------------------------------------------------------------------

def mark_dirty():
    global _dirty, _dirty_time
    _dirty = True
    _dirty_time = time.monotonic()
    _ensure_timer(DEBOUNCE_S)


def _ensure_timer(delay):
    if bpy.app.background:
        return      # no event loop (simulate_ui: the caller ticks)
    if not bpy.app.timers.is_registered(tick):
        bpy.app.timers.register(tick, first_interval=delay)


def tick():
    """The refresh timer: apply worker results, start a debounced scan, advance GPU bands.
    Returns the delay until the next call (None: nothing left to do)."""
    global _dirty
    try:
        apply_results()
        if _dirty:
            wait = DEBOUNCE_S - (time.monotonic() - _dirty_time)
            if wait > 0:
                return wait
            _dirty = False
            scan(sync=False)
        if _gpu_jobs:
            if gpu_glsl.available():
                pump_gpu(TICK_BUDGET_S)
            else:
                _gpu_jobs.clear()
    except Exception:
        traceback.print_exc()
    if _gpu_jobs:
        return 0.001        # let the event loop run, then the next bands
    if _dirty or not _worker.idle() or _worker.has_results():
        return 0.1
    return None


_WATCHED = (bpy.types.Material, bpy.types.NodeTree, bpy.types.World, bpy.types.Light)


@persistent
def _on_depsgraph(scene, depsgraph=None):
    try:
        if depsgraph is not None and not any(isinstance(u.id, _WATCHED) for u in depsgraph.updates):
            return
    except ReferenceError:
        return
    if not ui_mode():
        try:
            scan(sync=True, full=False)
        except Exception:
            traceback.print_exc()
    else:
        mark_dirty()


@persistent
def _on_load(*_args):
    _submitted.clear()
    _gpu_jobs.clear()
    try:
        nt.upgrade_osl_groups()
    except Exception:
        traceback.print_exc()
    mark_dirty()
    if not ui_mode():
        scan(sync=True, full=False)


@persistent
def _on_undo(*_args):
    _submitted.clear()
    _gpu_jobs.clear()
    mark_dirty()


def engine_shows_preview(scene) -> bool:
    """Whether a render of ``scene`` shows the preview images: anything but Cycles with OSL
    on a device that runs it (the CPU; OptiX among the GPUs)."""
    if scene.render.engine != "CYCLES" or not getattr(scene.cycles, "shading_system", False):
        return True
    if getattr(scene.cycles, "device", "CPU") != "GPU":
        return False
    cycles = bpy.context.preferences.addons.get("cycles")
    kind = getattr(getattr(cycles, "preferences", None), "compute_device_type", "NONE")
    return kind not in ("OPTIX", "NONE")


@persistent
def _on_render_pre(scene, *_args):
    if getattr(scene, "name", "") == gpu_glsl.INIT_SCENE:
        return      # gpu_glsl.ensure_context's empty render shows no node
    # Previews only where the render runs in the main thread (background); the UI keeps
    # its timer. A UI (F12) render runs here in its own thread: only the log line then.
    if not bpy.app.background or threading.current_thread() is not threading.main_thread():
        _print_linked_warnings(scene)
        return
    try:
        prepare_render(scene)
    except Exception:
        traceback.print_exc()


@persistent
def _on_save_pre(*_args):
    if threading.current_thread() is not threading.main_thread():
        return
    try:
        prepare_save()
    except Exception:
        traceback.print_exc()


@persistent
def _on_bake_pre(*_args):
    if threading.current_thread() is not threading.main_thread():
        return
    try:
        scene = bpy.context.scene
        flush(full=bpy.app.background and engine_shows_preview(scene),
              size=preferences.preview_resolution(scene))
    except Exception:
        traceback.print_exc()


_HANDLERS = (
    ("depsgraph_update_post", _on_depsgraph),
    ("load_post", _on_load),
    ("undo_post", _on_undo),
    ("redo_post", _on_undo),
    ("render_pre", _on_render_pre),
    ("object_bake_pre", _on_bake_pre),
    ("save_pre", _on_save_pre),
)


def register():
    for name, fn in _HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        if fn not in lst:
            lst.append(fn)


def unregister():
    global _dirty
    for name, fn in _HANDLERS:
        lst = getattr(bpy.app.handlers, name)
        while fn in lst:
            lst.remove(fn)
    if bpy.app.timers.is_registered(tick):
        bpy.app.timers.unregister(tick)
    _worker.stop()
    _samples.clear()
    _submitted.clear()
    _gpu_jobs.clear()
    gpu_glsl.release()
    _dirty = False
