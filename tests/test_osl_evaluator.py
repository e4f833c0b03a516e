# SPDX-License-Identifier: GPL-3.0-or-later
"""The OSL evaluators of the bake engine against the numpy evaluator.

``osl_bake.OslEvaluator`` (in a bpy process): ``points`` at arbitrary coordinates, ``grid``
at offsets 0 and 0.5, the periodic (seamless) mode, the coordinates reaching the script
bit for bit, ``close`` removing its scene. ``osl_client.OslWorkerEvaluator`` (from a plain
process that never imports bpy): the same values, a closed or collected evaluator leaving
no worker, worker errors as one line, and ``bake.bake`` through it equal to the numpy bake.

Each bpy session is one subprocess (``conftest.run_python``) that writes its arrays to an
npz; the numpy references are computed here. Criterion (docs/osl.md, "Agreement"):
>= 99.9 % of pixels with |delta| <= 1e-4 * max(numpy), Random within 1e-4.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from addon.core import evaluator, params_io, periodic
from addon.core.evaluators import NumpyEvaluator
from conftest import param_files, result_json

REPO = Path(__file__).resolve().parent.parent
F32 = np.float32
MIN_FRACTION = 0.999
REL_TOL = 1e-4
RANDOM_TOL = 1e-4
SIZE = 40
# Periodic mode: one file per point-process family (pave + turbulence, relaxation,
# row offset D = 3 with aspect ratio, CROSS, BISQUARE, APAVEMENT).
PERIODIC_FILES = (
    "cells/TexturesCom_BarkDecidious0066_S_seg_scrop",
    "cells/TexturesCom_GravelCobble0027_2_S_seg_scrop",
    "cells/111357_seg_scrop",
    "cells/TexturesCom_FloorsPortuguese0087_S_seg_scrop",
    "tilings/TexturesCom_FloorsVarious0030_S_seg_scrop",
    "tilings/TexturesCom_FloorsMixedSize0019_S_seg_scrop",
)
pytestmark = pytest.mark.blender


def _agreement(value, random, ref_value, ref_random):
    """(fraction within tolerance, fraction of Random within tolerance)."""
    tol = REL_TOL * max(float(np.max(ref_value)), 1e-30)
    ok_v = np.abs(value.astype(np.float64) - ref_value) <= tol
    ok_r = np.abs(random.astype(np.float64) - ref_random) <= RANDOM_TOL
    return float(ok_v.mean()), float(ok_r.mean())


def _points_uv(n, seed):
    """Arbitrary float32 coordinates, also outside [0, 1] (no denormals, no -0)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.5, 2.5, n).astype(F32)
    v = rng.uniform(-0.5, 3.0, n).astype(F32)
    return u, v


def _periodic_case(params, size):
    zoom = evaluator.domain_zoom(params, size, "uv")
    p2, z2, _ = periodic.snap_seamless(params, zoom)
    return p2, z2, periodic.uv_period(p2, z2)


# --------------------------------------------------------------------------- in-process

_INPROCESS = r"""
import json, os, sys, tempfile
import numpy as np
sys.path.insert(0, REPO)
import bpy
from addon.blender import osl_bake
from addon.core import params_io
from addon.core.periodic import Period
res = {}
before = (len(bpy.data.scenes), len(bpy.data.images), len(bpy.data.materials),
          len(bpy.data.meshes), len(bpy.data.objects))
# 1. the coordinates reach the script's Vector bit for bit
d = tempfile.mkdtemp()
path = os.path.join(d, 'through.osl')
with open(path, 'w') as f:
    f.write('shader through(point Vector = point(u, v, 0), output float X = 0, '
            'output float Y = 0) { X = Vector[0]; Y = Vector[1]; }\n')
pb = osl_bake.PointBaker(osl_bake._script_builder(path, {}, ('X', 'Y')), 'through')
u, v = np.load(os.path.join(OUT, 'through_in.npy'))
res['through'] = pb.bake(u, v)[:, :2]
pb.close()
# 2. points / grid, non-periodic; 3. periodic grid
for case in CASES:
    p = params_io.read_params(case['file'])
    per = case['period']
    per = None if per is None else Period(per[0], per[1], per[2], per[3], tuple(map(tuple, per[4])))
    ev = osl_bake.OslEvaluator(case['params'] or p, case['zoom'], period=per)
    for k, job in enumerate(case['jobs']):
        if job[0] == 'points':
            u, v = np.load(os.path.join(OUT, job[1]))
            out = ev.points(u, v)
        else:
            out = ev.grid(*job[1:])
        res['%s_%d' % (case['tag'], k)] = np.stack(out)
    ev.close()
after = (len(bpy.data.scenes), len(bpy.data.images), len(bpy.data.materials),
         len(bpy.data.meshes), len(bpy.data.objects))
np.savez(os.path.join(OUT, 'res.npz'), **res)
print('RESULT ' + json.dumps({'before': before, 'after': after}))
"""


def _period_list(per):
    return None if per is None else [per.px, per.py, per.ox, per.oy, [list(o) for o in per.noise]]


