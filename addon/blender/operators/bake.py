# SPDX-License-Identifier: GPL-3.0-or-later
"""``pptbf.bake``: bake the maps of a PPTBF node to image files with ``addon.core.bake``.

* In the UI (``INVOKE_DEFAULT``, the panel's Bake button) the operator is **modal**. Where
  Blender's GPU module can run (:func:`gpu_backend`: the preference "Bake Backend" is Auto
  and a GPU context exists) the engine's ``iter_bake`` runs with the GLSL evaluator in the
  main thread (:class:`GpuBakeJob`): each window-timer tick advances it band by band for
  about :data:`TICK_BUDGET_S`, as the preview does. Otherwise -- and when the GPU fails
  (shader rejected, no context), with a one-line warning -- the numpy engine runs in a
  worker thread (:class:`BakeJob`) that the timer polls. Both show the progress bar
  (``window_manager.progress_*``) and status-bar text; **Esc** or **right-click** cancels
  (the engine's atomic writes leave no file behind).
* From scripts (``bpy.ops.pptbf.bake(...)``, ``EXEC_DEFAULT``) and in background mode
  (``blender -b``, the bpy module) it runs synchronously (:func:`bake_now`: the same choice
  of backend) and reports (progress lines on stdout in background mode).

The report names the backend that baked (``backend glsl`` / ``backend numpy``).

Afterwards the files can be loaded into ``bpy.data.images`` as Non-Color data
(``load_images``). ``last_result`` holds the engine's ``BakeResult`` of the last bake.
"""

from __future__ import annotations

import functools
import os
import sys
import threading
import time

import bpy
from bpy.app.handlers import persistent

from ...core import bake as engine
from ...core.errors import OutputError, ParamError
from .. import gpu_glsl, preferences
from .. import params as P
from .common import NodeTarget, one_line

__all__ = ["PPTBF_OT_bake", "BakeJob", "GpuBakeJob", "BakeRequest", "build_request",
           "bake_settings_annotations", "gpu_backend", "new_job", "fallback", "bake_now",
           "FILE_FORMATS", "last_result", "running_jobs", "CLASSES", "TICK_BUDGET_S"]

TICK_BUDGET_S = 0.05        # GPU work per timer tick (the preview's budget): the UI stays live
GPU_TIMER_S = 0.01          # timer step of the GPU path (the event loop runs in between)
POLL_TIMER_S = 0.1          # timer step of the worker path (it only polls)
# errors of the request or the disk: reported as they are (a GPU failure falls back instead)
_BAKE_ERRORS = (engine.BakeError, OutputError, ParamError, OSError)

# identifier -> (engine format, depth, label, description)
FILE_FORMATS = {
    'EXR_HALF': ("exr", "half", "OpenEXR, half float",
                 "16-bit float OpenEXR (ZIP); Blender loads it as Non-Color"),
    'EXR_FLOAT': ("exr", "float", "OpenEXR, float", "32-bit float OpenEXR (ZIP)"),
    'PNG_8': ("png", 8, "PNG, 8-bit", "8-bit grey PNG (masks, previews)"),
    'PNG_16': ("png", 16, "PNG, 16-bit", "16-bit grey PNG"),
    'TIFF_8': ("tif", 8, "TIFF, 8-bit", "8-bit grey TIFF (ZIP)"),
    'TIFF_16': ("tif", 16, "TIFF, 16-bit", "16-bit grey TIFF (ZIP)"),
    'TIFF_FLOAT': ("tif", "float", "TIFF, float", "32-bit float grey TIFF (ZIP)"),
}

last_result = None          # BakeResult of the last successful bake
_jobs = set()               # BakeJobs running in worker threads
_jobs_lock = threading.Lock()


def running_jobs():
    with _jobs_lock:
        return [j for j in _jobs if not j.done]


def _dir_property(**kw):
    """A folder path property that accepts "//" (the option exists in newer Blenders; the
    options are only checked when the class registers, so the check is by feature)."""
    if "is_path_supports_blend_relative" in bpy.types.Property.bl_rna.properties:
        kw["options"] = {'PATH_SUPPORTS_BLEND_RELATIVE'}
    return bpy.props.StringProperty(**kw)


