"""Calibration readers and writers: Human3.6M json and labels, OpenCV / ROS YAML, TOML rigs."""

import importlib.resources
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lt_core.camera import (
    H36M_CAMERA_NAMES,
    CalibrationFileError,
    Camera,
    CameraError,
    cameras_from_h36m_labels,
    h36m_image_size,
    load_h36m_camera_parameters,
    load_opencv_yaml,
    load_rig,
    load_toml_rig,
    save_opencv_yaml,
    save_toml_rig,
)

SUBJECTS = [f"S{i}" for i in range(1, 12)]
LABEL_SUBJECTS = ["S1", "S5", "S6", "S7", "S8", "S9", "S11"]


@pytest.fixture(scope="module")
def h36m():
    return load_h36m_camera_parameters()


def project_cv(X, rvec, tvec, K, dist, fisheye=False):
    X = np.asarray(X, float)
    rvec, tvec = np.asarray(rvec, float).reshape(3, 1), np.asarray(tvec, float).reshape(3, 1)
    if fisheye:
        return cv2.fisheye.projectPoints(
            X[:, None], rvec, tvec, np.asarray(K, float), np.asarray(dist, float)
        )[0][:, 0]
    return cv2.projectPoints(X, rvec, tvec, np.asarray(K, float), np.asarray(dist, float))[0][:, 0]


def write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


# --- Human3.6M -----------------------------------------------------------------------------


def test_h36m_all_subjects_and_cameras(h36m):
    assert list(h36m) == SUBJECTS
    for subject in SUBJECTS:
        assert list(h36m[subject]) == list(H36M_CAMERA_NAMES)
        for name, cam in h36m[subject].items():
            assert cam.name == name and cam.unit == "mm" and cam.distortion_model == "plumb_bob"
            assert (cam.width, cam.height) == h36m_image_size(name)
            # Cameras stand 4-6 m from the capture area's origin, above the floor (z up), and look at it.
            assert 4000 < np.linalg.norm(cam.center) < 6000
            assert 0 < cam.center[2] < 3000
            to_origin = -cam.center / np.linalg.norm(cam.center)
            assert np.degrees(np.arccos(cam.R[2] @ to_origin)) < 30
            u, v = cam.project(np.zeros((1, 3)))[0]
            assert 0 <= u < cam.width and 0 <= v < cam.height


def test_h36m_image_sizes():
    assert h36m_image_size("54138969") == (1000, 1002) and h36m_image_size(60457274) == (1000, 1002)
    assert h36m_image_size("55011271") == (1000, 1000) and h36m_image_size("58860488") == (1000, 1000)
    with pytest.raises(ValueError, match="not a Human3.6M camera"):
        h36m_image_size("12345")


def test_h36m_known_camera_matches_file_and_opencv(h36m):
    path = importlib.resources.files("lt_core").joinpath("data", "human36m_cameras.json")
    raw = json.loads(path.read_text())
    cam = h36m["S9"]["58860488"]
    np.testing.assert_array_equal(cam.K, raw["intrinsics"]["58860488"]["calibration_matrix"])
    np.testing.assert_array_equal(cam.t, np.ravel(raw["extrinsics"]["S9"]["58860488"]["t"]))
    X = np.array([[0.0, 0.0, 0.0], [300.0, -200.0, 1700.0], [-500.0, 400.0, 100.0]])  # floor and head height
    ref = project_cv(X, cv2.Rodrigues(cam.R)[0], cam.t, cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(X), ref, atol=1e-7)
    # A point 1.7 m up projects above the origin's image (v grows downwards) for an upright camera.
    head, floor = cam.project(np.array([[0, 0, 1700.0], [0, 0, 0]]))
    assert head[1] < floor[1]


