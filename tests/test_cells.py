# SPDX-License-Identifier: GPL-3.0-or-later
"""Per-cell outputs of the numpy reference (issue 12, docs/cells.md): the six channels agree
with Random, with the cell geometry (a brute-force Voronoi distance) and across the wrap of
the periodic mode."""
from __future__ import annotations

import numpy as np
import pytest

from addon.core import evaluator, params_io, periodic
from addon.core.evaluators import CELL_CHANNELS, NumpyEvaluator, grid_coords, render_grid
from conftest import REPO_ROOT, param_files

F32 = np.float32
SIZE = 96
PRESETS = REPO_ROOT / "presets"
# one preset per tiling family: pave (plain, brick offsets, irregular, relaxed), CROSS, BISQUARE, PAVEC
FAMILIES = ("tiles", "bricks", "cells", "crackle", "herringbone", "pinwheel", "flagstones")
ID, PX, PY, UX, UY, EDGE = range(6)


def _preset(name):
    return params_io.read_params(PRESETS / f"{name}.json")


def _bake(params, size=SIZE, zoom=None, period=None, offset=0.5):
    zoom = evaluator.domain_zoom(params, size) if zoom is None else zoom
    u, v = grid_coords(size, 0, size, offset)
    return evaluator.evaluate(params, u, v, zoom, cells=True, period=period)


def _sets(shared_dir):
    out = [(n, _preset(n)) for n in FAMILIES]
    out += [(p, params_io.read_paper(p)) for p in param_files(shared_dir, 3)]
    return out


@pytest.fixture(scope="module")
def baked(shared_dir):
    return [(name, p, _bake(p)) for name, p in _sets(shared_dir)]


def _pairs(a):
    """Horizontal and vertical neighbour pairs of a 2-D array, flattened."""
    return (np.concatenate([a[:, :-1].ravel(), a[:-1, :].ravel()]),
            np.concatenate([a[:, 1:].ravel(), a[1:, :].ravel()]))


def test_channels_and_non_cell_answer_unchanged():
    p = _preset("bricks")
    u, v = grid_coords(40, 0, 40, 0.5)
    zoom = evaluator.domain_zoom(p, 40)
    plain = evaluator.evaluate(p, u, v, zoom)
    value, random, ch = evaluator.evaluate(p, u, v, zoom, cells=True)
    assert len(plain) == 2 and ch.shape == (6, 40, 40) and ch.dtype == F32
    assert np.array_equal(plain[0], value) and np.array_equal(plain[1], random)
    assert np.isfinite(ch).all()
    ev = NumpyEvaluator(p, zoom, cells=True)
    maps = render_grid(ev, 40, 0.5)
    assert set(CELL_CHANNELS) <= set(maps)
    for k, name in enumerate(CELL_CHANNELS):
        assert np.array_equal(maps[name], ch[k]), name


def test_cell_id_changes_exactly_where_random_does(baked):
    for name, _, (_, random, ch) in baked:
        ia, ib = _pairs(ch[ID])
        ra, rb = _pairs(random)
        agree = np.mean((ia == ib) == (ra == rb))
        assert agree >= 0.999, f"{name}: id and random agree on {agree:.4%} of neighbour pairs"
        assert np.array_equal(ch[ID], np.round(ch[ID])) and ch[ID].min() >= 0 and ch[ID].max() < 2 ** 24
        assert np.unique(ch[ID]).size > 4, name


def _shifted(axis):
    lo = [slice(None)] * 2
    hi = [slice(None)] * 2
    lo[axis], hi[axis] = slice(None, -1), slice(1, None)
    return tuple(lo), tuple(hi)


def _axis_step(ch, axis):
    """Per pixel, the Cell UV step to a same-id neighbour along ``axis`` (0 where it has none):
    one pixel along that axis in the cell's UV units."""
    step = np.zeros(ch[ID].shape, F32)
    same = np.diff(ch[ID], axis=axis) == 0
    d = np.where(same, np.hypot(np.diff(ch[UX], axis=axis), np.diff(ch[UY], axis=axis)), 0)
    lo, hi = _shifted(axis)
    step[lo] = np.maximum(step[lo], d)
    step[hi] = np.maximum(step[hi], d)
    return step


