# SPDX-License-Identifier: GPL-3.0-or-later
"""``pptbf.fit_image``: fit the active PPTBF node to an exemplar image (docs/fitting.md).

The exemplar is an image data-block (``image``) or a file (``filepath``, loaded as a
data-block). Its pixels are read in the main thread; the core fit (``addon.core.fit``,
numpy: Blender's GPU module belongs to the main thread) runs in a worker thread
(:class:`FitJob`) with a cancel flag. In the UI the operator is modal: a window timer
polls the job and shows its progress, Esc cancels (the node and the presets are left as
they were). In background mode (``blender -b``, tests) it runs synchronously. The result
is applied to the node and saved as a user preset (``preset_name``, default
"Fit <image>").
"""
from __future__ import annotations

import os
import threading

import numpy as np

import bpy

from ...core.errors import OutputError, ParamError
from .. import params as node_params
from .. import preset_library as lib
from .common import NodeTarget, one_line

__all__ = ["PPTBF_OT_fit_image", "FitJob", "image_pixels", "CLASSES"]

POLL_TIMER_S = 0.1


def image_pixels(img) -> np.ndarray:
    """float32 [j, i, c] of an image data-block (Blender's row 0 is the bottom row)."""
    w, h = img.size
    c = img.channels
    if w == 0 or h == 0 or c == 0:
        raise ParamError("the image has no pixels (not loaded, or empty)", file=img.name)
    a = np.empty(w * h * c, dtype=np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(h, w, c)


class FitJob:
    """One core fit in a worker thread: ``fraction``/``message``, ``cancel()``, ``result``."""

    def __init__(self, pixels, channels, where, **fit_kw):
        self.pixels, self.channels, self.where, self.fit_kw = pixels, channels, where, fit_kw
        self.fraction, self.message = 0.0, "starting"
        self.result, self.error = None, None
        self.done = self.cancelled = False
        self._cancel = threading.Event()
        self._thread = None

    def _progress(self, fraction, message):
        self.fraction, self.message = fraction, message

    def cancel(self):
        self._cancel.set()

    def run(self):
        from ...core import fit as core_fit
        try:
            self.result = core_fit.fit(self.pixels, self.channels, progress=self._progress,
                                       cancel=self._cancel.is_set, where=self.where,
                                       **self.fit_kw)
        except core_fit.FitCancelled:
            self.cancelled = True
        except Exception as ex:   # noqa: BLE001 - reported by the operator
            self.error = ex
        finally:
            self.done = True
        return self

    def start(self):
        self._thread = threading.Thread(target=self.run, name="PPTBF fit", daemon=True)
        self._thread.start()
        return self

    def wait(self, timeout=None) -> bool:
        if self._thread is not None:
            self._thread.join(timeout)
        return self.done


class PPTBF_OT_fit_image(NodeTarget, bpy.types.Operator):
    bl_idname = "pptbf.fit_image"
    bl_label = "Fit to Image"
    bl_description = ("Estimate the PPTBF parameters whose binary structure matches an image "
                      "(a photo or a mask), apply them to the node and save a user preset")
    bl_options = {'REGISTER'}

    image: bpy.props.StringProperty(
        name="Image", options={'SKIP_SAVE'},
        description="Image data-block to fit (empty: the file of File Path)")
    filepath: bpy.props.StringProperty(
        name="File Path", subtype='FILE_PATH', options={'SKIP_SAVE'},
        description="Image file to fit when no image data-block is given")
    is_mask: bpy.props.BoolProperty(
        name="Is a Mask", default=False,
        description="The image is a binary structure: used as is (else it is binarised "
                    "with Otsu's threshold)")
    time_budget: bpy.props.FloatProperty(
        name="Time Budget", default=60.0, min=1.0, max=3600.0, subtype='TIME_ABSOLUTE',
        description="Seconds the fit may take")
    max_evals: bpy.props.IntProperty(
        name="Max Renders", default=0, min=0, options={'SKIP_SAVE'},
        description="Cap on refinement renders (0: the time budget alone)")
    preset_name: bpy.props.StringProperty(
        name="Preset Name", options={'SKIP_SAVE'},
        description="Name of the user preset saved (empty: 'Fit <image>')")
    use_modal: bpy.props.BoolProperty(
        default=False, options={'SKIP_SAVE', 'HIDDEN'},
        description="Set by invoke: the dialog's OK runs the fit modally")

    _job = None
    _timer = None
    _ref = None
    _label = ""

    def _image(self):
        if self.image:
            img = bpy.data.images.get(self.image)
            if img is None:
                raise ParamError(f"no image data-block named '{self.image}'", file="image")
            return img
        path = bpy.path.abspath(self.filepath) if self.filepath else ""
        if not path:
            raise ParamError("choose an image data-block or an image file", file="image")
        if not os.path.isfile(path):
            raise ParamError("cannot read the exemplar: it does not exist", file=path)
        try:
            return bpy.data.images.load(path, check_existing=True)
        except RuntimeError as ex:
            raise ParamError(f"cannot read the exemplar as an image ({one_line(ex)})",
                             file=path) from None

    def _new_job(self, context):
        self._ref = self.target(context)
        if self._ref is None:
            return None
        try:
            img = self._image()
            pixels = image_pixels(img)
        except ParamError as ex:
            self.report({'ERROR'}, one_line(ex))
            return None
        self._label = img.name
        return FitJob(pixels, ("R", "G", "B", "A")[:pixels.shape[2]], img.name,
                      mask=self.is_mask, backend="numpy", time_budget=self.time_budget,
                      max_evals=self.max_evals or None)

    def _finish(self, job):
        if job.cancelled:
            self.report({'WARNING'}, "PPTBF: fit cancelled, the node is unchanged")
            return {'CANCELLED'}
        if job.error is not None:
            ex = job.error
            known = isinstance(ex, (ParamError, OutputError, OSError, ValueError))
            self.report({'ERROR'}, one_line(ex) if known else
                        f"PPTBF fit failed: {type(ex).__name__}: {one_line(ex)}")
            return {'CANCELLED'}
        r = job.result
        name = self.preset_name.strip() or f"Fit {os.path.splitext(self._label)[0]}"
        try:
            node_params.apply_params(self._ref.node, r.params, "fit")
            lib.save_user_preset(r.params, name, f"Fitted to {self._label}: structural "
                                                 f"distance {r.distance:.4f}")
        except (ParamError, OutputError, OSError, ValueError) as ex:
            self.report({'ERROR'}, one_line(ex))
            return {'CANCELLED'}
        self.report({'INFO'}, f"PPTBF: fitted {self._label} (distance {r.distance:.4f}, "
                              f"{r.evaluations} renders, {r.seconds:.1f} s), preset '{name}'")
        return {'FINISHED'}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop_search(self, "image", bpy.data, "images")
        layout.prop(self, "filepath")
        layout.prop(self, "is_mask")
        layout.prop(self, "time_budget")
        layout.prop(self, "preset_name")

    def execute(self, context):
        if self.use_modal and not bpy.app.background and context.window is not None:
            return self._start_modal(context)
        job = self._new_job(context)
        if job is None:
            return {'CANCELLED'}
        return self._finish(job.run())

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self.remember_target(context)
        self.use_modal = True
        return context.window_manager.invoke_props_dialog(self, width=360)

    def _start_modal(self, context):
        job = self._new_job(context)
        if job is None:
            return {'CANCELLED'}
        self._job = job.start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(POLL_TIMER_S, window=context.window)
        wm.progress_begin(0.0, 1.0)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def _status(self, context, text):
        if context.area is not None:
            context.area.header_text_set(text)

    def _cleanup(self, context):
        try:
            wm = context.window_manager
            if self._timer is not None:
                wm.event_timer_remove(self._timer)
            wm.progress_end()
            self._status(context, None)
        except (ReferenceError, AttributeError, RuntimeError):
            pass            # the window is going away
        self._timer = None

    def modal(self, context, event):
        job = self._job
        if event.type == 'ESC' and event.value == 'PRESS' and not job.done:
            job.cancel()
            self._status(context, "PPTBF fit: cancelling...")
            return {'RUNNING_MODAL'}
        if event.type != 'TIMER':
            return {'PASS_THROUGH'}
        if not job.done:
            context.window_manager.progress_update(job.fraction)
            self._status(context, f"PPTBF fit {self._label}: {int(job.fraction * 100)}% "
                                  f"{job.message} (Esc to cancel)")
            return {'PASS_THROUGH'}
        self._cleanup(context)
        return self._finish(job)

    def cancel(self, context):
        if self._job is not None and not self._job.done:
            self._job.cancel()
            self._job.wait(30.0)
        self._cleanup(context)


CLASSES = (PPTBF_OT_fit_image,)