def test_h36m_explicit_path_and_errors(tmp_path, h36m):
    with importlib.resources.as_file(
        importlib.resources.files("lt_core").joinpath("data", "human36m_cameras.json")
    ) as p:
        assert load_h36m_camera_parameters(p) == h36m
        data = json.loads(Path(p).read_text())
    with pytest.raises(CalibrationFileError, match="file not found"):
        load_h36m_camera_parameters(tmp_path / "missing.json")
    with pytest.raises(CalibrationFileError, match="bad JSON syntax"):
        load_h36m_camera_parameters(write(tmp_path, "bad.json", "{intrinsics: "))
    with pytest.raises(CalibrationFileError, match="missing field 'extrinsics'"):
        load_h36m_camera_parameters(write(tmp_path, "noext.json", json.dumps({"intrinsics": {}})))
    broken = json.loads(json.dumps(data))
    del broken["intrinsics"]["55011271"]["distortion"]
    with pytest.raises(CalibrationFileError, match=r"intrinsics\['55011271'\]\['distortion'\]"):
        load_h36m_camera_parameters(write(tmp_path, "nodist.json", json.dumps(broken)))
    broken = json.loads(json.dumps(data))
    broken["extrinsics"]["S5"]["54138969"]["R"][0][0] = 5.0
    with pytest.raises(
        CalibrationFileError, match=r"badR.json: extrinsics\['S5'\]\['54138969'\]: R is not a rotation"
    ):
        load_h36m_camera_parameters(write(tmp_path, "badR.json", json.dumps(broken)))
    broken = json.loads(json.dumps(data))
    broken["extrinsics"]["S5"]["54138969"]["t"] = [1.0, 2.0]
    with pytest.raises(CalibrationFileError, match=r"t must have shape \(3,\)"):
        load_h36m_camera_parameters(write(tmp_path, "badt.json", json.dumps(broken)))


def make_labels(h36m, dtype=np.float32):
    fields = [("R", dtype, (3, 3)), ("t", dtype, (3, 1)), ("K", dtype, (3, 3)), ("dist", dtype, (5,))]
    table = np.empty((len(LABEL_SUBJECTS), 4), dtype=fields)
    for i, subject in enumerate(LABEL_SUBJECTS):
        for j, name in enumerate(H36M_CAMERA_NAMES):
            cam = h36m[subject][name]
            table[i, j] = (cam.R, cam.t[:, None], cam.K, cam.dist)
    return {
        "subject_names": list(LABEL_SUBJECTS),
        "camera_names": list(H36M_CAMERA_NAMES),
        "action_names": ["Directions-1"],
        "cameras": table,
    }


def test_cameras_from_h36m_labels(tmp_path, h36m):
    labels = make_labels(h36m)
    path = tmp_path / "labels.npy"
    np.save(path, labels, allow_pickle=True)
    for source in (labels, path, str(path)):
        cams = cameras_from_h36m_labels(source)
        assert list(cams) == LABEL_SUBJECTS
        for subject in LABEL_SUBJECTS:
            assert list(cams[subject]) == list(H36M_CAMERA_NAMES)
            for name, cam in cams[subject].items():
                ref = h36m[subject][name]
                assert (cam.width, cam.height, cam.unit, cam.name) == (ref.width, ref.height, "mm", name)
                # float32 storage: about 1e-7 relative.
                np.testing.assert_allclose(cam.projection_matrix, ref.projection_matrix, rtol=1e-5, atol=1e-2)
                np.testing.assert_allclose(cam.dist, ref.dist.astype(np.float32))
    sizes = {name: (500, 400) for name in H36M_CAMERA_NAMES}
    assert cameras_from_h36m_labels(labels, image_sizes=sizes)["S9"]["54138969"].image_size == (500, 400)


