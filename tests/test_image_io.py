# SPDX-License-Identifier: GPL-3.0-or-later
"""Output writers (addon/core/image_io.py), read back with OpenImageIO."""

from __future__ import annotations

import os

import numpy as np
import pytest

import OpenImageIO as oiio

from addon.core import image_io
from addon.core.errors import OutputError

H, W = 6, 9   # non-square on purpose: catches transposes


def _arrays():
    rng = np.random.default_rng(42)
    pptbf = rng.random((H, W), dtype=np.float32) * np.float32(1.7)
    random = rng.random((H, W), dtype=np.float32)
    binary = np.where(pptbf > 0.8, 255, 0).astype(np.uint8)
    pptbf[0, 0] = 0.0
    pptbf[H - 1, 0] = 2.0       # the maximum; marks row j = H - 1 (top of the image)
    return pptbf, random, binary


def _raw(path):
    """Pixels as stored in the file (top row first), native type, and the spec."""
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    pix = inp.read_image(spec.format)
    inp.close()
    return np.asarray(pix), spec


def _only_file(folder, name):
    assert sorted(os.listdir(folder)) == [name]


def test_npz_round_trip(tmp_path):
    pptbf, random, binary = _arrays()
    out = tmp_path / "o.npz"
    image_io.write_outputs(out, {"pptbf": pptbf.astype(np.float64), "random": random,
                                 "binary": binary.astype(np.int64)})
    _only_file(tmp_path, "o.npz")
    with np.load(out) as z:
        assert sorted(z.files) == ["binary", "pptbf", "random"]
        assert z["pptbf"].dtype == np.float32 and z["random"].dtype == np.float32
        assert z["binary"].dtype == np.uint8
        assert np.array_equal(z["pptbf"], pptbf)          # not flipped
        assert np.array_equal(z["random"], random)
        assert np.array_equal(z["binary"], binary)


def test_exr_float_multichannel(tmp_path):
    pptbf, random, binary = _arrays()
    out = tmp_path / "o.exr"
    image_io.write_outputs(out, {"pptbf": pptbf, "random": random, "binary": binary})
    _only_file(tmp_path, "o.exr")
    pix, spec = _raw(out)
    assert (spec.width, spec.height, spec.nchannels) == (W, H, 3)
    assert spec.format == oiio.FLOAT and pix.dtype == np.float32
    names = list(spec.channelnames)
    assert sorted(names) == ["binary", "pptbf", "random"]
    ch = {n: pix[..., k] for k, n in enumerate(names)}
    # top row of the file = row j = H - 1
    assert ch["pptbf"][0, 0] == np.float32(2.0) and ch["pptbf"][H - 1, 0] == 0.0
    assert np.array_equal(ch["pptbf"][::-1], pptbf)
    assert np.array_equal(ch["random"][::-1], random)
    assert np.array_equal(ch["binary"][::-1], binary / np.float32(255))
    back, names2 = image_io.read_image(out)
    assert np.array_equal(back[..., names2.index("pptbf")], pptbf)


def test_exr_half_and_single_channel(tmp_path):
    pptbf, _, _ = _arrays()
    out = tmp_path / "h.exr"
    image_io.write_exr(out, {"pptbf": pptbf}, half=True)
    pix, spec = _raw(out)
    assert spec.format == oiio.HALF and spec.nchannels == 1
    assert list(spec.channelnames) == ["pptbf"]
    assert np.array_equal(pix[..., 0][::-1], pptbf.astype(np.float16))
    image_io.write_exr(tmp_path / "y.exr", pptbf)
    pix, spec = _raw(tmp_path / "y.exr")
    assert list(spec.channelnames) == ["Y"] and np.array_equal(pix[..., 0][::-1], pptbf)


def test_tif_16_bit(tmp_path):
    pptbf, _, _ = _arrays()
    grey = pptbf / pptbf.max()
    out = tmp_path / "o.tif"
    image_io.write_outputs(out, {"pptbf": grey})
    _only_file(tmp_path, "o.tif")
    pix, spec = _raw(out)
    assert spec.format == oiio.UINT16 and spec.nchannels == 1
    assert spec.getattribute("oiio:BitsPerSample") == 16
    expect = np.rint(grey.astype(np.float64) * 65535).astype(np.uint16)
    assert pix.dtype == np.uint16 and np.array_equal(pix[..., 0][::-1], expect)
    assert pix[0, 0, 0] == 65535       # the maximum sits at j = H - 1: the file's top row
    image_io.write_tif(tmp_path / "u.tif", expect)         # uint16 written unchanged
    assert np.array_equal(_raw(tmp_path / "u.tif")[0][..., 0][::-1], expect)


