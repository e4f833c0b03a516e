# SPDX-License-Identifier: GPL-3.0-or-later
"""Preview images and equalisation curves of the "PPTBF Texture" nodes.

Every node owns a float image (R = raw PPTBF, G = Random, packed into the .blend) that
EEVEE, the viewport and Cycles without OSL show, and an equalisation curve built from the
structure's value distribution. Both are computed from the node's parameters by

* the GLSL PPTBF in Blender's ``gpu`` module (:mod:`.gpu_glsl`) wherever a GPU context exists
  (the UI; background mode once the GPU is initialised), in the main thread: the 128² sample
  at once, the full image band by band from the timer, so the UI keeps running;
* otherwise (or with the preference "CPU (numpy)") the numpy reference evaluator in a worker
  thread;
* or a renderer set by :func:`set_renderer` (tests, scripts), in the worker thread:

    renderer(params, size) -> (pptbf, random)

two float32 (size, size) arrays indexed [j, i] holding the values at the *pixel centres*
(u, v) = ((i + 0.5)/size, (j + 0.5)/size) of the UV square, in the project's "uv" domain
(zoom = 400 / resolution), project tables. A renderer may take a keyword argument
``cancelled`` (a callable returning True when the result is no longer wanted) and raise
:class:`Cancelled`.

Refresh. A ``depsgraph_update_post`` handler notices parameter changes (signatures of
the parameters are kept on the node); after a short debounce (``bpy.app.timers``) the
128² distribution sample (also shown as a quick preview) and then the full-resolution
preview (add-on preferences) are rendered -- by GPU bands in timer ticks of about
:data:`TICK_BUDGET_S`, or by the worker thread whose results the timer applies in the main
thread. Without a UI (``bpy.app.background``) the sample and curve are updated
synchronously at every change, and the full previews before a render that shows them
(``render_pre``: any engine but Cycles with OSL). :func:`flush` does everything now.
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

from ..core import equalize, evaluator, schema
from . import gpu_glsl
from . import node_tree as nt
from . import preferences

__all__ = [
    "NODE_IDNAME", "Cancelled", "numpy_preview", "set_renderer", "render_preview",
    "node_params", "params_signature", "iter_nodes", "request", "request_all", "flush",
    "sync_all", "new_image", "SAMPLE_SIZE", "uses_gpu", "simulate_ui", "ui_mode", "tick",
    "pending", "render_counts",
]

NODE_IDNAME = "ShaderNodePPTBFTexture"
SAMPLE_SIZE = equalize.SAMPLE_SIZE
DEBOUNCE_S = 0.15
TICK_BUDGET_S = 0.05    # GPU work per timer tick in the UI (then the event loop runs again)
_F = np.float32


class Cancelled(Exception):
    """Raised by a renderer whose result is no longer wanted."""


# --- renderer -------------------------------------------------------------------------------

def numpy_preview(params, size, cancelled=None):
    """The numpy reference at the pixel centres of a size x size image (uv domain)."""
    size = int(size)
    u, v = equalize.sample_grid(size)
    zoom = evaluator.domain_zoom(params, size, "uv")
    kp = evaluator.to_kernel(params)
    out_v = np.empty((size, size), _F)
    out_r = np.empty((size, size), _F)
    rows = max(1, evaluator.CHUNK // size)
    with np.errstate(all="ignore"):
        for j0 in range(0, size, rows):
            if cancelled is not None and cancelled():
                raise Cancelled()
            j1 = min(size, j0 + rows)
            out_v[j0:j1], out_r[j0:j1] = evaluator.evaluate(kp, u[j0:j1], v[j0:j1], zoom)
    return out_v, out_r


_renderer = None
render_counts = collections.Counter()   # renders per backend ("glsl", "numpy", "custom")


def set_renderer(fn=None):
    """Replace the preview renderer (None: back to :func:`numpy_preview`)."""
    global _renderer
    _renderer = fn
    _samples.clear()
    request_all()


def _accepts_cancel(fn) -> bool:
    try:
        return "cancelled" in inspect.signature(fn).parameters
    except (TypeError, ValueError):
        return False


def uses_gpu() -> bool:
    """Whether previews are rendered by GLSL in Blender's GPU module now (main thread only)."""
    return (_renderer is None and preferences.preview_backend() != 'NUMPY'
            and gpu_glsl.available())


