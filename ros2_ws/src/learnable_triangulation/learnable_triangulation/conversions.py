"""Conversions between ROS messages and lt_core / numpy types (the package's ROS boundary).

Units are converted once, at this boundary: lt_core works in the model's unit (millimetres for
every preset), messages are in metres (REP-103). Cameras from CameraInfo and rigs are converted
to the model's unit when the node builds them (``Camera.with_unit``); results to metres only
here, in the functions that build messages. All unit changes go through ``lt_core.units``.

Per-view statuses (``lt_core.pipeline.ViewStatus``) map to CameraContribution states and
diagnostic levels in one table, ``VIEW_STATUS_ROS``.

Images
    ``image_to_numpy`` decodes ``sensor_msgs/Image`` without cv_bridge (absent from pip-based
    ROS). rgb8 / bgr8 / mono8 (and rgba8 / bgra8) are returned as a zero-copy, read-only view
    of ``msg.data``: copy the array before writing into it. The view keeps the message's buffer
    alive, so it stays valid after the message goes out of scope. Packed YUV 4:2:2 is converted
    to RGB (a new array). Every malformed message raises ``ImageConversionError`` naming the
    encoding and sizes, so a node can report a bad camera instead of crashing.
    ``compressed_image_to_numpy`` reads JPEG and PNG; their size is read from the header
    (``compressed_image_size``) and checked before anything is decoded, so a decompression bomb
    (a few kB that decode to gigabytes) costs nothing. No image over ``MAX_IMAGE_PIXELS`` is
    decoded, and ``decode_views`` decodes no image larger than its camera.

Poses
    ``CameraCalibration.pose`` is the pose of the camera's optical frame in the world:
    position = camera centre, orientation = R^T (R = lt_core's world-to-camera rotation).

People
    A ``PoseResult`` holds every person of a set. ``pose_result_to_people`` gives the
    ``lt_msgs/People`` of the published ones (``published_people``: valid, of a confirmed track,
    by track id) and the tracks that ended; ``pose_result_to_skeleton`` and
    ``pose_result_to_pose_array`` give the primary person (``PoseResult.primary``), or an
    all-invalid one when nobody valid is seen; ``pose_result_to_markers`` draws the published
    people, one namespace and colour per track. Every Skeleton3D comes from ``person_to_skeleton``.

Invalid joints
    PoseArray and Skeleton3D keep one entry per joint (the index is the joint), with NaN
    positions for invalid joints. RViz's PoseArray display refuses whole messages that contain
    NaN, so visualise with ``pose_result_to_markers``, which only draws valid joints.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import Executor
from typing import NamedTuple

import cv2
import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, RegionOfInterest
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from learnable_triangulation.set_processor import View, size_mismatch
from lt_core.camera.model import Camera, CameraError
from lt_core.pipeline import PersonPose, PoseResult, ViewStatus
from lt_core.skeleton import BONES
from lt_core.sync import NS_PER_S, stamp_ns
from lt_core.units import from_metres, to_metres
from lt_msgs.msg import CameraCalibration, CameraContribution, CameraRig, People, Person, Skeleton3D

__all__ = [
    "ImageConversionError",
    "MAX_IMAGE_PIXELS",
    "SUPPORTED_ENCODINGS",
    "VIEW_STATUS_ROS",
    "image_to_numpy",
    "compressed_image_to_numpy",
    "compressed_image_size",
    "image_size",
    "decode_images",
    "decode_views",
    "numpy_to_image",
    "numpy_to_compressed",
    "camera_info_to_dict",
    "camera_from_camera_info",
    "camera_to_camera_info",
    "rotation_to_quaternion",
    "quaternion_to_rotation",
    "rig_to_cameras",
    "cameras_to_rig",
    "stamp_to_ns",
    "ns_to_stamp",
    "ns_to_duration",
    "keypoints_in_metres",
    "nobody",
    "primary_person",
    "published_people",
    "body_id",
    "person_to_skeleton",
    "pose_result_to_pose_array",
    "pose_result_to_skeleton",
    "pose_result_to_people",
    "pose_result_to_markers",
    "track_color",
]


class ImageConversionError(ValueError):
    """An image message that cannot be decoded (unknown encoding, bad sizes, corrupt data)."""


# The largest image decoded: 100 megapixels, 300 MB as BGR, beyond any camera a pose pipeline
# runs on (the largest machine-vision sensors have about 150). OpenCV's own limit is 2^30 pixels
# (3 GB), far too late for a node that decodes every camera's images each set.
MAX_IMAGE_PIXELS = 100_000_000


# encoding -> (bytes per pixel, what image_to_numpy returns). Names as in ROS
# sensor_msgs/image_encodings.hpp; "yuv422" is UYVY byte order there, "yuv422_yuy2" is YUYV.
_ENCODINGS = {
    "rgb8": (3, "rgb"),
    "bgr8": (3, "bgr"),
    "rgba8": (4, "rgb"),
    "bgra8": (4, "bgr"),
    "mono8": (1, "mono"),
    "uyvy": (2, "rgb"),
    "yuv422": (2, "rgb"),
    "yuyv": (2, "rgb"),
    "yuv422_yuy2": (2, "rgb"),
}
SUPPORTED_ENCODINGS: tuple[str, ...] = tuple(_ENCODINGS)
_YUV_TO_RGB = {
    "uyvy": cv2.COLOR_YUV2RGB_UYVY,
    "yuv422": cv2.COLOR_YUV2RGB_UYVY,
    "yuyv": cv2.COLOR_YUV2RGB_YUY2,
    "yuv422_yuy2": cv2.COLOR_YUV2RGB_YUY2,
}
_RGB_TO_YUV = {
    "uyvy": cv2.COLOR_RGB2YUV_UYVY,
    "yuv422": cv2.COLOR_RGB2YUV_UYVY,
    "yuyv": cv2.COLOR_RGB2YUV_YUY2,
    "yuv422_yuy2": cv2.COLOR_RGB2YUV_YUY2,
}


def _byte_view(data) -> np.ndarray:
    """Flat uint8 view of a message's data field (array.array or bytes after rclpy's setter)."""
    try:
        return np.frombuffer(data, dtype=np.uint8)
    except (TypeError, ValueError):
        # A plain sequence (never produced by rclpy, but cheap to accept): copy it.
        try:
            return np.asarray(data, dtype=np.uint8).reshape(-1)
        except (TypeError, ValueError, OverflowError) as exc:
            raise ImageConversionError(f"image data is not a byte buffer: {exc}") from None


def _unsupported(encoding) -> ImageConversionError:
    return ImageConversionError(
        f"unsupported image encoding {encoding!r} (supported: {', '.join(SUPPORTED_ENCODINGS)})"
    )


def image_to_numpy(msg: Image) -> tuple[np.ndarray, str]:
    """Decode a ``sensor_msgs/Image``.

    Returns:
        (array, order): (H, W, 3) uint8 with order "rgb" or "bgr", or (H, W) uint8 with order
        "mono" for mono8. 8-bit colour and mono images are a read-only view of ``msg.data`` (row
        padding of ``step`` skipped by strides, alpha of rgba8/bgra8 by a slice); YUV 4:2:2 is
        converted to a new RGB array.

    Raises:
        ImageConversionError: unknown encoding, zero size, more than ``MAX_IMAGE_PIXELS``,
            ``step`` below one row of pixels, data size not ``step * height``, odd width for
            YUV 4:2:2.
    """
    encoding = msg.encoding
    spec = _ENCODINGS.get(encoding)
    if spec is None:
        raise _unsupported(encoding)
    bpp, order = spec
    width, height, step = int(msg.width), int(msg.height), int(msg.step)
    if width <= 0 or height <= 0:
        raise ImageConversionError(f"{encoding} image has zero size ({width}x{height})")
    _check_pixels(f"{encoding} image", width, height)
    row = width * bpp
    if step < row:
        raise ImageConversionError(
            f"{encoding} image {width}x{height}: step {step} is less than width * {bpp} = {row} bytes"
        )
    if bpp == 2 and width % 2:
        # 4:2:2 shares one chroma pair between two horizontal pixels.
        raise ImageConversionError(f"{encoding} image has odd width {width}: YUV 4:2:2 needs an even width")
    data = _byte_view(msg.data)
    expected = step * height
    if data.size != expected:
        what = "truncated" if data.size < expected else "too long"
        raise ImageConversionError(
            f"{encoding} image {width}x{height}, step {step}: data is {what}, "
            f"{data.size} bytes instead of step * height = {expected}"
        )
    rows = data.reshape(height, step)[:, :row]
    if bpp == 1:
        img = rows
    else:
        img = rows.reshape(height, width, bpp)
    if bpp == 2:
        # cvtColor accepts the strided view (row padding) and writes a fresh contiguous array.
        return cv2.cvtColor(img, _YUV_TO_RGB[encoding]), order
    if bpp == 4:
        img = img[:, :, :3]
    if img.flags.writeable:
        # The view aliases the message buffer: a consumer writing into it would change the message.
        img = img.view()
        img.flags.writeable = False
    return img, order


def _check_pixels(what: str, width: int, height: int) -> None:
    if width * height > MAX_IMAGE_PIXELS:
        raise ImageConversionError(
            f"{what} is {width}x{height}, {width * height / 1e6:.4g} megapixels: more than "
            f"MAX_IMAGE_PIXELS ({MAX_IMAGE_PIXELS / 1e6:g} megapixels), not decoded"
        )


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_MAX_SIDE = 2**31 - 1  # the PNG specification's limit on width and height
# JPEG start-of-frame markers (baseline, extended, progressive, lossless; Huffman and arithmetic).
# 0xC4 (DHT), 0xC8 (reserved) and 0xCC (DAC) share the range but are not frames.
_JPEG_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}
# Markers without a length field: TEM and the restart markers RST0..7.
_JPEG_STANDALONE = frozenset([0x01, *range(0xD0, 0xD8)])
_JPEG_EOI = b"\xff\xd9"


def _png_size(data: bytes) -> tuple[int, int]:
    """Width and height from the PNG's IHDR chunk, after checking that the data reaches its end
    (the IEND chunk)."""
    # The IHDR chunk comes first: length 13, "IHDR", width, height (big-endian uint32), ...
    if len(data) < 33:  # signature, chunk length and type, 13 bytes of IHDR, its CRC
        raise ValueError(f"PNG truncated in its header ({len(data)} bytes)")
    if data[8:16] != b"\x00\x00\x00\x0dIHDR":
        raise ValueError("PNG does not start with its IHDR chunk")
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if not (0 < width <= _PNG_MAX_SIDE and 0 < height <= _PNG_MAX_SIDE):
        raise ValueError(f"PNG header gives an invalid size {width}x{height}")
    # libpng fails on a truncated PNG too, but only says "corrupt" (and allocates the image first).
    if data.rfind(b"IEND", 33) < 0:
        raise ValueError("PNG is truncated: no IEND chunk")
    return width, height


def _jpeg_size(data: bytes) -> tuple[int, int]:
    """Width and height from the JPEG's frame header (SOFn), after checking that the data holds
    a scan and ends it: libjpeg decodes a truncated JPEG without error, filling the missing part
    with grey, which would give the pipeline a broken image."""
    n, i = len(data), 2
    size = None
    while True:
        if i >= n:
            raise ValueError(f"JPEG truncated in its headers at byte {n}")
        if data[i] != 0xFF:
            raise ValueError(f"JPEG has no marker at byte {i} (corrupt headers)")
        while i < n and data[i] == 0xFF:  # a marker may be preceded by fill bytes 0xFF
            i += 1
        if i >= n:
            raise ValueError(f"JPEG truncated in its headers at byte {n}")
        marker = data[i]
        i += 1
        if marker in _JPEG_STANDALONE:
            continue
        if marker == 0xDA:  # SOS: the entropy-coded data follows
            if size is None:
                raise ValueError("JPEG has no frame header (SOF) before its scan")
            break
        if marker in (0x00, 0xD8, 0xD9):
            raise ValueError(f"JPEG has an unexpected marker 0xFF{marker:02X} at byte {i - 2}")
        if i + 2 > n:
            raise ValueError(f"JPEG truncated in its headers at byte {n}")
        length = int.from_bytes(data[i : i + 2], "big")  # counts its own two bytes
        if length < 2:
            raise ValueError(f"JPEG segment 0xFF{marker:02X} at byte {i - 2} has length {length}")
        if marker in _JPEG_SOF and size is None:
            if length < 8 or i + 7 > n:
                raise ValueError(f"JPEG frame header at byte {i - 2} is truncated")
            height = int.from_bytes(data[i + 3 : i + 5], "big")
            width = int.from_bytes(data[i + 5 : i + 7], "big")
            if width == 0 or height == 0:
                # Height 0 means "given by a DNL marker after the scan", which libjpeg rejects.
                raise ValueError(f"JPEG frame header gives the size {width}x{height}")
            size = (width, height)
        i += length
    # Entropy-coded data cannot contain 0xFF 0xD9 (a 0xFF there is followed by 0x00 or a restart
    # marker), so an end-of-image marker after the first scan is the end of the image; trailing
    # bytes after it are allowed, as libjpeg ignores them.
    if data.rfind(_JPEG_EOI, i) < 0:
        raise ValueError("JPEG is truncated: no end-of-image marker after its scan")
    return size


def _compressed_size(data: np.ndarray, fmt) -> tuple[int, int]:
    return _compressed_header(data, fmt)[1:]


def _compressed_header(data: np.ndarray, fmt) -> tuple[str, int, int]:
    """("jpeg" or "png", width, height) from the header of compressed image data."""
    if data.size == 0:
        raise ImageConversionError(f"compressed image (format {fmt!r}) has no data")
    # bytes for their C-speed search (a copy: microseconds against the milliseconds of a decode).
    buf = data.tobytes()
    try:
        if buf.startswith(_PNG_SIGNATURE):
            return ("png", *_png_size(buf))
        if buf.startswith(b"\xff\xd8"):
            return ("jpeg", *_jpeg_size(buf))
        raise ValueError(
            "neither JPEG nor PNG data (the formats of image_transport's compressed transport; "
            "compressedDepth images are not 8-bit images)"
        )
    except ValueError as exc:
        raise ImageConversionError(
            f"compressed image (format {fmt!r}, {data.size} bytes) could not be decoded: {exc}"
        ) from None


def compressed_image_size(msg: CompressedImage) -> tuple[int, int]:
    """(width, height) of a JPEG or PNG ``sensor_msgs/CompressedImage``, read from its header
    without decoding it (the PNG's IHDR chunk; the JPEG's frame header, found by a scan of its
    marker segments).

    Raises:
        ImageConversionError: no data, neither JPEG nor PNG, a header that is truncated or
            corrupt, or data that stops before the image's end (a JPEG without end-of-image
            marker after its scan, a PNG without IEND chunk).
    """
    return _compressed_size(_byte_view(msg.data), msg.format)


def image_size(msg: Image | CompressedImage) -> tuple[int, int]:
    """(width, height) an image message decodes to, without decoding it: a raw ``Image``'s
    fields (checked when decoded), a ``CompressedImage``'s header (``compressed_image_size``)."""
    return _message_header(msg)[1:]


