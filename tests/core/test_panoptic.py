"""CMU Panoptic reader on a fixture written by the test: 2 HD cameras (+ 1 VGA), tiny images."""

import json
import shutil

import cv2
import numpy as np
import pytest
import torch

from lt_core.camera import Camera
from lt_core.datasets.multiview import collate_multiview
from lt_core.datasets.panoptic import (
    COCO17_JOINT_NAMES,
    PANOPTIC_JOINT_NAMES,
    PANOPTIC_TO_COCO17,
    VERTICAL_AXIS,
    PanopticFormatError,
    PanopticMultiView,
    coco17_from_panoptic,
    load_panoptic_bodies,
    load_panoptic_calibration,
    panoptic_image_path,
)

SEQ = "171204_pose1"
W, H = 96, 80
CROP = (64, 64)
HD = ["00_03", "00_16"]
DIST = [-0.4, 0.1, 0.001, 0.0005, 0.0]
NOSE, LEFT_ANKLE = 1, 8  # Panoptic indices of the dotted joints
SINGLE_FRAMES = [0, 1, 3]  # frame 2: two bodies, frame 4: none

# Full-resolution chroma: 4:2:0 subsampling alone moves a small coloured dot's centroid by up
# to about half a pixel, more than the geometry under test.
JPEG_PARAMS = [
    cv2.IMWRITE_JPEG_QUALITY,
    98,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
]