def test_cameras_from_h36m_labels_errors(tmp_path, h36m):
    labels = make_labels(h36m)
    with pytest.raises(CalibrationFileError, match="missing field 'cameras'"):
        cameras_from_h36m_labels({k: v for k, v in labels.items() if k != "cameras"})
    with pytest.raises(CalibrationFileError, match=r"must have shape \(subjects, cameras\) = \(7, 4\)"):
        cameras_from_h36m_labels({**labels, "cameras": labels["cameras"][:, :3]})
    with pytest.raises(CalibrationFileError, match="structured array"):
        cameras_from_h36m_labels({**labels, "cameras": np.zeros((7, 4))})
    no_dist = np.zeros((7, 4), dtype=[("R", "f4", (3, 3)), ("t", "f4", (3, 1)), ("K", "f4", (3, 3))])
    with pytest.raises(CalibrationFileError, match="missing field 'dist'"):
        cameras_from_h36m_labels({**labels, "cameras": no_dist})
    bad = labels["cameras"].copy()
    bad[1, 2]["R"] = -bad[1, 2]["R"]  # det -1
    with pytest.raises(
        CalibrationFileError, match=r"cameras\[1, 2\] \(S5, 58860488\): R is not a rotation.*det"
    ):
        cameras_from_h36m_labels({**labels, "cameras": bad})
    bad = labels["cameras"].copy()
    bad[0, 0]["K"][0, 0] = np.nan
    with pytest.raises(CalibrationFileError, match=r"cameras\[0, 0\] \(S1, 54138969\).K contains NaN"):
        cameras_from_h36m_labels({**labels, "cameras": bad})
    with pytest.raises(CalibrationFileError, match="image size of camera 'x' is not known"):
        cameras_from_h36m_labels({**labels, "camera_names": ["x", "y", "z", "w"]})
    with pytest.raises(CalibrationFileError, match="file not found"):
        cameras_from_h36m_labels(tmp_path / "missing.npy")
    with pytest.raises(CalibrationFileError, match="cannot read as a .npy"):
        cameras_from_h36m_labels(write(tmp_path, "junk.npy", "not numpy"))
    np.save(tmp_path / "array.npy", np.zeros(3))
    with pytest.raises(CalibrationFileError, match="expected a pickled dict"):
        cameras_from_h36m_labels(tmp_path / "array.npy")


# --- OpenCV / ROS YAML ---------------------------------------------------------------------

OPENCV_YAML = """%YAML:1.0
---
calibration_time: "Mon 01 Jan 2024"
image_width: 1280
image_height: 720
camera_name: "front"
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 910.5, 0., 641.2, 0., 908.7, 359.4, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ -0.12, 0.08, 1.0e-03, -5.0e-04, -0.01 ]
rvec: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.3, -1.2, 0.1 ]
tvec: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 150.0, -80.0, 3500.0 ]
avg_reprojection_error: 0.31
"""

OPENCV_FISHEYE_YAML = """%YAML:1.0
---
image_width: 640
image_height: 480
fisheye_model: 1
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 300.0, 0., 320.0, 0., 300.0, 240.0, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 4
   cols: 1
   dt: d
   data: [ 0.05, -0.01, 0.002, -0.0003 ]
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0., -1., 0., 1., 0., 0., 0., 0., 1. ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 0.1, 0.2, 2.0 ]
unit: "m"
"""

ROS_YAML = """image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [800.5, 0.0, 319.2, 0.0, 801.1, 241.7, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.11, 0.05, 0.001, -0.0005, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [780.0, 0.0, 318.0, 0.0, 0.0, 790.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0]
"""


def test_load_opencv_filestorage_yaml(tmp_path):
    cam = load_opencv_yaml(write(tmp_path, "front.yaml", OPENCV_YAML))
    assert (cam.name, cam.width, cam.height, cam.unit, cam.distortion_model) == (
        "front",
        1280,
        720,
        "mm",
        "plumb_bob",
    )
    X = np.array([[0.0, 0.0, 0.0], [200.0, 100.0, -300.0], [-400.0, 50.0, 250.0]])
    K = [[910.5, 0, 641.2], [0, 908.7, 359.4], [0, 0, 1]]
    ref = project_cv(X, [0.3, -1.2, 0.1], [150.0, -80.0, 3500.0], K, [-0.12, 0.08, 1e-3, -5e-4, -0.01])
    np.testing.assert_allclose(cam.project(X), ref, atol=1e-8)
    metres = load_opencv_yaml(tmp_path / "front.yaml", unit="m")  # the file does not say: taken as m
    np.testing.assert_array_equal(metres.t, cam.t)


def test_load_opencv_fisheye_with_R_T_and_unit(tmp_path):
    path = write(tmp_path, "fish.yml", OPENCV_FISHEYE_YAML)
    cam = load_opencv_yaml(path)
    assert cam.distortion_model == "equidistant" and cam.unit == "m"
    np.testing.assert_array_equal(cam.R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]])
    X = np.array([[0.3, -0.2, 1.0], [-1.0, 0.5, 0.5]])
    ref = project_cv(
        X, cv2.Rodrigues(cam.R)[0], [0.1, 0.2, 2.0], cam.K, [0.05, -0.01, 0.002, -0.0003], fisheye=True
    )
    np.testing.assert_allclose(cam.project(X), ref, atol=1e-8)
    mm = load_opencv_yaml(path, unit="mm")  # the file says m: converted
    assert mm.unit == "mm"
    np.testing.assert_allclose(mm.t, [100.0, 200.0, 2000.0])
    assert load_rig(path) == [cam]


