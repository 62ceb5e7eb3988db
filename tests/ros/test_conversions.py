"""learnable_triangulation.conversions: images, cameras, rigs, stamps and pose outputs."""

from __future__ import annotations

import math
import types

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
    SUPPORTED_ENCODINGS,
    ImageConversionError,
    camera_from_camera_info,
    camera_info_to_dict,
    camera_to_camera_info,
    cameras_to_rig,
    compressed_image_to_numpy,
    decode_images,
    image_to_numpy,
    ns_to_duration,
    ns_to_stamp,
    numpy_to_compressed,
    numpy_to_image,
    pose_result_to_markers,
    pose_result_to_pose_array,
    pose_result_to_skeleton,
    quaternion_to_rotation,
    rig_to_cameras,
    rotation_to_quaternion,
    stamp_to_ns,
)
from lt_core.camera.model import Camera, CameraError
from lt_core.pipeline import PoseResult
from lt_core.skeleton import BONES, JOINT_NAMES
from lt_msgs.msg import CameraContribution, CameraRig, Skeleton3D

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


def test_truncated_jpeg_is_rejected_or_decoded_not_crashing():
    full = numpy_to_compressed(smooth_image(), format="jpeg").data
    for n in (10, len(full) // 4, len(full) // 2):
        try:
            img, order = compressed_image_to_numpy(CompressedImage(format="jpeg", data=bytes(full[:n])))
        except ImageConversionError:
            continue
        assert img.shape == (48, 64, 3) and order == "bgr"  # libjpeg may fill in a partial image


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
    """CameraInfo fields of a calibrated camera (any model, binning, roi)."""
    width, height = draw(st.integers(8, 3000)), draw(st.integers(8, 3000))
    bx, by = draw(st.integers(0, 2)), draw(st.integers(0, 2))  # 0 and 1 both mean no binning
    fx, fy = draw(st.floats(50, 5000)), draw(st.floats(50, 5000))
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


def make_result(unit="mm", n_views=4):
    j = len(JOINT_NAMES)
    kp = np.arange(j * 3, dtype=np.float64).reshape(j, 3) * 10.0 + 1000.0
    valid = np.ones(j, dtype=bool)
    valid[[3, 9]] = False
    kp[~valid] = np.nan
    conf = np.linspace(0.0, 1.0, j)
    return PoseResult(
        keypoints_3d=kp,
        confidences=conf,
        valid=valid,
        keypoints_2d=np.full((n_views, j, 2), np.nan),
        view_used=np.array([True, False, True, False])[:n_views],
        view_status=["ok", "missing", "ok", "no_person"][:n_views],
        reprojection_errors=np.array([1.5, np.nan, 0.25, np.nan])[:n_views],
        boxes=np.full((n_views, 4), np.nan),
        box_source="coarse",
        method="algebraic",
        model="h36m_algebraic",
        unit=unit,
    )


def test_pose_array_in_metres_with_nan_for_invalid():
    result = make_result()
    header = Header(frame_id="world", stamp=Time(sec=5))
    msg = pose_result_to_pose_array(result, header)
    assert msg.header.frame_id == "world" and len(msg.poses) == len(JOINT_NAMES)
    for j, pose in enumerate(msg.poses):
        xyz = [pose.position.x, pose.position.y, pose.position.z]
        if result.valid[j]:
            np.testing.assert_allclose(xyz, result.keypoints_3d[j] / 1000.0)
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
    header = Header(frame_id="world", stamp=Time(sec=5, nanosec=7))
    msg = pose_result_to_skeleton(result, header, ["c0", "c1", "c2", "c3"], "my_model", latency_ns=42_000_000)
    msg = deserialize_message(serialize_message(msg), Skeleton3D)
    assert list(msg.joint_names) == list(JOINT_NAMES)
    assert msg.positions[0].x == pytest.approx(1.0) and math.isnan(msg.positions[3].x)
    assert list(msg.valid) == result.valid.tolist()
    np.testing.assert_allclose(msg.confidences, result.confidences, atol=1e-7)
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
    result.view_status[2] = "bad_image"
    msg = pose_result_to_skeleton(result, Header(), ["a", "b", "c", "d"], "m", 0)
    assert msg.cameras[2].state == CameraContribution.STATE_BAD_IMAGE
    with pytest.raises(ValueError, match="3 camera names for a result with 4 views"):
        pose_result_to_skeleton(result, Header(), ["a", "b", "c"], "m", 0)
    result.view_status[0] = "exploded"
    with pytest.raises(ValueError, match="unknown view status 'exploded'"):
        pose_result_to_skeleton(result, Header(), ["a", "b", "c", "d"], "m", 0)


def test_markers():
    result = make_result()
    header = Header(frame_id="world", stamp=Time(sec=5))
    arr = pose_result_to_markers(result, header, lifetime_s=0.25, namespace="person")
    lines, spheres = arr.markers
    assert (lines.type, spheres.type) == (Marker.LINE_LIST, Marker.SPHERE_LIST)
    assert lines.id != spheres.id and lines.ns == spheres.ns == "person"
    for m in arr.markers:
        assert m.action == Marker.ADD and not m.frame_locked and m.header.frame_id == "world"
        assert (m.lifetime.sec, m.lifetime.nanosec) == (0, 250_000_000)
        assert len(m.colors) == len(m.points)
    good_bones = [(a, b) for a, b in BONES if result.valid[a] and result.valid[b]]
    assert len(lines.points) == 2 * len(good_bones) and len(good_bones) < len(BONES)
    assert len(spheres.points) == int(result.valid.sum())
    first = spheres.points[0]
    assert (first.x, first.y, first.z) == pytest.approx(tuple(result.keypoints_3d[0] / 1000.0))
    # Joint 0 has confidence 0 (red), the last joint 1 (green).
    assert (spheres.colors[0].r, spheres.colors[0].g) == (1.0, 0.0)
    assert (spheres.colors[-1].r, spheres.colors[-1].g) == (0.0, 1.0)
    assert all(math.isfinite(v) for p in lines.points + spheres.points for v in (p.x, p.y, p.z))


def test_markers_with_nothing_valid_delete_their_ids():
    result = make_result()
    result.valid[:] = False
    arr = pose_result_to_markers(result, Header())
    assert [m.action for m in arr.markers] == [Marker.DELETE, Marker.DELETE]
    assert all(not m.points for m in arr.markers)
    with pytest.raises(ValueError, match="bone"):
        pose_result_to_markers(make_result(), Header(), bones=[(0, 17)])
