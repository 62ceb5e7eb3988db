"""Readers and writers of calibration files -> ``Camera`` objects.

Formats: the Human3.6M ``camera-parameters.json`` (packaged) and the ``cameras`` array of the
published implementation's labels file; OpenCV ``cv2.FileStorage`` YAML and ROS
``camera_calibration`` YAML; the TOML rigs of anipose / Pose2Sim; Qualisys ``.qca.txt``.

Every reader raises ``CalibrationFileError`` (a ``ValueError``) naming the file and the problem;
invalid camera parameters found in a file are reported the same way.

Units: files that record their unit (our writers do) are read in it and converted to the
``unit`` argument when one is given; files that do not are taken to be in ``unit`` (default "mm",
the unit of Human3.6M and of the paper's presets; a TOML rig without ``unit`` whose cameras all
sit within 100 units of the origin is read as metres, see ``load_toml_rig``).
"""

from __future__ import annotations

import contextlib
import importlib.resources
import json
import numbers
import os
import re
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path

import cv2
import numpy as np
import yaml

from lt_core.camera.distortion import MAX_COEFFICIENTS, DistortionError
from lt_core.camera.model import Camera, CameraError, check_camera_list
from lt_core.units import UNITS, UnitError

H36M_CAMERA_NAMES = ("54138969", "55011271", "58860488", "60457274")
# (width, height) of the Human3.6M videos per camera.
H36M_IMAGE_SIZES = {
    "54138969": (1000, 1002),
    "55011271": (1000, 1000),
    "58860488": (1000, 1000),
    "60457274": (1000, 1002),
}
_PACKAGED_H36M = "human36m_cameras.json"


class CalibrationFileError(ValueError):
    """A calibration file is missing, unreadable, incomplete or describes an invalid camera."""


@contextlib.contextmanager
def _camera_errors(source: str, what: str = ""):
    """Report camera validation errors with the file (and the entry) they come from."""
    try:
        yield
    except (CameraError, DistortionError, UnitError) as exc:
        where = f"{source}: {what}: " if what else f"{source}: "
        raise CalibrationFileError(where + str(exc)) from exc


def _read_text(path) -> tuple[str, str]:
    path = Path(os.fspath(path))
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except FileNotFoundError:
        raise CalibrationFileError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise CalibrationFileError(f"{path}: is a directory, expected a calibration file") from None
    except UnicodeDecodeError as exc:
        raise CalibrationFileError(f"{path}: not a UTF-8 text file ({exc})") from None


def _resolve_unit(file_unit, requested, source: str) -> tuple[str, str | None]:
    """(unit the file's numbers are in, unit to convert to or None)."""
    if requested is not None and requested not in UNITS:
        raise CalibrationFileError(f"unit must be one of {UNITS}, got {requested!r}")
    if file_unit is None:
        return requested or "mm", None
    if file_unit not in UNITS:
        raise CalibrationFileError(f"{source}: unit must be one of {UNITS}, got {file_unit!r}")
    return file_unit, requested if requested not in (None, file_unit) else None