def test_load_ros_yaml(tmp_path):
    path = write(tmp_path, "ros.yaml", ROS_YAML)
    cam = load_opencv_yaml(path)
    assert (cam.name, cam.width, cam.height, cam.distortion_model) == ("narrow_stereo", 640, 480, "plumb_bob")
    np.testing.assert_array_equal(cam.K, [[800.5, 0, 319.2], [0, 801.1, 241.7], [0, 0, 1]])
    np.testing.assert_array_equal(cam.dist, [-0.11, 0.05, 0.001, -0.0005, 0.0])
    assert np.array_equal(cam.R, np.eye(3)) and not np.any(cam.t)
    rect = load_opencv_yaml(path, use_rectified=True)
    np.testing.assert_array_equal(rect.K, [[780.0, 0, 318.0], [0, 790.0, 240.0], [0, 0, 1]])
    assert rect.distortion_model == "none"


def some_cameras():
    K = np.array([[812.25, 0.5, 330.125], [0, 815.5, 241.75], [0, 0, 1]])
    R = cv2.Rodrigues(np.array([0.2, -0.4, 1.1]))[0]
    t = np.array([120.5, -33.25, 4100.0])
    return [
        Camera(name="plumb", K=K, R=R, t=t, dist=[-0.2, 0.1, 1e-3, -2e-3, 0.01], width=640, height=480),
        Camera(
            name="rational",
            K=K,
            R=R.T,
            t=-t,
            dist=[0.3, -0.01, 0, 1e-4, 0.002, 0.45, 0.02, 0.001],
            width=640,
            height=480,
        ),
        Camera(
            name='fish "eye" \u00e9',
            K=K,
            R=R,
            t=t,
            dist=[0.05, -0.01, 0.002, -3e-4],
            distortion_model="equidistant",
            width=800,
            height=600,
        ),
        Camera(name="pinhole", K=K, R=np.eye(3), t=t, width=1000, height=1000),
    ]


@pytest.mark.parametrize("index", range(4))
def test_save_load_opencv_yaml_round_trip(tmp_path, index):
    cam = some_cameras()[index]
    path = tmp_path / "cam.yaml"
    save_opencv_yaml(cam, path)
    assert "!!opencv-matrix" in path.read_text()
    back = load_opencv_yaml(path)
    assert back == cam
    assert load_opencv_yaml(path, unit="m") == cam.with_unit("m")


@pytest.mark.parametrize("index", range(4))
def test_save_load_ros_yaml_round_trip(tmp_path, index):
    cam = some_cameras()[index].with_pose(np.eye(3), np.zeros(3))
    path = tmp_path / "ros.yaml"
    save_opencv_yaml(cam, path, style="ros")
    assert "projection_matrix" in path.read_text()
    assert load_opencv_yaml(path) == cam


def test_save_opencv_yaml_refusals(tmp_path):
    cam = some_cameras()[0]
    path = tmp_path / "cam.yaml"
    save_opencv_yaml(cam, path)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        save_opencv_yaml(cam.replace(name="other"), path)
    assert load_opencv_yaml(path).name == "plumb"
    save_opencv_yaml(cam.replace(name="other"), path, overwrite=True)
    assert load_opencv_yaml(path).name == "other"
    with pytest.raises(CameraError, match="no pose"):
        save_opencv_yaml(cam, tmp_path / "ros.yaml", style="ros")
    with pytest.raises(ValueError, match="style"):
        save_opencv_yaml(cam, tmp_path / "x.yaml", style="json")