def _border_ratios(ch):
    """Edge Distance in pixels (along the change) of both pixels of every id-changing neighbour
    pair, and the border mask."""
    edge = ch[EDGE]
    border = np.zeros(edge.shape, bool)
    ratios = []
    for axis in (0, 1):
        step = _axis_step(ch, axis)
        lo, hi = _shifted(axis)
        change = np.diff(ch[ID], axis=axis) != 0
        border[lo] |= change
        border[hi] |= change
        for side in (lo, hi):
            ok = change & (step[side] > 0)
            ratios.append(edge[side][ok] / step[side][ok])
    return np.concatenate(ratios), border


def test_edge_distance_vanishes_on_cell_borders(baked):
    for name, p, (_, _, ch) in baked:
        if name not in FAMILIES and p["turbulence_amplitude"] > 0:
            # the paper's distortions fold the domain below the pixel scale at this size
            # (no pixel step to measure against): the geometry without them
            _, _, ch = _bake(dict(p, turbulence_amplitude=0.0))
        edge = ch[EDGE]
        assert edge.min() >= 0 and np.isfinite(edge).all(), name
        # in pixels; first-order in D_c, so exact only for straight bisectors: a margin for
        # the kinks of the rectangle term (lambda > 0) and curved (distorted) borders
        r, border = _border_ratios(ch)
        assert r.size > 100, name
        assert np.mean(r <= 1) >= 0.95 and np.mean(r <= 1.5) >= 0.99, \
            f"{name}: border pixels' Edge Distance quantiles {np.quantile(r, [0.95, 0.99])} px"
        # inside each cell it grows: the pixel nearest the cell's point is farther than the border
        ids = ch[ID]
        r2 = (ch[UX] - 0.5) ** 2 + (ch[UY] - 0.5) ** 2
        grows = []
        for i in np.unique(ids):
            m = ids == i
            if m.sum() < 30 or not (m & border).any():
                continue
            centre = edge[m][np.argmin(r2[m])]
            grows.append(centre > edge[m & border].mean() and edge[m].max() > 0)
        assert len(grows) >= 3 and np.mean(grows) >= 0.9, f"{name}: {np.mean(grows):.2%} of cells grow"


def _voronoi_params(name):
    p = dict(_preset(name))
    p.update(window_norm=2.0, window_larp=0.0, turbulence_amplitude=0.0, rotation=0.0, aspect_ratio=1.0)
    return p


@pytest.mark.parametrize("name", ["pebbles", "cells"])
def test_edge_distance_is_the_voronoi_distance(name):
    """p_w = 2, lambda = 0: Edge Distance x L equals the Euclidean distance from the pixel to the
    nearest id change, found by brute force on a dense grid (within ~1 dense pixel)."""
    p = _voronoi_params(name)
    n = 160
    zoom = F32(evaluator.domain_zoom(p, 96) * F32(0.5))  # a few cells, many pixels each
    _, _, ch = _bake(p, n, zoom)
    h = float(zoom) / n                                  # one pixel in the domain (q) frame
    # L per pixel from the Cell UV slope (Cell UV = 0.5 + (q - p) / L)
    L = np.full(ch[ID].shape, np.nan)
    same = ch[ID][:, 1:] == ch[ID][:, :-1]
    slope = np.diff(ch[UX], axis=1)
    L[:, :-1] = np.where(same, h / np.where(same, slope, 1), np.nan)
    # boundary points: midpoints between neighbours of different id, in pixel units
    ii, jj = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    bh = ch[ID][:, 1:] != ch[ID][:, :-1]
    bv = ch[ID][1:, :] != ch[ID][:-1, :]
    bx = np.concatenate([ii[:, :-1][bh] + 0.5, ii[:-1, :][bv]])
    by = np.concatenate([jj[:, :-1][bh], jj[:-1, :][bv] + 0.5])
    assert bx.size > 50
    x, y = ii.ravel(), jj.ravel()
    brute = np.empty(x.size)
    for s in range(0, x.size, 2048):
        d2 = (x[s:s + 2048, None] - bx[None]) ** 2 + (y[s:s + 2048, None] - by[None]) ** 2
        brute[s:s + 2048] = np.sqrt(d2.min(axis=1))
    brute = brute.reshape(n, n)
    inside = np.minimum(np.minimum(ii, n - 1 - ii), np.minimum(jj, n - 1 - jj))
    use = np.isfinite(L) & (brute < inside - 1)          # the nearest border lies in the image
    got = ch[EDGE] * L / h                               # Edge Distance in dense pixels
    err = np.abs(got - brute)[use]
    assert use.sum() > n * n // 4
    assert np.quantile(err, 0.99) <= 1.0 and err.max() <= 1.5, (np.quantile(err, 0.99), err.max())
    assert brute[use].max() > 8                          # the test spans real distances