def _array(value, shape, source: str, field: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationFileError(f"{source}: {field} must be numeric, got {value!r}") from None
    if shape is not None and arr.shape != shape:
        if (
            arr.size == int(np.prod(shape))
            and (arr.ndim == 1 or (arr.ndim == 2 and min(arr.shape) == 1))
            and shape != (3, 3)
        ):
            arr = arr.reshape(shape)  # (3, 1) as written by OpenCV for (3,), flat ROS data for (3, 4)
        else:
            raise CalibrationFileError(f"{source}: {field} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationFileError(f"{source}: {field} contains NaN or inf: {arr.tolist()}")
    return arr


def _int(value, source: str, field: str) -> int:
    """An image size entry: an integer, or a float with an integral value (FileStorage, Pose2Sim)."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not np.isfinite(value)
        or value != int(value)
        or value <= 0
    ):
        raise CalibrationFileError(f"{source}: {field} must be a positive integer, got {value!r}")
    return int(value)


# --- Human3.6M ----------------------------------------------------------------------------


def h36m_image_size(camera_name) -> tuple[int, int]:
    """(width, height) of a Human3.6M camera's images (name as str or int)."""
    key = str(camera_name)
    if key not in H36M_IMAGE_SIZES:
        raise ValueError(
            f"camera_name {camera_name!r} is not a Human3.6M camera (known: {H36M_CAMERA_NAMES})"
        )
    return H36M_IMAGE_SIZES[key]


def load_h36m_camera_parameters(path=None) -> dict[str, dict[str, Camera]]:
    """Read Human3.6M ``camera-parameters.json``: ``{subject: {camera_name: Camera}}``.

    The file holds ``intrinsics[camera] = {calibration_matrix (3x3), distortion (k1 k2 p1 p2
    k3)}`` and ``extrinsics[subject][camera] = {R (3x3), t (3x1)}``, x_cam = R X + t, world in
    millimetres (z up). ``path=None`` reads the copy packaged with lt_core (all 11 subjects).
    """
    if path is None:
        source = f"<lt_core package data>/{_PACKAGED_H36M}"
        try:
            text = (
                importlib.resources.files("lt_core")
                .joinpath("data", _PACKAGED_H36M)
                .read_text(encoding="utf-8")
            )
        except FileNotFoundError:
            raise CalibrationFileError(
                f"{source}: file not found (is lt_core installed with its data?)"
            ) from None
    else:
        text, source = _read_text(path)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise CalibrationFileError(f"{source}: bad JSON syntax: {exc}") from None
    if not isinstance(data, dict):
        raise CalibrationFileError(f"{source}: expected a JSON object with 'intrinsics' and 'extrinsics'")
    for key in ("intrinsics", "extrinsics"):
        if not isinstance(data.get(key), dict):
            raise CalibrationFileError(f"{source}: missing field {key!r} (an object)")
    intrinsics = data["intrinsics"]
    cameras: dict[str, dict[str, Camera]] = {}
    for subject, per_camera in data["extrinsics"].items():
        if not isinstance(per_camera, dict):
            raise CalibrationFileError(f"{source}: extrinsics[{subject!r}] must be an object of cameras")
        cameras[subject] = {}
        for cam_name, ext in per_camera.items():
            where = f"extrinsics[{subject!r}][{cam_name!r}]"
            intr = intrinsics.get(cam_name)
            if not isinstance(intr, dict):
                raise CalibrationFileError(f"{source}: missing field intrinsics[{cam_name!r}]")
            for field, holder, name in (
                ("calibration_matrix", intr, f"intrinsics[{cam_name!r}]"),
                ("distortion", intr, f"intrinsics[{cam_name!r}]"),
                ("R", ext, where),
                ("t", ext, where),
            ):
                if not isinstance(holder, dict) or field not in holder:
                    raise CalibrationFileError(f"{source}: missing field {name}[{field!r}]")
            if cam_name not in H36M_IMAGE_SIZES:
                raise CalibrationFileError(
                    f"{source}: {where}: unknown camera {cam_name!r}, "
                    f"image size not known (known: {H36M_CAMERA_NAMES})"
                )
            width, height = H36M_IMAGE_SIZES[cam_name]
            with _camera_errors(source, where):
                cameras[subject][cam_name] = Camera(
                    name=cam_name,
                    K=_array(
                        intr["calibration_matrix"],
                        (3, 3),
                        source,
                        f"intrinsics[{cam_name!r}].calibration_matrix",
                    ),
                    R=_array(ext["R"], (3, 3), source, f"{where}.R"),
                    t=_array(ext["t"], (3,), source, f"{where}.t"),
                    dist=_array(intr["distortion"], (5,), source, f"intrinsics[{cam_name!r}].distortion"),
                    distortion_model="plumb_bob",
                    width=width,
                    height=height,
                    unit="mm",
                )
    return cameras


def cameras_from_h36m_labels(labels, image_sizes: Mapping | None = None) -> dict[str, dict[str, Camera]]:
    """Cameras of the published implementation's Human3.6M labels: ``{subject: {camera: Camera}}``.

    Args:
        labels: the labels dict, or the path of ``human36m-multiview-labels-*.npy`` (loaded with
            ``allow_pickle=True``, as that format requires: only open files you trust). It holds
            ``subject_names``, ``camera_names`` and ``cameras``, a structured array (subjects,
            cameras) with fields ``R`` (3, 3), ``t`` (3, 1), ``K`` (3, 3), ``dist`` (5,); mm.
        image_sizes: ``{camera_name: (width, height)}``; default the Human3.6M sizes.
    """
    source = "labels"
    if not isinstance(labels, Mapping):
        source = str(labels)
        if not Path(os.fspath(labels)).is_file():
            raise CalibrationFileError(f"{source}: file not found")
        try:
            loaded = np.load(os.fspath(labels), allow_pickle=True)
        except Exception as exc:  # numpy raises several types for a damaged file
            raise CalibrationFileError(f"{source}: cannot read as a .npy file: {exc}") from None
        if isinstance(loaded, np.ndarray) and loaded.dtype == object and loaded.shape == ():
            loaded = loaded.item()
        if not isinstance(loaded, Mapping):
            raise CalibrationFileError(
                f"{source}: expected a pickled dict of labels, got {type(loaded).__name__}"
            )
        labels = loaded
    for key in ("subject_names", "camera_names", "cameras"):
        if key not in labels:
            raise CalibrationFileError(f"{source}: missing field {key!r}")
    subjects = [str(s) for s in labels["subject_names"]]
    camera_names = [str(c) for c in labels["camera_names"]]
    table = np.asarray(labels["cameras"])
    if table.dtype.names is None:
        raise CalibrationFileError(
            f"{source}: 'cameras' must be a structured array with fields R, t, K, dist"
        )
    for field in ("R", "t", "K", "dist"):
        if field not in table.dtype.names:
            raise CalibrationFileError(f"{source}: 'cameras' is missing field {field!r}")
    if table.shape != (len(subjects), len(camera_names)):
        raise CalibrationFileError(
            f"{source}: 'cameras' must have shape (subjects, cameras) = "
            f"({len(subjects)}, {len(camera_names)}), got {table.shape}"
        )
    sizes = dict(H36M_IMAGE_SIZES if image_sizes is None else {str(k): v for k, v in image_sizes.items()})
    cameras: dict[str, dict[str, Camera]] = {}
    for i, subject in enumerate(subjects):
        cameras[subject] = {}
        for j, cam_name in enumerate(camera_names):
            if cam_name not in sizes:
                raise CalibrationFileError(
                    f"{source}: image size of camera {cam_name!r} is not known: pass image_sizes"
                )
            entry = table[i, j]
            where = f"cameras[{i}, {j}] ({subject}, {cam_name})"
            width, height = sizes[cam_name]
            with _camera_errors(source, where):
                cameras[subject][cam_name] = Camera(
                    name=cam_name,
                    K=_array(entry["K"], (3, 3), source, f"{where}.K"),
                    R=_array(entry["R"], (3, 3), source, f"{where}.R"),
                    t=_array(entry["t"], (3,), source, f"{where}.t"),
                    dist=_array(entry["dist"], None, source, f"{where}.dist"),
                    distortion_model="plumb_bob",
                    width=width,
                    height=height,
                    unit="mm",
                )
    return cameras


# --- OpenCV / ROS YAML --------------------------------------------------------------------


def _fs_value(node):
    """A cv2.FileNode as a Python value: matrices as arrays, sequences as lists."""
    if node.isMap():
        mat = node.mat()
        if mat is not None:
            return np.asarray(mat, dtype=np.float64)
        return {key: _fs_value(node.getNode(key)) for key in node.keys()}
    if node.isSeq():
        return [_fs_value(node.at(i)) for i in range(node.size())]
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return node.real()
    if node.isString():
        return node.string()
    return None


def _read_filestorage(path: str) -> dict:
    try:
        fs = cv2.FileStorage(path, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_FORMAT_YAML)
    except (cv2.error, SystemError) as exc:
        # The binding reports parse errors as SystemError wrapping the cv2.error.
        cause = exc.__cause__ if isinstance(exc, SystemError) and exc.__cause__ is not None else exc
        lines = [line.strip() for line in str(cause).splitlines() if line.strip()]
        raise CalibrationFileError(
            f"{path}: bad OpenCV YAML syntax: {lines[-1] if lines else 'parse error'}"
        ) from None
    try:
        if not fs.isOpened():
            raise CalibrationFileError(f"{path}: OpenCV cannot open it as YAML")
        root = fs.root()
        return {key: _fs_value(root.getNode(key)) for key in root.keys()}
    finally:
        fs.release()


def _ros_matrix(value, source: str, field: str):
    """ROS camera_calibration matrices are ``{rows, cols, data}``; plain lists are accepted too."""
    if isinstance(value, Mapping):
        if "data" not in value:
            raise CalibrationFileError(f"{source}: {field} is missing 'data'")
        data = _array(value["data"], None, source, f"{field}.data").reshape(-1)
        rows, cols = value.get("rows"), value.get("cols")
        if rows is not None and cols is not None:
            if not all(isinstance(n, int) and n >= 0 for n in (rows, cols)) or rows * cols != data.size:
                raise CalibrationFileError(
                    f"{source}: {field} has rows={rows!r}, cols={cols!r} but {data.size} values"
                )
            return data.reshape(rows, cols)
        return data
    return _array(value, None, source, field)


def load_opencv_yaml(path, *, unit: str | None = None, use_rectified: bool = False) -> Camera:
    """Read one camera from an OpenCV FileStorage YAML or a ROS ``camera_calibration`` YAML.

    OpenCV style (``%YAML:1.0``, ``!!opencv-matrix``; read with ``cv2.FileStorage``):
    ``camera_matrix``, ``distortion_coefficients`` (4, 5 or 8; ``fisheye_model: 1`` or
    ``distortion_model: equidistant`` for fisheye), ``image_width``, ``image_height``, optional
    ``R`` (3x3) or ``rvec`` (Rodrigues) and ``T`` / ``tvec``, ``camera_name``, ``unit``.

    ROS style (plain YAML): ``image_width, image_height, camera_name, camera_matrix {rows, cols,
    data}, distortion_model, distortion_coefficients, rectification_matrix,
    projection_matrix``. It has no pose (the camera is at the world origin).

    Args:
        unit: see the module docstring.
        use_rectified: describe the rectified image (projection_matrix), see
            ``Camera.from_camera_info``.
    """
    text, source = _read_text(path)
    # OpenCV writes "%YAML:1.0" (up to 4.x) or "%YAML 1.2" with "!!opencv-matrix" tags, which
    # PyYAML cannot read; ROS files are plain YAML.
    opencv_style = text.lstrip().startswith("%YAML:") or "!!opencv-matrix" in text
    if opencv_style:
        data = _read_filestorage(source)
    else:
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise CalibrationFileError(f"{source}: bad YAML syntax: {exc}") from None
        if not isinstance(data, dict):
            raise CalibrationFileError(
                f"{source}: expected a YAML mapping of calibration fields, got {type(data).__name__}"
            )

    def field(name, required=True):
        if name not in data or data[name] is None:
            if required:
                raise CalibrationFileError(f"{source}: missing field {name!r}")
            return None
        value = data[name]
        return (
            value
            if opencv_style or not isinstance(value, (Mapping, list))
            else _ros_matrix(value, source, name)
        )

    width = _int(field("image_width"), source, "image_width")
    height = _int(field("image_height"), source, "image_height")
    K = _array(field("camera_matrix"), (3, 3), source, "camera_matrix")
    dist = field("distortion_coefficients", required=False)
    dist = np.zeros(0) if dist is None else _array(dist, None, source, "distortion_coefficients")
    if dist.ndim > 2 or (dist.ndim == 2 and min(dist.shape) > 1):
        raise CalibrationFileError(
            f"{source}: distortion_coefficients must be a vector, got shape {dist.shape}"
        )
    dist = dist.reshape(-1)
    name = field("camera_name", required=False) or ""
    if not isinstance(name, str):
        name = str(name)

    model = field("distortion_model", required=False)
    if model is not None and not isinstance(model, str):
        raise CalibrationFileError(f"{source}: distortion_model must be a string, got {model!r}")
    if model in (None, ""):
        fisheye = field("fisheye_model", required=False)
        if fisheye:
            model = "equidistant"
        elif dist.size <= 5:
            model = "plumb_bob"
        elif dist.size == 8:
            model = "rational_polynomial"
        else:
            raise CalibrationFileError(
                f"{source}: {dist.size} distortion coefficients are not supported "
                "(4, 5 or 8; thin prism and tilt models are not)"
            )
    if model not in MAX_COEFFICIENTS:
        raise CalibrationFileError(
            f"{source}: distortion_model {model!r} is not supported (supported: {tuple(MAX_COEFFICIENTS)})"
        )
    if model == "none":
        # save_opencv_yaml writes a pinhole camera as model "none" with zero coefficients.
        if np.any(dist):
            raise CalibrationFileError(
                f"{source}: distortion_model 'none' with non-zero distortion_coefficients {dist.tolist()}"
            )
        model, dist = "", np.zeros(0)
    elif dist.size > MAX_COEFFICIENTS[model]:
        raise CalibrationFileError(
            f"{source}: distortion model {model!r} takes at most {MAX_COEFFICIENTS[model]} "
            f"coefficients, distortion_coefficients has {dist.size}"
        )

    R_value = field("R", required=False)
    rvec = field("rvec", required=False)
    if R_value is not None and rvec is not None:
        raise CalibrationFileError(f"{source}: both R and rvec given; keep one")
    if R_value is None and rvec is not None:
        R_value = rvec
    if R_value is None:
        R = np.eye(3)
    else:
        R_arr = _array(R_value, None, source, "R" if rvec is None else "rvec")
        if R_arr.size == 3:
            R = cv2.Rodrigues(R_arr.reshape(3, 1))[0]
        elif R_arr.shape == (3, 3):
            R = R_arr
        else:
            raise CalibrationFileError(
                f"{source}: R must be a 3x3 matrix or a Rodrigues vector of 3, got shape {R_arr.shape}"
            )
    T_value = field("T", required=False)
    tvec = field("tvec", required=False)
    if T_value is not None and tvec is not None:
        raise CalibrationFileError(f"{source}: both T and tvec given; keep one")
    T_value = T_value if T_value is not None else tvec
    t = np.zeros(3) if T_value is None else _array(T_value, (3,), source, "T" if tvec is None else "tvec")

    file_unit, convert_to = _resolve_unit(field("unit", required=False), unit, source)
    info = {"width": width, "height": height, "distortion_model": model, "d": dist, "k": K}
    for key, ros_key, shape in (("rectification_matrix", "r", (3, 3)), ("projection_matrix", "p", (3, 4))):
        value = field(key, required=False)
        if value is not None:
            info[ros_key] = _array(value, shape, source, key)
    with _camera_errors(source):
        camera = Camera.from_camera_info(
            info, R=R, t=t, name=name, unit=file_unit, use_rectified=use_rectified
        )
        return camera.with_unit(convert_to) if convert_to else camera


def _check_writable(path, overwrite: bool) -> Path:
    path = Path(os.fspath(path))
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    return path


def save_opencv_yaml(camera: Camera, path, *, overwrite: bool = False, style: str = "opencv") -> None:
    """Write ``camera`` as YAML that ``load_opencv_yaml`` reads back to an equal camera.

    ``style="opencv"``: ``cv2.FileStorage`` YAML with the pose (``R``, ``T``) and ``unit``.
    ``style="ros"``: ROS ``camera_calibration`` YAML, which has no pose: a camera whose pose is
    not the identity is refused rather than silently losing it.
    """
    if not isinstance(camera, Camera):
        raise TypeError(f"camera must be a Camera, got {type(camera).__name__}")
    if style not in ("opencv", "ros"):
        raise ValueError(f"style must be 'opencv' or 'ros', got {style!r}")
    path = _check_writable(path, overwrite)
    if style == "ros":
        if not (np.array_equal(camera.R, np.eye(3)) and not np.any(camera.t)):
            raise CameraError(
                f"camera {camera.name!r}: ROS camera_calibration YAML has no pose; write style='opencv' "
                "or save camera.with_pose(np.eye(3), np.zeros(3))"
            )
        info = camera.to_camera_info()
        doc = {
            "image_width": info["width"],
            "image_height": info["height"],
            "camera_name": camera.name,
            "camera_matrix": {"rows": 3, "cols": 3, "data": info["k"]},
            "distortion_model": info["distortion_model"],
            "distortion_coefficients": {"rows": 1, "cols": len(info["d"]), "data": info["d"]},
            "rectification_matrix": {"rows": 3, "cols": 3, "data": info["r"]},
            "projection_matrix": {"rows": 3, "cols": 4, "data": info["p"]},
        }
        path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
        return
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_FORMAT_YAML)
    try:
        if not fs.isOpened():
            raise OSError(f"{path}: cannot open for writing")
        fs.write("camera_name", camera.name)
        fs.write("image_width", camera.width)
        fs.write("image_height", camera.height)
        fs.write("camera_matrix", np.ascontiguousarray(camera.K))
        fs.write("distortion_model", camera.distortion_model)
        dist = camera.dist if camera.dist.size else np.zeros(5)
        fs.write("distortion_coefficients", np.ascontiguousarray(dist.reshape(1, -1)))
        fs.write("R", np.ascontiguousarray(camera.R))
        fs.write("T", np.ascontiguousarray(camera.t.reshape(3, 1)))
        fs.write("unit", camera.unit)
    finally:
        fs.release()


# --- TOML rigs (anipose / Pose2Sim) -------------------------------------------------------


def load_toml_rig(path, *, unit: str | None = None) -> list[Camera]:
    """Read the cameras of an anipose / Pose2Sim TOML calibration, in file order.

    Each table other than ``[metadata]`` is a camera: ``name`` (default: the table name),
    ``size = [width, height]``, ``matrix`` (3x3), ``distortions`` (k1 k2 p1 p2 [k3], or 8 for
    the rational model; all zeros load as model "none"), ``rotation`` (Rodrigues vector),
    ``translation``, optional ``fisheye = true`` (equidistant, up to 4 coefficients).

    Units: anipose translations are in the unit of the calibration board (usually mm, the
    default here); Pose2Sim writes metres. ``unit`` says which (``unit="m"`` for Pose2Sim files);
    ``[metadata] unit`` (written by ``save_toml_rig``) overrides it, see the module docstring.
    A file that says nothing, read without ``unit``, is taken to be in mm unless every camera
    centre lies within 100 units of the world origin (within 10 cm in mm: no capture rig):
    then it is a metre file such as Pose2Sim's.
    """
    text, source = _read_text(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationFileError(f"{source}: bad TOML syntax: {exc}") from None
    metadata = data.get("metadata", {})
    if not isinstance(metadata, dict):
        raise CalibrationFileError(f"{source}: metadata must be a table")
    file_unit, convert_to = _resolve_unit(metadata.get("unit"), unit, source)
    cameras = []
    for key, table in data.items():
        if key == "metadata" or not isinstance(table, dict):
            continue
        where = f"[{key}]"
        for required in ("size", "matrix", "distortions", "rotation", "translation"):
            if required not in table:
                raise CalibrationFileError(f"{source}: {where} missing field {required!r}")
        size = table["size"]
        if not isinstance(size, list) or len(size) != 2:
            raise CalibrationFileError(f"{source}: {where} size must be [width, height], got {size!r}")
        width = _int(size[0], source, f"{where} size[0] (width)")
        height = _int(size[1], source, f"{where} size[1] (height)")
        K = _array(table["matrix"], (3, 3), source, f"{where} matrix")
        dist = _array(table["distortions"], None, source, f"{where} distortions")
        if dist.ndim != 1:
            raise CalibrationFileError(
                f"{source}: {where} distortions must be a list of numbers, got shape {dist.shape}"
            )
        rvec = _array(table["rotation"], (3,), source, f"{where} rotation")
        t = _array(table["translation"], (3,), source, f"{where} translation")
        fisheye = table.get("fisheye", False)
        if not isinstance(fisheye, bool):
            raise CalibrationFileError(f"{source}: {where} fisheye must be true or false, got {fisheye!r}")
        if fisheye:
            model = "equidistant"
        elif not np.any(dist):
            model = "none"  # how save_toml_rig writes a pinhole camera
        elif dist.size in (4, 5):
            model = "plumb_bob"
        elif dist.size == 8:
            model = "rational_polynomial"
        else:
            raise CalibrationFileError(
                f"{source}: {where} distortions must have 4, 5 or 8 numbers "
                f"(4 with fisheye = true), got {dist.size}"
            )
        name = table.get("name", key)
        if model == "none" and dist.size not in (4, 5, 8):
            raise CalibrationFileError(
                f"{source}: {where} distortions must have 4, 5 or 8 numbers, got {dist.size}"
            )
        with _camera_errors(source, where):
            camera = Camera(
                name=str(name),
                K=K,
                R=cv2.Rodrigues(rvec.reshape(3, 1))[0],
                t=t,
                dist=dist,
                distortion_model=model,
                width=width,
                height=height,
                unit=file_unit,
            )
            cameras.append(camera.with_unit(convert_to) if convert_to else camera)
    if not cameras:
        raise CalibrationFileError(f"{source}: no camera tables found")
    if metadata.get("unit") is None and unit is None and _looks_like_metres(cameras):
        # Pose2Sim writes metres and says nothing: millimetres would make a 2 mm tall person.
        cameras = [c.replace(unit="m") for c in cameras]
    return cameras


# A TOML rig without a unit whose cameras are all this close to the world origin is in metres:
# in millimetres they would sit within 10 cm of it, which no capture rig does.
_METRES_IF_CENTRES_WITHIN = 100.0


def _looks_like_metres(cameras: list[Camera]) -> bool:
    return max(float(np.linalg.norm(c.center)) for c in cameras) < _METRES_IF_CENTRES_WITHIN


def _toml_string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_floats(values) -> str:
    # repr() is the shortest text that reads back to the same double, and valid TOML.
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def save_toml_rig(cameras: Iterable[Camera], path, overwrite: bool = False) -> None:
    """Write cameras as an anipose-style TOML rig (tables ``[cam_0]``, ``[cam_1]``, ...).

    ``[metadata] unit`` records the unit of the translations (all cameras must share one);
    the "none" model is written as five zeros and "equidistant" as ``fisheye = true``.
    ``load_toml_rig`` reads the file back to equal cameras.
    """
    cameras = check_camera_list(cameras)
    path = _check_writable(path, overwrite)
    lines = []
    for i, cam in enumerate(cameras):
        rvec = cv2.Rodrigues(np.ascontiguousarray(cam.R))[0].reshape(3)
        dist = cam.dist if cam.dist.size else np.zeros(5)
        lines += [
            f"[cam_{i}]",
            f"name = {_toml_string(cam.name)}",
            f"size = [{cam.width}, {cam.height}]",
            "matrix = [" + ", ".join(_toml_floats(row) for row in cam.K) + "]",
            f"distortions = {_toml_floats(dist)}",
            f"rotation = {_toml_floats(rvec)}",
            f"translation = {_toml_floats(cam.t)}",
            f"fisheye = {'true' if cam.distortion_model == 'equidistant' else 'false'}",
            "",
        ]
    lines += ["[metadata]", f"unit = {_toml_string(cameras[0].unit)}", ""]
    path.write_text("\n".join(lines), encoding="utf-8")


# --- Qualisys (QTM) .qca.txt --------------------------------------------------------------

# Qualisys stores the principal point and focal lengths in sub-pixels: 64 per pixel.
_QCA_SUBPIXELS = 64.0
# Camera models that record video (the others are marker-only cameras with no images to use).
_QCA_VIDEO_MODELS = ("miqus video", "miqus video underwater", "none")
# The Qualisys camera frame looks along -z with y up; OpenCV's looks along +z with y down.
_QCA_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


def _natural_key(name: str):
    """Sort key putting ``cam_2`` before ``cam_10``."""
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


def _qca_float(element, field: str, source: str, where: str) -> float:
    value = element.get(field)
    if value is None:
        raise CalibrationFileError(f"{source}: {where}: missing attribute {field!r}")
    try:
        number = float(value)
    except ValueError:
        raise CalibrationFileError(f"{source}: {where}: {field} must be a number, got {value!r}") from None
    if not np.isfinite(number):
        raise CalibrationFileError(f"{source}: {where}: {field} is not finite: {value!r}")
    return number


def load_qualisys_calibration(
    path, *, unit: str | None = None, video_only: bool = True, pose2sim_distortion: bool = True
) -> list[Camera]:
    """Read the cameras of a Qualisys Track Manager calibration (``.qca.txt``, XML).

    Layout: ``<calibration><cameras><camera serial=... model=... viewrotation=...>`` with
    ``<fov_video left right top bottom>`` (the video window on the sensor, inclusive pixel
    bounds: width = right - left + 1), ``<intrinsic focalLengthU/V centerPointU/V
    radialDistortion1..3 tangentalDistortion1..2 skew>`` and ``<transform x y z r11..r33>``.

    Conversions (checked against Pose2Sim's conversion of the same file, ``Calib_pose2sim.toml``
    of the vendored demo data, to 1e-9 px, see tests/core/test_qualisys.py):

    - focal lengths and principal point are in sub-pixels (/64); the principal point is relative
      to the sensor, so the video window's ``left`` / ``top`` are subtracted.
    - ``transform``: the camera centre (x, y, z, millimetres) and a rotation whose ``r_ij`` are
      column-major (``r_ij`` is row j, column i of the camera-to-world rotation). The Qualisys
      camera looks along -z with y up, so world-to-camera in OpenCV axes is
      ``R = diag(1, -1, -1) @ [[r11 r12 r13], [r21 r22 r23], [r31 r32 r33]]``, ``t = -R c``.
    - distortion: k1 k2 p1 p2 k3 (radialDistortion1, 2, tangentalDistortion1, 2,
      radialDistortion3; "plumb_bob"). ``pose2sim_distortion=True`` (default) divides them by 64
      as Pose2Sim does (its TOML conversions, the demo's, are made so). Whether QTM means that
      is not documented in what we have; on the demo data the choice moves the median
      reprojection error of the subject's triangulated joints by < 0.01 px (12.341 vs 12.347 px:
      the person stays near the image centre, where either lens model is almost the identity),
      so the data cannot tell. ``False`` keeps the coefficients as written.
    - names: the camera's ``serial`` (``cam_01``; Pose2Sim's names), in natural order as
      Pose2Sim lists them.

    Args:
        path: the ``.qca.txt`` file.
        unit: "mm" (the file's unit, default) or "m".
        video_only: keep only video cameras (models "Miqus Video", "Miqus Video UnderWater",
            "none" as Pose2Sim does); marker-only cameras have no images.
        pose2sim_distortion: see above.

    Raises:
        CalibrationFileError: missing / unreadable file, bad XML, missing attributes, a camera
            with a view rotation or skew (not supported), or no usable camera.
    """
    import xml.etree.ElementTree as ET

    text, source = _read_text(path)
    if unit is not None and unit not in UNITS:
        raise CalibrationFileError(f"unit must be one of {UNITS}, got {unit!r}")
    try:
        root = ET.fromstring(text.encode("utf-8"))
    except ET.ParseError as exc:
        raise CalibrationFileError(f"{source}: bad XML syntax: {exc}") from None
    if root.tag != "calibration":
        raise CalibrationFileError(f"{source}: expected a <calibration> root element, got <{root.tag}>")
    elements = root.findall("cameras/camera")
    if not elements:
        raise CalibrationFileError(f"{source}: no <cameras><camera> elements found")
    cameras = []
    for i, element in enumerate(elements):
        name = element.get("serial") or element.get("id") or f"camera_{i}"
        where = f"camera {name!r}"
        model = (element.get("model") or "none").strip().lower()
        if video_only and model not in _QCA_VIDEO_MODELS:
            continue
        rotation = element.get("viewrotation", "0")
        if rotation.strip() not in ("0", "0.0", ""):
            raise CalibrationFileError(
                f"{source}: {where}: viewrotation={rotation!r} is not supported (rotate the video "
                "and its calibration first)"
            )
        fov, intr, tr = (element.find(tag) for tag in ("fov_video", "intrinsic", "transform"))
        for tag, node in (("fov_video", fov), ("intrinsic", intr), ("transform", tr)):
            if node is None:
                raise CalibrationFileError(f"{source}: {where}: missing element <{tag}>")
        left, right, top, bottom = (
            _qca_float(fov, k, source, where) for k in ("left", "right", "top", "bottom")
        )
        width = _int(right - left + 1, source, f"{where} fov_video width")
        height = _int(bottom - top + 1, source, f"{where} fov_video height")
        skew = float(intr.get("skew", "0") or 0)
        if skew != 0:
            raise CalibrationFileError(f"{source}: {where}: skew={skew} is not supported")
        fu, fv, cu, cv = (
            _qca_float(intr, k, source, where) / _QCA_SUBPIXELS
            for k in ("focalLengthU", "focalLengthV", "centerPointU", "centerPointV")
        )
        K = np.array([[fu, 0.0, cu - left], [0.0, fv, cv - top], [0.0, 0.0, 1.0]])
        dist = np.array(
            [
                _qca_float(intr, "radialDistortion1", source, where),
                _qca_float(intr, "radialDistortion2", source, where),
                _qca_float(intr, "tangentalDistortion1", source, where),
                _qca_float(intr, "tangentalDistortion2", source, where),
                float(intr.get("radialDistortion3", "0") or 0),
            ]
        )
        if pose2sim_distortion:
            dist = dist / _QCA_SUBPIXELS
        M = np.array([[_qca_float(tr, f"r{r}{c}", source, where) for c in (1, 2, 3)] for r in (1, 2, 3)])
        centre = np.array([_qca_float(tr, k, source, where) for k in ("x", "y", "z")])
        R = _QCA_TO_OPENCV @ M
        with _camera_errors(source, where):
            camera = Camera(
                name=name,
                K=K,
                R=R,
                t=-R @ centre,
                dist=dist,
                distortion_model="plumb_bob",
                width=width,
                height=height,
                unit="mm",
            )
            cameras.append(camera.with_unit(unit) if unit not in (None, "mm") else camera)
    if not cameras:
        raise CalibrationFileError(f"{source}: no video cameras (models {_QCA_VIDEO_MODELS}) found")
    return sorted(cameras, key=lambda c: _natural_key(c.name))


# --- dispatch -----------------------------------------------------------------------------


def load_rig(path, **kwargs) -> list[Camera]:
    """Cameras of a calibration file, by extension: ``.toml`` (``load_toml_rig``), ``.yaml`` /
    ``.yml`` (one camera, ``load_opencv_yaml``) or ``.qca.txt`` (Qualisys,
    ``load_qualisys_calibration``). ``kwargs`` go to that reader."""
    if Path(os.fspath(path)).name.lower().endswith(".qca.txt"):
        return load_qualisys_calibration(path, **kwargs)
    suffix = Path(os.fspath(path)).suffix.lower()
    if suffix == ".toml":
        return load_toml_rig(path, **kwargs)
    if suffix in (".yaml", ".yml"):
        return [load_opencv_yaml(path, **kwargs)]
    raise CalibrationFileError(
        f"{path}: unknown calibration format {suffix or '(no extension)'!r}; "
        "expected .toml (anipose / Pose2Sim rig), .yaml / .yml (OpenCV or ROS) or .qca.txt (Qualisys)"
    )