def ros_with(**changes):
    """ROS_YAML with top-level entries replaced (value) or removed (None), blocks included."""
    out, skipping = [], False
    for line in ROS_YAML.splitlines():
        if not line.startswith(" "):
            key = line.split(":")[0]
            skipping = key in changes
            if skipping and changes[key] is not None:
                out.append(f"{key}: {changes[key]}")
        if not skipping:
            out.append(line)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize(
    "text, match",
    [
        ("image_width: [640\n", "bad YAML syntax"),
        ("- 1\n- 2\n", "expected a YAML mapping"),
        (ros_with(image_width=None), "missing field 'image_width'"),
        (ros_with(camera_matrix=None), "missing field 'camera_matrix'"),
        (ros_with(image_width=640.5), "image_width must be a positive integer"),
        (ros_with(image_height=0), "image_height must be a positive integer"),
        (
            ros_with(camera_matrix="{rows: 2, cols: 2, data: [1, 0, 0, 1]}"),
            r"camera_matrix must have shape \(3, 3\)",
        ),
        (ros_with(camera_matrix="{rows: 3, cols: 3, data: [1, 0, 0, 1]}"), "rows=3, cols=3 but 4 values"),
        (ros_with(camera_matrix="{rows: 3, cols: 3}"), "camera_matrix is missing 'data'"),
        (ros_with(camera_matrix="[[.nan, 0, 320], [0, 800, 240], [0, 0, 1]]"), "camera_matrix contains NaN"),
        (ros_with(camera_matrix="[[800, 0, 320], [0, 800, 240], [0, 0, 2]]"), "upper triangular"),
        (ros_with(camera_matrix="[[0, 0, 320], [0, 800, 240], [0, 0, 1]]"), "zero focal length"),
        (ros_with(distortion_model="fisheye"), "distortion_model 'fisheye' is not supported"),
        (ros_with(distortion_model="equidistant"), "takes at most 4"),
        (
            ros_with(distortion_model=None, distortion_coefficients="[0.1, 0, 0, 0, 0, 0.1]"),
            "6 distortion coefficients",
        ),
        (
            ros_with(projection_matrix="{rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}"),
            r"projection_matrix must have shape \(3, 4\)",
        ),
        (ROS_YAML + "unit: cm\n", "unit must be one of"),
        (ros_with(distortion_model="none"), "'none' with non-zero distortion_coefficients"),
        (ROS_YAML + "R: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nrvec: [0, 0, 0]\n", "both R and rvec"),
        (ROS_YAML + "R: [[2, 0, 0], [0, 1, 0], [0, 0, 1]]\n", "R is not a rotation"),
        (ROS_YAML + "R: [1, 2]\n", "3x3 matrix or a Rodrigues vector"),
        (ROS_YAML + "T: [1, 2]\n", r"T must have shape \(3,\)"),
        (
            "%YAML:1.0\n---\nimage_width: 640\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: [\n",
            "bad OpenCV YAML syntax",
        ),
        (OPENCV_YAML.replace("image_height: 720\n", ""), "missing field 'image_height'"),
    ],
)
def test_yaml_errors(tmp_path, text, match):
    path = write(tmp_path, "calib.yaml", text)
    with pytest.raises(CalibrationFileError, match=match) as info:
        load_opencv_yaml(path)
    assert "calib.yaml" in str(info.value)


def test_yaml_missing_file_and_directory(tmp_path):
    with pytest.raises(CalibrationFileError, match="missing.yaml: file not found"):
        load_opencv_yaml(tmp_path / "missing.yaml")
    with pytest.raises(CalibrationFileError, match="is a directory"):
        load_opencv_yaml(tmp_path)


# --- TOML rigs -----------------------------------------------------------------------------

ANIPOSE_TOML = """[cam_0]
name = "A"
size = [ 1280, 1024,]
matrix = [ [ 1500.2, 0.0, 640.1,], [ 0.0, 1502.3, 511.8,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.21, 0.12, 0.0011, -0.0004, 0.0,]
rotation = [ 1.4, -0.5, 0.3,]
translation = [ 120.5, -30.2, 2400.0,]

[cam_1]
name = "B"
size = [ 1280, 1024,]
matrix = [ [ 1490.0, 0.0, 630.0,], [ 0.0, 1491.0, 520.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.19, 0.1, 0.0, 0.0, 0.01,]
rotation = [ -0.2, 2.1, 0.05,]
translation = [ -300.0, 10.0, 2600.0,]

[metadata]
adjusted = true
error = 0.42
"""