def test_cell_position_is_one_point_per_cell(baked):
    for name, p, (_, _, ch) in baked:
        ids = ch[ID].ravel()
        order = np.argsort(ids, kind="stable")
        sid = ids[order]
        starts = np.r_[0, np.nonzero(np.diff(sid))[0] + 1]
        for c in (PX, PY):
            vals = ch[c].ravel()[order]
            assert np.array_equal(np.maximum.reduceat(vals, starts), np.minimum.reduceat(vals, starts)), name
        # a texture lookup at Cell Position: one value per cell
        tex = np.sin(F32(37) * ch[PX]) * np.cos(F32(23) * ch[PY])
        tv = tex.ravel()[order]
        assert np.array_equal(np.maximum.reduceat(tv, starts), np.minimum.reduceat(tv, starts)), name


@pytest.mark.parametrize("name", ["tiles", "pebbles", "herringbone", "pinwheel", "flagstones"])
def test_cell_position_lies_in_its_own_cell(name):
    """Without distortion the inverse transform is exact: the cell's id at Cell Position is
    the cell's id (the point is nearest to itself)."""
    p = dict(_preset(name))
    p.update(turbulence_amplitude=0.0, rotation=0.3, aspect_ratio=1.5)
    _, _, ch = _bake(p, 64)
    ids, first = np.unique(ch[ID].ravel(), return_index=True)
    pu, pv = ch[PX].ravel()[first], ch[PY].ravel()[first]
    zoom = evaluator.domain_zoom(p, 64)
    _, _, at = evaluator.evaluate(p, pu, pv, zoom, cells=True)
    assert np.mean(at[ID] == ids) >= 0.98, np.mean(at[ID] == ids)
    # and it is the cell's point: Cell UV (0.5, 0.5) there
    centred = (np.abs(at[UX] - 0.5) < 1e-3) & (np.abs(at[UY] - 0.5) < 1e-3)
    assert np.mean(centred) >= 0.98, np.mean(centred)


@pytest.mark.parametrize("name", ["bricks", "cells", "crackle", "herringbone", "pinwheel", "flagstones"])
def test_periodic_cells_agree_across_the_wrap(name):
    p = _preset(name)
    params2, zoom2, period, _ = periodic.tileable(p, evaluator.domain_zoom(p, 64))
    u, v = grid_coords(64, 0, 64, 0.5)
    _, r0, c0 = evaluator.evaluate(params2, u, v, zoom2, period=period, cells=True)
    for du, dv in ((1, 0), (0, 1)):
        _, r1, c1 = evaluator.evaluate(params2, u + F32(du), v + F32(dv), zoom2, period=period, cells=True)
        assert np.array_equal(r0, r1), name
        for c in (ID, PX, PY):
            assert np.array_equal(c0[c], c1[c]), (name, CELL_CHANNELS[c], du, dv)
        for c in (UX, UY, EDGE):
            assert np.abs(c0[c] - c1[c]).max() <= 1e-4, (name, CELL_CHANNELS[c], du, dv)


@pytest.mark.parametrize("tiling", range(18))
def test_channels_finite_for_every_tiling_and_norm_extreme(tiling):
    """No NaN or inf image in any tiling code, at the window norm's and lambda's extremes."""
    u, v = grid_coords(16, 0, 16, 0.5)
    for norm, larp, jitter in ((1.0, 1.0, 1.0), (3.0, 0.0, 0.0), (2.0, 0.5, 0.5)):
        p = dict(_preset("tiles"), tiling_type=tiling, window_norm=norm, window_larp=larp,
                 jittering=jitter)
        _, random, ch = evaluator.evaluate(p, u, v, evaluator.domain_zoom(p, 16), cells=True)
        assert np.isfinite(ch).all() and ch[EDGE].min() >= 0, (tiling, norm, larp)
        ra, rb = _pairs(random)
        ia, ib = _pairs(ch[ID])
        assert np.mean((ia == ib) == (ra == rb)) >= 0.99, (tiling, norm, larp)


def test_docs_pictures_exist_and_are_small():
    doc = (REPO_ROOT / "docs" / "cells.md").read_text(encoding="utf-8")
    for name in ("palette", "bombing"):
        assert f"images/cells/{name}.png" in doc
        png = REPO_ROOT / "docs" / "images" / "cells" / f"{name}.png"
        assert png.is_file() and 1000 < png.stat().st_size < 300_000, png