def _look_at(eye, target=(0.0, -90.0, 0.0)):
    """World-to-camera R, t (cm) for a camera at ``eye``; world y points down, as image rows do."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def _calibration():
    entries = []
    for i, name in enumerate(HD):
        R, t = _look_at([260 * np.sin(1.6 * i), -110.0, -260 * np.cos(1.6 * i)])
        entries.append(
            {
                "name": name,
                "type": "hd",
                "resolution": [W, H],
                "panel": 0,
                "node": 3 + 13 * i,
                "K": [[70.0 + 3 * i, 0.0, 47.0], [0.0, 71.0, 40.5], [0.0, 0.0, 1.0]],
                "distCoef": DIST,
                "R": R.tolist(),
                "t": t[:, None].tolist(),
            }
        )
    R, t = _look_at([0.0, -300.0, 250.0])
    entries.append(
        {
            "name": "01_01",
            "type": "vga",
            "resolution": [64, 48],
            "K": np.eye(3).tolist(),
            "distCoef": [0, 0, 0, 0, 0],
            "R": R.tolist(),
            "t": t[:, None].tolist(),
        }
    )
    return {"calibDataSource": "test", "cameras": entries}


def _body(rng):
    """19 Panoptic joints (cm, y down: the floor is y = 0, heads near y = -170) with confidences."""
    xyz = np.column_stack([rng.uniform(-30, 30, 19), rng.uniform(-170, -10, 19), rng.uniform(-25, 25, 19)])
    xyz[NOSE, 1] = rng.uniform(-170, -150)
    xyz[LEFT_ANKLE, 1] = rng.uniform(-15, -5)
    conf = np.full(19, 0.8)
    conf[PANOPTIC_JOINT_NAMES.index("right_ear")] = -1.0  # not reconstructed
    return np.column_stack([xyz, conf])


def _dot(img, uv, colour):
    cv2.circle(img, tuple(int(round(c * 16)) for c in uv), 2 * 16, colour, -1, cv2.LINE_AA, shift=4)


@pytest.fixture(scope="module")
def panoptic(tmp_path_factory):
    root = tmp_path_factory.mktemp("panoptic")
    seq = root / SEQ
    (seq / "hdPose3d_stage1_coco19").mkdir(parents=True)
    (seq / f"calibration_{SEQ}.json").write_text(json.dumps(_calibration()))
    cams = load_panoptic_calibration(seq / f"calibration_{SEQ}.json")
    rng = np.random.default_rng(3)
    bodies = {}
    for frame in range(5):
        n = 2 if frame == 2 else 0 if frame == 4 else 1
        bodies[frame] = [_body(rng) for _ in range(n)]
        doc = {
            "version": 0.7,
            "univTime": 1000.0 + frame,
            "fpsType": "hd_29_97",
            "bodies": [{"id": k, "joints19": b.reshape(-1).tolist()} for k, b in enumerate(bodies[frame])],
        }
        (seq / "hdPose3d_stage1_coco19" / f"body3DScene_{frame:08d}.json").write_text(json.dumps(doc))
        for name in HD:
            img = np.zeros((H, W, 3), np.uint8)
            if n == 1:
                pts = cams[name].project(bodies[frame][0][:, :3] * 10.0)  # cameras are in mm
                _dot(img, pts[NOSE], (0, 0, 255))
                _dot(img, pts[LEFT_ANKLE], (0, 255, 0))
            path = panoptic_image_path(root, SEQ, name, frame)
            path.parent.mkdir(parents=True, exist_ok=True)
            assert cv2.imwrite(str(path), img, JPEG_PARAMS)
    return root, bodies


def _centroid(channel):
    w = channel.astype(np.float64) - np.median(channel)
    w[w < 0.3 * w.max()] = 0
    yy, xx = np.mgrid[0 : channel.shape[0], 0 : channel.shape[1]]
    return np.array([(w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()])


def test_joint_mapping_is_coco_order():
    assert len(PANOPTIC_TO_COCO17) == 17 and len(set(PANOPTIC_TO_COCO17)) == 17
    assert PANOPTIC_TO_COCO17 == (1, 15, 17, 16, 18, 3, 9, 4, 10, 5, 11, 6, 12, 7, 13, 8, 14)
    assert COCO17_JOINT_NAMES[0] == "nose" and COCO17_JOINT_NAMES[-1] == "right_ankle"
    # Neck (0) and body centre (2) are not COCO joints.
    assert 0 not in PANOPTIC_TO_COCO17 and 2 not in PANOPTIC_TO_COCO17
    joints = np.zeros((19, 4))
    joints[:, 0] = np.arange(19)
    joints[:, 3] = 0.5
    joints[PANOPTIC_JOINT_NAMES.index("left_eye"), 3] = 0.05
    xyz, valid = coco17_from_panoptic(joints)
    np.testing.assert_array_equal(xyz[valid, 0], np.array(PANOPTIC_TO_COCO17)[valid])
    assert valid.tolist() == [i != COCO17_JOINT_NAMES.index("left_eye") for i in range(17)]
    assert np.isnan(xyz[1]).all()


def test_calibration_reader(panoptic):
    root, _ = panoptic
    path = root / SEQ / f"calibration_{SEQ}.json"
    cams = load_panoptic_calibration(path)
    assert sorted(cams) == HD  # the VGA camera is filtered out
    assert load_panoptic_calibration(path, camera_type=None).keys() >= {"01_01"}
    entry = _calibration()["cameras"][1]
    cam = cams["00_16"]
    assert isinstance(cam, Camera) and cam.distortion_model == "plumb_bob"
    assert cam.unit == "mm" and cam.image_size == (W, H)
    np.testing.assert_allclose(cam.t, np.array(entry["t"])[:, 0] * 10.0)
    np.testing.assert_allclose(cam.dist, DIST)


def test_bad_files_name_the_file(tmp_path):
    bad = tmp_path / "calibration_x.json"
    bad.write_text("{not json")
    with pytest.raises(PanopticFormatError, match="calibration_x.json: bad JSON"):
        load_panoptic_calibration(bad)
    bad.write_text(json.dumps({"cameras": [{"name": "00_00", "type": "hd"}]}))
    with pytest.raises(PanopticFormatError, match="calibration_x.json: cameras\\[0\\] is missing field"):
        load_panoptic_calibration(bad)
    pose = tmp_path / "body3DScene_00000000.json"
    pose.write_text(json.dumps({"bodies": [{"id": 0, "joints19": [0.0] * 75}]}))
    with pytest.raises(PanopticFormatError, match="body3DScene_00000000.json: .*76 numbers"):
        load_panoptic_bodies(pose)
    with pytest.raises(PanopticFormatError, match="calibration_nope.json: file not found"):
        PanopticMultiView(tmp_path, ["nope"])


@pytest.mark.parametrize("unit", ["cm", "mm"])
def test_samples_project_onto_the_dots(panoptic, unit):
    root, bodies = panoptic
    ds = PanopticMultiView(
        root, [SEQ], unit=unit, image_size=CROP, pixel_convention="exact", return_cameras=True
    )
    assert ds.camera_names == HD and len(ds) == 3 and ds.num_skipped_not_single == 2
    assert ds.frame_indices.tolist() == SINGLE_FRAMES and ds.actions == [SEQ] * 3
    factor = 1.0 if unit == "cm" else 10.0
    mean, std = torch.tensor(ds.spec.mean).view(3, 1, 1), torch.tensor(ds.spec.std).view(3, 1, 1)
    for i, frame in enumerate(SINGLE_FRAMES):
        s = ds[i]
        body = bodies[frame][0]
        kp = s["keypoints_3d"].double().numpy()
        np.testing.assert_allclose(kp[0], body[NOSE, :3] * factor, rtol=1e-5)
        assert (
            s["keypoints_valid"].sum() == 16
            and not s["keypoints_valid"][COCO17_JOINT_NAMES.index("right_ear")]
        )
        hips = body[[6, 12], :3].mean(axis=0) * factor
        np.testing.assert_allclose(s["pelvis"].numpy(), hips, rtol=1e-5)
        assert s["view_mask"].all() and s["frame_idx"] == frame and s["subject"] == SEQ
        for v in range(2):
            pixels = ((s["images"][v] * std + mean) * 255).numpy()
            P = s["proj_matrices"][v].double().numpy()
            for coco, channel in ((0, 2), (COCO17_JOINT_NAMES.index("left_ankle"), 1)):
                x = P @ np.append(kp[coco], 1.0)
                expected = x[:2] / x[2]
                assert np.all((expected > 3) & (expected < CROP[0] - 4))
                assert np.linalg.norm(_centroid(pixels[channel]) - expected) < 0.4
            # The crop cameras stay in mm whatever the dataset's unit, and agree with P.
            cam = s["cameras"][v]
            x = P @ np.append(kp[0], 1.0)
            assert cam.unit == "mm"
            np.testing.assert_allclose(cam.project(kp[:1] * 10.0 / factor)[0], x[:2] / x[2], atol=1e-3)
    assert VERTICAL_AXIS == 1


def test_ignoring_distortion_moves_the_dots(panoptic):
    """The paper skipped undistortion; the option reproduces that and is measurably off here."""
    root, bodies = panoptic
    ds = PanopticMultiView(root, [SEQ], image_size=CROP, pixel_convention="exact", ignore_distortion=True)
    mean, std = torch.tensor(ds.spec.mean).view(3, 1, 1), torch.tensor(ds.spec.std).view(3, 1, 1)
    errors = []
    for i in range(len(ds)):
        s = ds[i]
        for v in range(2):
            pixels = ((s["images"][v] * std + mean) * 255).numpy()
            x = s["proj_matrices"][v].double().numpy() @ np.append(s["keypoints_3d"][0].double().numpy(), 1.0)
            errors.append(np.linalg.norm(_centroid(pixels[2]) - x[:2] / x[2]))
    assert min(errors) > 0.5  # every dot off by more than the 0.4 px the exact path achieves


def test_every_nth_missing_image_and_collate(panoptic, tmp_path):
    root, _ = panoptic
    ds = PanopticMultiView(root, [SEQ], image_size=CROP, every_nth_frame=3)
    assert ds.frame_indices.tolist() == [0, 3]
    copy = tmp_path / "copy"
    shutil.copytree(root / SEQ, copy / SEQ)
    panoptic_image_path(copy, SEQ, "00_16", 1).unlink()
    ds = PanopticMultiView(copy, [SEQ], cameras=["00_16", "00_03"], image_size=CROP)
    s = ds[1]
    assert s["camera_names"] == ["00_16", "00_03"] and s["view_mask"].tolist() == [False, True]
    assert (s["images"][0] == 0).all()
    batch = collate_multiview([ds[0], s])
    assert batch["images"].shape == (2, 2, 3) + CROP and batch["view_mask"].tolist() == [
        [True, True],
        [False, True],
    ]
    with pytest.raises(PanopticFormatError, match="no HD camera"):
        PanopticMultiView(root, [SEQ], cameras=["00_99"])


def test_image_of_the_wrong_size_is_an_error(panoptic, tmp_path):
    root, _ = panoptic
    copy = tmp_path / "copy"
    shutil.copytree(root / SEQ, copy / SEQ)
    cv2.imwrite(str(panoptic_image_path(copy, SEQ, "00_03", 0)), np.zeros((10, 12, 3), np.uint8))
    ds = PanopticMultiView(copy, [SEQ], image_size=CROP)
    with pytest.raises(ValueError, match="00_03_00000000.jpg: image is 12x10 but camera '00_03'"):
        ds[0]
