# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake engine's cell outputs (issue 12, docs/cells.md): cell_id, cell_position, cell_uv,
edge_distance are the numpy reference's channels at the bake's pixels, in every band size,
seamless, every format; the CLI writes them; bad requests get one line."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from addon.core import bake, evaluator, evaluators, params_io
from addon.core.evaluators import grid_coords

REPO = Path(__file__).resolve().parents[1]
F32 = np.float32
CELLS = "cell_id,cell_position,cell_uv,edge_distance"
CHANNELS = {"cell_id": (0,), "cell_position": (1, 2), "cell_uv": (3, 4), "edge_distance": (5,)}
SIZE = 48


@pytest.fixture(scope="module")
def params():
    return params_io.read_params(REPO / "presets" / "bricks.json")


def _expected(result):
    """evaluate(..., cells=True) at the bake's pixel centres, file order (top row first)."""
    n = result.size
    u, v = grid_coords(n, 0, n, 0.5)
    value, _, ch = evaluator.evaluate(result.params, u, v, F32(result.zoom), period=result.period,
                                      cells=True)
    return value[::-1], ch[:, ::-1]


def _read(path):
    import OpenImageIO as oiio
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    attrs = {a.name: a.value for a in spec.extra_attribs}
    raw = np.asarray(inp.read_image(spec.format))
    inp.close()
    return spec, attrs, raw


@pytest.mark.parametrize("seamless,tile_rows,fmt", [(False, 5, "exr"), (False, None, "tif"),
                                                     (True, 7, "exr"), (True, 3, "tif")])
def test_float_bake_is_the_reference_bitwise(tmp_path, params, seamless, tile_rows, fmt):
    r = bake.bake(params, SIZE, "pptbf," + CELLS + ",mask_aa", tmp_path, fmt=fmt, depth="float",
                  seamless=seamless, tile_rows=tile_rows, name="t")
    value, ch = _expected(r)
    for kind, chans in CHANNELS.items():
        spec, attrs, raw = _read(r.files[kind])
        assert str(spec.format) == "float" and (spec.width, spec.height) == (SIZE, SIZE)
        assert spec.nchannels == (3 if len(chans) == 2 else 1)
        if len(chans) == 2:
            assert tuple(spec.channelnames) == ("R", "G", "B")
            assert not raw[..., 2].any()                 # B = 0
        for k, c in enumerate(chans):
            assert np.array_equal(raw[..., k], ch[c]), (kind, k)
        if fmt == "exr":     # (TIFF keeps no custom attributes, for any output)
            assert attrs["PPTBF:output"] == kind and attrs["PPTBF:offset"] == 0.5
            assert attrs["PPTBF:seamless"] == int(seamless) and attrs["PPTBF:size"] == SIZE
            assert attrs["PPTBF:zoom"] == pytest.approx(r.zoom)
            assert attrs["PPTBF:channels"] == ("x, y, 0" if len(chans) == 2 else "value")
    assert np.array_equal(_read(r.files["pptbf"])[2][..., 0], value)   # unchanged beside cells
    assert 0 < r.stats["mask_aa"]["mean"] < 1


@pytest.mark.parametrize("fmt,depth", [("png", 16), ("tif", 16), ("png", 8), ("exr", "half")])
def test_integer_and_half_encodings(tmp_path, params, fmt, depth):
    outs = CELLS if depth == 16 else "cell_position,cell_uv,edge_distance"
    r = bake.bake(params, SIZE, outs, tmp_path, fmt=fmt, depth=depth, tile_rows=9, name="t")
    _, ch = _expected(r)
    top = {8: 255, 16: 65535}.get(depth)
    for kind in r.files:
        spec, attrs, raw = _read(r.files[kind])
        chans = CHANNELS[kind]
        assert spec.nchannels == (3 if len(chans) == 2 else 1)
        for k, c in enumerate(chans):
            got = raw[..., k].astype(np.float64)
            want = ch[c].astype(np.float64)
            if kind == "cell_id":
                assert np.array_equal(got, np.mod(want, 65536))   # id mod 65536, not scaled
                continue
            if top is None:
                assert np.abs(got - want).max() <= 1e-3 * max(1.0, np.abs(want).max())
                continue
            if kind == "cell_position":
                want = np.mod(want, 1.0)
            want = np.clip(want, 0, 1)
            assert np.abs(got / top - want).max() <= 0.5 / top + 1e-7, kind
        if top is not None and fmt == "png":
            assert "PPTBF:encoding" in attrs