@pytest.fixture(scope="module")
def inprocess(shared_dir, tmp_path_factory, python_subprocess):
    """One bpy process: every in-process evaluation, with the numpy references."""
    out = tmp_path_factory.mktemp("osl_eval")
    cases, refs = [], {}
    files = param_files(shared_dir, 5)
    for n, f in enumerate(files):
        p = params_io.read_params(f)
        zoom = evaluator.domain_zoom(p, SIZE, "uv")
        u, v = _points_uv(777, n)
        np.save(out / f"pts{n}.npy", np.stack([u, v]))
        jobs = [("points", f"pts{n}.npy"), ("grid", SIZE, 0, SIZE, 0.0), ("grid", SIZE, 3, 29, 0.5)]
        cases.append({"tag": f"np{n}", "file": f, "params": None, "zoom": float(zoom),
                      "period": None, "jobs": jobs})
        ref = NumpyEvaluator(p, zoom)
        refs[f"np{n}"] = (Path(f).stem, [ref.points(u, v), ref.grid(SIZE, 0, SIZE, 0.0),
                                         ref.grid(SIZE, 3, 29, 0.5)])
    for n, name in enumerate(PERIODIC_FILES):
        f = str(shared_dir / "reference" / "params" / (name + ".txt"))
        p2, z2, per = _periodic_case(params_io.read_params(f), SIZE)
        cases.append({"tag": f"per{n}", "file": f, "params": p2, "zoom": float(z2),
                      "period": _period_list(per), "jobs": [("grid", SIZE, 0, SIZE, 0.5)]})
        ref = NumpyEvaluator(p2, z2, period=per).grid(SIZE, 0, SIZE, 0.5)
        plain = NumpyEvaluator(p2, z2).grid(SIZE, 0, SIZE, 0.5)
        refs[f"per{n}"] = (name, [ref, plain])
    rng = np.random.default_rng(5)
    through = np.stack([rng.uniform(-3.0, 5.0, 3000), rng.uniform(-1e4, 1e4, 3000)]).astype(F32)
    through[:, :4] = [[1e-30, 3.3e7, 0.999999940, 12.5], [-2.5e-20, 1.0, -7.0, 0.1]]
    np.save(out / "through_in.npy", through)
    code = (f"import json\nREPO = {str(REPO)!r}\nOUT = {str(out)!r}\n"
            f"CASES = json.loads({json.dumps(cases)!r})\n" + _INPROCESS)
    proc = python_subprocess(code, cwd=REPO, timeout=900, isolate_blender=out / "blender")
    counts = result_json(proc)
    return np.load(out / "res.npz"), refs, through, counts


def test_vector_input_receives_exact_float32_coordinates(inprocess):
    res, _, through, _ = inprocess
    got = res["through"]
    assert got.shape == (through.shape[1], 2)
    assert np.array_equal(got[:, 0].view(np.uint32), through[0].view(np.uint32))
    assert np.array_equal(got[:, 1].view(np.uint32), through[1].view(np.uint32))


def test_points_and_grid_match_numpy(inprocess):
    res, refs, _, _ = inprocess
    report = []
    for tag, (name, ref_list) in refs.items():
        if not tag.startswith("np"):
            continue
        for k, (rv, rr) in enumerate(ref_list):
            got = res[f"{tag}_{k}"]
            assert got.shape == (2,) + rv.shape, (name, k, got.shape)
            fv, fr = _agreement(got[0], got[1], rv, rr)
            report.append((name, ("points", "grid 0", "grid 0.5")[k], fv, fr))
    print("\n".join(f"{n}: {k}: {fv:.5f} / random {fr:.5f}" for n, k, fv, fr in report))
    bad = [r for r in report if r[2] < MIN_FRACTION or r[3] < MIN_FRACTION]
    assert not bad, bad


def test_periodic_mode_matches_numpy_periodic_mode(inprocess):
    res, refs, _, _ = inprocess
    report = []
    for tag, (name, ref_list) in refs.items():
        if tag.startswith("per"):
            (rv, rr), (plain, _) = ref_list
            # the periodic mode differs from the plain one (else this test could not fail)
            assert _agreement(plain, rr, rv, rr)[0] < 0.9, name
            got = res[f"{tag}_0"]
            report.append((name, *_agreement(got[0], got[1], rv, rr)))
    print("\n".join(f"{n}: periodic {fv:.5f} / random {fr:.5f}" for n, fv, fr in report))
    assert len(report) == len(PERIODIC_FILES)
    bad = [r for r in report if r[1] < MIN_FRACTION or r[2] < MIN_FRACTION]
    assert not bad, bad


def test_closed_evaluators_leave_no_datablocks(inprocess):
    _, _, _, counts = inprocess
    assert counts["before"] == counts["after"]


# ------------------------------------------------------------------------------ worker

