# SPDX-License-Identifier: GPL-3.0-or-later
"""The bpy side of ``addon/osl_client.py``: ONE Cycles OSL evaluator serving point batches.

``python -m addon.blender.osl_worker`` (started by ``OslWorkerEvaluator``) reads requests
on stdin and answers on stdout, each message a frame (``osl_client.send_frame``): a JSON
header, then the raw arrays it announces.

* ``{"op": "init", "params", "zoom", "shift", "period", "tables", "cells"}`` (+ perm, noise
  when ``tables``): builds ``osl_bake.OslEvaluator`` (the shader is compiled once);
* ``{"op": "points"}`` + u, v: answers ``{"ok": true}`` + value, random (+ the (6, n) cell
  channels when ``cells``);
* end of stdin (the client closed it, or is gone): closes the evaluator, exits; so does a
  reply that cannot be written (the client closed the pipe mid-request).

A failed request answers ``{"ok": false, "error": one line}``, also written as the last
line of stderr. Blender prints to stdout (bake info), so the protocol keeps a private copy
of the original stdout and fd 1 is pointed at stderr before bpy is imported.
"""
from __future__ import annotations

import os
import sys
import traceback


def _protocol_streams():
    out = os.fdopen(os.dup(1), "wb", buffering=0)
    os.dup2(2, 1)                 # everything else printed goes to stderr
    sys.stdout = sys.stderr
    return sys.stdin.buffer, out


def _open(header, arrays):
    from ..core.periodic import Period
    from . import osl_bake

    tables = None
    if header.get("tables"):
        from types import SimpleNamespace
        tables = SimpleNamespace(perm=arrays[0], noise=arrays[1])
    period = header.get("period")
    if period is not None:
        period = Period(period["px"], period["py"], period["ox"], period["oy"],
                        tuple(tuple(o) for o in period["noise"]))
    return osl_bake.OslEvaluator(header["params"], header["zoom"], tables, period,
                                 tuple(header["shift"]), cells=bool(header.get("cells")))


def serve(inp, out) -> int:
    from ..osl_client import read_frame, send_frame
    ev = None
    try:
        while True:
            msg = read_frame(inp)
            if msg is None:
                return 0                           # stdin closed: the client is gone
            header, arrays = msg
            op = header.get("op")
            try:
                if op == "init":
                    ev = _open(header, arrays)
                    send_frame(out, {"ok": True})
                elif op == "points":
                    if ev is None:
                        raise RuntimeError("points before init")
                    send_frame(out, {"ok": True}, ev.points(arrays[0], arrays[1]))
                else:
                    raise RuntimeError(f"unknown request {op!r}")
            except BrokenPipeError:
                raise
            except Exception as ex:   # noqa: BLE001 - reported to the client on one line
                traceback.print_exc(file=sys.stderr)
                line = " ".join(f"{type(ex).__name__}: {ex}".split())
                print(line, file=sys.stderr, flush=True)
                send_frame(out, {"ok": False, "error": line})
    finally:
        if ev is not None:
            ev.close()


def main() -> int:
    inp, out = _protocol_streams()
    try:
        return serve(inp, out)
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