def test_cell_ids_mod_65536_still_tell_neighbours_apart(tmp_path, params):
    r = bake.bake(params, SIZE, "cell_id,random", tmp_path, fmt="png", depth=16, name="t")
    ids = _read(r.files["cell_id"])[2][..., 0]
    rnd = _read(r.files["random"])[2][..., 0]
    same_id = np.concatenate([(ids[:, 1:] == ids[:, :-1]).ravel(), (ids[1:] == ids[:-1]).ravel()])
    same_r = np.concatenate([(rnd[:, 1:] == rnd[:, :-1]).ravel(), (rnd[1:] == rnd[:-1]).ravel()])
    assert np.mean(same_id == same_r) >= 0.999


def test_only_cell_bakes_open_the_evaluator_with_cells(tmp_path, params):
    seen = []

    def factory(p, zoom, tables, period, **kw):
        seen.append(kw)
        return evaluators.NumpyEvaluator(p, zoom, tables, period, **kw)

    bake.bake(params, 16, "pptbf,random,mask", tmp_path, backend=factory, name="a")
    bake.bake(params, 16, "random,cell_uv", tmp_path, backend=factory, name="b")
    assert seen == [{}, {"cells": True}]


@pytest.mark.parametrize("fmt,depth,what", [("png", 8, "png 8-bit"), ("tif", 8, "tif 8-bit"),
                                            ("exr", "half", "exr half float")])
def test_cell_id_refused_where_it_does_not_fit(tmp_path, params, fmt, depth, what):
    with pytest.raises(bake.BakeError) as ex:
        bake.bake(params, 16, "random,cell_id", tmp_path, fmt=fmt, depth=depth)
    msg = str(ex.value)
    assert "\n" not in msg and "'cell_id'" in msg and what in msg
    assert os.listdir(tmp_path) == []


class _Plain(evaluators.Evaluator):
    """An evaluator that knows nothing of cells (no ``cells`` keyword)."""
    name = "plain"

    def __init__(self, params, zoom, tables=None, period=None):
        super().__init__(params, zoom, tables, period)

    def points(self, u, v):
        return evaluator.evaluate(self.params, u, v, self.zoom, self.tables)


class _Ignores(evaluators.NumpyEvaluator):
    """Takes the keyword but answers without the cell channels."""
    name = "ignores"

    def points(self, u, v):
        return super().points(u, v)[:2]


class _PointAPI:
    name = "pointapi"

    def evaluate(self, params, u, v, zoom, tables=None, period=None):
        return evaluator.evaluate(params, u, v, zoom, tables)


@pytest.mark.parametrize("backend,name", [(_Plain, "plain"), (_Ignores, "ignores"),
                                          (_PointAPI(), "pointapi")])
def test_backend_without_cells_gives_one_line(tmp_path, params, backend, name):
    with pytest.raises(bake.BakeError) as ex:
        bake.bake(params, 16, "mask,edge_distance", tmp_path, backend=backend)
    msg = str(ex.value)
    assert "\n" not in msg and f"'{name}'" in msg and "cell outputs" in msg
    assert os.listdir(tmp_path) == []
    # the same backends still bake the other outputs
    bake.bake(params, 16, "mask", tmp_path, backend=backend, name=name)


@pytest.mark.gpu
@pytest.mark.parametrize("seamless", [False, True])
def test_glsl_bake_of_cells_equals_numpy(tmp_path, params, seamless):
    """The engine drives the GLSL harness evaluator's cells exactly like numpy's (the
    backend's own agreement is tests/test_glsl_evaluator.py's)."""
    pytest.importorskip("moderngl")
    from addon import gpu_harness
    try:
        gpu_harness.gl_info()
    except Exception as exc:  # noqa: BLE001
        pytest.skip(f"no OpenGL 4.3 context: {exc}")
    got = {}
    for be in ("numpy", "glsl"):
        (tmp_path / be).mkdir()
        r = bake.bake(params, SIZE, CELLS, tmp_path / be, backend=be, seamless=seamless,
                      tile_rows=10)
        got[be] = {k: _read(f)[2] for k, f in r.files.items()}
    for kind in CHANNELS:
        a, b = got["numpy"][kind], got["glsl"][kind]
        if kind == "cell_id":
            assert np.mean(a == b) >= 0.999
        else:
            assert np.mean(np.abs(a - b) <= 1e-4) >= 0.999, kind


# ------------------------------------------------------------------------------------ CLI

def _run(*args, cwd=REPO):
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return subprocess.run([sys.executable, "-m", "addon", *map(str, args)], cwd=str(cwd), env=env,
                          capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)