def _message_header(msg: Image | CompressedImage) -> tuple[str, int, int]:
    """(kind, width, height) of an image message without decoding it; kind "raw", "jpeg" or "png"."""
    if isinstance(msg, CompressedImage):
        return _compressed_header(_byte_view(msg.data), msg.format)
    return "raw", int(msg.width), int(msg.height)


# cv2.imdecode's reduced decodes: IMREAD_REDUCED_GRAYSCALE_f is the bare scale bit (GRAYSCALE is 0),
# so with IMREAD_ANYCOLOR a grey JPEG stays grey and a colour one colour. The JPEG decoder scales in
# its DCT, doing a fraction of the work.
_REDUCED_DECODE_BITS = {
    2: cv2.IMREAD_REDUCED_GRAYSCALE_2,
    4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
    8: cv2.IMREAD_REDUCED_GRAYSCALE_8,
}
REDUCTIONS = (1, *_REDUCED_DECODE_BITS)


def compressed_image_to_numpy(msg: CompressedImage, reduction: int = 1) -> tuple[np.ndarray, str]:
    """Decode a JPEG or PNG ``sensor_msgs/CompressedImage`` (what image_transport's compressed
    transport publishes); a JPEG at ``1 / reduction`` of its size if asked (2, 4 or 8: libjpeg's
    DCT scaling, ``ceil(W / reduction)`` x ``ceil(H / reduction)``, the image of
    ``Camera.reduced(reduction)``); PNGs ignore it (OpenCV would decode them whole, then resize).

    Returns (H, W, 3) uint8 "bgr" or (H, W) uint8 "mono"; 16-bit images are scaled to 8 bit
    and alpha is dropped. Pixels are as stored: an EXIF orientation is not applied (the
    calibration describes the sensor's pixel grid). The size is read from the header first
    (``compressed_image_size``): an image over ``MAX_IMAGE_PIXELS`` is not decoded.
    image_transport's ``compressedDepth`` format (a header before the PNG) is not an 8-bit image
    and is rejected, as is any format but JPEG and PNG.

    Raises:
        ImageConversionError: empty, truncated or corrupt data, another format, too large.
    """
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {REDUCTIONS}, got {reduction!r}")
    data = _byte_view(msg.data)
    kind, width, height = _compressed_header(data, msg.format)
    what = f"compressed image (format {msg.format!r}, {data.size} bytes)"
    _check_pixels(what, width, height)
    flags = cv2.IMREAD_ANYCOLOR | cv2.IMREAD_IGNORE_ORIENTATION
    expected = (height, width)
    if kind == "jpeg" and reduction > 1:  # OpenCV would decode a PNG whole, then resize it
        flags |= _REDUCED_DECODE_BITS[reduction]
        expected = (-(-height // reduction), -(-width // reduction))
    try:
        # ANYCOLOR keeps grey images single-channel; without ANYDEPTH the result is 8 bit.
        img = cv2.imdecode(data, flags)
    except cv2.error as exc:
        raise ImageConversionError(f"{what} could not be decoded: {exc}") from None
    if img is None or img.size == 0:
        raise ImageConversionError(f"{what} could not be decoded: corrupt or unsupported data")
    if img.shape[:2] != expected:
        raise ImageConversionError(
            f"{what} decoded to {img.shape[1]}x{img.shape[0]}, its header says {width}x{height}"
            + (f" (at 1/{reduction}: {expected[1]}x{expected[0]})" if expected != (height, width) else "")
        )
    if img.ndim == 2:
        return img, "mono"
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR), "bgr"
    if img.shape[2] == 3:
        return img, "bgr"
    raise ImageConversionError(f"compressed image (format {msg.format!r}) decoded to {img.shape[2]} channels")


def decode_images(
    msgs: Sequence[Image | CompressedImage],
    pool: Executor | None = None,
    reductions: Sequence[int] | None = None,
) -> list[tuple[np.ndarray, str] | ImageConversionError]:
    """Decode a set's images, side by side on ``pool`` (a ``concurrent.futures`` executor) if
    given; JPEGs at the ``reductions`` (one per message, ``compressed_image_to_numpy``) if given.

    Returns, per message in order, ``(image, channel order)`` as ``image_to_numpy`` /
    ``compressed_image_to_numpy`` give it, or the ``ImageConversionError`` that says why there is
    none: one bad camera does not cost the others their images.
    """
    reductions = [1] * len(msgs) if reductions is None else list(reductions)
    if pool is not None:
        return list(pool.map(_decode_or_error, msgs, reductions))
    return [_decode_or_error(m, r) for m, r in zip(msgs, reductions, strict=True)]


def _decode_or_error(
    msg: Image | CompressedImage, reduction: int = 1
) -> tuple[np.ndarray, str] | ImageConversionError:
    try:
        if isinstance(msg, CompressedImage):
            return compressed_image_to_numpy(msg, reduction)
        return image_to_numpy(msg)
    except ImageConversionError as exc:
        return exc


def decode_views(
    msgs: Sequence[Image | CompressedImage | None],
    cameras: Sequence[Camera | None],
    absent: Sequence[ViewStatus],
    pool: Executor | None = None,
    reductions: Sequence[int] | None = None,
) -> list[View]:
    """A set's ``set_processor.View``s, one per camera: its decoded image and camera.

    Args:
        msgs: per camera its image message, None where the set has none.
        cameras: per camera its calibration, None where it has no usable one: such an image is
            not decoded (nothing could use it) and the view is bad_calibration.
        absent: per camera the status of a view without message (missing or stale).
        pool: decodes the images side by side (see ``decode_images``).
        reductions: per camera the factor its image may be decoded smaller by (1, 2, 4, 8;
            ``PosePipeline.input_reduction``): a JPEG of the camera's size then has the reduced
            image, the camera ``camera.reduced(factor)`` and ``reduction = factor``; PNG and raw
            images (reducing them would cost a resize) and encoder crops are decoded whole.

    An image that cannot be decoded gives a bad_image view whose reason is the error. An image
    larger than its camera in width or height (its size read from the message, see
    ``image_size``) is not decoded: it gives the bad_calibration view the pipeline would give it
    (it pads only smaller images, the encoder crops of the calibrated frame), with the same
    reason ("image is WxH but camera_info says ...") and "(not decoded)", so a decompression bomb
    costs nothing.
    """
    views: list[View | None] = [None] * len(msgs)
    requested = [1] * len(msgs) if reductions is None else list(reductions)
    wanted, factors = [], [1] * len(msgs)
    for i, (msg, camera) in enumerate(zip(msgs, cameras, strict=True)):
        if msg is None:
            views[i] = View.unusable(absent[i], camera=camera)
        elif camera is None:
            views[i] = View.unusable(ViewStatus.BAD_CALIBRATION)
        else:
            try:
                kind, width, height = _message_header(msg)
            except ImageConversionError as exc:
                views[i] = View.unusable(ViewStatus.BAD_IMAGE, str(exc), camera=camera)
                continue
            if width > camera.width or height > camera.height:
                reason = f"{size_mismatch(width, height, camera)} (not decoded)"
                views[i] = View.unusable(ViewStatus.BAD_CALIBRATION, reason, camera=camera)
                continue
            # An encoder's crop (padded by the pipeline up to its max_pad_px) is judged at full
            # size, where that tolerance is meant.
            if kind == "jpeg" and (width, height) == camera.image_size:
                factors[i] = requested[i]
            wanted.append(i)
    decoded = decode_images([msgs[i] for i in wanted], pool, [factors[i] for i in wanted])
    for i, out in zip(wanted, decoded):
        if isinstance(out, ImageConversionError):
            views[i] = View.unusable(ViewStatus.BAD_IMAGE, str(out), camera=cameras[i])
        else:
            camera = cameras[i].reduced(factors[i])
            views[i] = View(image=out[0], camera=camera, order=out[1], reduction=factors[i])
    return views


def _header(header: Header | None) -> Header:
    return Header() if header is None else header


def numpy_to_image(array: np.ndarray, encoding: str, header: Header | None = None) -> Image:
    """Build a ``sensor_msgs/Image`` from a uint8 array (for players and tests).

    Shapes: (H, W, 3) for rgb8/bgr8, (H, W, 4) for rgba8/bgra8, (H, W) for mono8. For the YUV
    4:2:2 encodings either the packed (H, W, 2) bytes or an (H, W, 3) RGB image, which is
    encoded with OpenCV. Rows are written without padding (``step = width * bytes per pixel``).
    """
    spec = _ENCODINGS.get(encoding)
    if spec is None:
        raise _unsupported(encoding)
    bpp, _ = spec
    array = np.asarray(array)
    if array.dtype != np.uint8:
        raise ImageConversionError(f"numpy_to_image needs a uint8 array, got {array.dtype}")
    if bpp == 2 and array.ndim == 3 and array.shape[2] == 3:
        if array.shape[1] % 2:
            raise ImageConversionError(
                f"{encoding} image has odd width {array.shape[1]}: YUV 4:2:2 needs an even width"
            )
        array = cv2.cvtColor(np.ascontiguousarray(array), _RGB_TO_YUV[encoding])
    expected = "(H, W)" if bpp == 1 else f"(H, W, {bpp})"
    shape_ok = array.ndim == 2 if bpp == 1 else (array.ndim == 3 and array.shape[2] == bpp)
    if not shape_ok or array.shape[0] == 0 or array.shape[1] == 0:
        raise ImageConversionError(f"{encoding} needs a non-empty {expected} array, got shape {array.shape}")
    height, width = array.shape[:2]
    msg = Image()
    msg.header = _header(header)
    msg.height, msg.width = height, width
    msg.encoding = encoding
    msg.is_bigendian = 0
    msg.step = width * bpp
    # bytes, not the array: rclpy's setter iterates numpy arrays element by element (~170x slower).
    msg.data = np.ascontiguousarray(array).tobytes()
    return msg


def numpy_to_compressed(
    array_bgr: np.ndarray, format: str = "jpeg", quality: int = 90, header: Header | None = None
) -> CompressedImage:
    """Encode a uint8 (H, W, 3) BGR or (H, W) grey array as a ``sensor_msgs/CompressedImage``.

    ``format``: "jpeg" (``quality`` 0..100) or "png" (``quality`` ignored); written into the
    message's ``format`` field.
    """
    fmt = format.lower()
    if fmt in ("jpeg", "jpg"):
        ext, params = ".jpg", [cv2.IMWRITE_JPEG_QUALITY, int(quality)]
    elif fmt == "png":
        ext, params = ".png", []
    else:
        raise ImageConversionError(f"compressed format must be 'jpeg' or 'png', got {format!r}")
    array_bgr = np.asarray(array_bgr)
    grey_or_bgr = array_bgr.ndim == 2 or (array_bgr.ndim == 3 and array_bgr.shape[2] == 3)
    if array_bgr.dtype != np.uint8 or not grey_or_bgr or array_bgr.size == 0:
        raise ImageConversionError(
            f"numpy_to_compressed needs a non-empty uint8 (H, W, 3) or (H, W) array, "
            f"got {array_bgr.dtype} {array_bgr.shape}"
        )
    ok, buf = cv2.imencode(ext, array_bgr, params)
    if not ok:
        raise ImageConversionError(f"OpenCV could not encode a {array_bgr.shape} image as {format}")
    msg = CompressedImage()
    msg.header = _header(header)
    msg.format = fmt if fmt != "jpg" else "jpeg"
    msg.data = buf.tobytes()
    return msg


# --- cameras ----------------------------------------------------------------------------------


def camera_info_to_dict(msg: CameraInfo) -> dict:
    """The fields of a ``CameraInfo`` as plain Python values (what ``Camera.from_camera_info`` reads)."""
    roi = msg.roi
    return {
        "width": int(msg.width),
        "height": int(msg.height),
        "distortion_model": str(msg.distortion_model),
        "d": [float(x) for x in msg.d],
        "k": [float(x) for x in msg.k],
        "r": [float(x) for x in msg.r],
        "p": [float(x) for x in msg.p],
        "binning_x": int(msg.binning_x),
        "binning_y": int(msg.binning_y),
        "roi": {
            "x_offset": int(roi.x_offset),
            "y_offset": int(roi.y_offset),
            "height": int(roi.height),
            "width": int(roi.width),
            "do_rectify": bool(roi.do_rectify),
        },
    }


def camera_from_camera_info(
    msg: CameraInfo, *, name: str = "", R=None, t=None, unit: str = "m", use_rectified: bool = False
) -> Camera:
    """lt_core ``Camera`` of the images that come with ``msg``.

    ``R``, ``t``: world-to-camera pose of the raw optical frame, ``t`` in ``unit`` (default: the
    world is the optical frame). Invalid calibrations raise lt_core's ``CameraError``.
    """
    return Camera.from_camera_info(
        camera_info_to_dict(msg), R=R, t=t, name=name, unit=unit, use_rectified=use_rectified
    )


def camera_to_camera_info(camera: Camera, header: Header | None = None) -> CameraInfo:
    """``CameraInfo`` of a camera's intrinsics (the pose is not part of CameraInfo)."""
    fields = camera.to_camera_info()
    msg = CameraInfo()
    msg.header = _header(header)
    msg.width, msg.height = fields["width"], fields["height"]
    msg.distortion_model = fields["distortion_model"]
    msg.d = [float(x) for x in fields["d"]]
    msg.k = [float(x) for x in fields["k"]]
    msg.r = [float(x) for x in fields["r"]]
    msg.p = [float(x) for x in fields["p"]]
    msg.binning_x, msg.binning_y = fields["binning_x"], fields["binning_y"]
    msg.roi = RegionOfInterest(**fields["roi"])
    return msg


# Quaternion (x, y, z, w) conventions of geometry_msgs: Hamilton, unit norm, rotating vectors
# from the child frame into the parent frame.
_QUATERNION_NORM_TOL = 1e-3


def rotation_to_quaternion(R) -> tuple[float, float, float, float]:
    """(x, y, z, w) unit quaternion of a rotation matrix, w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"R must be a finite (3, 3) rotation matrix, got shape {R.shape}")
    # Branch on the largest of the four squared components so the divisor is never small.
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    diag = (trace, R[0, 0], R[1, 1], R[2, 2])
    k = int(np.argmax(diag))
    if k == 0:
        w = 0.5 * math.sqrt(max(1.0 + trace, 0.0))
        f = 0.25 / w
        x, y, z = (R[2, 1] - R[1, 2]) * f, (R[0, 2] - R[2, 0]) * f, (R[1, 0] - R[0, 1]) * f
    elif k == 1:
        x = 0.5 * math.sqrt(max(1.0 + R[0, 0] - R[1, 1] - R[2, 2], 0.0))
        f = 0.25 / x
        w, y, z = (R[2, 1] - R[1, 2]) * f, (R[0, 1] + R[1, 0]) * f, (R[0, 2] + R[2, 0]) * f
    elif k == 2:
        y = 0.5 * math.sqrt(max(1.0 - R[0, 0] + R[1, 1] - R[2, 2], 0.0))
        f = 0.25 / y
        w, x, z = (R[0, 2] - R[2, 0]) * f, (R[0, 1] + R[1, 0]) * f, (R[1, 2] + R[2, 1]) * f
    else:
        z = 0.5 * math.sqrt(max(1.0 - R[0, 0] - R[1, 1] + R[2, 2], 0.0))
        f = 0.25 / z
        w, x, y = (R[1, 0] - R[0, 1]) * f, (R[0, 2] + R[2, 0]) * f, (R[1, 2] + R[2, 1]) * f
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(v) for v in q)


def quaternion_to_rotation(x: float, y: float, z: float, w: float) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion; ``CameraError`` unless it is finite and unit
    length within 1e-3 (then it is normalised: calibration files round their digits)."""
    q = np.array([x, y, z, w], dtype=np.float64)
    n = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else float("nan")
    if not math.isfinite(n) or abs(n - 1.0) > _QUATERNION_NORM_TOL:
        raise CameraError(
            f"orientation quaternion (x, y, z, w) = {q.tolist()} is not a unit quaternion (norm {n})"
        )
    x, y, z, w = q / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rig_to_cameras(msg: CameraRig, unit: str = "m") -> dict[str, Camera]:
    """Cameras of a ``lt_msgs/CameraRig``, keyed by name, world = ``msg.header.frame_id``,
    translations in ``unit``. Raises ``CameraError`` for invalid entries (naming the camera),
    ``ValueError`` for empty or duplicate names."""
    cameras: dict[str, Camera] = {}
    for i, cal in enumerate(msg.cameras):
        name = cal.name
        if not name:
            raise ValueError(f"rig camera {i} has an empty name")
        if name in cameras:
            raise ValueError(f"rig has two cameras named {name!r}")
        p, q = cal.pose.position, cal.pose.orientation
        try:
            R_optical_in_world = quaternion_to_rotation(q.x, q.y, q.z, q.w)
            centre = from_metres(np.array([p.x, p.y, p.z], dtype=np.float64), unit)
            if not np.all(np.isfinite(centre)):
                raise CameraError(f"pose position is not finite: {centre.tolist()}")
            R = R_optical_in_world.T
            cameras[name] = camera_from_camera_info(cal.info, name=name, R=R, t=-R @ centre, unit=unit)
        except CameraError as exc:
            raise CameraError(f"rig camera {name!r}: {exc}") from None
    return cameras


def cameras_to_rig(
    cameras: Mapping[str, Camera] | Iterable[Camera],
    header: Header,
    optical_frame: str = "{name}_optical_frame",
) -> CameraRig:
    """``lt_msgs/CameraRig`` of cameras (a name -> Camera mapping, or Cameras named by ``.name``).

    ``header.frame_id`` is the world frame the cameras' poses are given in; each
    ``info.header`` gets the rig's stamp and frame ``optical_frame.format(name=...)``.
    """
    items = list(cameras.items()) if isinstance(cameras, Mapping) else [(c.name, c) for c in cameras]
    msg = CameraRig()
    msg.header = header
    seen = set()
    for name, cam in items:
        if not isinstance(cam, Camera):
            raise TypeError(f"camera {name!r} must be an lt_core Camera, got {type(cam).__name__}")
        if not name or name in seen:
            raise ValueError(f"camera names must be distinct and non-empty, got {name!r} twice or empty")
        seen.add(name)
        info_header = Header(stamp=header.stamp, frame_id=optical_frame.format(name=name))
        cal = CameraCalibration()
        cal.name = name
        cal.info = camera_to_camera_info(cam, info_header)
        cx, cy, cz = (float(v) for v in to_metres(cam.center, cam.unit))
        qx, qy, qz, qw = rotation_to_quaternion(cam.R.T)
        cal.pose = Pose(position=Point(x=cx, y=cy, z=cz), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))
        msg.cameras.append(cal)
    return msg


