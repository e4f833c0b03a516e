# SPDX-License-Identifier: GPL-3.0-or-later
"""The retrieval database: descriptors of PPTBF renders of sampled parameter sets (no bpy).

Entries are the project's presets (``presets/*.json``) followed by ``count`` parameter
sets drawn from a seeded generator over the schema's ranges. The discrete parameters
cycle through every combination (18 tilings x 4 window shapes x 6 feature modes, one
combination per entry, in order), the continuous ones are drawn per entry. It never
holds the paper's parameter files: they are the fit's test set.

Each entry is rendered once (numpy evaluator, uv domain, ``size`` x ``size``) and
described (``descriptors.describe`` up to ``f_max = size / 2``) at every coverage of
``LEVELS``; a fit interpolates between the two levels around the exemplar's coverage.

The work is split into chunks of ``CHUNK`` renders, each done by the module-level,
picklable ``render_chunk``; ``build(map_fn=...)`` lets a caller distribute them
(``map_fn(func, list_of_chunk_args)`` returning the results in order). The file is a
``.npz`` written atomically with fixed zip timestamps: the same seed (and count, size)
gives a byte-identical file.
"""
from __future__ import annotations

import io
import json
import os
import zipfile

import numpy as np

from .. import schema
from ..atomic import atomic_target
from ..errors import ParamError
from . import descriptors

__all__ = ["LEVELS", "CHUNK", "DEFAULT_SIZE", "DEFAULT_COUNT", "default_path", "sample",
           "render_chunk", "chunk_args", "build", "load", "Database", "presets"]

LEVELS = tuple(round(0.05 + 0.1 * k, 2) for k in range(10))   # 0.05 .. 0.95
CHUNK = 200
DEFAULT_SIZE = 64
DEFAULT_COUNT = 2000
FORMAT = "pptbf-fit-database"
VERSION = 1
DISCRETE = ("tiling_type", "window_shape", "feature_bombing")
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


def default_path() -> str:
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "default.npz")


def _pick(rng, p_fixed, fixed, draw):
    return fixed if rng.random() < p_fixed else draw()