def test_cli_bakes_the_cell_outputs(tmp_path, params):
    out = tmp_path / "o"
    proc = _run("bake", "--preset", "bricks", "--size", 32, "--outputs", "random," + CELLS,
                "--out", out, "--format", "exr", "--backend", "numpy", "--seamless",
                "--tile-rows", 6, "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert sorted(os.listdir(out)) == sorted(f"bricks_{k}.exr" for k in ("random", *CHANNELS))
    ref = bake.bake(params, 32, CELLS, tmp_path, seamless=True, name="ref")
    for kind in CHANNELS:
        assert np.array_equal(_read(out / f"bricks_{kind}.exr")[2], _read(ref.files[kind])[2]), kind
    # a jobs file takes the names too
    jobs = tmp_path / "jobs.json"
    jobs.write_text(json.dumps([{"preset": "bricks", "size": 16, "outputs": ["cell_uv", "cell_id"],
                                 "out": "j", "format": "png", "depth": "16", "backend": "numpy"}]))
    proc = _run("bake", "--jobs", jobs, "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert sorted(os.listdir(tmp_path / "j")) == ["bricks_cell_id.png", "bricks_cell_uv.png"]
    proc = _run("bake", "--help")
    assert all(k in proc.stdout for k in CHANNELS)


def test_cli_bad_cell_request_is_one_line(tmp_path):
    proc = _run("bake", "--preset", "bricks", "--size", 16, "--outputs", "cell_id", "--out",
                tmp_path / "o", "--format", "png", "--depth", "8", "--backend", "numpy")
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("pptbf: error: ") and "Traceback" not in proc.stderr
    assert "'cell_id'" in lines[0] and "png 8-bit" in lines[0]
    assert not (tmp_path / "o").exists() or os.listdir(tmp_path / "o") == []


# ------------------------------------------------------------------------ panel / operator

@pytest.mark.blender
def test_operator_toggles_bake_the_cell_outputs(repo_root, tmp_path):
    """The Bake panel's Cell ID / Cell Position / Cell UV / Edge Distance toggles (the
    operator's properties, the same in scene.pptbf_bake) bake the four files; Blender loads
    them with the reference's values; cell_id in 8-bit is refused on one line, nothing written."""
    from conftest import result_json
    from test_bake_operator import _run as run_bpy
    code = """
r = {}
mat, node = material_with_node("Floor", "tiles")
params = P.node_params(node)
out = os.path.join(TMP, "o"); os.makedirs(out)
N = 32
res = bpy.ops.pptbf.bake(material="Floor", directory=out, resolution=N, bake_name="f",
                         use_mask=False, use_cell_id=True, use_cell_position=True,
                         use_cell_uv=True, use_edge_distance=True, file_format='EXR_FLOAT')
r["result"] = sorted(res)
r["files"] = sorted(os.listdir(out))
E = H.sub("addon.core.evaluators")
u, v = E.grid_coords(N, 0, N, 0.5)
_, _, ch = ev.evaluate(params, u, v, ev.domain_zoom(params, N, "uv"), cells=True)
imgs = {i.name: H.image_pixels(i) for i in bpy.data.images if i.filepath}
got = {"cell_id": [imgs["f_cell_id.exr"][..., 0]],
       "cell_position": [imgs["f_cell_position.exr"][..., k] for k in (0, 1)],
       "cell_uv": [imgs["f_cell_uv.exr"][..., k] for k in (0, 1)],
       "edge_distance": [imgs["f_edge_distance.exr"][..., 0]]}
want = {"cell_id": [ch[0]], "cell_position": [ch[1], ch[2]], "cell_uv": [ch[3], ch[4]],
        "edge_distance": [ch[5]]}
r["id_equal"] = float(np.mean(got["cell_id"][0] == want["cell_id"][0]))
r["max_diff"] = {k: max(float(np.abs(g - w).max()) for g, w in zip(got[k], want[k]))
                 for k in ("cell_position", "cell_uv", "edge_distance")}
r["blue"] = float(np.abs(imgs["f_cell_uv.exr"][..., 2]).max())
r["scene_has"] = all(hasattr(bpy.context.scene.pptbf_bake, "use_" + k)
                     for k in ("cell_id", "cell_position", "cell_uv", "edge_distance"))
bad = os.path.join(TMP, "bad"); os.makedirs(bad)
r["err"] = op_error(material="Floor", directory=bad, resolution=16, use_cell_id=True,
                    file_format='PNG_8')
r["bad_files"] = os.listdir(bad)
print("RESULT " + json.dumps(r))
"""
    r = result_json(run_bpy(code, tmp_path, repo_root))
    assert r["result"] == ["FINISHED"], r
    assert r["files"] == ["f_cell_id.exr", "f_cell_position.exr", "f_cell_uv.exr",
                          "f_edge_distance.exr"]
    assert r["id_equal"] >= 0.999 and r["blue"] == 0.0 and r["scene_has"], r
    assert all(d <= 1e-4 for d in r["max_diff"].values()), r["max_diff"]
    assert r["err"] is not None and "\n" not in r["err"] and "'cell_id'" in r["err"], r["err"]
    assert "png 8-bit" in r["err"] and r["bad_files"] == []
