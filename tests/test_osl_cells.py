# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-cell outputs of the OSL shader (issue 12) against the numpy reference.

``osl_bake.OslEvaluator(..., cells=True)`` in ONE bpy process (``conftest.run_python``) on
a handful of shared parameter files covering the tiling families (pave with row offsets,
relaxation, PAVED, PAVEB, PAVEC), the cellular window, larp and window norms != 2, a
bombing mode without window, and the periodic mode; ``OslWorkerEvaluator(..., cells=True)``
once from a process without bpy. Criterion (issue 12): Cell ID equal on >= 99.9 % of the
pixels, Cell Position / Cell UV / Edge Distance within 1e-4 on >= 99.9 %. Also: PPTBF and
Random are the same bits with and without the cell outputs, and the Cell ID is constant
exactly where Random is.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from addon.core import evaluator, params_io, periodic
from addon.core.evaluators import CELL_CHANNELS, NumpyEvaluator
from conftest import result_json

REPO = Path(__file__).resolve().parent.parent
F32 = np.float32
MIN_FRACTION = 0.999
TOL = 1e-4
SIZE = 64
FILES = (
    "cells/14596343807_24e447963c_o_seg_scrop",            # row offset D = 2, larp .49, norm 1
    "cells/TexturesCom_GravelCobble0027_2_S_seg_scrop",    # relaxation, strong turbulence
    "cells/111357_seg_scrop",                              # D = 3, cellular + classical blend
    "cells/TexturesCom_FloorsPortuguese0087_S_seg_scrop",  # PAVED, norm 1
    "tilings/TexturesCom_FloorsMixedSize0019_S_seg_scrop",  # PAVEC, norm 3, larp .735
    "tilings/TexturesCom_FloorsVarious0030_S_seg_scrop",   # PAVEB, norm 2.088, larp 1
    "tilings/wicker_seg_scrop",                            # PAVED herringbone, larp .6
    "piles/TexturesCom_GravelCobble0007_S_seg_scrop",      # bombing 3 (no window)
)
PERIODIC_FILES = FILES[1], FILES[2], FILES[5]
pytestmark = pytest.mark.blender


_INPROCESS = r"""
import json, os, sys
import numpy as np
sys.path.insert(0, REPO)
import bpy
from addon.blender import osl_bake
from addon.core.periodic import Period
res = {}
for case in CASES:
    per = case['period']
    per = None if per is None else Period(per[0], per[1], per[2], per[3], tuple(map(tuple, per[4])))
    ev = osl_bake.OslEvaluator(case['params'], case['zoom'], period=per, cells=case['cells'])
    for k, job in enumerate(case['jobs']):
        if job[0] == 'points':
            u, v = np.load(os.path.join(OUT, job[1]))
            out = ev.points(u, v)
        else:
            out = ev.grid(*job[1:])
        res['%s_%d_v' % (case['tag'], k)] = np.stack(out[:2])
        if case['cells']:
            res['%s_%d_c' % (case['tag'], k)] = out[2]
    ev.close()
np.savez(os.path.join(OUT, 'res.npz'), **res)
print('RESULT ' + json.dumps({'n': len(res)}))
"""


def _period_list(per):
    return None if per is None else [per.px, per.py, per.ox, per.oy, [list(o) for o in per.noise]]


def _file(shared_dir, name):
    return str(shared_dir / "reference" / "params" / (name + ".txt"))


def _plain_params(p):
    return {k: int(v) if isinstance(v, (int, np.integer)) else float(v) for k, v in p.items()}


def _points_uv(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.5, 2.5, n).astype(F32), rng.uniform(-0.5, 3.0, n).astype(F32)