def sample(index: int, rng) -> dict:
    """Parameter set ``index`` of the sampled part (discrete combination = index mod 432)."""
    u, lu = rng.uniform, lambda a, b: float(np.exp(rng.uniform(np.log(a), np.log(b))))
    jmin = int(rng.integers(0, 5))
    cells = lu(1.5, 24.0)                 # cells across the UV square
    p = {
        "tiling_type": index % 18,
        "window_shape": (index // 18) % 4,
        "feature_bombing": (index // 72) % 6,
        "resolution": int(np.clip(round(400.0 / cells), 1, 1000)),
        "jittering": _pick(rng, 0.5, float(rng.integers(0, 2)), lambda: u(0, 1)),
        "rotation": _pick(rng, 0.5, 0.0, lambda: u(0, 1)),
        "aspect_ratio": _pick(rng, 0.5, 1.0, lambda: lu(1 / 3, 3.0)),
        "turbulence_amplitude": _pick(rng, 0.4, 0.0, lambda: lu(0.003, 0.15)),
        "turbulence_gain": u(0, 1),
        "turbulence_frequency": u(0.2, 4.0),
        "window_arity": u(2, 10),
        "window_larp": _pick(rng, 0.5, 0.0, lambda: u(0, 1)),
        "window_norm": _pick(rng, 0.6, 2.0, lambda: u(1, 3)),
        "window_smoothness": u(0, 2),
        "window_blend": _pick(rng, 0.4, 1.0, lambda: u(0, 1)),
        "window_sigwcell": lu(0.01, 4.0),
        "feature_norm": _pick(rng, 0.6, 2.0, lambda: u(1, 3)),
        "feature_correlation": u(0, 1),
        "feature_aniso": _pick(rng, 0.4, 0.0, lambda: u(0, 5)),
        "feature_min_kernels": jmin,
        "feature_max_kernels": jmin + int(rng.integers(0, 5)),
        "feature_sigcos": lu(0.2, 10.0),
        "feature_sigcosvar": u(0, 1),
        "feature_frequency": _pick(rng, 0.4, 0, lambda: int(rng.integers(1, 7))),
        "feature_phase": _pick(rng, 0.7, 0.0, lambda: u(0, 1)),
        "feature_thickness": u(0.05, 1.0),
        "feature_curvature": u(0, 1),
        "feature_orientation": _pick(rng, 0.5, 0.0, lambda: u(0, 0.5)),
        "threshold": 0.5,
    }
    return schema.validate(p, "<database sample>")


def presets() -> list:
    """(name, params) of the project's built-in presets, sorted by file name."""
    from .. import params_io, preset_paths
    folder = preset_paths.BUILTIN_DIR
    out = []
    if os.path.isdir(folder):
        for f in sorted(os.listdir(folder)):
            if f.endswith(".json"):
                out.append((f[:-5], params_io.read_preset(os.path.join(folder, f))))
    return out


def to_row(params: dict) -> np.ndarray:
    return np.array([float(params[n]) for n in schema.NAMES], dtype=np.float64)


def from_row(row) -> dict:
    p = {}
    for n, x in zip(schema.NAMES, row):
        p[n] = int(round(float(x))) if schema.BY_NAME[n].is_integer else float(x)
    return schema.validate(p, "<database entry>")


def level_masks(values: np.ndarray, levels=LEVELS):
    """Quantile masks of one render at each coverage (largest values white, NaN black)."""
    v = np.where(np.isnan(values), -np.inf, values).ravel()
    order = np.argsort(-v, kind="stable")
    for c in levels:
        m = np.zeros(v.size, dtype=bool)
        m[order[:int(np.floor(c * v.size + 0.5))]] = True
        yield m.reshape(values.shape)


def describe_render(values: np.ndarray, f_max: float) -> np.ndarray | None:
    """(len(LEVELS), SIZE) descriptors of one render, None if it is (nearly) constant."""
    finite = values[np.isfinite(values)]
    if finite.size < values.size // 2 or np.ptp(finite) <= 1e-7 * max(1.0, abs(finite).max()):
        return None
    return np.stack([descriptors.describe(m, f_max) for m in level_masks(values)])


def render_values(params: dict, size: int, shift=(10.0, 10.0), evaluator_cls=None):
    """float32 (size, size) PPTBF of ``params`` in the uv domain (row j = v index)."""
    from ..evaluator import domain_zoom
    from ..evaluators import NumpyEvaluator
    cls = evaluator_cls or NumpyEvaluator
    ev = cls(params, domain_zoom(params, size, "uv"), None, None, shift)
    try:
        with np.errstate(all="ignore"):
            return ev.grid(size, 0, size)[0]
    finally:
        ev.close()


def render_chunk(chunk_args):
    """Render and describe one chunk: ``(rows (k, 29), size)`` -> (k, L, D) float16, valid (k,)."""
    rows, size = chunk_args
    out = np.zeros((len(rows), len(LEVELS), descriptors.SIZE), dtype=np.float16)
    valid = np.zeros(len(rows), dtype=bool)
    for k, row in enumerate(rows):
        d = describe_render(render_values(from_row(row), size), size / 2)
        if d is not None:
            out[k], valid[k] = d.astype(np.float16), True
    return out, valid


def chunk_args(rows: np.ndarray, size: int) -> list:
    return [(rows[s:s + CHUNK], size) for s in range(0, len(rows), CHUNK)]


def entries(count: int, seed: int = 0):
    """(rows (n, 29) float64, names) of the presets followed by ``count`` samples."""
    rng = np.random.default_rng(seed)
    named = presets()
    rows = [to_row(p) for _, p in named] + [to_row(sample(i, rng)) for i in range(count)]
    names = [n for n, _ in named] + [""] * count
    return np.array(rows), names


def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, a in arrays.items():
            b = io.BytesIO()
            np.lib.format.write_array(b, np.ascontiguousarray(a), allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            zf.writestr(info, b.getvalue())
    return buf.getvalue()


def build(count: int, out, seed: int = 0, size: int = DEFAULT_SIZE, map_fn=None,
          progress=None) -> dict:
    """Render ``count`` samples (+ the presets) and write the database to ``out`` atomically.

    ``map_fn(func, args_list)``: results in order (default ``map``); ``progress(done, total)``
    is called as chunk results arrive (in order). Returns a summary dict.
    """
    if count < 0 or size < 16:
        raise ParamError(f"count {count} / size {size}: need count >= 0 and size >= 16",
                         file="--count")
    rows, names = entries(count, seed)
    jobs = chunk_args(rows, size)
    descs, valid = [], []
    done = 0
    for d, v in (map_fn or map)(render_chunk, jobs):
        descs.append(d)
        valid.append(v)
        done += len(v)
        if progress:
            progress(done, len(rows))
    meta = {"format": FORMAT, "version": VERSION, "seed": int(seed), "count": int(count),
            "size": int(size), "levels": list(LEVELS), "names": list(schema.NAMES),
            "presets": names[:len(names) - count], "radial_bins": descriptors.RADIAL_BINS,
            "angular_bins": descriptors.ANGULAR_BINS}
    arrays = {"params": rows, "descriptors": np.concatenate(descs) if descs else
              np.zeros((0, len(LEVELS), descriptors.SIZE), np.float16),
              "valid": np.concatenate(valid) if valid else np.zeros(0, bool),
              "meta": np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8)}
    data = _npz_bytes(arrays)
    path = os.fspath(out)
    with atomic_target(path) as tmp:
        with open(tmp, "xb") as f:
            f.write(data)
    return {"entries": len(rows), "valid": int(arrays["valid"].sum()), "bytes": len(data),
            "path": path}


class Database:
    """A loaded database: params rows, descriptors (n, L, D) float32, meta dict."""

    def __init__(self, params, desc, meta, names, path="<database>"):
        self.params = params
        self.desc = desc
        self.meta = meta
        self.names = names            # preset name per entry, "" for the sampled ones
        self.path = path
        self.size = int(meta["size"])
        self.levels = np.array(meta["levels"], dtype=np.float64)

    def __len__(self):
        return len(self.params)

    def at_coverage(self, c: float) -> np.ndarray:
        """(n, D) descriptors interpolated to coverage ``c`` between the stored levels."""
        lv = self.levels
        k = int(np.clip(np.searchsorted(lv, c) - 1, 0, len(lv) - 2))
        t = float(np.clip((c - lv[k]) / (lv[k + 1] - lv[k]), 0.0, 1.0))
        d = (1 - t) * self.desc[:, k] + t * self.desc[:, k + 1]
        d[:, -1] = c
        return d

    def entry(self, k: int) -> dict:
        return from_row(self.params[k])

    def discrete(self, k: int) -> tuple:
        return tuple(int(round(self.params[k][schema.NAMES.index(n)])) for n in DISCRETE)


def load(path=None) -> Database:
    """Load a database file (default: the shipped one); ``ParamError`` if unusable."""
    path = os.fspath(path or default_path())
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(bytes(z["meta"]).decode())
            if meta.get("format") != FORMAT or meta.get("version") != VERSION:
                raise ValueError("not a PPTBF fit database of this version")
            if list(meta["names"]) != list(schema.NAMES):
                raise ValueError("its parameter names differ from the schema's")
            valid = z["valid"]
            params = z["params"][valid]
            desc = z["descriptors"][valid].astype(np.float32)
            names = list(meta["presets"]) + [""] * int(meta["count"])
            if len(names) != len(valid):
                raise ValueError("its entry count does not match its header")
            names = [n for n, ok in zip(names, valid) if ok]
    except FileNotFoundError:
        raise ParamError("the fit database does not exist (build it with 'python -m addon "
                         "database')", file=path) from None
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as ex:
        raise ParamError(f"cannot read the fit database ({ex})", file=path) from None
    if len(params) == 0:
        raise ParamError("the fit database has no entries", file=path)
    return Database(params, desc, meta, names, path)