def glsl_job(params, size):
    """A banded GPU render of the preview at ``size``² pixel centres (uv domain)."""
    return gpu_glsl.Job(params, size, "uv", offset=0.5,
                        band_pixels=gpu_glsl.band_pixels_for(TICK_BUDGET_S))


def render_preview(params, size, cancelled=None, gpu=False):
    """(pptbf, random) of ``params`` at ``size``² pixel centres: GLSL in the GPU module when
    ``gpu`` (main thread), else the current CPU renderer."""
    if gpu:
        render_counts["glsl"] += 1
        return glsl_job(params, size).run()
    fn = _renderer or numpy_preview
    render_counts["numpy" if fn is numpy_preview else "custom"] += 1
    if cancelled is not None and _accepts_cancel(fn):
        res = fn(params, size, cancelled=cancelled)
    else:
        res = fn(params, size)
    pptbf, random = (np.asarray(a, dtype=_F).reshape(size, size) for a in res)
    return pptbf, random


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
    img = bpy.data.images.new(".PPTBF Preview", size, size, alpha=True, float_buffer=True)
    img[nt.TAG] = "preview"
    img.colorspace_settings.name = 'Non-Color'
    img.alpha_mode = 'CHANNEL_PACKED'
    if hasattr(img, "use_half_precision"):
        img.use_half_precision = False   # full float on the GPU: the curve needs the raw value
    return img


def write_image(node, pptbf, random):
    """Fill the node's preview image (R = raw, G = random, A = 1) and pack it."""
    tree = node.node_tree
    size = int(pptbf.shape[0])
    img = nt.inner_image(tree)
    if img is None or img.library is not None:
        img = new_image(size)
        nt.set_inner_image(tree, img)
    if tuple(img.size) != (size, size):
        img.scale(size, size)
    buf = np.zeros((size, size, 4), _F)
    buf[..., 0] = np.nan_to_num(pptbf, nan=0.0, posinf=0.0, neginf=0.0)
    buf[..., 1] = np.nan_to_num(random, nan=0.0, posinf=0.0, neginf=0.0)
    buf[..., 3] = 1.0
    img.pixels.foreach_set(buf.ravel())
    img.update()
    img.pack()
    return img


def _apply_curve(node, sample, coverage, csig):
    xs, ys = equalize.curve_points(sample, coverage)
    nt.set_curve(node.node_tree, equalize.segments(xs, ys))
    node.curve_signature = csig


# --- worker thread --------------------------------------------------------------------------

class _Worker:
    def __init__(self):
        self._cv = threading.Condition()
        self._requests = collections.OrderedDict()   # key -> (sig, params, need_sample, full)
        self._results = collections.deque()
        self._active = None
        self._stop = False
        self._thread = None

    def submit(self, key, sig, params, need_sample, full):
        with self._cv:
            self._requests[key] = (sig, params, need_sample, full)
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
                key, (sig, params, need_sample, full) = self._requests.popitem(last=False)
                self._active = key
            cancelled = lambda: not self._wanted(key, sig)  # noqa: E731
            try:
                if need_sample:
                    sample = render_preview(params, SAMPLE_SIZE, cancelled)
                    self._results.append(("sample", key, sig, sample))
                if full and not cancelled():
                    image = render_preview(params, full, cancelled)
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
_samples = collections.OrderedDict()   # params signature -> (pptbf, random) SAMPLE_SIZE²
_SAMPLES_MAX = 32
_submitted = {}                        # inner group name -> params signature in flight
_gpu_jobs = collections.OrderedDict()  # inner group name -> ((sig, size), gpu_glsl.Job)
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
        if not _editable(node) or params_signature(node_params(node)) != sig:
            continue
        try:
            write_image(node, job.pptbf, job.random)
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