@pytest.fixture(scope="module")
def inprocess(shared_dir, tmp_path_factory, python_subprocess):
    """One bpy process: every OSL evaluation; the numpy references computed here."""
    out = tmp_path_factory.mktemp("osl_cells")
    cases, refs = [], {}
    grid = ("grid", SIZE, 0, SIZE, 0.5)
    for n, name in enumerate(FILES):
        p = params_io.read_params(_file(shared_dir, name))
        zoom = evaluator.domain_zoom(p, SIZE, "uv")
        jobs = [grid]
        ref = NumpyEvaluator(p, zoom, cells=True)
        got = [ref.grid(*grid[1:])]
        if n == 0:          # arbitrary points, far outside [0, 1] (negative positions)
            u, v = _points_uv(2000, n)
            np.save(out / "pts.npy", np.stack([u, v]))
            jobs.append(("points", "pts.npy"))
            got.append(ref.points(u, v))
        cases.append({"tag": f"np{n}", "params": _plain_params(p), "zoom": float(zoom),
                      "period": None, "cells": True, "jobs": jobs})
        refs[f"np{n}"] = (name, got)
    p = params_io.read_params(_file(shared_dir, FILES[0]))
    cases.append({"tag": "nocells", "params": _plain_params(p),
                  "zoom": float(evaluator.domain_zoom(p, SIZE, "uv")), "period": None,
                  "cells": False, "jobs": [grid]})
    for n, name in enumerate(PERIODIC_FILES):
        p = params_io.read_params(_file(shared_dir, name))
        p2, z2, per, _ = periodic.tileable(p, evaluator.domain_zoom(p, SIZE, "uv"))
        cases.append({"tag": f"per{n}", "params": _plain_params(p2), "zoom": float(z2),
                      "period": _period_list(per), "cells": True, "jobs": [grid]})
        refs[f"per{n}"] = (name, [NumpyEvaluator(p2, z2, period=per, cells=True).grid(*grid[1:]),
                                  NumpyEvaluator(p2, z2, cells=True).grid(*grid[1:])])
    code = (f"import json\nREPO = {str(REPO)!r}\nOUT = {str(out)!r}\n"
            f"CASES = json.loads({json.dumps(cases)!r})\n" + _INPROCESS)
    proc = python_subprocess(code, cwd=REPO, timeout=900, isolate_blender=out / "blender")
    result_json(proc)
    return np.load(out / "res.npz"), refs


def _agreement(cells, ref):
    """(fraction of equal ids, [(fraction within TOL, max |error| where the ids agree)] per
    continuous channel)."""
    same = cells[0] == ref[0]
    rows = []
    for c in range(1, len(CELL_CHANNELS)):
        err = np.abs(cells[c].astype(np.float64) - ref[c])
        rows.append((float((err <= TOL).mean()), float(err[same].max()) if same.any() else np.inf))
    return float(same.mean()), rows


def _check(report):
    lines = []
    bad = []
    for name, fid, rows in report:
        lines.append(f"{name}: id {fid:.5f} " + " ".join(
            f"{ch} {f:.5f} (max {m:.2e})" for ch, (f, m) in zip(CELL_CHANNELS[1:], rows)))
        if fid < MIN_FRACTION or any(f < MIN_FRACTION for f, _ in rows):
            bad.append(name)
    print("\n".join(lines))
    assert not bad, bad


def test_cell_channels_match_numpy(inprocess):
    res, refs = inprocess
    report = []
    big_id = negative = False
    for tag, (name, ref_list) in refs.items():
        if not tag.startswith("np"):
            continue
        for k, (_, _, rc) in enumerate(ref_list):
            got = res[f"{tag}_{k}_c"]
            assert got.shape == rc.shape == (6,) + rc.shape[1:], (name, got.shape)
            report.append((f"{Path(name).name} {('grid', 'points')[k]}", *_agreement(got, rc)))
            big_id |= bool(rc[0].max() >= 2 ** 23)
            negative |= bool((rc[1:3] < 0).any())
    _check(report)
    assert len(report) == len(FILES) + 1
    # the bake path was asked for ids above 2^23 (exact only in a float32 target) and
    # negative positions (emission colours below 0)
    assert big_id and negative


def test_periodic_cell_channels_match_numpy_periodic_mode(inprocess):
    res, refs = inprocess
    report = []
    for tag, (name, ref_list) in refs.items():
        if not tag.startswith("per"):
            continue
        ref, plain = ref_list
        # the periodic ids (canonical seed positions) differ from the plain ones (else this
        # test could not fail)
        assert (ref[2][0] == plain[2][0]).mean() < 0.9, name
        report.append((Path(name).name + " periodic", *_agreement(res[f"{tag}_0_c"], ref[2])))
    assert len(report) == len(PERIODIC_FILES)
    _check(report)


