# SPDX-License-Identifier: GPL-3.0-or-later
"""Atomic writes of PPTBF outputs: ``.npz``, ``.exr``, ``.tif`` and ``.png``.

Arrays are ``[j, i]`` with ``j`` the y index (v upward, ``j = 0`` at v = 0). Image files
store the top row first, so images are flipped vertically on writing: ``j = 0`` is
the **bottom** row of the file, as in Blender's images and the authors' PNGs.
``.npz`` files keep the arrays as they are (no flip).

* ``.npz``: ``np.savez_compressed``; ``pptbf`` and ``random`` as float32, ``binary`` as
  uint8, other arrays unchanged.
* ``.exr``: one channel per array (named after its key), float32 or half; integer
  arrays are normalised to [0, 1] (uint8 / 255, uint16 / 65535). ZIP compression.
* ``.tif``: one grey channel, 16-bit (default) or 8-bit, ZIP compression.
* ``.png``: one grey channel, 8-bit (default) or 16-bit.

For ``.tif``/``.png``, float arrays are taken as [0, 1] values (clipped; NaN -> 0) and
scaled to the integer range with rounding; uint8/uint16 arrays of the output's bit
depth are written unchanged. Images carry ``oiio:ColorSpace = "Non-Color"``: the data
is not colour (load it as Non-Color data in Blender).

Every write goes to a temporary file in the target folder, renamed on success and
removed on failure; errors are ``OutputError`` naming the path.
"""

from __future__ import annotations

import errno
import io
import os

import numpy as np

from .atomic import atomic_target, stderr_silenced
from .errors import OutputError

__all__ = [
    "write_outputs", "write_npz", "write_exr", "write_tif", "write_png", "read_image",
    "FORMATS", "COLOR_SPACE",
]

FORMATS = (".npz", ".exr", ".tif", ".tiff", ".png")
COLOR_SPACE = "Non-Color"
_NPZ_DTYPES = {"pptbf": np.float32, "random": np.float32, "binary": np.uint8}


def _oiio():
    try:
        import OpenImageIO as oiio
    except ImportError as ex:   # pragma: no cover - depends on the environment
        raise OutputError(f"OpenImageIO is not available ({ex}); install it with "
                          f"'pip install OpenImageIO' or write .npz") from None
    return oiio


def _ext(path) -> str:
    return os.path.splitext(os.fspath(path))[1].lower()


def _as_2d(path, name, a) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise OutputError(f"cannot write '{path}': array '{name}' must be 2-D and non-empty, "
                          f"got shape {a.shape}", path)
    return a


def _same_shape(path, arrays: dict):
    shapes = {k: np.shape(v) for k, v in arrays.items()}
    if len(set(shapes.values())) > 1:
        raise OutputError(f"cannot write '{path}': arrays of different shapes {shapes}", path)


def write_npz(path, arrays: dict) -> None:
    """``np.savez_compressed`` of ``arrays`` (pptbf/random float32, binary uint8), atomic."""
    path = os.fspath(path)
    if not arrays:
        raise OutputError(f"cannot write '{path}': nothing to write", path)
    out = {}
    for k, v in arrays.items():
        v = np.asarray(v)
        dt = _NPZ_DTYPES.get(k)
        out[k] = np.ascontiguousarray(v.astype(dt, copy=False) if dt is not None else v)
    buf = io.BytesIO()
    np.savez_compressed(buf, **out)
    with atomic_target(path) as tmp:
        with open(tmp, "xb") as f:
            f.write(buf.getvalue())


def _to_float(a: np.ndarray) -> np.ndarray:
    if a.dtype == np.uint8:
        return a.astype(np.float32) / np.float32(255.0)
    if a.dtype == np.uint16:
        return a.astype(np.float32) / np.float32(65535.0)
    if a.dtype == np.bool_:
        return a.astype(np.float32)
    return a.astype(np.float32, copy=False)


def _to_uint(path, a: np.ndarray, bits: int) -> np.ndarray:
    dt = np.uint8 if bits == 8 else np.uint16
    if a.dtype == dt:
        return a
    if a.dtype == np.bool_:
        return a.astype(dt) * dt(np.iinfo(dt).max)
    if np.issubdtype(a.dtype, np.integer):
        info = np.iinfo(dt)
        if a.size and (a.min() < 0 or a.max() > info.max):
            raise OutputError(f"cannot write '{path}': integer values outside "
                              f"[0, {info.max}] for {bits}-bit", path)
        return a.astype(dt)
    f = np.asarray(a, dtype=np.float64)
    f = np.where(np.isnan(f), 0.0, np.clip(f, 0.0, 1.0))
    return np.rint(f * np.iinfo(dt).max).astype(dt)


LOW_SPACE = 8 << 20   # bytes: below this much free space a written file is read back


def check_written(tmp, path) -> None:
    """Raise ``OutputError`` naming ``path`` if the disk filled up while ``tmp`` was written.

    Some writers (OpenImageIO's PNG) report success for a file cut short by a full disk;
    only when the folder is (nearly) full is the file decoded again to make sure.
    """
    try:
        st = os.statvfs(os.path.dirname(os.path.abspath(tmp)))
    except (OSError, AttributeError):
        return
    if st.f_bavail * st.f_frsize >= LOW_SPACE:
        return
    oiio = _oiio()
    with stderr_silenced():   # libpng prints the read error of a truncated file itself
        inp = oiio.ImageInput.open(tmp)
        ok = False
        if inp is not None:
            try:
                ok = inp.read_image(inp.spec().format) is not None
            finally:
                inp.close()
        oiio.geterror()   # clear the reader's message
    if not ok:
        raise OutputError(f"cannot write '{path}': No space left on device (the file came out "
                          f"truncated)", path, errno.ENOSPC)