def test_png_8_and_16_bit(tmp_path):
    pptbf, _, binary = _arrays()
    out = tmp_path / "b.png"
    image_io.write_outputs(out, {"binary": binary})
    pix, spec = _raw(out)
    assert spec.format == oiio.UINT8 and spec.nchannels == 1 and (spec.width, spec.height) == (W, H)
    assert np.array_equal(pix[..., 0], binary[::-1])
    assert spec.getattribute("oiio:ColorSpace") == "Non-Color"
    out16 = tmp_path / "g.png"
    image_io.write_png(out16, np.clip(pptbf, 0, 1), bits=16)
    pix, spec = _raw(out16)
    assert spec.format == oiio.UINT16
    expect = np.rint(np.clip(pptbf, 0, 1).astype(np.float64) * 65535).astype(np.uint16)
    assert np.array_equal(pix[..., 0][::-1], expect)
    # floats are clipped, NaN -> 0
    f = np.array([[np.nan, -1.0, 0.5, 2.0]], np.float32)
    image_io.write_png(tmp_path / "c.png", f)
    assert _raw(tmp_path / "c.png")[0][..., 0].tolist() == [[0, 0, 128, 255]]


def test_bad_requests(tmp_path):
    pptbf, random, binary = _arrays()
    with pytest.raises(OutputError) as ei:
        image_io.write_outputs(tmp_path / "x.png", {"pptbf": pptbf, "binary": binary})
    assert "x.png" in str(ei.value) and "one grey channel" in str(ei.value)
    with pytest.raises(OutputError) as ei:
        image_io.write_outputs(tmp_path / "x.jpg", {"binary": binary})
    assert "unsupported format '.jpg'" in str(ei.value)
    with pytest.raises(OutputError):
        image_io.write_outputs(tmp_path / "x.exr", {"a": pptbf, "b": pptbf[:2]})
    with pytest.raises(OutputError):
        image_io.write_png(tmp_path / "x.png", np.zeros((0, 3), np.uint8))
    with pytest.raises(OutputError):
        image_io.write_png(tmp_path / "x.png", binary, bits=12)
    with pytest.raises(OutputError):
        image_io.write_png(tmp_path / "x.png", np.full((2, 2), 300))
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("name", ["o.npz", "o.exr", "o.tif", "o.png"])
def test_unwritable_folder(tmp_path, name):
    pptbf, random, binary = _arrays()
    arrays = {"pptbf": pptbf, "random": random, "binary": binary}
    if not name.endswith((".npz", ".exr")):
        arrays = {"binary": binary}
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for target in (tmp_path / "missing" / name, blocker / name):
        with pytest.raises(OutputError) as ei:
            image_io.write_outputs(target, arrays)
        msg = str(ei.value)
        assert str(target) in msg and "\n" not in msg
    assert sorted(os.listdir(tmp_path)) == ["file"]


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root ignores folder permissions")
def test_read_only_folder(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OutputError) as ei:
            image_io.write_outputs(ro / "o.png", {"binary": np.zeros((2, 2), np.uint8)})
        assert str(ro / "o.png") in str(ei.value)
        assert os.listdir(ro) == []
    finally:
        ro.chmod(0o755)


@pytest.mark.parametrize("name", ["o.npz", "o.exr", "o.tif", "o.png"])
def test_failed_rename_leaves_no_temp_and_keeps_old_file(tmp_path, monkeypatch, name):
    _, _, binary = _arrays()
    target = tmp_path / name
    target.write_bytes(b"old")

    def boom(src, dst):
        assert os.path.dirname(src) == os.path.dirname(dst) and os.path.isfile(src)
        assert src.endswith(os.path.splitext(name)[1])
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OutputError) as ei:
        image_io.write_outputs(target, {"binary": binary})
    assert str(target) in str(ei.value) and "Permission denied" in str(ei.value)
    monkeypatch.undo()
    assert target.read_bytes() == b"old"
    _only_file(tmp_path, name)


def test_existing_file_is_replaced(tmp_path):
    _, _, binary = _arrays()
    target = tmp_path / "o.png"
    target.write_bytes(b"old")
    image_io.write_png(target, binary)
    assert np.array_equal(_raw(target)[0][..., 0][::-1], binary)
    _only_file(tmp_path, "o.png")