POSE2SIM_TOML = """[int_cam01_img]
name = "int_cam01_img"
size = [ 1088.0, 1920.0]
matrix = [ [ 1203.2, 0.0, 539.6], [ 0.0, 1201.3, 963.6], [ 0.0, 0.0, 1.0]]
distortions = [ -0.047, 0.02, 0.0002, -0.0006]
rotation = [ 1.6, -0.57, 0.52]
translation = [ 0.20, 0.67, 4.08]
fisheye = false

[int_cam02_img]
name = "int_cam02_img"
size = [ 1088.0, 1920.0]
matrix = [ [ 600.0, 0.0, 544.0], [ 0.0, 600.0, 960.0], [ 0.0, 0.0, 1.0]]
distortions = [ 0.01, -0.002, 0.0003, 0.0]
rotation = [ 0.1, 0.2, 0.3]
translation = [ -1.0, 0.5, 3.5]
fisheye = true

[metadata]
adjusted = false
error = 0.0
"""


def test_load_anipose_toml(tmp_path):
    cams = load_toml_rig(write(tmp_path, "calibration.toml", ANIPOSE_TOML))
    assert [c.name for c in cams] == ["A", "B"]
    assert all(
        c.unit == "mm" and (c.width, c.height) == (1280, 1024) and c.distortion_model == "plumb_bob"
        for c in cams
    )
    X = np.array([[0.0, 0.0, 0.0], [100.0, 200.0, 300.0], [-250.0, 50.0, -100.0]])
    ref = project_cv(
        X,
        [1.4, -0.5, 0.3],
        [120.5, -30.2, 2400.0],
        [[1500.2, 0, 640.1], [0, 1502.3, 511.8], [0, 0, 1]],
        [-0.21, 0.12, 0.0011, -0.0004, 0.0],
    )
    np.testing.assert_allclose(cams[0].project(X), ref, atol=1e-8)
    assert load_rig(tmp_path / "calibration.toml") == cams


def test_toml_rig_unit_inferred_only_when_nobody_says_it(tmp_path):
    pose2sim = write(tmp_path, "Calib.toml", POSE2SIM_TOML)
    # Pose2Sim writes metres without saying so: its cameras a few units from the origin.
    inferred = load_toml_rig(pose2sim)
    assert all(c.unit == "m" for c in inferred)
    assert inferred == load_toml_rig(pose2sim, unit="m") and load_rig(pose2sim) == inferred
    assert all(c.unit == "mm" for c in load_toml_rig(pose2sim, unit="mm"))  # the caller's word wins
    assert all(c.unit == "mm" for c in load_toml_rig(write(tmp_path, "a.toml", ANIPOSE_TOML)))


def test_load_pose2sim_toml(tmp_path):
    cams = load_toml_rig(write(tmp_path, "Calib.toml", POSE2SIM_TOML), unit="m")
    assert [c.name for c in cams] == ["int_cam01_img", "int_cam02_img"]
    assert (cams[0].width, cams[0].height) == (1088, 1920) and cams[0].unit == "m"
    assert cams[0].distortion_model == "plumb_bob" and cams[0].dist.tolist() == [
        -0.047,
        0.02,
        0.0002,
        -0.0006,
        0.0,
    ]
    assert cams[1].distortion_model == "equidistant"
    X = np.array([[0.0, 0.0, 0.0], [0.2, -0.3, 0.5]])
    ref = project_cv(
        X, [0.1, 0.2, 0.3], [-1.0, 0.5, 3.5], cams[1].K, [0.01, -0.002, 0.0003, 0.0], fisheye=True
    )
    np.testing.assert_allclose(cams[1].project(X), ref, atol=1e-8)


def test_save_load_toml_round_trip(tmp_path):
    cams = some_cameras()
    path = tmp_path / "rig.toml"
    save_toml_rig(cams, path)
    back = load_toml_rig(path)
    assert len(back) == len(cams)
    for a, b in zip(back, cams):
        # Rodrigues vector round trip: R to rounding, the rest exactly.
        np.testing.assert_allclose(a.R, b.R, atol=1e-14)
        assert a.replace(R=b.R) == b
    with pytest.raises(FileExistsError, match="overwrite=True"):
        save_toml_rig(cams, path)
    metres = [c.with_unit("m") for c in cams]
    save_toml_rig(metres, path, overwrite=True)
    assert all(c.unit == "m" for c in load_toml_rig(path))
    np.testing.assert_allclose(load_toml_rig(path, unit="mm")[0].t, cams[0].t, rtol=1e-15)
    with pytest.raises(CameraError, match="mix units"):
        save_toml_rig([cams[0], metres[1]], tmp_path / "mixed.toml")
    with pytest.raises(ValueError, match="empty"):
        save_toml_rig([], tmp_path / "empty.toml")


