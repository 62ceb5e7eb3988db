"""learnable_triangulation.conversions: images, cameras, rigs, stamps and pose outputs."""

from __future__ import annotations

import dataclasses
import functools
import math
import struct
import types
import zlib

import cv2
import numpy as np
import pytest
from builtin_interfaces.msg import Time
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import Header
from visualization_msgs.msg import Marker

from learnable_triangulation.conversions import (
    LABEL_ABOVE_M,
    MAX_IMAGE_PIXELS,
    SUPPORTED_ENCODINGS,
    TRACK_PALETTE,
    ImageConversionError,
    camera_from_camera_info,
    camera_info_to_dict,
    camera_to_camera_info,
    cameras_to_rig,
    compressed_image_size,
    compressed_image_to_numpy,
    decode_images,
    decode_views,
    image_size,
    image_to_numpy,
    ns_to_duration,
    ns_to_stamp,
    numpy_to_compressed,
    numpy_to_image,
    pose_result_to_markers,
    pose_result_to_people,
    pose_result_to_pose_array,
    pose_result_to_skeleton,
    quaternion_to_rotation,
    rig_to_cameras,
    rotation_to_quaternion,
    stamp_to_ns,
    track_color,
)
from lt_core.camera.model import FOCAL_RANGE_PER_SIDE, Camera, CameraError
from lt_core.pipeline import PersonPose, PoseResult, ViewStatus
from lt_core.skeleton import BONES, JOINT_NAMES
from lt_msgs.msg import CameraContribution, CameraRig, People, Skeleton3D

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def raw_image(encoding, width, height, step, data) -> Image:
    m = Image()
    m.encoding, m.width, m.height, m.step = encoding, width, height, step
    m.data = bytes(data)
    return m


# --- images -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "encoding,channels,order", [("rgb8", 3, "rgb"), ("bgr8", 3, "bgr"), ("mono8", 1, "mono")]
)
def test_image_round_trip_is_a_read_only_view(rng, encoding, channels, order):
    shape = (7, 5) if channels == 1 else (7, 5, channels)
    arr = rng.integers(0, 256, shape, dtype=np.uint8)
    msg = numpy_to_image(arr, encoding, Header(frame_id="cam"))
    assert (msg.width, msg.height, msg.step, msg.header.frame_id) == (5, 7, 5 * channels, "cam")
    out, got_order = image_to_numpy(msg)
    assert got_order == order and out.dtype == np.uint8
    np.testing.assert_array_equal(out, arr)
    assert np.shares_memory(out, np.frombuffer(msg.data, dtype=np.uint8))  # zero copy
    with pytest.raises(ValueError):
        out[0, 0] = 1


def test_large_rgb_image_is_not_copied():
    """The 1000x1000 decode is a view (what keeps it in microseconds; timing is in the report)."""
    arr = np.zeros((1000, 1000, 3), np.uint8)
    arr[500, 250] = (1, 2, 3)
    msg = numpy_to_image(arr, "rgb8")
    out, _ = image_to_numpy(msg)
    assert np.shares_memory(out, np.frombuffer(msg.data, dtype=np.uint8))
    assert tuple(out[500, 250]) == (1, 2, 3)


def test_row_padding_is_skipped_without_copy():
    width, height, step = 3, 2, 3 * 3 + 5
    rows = [bytes(range(10 * r, 10 * r + 9)) + b"\xff" * 5 for r in range(height)]
    msg = raw_image("bgr8", width, height, step, b"".join(rows))
    out, order = image_to_numpy(msg)
    assert order == "bgr" and out.shape == (2, 3, 3)
    assert out[1, 2].tolist() == [16, 17, 18]
    assert not (out == 0xFF).any()
    assert np.shares_memory(out, np.frombuffer(msg.data, dtype=np.uint8))


@pytest.mark.parametrize("encoding,order", [("rgba8", "rgb"), ("bgra8", "bgr")])
def test_alpha_is_dropped(rng, encoding, order):
    arr = rng.integers(0, 256, (4, 6, 4), dtype=np.uint8)
    out, got = image_to_numpy(numpy_to_image(arr, encoding))
    assert got == order
    np.testing.assert_array_equal(out, arr[..., :3])


def yuv_to_rgb_reference(y, u, v):
    """ITU-R BT.601 studio-swing YUV -> RGB (what ROS camera drivers' UYVY/YUYV carry)."""
    c, d, e = 1.164 * (y - 16.0), u - 128.0, v - 128.0
    rgb = np.stack([c + 1.596 * e, c - 0.392 * d - 0.813 * e, c + 2.017 * d], axis=-1)
    return np.clip(np.round(rgb), 0, 255)


