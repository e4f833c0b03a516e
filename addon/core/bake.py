# SPDX-License-Identifier: GPL-3.0-or-later
"""The bake engine: PPTBF maps to image files, in bounded memory (no bpy).

``bake(params, size, outputs, out_dir, ...) -> BakeResult`` evaluates the PPTBF over
the UV square in bands of full rows ("rows of tiles"), streams every output to its
own single-channel image file, and renames all files into place only when every
output succeeded (see ``docs/baking.md``).

Outputs (``parse_outputs``)
---------------------------
``pptbf``          the raw value (float formats); integer formats store value / max
                   (the max is in the file's ``PPTBF:scale`` attribute)
``random``         the per-cell random value in [0, 1] (spec §6.6)
``equalized``      E(x): the fraction of the image's values strictly below x, in [0, 1)
                   (the empirical CDF; ties share a value; as the node's Equalized output)
``mask``           binary mask, white fraction = the params' threshold (coverage)
``mask@C``         ... at coverage C in [0, 1]; file label ``mask_030`` for 0.3
``mask_aa[@C]``    anti-aliased mask: 2x2 (or 4x4) supersamples per pixel thresholded
                   at the value of the full-resolution mask and averaged

Distribution-dependent outputs (masks, equalized, mask_aa, pptbf in integer
formats) need the whole image first: pass A evaluates and keeps the raw values in
a scratch file next to the outputs plus a 2^24-bin histogram of their float32 bit
patterns; pass B refines the threshold bins to the exact float32 value; pass D
reads the scratch band by band and writes those outputs. The masks are bitwise the
masks of ``threshold.binary_quantile`` on the whole image (same ties rule).
"""
from __future__ import annotations

import math
import os
import secrets
import string
import time
from dataclasses import dataclass, field

import numpy as np

from . import atomic, periodic
from .errors import OutputError

F32 = np.float32

__all__ = ["bake", "BakeResult", "BakeError", "BakeCancelled", "Output", "parse_outputs",
           "check_template", "OUTPUT_KINDS", "FORMATS", "TEMPLATE_FIELDS", "MAX_SIZE",
           "DEFAULT_TEMPLATE", "output_files"]

OUTPUT_KINDS = ("pptbf", "equalized", "mask", "mask_aa", "random")
# format -> (depths, default depth, extension)
FORMATS = {
    "exr": (("half", "float"), "float", ".exr"),
    "png": ((8, 16), 8, ".png"),
    "tif": ((8, 16, "float"), 16, ".tif"),
}
_FORMAT_ALIASES = {"tiff": "tif", "openexr": "exr"}
TEMPLATE_FIELDS = ("name", "output", "size")
DEFAULT_TEMPLATE = "{name}_{output}"
MAX_SIZE = 16384
TILE_PIXELS = 1 << 18          # pixels per band (rows of tiles) by default
AA_SAMPLES = (2, 4)            # supersamples per axis for mask_aa
COLOR_SPACE = "Non-Color"      # oiio:ColorSpace written into every file
EXR_INTEROP_ID = "data"        # OpenEXR colorInteropID: Blender 5 loads such files as Non-Color
_HIST_BITS = 24                # histogram of the top 24 bits of the sortable float32 key


class BakeError(ValueError):
    """A bad bake request (outputs, template, format/depth, size, backend): one line."""

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


class BakeCancelled(Exception):
    """Raised by ``bake`` when ``cancel()`` returned True; no file was left behind."""


# ------------------------------------------------------------------------------ outputs

@dataclass(frozen=True)
class Output:
    kind: str                   # one of OUTPUT_KINDS
    coverage: float | None = None   # masks: target white fraction (None: the params' threshold)
    text: str = ""              # as written by the user

    @property
    def label(self) -> str:
        """The output's part of the file name: ``mask``, ``mask_030``, ``mask_aa_0125``."""
        if self.coverage is None:
            return self.kind
        return f"{self.kind}_{coverage_label(self.coverage)}"

    @property
    def is_mask(self) -> bool:
        return self.kind in ("mask", "mask_aa")


def coverage_label(c: float) -> str:
    """0.3 -> '030', 0.125 -> '0125', 1 -> '100', 0.05 -> '005' (4 decimals at most)."""
    s = f"{float(c):.4f}"
    whole, dec = s.split(".")
    dec = dec.rstrip("0")
    dec = dec + "0" * (2 - len(dec)) if len(dec) < 2 else dec
    return whole + dec


def _parse_coverage(text: str, spec: str) -> float:
    try:
        c = float(text)
    except ValueError:
        raise BakeError(f"output '{spec}': coverage '{text}' is not a number "
                        f"(write e.g. mask@0.3)") from None
    if not (0.0 <= c <= 1.0):     # rejects NaN too
        raise BakeError(f"output '{spec}': coverage {text} outside [0, 1]")
    return float(F32(c))