def toml_with(**changes):
    out = []
    for line in ANIPOSE_TOML.splitlines():
        key = line.split(" = ")[0]
        if key in changes and line.startswith(key + " = "):
            if changes[key] is None:
                continue
            line = f"{key} = {changes[key]}"
        out.append(line)
    return "\n".join(out) + "\n"


@pytest.mark.parametrize(
    "text, match",
    [
        ("[cam_0\nname = 1\n", "bad TOML syntax"),
        (toml_with(translation=None), r"\[cam_0\] missing field 'translation'"),
        (toml_with(matrix=None), r"\[cam_0\] missing field 'matrix'"),
        (toml_with(matrix="[[1.0, 0.0], [0.0, 1.0]]"), r"matrix must have shape \(3, 3\)"),
        (
            toml_with(matrix="[[1500.0, 0.0, 640.0], [0.0, 0.0, 512.0], [0.0, 0.0, 1.0]]"),
            r"\[cam_0\]: K is singular",
        ),
        (
            toml_with(matrix="[[1500.0, 0.0, 640.0], [0.0, 1500.0, 512.0], [0.0, 0.0, nan]]"),
            "matrix contains NaN",
        ),
        (toml_with(size="[1280]"), r"size must be \[width, height\]"),
        (toml_with(size="[1280.5, 1024]"), "width.*must be a positive integer"),
        (toml_with(distortions="[0.1, 0.0, 0.0, 0.0, 0.0, 0.0]"), "4, 5 or 8 numbers"),
        (toml_with(distortions='"none"'), "distortions must be numeric"),
        (toml_with(rotation="[0.1, 0.2]"), r"rotation must have shape \(3,\)"),
        (toml_with(rotation="[0.1, nan, 0.2]"), r"\[cam_0\] rotation contains NaN"),
        (toml_with(translation="[1.0, 2.0, inf]"), r"\[cam_0\] translation contains NaN or inf"),
        (
            toml_with(matrix="[[1500.0, 0.0, 640.0], [0.0, 1500.0, 512.0], [0.0, 0.0, 3.0]]"),
            r"\[cam_0\]: K must be upper",
        ),
        (toml_with(distortions="[0.0, 0.0, 0.0]"), "4, 5 or 8 numbers"),
        (ANIPOSE_TOML.replace("[cam_0]\n", "[cam_0]\nfisheye = 1\n"), "fisheye must be true or false"),
        (ANIPOSE_TOML.replace("error = 0.42", 'unit = "inch"'), "unit must be one of"),
        ("[metadata]\nerror = 0.1\n", "no camera tables"),
        ('metadata = "x"\n', "metadata must be a table"),
    ],
)
def test_toml_errors(tmp_path, text, match):
    path = write(tmp_path, "rig.toml", text)
    with pytest.raises(CalibrationFileError, match=match) as info:
        load_toml_rig(path)
    assert "rig.toml" in str(info.value)


def test_toml_missing_file_and_bad_unit_argument(tmp_path):
    with pytest.raises(CalibrationFileError, match="nope.toml: file not found"):
        load_toml_rig(tmp_path / "nope.toml")
    with pytest.raises(CalibrationFileError, match="unit must be one of"):
        load_toml_rig(write(tmp_path, "rig.toml", ANIPOSE_TOML), unit="cm")


def test_load_rig_dispatch(tmp_path):
    assert len(load_rig(write(tmp_path, "rig.toml", ANIPOSE_TOML))) == 2
    assert load_rig(write(tmp_path, "cam.yml", ROS_YAML))[0].name == "narrow_stereo"
    with pytest.raises(CalibrationFileError, match="unknown calibration format '.json'"):
        load_rig(tmp_path / "cameras.json")
    with pytest.raises(CalibrationFileError, match="no extension"):
        load_rig(tmp_path / "cameras")


def test_errors_are_value_errors():
    assert issubclass(CalibrationFileError, ValueError)