def _write_oiio(path, pixels: np.ndarray, fmt, channel_names, attributes=()):
    """Write (H, W, C) ``pixels`` (already flipped) with OpenImageIO, atomically."""
    oiio = _oiio()
    h, w, c = pixels.shape
    with atomic_target(path) as tmp:
        out = oiio.ImageOutput.create(tmp)
        if out is None:
            raise OutputError(f"cannot write '{path}': {oiio.geterror() or 'no writer'}", path)
        spec = oiio.ImageSpec(w, h, c, fmt)
        spec.channelnames = tuple(channel_names)
        spec.attribute("oiio:ColorSpace", COLOR_SPACE)
        for k, v in attributes:
            spec.attribute(k, v)
        if not out.open(tmp, spec):
            msg = out.geterror() or oiio.geterror() or "cannot open"
            raise OutputError(f"cannot write '{path}': {msg.replace(tmp, path)}", path)
        try:
            ok = out.write_image(np.ascontiguousarray(pixels))
            msg = "" if ok else (out.geterror() or "write failed")
        finally:
            closed = out.close()
        if not ok or not closed:
            msg = msg or out.geterror() or "close failed"
            raise OutputError(f"cannot write '{path}': {msg.replace(tmp, path)}", path)
        check_written(tmp, path)


def write_exr(path, channels, half: bool = False) -> None:
    """Write a float32 (or half) OpenEXR, one channel per array (dict name -> [j, i] array)."""
    path = os.fspath(path)
    oiio = _oiio()
    if not isinstance(channels, dict):
        channels = {"Y": channels}
    if not channels:
        raise OutputError(f"cannot write '{path}': nothing to write", path)
    arrays = {k: _as_2d(path, k, v) for k, v in channels.items()}
    _same_shape(path, arrays)
    pix = np.stack([_to_float(a)[::-1] for a in arrays.values()], axis=-1)
    _write_oiio(path, pix, oiio.HALF if half else oiio.FLOAT, list(arrays),
                [("compression", "zip")])


def _write_grey(path, image, bits: int, allowed: tuple, what: str, attributes=()):
    path = os.fspath(path)
    if bits not in allowed:
        raise OutputError(f"cannot write '{path}': {what} supports {allowed} bits, not {bits}",
                          path)
    oiio = _oiio()
    a = _as_2d(path, "image", image)
    u = _to_uint(path, a, bits)[::-1]
    _write_oiio(path, u[..., None], oiio.UINT8 if bits == 8 else oiio.UINT16, ["Y"],
                attributes)


def write_tif(path, image, bits: int = 16) -> None:
    """Single-channel grey TIFF (16-bit default), ZIP compressed."""
    _write_grey(path, image, bits, (8, 16), "TIFF", [("compression", "zip")])


def write_png(path, image, bits: int = 8) -> None:
    """Single-channel grey PNG (8-bit default, or 16-bit)."""
    _write_grey(path, image, bits, (8, 16), "PNG")


def write_outputs(path, arrays: dict, *, half: bool = False, bits: int | None = None) -> None:
    """Write ``arrays`` (name -> [j, i] array) to ``path``, the format chosen by extension.

    ``.npz`` takes all arrays; ``.exr`` one channel per array; ``.tif``/``.tiff``/``.png``
    exactly one array (a grey image).
    """
    path = os.fspath(path)
    ext = _ext(path)
    if ext not in FORMATS:
        raise OutputError(f"cannot write '{path}': unsupported format '{ext or '(none)'}' "
                          f"(use {', '.join(FORMATS)})", path)
    if not isinstance(arrays, dict) or not arrays:
        raise OutputError(f"cannot write '{path}': nothing to write", path)
    if ext == ".npz":
        return write_npz(path, arrays)
    if ext == ".exr":
        return write_exr(path, arrays, half=half)
    if len(arrays) != 1:
        raise OutputError(f"cannot write '{path}': {ext} holds one grey channel, got "
                          f"{len(arrays)} arrays ({', '.join(arrays)})", path)
    (image,) = arrays.values()
    if ext == ".png":
        return write_png(path, image, bits=8 if bits is None else bits)
    return write_tif(path, image, bits=16 if bits is None else bits)


def read_image(path):
    """Read an image with OpenImageIO: ``(pixels [j, i, c] in native dtype, channel names)``.

    The vertical flip of the writers is undone (row ``j = 0`` is the file's bottom row).
    """
    path = os.fspath(path)
    oiio = _oiio()
    inp = oiio.ImageInput.open(path)
    if inp is None:
        raise OSError(f"cannot read '{path}': {oiio.geterror()}")
    try:
        spec = inp.spec()
        pix = inp.read_image(spec.format)
        names = tuple(spec.channelnames)
    finally:
        inp.close()
    if pix is None:
        raise OSError(f"cannot read '{path}'")
    pix = np.asarray(pix)
    if pix.ndim == 2:
        pix = pix[..., None]
    return pix[::-1], names