def parse_outputs(outputs) -> list:
    """``"mask,mask@0.3,random"`` or a list of such names -> list of ``Output``.

    Raises ``BakeError`` for unknown names, bad coverages and duplicates.
    """
    if isinstance(outputs, str):
        items = [s.strip() for s in outputs.split(",")]
    else:
        try:
            items = [str(s).strip() for s in outputs]
        except TypeError:
            raise BakeError(f"outputs must be a list of names, got {outputs!r}") from None
    items = [s for s in items if s]
    if not items:
        raise BakeError(f"no outputs given (choose from {', '.join(OUTPUT_KINDS)}; masks take "
                        f"an optional coverage: mask@0.3)")
    out, seen = [], {}
    for spec in items:
        kind, at, cov = spec.partition("@")
        kind = kind.strip().lower()
        if kind not in OUTPUT_KINDS:
            raise BakeError(f"unknown output '{spec}' (choose from {', '.join(OUTPUT_KINDS)}; "
                            f"masks take an optional coverage: mask@0.3)")
        coverage = None
        if at:
            if kind not in ("mask", "mask_aa"):
                raise BakeError(f"output '{spec}': only mask and mask_aa take a coverage")
            coverage = _parse_coverage(cov.strip(), spec)
        o = Output(kind, coverage, spec)
        if o.label in seen:
            raise BakeError(f"outputs '{seen[o.label]}' and '{spec}' give the same file label "
                            f"'{o.label}'")
        seen[o.label] = spec
        out.append(o)
    return out


# ----------------------------------------------------------------------- format, template

def _format(fmt, depth):
    f = str(fmt).strip().lower().lstrip(".")
    f = _FORMAT_ALIASES.get(f, f)
    if f not in FORMATS:
        raise BakeError(f"unknown format '{fmt}' (choose from {', '.join(FORMATS)})")
    depths, default, ext = FORMATS[f]
    if depth is None or depth == "":
        return f, default, ext
    d = str(depth).strip().lower()
    d = {"32": "float", "f": "float", "float32": "float", "h": "half", "float16": "half"}.get(d, d)
    if d.isdigit():
        d = int(d)
    if d not in depths:
        raise BakeError(f"format {f} has no depth '{depth}' (choose from "
                        f"{', '.join(str(x) for x in depths)})")
    return f, d, ext


def check_template(template: str) -> None:
    """Raise ``BakeError`` (naming the template) unless it is a usable file-name template."""
    if not isinstance(template, str) or not template.strip():
        raise BakeError(f"template {template!r} is empty")
    for sep in {"/", "\\", os.sep, os.altsep} - {None}:
        if sep in template:
            raise BakeError(f"template '{template}' contains a path separator '{sep}' "
                            f"(it names files inside the output folder)")
    if "\0" in template:
        raise BakeError(f"template {template!r} contains a NUL character")
    try:
        parsed = list(string.Formatter().parse(template))
    except ValueError as ex:
        raise BakeError(f"template '{template}': {ex}") from None
    for _, fld, spec, conv in parsed:
        if fld is None:
            continue
        if fld not in TEMPLATE_FIELDS:
            what = "a positional field '{}'" if fld == "" else f"unknown field '{{{fld}}}'"
            raise BakeError(f"template '{template}': {what} (use "
                            f"{', '.join('{' + f + '}' for f in TEMPLATE_FIELDS)})")
    try:
        template.format(name="x", output="mask", size=1)
    except (ValueError, KeyError, IndexError) as ex:
        raise BakeError(f"template '{template}': {ex}") from None


def _file_name(template, name, label, size, ext) -> str:
    try:
        stem = template.format(name=name, output=label, size=size)
    except (ValueError, KeyError, IndexError) as ex:
        raise BakeError(f"template '{template}': {ex}") from None
    bad = [s for s in {"/", "\\", os.sep, os.altsep} - {None} if s in stem]
    if bad:
        raise BakeError(f"template '{template}' gives '{stem}' with a path separator "
                        f"(from the name '{name}')")
    if not stem.strip() or stem in (".", ".."):
        raise BakeError(f"template '{template}' gives an empty file name for output '{label}'")
    return stem + ext


def output_files(out_dir, outputs, name, size, fmt="exr", template=DEFAULT_TEMPLATE) -> dict:
    """label -> final path of each output (validating the template and uniqueness)."""
    check_template(template)
    _, _, ext = _format(fmt, None)
    files, seen = {}, {}
    for o in outputs:
        fn = _file_name(template, name, o.label, size, ext)
        if fn in seen:
            raise BakeError(f"template '{template}' gives the same file '{fn}' for outputs "
                            f"'{seen[fn]}' and '{o.label}' (put {{output}} in it)")
        seen[fn] = o.label
        files[o.label] = os.path.join(os.fspath(out_dir), fn)
    return files


