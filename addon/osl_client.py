# SPDX-License-Identifier: GPL-3.0-or-later
"""The OSL backend outside Blender: ONE bpy worker process per evaluator (no bpy here).

``OslWorkerEvaluator`` (``core.evaluators.Evaluator``) starts
``python -m addon.blender.osl_worker`` once, sends it the parameters, zoom, shift, period
and tables once, then point batches of at most ``band_pixels`` points; the worker bakes
each with Cycles (``osl_bake.OslEvaluator``) and sends the values back (with ``cells=True``
also the six per-cell channels, ``core.evaluators.CELL_CHANNELS``). The process is
separate because the CLI process may hold the PyPI OpenImageIO, which must not meet
Blender's bundled one.

Frames (both directions, over the worker's stdin/stdout pipes): 8 bytes little-endian
length + a JSON header (``{"arrays": [[dtype, shape], ...], ...}``), then the raw bytes of
those arrays (C order).
The worker's stderr goes to a private temporary file: a failure becomes one
``RuntimeError`` line ending with the worker's last stderr line. ``close()`` (also run
by garbage collection and at interpreter exit) stops the worker and waits for it.
"""
from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import tempfile
import weakref

import numpy as np

from .core.evaluators import CELL_CHANNELS, Evaluator, check_result

__all__ = ["OslWorkerEvaluator", "send_frame", "read_frame"]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))   # holds the addon package
STOP_TIMEOUT = 10.0


# ------------------------------------------------------------------------------ frames

def send_frame(stream, header: dict, arrays=()) -> None:
    arrays = [np.ascontiguousarray(a) for a in arrays]
    meta = [[a.dtype.str, list(a.shape)] for a in arrays]
    head = json.dumps(dict(header, arrays=meta)).encode("utf-8")
    stream.write(struct.pack("<Q", len(head)) + head)
    for a in arrays:
        stream.write(memoryview(a).cast("B"))
    stream.flush()


def _read_exact(stream, n):
    buf = bytearray(n)
    view = memoryview(buf)
    got = 0
    while got < n:
        k = stream.readinto(view[got:])
        if not k:
            return None
        got += k
    return buf


def read_frame(stream):
    """``(header, [arrays])``, or None at end of stream."""
    raw = _read_exact(stream, 8)
    if raw is None:
        return None
    head = _read_exact(stream, struct.unpack("<Q", raw)[0])
    if head is None:
        return None
    header = json.loads(bytes(head).decode("utf-8"))
    arrays = []
    for dtype, shape in header.pop("arrays", ()):
        dt = np.dtype(dtype)
        if dt.hasobject:
            raise ValueError("object arrays are not accepted")
        data = _read_exact(stream, dt.itemsize * int(np.prod(shape, dtype=np.int64)))
        if data is None:
            return None
        arrays.append(np.frombuffer(data, dtype=dt).reshape(shape))
    return header, arrays


# ------------------------------------------------------------------------------ process

def _last_line(path) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 8192))
            lines = [ln.strip() for ln in f.read().decode("utf-8", "replace").splitlines()]
    except OSError:
        return ""
    lines = [ln for ln in lines if ln]
    return lines[-1] if lines else ""


def _stop(proc, err_path) -> None:
    """Close the worker's pipes (it exits at end of input, or on its next write), wait for
    it, kill it after ``STOP_TIMEOUT``; remove its log."""
    try:
        for s in (proc.stdin, proc.stdout):
            try:
                s.close()
            except OSError:
                pass
        try:
            proc.wait(STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    finally:
        try:
            os.unlink(err_path)
        except OSError:
            pass


def _period_json(period):
    if period is None:
        return None
    return {"px": int(period.px), "py": int(period.py), "ox": int(period.ox), "oy": int(period.oy),
            "noise": [[int(x) for x in o] for o in (period.noise or ())]}


def _plain(params) -> dict:
    """The parameter dict with plain int / float values (JSON)."""
    return {k: int(v) if isinstance(v, (int, np.integer)) else float(v) for k, v in params.items()}


class OslWorkerEvaluator(Evaluator):
    """The OSL PPTBF baked by Cycles in a persistent bpy worker process."""

    name = "osl"
    band_pixels = 1 << 21          # = osl_bake.OslEvaluator.band_pixels (one bake per batch)
    _finalizer = None

    def __init__(self, params, zoom, tables=None, period=None, shift=(10.0, 10.0), cells=False):
        super().__init__(params, zoom, tables, period, shift, cells)
        fd, self._err_path = tempfile.mkstemp(prefix="pptbf-osl-worker-", suffix=".log")
        env = dict(os.environ)
        env["PYTHONPATH"] = ROOT + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        try:
            with os.fdopen(fd, "wb") as err:
                self._proc = subprocess.Popen(
                    [sys.executable, "-m", "addon.blender.osl_worker"], cwd=ROOT, env=env,
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=err)
        except OSError as ex:
            os.unlink(self._err_path)
            raise RuntimeError(f"OSL worker could not start: {ex}") from None
        self._finalizer = weakref.finalize(self, _stop, self._proc, self._err_path)
        header = {"op": "init", "params": _plain(params), "zoom": float(self.zoom),
                  "shift": list(self.shift), "period": _period_json(period),
                  "tables": tables is not None, "cells": self.cells}
        arrays = ()
        if tables is not None:
            arrays = (np.asarray(tables.perm, dtype=np.int32), np.asarray(tables.noise, dtype=np.float32))
        try:
            self._request(header, arrays)
        except BaseException:
            self.close()
            raise

    def _fail(self, what):
        rc = self._proc.poll()
        last = _last_line(self._err_path)
        state = f"exited with {rc}" if rc is not None else "failed"
        raise RuntimeError(f"OSL worker {state} ({what}): {last or 'no message'}")

    def _request(self, header, arrays=()):
        if self._finalizer is None or not self._finalizer.alive:
            raise RuntimeError("OSL worker evaluator is closed")
        try:
            send_frame(self._proc.stdin, header, arrays)
            msg = read_frame(self._proc.stdout)
        except (OSError, ValueError) as ex:
            self._fail(f"{header['op']}: {ex}")
        if msg is None:                      # the worker closed its stdout: it is exiting
            try:
                self._proc.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                pass
            self._fail(header["op"])
        reply, out = msg
        if not reply.get("ok"):
            raise RuntimeError(f"OSL worker: {reply.get('error') or _last_line(self._err_path)}")
        return out

    @property
    def pid(self):
        return self._proc.pid

    def points(self, u, v):
        u = np.asarray(u, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        shape = np.broadcast(u, v).shape
        uf = np.broadcast_to(u, shape).reshape(-1)
        vf = np.broadcast_to(v, shape).reshape(-1)
        value = np.empty(uf.size, np.float32)
        random = np.empty(uf.size, np.float32)
        cells = np.empty((len(CELL_CHANNELS), uf.size), np.float32) if self.cells else None
        step = self.band_pixels
        for s in range(0, uf.size, step):
            cu, cv = uf[s:s + step], vf[s:s + step]
            got = self._request({"op": "points"}, (cu, cv))
            if len(got) != (3 if self.cells else 2):
                raise RuntimeError(f"OSL worker answered {len(got)} arrays")
            got = check_result(self.name, cu.shape, *got)
            value[s:s + step], random[s:s + step] = got[0], got[1]
            if self.cells:
                cells[:, s:s + step] = got[2]
        if not self.cells:
            return value.reshape(shape), random.reshape(shape)
        return value.reshape(shape), random.reshape(shape), cells.reshape((-1,) + shape)

    def close(self) -> None:
        if self._finalizer is not None:
            self._finalizer()