def bake_settings_annotations() -> dict:
    """The bake settings as property definitions (the operator's and the panel's)."""
    props = bpy.props
    return {
        "use_pptbf": props.BoolProperty(
            name="PPTBF", default=False,
            description="The raw PPTBF value (8/16-bit files store value / max; the max is in "
                        "the file's PPTBF:scale attribute)"),
        "use_equalized": props.BoolProperty(
            name="Equalized", default=False,
            description="Rank of each value in the image's value distribution, 0..1 (the "
                        "node's Equalized output)"),
        "use_mask": props.BoolProperty(
            name="Mask", default=True,
            description="Binary structure with the exact white fraction (coverage)"),
        "use_mask_aa": props.BoolProperty(
            name="Anti-aliased Mask", default=False,
            description="Mask with supersampled (anti-aliased) edges"),
        "mask_coverages": props.StringProperty(
            name="Coverages", default="",
            description="Comma-separated coverages (white fractions, 0..1) of the masks, e.g. "
                        "0.3, 0.5: one file each. Empty: the node's Coverage"),
        "use_random": props.BoolProperty(
            name="Random", default=False, description="The per-cell random value, 0..1"),
        "use_cell_id": props.BoolProperty(
            name="Cell ID", default=False,
            description="The cell's integer id, one value per cell (palettes, per-cell "
                        "variation; float files hold it as is, 16-bit ones id mod 65536; "
                        "not in 8-bit or half float)"),
        "use_cell_position": props.BoolProperty(
            name="Cell Position", default=False,
            description="The cell's point in UV space as RGB = (x, y, 0): a texture looked "
                        "up there gives one colour per cell (8/16-bit files: mod 1)"),
        "use_cell_uv": props.BoolProperty(
            name="Cell UV", default=False,
            description="The pixel relative to its cell's point as RGB = (x, y, 0), (0.5, "
                        "0.5) at the point: UVs of an image placed in every cell"),
        "use_edge_distance": props.BoolProperty(
            name="Edge Distance", default=False,
            description="Distance to the cell's border in Cell UV units, 0 on it (bevels, "
                        "grout, joints)"),
        "resolution": props.IntProperty(
            name="Resolution", default=2048, min=1, max=engine.MAX_SIZE, soft_min=16,
            description=f"Width and height of the maps in pixels (up to {engine.MAX_SIZE})"),
        "file_format": props.EnumProperty(
            name="Format", default='PNG_16',
            items=[(k, v[2], v[3]) for k, v in FILE_FORMATS.items()],
            description="File format and bit depth"),
        "seamless": props.BoolProperty(
            name="Seamless", default=False,
            description="Tileable maps: rotation, cell size, aspect ratio and distortion "
                        "frequency are snapped to the nearest values for which the UV square "
                        "is one period (the report says what moved)"),
        "directory": _dir_property(
            name="Folder", subtype='DIR_PATH', default="//textures/",
            description="Output folder (// = next to the .blend file); created when missing"),
        "filename_template": props.StringProperty(
            name="File Name", default=engine.DEFAULT_TEMPLATE,
            description="File name without extension: {name}, {output} (mask, mask_030, "
                        "random, ...) and {size}"),
        "bake_name": props.StringProperty(
            name="Name", default="",
            description="{name} in the file name (empty: the node's label, else the "
                        "material's name)"),
        "aa_samples": props.EnumProperty(
            name="AA Samples", default='2',
            items=[('2', "2 x 2", "4 samples per edge pixel"),
                   ('4', "4 x 4", "16 samples per edge pixel")],
            description="Supersamples of the anti-aliased mask's edge pixels"),
        "load_images": props.BoolProperty(
            name="Load Images", default=True,
            description="Load the baked maps into the file's images, as Non-Color data"),
    }


SETTINGS = tuple(bake_settings_annotations())


# --- the request (main thread) and the job (any thread) ---------------------------------------

class BakeRequest:
    """Everything a bake needs, checked in the main thread from the operator's properties."""

    def __init__(self, params, size, outputs, folder, template, fmt, depth, seamless, name,
                 aa_samples, node_name=""):
        self.params, self.size, self.outputs = params, size, outputs
        self.folder, self.template, self.fmt, self.depth = folder, template, fmt, depth
        self.seamless, self.name, self.aa_samples = seamless, name, aa_samples
        self.node_name = node_name

    def files(self) -> dict:
        return engine.output_files(self.folder, engine.parse_outputs(self.outputs), self.name,
                                   self.size, self.fmt, self.template)