def _check_folder(out_dir) -> str:
    folder = os.fspath(out_dir)
    if not folder:
        raise OutputError("cannot write to output folder '': empty path", folder)
    if not os.path.exists(folder):
        raise OutputError(f"cannot write to output folder '{folder}': it does not exist", folder)
    if not os.path.isdir(folder):
        raise OutputError(f"cannot write to output folder '{folder}': it is not a folder", folder)
    probe = os.path.join(folder, f".pptbf-probe-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        fd = os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600)
        os.close(fd)
        os.remove(probe)
    except OSError as ex:
        raise OutputError(f"cannot write to output folder '{folder}': "
                          f"{ex.strerror or ex}", folder, ex.errno) from None
    return folder


# ------------------------------------------------------------------------------- result

@dataclass
class BakeResult:
    files: dict                  # label -> final path, in output order
    size: int
    format: str
    depth: object
    seamless: bool
    backend: str
    zoom: float                  # the zoom evaluated at (snapped when seamless)
    moved: dict = field(default_factory=dict)    # seamless: {param: (old, new)}
    period: object = None        # periodic.Period of a seamless bake
    stats: dict = field(default_factory=dict)    # label -> {...} (white fraction, threshold)
    seconds: float = 0.0
    params: dict = field(default_factory=dict)   # the parameters baked (snapped when seamless)


# ------------------------------------------------------------------------------ backends

class _NumpyBackend:
    name = "numpy"
    tiled = True

    def __init__(self, params, zoom, tables, period):
        from . import evaluator
        from .kernel_params import to_kernel
        self._eval = evaluator.evaluate
        self._kp = to_kernel(params)
        self._zoom = zoom
        self._tables = tables
        self._period = period

    def evaluate(self, u, v):
        return self._eval(self._kp, u, v, self._zoom, self._tables, period=self._period)


class _PointBackend(_NumpyBackend):
    """An object with ``evaluate(params, u, v, zoom, tables=None, period=None)``."""

    def __init__(self, obj, params, zoom, tables, period):
        self.name = getattr(obj, "name", type(obj).__name__)
        self._eval = obj.evaluate
        self._kp = params
        self._zoom = zoom
        self._tables = tables
        self._period = period

    def evaluate(self, u, v):
        kw = {"period": self._period} if self._period is not None else {}
        return self._eval(self._kp, u, v, self._zoom, tables=self._tables, **kw)


class _ImageBackend:
    """A full-image ``render(params, size, domain=..., tables=...)`` (OSL, GLSL): not tiled."""

    tiled = False

    def __init__(self, fn, name):
        self.fn = fn
        self.name = name


def _backend(backend, params, zoom, tables, period, size, domain, need_points):
    if backend is None or (isinstance(backend, str) and backend.strip().lower() == "numpy"):
        return _NumpyBackend(params, zoom, tables, period)
    if isinstance(backend, str):
        raise BakeError(f"backend '{backend}' is not available to the bake engine (numpy is "
                        f"built in; pass another backend's render function)")
    if hasattr(backend, "evaluate"):
        return _PointBackend(backend, params, zoom, tables, period)
    if callable(backend):
        name = getattr(backend, "backend_name", None) or getattr(backend, "__name__", "render")
        if period is not None:
            raise BakeError(f"backend '{name}' cannot bake seamless maps (the periodic mode is "
                            f"only in the numpy evaluator)")
        if need_points:
            raise BakeError(f"backend '{name}' cannot bake mask_aa (it needs supersamples at "
                            f"arbitrary points: use the numpy backend)")
        return _ImageBackend(backend, name)
    raise BakeError(f"backend {backend!r} is neither 'numpy' nor a render function")


# ------------------------------------------------------------------------- float32 keys

def _keys(v):
    """Order-preserving uint32 keys of float32 values (-0 and +0 share one key)."""
    v = np.asarray(v, dtype=F32) + F32(0.0)
    b = v.view(np.uint32)
    neg = (b >> np.uint32(31)).astype(bool)
    return np.where(neg, ~b, b | np.uint32(0x80000000))


def _key_value(key: int) -> np.float32:
    key = np.uint32(key)
    bits = key ^ np.uint32(0x80000000) if key & np.uint32(0x80000000) else ~key
    return np.array([bits], np.uint32).view(F32)[0]


class _Distribution:
    """Histogram of the top 24 key bits over the whole image, with per-bin low-bit extremes."""

    def __init__(self, equalize: bool):
        nb = 1 << _HIST_BITS
        self.count = np.zeros(nb, np.uint32)
        self.lo_min = np.full(nb, 255, np.uint8) if equalize else None
        self.lo_max = np.zeros(nb, np.uint8) if equalize else None
        self.n = 0
        self.n_valid = 0
        self.vmax = -math.inf

    def add(self, band):
        v = band.ravel()
        self.n += v.size
        ok = ~np.isnan(v)
        v = v[ok]
        self.n_valid += v.size
        if not v.size:
            return
        fin = v[np.isfinite(v)]
        if fin.size:
            self.vmax = max(self.vmax, float(fin.max()))
        k = np.sort(_keys(v))
        hi = k >> np.uint32(32 - _HIST_BITS)
        starts = np.concatenate(([0], np.flatnonzero(np.diff(hi)) + 1))
        ends = np.concatenate((starts[1:], [k.size]))
        bins = hi[starts]
        self.count[bins] += (ends - starts).astype(np.uint32)
        if self.lo_min is not None:
            lo = (k & np.uint32(0xFF)).astype(np.uint8)
            self.lo_min[bins] = np.minimum(self.lo_min[bins], lo[starts])
            self.lo_max[bins] = np.maximum(self.lo_max[bins], lo[ends - 1])

    def kth_largest_bin(self, k: int):
        """(bin, count of values in higher bins) holding the k-th largest value (k >= 1)."""
        nz = np.flatnonzero(self.count)[::-1]
        cum = np.cumsum(self.count[nz].astype(np.int64))
        i = int(np.searchsorted(cum, k))
        b = int(nz[i])
        return b, int(cum[i] - self.count[b])

    def equalizer(self):
        """The per-bin tables of ``equalize``: exclusive cumulative counts (uint32)."""
        below = np.cumsum(self.count, dtype=np.uint32)
        below -= self.count
        return below

    def rank_error_bound(self) -> float:
        """Largest error of ``equalize``: only bins holding more than one distinct value err."""
        if self.lo_min is None or self.n_valid < 1:
            return 0.0
        mixed = (self.count > 1) & (self.lo_max > self.lo_min)
        if not mixed.any():
            return 0.0
        return float(self.count[mixed].max() - 1) / self.n_valid

    def equalize(self, band, below):
        """E(x) = fraction of the image's (non-NaN) values strictly smaller than x; NaN -> 0.

        The definition of the Blender node's Equalized output (``equalize.py``): ties
        share one value, a background of zeros stays 0. Exact for every histogram bin
        holding one distinct value; within a bin of several distinct values (relative
        spread < 2^-15) the count is interpolated linearly between the bin's extremes.
        """
        v = band.ravel()
        out = np.zeros(v.size, np.float64)
        ok = ~np.isnan(v)
        if self.n_valid < 1 or not ok.any():
            return out.reshape(band.shape).astype(F32)
        k = _keys(v[ok])
        hi = (k >> np.uint32(32 - _HIST_BITS)).astype(np.intp)
        lo = (k & np.uint32(0xFF)).astype(np.float64)
        cnt = self.count[hi].astype(np.float64)
        lmin = self.lo_min[hi].astype(np.float64)
        lmax = self.lo_max[hi].astype(np.float64)
        span = lmax - lmin
        with np.errstate(invalid="ignore", divide="ignore"):
            within = np.where(span > 0, (cnt - 1.0) * (lo - lmin) / span, 0.0)
        out[ok] = (below[hi].astype(np.float64) + within) / float(self.n_valid)
        return np.clip(out, 0.0, 1.0).reshape(band.shape).astype(F32)


@dataclass
class _Threshold:
    coverage: float
    k: int                      # white pixel count (binary_quantile's round(c n), capped)
    bin: int = -1
    above: int = 0              # values in higher bins
    key: int = 0
    value: float = math.inf     # the k-th largest value (+inf: no white pixel)
    need_ties: int = 0          # white pixels among those equal to value
    band_ties: list = field(default_factory=list)   # ties per band, file order
    all_ties_white: bool = True

    def prepare_bands(self):
        # ties in the bands *below* each band in the image (smaller j = later in file order)
        t = np.asarray(self.band_ties, dtype=np.int64)
        self.ties_after = np.concatenate((np.cumsum(t[::-1])[::-1][1:], [0])) if t.size else t


def _mask_band(v, thr: _Threshold, band_index: int):
    """uint8 0/1 of a band (file order rows) exactly as binary_quantile on the whole image."""
    if thr.k == 0:
        return np.zeros(v.shape, np.uint8)
    t = F32(thr.value)
    white = v > t
    tie = v == t
    if thr.all_ties_white:
        white |= tie
    elif tie.any():
        # ties go white in buffer order n = j N + i: rows of smaller j first (= bottom of the band)
        tj = tie[::-1].ravel()
        rank = thr.ties_after[band_index] + np.cumsum(tj) - 1
        wj = (tj & (rank < thr.need_ties)).reshape(tie.shape)[::-1]
        white |= wj
    return white.astype(np.uint8)


# ------------------------------------------------------------------------------ writing

class _Writer:
    """One single-channel image written band by band (top row first) to a temp file."""

    def __init__(self, final, size, fmt, depth, attrs):
        from .image_io import _oiio
        oiio = _oiio()
        self.final = final
        self.tmp = atomic.temp_name_for(final)
        self.size = size
        self.fmt, self.depth = fmt, depth
        self.out = None
        td = {8: oiio.UINT8, 16: oiio.UINT16, "half": oiio.HALF, "float": oiio.FLOAT}[depth]
        spec = oiio.ImageSpec(size, size, 1, td)
        spec.channelnames = ("Y",)
        spec.attribute("oiio:ColorSpace", COLOR_SPACE)
        if fmt == "exr":
            spec.attribute("colorInteropID", EXR_INTEROP_ID)
            spec.attribute("compression", "zip")
        elif fmt == "tif":
            spec.attribute("compression", "zip")
        spec.attribute("Software", "pptbf bake")
        desc = ", ".join(f"{k.split(':', 1)[-1]} {v}" for k, v in attrs.items())
        spec.attribute("ImageDescription", f"PPTBF bake ({desc}); non-colour data ({COLOR_SPACE})")
        for k, v in attrs.items():
            # PNG text chunks hold strings only
            spec.attribute(k, str(v) if fmt == "png" else v)
        out = oiio.ImageOutput.create(self.tmp)
        if out is None:
            raise OutputError(f"cannot write '{final}': {oiio.geterror() or 'no writer'}", final)
        if not out.open(self.tmp, spec):
            msg = out.geterror() or oiio.geterror() or "cannot open"
            _remove(self.tmp)
            raise OutputError(f"cannot write '{final}': {msg.replace(self.tmp, final)}", final)
        self.out = out

    def _convert(self, values, kind):
        if self.depth in ("half", "float"):
            return np.ascontiguousarray(values, dtype=F32)
        top = 255 if self.depth == 8 else 65535
        dt = np.uint8 if self.depth == 8 else np.uint16
        if kind == "binary":
            return (values.astype(dt) * dt(top))
        f = np.asarray(values, dtype=np.float64)
        f = np.where(np.isnan(f), 0.0, np.clip(f, 0.0, 1.0))
        return np.rint(f * top).astype(dt)

    def write(self, row0: int, values, kind="float"):
        pix = np.ascontiguousarray(self._convert(values, kind)[..., None])
        if not self.out.write_scanlines(row0, row0 + pix.shape[0], 0, pix):
            msg = self.out.geterror() or "write failed"
            raise OutputError(f"cannot write '{self.final}': {msg.replace(self.tmp, self.final)}",
                              self.final)

    def close(self):
        if self.out is None:
            return
        out, self.out = self.out, None
        if not out.close():
            msg = out.geterror() or "close failed"
            raise OutputError(f"cannot write '{self.final}': {msg.replace(self.tmp, self.final)}",
                              self.final)

    def abort(self):
        try:
            if self.out is not None:
                self.out.close()
        except Exception:   # noqa: BLE001 - already failing
            pass
        self.out = None
        _remove(self.tmp)


def _remove(path):
    try:
        os.remove(path)
    except OSError:
        pass


class _Scratch:
    """Raw float32 values of the whole image, file order, in a hidden file of out_dir."""

    def __init__(self, folder, size):
        self.path = os.path.join(folder, f".pptbf-bake-{os.getpid()}-{secrets.token_hex(4)}.scratch")
        self.size = size
        self.fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_RDWR, 0o600)

    def write(self, row0, band):
        data = np.ascontiguousarray(band, dtype=F32).tobytes()
        off = row0 * self.size * 4
        while data:
            n = os.pwrite(self.fd, data, off)
            data, off = data[n:], off + n

    def read(self, row0, row1):
        n = (row1 - row0) * self.size * 4
        buf = bytearray()
        off = row0 * self.size * 4
        while len(buf) < n:
            chunk = os.pread(self.fd, n - len(buf), off + len(buf))
            if not chunk:
                raise OSError(f"scratch file {self.path} is short")
            buf += chunk
        return np.frombuffer(bytes(buf), F32).reshape(row1 - row0, self.size)

    def rows(self, rows):
        """Rows by index (any order, repeats allowed)."""
        rows = np.asarray(rows)
        lo, hi = int(rows.min()), int(rows.max()) + 1
        block = self.read(lo, hi)
        return block[rows - lo]

    def close(self):
        try:
            os.close(self.fd)
        except OSError:
            pass
        _remove(self.path)