# --- time -------------------------------------------------------------------------------------

_INT32_MAX = 2**31 - 1


def stamp_to_ns(stamp: Time) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time`` (exact; no float rounding)."""
    return stamp_ns(stamp.sec, stamp.nanosec)


def _split_ns(ns, what: str, allow_negative: bool) -> tuple[int, int]:
    if isinstance(ns, bool) or not isinstance(ns, numbers.Integral):
        raise ValueError(f"{what} must be integer nanoseconds, got {ns!r}")
    ns = int(ns)
    if ns < 0 and not allow_negative:
        raise ValueError(f"{what} must be >= 0 nanoseconds, got {ns}")
    sec, nanosec = divmod(ns, NS_PER_S)  # floor division keeps nanosec in [0, 1e9) for negatives too
    if not -_INT32_MAX - 1 <= sec <= _INT32_MAX:
        raise ValueError(f"{what} {ns} ns does not fit builtin_interfaces' int32 seconds")
    return sec, nanosec


def ns_to_stamp(ns: int) -> Time:
    """``builtin_interfaces/Time`` of integer nanoseconds (>= 0)."""
    sec, nanosec = _split_ns(ns, "stamp", allow_negative=False)
    return Time(sec=sec, nanosec=nanosec)


def ns_to_duration(ns: int) -> Duration:
    """``builtin_interfaces/Duration`` of integer nanoseconds (may be negative: sec < 0, nanosec >= 0)."""
    sec, nanosec = _split_ns(ns, "duration", allow_negative=True)
    return Duration(sec=sec, nanosec=nanosec)


# --- pose results -----------------------------------------------------------------------------


class ViewStatusRos(NamedTuple):
    """How one ``ViewStatus`` shows in ROS messages."""

    state: int  # lt_msgs/CameraContribution STATE_* of the view in a Skeleton3D
    level: bytes  # diagnostic_msgs/DiagnosticStatus level of a camera in that state


# The one table from lt_core's ViewStatus to the ROS side (a camera that cannot deliver, or
# whose calibration is unusable, is an error; one whose images are late or broken a warning).
VIEW_STATUS_ROS: dict[ViewStatus, ViewStatusRos] = {
    ViewStatus.OK: ViewStatusRos(CameraContribution.STATE_OK, DiagnosticStatus.OK),
    ViewStatus.MISSING: ViewStatusRos(CameraContribution.STATE_MISSING, DiagnosticStatus.ERROR),
    ViewStatus.STALE: ViewStatusRos(CameraContribution.STATE_STALE, DiagnosticStatus.WARN),
    ViewStatus.BAD_CALIBRATION: ViewStatusRos(
        CameraContribution.STATE_BAD_CALIBRATION, DiagnosticStatus.ERROR
    ),
    ViewStatus.BAD_IMAGE: ViewStatusRos(CameraContribution.STATE_BAD_IMAGE, DiagnosticStatus.WARN),
    ViewStatus.NO_PERSON: ViewStatusRos(CameraContribution.STATE_NO_PERSON, DiagnosticStatus.OK),
}


def keypoints_in_metres(person, unit: str) -> tuple[np.ndarray, np.ndarray]:
    """((J, 3) float64 positions in metres with NaN rows for invalid joints, (J,) bool validity)
    of a ``PersonPose`` whose positions are in ``unit`` (its ``PoseResult``'s).

    A joint counts as valid only if ``person.valid`` says so and its position is finite.
    """
    kp = np.asarray(person.keypoints_3d, dtype=np.float64)
    if kp.ndim != 2 or kp.shape[1] != 3:
        raise ValueError(f"person.keypoints_3d must have shape (J, 3), got {kp.shape}")
    valid = np.asarray(person.valid, dtype=bool).reshape(-1)
    if valid.shape[0] != kp.shape[0]:
        raise ValueError(f"person.valid has {valid.shape[0]} entries for {kp.shape[0]} joints")
    kp = to_metres(kp, unit)
    valid = valid & np.isfinite(kp).all(axis=1)
    return np.where(valid[:, None], kp, np.nan), valid


def _confidences(person, n: int) -> np.ndarray:
    c = np.asarray(person.confidences, dtype=np.float64).reshape(-1)
    if c.shape[0] != n:
        raise ValueError(f"person.confidences has {c.shape[0]} entries for {n} joints")
    return np.clip(np.nan_to_num(c, nan=0.0), 0.0, 1.0)


def _point(xyz) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def nobody(result: PoseResult) -> PersonPose:
    """The all-invalid person of a set in which nobody valid is seen (what ``~/skeleton`` and
    ``~/poses`` carry then): NaN positions, zero confidences; the views that were read
    (``result.view_used``) count as used, with no reprojection error."""
    j, n = len(result.joint_names), len(result.view_status)
    return PersonPose(
        keypoints_3d=np.full((j, 3), np.nan),
        confidences=np.zeros(j),
        valid=np.zeros(j, dtype=bool),
        keypoints_2d=np.full((n, j, 2), np.nan),
        view_used=np.asarray(result.view_used, dtype=bool),
        reprojection_errors=np.full(n, np.nan),
        boxes=np.full((n, 4), np.nan),
        box_source="",
        reason=result.reason,
    )


def primary_person(result: PoseResult) -> PersonPose:
    """The person of the single-skeleton outputs: ``result.primary`` (the valid person tracked
    longest), or ``nobody(result)`` when nobody valid is seen."""
    person = result.primary
    return nobody(result) if person is None else person


def published_people(result: PoseResult) -> tuple[PersonPose, ...]:
    """The people ``~/people`` and the markers carry: valid, of a confirmed track (a tentative one
    is not born yet: it may be a passing misdetection), ordered by track id."""
    people = [p for p in result.valid_people if p.track_confirmed and p.track_id > 0]
    return tuple(sorted(people, key=lambda p: p.track_id))


def body_id(track_id: int) -> str:
    """REP-155's body id of a track: ``b<track_id>``."""
    return f"b{int(track_id)}"


def person_to_skeleton(
    person: PersonPose,
    result: PoseResult,
    header: Header,
    camera_names: Sequence[str],
    model_name: str | None = None,
    latency_ns: int = 0,
    states: Mapping[str, int] | None = None,
) -> Skeleton3D:
    """``lt_msgs/Skeleton3D`` of one person of ``result`` (the one builder of skeletons: the
    primary's on ``~/skeleton``, every person's in ``~/people``).

    Args:
        camera_names: one name per view of the result, in view order.
        model_name: preset name for the ``model`` field (default ``result.model``).
        latency_ns: from the input stamp to publication.
        states: optional per-camera STATE_* overrides of the ones ``VIEW_STATUS_ROS`` gives
            ``result.view_status``.
    """
    names = list(camera_names)
    statuses = list(result.view_status)
    if len(names) != len(statuses):
        raise ValueError(f"{len(names)} camera names for a result with {len(statuses)} views")
    kp, valid = keypoints_in_metres(person, result.unit)
    joint_names = list(result.joint_names)
    if len(joint_names) != kp.shape[0]:
        raise ValueError(f"result has {len(joint_names)} joint names for {kp.shape[0]} joints")
    used = np.asarray(person.view_used, dtype=bool).reshape(-1)
    errors = np.asarray(person.reprojection_errors, dtype=np.float64).reshape(-1)
    if used.shape[0] != len(names) or errors.shape[0] != len(names):
        raise ValueError(
            f"person.view_used / reprojection_errors do not have one entry per view ({len(names)})"
        )
    msg = Skeleton3D()
    msg.header = header
    msg.joint_names = joint_names
    msg.positions = [_point(p) for p in kp]
    msg.confidences = [float(c) for c in _confidences(person, kp.shape[0])]
    msg.valid = [bool(v) for v in valid]
    msg.method = str(result.method)
    msg.model = str(result.model if model_name is None else model_name)
    overrides = dict(states or {})
    for i, name in enumerate(names):
        if name in overrides:
            state = int(overrides[name])
        elif statuses[i] in VIEW_STATUS_ROS:
            state = VIEW_STATUS_ROS[ViewStatus(statuses[i])].state
        else:
            raise ValueError(
                f"camera {name!r}: unknown view status {statuses[i]!r} "
                f"(known: {[str(s) for s in VIEW_STATUS_ROS]})"
            )
        msg.cameras.append(
            CameraContribution(
                name=name,
                used=bool(used[i]),
                state=state,
                mean_reprojection_error=float(errors[i]) if used[i] else float("nan"),
            )
        )
    msg.latency = ns_to_duration(int(latency_ns))
    return msg


def pose_result_to_pose_array(result: PoseResult, header: Header) -> PoseArray:
    """The primary person (``primary_person``): one pose per joint (joint order of
    ``result.joint_names``), metres, identity orientation; invalid joints keep their slot with
    NaN position (all of them when nobody valid is seen)."""
    kp, _ = keypoints_in_metres(primary_person(result), result.unit)
    msg = PoseArray()
    msg.header = header
    msg.poses = [Pose(position=_point(p)) for p in kp]
    return msg


def pose_result_to_skeleton(
    result: PoseResult,
    header: Header,
    camera_names: Sequence[str],
    model_name: str | None = None,
    latency_ns: int = 0,
    states: Mapping[str, int] | None = None,
) -> Skeleton3D:
    """``lt_msgs/Skeleton3D`` of a ``PoseResult``'s primary person (``primary_person``: every
    joint invalid, NaN positions, when nobody valid is seen); arguments as ``person_to_skeleton``."""
    return person_to_skeleton(
        primary_person(result), result, header, camera_names, model_name, latency_ns, states
    )


def pose_result_to_people(
    result: PoseResult,
    header: Header,
    camera_names: Sequence[str],
    model_name: str | None = None,
    latency_ns: int = 0,
    states: Mapping[str, int] | None = None,
) -> People:
    """``lt_msgs/People`` of a set: every published person (``published_people``: valid,
    confirmed, by track id) with its track id, REP-155 body id and skeleton (header =
    ``header``), and the tracks that ended at this set (``result.tracks_ended``). Arguments as
    ``person_to_skeleton``; an empty list when nobody is seen."""
    msg = People()
    msg.header = header
    msg.people = [
        Person(
            track_id=int(p.track_id),
            body_id=body_id(p.track_id),
            skeleton=person_to_skeleton(p, result, header, camera_names, model_name, latency_ns, states),
        )
        for p in published_people(result)
    ]
    msg.ended_track_ids = [int(k) for k in result.tracks_ended]
    return msg


def confidence_color(confidence: float, alpha: float = 1.0) -> ColorRGBA:
    """Red (0) through yellow to green (1)."""
    c = min(max(float(confidence), 0.0), 1.0)
    return ColorRGBA(r=min(1.0, 2.0 * (1.0 - c)), g=min(1.0, 2.0 * c), b=0.0, a=float(alpha))


# Track colours by id (bones and label of a body in RViz): Tableau 10 without its red and green,
# which the joints' confidence colours use.
TRACK_PALETTE: tuple[tuple[float, float, float], ...] = tuple(
    (r / 255.0, g / 255.0, b / 255.0)
    for r, g, b in (
        (31, 119, 180),  # blue
        (255, 127, 14),  # orange
        (148, 103, 189),  # purple
        (23, 190, 207),  # cyan
        (227, 119, 194),  # pink
        (188, 189, 34),  # olive
        (140, 86, 75),  # brown
        (127, 127, 127),  # grey
    )
)
# The markers of one body, by id in its namespace.
MARKER_BONES, MARKER_JOINTS, MARKER_LABEL = 0, 1, 2
LABEL_ABOVE_M = 0.25  # the id label's height above the body's highest valid joint


def track_color(track_id: int, alpha: float = 1.0) -> ColorRGBA:
    """The fixed colour of a track id (``TRACK_PALETTE``, cycling)."""
    r, g, b = TRACK_PALETTE[(int(track_id) - 1) % len(TRACK_PALETTE)]
    return ColorRGBA(r=r, g=g, b=b, a=float(alpha))


def body_namespace(track_id: int, prefix: str = "body") -> str:
    """The marker namespace of a track: ``body_<id>``."""
    return f"{prefix}_{int(track_id)}"


def pose_result_to_markers(
    result: PoseResult,
    header: Header,
    *,
    lifetime_s: float = 0.5,
    namespace: str = "body",
    bones: Sequence[tuple[int, int]] = BONES,
    line_width: float = 0.02,
    joint_diameter: float = 0.05,
    text_height: float = 0.15,
) -> MarkerArray:
    """RViz markers of every published person (``published_people``), metres, one namespace per
    track, ``<namespace>_<id>`` (``body_3``): id 0 a LINE_LIST of the bones whose two joints are
    valid, in the track's colour (``track_color``); id 1 a SPHERE_LIST of the valid joints, coloured
    by confidence (red 0 to green 1); id 2 a TEXT_VIEW_FACING label with the track id,
    ``LABEL_ABOVE_M`` above the highest valid joint (the head, world z up as REP-103).

    Removal: a track that ended at this set (``result.tracks_ended``) gets a DELETE of its three
    ids (understood by every viewer, where DELETEALL's per-namespace meaning is rviz2's); when
    nobody is drawn the array is one DELETEALL, which clears the display of this topic (the
    node's own ``~/markers``) at once, as a "nobody seen" must. Stale bodies (a track unseen for
    a moment) disappear by ``lifetime_s``. A marker with nothing to draw is sent as DELETE of its
    id rather than as an empty list (RViz warns about those).
    """
    if not (isinstance(lifetime_s, numbers.Real) and math.isfinite(lifetime_s) and lifetime_s >= 0):
        raise ValueError(f"lifetime_s must be a finite number >= 0, got {lifetime_s!r}")
    n = len(result.joint_names)
    bones = [(int(a), int(b)) for a, b in bones]
    for a, b in bones:
        if not (0 <= a < n and 0 <= b < n):
            raise ValueError(f"bone ({a}, {b}) refers to a joint outside 0..{n - 1}")
    lifetime = ns_to_duration(int(round(lifetime_s * NS_PER_S)))

    def marker(ns: str, marker_id: int, kind: int, action: int = Marker.ADD) -> Marker:
        m = Marker()
        m.header = header
        m.ns = ns
        m.id = marker_id
        m.type = kind
        m.action = action
        m.pose.orientation.w = 1.0
        m.color = ColorRGBA(r=1.0, g=1.0, b=1.0, a=1.0)  # per-point colours take precedence
        m.lifetime = lifetime
        m.frame_locked = False
        return m

    people = published_people(result)
    if not people:
        return MarkerArray(markers=[marker("", 0, Marker.SPHERE_LIST, Marker.DELETEALL)])
    markers = []
    for person in people:
        ns = body_namespace(person.track_id, namespace)
        kp, valid = keypoints_in_metres(person, result.unit)
        if kp.shape[0] != n:
            raise ValueError(f"result has {n} joint names for {kp.shape[0]} joints")
        conf = _confidences(person, n)
        points = [_point(p) if v else None for p, v in zip(kp, valid)]
        colour = track_color(person.track_id)
        lines = marker(ns, MARKER_BONES, Marker.LINE_LIST)
        lines.scale.x = float(line_width)
        lines.color = colour
        for a, b in bones:
            if valid[a] and valid[b]:
                lines.points.extend((points[a], points[b]))
        spheres = marker(ns, MARKER_JOINTS, Marker.SPHERE_LIST)
        spheres.scale.x = spheres.scale.y = spheres.scale.z = float(joint_diameter)
        for j in np.flatnonzero(valid):
            spheres.points.append(points[j])
            spheres.colors.append(confidence_color(conf[j]))
        label = marker(ns, MARKER_LABEL, Marker.TEXT_VIEW_FACING)
        label.scale.z = float(text_height)
        label.color = colour
        label.text = str(int(person.track_id))
        top = kp[valid][np.argmax(kp[valid, 2])] if valid.any() else None
        if top is None:
            label.action = Marker.DELETE
        else:
            label.pose.position = _point(top + np.array([0.0, 0.0, LABEL_ABOVE_M]))
        for m in (lines, spheres):
            if not m.points:
                m.action = Marker.DELETE
        markers += [lines, spheres, label]
    for track_id in result.tracks_ended:
        ns = body_namespace(track_id, namespace)
        markers += [
            marker(ns, k, kind, Marker.DELETE)
            for k, kind in (
                (MARKER_BONES, Marker.LINE_LIST),
                (MARKER_JOINTS, Marker.SPHERE_LIST),
                (MARKER_LABEL, Marker.TEXT_VIEW_FACING),
            )
        ]
    return MarkerArray(markers=markers)