def request(node, *, sync=False, full=None):
    """Bring the curve and preview of ``node`` up to date.

    ``sync``: compute what is missing now (the sample, and the full preview when ``full``);
    otherwise missing renders go to the worker thread. ``full``: whether the
    full-resolution preview is wanted (default: yes in the UI, no in background mode).
    """
    if not _editable(node):
        return
    if full is None:
        full = ui_mode()
    tree = node.node_tree
    params = node_params(node)
    sig = params_signature(params)
    csig = curve_signature(sig, params["threshold"])
    size = preferences.preview_resolution()
    sample = _samples.get(sig)
    gpu = uses_gpu()
    if sample is None and (sync or gpu):
        # on the GPU the 128² sample takes milliseconds (once the shader is compiled)
        sample = render_preview(params, SAMPLE_SIZE, gpu=gpu)
        _cache_sample(sig, sample)
    if sample is not None:
        if node.curve_signature != csig:
            _apply_curve(node, sample[0], params["threshold"], csig)
        if _preview_sig_of(node) != sig:
            write_image(node, *sample)
            node.preview_signature = f"{sig}|{SAMPLE_SIZE}"
    need_full = full and size != SAMPLE_SIZE and node.preview_signature != f"{sig}|{size}"
    key = tree.name
    if sync and need_full:
        _gpu_jobs.pop(key, None)
        image = render_preview(params, size, gpu=gpu)
        write_image(node, *image)
        node.preview_signature = f"{sig}|{size}"
        need_full = False
    if gpu and need_full:
        job = _gpu_jobs.get(key)
        if job is None or job[0] != (sig, size):
            render_counts["glsl"] += 1
            _gpu_jobs[key] = ((sig, size), glsl_job(params, size))
            _gpu_jobs.move_to_end(key)
        _ensure_timer(0.0)
        need_full = False
    elif key in _gpu_jobs and _gpu_jobs[key][0] != (sig, size):
        del _gpu_jobs[key]      # stale: the parameters moved on
    if sample is None or need_full:
        if _submitted.get(key) != sig:
            _submitted[key] = sig
            _worker.submit(key, sig, params, sample is None, size if need_full else 0)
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
        img2 = img.copy()
        nt.set_inner_image(copy, img2)
    node.node_tree = copy


def scan(sync=None, full=None):
    """Check every node; request what is stale."""
    if sync is None:
        sync = not ui_mode()
    owners = _owners()
    if not owners:
        nt.collect_garbage()
    for nodes in owners.values():
        for node in nodes:
            try:
                request(node, sync=sync, full=full)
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
            if params_signature(params) != sig:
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


def flush(timeout=None, full=True):
    """Compute and apply everything pending now (scripts, background renders, tests)."""
    _worker.wait_idle(timeout)
    apply_results()
    if gpu_glsl.available():
        pump_gpu(None)
    else:
        _gpu_jobs.clear()
    scan(sync=True, full=full)
    global _dirty
    _dirty = False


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


def _engine_shows_preview(scene) -> bool:
    engine = scene.render.engine
    return not (engine == "CYCLES" and getattr(scene.cycles, "shading_system", False))


@persistent
def _on_render_pre(scene, *_args):
    # Only where the render runs in the main thread (background); the UI keeps its timer.
    if not bpy.app.background or threading.current_thread() is not threading.main_thread():
        return
    if getattr(scene, "name", "") == gpu_glsl.INIT_SCENE:
        return      # gpu_glsl.ensure_context's empty render shows no node
    try:
        flush(full=_engine_shows_preview(scene))
    except Exception:
        traceback.print_exc()


@persistent
def _on_bake_pre(*_args):
    if threading.current_thread() is not threading.main_thread():
        return
    try:
        scene = bpy.context.scene
        flush(full=bpy.app.background and _engine_shows_preview(scene))
    except Exception:
        traceback.print_exc()


_HANDLERS = (
    ("depsgraph_update_post", _on_depsgraph),
    ("load_post", _on_load),
    ("undo_post", _on_undo),
    ("redo_post", _on_undo),
    ("render_pre", _on_render_pre),
    ("object_bake_pre", _on_bake_pre),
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