# ---------------------------------------------------------------------------------- bake

class _Progress:
    def __init__(self, fn, cancel, weights):
        self.fn, self.cancel = fn, cancel
        total = float(sum(weights.values())) or 1.0
        self.spans, acc = {}, 0.0
        for k, w in weights.items():
            self.spans[k] = (acc / total, (acc + w) / total)
            acc += w
        self.last = 0.0

    def check(self):
        if self.cancel is not None and self.cancel():
            raise BakeCancelled("bake cancelled")

    def __call__(self, phase, frac, message):
        a, b = self.spans[phase]
        f = min(max(a + (b - a) * frac, self.last), 1.0)
        self.last = f
        if self.fn is not None:
            self.fn(f, message)


def _band_rows(size, tile_rows):
    if tile_rows is None:
        tile_rows = max(1, TILE_PIXELS // size)
    tile_rows = int(tile_rows)
    if tile_rows < 1:
        raise BakeError(f"tile_rows must be >= 1, got {tile_rows}")
    return [(r, min(r + tile_rows, size)) for r in range(0, size, tile_rows)]


def _grid(size, r0, r1):
    """(u, v) float32 of file rows r0..r1-1 (row r <-> j = size - 1 - r), as evaluator.pixel_grid."""
    t = np.arange(size, dtype=F32) / F32(size)
    j = (size - 1 - np.arange(r0, r1)).astype(F32) / F32(size)
    return np.broadcast_to(t[None, :], (r1 - r0, size)), np.broadcast_to(j[:, None], (r1 - r0, size))


def bake(params, size, outputs, out_dir, template=DEFAULT_TEMPLATE, fmt="exr", depth=None,
         seamless=False, backend="numpy", tables=None, progress=None, cancel=None, *,
         name="pptbf", domain="uv", tile_rows=None, aa_samples=2) -> BakeResult:
    """Bake ``outputs`` of ``params`` at ``size`` x ``size`` into ``out_dir``.

    ``outputs``: list or comma-separated names (see the module doc); ``template``: file
    name without extension, fields ``{name}``, ``{output}``, ``{size}``; ``fmt``: exr |
    png | tif; ``depth``: exr half|float (float), png 8|16 (8), tif 8|16|float (16);
    ``seamless``: snap the parameters to the nearest periodic ones and evaluate in the
    periodic mode (``BakeResult.moved`` says what moved); ``backend``: "numpy", or a
    full-image ``render(params, size, domain=, tables=)`` function (OSL, GLSL; no
    tiling, no seamless, no mask_aa); ``progress(fraction, message)``; ``cancel()``
    returning True stops the bake with ``BakeCancelled``. ``tile_rows``: rows per band
    (default 2^18 pixels per band); ``aa_samples``: mask_aa supersamples per axis (2, 4).

    Every file goes to a temporary name in ``out_dir``; all are renamed into place
    when every output succeeded; on failure or cancel no file is left behind.
    """
    from . import evaluator
    from .schema import validate
    from .tables import project_tables

    t_start = time.perf_counter()
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)):
        raise BakeError(f"size must be an integer, got {size!r}")
    size = int(size)
    if not 1 <= size <= MAX_SIZE:
        raise BakeError(f"size {size} outside [1, {MAX_SIZE}]")
    outs = parse_outputs(outputs)
    fmt, depth, _ = _format(fmt, depth)
    if aa_samples not in AA_SAMPLES:
        raise BakeError(f"aa_samples must be one of {AA_SAMPLES}, got {aa_samples!r}")
    if domain not in ("uv", "paper"):
        raise BakeError(f"unknown domain '{domain}' (expected uv or paper)")
    params = validate(params)
    files = output_files(out_dir, outs, name, size, fmt, template)
    folder = _check_folder(out_dir)
    for path in files.values():
        if os.path.isdir(path):
            raise OutputError(f"cannot write '{path}': it is a folder", path)
    bands = _band_rows(size, tile_rows)
    tables = project_tables() if tables is None else tables

    zoom = evaluator.domain_zoom(params, size, domain)
    moved, period = {}, None
    if seamless:
        params, zoom, moved = periodic.snap_seamless(params, zoom)
        if "zoom" in moved:
            R = params["resolution"]
            base = 400.0 if domain == "uv" else float(size)
            moved["resolution"] = (float(R), base / float(zoom))
        period = periodic.uv_period(params, zoom)
    need_aa = any(o.kind == "mask_aa" for o in outs)
    be = _backend(backend, params, zoom, tables, period, size, domain, need_aa)

    default_cov = float(params["threshold"])
    coverages = sorted({default_cov if o.coverage is None else o.coverage
                        for o in outs if o.is_mask})
    integer = depth in (8, 16)
    streamed = [o for o in outs if o.kind == "random" or (o.kind == "pptbf" and not integer)]
    deferred = [o for o in outs if o not in streamed]
    need_dist = bool(deferred)
    equalize = any(o.kind == "equalized" for o in outs)

    prog = _Progress(progress, cancel, {"A": 1.0, "B": 0.03 if need_dist else 0.0,
                                        "D": (0.05 + (0.6 if need_aa else 0.0)) if need_dist else 0.0})
    writers, scratch = {}, None
    result = BakeResult(files=dict(files), size=size, format=fmt, depth=depth, seamless=bool(seamless),
                        backend=be.name, zoom=float(zoom), moved=moved, period=period, params=params)
    committed = False
    try:
        prog.check()
        base_attrs = {"PPTBF:size": size, "PPTBF:seamless": int(bool(seamless)),
                      "PPTBF:zoom": float(zoom)}

        def open_writer(o, extra=None):
            attrs = dict(base_attrs, **{"PPTBF:output": o.label})
            if extra:
                attrs.update(extra)
            writers[o.label] = _Writer(files[o.label], size, fmt, depth, attrs)

        for o in streamed:
            open_writer(o)
        dist = _Distribution(equalize) if need_dist else None
        if need_dist:
            scratch = _Scratch(folder, size)

        # --- pass A: evaluate -----------------------------------------------------------
        full = None
        if not be.tiled:
            prog("A", 0.0, f"rendering {size}x{size} ({be.name})")
            res = be.fn(params, size, domain=domain, tables=tables)
            full = {k: np.asarray(res[k], dtype=F32) for k in ("pptbf", "random")}
            if full["pptbf"].shape != (size, size) or full["random"].shape != (size, size):
                raise RuntimeError(f"backend '{be.name}' returned shapes {full['pptbf'].shape}, "
                                   f"{full['random'].shape}; expected {(size, size)}")
        for bi, (r0, r1) in enumerate(bands):
            prog.check()
            prog("A", r0 / size, f"evaluating rows {r0}-{r1 - 1} of {size}")
            if full is None:
                u, v = _grid(size, r0, r1)
                val, rnd = be.evaluate(u, v)
                val = np.asarray(val, dtype=F32).reshape(r1 - r0, size)
                rnd = np.asarray(rnd, dtype=F32).reshape(r1 - r0, size)
            else:
                jr = size - 1 - np.arange(r0, r1)
                val, rnd = full["pptbf"][jr], full["random"][jr]
            for o in streamed:
                writers[o.label].write(r0, val if o.kind == "pptbf" else rnd)
            if need_dist:
                scratch.write(r0, val)
                dist.add(val)
        full = None
        prog("A", 1.0, "evaluated")

        if need_dist:
            # --- thresholds (exact float32 k-th largest) and pass B -------------------------
            thr = {}
            for c in coverages:
                k = min(int(math.floor(c * dist.n + 0.5)), dist.n_valid)
                t = _Threshold(c, k)
                if k > 0:
                    t.bin, t.above = dist.kth_largest_bin(k)
                thr[c] = t
            targets = sorted({t.bin for t in thr.values() if t.k > 0})
            sub = {b: np.zeros(256, np.int64) for b in targets}
            sub_band = {b: [] for b in targets}
            if targets:
                for bi, (r0, r1) in enumerate(bands):
                    prog.check()
                    prog("B", r0 / size, "thresholds")
                    val = scratch.read(r0, r1).ravel()
                    val = val[~np.isnan(val)]
                    key = _keys(val)
                    hi = key >> np.uint32(32 - _HIST_BITS)
                    for b in targets:
                        lo = (key[hi == b] & np.uint32(0xFF)).astype(np.intp)
                        h = np.bincount(lo, minlength=256)
                        sub[b] += h
                        sub_band[b].append(h)
            for t in thr.values():
                if t.k == 0:
                    continue
                h = sub[t.bin]
                cum = np.cumsum(h[::-1])        # counts of lo >= 255, >= 254, ...
                i = int(np.searchsorted(cum, t.k - t.above))
                lo_t = 255 - i
                t.key = (t.bin << 8) | lo_t
                t.value = float(_key_value(t.key))
                greater = t.above + int(h[lo_t + 1:].sum())
                t.need_ties = t.k - greater
                t.band_ties = [int(hb[lo_t]) for hb in sub_band[t.bin]]
                t.all_ties_white = t.need_ties >= int(h[lo_t])
                t.prepare_bands()
            prog("B", 1.0, "thresholds")

            # --- pass D: distribution outputs -------------------------------------------------
            for o in deferred:
                extra = {}
                if o.is_mask:
                    t = thr[default_cov if o.coverage is None else o.coverage]
                    extra = {"PPTBF:coverage": float(t.coverage), "PPTBF:threshold": float(t.value)}
                    if o.kind == "mask_aa":
                        extra["PPTBF:aa_samples"] = int(aa_samples)
                if o.kind == "pptbf":
                    scale = dist.vmax if dist.vmax > 0 and math.isfinite(dist.vmax) else 1.0
                    extra = {"PPTBF:scale": float(scale)}
                open_writer(o, extra)
            below = dist.equalizer() if equalize else None
            white = {o.label: 0 for o in deferred if o.is_mask}
            aa_sum = {o.label: 0.0 for o in deferred if o.kind == "mask_aa"}
            aa_cov = sorted({(default_cov if o.coverage is None else o.coverage)
                             for o in deferred if o.kind == "mask_aa"})
            n_super = 0
            for bi, (r0, r1) in enumerate(bands):
                prog.check()
                prog("D", r0 / size, f"writing rows {r0}-{r1 - 1} of {size}")
                val = scratch.read(r0, r1)
                masks = {c: _mask_band(val, thr[c], bi) for c in coverages
                         if any((o.is_mask and (default_cov if o.coverage is None else o.coverage) == c)
                                for o in deferred)}
                aa = {}
                if aa_cov:
                    aa, ns = _aa_band(be, scratch, val, r0, r1, size, {c: thr[c] for c in aa_cov},
                                      masks, aa_samples, seamless)
                    n_super += ns
                for o in deferred:
                    w = writers[o.label]
                    if o.kind == "pptbf":
                        scale = dist.vmax if dist.vmax > 0 and math.isfinite(dist.vmax) else 1.0
                        w.write(r0, val.astype(np.float64) / scale)
                    elif o.kind == "equalized":
                        w.write(r0, dist.equalize(val, below))
                    elif o.kind == "mask":
                        m = masks[default_cov if o.coverage is None else o.coverage]
                        white[o.label] += int(m.sum())
                        w.write(r0, m, "binary")
                    elif o.kind == "mask_aa":
                        a = aa[default_cov if o.coverage is None else o.coverage]
                        aa_sum[o.label] += float(a.sum(dtype=np.float64))
                        w.write(r0, a)
            prog("D", 1.0, "written")
            n = float(size * size)
            for o in deferred:
                if o.is_mask:
                    t = thr[default_cov if o.coverage is None else o.coverage]
                    s = {"coverage": t.coverage, "threshold": t.value}
                    if o.kind == "mask":
                        s["white_fraction"] = white[o.label] / n
                    else:
                        s["mean"] = aa_sum[o.label] / n
                        s["supersampled_pixels"] = n_super
                    result.stats[o.label] = s
                elif o.kind == "equalized":
                    result.stats[o.label] = {"rank_error_bound": dist.rank_error_bound()}
                elif o.kind == "pptbf":
                    result.stats[o.label] = {"scale": dist.vmax}

        # --- commit -------------------------------------------------------------------------
        for w in writers.values():
            w.close()
        prog.check()
        for o in outs:
            w = writers[o.label]
            os.replace(w.tmp, w.final)
        committed = True
    except BaseException:
        for w in writers.values():
            w.abort()
        raise
    finally:
        if scratch is not None:
            scratch.close()
        if not committed:
            for w in writers.values():
                _remove(w.tmp)
    result.seconds = time.perf_counter() - t_start
    if progress is not None:
        progress(1.0, "done")
    return result