def outputs_from(op) -> list:
    """The engine's output names: ``op.outputs`` when given (the engine's syntax), else
    from the toggles (BakeError for a bad coverage list or no output)."""
    explicit = getattr(op, "outputs", "")
    if explicit.strip():
        return engine.parse_outputs(explicit) and explicit
    covs = []
    for tok in op.mask_coverages.replace(";", ",").split(","):
        tok = tok.strip()
        if not tok:
            continue
        try:
            c = float(tok)
        except ValueError:
            raise engine.BakeError(f"mask coverage '{tok}' is not a number (write e.g. "
                                   f"0.3, 0.5)") from None
        if not 0.0 <= c <= 1.0:
            raise engine.BakeError(f"mask coverage {tok} is outside [0, 1]")
        covs.append(tok)
    out = []
    if op.use_pptbf:
        out.append("pptbf")
    if op.use_equalized:
        out.append("equalized")
    for kind, on in (("mask", op.use_mask), ("mask_aa", op.use_mask_aa)):
        if on:
            out += [f"{kind}@{c}" for c in covs] if covs else [kind]
    if op.use_random:
        out.append("random")
    for kind in engine.CELL_OUTPUTS:
        if getattr(op, f"use_{kind}"):
            out.append(kind)
    if not out:
        raise engine.BakeError("no output chosen (tick PPTBF, Equalized, Mask, Anti-aliased "
                               "Mask, Random or a cell output)")
    return out


def build_request(settings, ref, create_folder=True) -> BakeRequest:
    """The bake of the node ``ref`` (a ``params.NodeRef``) with ``settings`` (the operator,
    or ``scene.pptbf_bake``: the properties of :func:`bake_settings_annotations`).

    Everything that can be checked before evaluating is checked here, in the main thread:
    outputs, coverages, format, template, name, output folder (created when missing,
    then probed for writing). Raises ``BakeError`` / ``OutputError`` (one line each).
    """
    fmt, depth = FILE_FORMATS[settings.file_format][:2]
    outputs = outputs_from(settings)
    name = settings.bake_name.strip() or P.default_bake_name(ref)
    template = settings.filename_template
    engine.check_template(template)
    params = P.node_params(ref.node)
    folder = _resolve_folder(settings.directory, create=False)
    req = BakeRequest(params, int(settings.resolution), outputs, folder, template, fmt, depth,
                      bool(settings.seamless), name, int(settings.aa_samples),
                      node_name=ref.node.name)
    req.files()                          # template, outputs, format: errors now
    engine.check_cell_formats(engine.parse_outputs(outputs), fmt, depth)
    if create_folder:
        _resolve_folder(settings.directory, create=True)
    engine._check_folder(folder)         # the engine's own writability probe, now
    _ensure_oiio()
    return req


class BakeJob:
    """One run of the bake engine, synchronously (:meth:`run`) or in a thread (:meth:`start`).

    ``fraction`` / ``message`` follow the engine's progress hook; :meth:`cancel` makes the
    engine's cancel hook return True (it stops before the next band and removes its files);
    when ``done``: ``result`` (BakeResult), or ``cancelled``, or ``error`` (an exception).
    """

    def __init__(self, request: BakeRequest, on_progress=None):
        self.request = request
        self.on_progress = on_progress
        self.fraction = 0.0
        self.message = "starting"
        self.result = None
        self.error = None
        self.cancelled = False
        self.done = False
        self._cancel = threading.Event()
        self._thread = None

    def _progress(self, fraction, message):
        self.fraction, self.message = float(fraction), str(message)
        if self.on_progress is not None:
            self.on_progress(self.fraction, self.message)

    def cancel(self):
        self._cancel.set()

    def _engine_args(self) -> dict:
        r = self.request
        return dict(params=r.params, size=r.size, outputs=r.outputs, out_dir=r.folder,
                    template=r.template, fmt=r.fmt, depth=r.depth, seamless=r.seamless,
                    progress=self._progress, cancel=self._cancel.is_set, name=r.name,
                    aa_samples=r.aa_samples)

    def _end(self):
        self.done = True
        with _jobs_lock:
            _jobs.discard(self)

    def run(self):
        try:
            self.result = engine.bake(**self._engine_args(), backend="numpy")
        except engine.BakeCancelled:
            self.cancelled = True
        except Exception as ex:     # reported by the operator, on one line
            self.error = ex
        finally:
            self._end()
        return self

    def start(self):
        with _jobs_lock:
            _jobs.add(self)
        self._thread = threading.Thread(target=self.run, name="PPTBF bake", daemon=True)
        self._thread.start()
        return self

    def wait(self, timeout=None) -> bool:
        if self._thread is not None:
            self._thread.join(timeout)
        return self.done


