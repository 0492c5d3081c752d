"""The one view codec (ltrrie.core.views): what the writers store is what the readers return, in both instance
encodings, and a file of the wrong kind is an error naming it."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from ltrrie.core.errors import InputError
from ltrrie.core.records import Intrinsics, View
from ltrrie.core import views as codec


def _view(**kw) -> View:
    base = dict(view_id="v0", env_id="e", viewpoint_id="p", yaw_offset_deg=0.0,
                intrinsics=Intrinsics(width=6, height=4, fx=3.0, fy=3.0, cx=3.0, cy=2.0),
                camera_to_world=np.eye(4).tolist(), width=6, height=4, image="images/v0.jpg")
    return View(**{**base, **kw})


def test_instance_ids_round_trip_in_both_encodings(tmp_path):
    small = np.array([[0, 1, 65535], [7, 0, 300]])
    data, enc = codec.encode_instances(small)
    assert enc == codec.UINT16
    (tmp_path / "a.png").write_bytes(data)
    assert cv2.imread(str(tmp_path / "a.png"), cv2.IMREAD_UNCHANGED).dtype == np.uint16
    assert (codec.read_instances(tmp_path / "a.png", enc) == small).all()
    big = np.array([[0, 65536, 16777215], [70001, 5, 1 << 20]])
    data, enc = codec.encode_instances(big)
    assert enc == codec.RGB24
    (tmp_path / "b.png").write_bytes(data)
    got = codec.read_instances(tmp_path / "b.png", enc)
    assert got.dtype == np.int32 and (got == big).all()
    rgb = cv2.imread(str(tmp_path / "b.png"))[..., ::-1].astype(np.int64)  # as documented: id = R*65536 + G*256 + B
    assert ((rgb[..., 0] << 16) + (rgb[..., 1] << 8) + rgb[..., 2] == big).all()
    with pytest.raises(ValueError, match="above 16777215"):
        codec.encode_instances(np.array([[1 << 24]]))
    with pytest.raises(ValueError, match="negative"):
        codec.encode_instances(np.array([[-1, 3]]))


def test_reading_an_instance_image_in_the_wrong_encoding_names_the_file(tmp_path):
    data, _ = codec.encode_instances(np.array([[70000, 1]]))
    (tmp_path / "rgb.png").write_bytes(data)
    with pytest.raises(InputError, match=r"rgb\.png.*must say instances_encoding rgb24"):
        codec.read_instances(tmp_path / "rgb.png", None)  # a record without an encoding is read as uint16
    data, _ = codec.encode_instances(np.array([[7, 1]]))
    (tmp_path / "grey.png").write_bytes(data)
    with pytest.raises(InputError, match=r"grey\.png.*rgb24 needs an 8-bit 3-channel PNG"):
        codec.read_instances(tmp_path / "grey.png", "rgb24")
    with pytest.raises(InputError, match="unknown instances_encoding 'rgb48'"):
        codec.read_instances(tmp_path / "grey.png", "rgb48")
    with pytest.raises(InputError, match=r"missing\.png: image missing or unreadable"):
        codec.read_instances(tmp_path / "missing.png")


def test_depth_is_millimetres_and_out_of_range_is_no_hit(tmp_path):
    d = np.array([[0.0, 1.2344, 65.535, 65.6], [np.nan, np.inf, 0.0004, 0.0016]], np.float32)
    (tmp_path / "d.png").write_bytes(codec.encode_depth(d))
    assert codec.read_depth_mm(tmp_path / "d.png").tolist() == [[0, 1234, 65535, 0], [0, 0, 0, 2]]
    back = codec.read_depth(tmp_path / "d.png")
    assert back.dtype == np.float32 and back[0, 1] == pytest.approx(1.234)
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((2, 3, 3), np.uint8))
    with pytest.raises(InputError, match=r"rgb\.png: depth image must be a single-channel uint16 PNG"):
        codec.read_depth(tmp_path / "rgb.png")


def test_view_files_written_and_read_through_view_data(tmp_path):
    rng = np.random.default_rng(0)
    rgb = np.zeros((4, 6, 3), np.uint8)
    rgb[..., 0] = 230  # red: a reader that returned BGR would see blue
    depth = rng.uniform(0.5, 3, (4, 6))
    ids = rng.integers(65530, 65545, (4, 6))  # some above 65535: rgb24
    fields = codec.write_view_files(tmp_path, "v0", rgb, depth, ids)
    assert fields == {"image": "images/v0.jpg", "depth": "depth/v0.png", "instances": "instances/v0.png",
                      "instances_encoding": "rgb24"}
    vd = codec.ViewData(_view(**fields), tmp_path)
    assert not vd.holds("instances") and not vd.holds("depth")
    assert (vd.instances() == ids).all()
    assert vd.holds("instances") and not vd.holds("depth")  # what was read is kept, nothing else
    assert np.abs(vd.depth_m() - depth).max() <= 0.0005 + 1e-6
    assert vd.holds("depth")
    vd.drop_pixels()
    assert not vd.holds("instances") and not vd.holds("depth")
    assert vd.rgb().shape == (4, 6, 3) and np.abs(vd.rgb().astype(int) - rgb).max() < 8  # JPEG
    # without instances and depth; an encoded JPEG kept byte for byte
    jpeg = codec.encode_jpeg(rgb, 80)
    fields = codec.write_view_files(tmp_path, "v1", jpeg=jpeg)
    assert fields["depth"] is None and fields["instances"] is None and fields["instances_encoding"] is None
    assert (tmp_path / fields["image"]).read_bytes() == jpeg == codec.jpeg_bytes(tmp_path / fields["image"])
    vd = codec.ViewData(_view(view_id="v1", **fields), tmp_path)
    assert vd.instances() is None and vd.depth_m() is None


def test_jpeg_bytes_re_encodes_an_image_that_is_not_a_jpeg(tmp_path):
    img = np.full((4, 4, 3), (10, 200, 30), np.uint8)
    cv2.imwrite(str(tmp_path / "x.jpg"), img)  # opencv picks the format from the name: a real JPEG
    assert codec.jpeg_bytes(tmp_path / "x.jpg") == (tmp_path / "x.jpg").read_bytes()
    ok, png = cv2.imencode(".png", img)
    (tmp_path / "p.jpg").write_bytes(png.tobytes())  # a PNG named .jpg
    out = codec.jpeg_bytes(tmp_path / "p.jpg")
    assert out[:2] == b"\xff\xd8"
    assert np.abs(cv2.imdecode(np.frombuffer(out, np.uint8), cv2.IMREAD_COLOR).astype(int) - img).max() < 8


def test_arrays_just_written_are_read_from_memory_while_the_file_is_unchanged(tmp_path, monkeypatch):
    """The writer's memory (views.MEMO): a reader gets the arrays the file holds without decoding it, a copy each
    time; once the file changes (or for a file the writer did not write) it reads the file."""
    monkeypatch.setattr(codec, "_memo", None)  # a fresh memory of the default size
    rng = np.random.default_rng(1)
    rgb = np.zeros((4, 6, 3), np.uint8)
    depth = rng.uniform(0.5, 3, (4, 6))
    for name, ids in (("small", rng.integers(0, 300, (4, 6))), ("big", rng.integers(65530, 65545, (4, 6)))):
        fields = codec.write_view_files(tmp_path / name, "v0", rgb, depth, ids)
        m = codec.memo()
        hits = m.hits
        depth_path, ids_path = tmp_path / name / fields["depth"], tmp_path / name / fields["instances"]
        got_ids = codec.read_instances(ids_path, fields["instances_encoding"])
        got_mm = codec.read_depth_mm(depth_path)
        assert m.hits == hits + 2
        # what the file decodes to, dtype included
        codec.memo().clear()
        assert got_ids.dtype == codec.read_instances(ids_path, fields["instances_encoding"]).dtype
        assert (got_ids == codec.read_instances(ids_path, fields["instances_encoding"])).all()
        assert got_mm.dtype == np.uint16 and (got_mm == codec.read_depth_mm(depth_path)).all()
    # a copy: changing what was returned changes nothing for the next reader
    fields = codec.write_view_files(tmp_path / "c", "v0", rgb, depth, np.full((4, 6), 5))
    path = tmp_path / "c" / fields["instances"]
    codec.read_instances(path)[:] = 9
    assert (codec.read_instances(path) == 5).all()
    # the file replaced by other bytes (another inode, size or mtime): read from the file
    data, _ = codec.encode_instances(np.full((4, 6), 7))
    tmp = path.with_name("other.png")
    tmp.write_bytes(data)
    tmp.replace(path)
    hits = codec.memo().hits
    assert (codec.read_instances(path) == 7).all() and codec.memo().hits == hits
    # the wrong encoding is still the error the file gives
    with pytest.raises(InputError, match="rgb24 needs an 8-bit 3-channel PNG"):
        codec.read_instances(tmp_path / "small" / "instances" / "v0.png", "rgb24")


def test_the_memory_is_bounded_in_bytes_and_can_be_turned_off(tmp_path, monkeypatch):
    monkeypatch.setenv("LTRRIE_VIEW_MEMO_MB", str(3 * 4 * 6 * 2 / 2**20))  # three 4x6 uint16 arrays
    monkeypatch.setattr(codec, "_memo", None)
    rgb = np.zeros((4, 6, 3), np.uint8)
    for i in range(4):
        codec.write_view_files(tmp_path, f"v{i}", rgb, np.ones((4, 6)), np.full((4, 6), i))
    m = codec.memo()
    assert len(m) == 3 and m.nbytes <= m.max_bytes  # the oldest (v0's depth) went first
    hits = m.hits
    codec.read_depth_mm(tmp_path / "depth" / "v0.png")
    assert m.hits == hits and (codec.read_instances(tmp_path / "instances" / "v3.png") == 3).all()
    assert m.hits == hits + 1
    monkeypatch.setenv("LTRRIE_VIEW_MEMO_MB", "0")
    monkeypatch.setattr(codec, "_memo", None)
    codec.write_view_files(tmp_path, "v9", rgb, np.ones((4, 6)), np.full((4, 6), 9))
    assert len(codec.memo()) == 0 and (codec.read_instances(tmp_path / "instances" / "v9.png") == 9).all()


def _png_row_filters(data: bytes) -> set:
    """The PNG filter type byte of every row (decompressed IDAT), from the file's own chunks."""
    import struct
    import zlib

    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, ihdr = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    w, h, depth, colour = ihdr[:4]
    raw = zlib.decompress(idat)
    stride = 1 + w * (depth // 8) * {0: 1, 2: 3}[colour]
    assert len(raw) == stride * h
    return {raw[r * stride] for r in range(h)}


def test_pngs_use_one_fixed_filter_and_keep_their_pixels():
    """Depth: Paeth on every row (4), ids: Up (2), in both id encodings; the pixels read back unchanged."""
    yy, xx = np.mgrid[0:48, 0:64]
    depth_m = 1.0 + 0.01 * xx + 0.02 * yy
    data = codec.encode_depth(depth_m)
    assert _png_row_filters(data) == {4}
    back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    assert (back == codec.depth_mm(depth_m)).all()
    for ids in ((xx // 8 + 10 * (yy // 8)), (xx // 8 + 70000 * (yy // 8))):
        data, enc = codec.encode_instances(ids)
        assert _png_row_filters(data) == {2}, enc
        back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
        if enc == codec.UINT16:
            assert (back == ids).all()
        else:
            b = back.astype(np.int64)  # OpenCV gives B, G, R
            assert ((b[..., 2] << 16) + (b[..., 1] << 8) + b[..., 0] == ids).all()


def _pil(data: bytes) -> np.ndarray:
    import io

    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        im.load()  # Pillow checks every chunk's CRC and the zlib stream here
        if im.mode.startswith("I;16"):
            return np.frombuffer(im.tobytes(), "<u2" if im.mode != "I;16B" else ">u2").reshape(im.size[1],
                                                                                               im.size[0])
        return np.asarray(im)


@pytest.mark.parametrize("deflate", ["zlib-ng", "zlib"])
@pytest.mark.parametrize("shape,dtype", [((37, 53), np.uint16), ((1, 1), np.uint16), ((29, 1), np.uint8),
                                         ((17, 23, 3), np.uint8), ((5, 7, 3), np.uint16), ((480, 640), np.uint16)])
def test_png_writer_round_trips_through_libpng_and_pillow(monkeypatch, deflate, shape, dtype):
    """Random samples (every byte value, so every Paeth predictor branch and wrap-around) and smooth ramps, in both
    filters, odd sizes, 8 and 16 bits, grey and RGB: OpenCV (libpng) and Pillow read back the same pixels; with
    zlib-ng's deflate and with the standard library's (the fallback where zlib-ng is not installed)."""
    import zlib

    from ltrrie.core import png

    if deflate == "zlib":
        monkeypatch.setattr(png, "_deflate", zlib)
    else:
        pytest.importorskip("zlib_ng")
        from zlib_ng import zlib_ng

        assert png._deflate is zlib_ng  # installed with the package: the fast path is the one taken
    rng = np.random.default_rng(sum(shape))
    top = np.iinfo(dtype).max
    ramp = (np.indices(shape).sum(axis=0) * 37) % (top + 1)
    for img in (rng.integers(0, top + 1, shape).astype(dtype), ramp.astype(dtype)):
        for flt in (png.UP, png.PAETH):
            data = png.encode_png(img, flt)
            assert _png_row_filters(data) == {flt}
            back = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            want = img[..., ::-1] if img.ndim == 3 else img  # OpenCV gives B, G, R
            assert back.dtype == img.dtype and (back.reshape(want.shape) == want).all()
            if img.ndim == 2 or dtype == np.uint8:  # Pillow has no 16-bit RGB mode
                assert (_pil(data).reshape(img.shape) == img).all()


def test_png_writer_refuses_what_png_cannot_hold():
    from ltrrie.core import png

    for bad in (np.zeros((4, 4), np.float32), np.zeros((4, 4, 2), np.uint8), np.zeros((0, 4), np.uint8)):
        with pytest.raises(ValueError):
            png.encode_png(bad)
    with pytest.raises(ValueError):
        png.encode_png(np.zeros((4, 4), np.uint8), 1)


def _depth_mm_numpy(depth_m):
    """The formula depth_mm keeps (its numpy form, the reference of the compiled pass)."""
    mm = np.rint(np.asarray(depth_m, dtype=np.float64) * 1000.0)
    mm[(mm < 0) | (mm > 65535) | ~np.isfinite(mm)] = 0
    return mm.astype(np.uint16)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_compiled_depth_mm_equals_the_numpy_formula(dtype):
    rng = np.random.default_rng(7)
    d = (rng.random((48, 64)) * 70).astype(dtype)
    d[0, :12] = [np.inf, -np.inf, np.nan, 65.5355, 65.5345, 65.535, 65.536, 0.0005, 0.0015, 0.0025, 1.0005, 0.0]
    d[1, :4] = np.arange(4) * 0.001 + 0.0005  # halves of a millimetre: rint rounds them to even
    d[2, :4] = [-0.0004, -0.0006, -2.5, -70.0]  # negative: 0 (rounding to -0 stays 0)
    got = codec.depth_mm(d)
    assert got.dtype == np.uint16 and got.shape == d.shape
    assert (got == _depth_mm_numpy(d)).all()
    assert (codec.depth_mm(d[:, ::2]) == _depth_mm_numpy(d[:, ::2])).all()  # not C-contiguous
    assert (codec.depth_mm(d.astype(np.float16)) == _depth_mm_numpy(d.astype(np.float16))).all()  # numpy path


def test_jpeg_is_opencvs_encoding_of_the_bgr_image():
    rgb = (np.random.default_rng(3).random((48, 64, 3)) * 255).astype(np.uint8)
    ok, ref = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 95])
    assert codec.encode_jpeg(rgb) == ref.tobytes()
    assert codec.encode_jpeg(rgb[:, ::2]) == cv2.imencode(".jpg", np.ascontiguousarray(rgb[:, ::2, ::-1]),
                                                         [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes()


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (7, 1), (2, 2), (33, 17), (48, 64)])
def test_view_encoders_in_one_pass_equal_the_conversion_then_the_png_writer(shape):
    """The render's one-pass encoders (depth metres -> millimetres -> filtered rows; ids -> uint16 -> filtered
    rows) give the bytes and arrays of the numpy conversion followed by encode_png."""
    from ltrrie.core import png

    rng = np.random.default_rng(sum(shape))
    for dtype in (np.float32, np.float64):
        d = (rng.random(shape) * 80 - 5).astype(dtype)  # some negative, some beyond 65.535 m
        d[rng.random(shape) < 0.1] = np.nan
        d[rng.random(shape) < 0.05] = np.inf
        for flt in (png.UP, png.PAETH):
            data, mm = png.encode_depth_mm(d, 1000.0, flt)
            assert mm.dtype == np.uint16 and (mm == _depth_mm_numpy(d)).all()
            assert data == png.encode_png(_depth_mm_numpy(d), flt)
        data, mm = codec._encode_depth(d)
        assert data == codec.encode_depth(d) == png.encode_png(_depth_mm_numpy(d), codec.DEPTH_PNG)
    for dtype in (np.int32, np.int64, np.uint8, np.uint16, np.int16, np.uint32):
        for top in (3, 300, 65535, 65536, codec.MAX_INSTANCE_ID):
            ids = rng.integers(0, min(top, np.iinfo(dtype).max) + 1, size=shape).astype(dtype)
            ids.flat[0] = min(top, np.iinfo(dtype).max)
            for flt in (png.UP, png.PAETH):
                data, stored, low, high = png.encode_ids_u16(ids, flt)
                assert (low, high) == (int(ids.min()), int(ids.max()))
                if high <= 0xFFFF:
                    assert stored.dtype == np.uint16 and (stored == ids).all()
                    assert data == png.encode_png(ids.astype(np.uint16), flt)
                else:  # does not fit: the caller writes rgb24
                    assert data is None and stored is None
            data, enc, kept = codec._encode_instances(ids)
            assert enc == (codec.UINT16 if ids.max() <= 0xFFFF else codec.RGB24)
            assert (kept == ids).all()
    neg = -rng.integers(1, 5, size=shape).astype(np.int32)
    assert png.encode_ids_u16(neg)[2] < 0
    with pytest.raises(ValueError, match="negative"):
        codec._encode_instances(neg)


def test_view_encoders_on_many_threads_give_the_serial_bytes():
    """Each thread filters into its own reused row buffer: encoding on 4 threads at once gives each image's serial
    bytes (a shared buffer would mix images)."""
    from concurrent.futures import ThreadPoolExecutor

    from ltrrie.core import png

    rng = np.random.default_rng(5)
    depths = [(rng.random((96, 128)) * 9).astype(np.float32) for _ in range(24)]
    ids = [rng.integers(0, 400, size=(96, 128)).astype(np.int32) for _ in range(24)]
    serial = [(png.encode_depth_mm(d, 1000.0)[0], png.encode_ids_u16(i)[0]) for d, i in zip(depths, ids)]
    with ThreadPoolExecutor(4) as pool:
        for _ in range(3):
            got = list(pool.map(lambda k: (png.encode_depth_mm(depths[k], 1000.0)[0], png.encode_ids_u16(ids[k])[0]),
                                range(24)))
            assert got == serial