@pytest.mark.parametrize("encoding", ["uyvy", "yuv422", "yuyv", "yuv422_yuy2"])
def test_yuv422_decodes_to_rgb(rng, encoding):
    width, height = 6, 3
    y = rng.integers(16, 236, (height, width))
    u = rng.integers(16, 241, (height, width // 2))  # one chroma pair per two pixels
    v = rng.integers(16, 241, (height, width // 2))
    packed = np.zeros((height, width // 2, 4), np.uint8)
    if encoding in ("uyvy", "yuv422"):  # U Y0 V Y1
        packed[..., 0], packed[..., 1], packed[..., 2], packed[..., 3] = u, y[:, 0::2], v, y[:, 1::2]
    else:  # Y0 U Y1 V
        packed[..., 0], packed[..., 1], packed[..., 2], packed[..., 3] = y[:, 0::2], u, y[:, 1::2], v
    out, order = image_to_numpy(raw_image(encoding, width, height, width * 2, packed.tobytes()))
    assert order == "rgb" and out.shape == (height, width, 3) and out.dtype == np.uint8
    expected = yuv_to_rgb_reference(y, np.repeat(u, 2, axis=1), np.repeat(v, 2, axis=1))
    assert np.abs(out.astype(int) - expected).max() <= 2


def test_yuv422_with_row_padding_and_rgb_encoding():
    flat = np.zeros((4, 8, 3), np.uint8)
    flat[:] = (200, 40, 90)
    msg = numpy_to_image(flat, "uyvy")
    assert msg.step == 16
    padded = np.concatenate(
        [np.frombuffer(msg.data, np.uint8).reshape(4, 16), np.full((4, 4), 7, np.uint8)], 1
    )
    out, _ = image_to_numpy(raw_image("uyvy", 8, 4, 20, padded.tobytes()))
    assert np.abs(out.astype(int) - flat).max() <= 3


@pytest.mark.parametrize(
    "fields,pattern",
    [
        (("rgb16", 2, 2, 12, 24), r"unsupported image encoding 'rgb16'"),
        (("RGB8", 2, 2, 6, 12), r"unsupported image encoding 'RGB8'"),
        (("rgb8", 0, 2, 0, 0), r"rgb8 image has zero size \(0x2\)"),
        (("mono8", 4, 3, 3, 9), r"step 3 is less than width \* 1 = 4"),
        (("bgr8", 2, 3, 6, 17), r"truncated, 17 bytes instead of step \* height = 18"),
        (("bgr8", 2, 3, 6, 19), r"too long, 19 bytes"),
        (("uyvy", 3, 2, 6, 12), r"uyvy image has odd width 3"),
    ],
)
def test_bad_images_raise_clear_errors(fields, pattern):
    encoding, width, height, step, size = fields
    with pytest.raises(ImageConversionError, match=pattern):
        image_to_numpy(raw_image(encoding, width, height, step, bytes(size)))


BPP = {
    "rgb8": 3,
    "bgr8": 3,
    "rgba8": 4,
    "bgra8": 4,
    "mono8": 1,
    "uyvy": 2,
    "yuv422": 2,
    "yuyv": 2,
    "yuv422_yuy2": 2,
}
UNKNOWN_ENCODINGS = ["", "RGB8", "rgb16", "mono16", "bayer_rggb8", "16UC1", "jpeg", "nv21", "rgb8 "]


# sampled_from draws uniformly (integers() favours its bounds, which would make most images
# zero-sized); the repeated entries weight the cases that must decode.
@SETTINGS
@given(
    encoding=st.sampled_from(list(SUPPORTED_ENCODINGS) * 3 + UNKNOWN_ENCODINGS),
    width=st.sampled_from(range(65)),
    height=st.sampled_from(range(65)),
    step_delta=st.sampled_from([0] * 12 + list(range(-4, 10))),
    size_delta=st.sampled_from([0] * 20 + list(range(-5, 6)) + [-5000, -100, 100, 5000]),
    is_bigendian=st.integers(0, 1),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_random_image_fields(encoding, width, height, step_delta, size_delta, is_bigendian, seed):
    bpp = BPP.get(encoding, 3)
    step = max(0, width * bpp + step_delta)
    size = max(0, step * height + size_delta)
    data = np.random.default_rng(seed).integers(0, 256, size, dtype=np.uint8).tobytes()
    msg = raw_image(encoding, width, height, step, data)
    msg.is_bigendian = is_bigendian
    should_work = (
        encoding in BPP
        and width > 0
        and height > 0
        and step >= width * bpp
        and size == step * height
        and not (bpp == 2 and width % 2)
    )
    try:
        out, order = image_to_numpy(msg)
    except ImageConversionError as exc:
        assert not should_work, f"valid image rejected: {exc}"
        assert encoding in str(exc) or repr(encoding) in str(exc)
        return
    assert should_work, f"invalid image accepted: {encoding} {width}x{height} step {step} size {size}"
    assert out.dtype == np.uint8
    if bpp == 2:
        assert out.shape == (height, width, 3) and order == "rgb"
        return
    # Independent reference: index arithmetic into the flat buffer, pixel by pixel.
    flat = np.frombuffer(data, np.uint8)
    rows, cols = np.meshgrid(np.arange(height), np.arange(width), indexing="ij")
    if bpp == 1:
        ref = flat[rows * step + cols]
        assert order == "mono"
    else:
        ref = np.stack([flat[rows * step + cols * bpp + c] for c in range(3)], axis=-1)
        assert order == ("rgb" if encoding.startswith("rgb") else "bgr")
    np.testing.assert_array_equal(out, ref)


def smooth_image(h=48, w=64):
    ys, xs = np.mgrid[0:h, 0:w]
    return np.stack([xs * 4 % 256, ys * 5 % 256, (xs + ys) * 2 % 256], -1).astype(np.uint8)


def test_compressed_round_trips():
    bgr = smooth_image()
    png, order = compressed_image_to_numpy(numpy_to_compressed(bgr, format="png"))
    assert order == "bgr"
    np.testing.assert_array_equal(png, bgr)
    msg = numpy_to_compressed(bgr, format="jpeg", quality=95, header=Header(frame_id="c"))
    assert msg.format == "jpeg" and msg.header.frame_id == "c"
    jpg, order = compressed_image_to_numpy(msg)
    assert order == "bgr" and jpg.shape == bgr.shape
    assert np.abs(jpg.astype(int) - bgr).mean() < 4
    grey, order = compressed_image_to_numpy(numpy_to_compressed(bgr[..., 0], format="jpeg"))
    assert order == "mono" and grey.shape == bgr.shape[:2]


def test_compressed_with_alpha_gives_bgr():
    bgra = np.dstack([smooth_image(), np.full((48, 64), 128, np.uint8)])
    ok, buf = cv2.imencode(".png", bgra)
    assert ok
    out, order = compressed_image_to_numpy(CompressedImage(format="png", data=buf.tobytes()))
    assert order == "bgr"
    np.testing.assert_array_equal(out, bgra[..., :3])


def test_sixteen_bit_png_is_scaled_to_eight_bit_and_compressed_depth_is_rejected():
    a = (np.arange(48 * 64).reshape(48, 64) * 20).astype(np.uint16)
    ok, buf = cv2.imencode(".png", a)
    assert ok
    out, order = compressed_image_to_numpy(CompressedImage(format="png", data=buf.tobytes()))
    assert order == "mono" and out.dtype == np.uint8
    np.testing.assert_array_equal(out, (a >> 8).astype(np.uint8))
    # image_transport's compressedDepth puts a 12-byte header before the PNG.
    with pytest.raises(ImageConversionError, match="could not be decoded"):
        compressed_image_to_numpy(
            CompressedImage(format="16UC1; compressedDepth png", data=bytes(12) + buf.tobytes())
        )


@pytest.mark.parametrize("data", [b"", b"not an image at all", b"\xff\xd8\xff\xe0" + bytes(50)])
def test_corrupt_compressed_raises(data):
    with pytest.raises(ImageConversionError, match="compressed image"):
        compressed_image_to_numpy(CompressedImage(format="jpeg", data=data))


@pytest.mark.parametrize("threads", [1, 3])
def test_decode_images_keeps_order_and_puts_errors_in_place(threads):
    import concurrent.futures

    bgr = smooth_image()
    msgs = [
        numpy_to_compressed(bgr, format="png"),
        CompressedImage(format="jpeg", data=b"not an image at all"),
        numpy_to_image(bgr[..., ::-1].copy(), "rgb8"),
        Image(encoding="32FC1", width=2, height=2, step=8, data=bytes(16)),
        numpy_to_compressed(bgr[..., 0].copy(), format="png"),
    ]
    pool = concurrent.futures.ThreadPoolExecutor(threads) if threads > 1 else None
    try:
        out = decode_images(msgs, pool)
    finally:
        if pool is not None:
            pool.shutdown()
    assert len(out) == len(msgs)
    (png, o0), bad_jpeg, (rgb, o2), bad_encoding, (grey, o4) = out
    assert (o0, o2, o4) == ("bgr", "rgb", "mono")
    np.testing.assert_array_equal(png, bgr)
    np.testing.assert_array_equal(rgb, bgr[..., ::-1])
    np.testing.assert_array_equal(grey, bgr[..., 0])
    assert isinstance(bad_jpeg, ImageConversionError) and "could not be decoded" in str(bad_jpeg)
    assert isinstance(bad_encoding, ImageConversionError) and "32fc1" in str(bad_encoding).lower()
    assert decode_images([], pool=None) == []


# Compressed images: the size from the header, truncation, decompression bombs.


def encoded(array: np.ndarray, kind: str) -> CompressedImage:
    """``array`` encoded by OpenCV: "jpeg", "progressive" (JPEG), "restart" (JPEG with a restart
    marker after every MCU) or "png"."""
    ext, params = {
        "jpeg": (".jpg", []),
        "progressive": (".jpg", [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]),
        "restart": (".jpg", [cv2.IMWRITE_JPEG_RST_INTERVAL, 1]),
        "png": (".png", []),
    }[kind]
    ok, buf = cv2.imencode(ext, array, params)
    assert ok
    return CompressedImage(format="png" if kind == "png" else "jpeg", data=buf.tobytes())


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
MAX_SIDE = math.isqrt(MAX_IMAGE_PIXELS)


@functools.cache
def png_bomb(width: int, height: int) -> bytes:
    """A valid 8-bit grey PNG of ``width`` x ``height`` zeros: signature, IHDR, one IDAT, IEND.
    The rows (filter byte 0, then zeros) are streamed through zlib a block at a time, so neither
    the decoded image nor its filtered stream is ever held here; 20000 x 20000 (400 MB decoded)
    is about 390 kB."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)  # 8 bit, grey, no interlace
    compressor = zlib.compressobj(9)
    rows_per_block = max(1, 1_000_000 // (width + 1))
    block = bytes((width + 1) * rows_per_block)
    parts = []
    for first in range(0, height, rows_per_block):
        n = min(rows_per_block, height - first)
        parts.append(compressor.compress(block if n == rows_per_block else bytes((width + 1) * n)))
    parts.append(compressor.flush())
    return (
        PNG_SIGNATURE
        + png_chunk(b"IHDR", ihdr)
        + png_chunk(b"IDAT", b"".join(parts))
        + png_chunk(b"IEND", b"")
    )


def with_png_size(png: bytes, width: int, height: int) -> bytes:
    """``png`` with the width and height of its IHDR replaced (and its CRC fixed)."""
    ihdr = struct.pack(">II", width, height) + png[24:29]
    return png[:16] + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr)) + png[33:]


def with_jpeg_size(jpeg: bytes, width: int, height: int) -> bytes:
    """``jpeg`` with the size in its (first) frame header replaced."""
    sof = min(i for i in (jpeg.find(b"\xff\xc0"), jpeg.find(b"\xff\xc2")) if i >= 0)
    return jpeg[: sof + 5] + struct.pack(">HH", height, width) + jpeg[sof + 9 :]


def must_not_decode(*args, **kwargs):
    raise AssertionError("cv2.imdecode was called")


@SETTINGS
@given(
    width=st.integers(1, 300),
    height=st.integers(1, 300),
    channels=st.sampled_from([1, 3, 4]),
    kind=st.sampled_from(["jpeg", "progressive", "restart", "png", "png16"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_compressed_image_size_is_the_decoded_size(width, height, channels, kind, seed):
    if kind not in ("png", "png16") and channels == 4:
        channels = 3  # JPEG has no alpha
    shape = (height, width) if channels == 1 else (height, width, channels)
    rng = np.random.default_rng(seed)
    if kind == "png16":
        msg = encoded(rng.integers(0, 2**16, shape, dtype=np.uint16), "png")
    else:
        msg = encoded(rng.integers(0, 256, shape, dtype=np.uint8), kind)
    assert compressed_image_size(msg) == image_size(msg) == (width, height)
    img, order = compressed_image_to_numpy(msg)
    assert img.shape[:2] == (height, width) and img.dtype == np.uint8
    assert order == ("mono" if channels == 1 else "bgr") and img.ndim == (2 if channels == 1 else 3)


def test_image_size_of_a_raw_image_is_its_fields():
    msg = Image(encoding="rgb8", width=30_000, height=20_000, step=90_000)  # no data: not decoded
    assert image_size(msg) == (30_000, 20_000)


def test_jpeg_variants_that_libjpeg_reads_are_accepted():
    bgr = smooth_image(37, 53)
    jpeg = bytes(encoded(bgr, "jpeg").data)
    variants = {
        # Fill bytes 0xFF may precede any marker.
        "fill bytes": jpeg[:2] + b"\xff\xff\xff" + jpeg[2:],
        # Bytes after the end-of-image marker are ignored (by libjpeg too).
        "trailing bytes": jpeg + b"\x00garbage\xff\xd9\xff",
        # A comment and an application segment before the frame header.
        "segments": jpeg[:2] + b"\xff\xfe\x00\x07hello" + b"\xff\xeb\x00\x04\x01\x02" + jpeg[2:],
    }
    for what, data in variants.items():
        msg = CompressedImage(format="jpeg", data=data)
        assert compressed_image_size(msg) == (53, 37), what
        img, order = compressed_image_to_numpy(msg)
        assert img.shape == (37, 53, 3) and order == "bgr", what


@pytest.mark.parametrize("kind", ["jpeg", "progressive", "png"])
def test_every_truncation_is_rejected_with_a_clear_message(kind):
    """libjpeg decodes a truncated JPEG without error (grey where data is missing): every prefix of
    a valid image must be refused by the header check, each with a message saying where it stops."""
    full = bytes(encoded(smooth_image(), kind).data)
    sos = full.find(b"\xff\xda")  # a JPEG's first scan
    sof = full.find(b"\xff\xc2" if kind == "progressive" else b"\xff\xc0")

    def expected(n: int) -> tuple[str, ...]:
        if n == 0:
            return ("has no data",)
        if n < (len(PNG_SIGNATURE) if kind == "png" else 2):
            return ("neither JPEG nor PNG data",)
        if kind == "png":
            return ("PNG truncated in its header",) if n < 33 else ("PNG is truncated: no IEND chunk",)
        if n < sos + 2:  # up to the scan's marker
            return (
                f"JPEG truncated in its headers at byte {n}",
                f"JPEG frame header at byte {sof} is truncated",
            )
        return ("JPEG is truncated: no end-of-image marker after its scan",)

    # A PNG with "IEND" but not all of its CRC is left to libpng (below).
    checked = len(full) - 4 if kind == "png" else len(full)
    for n in range(checked):
        msg = CompressedImage(format=kind, data=full[:n])
        for call in (compressed_image_size, compressed_image_to_numpy):
            with pytest.raises(ImageConversionError) as info:
                call(msg)
            text = str(info.value)
            assert text.startswith(f"compressed image (format {kind!r}"), text
            assert any(s in text for s in expected(n)), (n, len(full), text)
    for n in range(checked, len(full)):
        with pytest.raises(ImageConversionError, match="corrupt or unsupported data"):
            compressed_image_to_numpy(CompressedImage(format=kind, data=full[:n]))
    assert compressed_image_size(CompressedImage(format=kind, data=full)) == (64, 48)


def small_jpeg() -> bytes:
    return bytes(encoded(smooth_image(), "jpeg").data)


def _replace_first(marker: bytes, new: bytes) -> bytes:
    jpeg = small_jpeg()
    i = jpeg.index(marker)
    return jpeg[:i] + new + jpeg[i + len(marker) :]


def _without_frame_header() -> bytes:
    jpeg = small_jpeg()
    i = jpeg.index(b"\xff\xc0")
    return jpeg[:i] + jpeg[i + 2 + int.from_bytes(jpeg[i + 2 : i + 4], "big") :]


@pytest.mark.parametrize(
    "fmt,make,pattern",
    [
        ("bmp", lambda: cv2.imencode(".bmp", smooth_image())[1].tobytes(), "neither JPEG nor PNG data"),
        ("tiff", lambda: cv2.imencode(".tiff", smooth_image())[1].tobytes(), "neither JPEG nor PNG data"),
        ("webp", lambda: cv2.imencode(".webp", smooth_image())[1].tobytes(), "neither JPEG nor PNG data"),
        ("jpeg", lambda: b"GIF89a" + bytes(40), "neither JPEG nor PNG data"),
        ("png", lambda: bytes(range(256)), "neither JPEG nor PNG data"),
        # image_transport's compressedDepth: a 12-byte header before the PNG.
        (
            "16UC1; compressedDepth png",
            lambda: bytes(12) + bytes(encoded(smooth_image(), "png").data),
            "compressedDepth images are not 8-bit images",
        ),
        (
            "png",
            lambda: PNG_SIGNATURE + png_chunk(b"tEXt", b"a" * 13) + bytes(40),
            "does not start with its IHDR",
        ),
        ("png", lambda: with_png_size(png_bomb(4, 4), 0, 4), r"invalid size 0x4"),
        ("png", lambda: with_png_size(png_bomb(4, 4), 2**31, 4), r"invalid size 2147483648x4"),
        (
            "jpeg",
            lambda: with_jpeg_size(small_jpeg(), 64, 0),
            "gives the size 64x0",
        ),
        (
            "jpeg",
            _without_frame_header,
            r"no frame header \(SOF\)",
        ),
        (
            "jpeg",
            lambda: _replace_first(b"\xff\xdb", b"\x12\xdb"),
            "no marker at byte 2",
        ),
        (
            "jpeg",
            lambda: _replace_first(b"\xff\xdb", b"\xff\xd8"),
            "unexpected marker 0xFFD8 at byte 2",
        ),
        ("jpeg", lambda: b"\xff\xd8\xff\xe0\x00\x01" + bytes(50), "0xFFE0 at byte 2 has length 1"),
    ],
)
def test_data_that_is_not_a_whole_jpeg_or_png_is_named(fmt, make, pattern, monkeypatch):
    msg = CompressedImage(format=fmt, data=make())
    monkeypatch.setattr(cv2, "imdecode", must_not_decode)  # all refused from the header
    for call in (compressed_image_size, compressed_image_to_numpy):
        with pytest.raises(ImageConversionError, match=pattern) as info:
            call(msg)
        assert f"compressed image (format {fmt!r}, {len(msg.data)} bytes) could not be decoded" in str(
            info.value
        )


def test_png_bomb_builder_makes_valid_pngs():
    # The builder checked on a size libpng may decode here: a black image.
    img, order = compressed_image_to_numpy(CompressedImage(format="png", data=png_bomb(301, 203)))
    assert order == "mono" and img.shape == (203, 301) and not img.any()


@pytest.mark.parametrize("kind", ["png", "jpeg"])
def test_bomb_over_max_image_pixels_is_rejected_without_decoding(kind, monkeypatch):
    if kind == "png":
        data = png_bomb(20_000, 20_000)
        assert len(data) < 500_000  # 400 MB once decoded
    else:  # a small JPEG whose frame header claims 20000 x 20000
        data = with_jpeg_size(small_jpeg(), 20_000, 20_000)
    msg = CompressedImage(format=kind, data=data)
    assert compressed_image_size(msg) == (20_000, 20_000)
    monkeypatch.setattr(cv2, "imdecode", must_not_decode)
    pattern = (
        rf"compressed image \(format '{kind}', {len(data)} bytes\) is 20000x20000, 400 megapixels: "
        r"more than MAX_IMAGE_PIXELS \(100 megapixels\), not decoded"
    )
    with pytest.raises(ImageConversionError, match=pattern):
        compressed_image_to_numpy(msg)
    # In a set: the error in place, the other image decoded.
    bomb_out, raw_out = decode_images([msg, numpy_to_image(smooth_image(), "bgr8")])
    assert isinstance(bomb_out, ImageConversionError) and "MAX_IMAGE_PIXELS" in str(bomb_out)
    assert raw_out[0].shape == (48, 64, 3)
    # A camera as large as the bomb does not make it decodable.
    big = make_camera().replace(width=20_000, height=20_000)
    (view,) = decode_views([msg], [big], [ViewStatus.MISSING])
    assert view.status == ViewStatus.BAD_IMAGE and "MAX_IMAGE_PIXELS" in view.reason and view.image is None


def test_max_image_pixels_is_inclusive(monkeypatch):
    assert MAX_SIDE * MAX_SIDE == MAX_IMAGE_PIXELS
    jpeg = small_jpeg()
    at_limit = CompressedImage(format="jpeg", data=with_jpeg_size(jpeg, MAX_SIDE, MAX_SIDE))
    over = CompressedImage(format="jpeg", data=with_jpeg_size(jpeg, MAX_SIDE + 1, MAX_SIDE))
    # At the limit the decoder is called. (libjpeg would decode this forged header to 300 MB of
    # grey with only a warning: the header check cannot see a frame larger than its data.)
    calls = []

    def no_decode(buf, flags):
        calls.append(len(buf))
        return None

    monkeypatch.setattr(cv2, "imdecode", no_decode)
    with pytest.raises(ImageConversionError, match="corrupt or unsupported data"):
        compressed_image_to_numpy(at_limit)
    assert calls == [len(at_limit.data)]
    with pytest.raises(ImageConversionError, match=r"is 10001x10000, .* more than MAX_IMAGE_PIXELS"):
        compressed_image_to_numpy(over)
    assert len(calls) == 1


@pytest.mark.parametrize(
    "encoding,width,height,step",
    [
        ("rgb8", 20_000, 20_000, 60_000),
        ("mono8", MAX_SIDE + 1, MAX_SIDE, MAX_SIDE + 1),
        ("uyvy", 2**31, 1, 0),
    ],
)
def test_raw_image_over_max_image_pixels_is_rejected_before_its_data(encoding, width, height, step):
    msg = raw_image(encoding, width, height, step, b"")  # no data: the size check comes first
    pattern = rf"{encoding} image is {width}x{height}, .* megapixels: more than MAX_IMAGE_PIXELS"
    with pytest.raises(ImageConversionError, match=pattern):
        image_to_numpy(msg)
    # At the limit the data is checked (and found missing).
    with pytest.raises(ImageConversionError, match="truncated, 0 bytes"):
        image_to_numpy(raw_image("mono8", MAX_SIDE, MAX_SIDE, MAX_SIDE, b""))


def exif_orientation(orientation: int) -> bytes:
    """A JPEG APP1 segment holding an EXIF block with just an orientation tag."""
    # TIFF header (big-endian, IFD at 8), one entry: tag 0x0112, SHORT, count 1, value; no next IFD.
    exif = b"Exif\x00\x00MM\x00\x2a" + struct.pack(">IHHHIHHI", 8, 1, 0x0112, 3, 1, orientation, 0, 0)
    return b"\xff\xe1" + struct.pack(">H", len(exif) + 2) + exif


def test_exif_orientation_is_ignored_and_a_decode_off_its_header_is_refused(monkeypatch):
    jpeg = small_jpeg()  # 64 x 48
    rotated = CompressedImage(format="jpeg", data=jpeg[:2] + exif_orientation(6) + jpeg[2:])
    real_imdecode = cv2.imdecode
    # OpenCV applies the orientation by default (orientation 6: 90 degrees clockwise).
    assert real_imdecode(np.frombuffer(rotated.data, np.uint8), cv2.IMREAD_COLOR).shape == (64, 48, 3)
    img, _ = compressed_image_to_numpy(rotated)
    assert compressed_image_size(rotated) == (64, 48) and img.shape == (48, 64, 3)  # as stored
    plain, _ = compressed_image_to_numpy(CompressedImage(format="jpeg", data=jpeg))
    np.testing.assert_array_equal(img, plain)
    # A decoder that disagrees with the header (here: one applying the orientation) is refused.
    monkeypatch.setattr(cv2, "imdecode", lambda buf, flags: real_imdecode(buf, cv2.IMREAD_COLOR))
    with pytest.raises(ImageConversionError, match=r"decoded to 48x64, its header says 64x48"):
        compressed_image_to_numpy(rotated)


def test_png_with_a_forged_size_decodes_to_its_header_or_is_refused():
    png = bytes(encoded(smooth_image(), "png").data)  # 64 x 48, colour
    decoded = []
    for width, height in [(32, 48), (65, 48), (64, 96), (64, 24), (128, 24), (64, 47)]:
        msg = CompressedImage(format="png", data=with_png_size(png, width, height))
        assert compressed_image_size(msg) == (width, height)
        try:
            img, _ = compressed_image_to_numpy(msg)
        except ImageConversionError as exc:
            assert "corrupt or unsupported data" in str(exc)
            continue
        assert img.shape == (height, width, 3)
        decoded.append((width, height))
    assert (64, 24) in decoded  # fewer rows than the data holds: libpng stops early


@pytest.mark.parametrize("threads", [1, 3])
def test_decode_views_decodes_no_image_larger_than_its_camera(threads, monkeypatch):
    import concurrent.futures

    cam = make_camera()  # 1000 x 1002
    assert 9_000 * 9_000 < MAX_IMAGE_PIXELS
    msgs = [
        CompressedImage(format="png", data=png_bomb(9_000, 9_000)),  # 81 MB decoded, 80 kB sent
        CompressedImage(format="png", data=png_bomb(1_000, 1_003)),  # one row too many
        raw_image("rgb8", 1_001, 1_002, 3_003, b""),  # would fail to decode: it has no data
        numpy_to_image(np.zeros((1_002, 992, 3), np.uint8), "bgr8"),  # an encoder crop: decoded
        CompressedImage(format="jpeg", data=b"\xff\xd8\xff"),
        numpy_to_image(np.zeros((1_002, 1_000), np.uint8), "mono8"),
        None,
    ]
    monkeypatch.setattr(cv2, "imdecode", must_not_decode)  # no compressed image is decoded
    pool = concurrent.futures.ThreadPoolExecutor(threads) if threads > 1 else None
    try:
        views = decode_views(msgs, [cam] * len(msgs), [ViewStatus.STALE] * len(msgs), pool)
    finally:
        if pool is not None:
            pool.shutdown()
    assert [v.status for v in views] == [
        ViewStatus.BAD_CALIBRATION,
        ViewStatus.BAD_CALIBRATION,
        ViewStatus.BAD_CALIBRATION,
        ViewStatus.OK,
        ViewStatus.BAD_IMAGE,
        ViewStatus.OK,
        ViewStatus.STALE,
    ]
    assert [v.reason for v in views[:3]] == [
        f"image is {size} but camera_info says 1000x1002 (not decoded)"
        for size in ("9000x9000", "1000x1003", "1001x1002")
    ]
    assert all(v.camera is cam for v in views)
    assert all(v.image is None for v in views[:3] + views[4:5])
    assert views[3].image.shape == (1_002, 992, 3) and views[3].order == "bgr"
    assert views[5].image.shape == (1_002, 1_000) and views[5].order == "mono"
    assert "JPEG truncated in its headers" in views[4].reason


def test_decode_views_reduces_jpegs_of_the_cameras_size_only():
    """Asked for reductions (``PosePipeline.input_reduction``), a JPEG of its camera's size
    decodes smaller (libjpeg's DCT scaling) with the reduced camera; PNG, raw images and encoder
    crops (judged at full size, where the pipeline's padding tolerance is meant) decode whole."""
    cam = make_camera()  # 1000 x 1002
    ys, xs = np.mgrid[0:1002, 0:1000]
    full = np.stack([xs % 128, ys % 128, (xs // 4 + ys // 4) % 128], -1).astype(np.uint8)  # <= 127
    full[400:440, 600:640] = 255
    msgs = [
        encoded(full, "jpeg"),
        encoded(full, "progressive"),
        encoded(full[..., 0], "jpeg"),  # grey stays grey
        encoded(full, "png"),
        numpy_to_image(full, "bgr8"),
        encoded(full[:, :992], "jpeg"),  # an encoder crop
        encoded(full, "jpeg"),
    ]
    views = decode_views(msgs, [cam] * 7, [ViewStatus.MISSING] * 7, reductions=[4, 2, 8, 4, 4, 4, 1])
    assert [v.status for v in views] == [ViewStatus.OK] * 7
    assert [v.reduction for v in views] == [4, 2, 8, 1, 1, 1, 1]
    assert [v.image.shape[:2] for v in views] == [
        (251, 250), (501, 500), (126, 125), (1002, 1000), (1002, 1000), (1002, 992), (1002, 1000)
    ]  # fmt: skip
    assert views[2].order == "mono" and views[0].order == "bgr"
    for v in views:
        assert v.camera == (cam.reduced(v.reduction) if v.reduction > 1 else cam)
        assert v.camera.image_size == v.image.shape[1::-1] or v.reduction == 1
    # The white block lands where the reduced camera's pixel grid puts it.
    ys, xs = np.nonzero(views[0].image.min(-1) > 200)
    np.testing.assert_allclose([xs.mean(), ys.mean()], (np.array([619.5, 419.5]) + 0.5) / 4 - 0.5, atol=0.4)
    np.testing.assert_allclose(views[0].image.astype(float).mean(), full.astype(float).mean(), atol=2.0)
    with pytest.raises(ValueError, match="reduction must be one of"):
        compressed_image_to_numpy(msgs[0], 3)


@pytest.mark.parametrize(
    "array,encoding",
    [
        (np.zeros((4, 4, 3), np.float32), "rgb8"),
        (np.zeros((4, 4), np.uint8), "rgb8"),
        (np.zeros((4, 4, 3), np.uint8), "mono8"),
        (np.zeros((0, 4, 3), np.uint8), "rgb8"),
        (np.zeros((4, 3, 3), np.uint8), "uyvy"),
        (np.zeros((4, 4, 3), np.uint8), "bayer_rggb8"),
    ],
)
def test_numpy_to_image_rejects_wrong_arrays(array, encoding):
    with pytest.raises(ImageConversionError):
        numpy_to_image(array, encoding)


def test_image_message_survives_serialisation():
    arr = smooth_image()
    msg = deserialize_message(serialize_message(numpy_to_image(arr, "rgb8")), Image)
    out, _ = image_to_numpy(msg)
    np.testing.assert_array_equal(out, arr)


# --- cameras ----------------------------------------------------------------------------------


def make_camera(
    name="cam",
    unit="mm",
    rvec=(0.1, -0.4, 0.2),
    centre=(1500.0, -200.0, 900.0),
    dist=(-0.2, 0.05, 1e-3, -2e-3, 0.01),
):
    R, _ = cv2.Rodrigues(np.array(rvec, dtype=np.float64))
    t = -R @ np.array(centre, dtype=np.float64)
    return Camera(
        name=name,
        K=[[1145.0, 0, 512.5], [0, 1143.8, 515.4], [0, 0, 1]],
        R=R,
        t=t,
        dist=list(dist),
        width=1000,
        height=1002,
        unit=unit,
    )


def test_camera_info_round_trip():
    cam = make_camera(unit="m").replace(t=[0.1, -0.2, 3.0])
    msg = camera_to_camera_info(cam, Header(frame_id="cam_optical_frame"))
    assert msg.header.frame_id == "cam_optical_frame" and msg.distortion_model == "plumb_bob"
    msg = deserialize_message(serialize_message(msg), CameraInfo)
    back = camera_from_camera_info(msg, name="cam", R=cam.R, t=cam.t, unit="m")
    assert back == cam
    info = camera_info_to_dict(msg)
    assert info["width"] == 1000 and info["roi"]["do_rectify"] is False and len(info["k"]) == 9
    assert all(isinstance(x, float) for x in info["d"] + info["k"] + info["r"] + info["p"])


def test_camera_info_rectified_and_errors():
    msg = camera_to_camera_info(make_camera())
    rect = camera_from_camera_info(msg, name="r", use_rectified=True)
    assert rect.distortion_model == "none" and rect.unit == "m"
    msg.k[0] = 0.0
    with pytest.raises(CameraError, match="zero focal length"):
        camera_from_camera_info(msg, name="bad")
    msg = camera_to_camera_info(make_camera())
    msg.d[1] = math.nan
    with pytest.raises(CameraError, match="NaN"):
        camera_from_camera_info(msg)
    msg = camera_to_camera_info(make_camera())
    msg.distortion_model = "kannala_brandt_9"
    with pytest.raises(CameraError, match="not supported"):
        camera_from_camera_info(msg)


DIST_LENGTHS = {"plumb_bob": (0, 5), "rational_polynomial": (8, 8), "equidistant": (4, 4), "": (0, 0)}


@st.composite
def valid_camera_info(draw) -> dict:
    """CameraInfo fields of a calibrated camera (any model, binning, roi), its focal lengths
    anywhere in the plausible range for its size."""
    width, height = draw(st.integers(8, 3000)), draw(st.integers(8, 3000))
    bx, by = draw(st.integers(0, 2)), draw(st.integers(0, 2))  # 0 and 1 both mean no binning
    focal = st.floats(*(r * max(width, height) for r in FOCAL_RANGE_PER_SIDE))
    fx, fy = draw(focal), draw(focal)
    cx, cy = draw(st.floats(0, width)), draw(st.floats(0, height))
    model = draw(st.sampled_from(sorted(DIST_LENGTHS)))
    lo, hi = DIST_LENGTHS[model]
    d = draw(st.lists(st.floats(-0.05, 0.05), min_size=lo, max_size=hi))
    k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
    roi = dict(x_offset=0, y_offset=0, width=0, height=0, do_rectify=False)
    if draw(st.integers(0, 3)) == 0:
        # At least one binned pixel must remain in each direction.
        ex, ey = max(bx, 1), max(by, 1)
        x0, y0 = draw(st.integers(0, width - ex)), draw(st.integers(0, height - ey))
        roi.update(
            x_offset=x0,
            y_offset=y0,
            width=draw(st.one_of(st.just(0), st.integers(ex, width - x0))),
            height=draw(st.one_of(st.just(0), st.integers(ey, height - y0))),
        )
    return dict(
        width=width,
        height=height,
        distortion_model=model,
        d=d,
        k=k,
        r=draw(st.sampled_from([[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [0.0] * 9])),
        p=k[:3] + [0.0] + k[3:6] + [0.0] + k[6:] + [0.0],
        binning_x=bx,
        binning_y=by,
        roi=roi,
    )


BAD_FLOATS = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e308])
LIST_FIELDS = ("d", "k", "r", "p")


@st.composite
def mutation(draw):
    """One corruption of the fields: (description, function applied to the fields dict)."""
    kind = draw(st.sampled_from(["value", "length", "model", "size", "roi", "binning"]))
    if kind == "value":
        field, index, value = draw(st.sampled_from(LIST_FIELDS)), draw(st.integers(0, 13)), draw(BAD_FLOATS)

        def apply(f):
            if f[field]:
                f[field][index % len(f[field])] = value
    elif kind == "length":
        field, n = draw(st.sampled_from(LIST_FIELDS)), draw(st.integers(0, 16))

        def apply(f):
            f[field] = (f[field] * 3 + [0.5] * 16)[:n]
    elif kind == "model":
        model = draw(st.sampled_from(["none", "fisheye", "PLUMB_BOB", "kannala_brandt", " plumb_bob"]))

        def apply(f):
            f["distortion_model"] = model
    elif kind == "size":
        field, value = draw(st.sampled_from(["width", "height"])), draw(st.sampled_from([0, 1, 2**31]))

        def apply(f):
            f[field] = value
    elif kind == "roi":
        key, value = (
            draw(st.sampled_from(["x_offset", "y_offset", "width", "height"])),
            draw(st.integers(0, 10000)),
        )

        def apply(f):
            f["roi"][key] = value
    else:
        field, value = draw(st.sampled_from(["binning_x", "binning_y"])), draw(st.integers(0, 10000))

        def apply(f):
            f[field] = value

    return kind, apply


@SETTINGS
@given(
    fields=valid_camera_info(),
    mutations=st.lists(mutation(), max_size=3),
    as_message=st.booleans(),
    use_rectified=st.booleans(),
)
def test_property_random_camera_info(fields, mutations, as_message, use_rectified):
    for _, apply in mutations:
        apply(fields)
    roi = fields.pop("roi")
    fixed_sizes_ok = len(fields["k"]) == 9 and len(fields["r"]) == 9 and len(fields["p"]) == 12
    if as_message and fixed_sizes_ok and fields["width"] < 2**31 and fields["height"] < 2**31:
        msg = CameraInfo(**fields)
        for key, value in roi.items():
            setattr(msg.roi, key, value)
    else:
        # Duck-typed: a real CameraInfo cannot hold wrong fixed-size lengths (its setters refuse
        # them), but a message-like object from elsewhere (a bag reader) can.
        msg = types.SimpleNamespace(**fields, roi=types.SimpleNamespace(**roi))
    try:
        cam = camera_from_camera_info(msg, name="x", use_rectified=use_rectified)
    except ValueError as exc:  # CameraError is a ValueError
        assert mutations or (use_rectified and any(roi.values())), f"valid camera info rejected: {exc}"
        assert str(exc)
        return
    assert isinstance(cam, Camera)
    assert cam.width > 0 and cam.height > 0 and np.all(np.isfinite(cam.K)) and cam.fx > 0 and cam.fy > 0


# --- rigs -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "R",
    [
        np.eye(3),
        np.diag([1.0, -1.0, -1.0]),  # 180 degrees about x: trace -1
        np.diag([-1.0, 1.0, -1.0]),
        np.diag([-1.0, -1.0, 1.0]),
        cv2.Rodrigues(np.array([0.3, -2.9, 0.4]))[0],
        cv2.Rodrigues(np.array([1e-9, 0.0, 0.0]))[0],
    ],
)
def test_quaternion_round_trip(R):
    q = rotation_to_quaternion(R)
    assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[3] >= 0
    np.testing.assert_allclose(quaternion_to_rotation(*q), R, atol=1e-12)


def test_quaternion_convention_matches_geometry_msgs():
    # 90 degrees about z: (x, y, z, w) = (0, 0, sin 45, cos 45) maps x onto y.
    s = math.sqrt(0.5)
    np.testing.assert_allclose(quaternion_to_rotation(0, 0, s, s) @ [1, 0, 0], [0, 1, 0], atol=1e-12)


@pytest.mark.parametrize("q", [(0, 0, 0, 0), (0, 0, 0, 2), (math.nan, 0, 0, 1), (0.1, 0, 0, 1)])
def test_bad_quaternions_are_rejected(q):
    with pytest.raises(CameraError, match="unit quaternion"):
        quaternion_to_rotation(*q)


def test_rig_round_trip_and_pose_convention():
    cams = {
        n: make_camera(n, rvec=rv, centre=c)
        for n, rv, c in [
            ("a", (0.1, -0.4, 0.2), (1500.0, -200.0, 900.0)),
            ("b", (2.0, 0.5, -1.0), (-3000.0, 2500.0, 1200.0)),
            ("c", (0.0, math.pi, 0.0), (0.0, 4000.0, 1000.0)),
        ]
    }
    header = Header(frame_id="world", stamp=Time(sec=12, nanosec=34))
    rig = cameras_to_rig(cams, header)
    rig = deserialize_message(serialize_message(rig), CameraRig)
    assert [c.name for c in rig.cameras] == ["a", "b", "c"]
    assert (
        rig.cameras[1].info.header.frame_id == "b_optical_frame"
        and rig.cameras[1].info.header.stamp.sec == 12
    )
    # The message is in metres and follows CameraCalibration.msg: x_cam = R_pose^T (X - position).
    X_mm = np.array([100.0, 200.0, 1700.0])
    for cal in rig.cameras:
        cam = cams[cal.name]
        pos = np.array([cal.pose.position.x, cal.pose.position.y, cal.pose.position.z])
        np.testing.assert_allclose(pos, cam.center / 1000.0, atol=1e-12)
        o = cal.pose.orientation
        R_pose = quaternion_to_rotation(o.x, o.y, o.z, o.w)
        np.testing.assert_allclose(
            R_pose.T @ (X_mm / 1000.0 - pos), cam.world_to_camera(X_mm) / 1000.0, atol=1e-9
        )
    back_mm = rig_to_cameras(rig, unit="mm")
    back_m = rig_to_cameras(rig)
    for name, cam in cams.items():
        for other in (back_mm[name], back_m[name].with_unit("mm")):
            assert other.name == name and other.unit == "mm"
            np.testing.assert_allclose(other.R, cam.R, atol=1e-12)
            np.testing.assert_allclose(other.t, cam.t, atol=1e-9)
            np.testing.assert_array_equal(other.K, cam.K)
            np.testing.assert_array_equal(other.dist, cam.dist)
    # A list of cameras works too, named by Camera.name.
    assert [c.name for c in cameras_to_rig(list(cams.values()), header).cameras] == ["a", "b", "c"]


def test_rig_errors():
    rig = cameras_to_rig({"a": make_camera("a"), "b": make_camera("b")}, Header(frame_id="world"))
    rig.cameras[1].name = "a"
    with pytest.raises(ValueError, match="two cameras named 'a'"):
        rig_to_cameras(rig)
    rig.cameras[1].name = ""
    with pytest.raises(ValueError, match="empty name"):
        rig_to_cameras(rig)
    rig.cameras[1].name = "b"
    rig.cameras[1].pose.orientation.w = 0.0
    rig.cameras[1].pose.orientation.x = 0.0
    with pytest.raises(CameraError, match="rig camera 'b'.*unit quaternion"):
        rig_to_cameras(rig)
    rig = cameras_to_rig({"a": make_camera("a")}, Header(frame_id="world"))
    rig.cameras[0].pose.position.y = math.inf
    with pytest.raises(CameraError, match="rig camera 'a'"):
        rig_to_cameras(rig)
    with pytest.raises(ValueError, match="distinct"):
        cameras_to_rig([make_camera("a"), make_camera("a")], Header())


# --- stamps -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "ns", [0, 1, 999_999_999, 1_000_000_000, 1_700_000_000_123_456_789, (2**31 - 1) * 10**9]
)
def test_stamp_round_trip(ns):
    stamp = ns_to_stamp(ns)
    assert 0 <= stamp.nanosec < 10**9
    assert stamp_to_ns(stamp) == ns


def test_stamp_errors_and_durations():
    for bad in (-1, 2**31 * 10**9, 1.5, True):
        with pytest.raises(ValueError):
            ns_to_stamp(bad)
    d = ns_to_duration(-1)
    assert (d.sec, d.nanosec) == (-1, 999_999_999)
    d = ns_to_duration(2_500_000_000)
    assert (d.sec, d.nanosec) == (2, 500_000_000)


# --- pose outputs -----------------------------------------------------------------------------


def make_person(
    track_id=1, confirmed=True, offset_mm=0.0, n_views=4, invalid=(3, 9), view_used=(True, False, True, False)
):
    """One PersonPose in millimetres: joint j at 1000 + 10 (3 j + axis) mm (+ ``offset_mm`` on x),
    joints ``invalid`` invalid, confidences 0..1 over the joints."""
    j = len(JOINT_NAMES)
    kp = np.arange(j * 3, dtype=np.float64).reshape(j, 3) * 10.0 + 1000.0
    kp[:, 0] += offset_mm
    valid = np.ones(j, dtype=bool)
    valid[list(invalid)] = False
    kp[~valid] = np.nan
    return PersonPose(
        keypoints_3d=kp,
        confidences=np.linspace(0.0, 1.0, j),
        valid=valid,
        keypoints_2d=np.full((n_views, j, 2), np.nan),
        view_used=np.array(view_used)[:n_views],
        reprojection_errors=np.array([1.5, np.nan, 0.25, np.nan])[:n_views],
        boxes=np.full((n_views, 4), np.nan),
        box_source="coarse",
        track_id=track_id,
        track_confirmed=confirmed,
    )


def make_result(unit="mm", n_views=4, people=None, **fields):
    """A PoseResult of ``people`` (default: one confirmed person of track 1, ``make_person``)."""
    people = (make_person(n_views=n_views),) if people is None else tuple(people)
    return PoseResult(
        people=people,
        view_status=tuple(["ok", "missing", "ok", "no_person"][:n_views]),
        method="algebraic",
        model="h36m_algebraic",
        unit=unit,
        **fields,
    )


def test_pose_array_in_metres_with_nan_for_invalid():
    result = make_result()
    person = result.people[0]
    header = Header(frame_id="world", stamp=Time(sec=5))
    msg = pose_result_to_pose_array(result, header)
    assert msg.header.frame_id == "world" and len(msg.poses) == len(JOINT_NAMES)
    for j, pose in enumerate(msg.poses):
        xyz = [pose.position.x, pose.position.y, pose.position.z]
        if person.valid[j]:
            np.testing.assert_allclose(xyz, person.keypoints_3d[j] / 1000.0)
        else:
            assert all(math.isnan(v) for v in xyz)
        assert (pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w) == (
            0,
            0,
            0,
            1,
        )
    metres = pose_result_to_pose_array(make_result(unit="m"), header)
    assert metres.poses[0].position.x == pytest.approx(1000.0)


def test_skeleton_message():
    result = make_result()
    person = result.people[0]
    header = Header(frame_id="world", stamp=Time(sec=5, nanosec=7))
    msg = pose_result_to_skeleton(result, header, ["c0", "c1", "c2", "c3"], "my_model", latency_ns=42_000_000)
    msg = deserialize_message(serialize_message(msg), Skeleton3D)
    assert list(msg.joint_names) == list(JOINT_NAMES)
    assert msg.positions[0].x == pytest.approx(1.0) and math.isnan(msg.positions[3].x)
    assert list(msg.valid) == person.valid.tolist()
    np.testing.assert_allclose(msg.confidences, person.confidences, atol=1e-7)
    assert (msg.method, msg.model) == ("algebraic", "my_model")
    assert (msg.latency.sec, msg.latency.nanosec) == (0, 42_000_000)
    states = [(c.name, c.used, c.state) for c in msg.cameras]
    assert states == [
        ("c0", True, CameraContribution.STATE_OK),
        ("c1", False, CameraContribution.STATE_MISSING),
        ("c2", True, CameraContribution.STATE_OK),
        ("c3", False, CameraContribution.STATE_NO_PERSON),  # the pipeline's no_person is representable
    ]
    assert msg.cameras[0].mean_reprojection_error == pytest.approx(1.5)
    assert math.isnan(msg.cameras[1].mean_reprojection_error)
    over = pose_result_to_skeleton(
        result, header, ["c0", "c1", "c2", "c3"], states={"c1": CameraContribution.STATE_BAD_CALIBRATION}
    )
    assert (
        over.model == "h36m_algebraic" and over.cameras[1].state == CameraContribution.STATE_BAD_CALIBRATION
    )


def test_skeleton_bad_image_and_errors():
    result = make_result()
    result = dataclasses.replace(result, view_status=("ok", "missing", "bad_image", "no_person"))
    msg = pose_result_to_skeleton(result, Header(), ["a", "b", "c", "d"], "m", 0)
    assert msg.cameras[2].state == CameraContribution.STATE_BAD_IMAGE
    with pytest.raises(ValueError, match="3 camera names for a result with 4 views"):
        pose_result_to_skeleton(result, Header(), ["a", "b", "c"], "m", 0)
    result = dataclasses.replace(result, view_status=("exploded", "missing", "bad_image", "no_person"))
    with pytest.raises(ValueError, match="unknown view status 'exploded'"):
        pose_result_to_skeleton(result, Header(), ["a", "b", "c", "d"], "m", 0)


# Two confirmed people (tracks 5 and 2, given out of order), a tentative one (7), one the
# plausibility rules left without a valid joint (track 0), and track 3 ended at this set.
def two_people_result(**fields):
    people = (
        make_person(track_id=5, offset_mm=2000.0, view_used=(False, False, True, False), invalid=(0,)),
        make_person(track_id=2),
        make_person(track_id=7, confirmed=False, offset_mm=-2000.0),
        make_person(track_id=0, confirmed=False, invalid=range(len(JOINT_NAMES))),
    )
    fields.setdefault("tracks_ended", (3,))
    return make_result(people=people, **fields)


def test_people_message_has_the_valid_confirmed_people_by_track_id():
    result = two_people_result(tracks_born=(5,))
    by_id = {p.track_id: p for p in result.people}
    header = Header(frame_id="world", stamp=Time(sec=5, nanosec=7))
    names = ["c0", "c1", "c2", "c3"]
    msg = pose_result_to_people(result, header, names, "my_model", latency_ns=42_000_000)
    msg = deserialize_message(serialize_message(msg), People)
    assert msg.header == header
    assert [p.track_id for p in msg.people] == [2, 5]  # tentative 7 not born yet, 0 not valid
    assert [p.body_id for p in msg.people] == ["b2", "b5"]
    assert list(msg.ended_track_ids) == [3]
    for entry in msg.people:
        person, skeleton = by_id[entry.track_id], entry.skeleton
        assert skeleton.header == header and skeleton.model == "my_model"
        assert list(skeleton.joint_names) == list(JOINT_NAMES)
        assert list(skeleton.valid) == person.valid.tolist()
        for p, xyz, ok in zip(skeleton.positions, person.keypoints_3d, person.valid):
            if ok:
                np.testing.assert_allclose([p.x, p.y, p.z], xyz / 1000.0)  # metres
            else:
                assert math.isnan(p.x)
        # Each person's own views and reprojection errors; the states are the set's.
        assert [c.used for c in skeleton.cameras] == person.view_used.tolist()
        assert [c.state for c in skeleton.cameras] == [
            CameraContribution.STATE_OK,
            CameraContribution.STATE_MISSING,
            CameraContribution.STATE_OK,
            CameraContribution.STATE_NO_PERSON,
        ]
        assert (skeleton.latency.sec, skeleton.latency.nanosec) == (0, 42_000_000)
    # ... and each Skeleton3D is the one pose_result_to_skeleton builds for that person.
    primary = pose_result_to_skeleton(result, header, names, "my_model", latency_ns=42_000_000)
    np.testing.assert_equal(
        [[p.x, p.y, p.z] for p in primary.positions],
        [[p.x, p.y, p.z] for p in msg.people[0].skeleton.positions],
    )
    assert [c.used for c in primary.cameras] == [c.used for c in msg.people[0].skeleton.cameras]
    # Nobody: an empty list, the ended tracks still said.
    empty = pose_result_to_people(make_result(people=(), tracks_ended=(2, 5)), header, names)
    assert list(empty.people) == [] and list(empty.ended_track_ids) == [2, 5]


def test_single_skeleton_outputs_carry_the_primary_person():
    header = Header(frame_id="world")
    names = ["c0", "c1", "c2", "c3"]
    # The lowest confirmed track (2), not the first listed (5) nor the tentative one.
    msg = pose_result_to_skeleton(two_people_result(), header, names)
    assert msg.positions[0].x == pytest.approx(1.0)
    poses = pose_result_to_pose_array(two_people_result(), header)
    assert poses.poses[0].position.x == pytest.approx(1.0)
    # Nobody confirmed: the tentative person (the pipeline's PoseResult.primary).
    tentative = make_result(people=(make_person(track_id=7, confirmed=False, offset_mm=-2000.0),))
    assert pose_result_to_skeleton(tentative, header, names).positions[0].x == pytest.approx(-1.0)
    # Nobody valid: every joint invalid with NaN positions; the views read count as used.
    for result in (
        make_result(people=(), reason="no person found in at least two views"),
        make_result(people=(make_person(track_id=0, confirmed=False, invalid=range(len(JOINT_NAMES))),)),
    ):
        msg = pose_result_to_skeleton(result, header, names)
        assert not any(msg.valid) and len(msg.positions) == len(JOINT_NAMES)
        assert all(math.isnan(v) for p in msg.positions for v in (p.x, p.y, p.z))
        assert list(msg.confidences) == [0.0] * len(JOINT_NAMES)
        assert [c.used for c in msg.cameras] == [True, False, True, False]  # result.view_used
        assert all(math.isnan(c.mean_reprojection_error) for c in msg.cameras)
        assert all(math.isnan(p.position.x) for p in pose_result_to_pose_array(result, header).poses)


def test_markers():
    result = make_result()
    person = result.people[0]
    header = Header(frame_id="world", stamp=Time(sec=5))
    arr = pose_result_to_markers(result, header, lifetime_s=0.25, namespace="person")
    lines, spheres, label = arr.markers
    assert (lines.type, spheres.type, label.type) == (
        Marker.LINE_LIST,
        Marker.SPHERE_LIST,
        Marker.TEXT_VIEW_FACING,
    )
    assert len({lines.id, spheres.id, label.id}) == 3 and lines.ns == spheres.ns == label.ns == "person_1"
    for m in arr.markers:
        assert m.action == Marker.ADD and not m.frame_locked and m.header.frame_id == "world"
        assert (m.lifetime.sec, m.lifetime.nanosec) == (0, 250_000_000)
    good_bones = [(a, b) for a, b in BONES if person.valid[a] and person.valid[b]]
    assert len(lines.points) == 2 * len(good_bones) and len(good_bones) < len(BONES)
    assert len(spheres.points) == len(spheres.colors) == int(person.valid.sum())
    first = spheres.points[0]
    assert (first.x, first.y, first.z) == pytest.approx(tuple(person.keypoints_3d[0] / 1000.0))
    # Joint 0 has confidence 0 (red), the last joint 1 (green); the bones take the track's colour.
    assert (spheres.colors[0].r, spheres.colors[0].g) == (1.0, 0.0)
    assert (spheres.colors[-1].r, spheres.colors[-1].g) == (0.0, 1.0)
    assert lines.color == track_color(1) and not lines.colors
    assert all(math.isfinite(v) for p in lines.points + spheres.points for v in (p.x, p.y, p.z))
    # The id, above the highest valid joint.
    top = np.nanmax(person.keypoints_3d[:, 2]) / 1000.0
    assert label.text == "1" and label.color == track_color(1)
    assert label.pose.position.z == pytest.approx(top + LABEL_ABOVE_M) and label.scale.z > 0.0


def test_markers_per_track_and_deletes_for_ended_tracks():
    result = two_people_result()
    arr = pose_result_to_markers(result, Header(frame_id="world"))
    adds = [m for m in arr.markers if m.action == Marker.ADD]
    deletes = [m for m in arr.markers if m.action == Marker.DELETE]
    # One namespace per published track (confirmed, valid), three markers each.
    assert sorted({m.ns for m in adds}) == ["body_2", "body_5"]
    for ns in ("body_2", "body_5"):
        assert sorted((m.id, m.type) for m in adds if m.ns == ns) == [
            (0, Marker.LINE_LIST),
            (1, Marker.SPHERE_LIST),
            (2, Marker.TEXT_VIEW_FACING),
        ]
    colours = {m.ns: m.color for m in adds if m.type == Marker.LINE_LIST}
    assert colours["body_2"] == track_color(2) and colours["body_5"] == track_color(5)
    assert colours["body_2"] != colours["body_5"]
    assert {m.ns: m.text for m in adds if m.type == Marker.TEXT_VIEW_FACING} == {"body_2": "2", "body_5": "5"}
    spheres = {m.ns: m for m in adds if m.type == Marker.SPHERE_LIST}
    assert spheres["body_5"].points[0].x == pytest.approx(result.people[0].keypoints_3d[1, 0] / 1000.0)
    # The ended track 3: its three markers deleted.
    assert sorted((m.ns, m.id) for m in deletes) == [("body_3", 0), ("body_3", 1), ("body_3", 2)]
    # The palette is fixed by id: the same colour for a track in every set.
    assert track_color(2) == track_color(2 + len(TRACK_PALETTE)) and track_color(1) != track_color(2)


def test_markers_with_nobody_to_draw_delete_everything():
    for result in (
        make_result(people=(), tracks_ended=(4,)),
        make_result(people=(make_person(track_id=7, confirmed=False),)),  # tentative: not drawn
        make_result(people=(make_person(track_id=0, confirmed=False, invalid=range(len(JOINT_NAMES))),)),
    ):
        arr = pose_result_to_markers(result, Header())
        assert [(m.action, m.ns) for m in arr.markers] == [(Marker.DELETEALL, "")]
    # A person with no bone left to draw: that marker is a DELETE of its id, the others drawn.
    lonely = make_person(invalid=[j for j in range(len(JOINT_NAMES)) if j != 4])
    lines, spheres, label = pose_result_to_markers(make_result(people=(lonely,)), Header()).markers
    assert (lines.action, spheres.action, label.action) == (Marker.DELETE, Marker.ADD, Marker.ADD)
    assert not lines.points and len(spheres.points) == 1
    with pytest.raises(ValueError, match="bone"):
        pose_result_to_markers(make_result(), Header(), bones=[(0, 17)])