class GpuBakeJob(BakeJob):
    """The same bake on the GPU, in the main thread: ``iter_bake`` with Blender's GLSL
    evaluator (``evaluator_cls``), advanced by :meth:`step` band by band for about a time
    budget, so that a window timer spreads it over event-loop ticks.

    :meth:`cancel` closes the engine's generator at once (its files are removed). When the
    GPU fails before the end (shader rejected, no context, a read-back error), ``gpu_error``
    holds the reason on one line, nothing is written, and the caller bakes with numpy
    instead (:func:`fallback`); request and disk errors stay ``error`` as with numpy.
    """

    def __init__(self, request: BakeRequest, evaluator_cls, on_progress=None):
        super().__init__(request, on_progress)
        self.gpu_error = None
        self.ticks = 0          # calls of step() that did work
        backend = functools.partial(evaluator_cls, band_pixels=_gpu_band_pixels(request.size))
        try:
            self._steps = engine.iter_bake(**self._engine_args(), backend=backend)
        except Exception as ex:     # the request (checked again by the engine): as numpy's
            self._steps, self.error, self.done = None, ex, True

    def start(self):
        """Register as running (the timer then calls :meth:`step`)."""
        if not self.done:
            with _jobs_lock:
                _jobs.add(self)
        return self

    def step(self, budget_s=TICK_BUDGET_S) -> bool:
        """Advance by bands for about ``budget_s`` seconds (at least one band; None: to the
        end). Returns ``done``."""
        if self.done:
            return True
        self.ticks += 1
        end = None if budget_s is None else time.perf_counter() + budget_s
        try:
            while True:
                next(self._steps)
                if end is not None and time.perf_counter() >= end:
                    return False
        except StopIteration as stop:
            self.result = stop.value
        except engine.BakeCancelled:
            self.cancelled = True
        except _BAKE_ERRORS as ex:
            self.error = ex
        except Exception as ex:     # the GPU failed: numpy takes over (nothing was written)
            self.gpu_error = f"{type(ex).__name__}: {one_line(ex)}"
        self._end()
        return True

    def run(self):
        self.step(None)
        return self

    def cancel(self):
        self._cancel.set()      # (if a step is running, the engine stops before its next band)
        if not self.done:
            try:
                self._steps.close()     # GeneratorExit in the engine: temporary files removed
            except ValueError:
                return                  # the generator is running: the cancel hook stops it
            self.cancelled = True
            self._end()