def test_pptbf_and_random_unchanged_by_the_cell_outputs(inprocess):
    res, refs = inprocess
    with_cells, without = res["np0_0_v"], res["nocells_0_v"]
    assert with_cells.shape == without.shape == (2, SIZE, SIZE)
    assert np.array_equal(with_cells.view(np.uint32), without.view(np.uint32))
    rv, rr, _ = refs["np0"][1][0]
    tol = 1e-4 * float(rv.max())
    assert (np.abs(without[0] - rv) <= tol).mean() >= MIN_FRACTION
    assert (np.abs(without[1] - rr) <= 1e-4).mean() >= MIN_FRACTION


def test_cell_id_is_constant_exactly_where_random_is(inprocess):
    res, _ = inprocess
    for tag in [k[:-4] for k in res.files if k.endswith("_0_c")]:
        ids, random = res[f"{tag}_0_c"][0], res[f"{tag}_0_v"][1]
        for axis in (0, 1):
            same_id = np.diff(ids, axis=axis) == 0
            same_r = np.diff(random, axis=axis) == 0
            assert same_id.any() and (~same_id).any(), tag
            assert np.all(same_r[same_id]), tag            # one id: one seed, one Random
            assert (~same_r[~same_id]).mean() >= MIN_FRACTION, tag


# ------------------------------------------------------------------------------ worker

_WORKER = r"""
import json, os, sys
import numpy as np
sys.path.insert(0, REPO)
from addon.core import params_io
from addon.osl_client import OslWorkerEvaluator
p = params_io.read_params(FILE)
with OslWorkerEvaluator(p, ZOOM, cells=True) as ev:
    out = ev.grid(SIZE, 3, SIZE - 2, 0.5)
np.savez(os.path.join(OUT, 'worker.npz'), v=np.stack(out[:2]), c=out[2])
# the bake engine (the CLI's --backend osl) through the worker, seamless, against numpy
from addon.core import bake, image_io
files = {}
for name, be in (('osl', OslWorkerEvaluator), ('numpy', 'numpy')):
    d = os.path.join(OUT, name)
    os.makedirs(d)
    r = bake.bake(p, SIZE, 'cell_id,cell_position,cell_uv,edge_distance', d, backend=be,
                  seamless=True)
    for k, f in r.files.items():
        files['%s_%s' % (name, k)] = image_io.read_image(f)[0].astype(np.float32)
np.savez(os.path.join(OUT, 'engine.npz'), **files)
print('RESULT ' + json.dumps({'n': len(out), 'bpy': 'bpy' in sys.modules}))
"""


def test_worker_evaluator_cell_channels(shared_dir, tmp_path, python_subprocess):
    f = _file(shared_dir, FILES[4])
    p = params_io.read_params(f)
    size = 32
    zoom = evaluator.domain_zoom(p, size, "uv")
    code = (f"REPO = {str(REPO)!r}\nOUT = {str(tmp_path)!r}\nFILE = {f!r}\n"
            f"ZOOM = {float(zoom)!r}\nSIZE = {size}\n" + _WORKER)
    info = result_json(python_subprocess(code, cwd=REPO, timeout=300,
                                         isolate_blender=tmp_path / "blender"))
    assert info == {"n": 3, "bpy": False}
    got = np.load(tmp_path / "worker.npz")
    _, _, rc = NumpyEvaluator(p, zoom, cells=True).grid(size, 3, size - 2, 0.5)
    assert got["c"].shape == rc.shape == (6, size - 5, size)
    _check([("worker " + Path(f).name, *_agreement(got["c"], rc))])
    eng = np.load(tmp_path / "engine.npz")
    names = sorted(k[4:] for k in eng.files if k.startswith("osl_"))
    assert names == sorted(k[6:] for k in eng.files if k.startswith("numpy_")) and len(names) == 4
    for k in names:
        a, b = eng["osl_" + k], eng["numpy_" + k]
        assert a.shape == b.shape and a.shape[:2] == (size, size), (k, a.shape, b.shape)
        frac = ((a == b) if "id" in k else (np.abs(a - b) <= TOL)).all(axis=-1).mean()
        print(f"engine, seamless, {k} {a.shape}: {frac:.5f} of the pixels agree")
        assert frac >= MIN_FRACTION, (k, frac)