_WORKER = r"""
import gc, json, os, signal, sys, time
import numpy as np
sys.path.insert(0, REPO)
from addon.core import bake, image_io, params_io
from addon.core.evaluators import NumpyEvaluator
from addon.osl_client import OslWorkerEvaluator

def alive(pid):
    try:
        with open('/proc/%d/stat' % pid) as f:
            return f.read().split(')')[-1].split()[0] != 'Z'
    except OSError:
        return False

res = {}
p = params_io.read_params(FILE)
ev = OslWorkerEvaluator(p, ZOOM)
u, v = np.load(os.path.join(OUT, 'pts.npy'))
a = ev.points(u, v)
b = ev.grid(SIZE, 2, SIZE - 5, 0.5)
np.savez(os.path.join(OUT, 'worker.npz'), points=np.stack(a), grid=np.stack(b))
pid = ev.pid
res['alive_before_close'] = alive(pid)
ev.close()
res['alive_after_close'] = alive(pid)
try:
    ev.points(u, v)
    res['closed_error'] = None
except RuntimeError as ex:
    res['closed_error'] = str(ex)
ev = OslWorkerEvaluator(p, ZOOM)
pid = ev.pid
del ev
gc.collect()
res['alive_after_gc'] = alive(pid)
ev = OslWorkerEvaluator(p, ZOOM)
pid = ev.pid
os.kill(pid, signal.SIGKILL)
try:
    ev.points(u[:10], v[:10])
    res['killed_error'] = None
except RuntimeError as ex:
    res['killed_error'] = str(ex)
ev.close()
bad = dict(p)
del bad['jittering']
try:
    OslWorkerEvaluator(bad, ZOOM)
    res['init_error'] = None
except RuntimeError as ex:
    res['init_error'] = str(ex)
for seamless in (False, True):
    outs = {}
    for name, be in (('osl', OslWorkerEvaluator), ('numpy', 'numpy')):
        d = os.path.join(OUT, '%s_%d' % (name, seamless))
        os.makedirs(d)
        r = bake.bake(p, SIZE, 'mask,mask_aa,random', d, backend=be, seamless=seamless)
        outs[name] = {k: image_io.read_image(f)[0][..., 0] for k, f in r.files.items()}
        res['backend_%s_%d' % (name, seamless)] = r.backend
    for k in outs['numpy']:
        x, y = outs['osl'][k], outs['numpy'][k]
        res['bake_%s_%d' % (k, seamless)] = [list(x.shape), list(y.shape),
                                            float(np.mean(np.abs(x - y) <= 1e-4)),
                                            float(np.abs(x - y).max())]
res['bpy_imported'] = 'bpy' in sys.modules
print('RESULT ' + json.dumps(res))
"""


@pytest.fixture(scope="module")
def worker(shared_dir, tmp_path_factory, python_subprocess):
    out = tmp_path_factory.mktemp("osl_worker")
    f = param_files(shared_dir, 4)[1]
    p = params_io.read_params(f)
    size = 48
    zoom = evaluator.domain_zoom(p, size, "uv")
    u, v = _points_uv(500, 11)
    np.save(out / "pts.npy", np.stack([u, v]))
    code = (f"REPO = {str(REPO)!r}\nOUT = {str(out)!r}\nFILE = {f!r}\nSIZE = {size}\n"
            f"ZOOM = {float(zoom)!r}\n" + _WORKER)
    proc = python_subprocess(code, cwd=REPO, timeout=900, isolate_blender=out / "blender")
    ref = NumpyEvaluator(p, zoom)
    refs = {"points": ref.points(u, v), "grid": ref.grid(size, 2, size - 5, 0.5)}
    return result_json(proc), np.load(out / "worker.npz"), refs


def test_worker_evaluator_matches_numpy_from_a_plain_process(worker):
    res, got, refs = worker
    assert res["bpy_imported"] is False
    for key in ("points", "grid"):
        rv, rr = refs[key]
        assert got[key].shape == (2,) + rv.shape
        fv, fr = _agreement(got[key][0], got[key][1], rv, rr)
        assert fv >= MIN_FRACTION and fr >= MIN_FRACTION, (key, fv, fr)


def test_worker_stops_on_close_and_on_garbage_collection(worker):
    res, _, _ = worker
    assert res["alive_before_close"] is True
    assert res["alive_after_close"] is False
    assert res["alive_after_gc"] is False
    assert res["closed_error"] == "OSL worker evaluator is closed"


def test_worker_errors_are_one_line(worker):
    res, _, _ = worker
    for key, needle in (("init_error", "jittering"), ("killed_error", "exited with -9")):
        msg = res[key]
        assert msg is not None and needle in msg, (key, msg)
        assert "\n" not in msg and msg.startswith("OSL worker"), (key, msg)


@pytest.mark.parametrize("seamless", [0, 1])
def test_engine_bake_through_worker_equals_numpy_bake(worker, seamless):
    res, _, _ = worker
    assert res[f"backend_osl_{seamless}"] == "osl"
    for label in ("mask", "mask_aa", "random"):
        shape_osl, shape_np, frac, worst = res[f"bake_{label}_{seamless}"]
        print(f"seamless={seamless} {label}: {frac:.5f} of the pixels within 1e-4, worst {worst:.3g}")
        assert shape_osl == shape_np == [48, 48], label
        assert frac >= MIN_FRACTION, (label, frac, worst)