def _gpu_band_pixels(size: int) -> int:
    """Pixels per engine band on the GPU: about one tick's work at this GPU's measured rate,
    at most the engine's default band (the band's numpy work -- histogram, file rows -- runs
    in the main thread too), in whole rows of work groups (a partial group row is computed
    and thrown away)."""
    local = gpu_glsl.LOCAL
    pixels = min(gpu_glsl.band_pixels_for(TICK_BUDGET_S), engine.TILE_PIXELS)
    return max(local, pixels // size // local * local) * size


def gpu_backend():
    """Blender's GPU evaluator class when a bake may run on it now (preference Auto, main
    thread, a GPU context), else None (numpy in a worker thread)."""
    if preferences.bake_backend() == 'NUMPY':
        return None
    cls = getattr(gpu_glsl, "BlenderGpuEvaluator", None)
    return cls if cls is not None and gpu_glsl.available() else None


def new_job(request: BakeRequest, on_progress=None) -> BakeJob:
    """The job of ``request`` on the backend the preference and the context allow."""
    cls = gpu_backend()
    cells = any(o.is_cell for o in engine.parse_outputs(request.outputs))
    if cls is not None and (not cells or engine.takes_cells(cls)):   # else numpy does the cells
        return GpuBakeJob(request, cls, on_progress)
    return BakeJob(request, on_progress)


def fallback(job: GpuBakeJob, report) -> BakeJob:
    """After a GPU failure: the numpy job of the same request, the reason ``report``-ed."""
    report({'WARNING'}, f"PPTBF: the GPU bake failed ({job.gpu_error}); baking with numpy "
                        f"on the CPU")
    return BakeJob(job.request, job.on_progress)


def bake_now(request: BakeRequest, report, on_progress=None) -> BakeJob:
    """Bake ``request`` synchronously (scripts, background mode): GPU or numpy as
    :func:`new_job` chooses, numpy again after a GPU failure. Returns the finished job."""
    job = new_job(request, on_progress).run()
    if getattr(job, "gpu_error", None):
        job = fallback(job, report).run()
    return job


def cancel_all(timeout=30.0):
    """Cancel every running bake and wait for it (file load, disabling the extension)."""
    with _jobs_lock:
        jobs = list(_jobs)
    for j in jobs:
        j.cancel()
    for j in jobs:
        j.wait(timeout)


def _ensure_oiio():
    """The engine writes with OpenImageIO: make it Blender's bundled module.

    With the bpy module (``bpy.utils.expose_bundled_modules``) another OpenImageIO may be
    installed beside bpy (pip); imported first, it breaks Cycles' ``oslquery`` (built
    against the bundled one), i.e. the OSL compile of PPTBF nodes added later. So the
    bundled modules are exposed before the first import. (Blender itself ships one.)
    """
    if "OpenImageIO" in sys.modules:
        return
    fn = getattr(bpy.utils, "expose_bundled_modules", None)
    if fn is not None:
        fn()
    try:
        import OpenImageIO  # noqa: F401
    except ImportError:
        pass                 # the engine reports it when it writes


def _resolve_folder(directory: str, create: bool) -> str:
    """The absolute output folder; OutputError (one line) when it cannot be used."""
    raw = directory.strip()
    if not raw:
        raise OutputError("no output folder given", raw)
    if raw.startswith("//") and not bpy.data.filepath:
        raise OutputError(f"the output folder '{raw}' is relative to the .blend file, which "
                          f"has not been saved: save the file or choose an absolute folder",
                          raw)
    folder = os.path.normpath(bpy.path.abspath(raw))
    if create and not os.path.exists(folder):
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as ex:
            raise OutputError(f"cannot create output folder '{folder}': "
                              f"{ex.strerror or ex}", folder, ex.errno) from None
    return folder


def load_images(files) -> list:
    """Load (or reload) the baked files into ``bpy.data.images`` as Non-Color data."""
    images = []
    for path in files.values():
        img = bpy.data.images.load(path, check_existing=True)
        img.reload()
        img.colorspace_settings.name = 'Non-Color'
        images.append(img)
    return images


def _summary(result, req) -> str:
    depth = result.depth if isinstance(result.depth, str) else f"{result.depth}-bit"
    parts = [f"PPTBF: baked {len(result.files)} file{'s' * (len(result.files) != 1)} "
             f"({result.size}x{result.size}, {result.format} {depth}) to {req.folder} "
             f"in {result.seconds:.1f} s, backend {result.backend}"]
    if result.seamless and result.moved:
        parts.append("seamless: moved " + ", ".join(
            f"{k} {float(a):.6g} -> {float(b):.6g}" for k, (a, b) in result.moved.items()))
    return "; ".join(parts)


class _Printer:
    """Background-mode progress: one stdout line every 10 %."""

    def __init__(self, label):
        self.label, self.last = label, -10

    def __call__(self, fraction, message):
        pct = int(fraction * 100 + 1e-9)
        if pct >= self.last + 10 or (pct == 100 and self.last < 100):
            self.last = pct
            sys.stdout.write(f"pptbf: {self.label}: {pct:3d}% {message}\n")
            sys.stdout.flush()


# --- the operator ----------------------------------------------------------------------------

class PPTBF_OT_bake(NodeTarget, bpy.types.Operator):
    bl_idname = "pptbf.bake"
    bl_label = "Bake PPTBF Maps"
    bl_description = ("Bake the maps of the PPTBF Texture node (masks, equalized, raw value, "
                      "random, cell outputs) to image files, at up to 16384 x 16384 pixels")
    bl_options = {'REGISTER'}

    __annotations__ = dict(
        bake_settings_annotations(),
        outputs=bpy.props.StringProperty(
            name="Outputs", default="", options={'SKIP_SAVE'},
            description="Outputs in the bake engine's syntax, e.g. 'mask,mask@0.3,mask_aa,"
                        "random,pptbf,equalized,cell_id,cell_uv' (scripts; when given, "
                        "replaces the toggles)"))

    _job = None
    _timer = None
    _request = None
    _cancelling = False

    # ---- preparation (main thread)
    def _request_from(self, context):
        ref = self.target(context)
        if ref is None:
            return None
        try:
            return build_request(self, ref)
        except (engine.BakeError, OutputError, ParamError) as ex:
            self.report({'ERROR'}, one_line(ex))
            return None

    def _finish(self, context, job):
        """Report the job's outcome; load the images. Returns the operator's return set."""
        global last_result
        if job.cancelled:
            self.report({'WARNING'}, "PPTBF: bake cancelled, no file written")
            return {'CANCELLED'}
        if job.error is not None:
            ex = job.error
            if isinstance(ex, (engine.BakeError, OutputError, ParamError, OSError, ValueError)):
                self.report({'ERROR'}, one_line(ex))
            else:
                self.report({'ERROR'}, f"PPTBF bake failed: {type(ex).__name__}: {one_line(ex)}")
            return {'CANCELLED'}
        last_result = job.result
        if self.load_images:
            try:
                load_images(job.result.files)
            except RuntimeError as ex:
                self.report({'WARNING'}, f"PPTBF: baked, but loading the images failed: "
                                         f"{one_line(ex)}")
        self.report({'INFO'}, _summary(job.result, job.request))
        return {'FINISHED'}

    # ---- synchronous
    def execute(self, context):
        if running_jobs():
            self.report({'ERROR'}, "a PPTBF bake is already running")
            return {'CANCELLED'}
        req = self._request_from(context)
        if req is None:
            return {'CANCELLED'}
        wm = context.window_manager
        on_progress = _Printer(req.name) if bpy.app.background else None
        if not bpy.app.background:
            wm.progress_begin(0.0, 1.0)

            def on_progress(f, _m):
                wm.progress_update(f)
        try:
            job = bake_now(req, self.report, on_progress)
        finally:
            if not bpy.app.background:
                wm.progress_end()
        return self._finish(context, job)

    # ---- modal (UI)
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        if running_jobs():
            self.report({'ERROR'}, "a PPTBF bake is already running")
            return {'CANCELLED'}
        req = self._request_from(context)
        if req is None:
            return {'CANCELLED'}
        self._request = req
        self._job = new_job(req).start()
        wm = context.window_manager
        self._set_timer(context)
        wm.progress_begin(0.0, 1.0)
        wm.modal_handler_add(self)
        self._status(context)
        return {'RUNNING_MODAL'}

    def _set_timer(self, context):
        """The window timer: fast steps for GPU bands, slow polls of a worker thread."""
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
        step = GPU_TIMER_S if isinstance(self._job, GpuBakeJob) else POLL_TIMER_S
        self._timer = wm.event_timer_add(step, window=context.window)

    def _status(self, context):
        job = self._job
        if self._cancelling:
            text = f"PPTBF bake {job.request.name}: cancelling..."
        else:
            where = " on the GPU" if isinstance(job, GpuBakeJob) else ""
            text = (f"PPTBF bake {job.request.name}{where}: {int(job.fraction * 100)}% "
                    f"{job.message} (Esc to cancel)")
        ws = getattr(context, "workspace", None)
        if ws is not None:
            ws.status_text_set(text)
        if context.area is not None:
            context.area.header_text_set(text)

    def _cleanup(self, context):
        wm = context.window_manager
        try:
            if self._timer is not None:
                wm.event_timer_remove(self._timer)
            wm.progress_end()
            ws = getattr(context, "workspace", None)
            if ws is not None:
                ws.status_text_set(None)
            if context.area is not None:
                context.area.header_text_set(None)
        except (ReferenceError, AttributeError, RuntimeError):
            pass            # the window or area is going away (file load, window closed)
        self._timer = None

    def modal(self, context, event):
        job = self._job
        if event.type in {'ESC', 'RIGHTMOUSE'} and event.value == 'PRESS' and not job.done:
            job.cancel()
            self._cancelling = True
            self._status(context)
            return {'RUNNING_MODAL'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        if isinstance(job, GpuBakeJob):
            job.step(TICK_BUDGET_S)
            if job.gpu_error:
                self._job = job = fallback(job, self.report).start()
                self._set_timer(context)
        if not job.done:
            context.window_manager.progress_update(job.fraction)
            self._status(context)
            return {'PASS_THROUGH'}
        self._cleanup(context)
        return self._finish(context, job)

    def cancel(self, context):
        # Blender ends the operator (file loaded, window closed): stop the engine, no file
        if self._job is not None and not self._job.done:
            self._job.cancel()
            self._job.wait(30.0)
        self._cleanup(context)


CLASSES = (PPTBF_OT_bake,)


@persistent
def _on_load_pre(*_args):
    cancel_all()


def register_extra():
    if _on_load_pre not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_on_load_pre)


def unregister_extra():
    while _on_load_pre in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_on_load_pre)
    cancel_all()