def _aa_band(be, scratch, val, r0, r1, size, thrs, masks, S, seamless):
    """mask_aa of a band: mask value where the 3x3 neighbourhood is on one side of the threshold,
    else the mean of S x S supersamples (ties with the threshold take the pixel's mask value)."""
    h = r1 - r0
    rows = np.arange(r0 - 1, r1 + 1)
    rows = np.mod(rows, size) if seamless else np.clip(rows, 0, size - 1)
    ext = scratch.rows(rows)                   # (h + 2, N) with halo rows
    if seamless:
        ext = np.concatenate((ext[:, -1:], ext, ext[:, :1]), axis=1)
    else:
        ext = np.concatenate((ext[:, :1], ext, ext[:, -1:]), axis=1)
    need = np.zeros((h, size), bool)
    cls_c = {}
    for c, t in thrs.items():
        tv = F32(t.value)
        cls = np.where(ext > tv, 1, np.where(ext == tv, 0, -1)).astype(np.int8)   # NaN -> -1
        lo = np.full((h, size), 2, np.int8)
        hi = np.full((h, size), -2, np.int8)
        for dy in range(3):
            for dx in range(3):
                s = cls[dy:dy + h, dx:dx + size]
                lo = np.minimum(lo, s)
                hi = np.maximum(hi, s)
        cls_c[c] = lo != hi
        need |= lo != hi
    out = {c: masks[c].astype(F32) for c in thrs}
    idx = np.flatnonzero(need)
    if idx.size:
        rr, ii = np.divmod(idx, size)
        j = (size - 1 - (r0 + rr)).astype(np.float64)
        offs = (np.arange(S) + 0.5) / S - 0.5
        ox, oy = np.meshgrid(offs, offs)
        u = ((ii[:, None] + ox.ravel()[None, :]) / size).astype(F32)
        v = ((j[:, None] + oy.ravel()[None, :]) / size).astype(F32)
        sv, _ = be.evaluate(u, v)
        sv = np.asarray(sv, dtype=F32).reshape(idx.size, S * S)
        for c, t in thrs.items():
            tv = F32(t.value)
            mpx = masks[c].ravel()[idx].astype(F32)[:, None]
            b = np.where(sv > tv, F32(1), np.where(sv == tv, mpx, F32(0)))
            a = b.mean(axis=1, dtype=np.float64).astype(F32)
            sel = cls_c[c].ravel()[idx]
            flat = out[c].ravel()
            flat[idx[sel]] = a[sel]
            out[c] = flat.reshape(h, size)
    return out, int(idx.size)
