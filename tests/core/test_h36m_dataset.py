"""Human3.6M-format dataset: a tiny fixture written in the exact format, read back as samples.

Each image is black with two coloured dots where two joints project (red: left wrist, green:
right ankle), so the test can check that the returned crops and projection matrices agree.
"""

import shutil

import cv2
import numpy as np
import pytest
import torch

from lt_core.camera import Camera
from lt_core.datasets import h36m_format as fmt
from lt_core.datasets.augment import Augmentation
from lt_core.datasets.human36m import Human36MMultiView
from lt_core.datasets.multiview import InputSpec, MissingImageError, collate_multiview
from lt_core.models.presets import ModelConfig

SUBJECTS = ["S1", "S9"]
ACTIONS = ["Posing-1", "Greeting-2"]  # Greeting-2 of S9 is a damaged trial
CAMERAS = ["c0", "c1", "c2", "c3"]
FRAMES = [0, 1, 2]
SIZE = 128
RED_JOINT, GREEN_JOINT = 15, 0  # left wrist, right ankle
DIST = np.array([-0.3, 0.08, 0.002, -0.001, 0.0])
CROP = (64, 64)
ZERO_BOX = (0, 0, 2, 1)  # (subject, action, frame, camera) indices: S1 Posing-1 frame 2, camera c1: no box
MISSING_FILE = ("S1", "Greeting-2", "c2", 1)

# Full-resolution chroma: 4:2:0 subsampling alone moves a small coloured dot's centroid by up
# to about half a pixel, more than the geometry under test.
JPEG_PARAMS = [
    cv2.IMWRITE_JPEG_QUALITY,
    98,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
    cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
]


def _look_at(eye, target=(0.0, 0.0, 900.0)):
    """World-to-camera R, t for a camera at ``eye`` looking at ``target`` (z up, image y down)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def _cameras():
    cams = {}
    for s_i, subject in enumerate(SUBJECTS):
        cams[subject] = {}
        for c_i, name in enumerate(CAMERAS):
            angle = np.pi / 2 * c_i + 0.3 * s_i
            R, t = _look_at([2400 * np.cos(angle), 2400 * np.sin(angle), 1200.0])
            K = np.array([[105.0 + 5 * c_i, 0, 63.0 + c_i], [0, 104.0 + 5 * c_i, 64.5 - c_i], [0, 0, 1]])
            cams[subject][name] = Camera(
                name=name, K=K, R=R, t=t, dist=DIST, width=SIZE, height=SIZE, unit="mm"
            )
    return cams


def _pose(rng):
    """17 joints spread like a standing person around a random floor position (mm, z up)."""
    centre = np.array([*rng.uniform(-300, 300, 2), 0.0])
    offsets = np.column_stack(
        [rng.uniform(-350, 350, 17), rng.uniform(-250, 250, 17), rng.uniform(80, 1750, 17)]
    )
    # The two dotted joints far apart vertically, so that their dots never overlap in an image.
    offsets[GREEN_JOINT, 2] = rng.uniform(60, 150)
    offsets[RED_JOINT, 2] = rng.uniform(1000, 1400)
    return centre + offsets


def _dot(img, uv, colour):
    # Sub-pixel centre through cv2's fixed-point drawing (4 fractional bits).
    centre = tuple(int(round(c * 16)) for c in uv)
    cv2.circle(img, centre, 3 * 16, colour, thickness=-1, lineType=cv2.LINE_AA, shift=4)


def _write_fixture(root):
    rng = np.random.default_rng(0)
    cams = _cameras()
    rows = []
    for s_i, subject in enumerate(SUBJECTS):
        for a_i, action in enumerate(ACTIONS):
            for f in FRAMES:
                pose = _pose(rng)
                row = np.zeros((), dtype=fmt.TABLE_DTYPE)
                row["subject_idx"], row["action_idx"], row["frame_idx"] = s_i, a_i, f
                row["keypoints"] = pose
                for c_i, name in enumerate(CAMERAS):
                    cam = cams[subject][name]
                    uv = cam.project(pose, distort=False)
                    lo, hi = uv.min(axis=0) - 6, uv.max(axis=0) + 6
                    row["bbox_by_camera_tlbr"][c_i] = [lo[1], lo[0], hi[1], hi[0]]
                    for undistorted in (False, True):
                        img = np.zeros((SIZE, SIZE, 3), np.uint8)
                        pts = cam.project(pose, distort=not undistorted)
                        _dot(img, pts[RED_JOINT], (0, 0, 255))  # BGR red
                        _dot(img, pts[GREEN_JOINT], (0, 255, 0))
                        path = fmt.image_path(root, subject, action, name, f, undistorted=undistorted)
                        path.parent.mkdir(parents=True, exist_ok=True)
                        assert cv2.imwrite(str(path), img, JPEG_PARAMS)
                rows.append(row)
    table = np.array(rows, dtype=fmt.TABLE_DTYPE)
    s_i, a_i, f, c_i = ZERO_BOX
    table["bbox_by_camera_tlbr"][(s_i * len(ACTIONS) + a_i) * len(FRAMES) + f, c_i] = 0
    s, a, cam, f = MISSING_FILE
    fmt.image_path(root, s, a, cam, f, undistorted=True).unlink()
    fmt.image_path(root, s, a, cam, f, undistorted=False).unlink()
    labels = fmt.build_labels(SUBJECTS, CAMERAS, ACTIONS, cams, table)
    path = root / fmt.LABELS_FILENAME
    fmt.save_labels(labels, path)
    return path, cams


@pytest.fixture(scope="module")
def fixture(tmp_path_factory):
    root = tmp_path_factory.mktemp("h36m")
    labels_path, cams = _write_fixture(root)
    return root, labels_path, cams


def _centroid(channel: np.ndarray):
    w = channel.astype(np.float64) - np.median(channel)
    w[w < 0.3 * w.max()] = 0
    if w.sum() <= 0:
        return None
    yy, xx = np.mgrid[0 : channel.shape[0], 0 : channel.shape[1]]
    return np.array([(w * xx).sum() / w.sum(), (w * yy).sum() / w.sum()])


def _project(P, X):
    x = P @ np.append(X, 1.0)
    return x[:2] / x[2]


def _in_crop(uv, margin=4):
    return np.all(uv >= margin) and np.all(uv <= CROP[0] - 1 - margin)


# --- format ------------------------------------------------------------------------------


def test_format_roundtrip_and_fields(fixture, tmp_path):
    _, labels_path, cams = fixture
    labels = fmt.load_labels(labels_path)
    assert labels["subject_names"] == SUBJECTS and labels["camera_names"] == CAMERAS
    assert labels["cameras"].dtype == fmt.CAMERA_DTYPE and labels["cameras"].shape == (2, 4)
    assert labels["table"].dtype == fmt.table_dtype(4)
    assert labels["table"].dtype["subject_idx"] == np.int8 and labels["table"].dtype["frame_idx"] == np.int16
    np.testing.assert_allclose(labels["cameras"][1, 2]["t"][:, 0], cams["S9"]["c2"].t, rtol=1e-6)
    np.testing.assert_allclose(labels["cameras"][0, 0]["dist"], DIST, rtol=1e-6)
    # As the published files: a pickled dict read with np.load(...).item().
    raw = np.load(labels_path, allow_pickle=True).item()
    assert sorted(raw) == sorted(fmt.LABELS_KEYS)
    with pytest.raises(FileExistsError, match=str(labels_path)):
        fmt.save_labels(labels, labels_path)
    out = fmt.save_labels(labels, tmp_path / "labels.bin")  # the name is kept as given
    assert out.name == "labels.bin" and fmt.load_labels(out)["table"].shape == labels["table"].shape


def test_image_path_numbering(tmp_path):
    p = fmt.image_path(tmp_path, "S9", "Posing-1", "54138969", 0)
    assert p == tmp_path / "S9" / "Posing-1" / "imageSequence" / "54138969" / "img_000001.jpg"
    p = fmt.image_path(tmp_path, "S11", "Walking-2", "60457274", 1233, undistorted=True)
    assert p.parts[-3:] == ("imageSequence-undistorted", "60457274", "img_001234.jpg")
    assert len(fmt.H36M_ACTION_NAMES) == 30 and fmt.H36M_ACTION_NAMES[:2] == ("Directions-1", "Directions-2")
    assert fmt.is_damaged("S9", "Waiting-1") and not fmt.is_damaged("S11", "Waiting-1")


@pytest.mark.parametrize(
    "breakage, message",
    [
        (lambda d: d.pop("table"), "missing key"),
        (lambda d: d.update(camera_names=d["camera_names"][:3]), "cameras must have shape"),
        (lambda d: d["table"].__setitem__("action_idx", 5), "action_idx = 5 is out of range"),
        (lambda d: d["table"].__setitem__("frame_idx", -3), "negative"),
        (lambda d: d.update(table=d["table"][["subject_idx", "action_idx", "keypoints"]]), "missing field"),
        (lambda d: d["table"]["bbox_by_camera_tlbr"].__setitem__((0, 0), [50, 10, 40, 20]), "bottom > top"),
        (
            lambda d: d.update(
                cameras=d["cameras"].astype(
                    [("R", "f4", (3, 3)), ("t", "f4", (3,)), ("K", "f4", (3, 3)), ("dist", "f4", (5,))]
                )
            ),
            "shape \\(3, 1\\)",
        ),
    ],
)
def test_bad_labels_name_the_file(fixture, tmp_path, breakage, message):
    labels = fmt.load_labels(fixture[1])
    labels = {k: (v.copy() if isinstance(v, np.ndarray) else list(v)) for k, v in labels.items()}
    breakage(labels)
    path = tmp_path / "broken.npy"
    np.save(path, labels, allow_pickle=True)
    with pytest.raises(fmt.LabelsFileError, match=message) as info:
        fmt.load_labels(path)
    assert str(path) in str(info.value)
    with pytest.raises(fmt.LabelsFileError, match=str(path)):
        Human36MMultiView(fixture[0], path)


def test_unreadable_and_missing_labels_files(tmp_path):
    garbage = tmp_path / "garbage.npy"
    garbage.write_bytes(b"not numpy at all")
    with pytest.raises(fmt.LabelsFileError, match="garbage.npy: cannot read"):
        fmt.load_labels(garbage)
    plain = tmp_path / "plain.npy"
    np.save(plain, np.zeros(3))
    with pytest.raises(fmt.LabelsFileError, match="plain.npy: expected a pickled dict"):
        fmt.load_labels(plain)
    with pytest.raises(FileNotFoundError, match="nope.npy: labels file not found"):
        fmt.load_labels(tmp_path / "nope.npy")


def test_build_labels_rejects_values_that_do_not_fit():
    table = np.zeros(1, dtype=fmt.TABLE_DTYPE).astype(
        [(n, "i8" if n == "frame_idx" else fmt.TABLE_DTYPE[n]) for n in fmt.TABLE_DTYPE.names]
    )
    table["frame_idx"] = 40000
    with pytest.raises(ValueError, match="frame_idx"):
        fmt.build_labels(SUBJECTS[:1], CAMERAS, ACTIONS, np.zeros((1, 4), fmt.CAMERA_DTYPE), table)
    metres = {"S1": {c: cam.with_unit("m") for c, cam in _cameras()["S1"].items()}}
    with pytest.raises(ValueError, match="in mm"):
        fmt.build_labels(SUBJECTS[:1], CAMERAS, ACTIONS, metres, np.zeros(1, fmt.TABLE_DTYPE))


# --- dataset -----------------------------------------------------------------------------


@pytest.mark.parametrize("undistorted", [True, False])
def test_keypoints_project_onto_the_dots(fixture, undistorted):
    root, labels_path, _ = fixture
    ds = Human36MMultiView(
        root, labels_path, image_size=CROP, pixel_convention="exact", undistorted=undistorted, scale_bbox=1.2
    )
    assert len(ds) == len(SUBJECTS) * len(ACTIONS) * len(FRAMES)
    spec = ds.spec
    assert spec.channel_order == "BGR"  # the paper preset by default
    checked = 0
    for i in range(len(ds)):
        sample = ds[i]
        assert sample["images"].shape == (4, 3) + CROP and sample["images"].dtype == torch.float32
        assert sample["proj_matrices"].shape == (4, 3, 4) and sample["proj_matrices"].dtype == torch.float32
        # Undo the normalisation: channel c = (x / 255 - mean[c]) / std[c], channels as stored (BGR).
        mean, std = torch.tensor(spec.mean).view(3, 1, 1), torch.tensor(spec.std).view(3, 1, 1)
        for v in range(4):
            if not sample["view_mask"][v]:
                continue
            pixels = ((sample["images"][v] * std + mean) * 255).numpy()
            P = sample["proj_matrices"][v].double().numpy()
            for joint, channel in ((RED_JOINT, 2), (GREEN_JOINT, 1)):
                expected = _project(P, sample["keypoints_3d"][joint].double().numpy())
                if not _in_crop(expected):
                    continue
                found = _centroid(pixels[channel])
                assert found is not None, (i, v, joint)
                assert np.linalg.norm(found - expected) < 0.4, (i, v, joint, found, expected)
                checked += 1
    assert checked > 60


def test_rgb_preset_swaps_channels_and_normalises(fixture):
    root, labels_path, _ = fixture
    config = ModelConfig(
        name="t",
        backbone_depth=18,
        image_size=(64, 64),
        input_channel_order="RGB",
        input_mean=(0.5, 0.25, 0.0),
        input_std=(0.5, 0.25, 1.0),
        pixel_convention="exact",
    )
    bgr = Human36MMultiView(root, labels_path, image_size=CROP, pixel_convention="exact")[0]
    rgb = Human36MMultiView(root, labels_path, config=config)[0]
    assert InputSpec.from_config(config).image_size == CROP
    back_bgr = bgr["images"] * torch.tensor([0.229, 0.224, 0.225]).view(3, 1, 1) + torch.tensor(
        [0.485, 0.456, 0.406]
    ).view(3, 1, 1)
    back_rgb = rgb["images"] * torch.tensor([0.5, 0.25, 1.0]).view(3, 1, 1) + torch.tensor(
        [0.5, 0.25, 0.0]
    ).view(3, 1, 1)
    torch.testing.assert_close(back_rgb, back_bgr.flip(1), atol=1e-5, rtol=0)
    assert back_rgb[:, 0].max() > 0.5  # the red dot is in channel 0 of RGB input


def test_published_convention_crop_camera(fixture):
    root, labels_path, cams = fixture
    ds = Human36MMultiView(
        root, labels_path, subjects=["S9"], image_size=CROP, return_cameras=True, proj_dtype=torch.float64
    )
    sample = ds[0]
    row = ds.labels["table"][ds._rows[0]]
    top, left, bottom, right = row["bbox_by_camera_tlbr"][0].astype(float)
    box_side = max(bottom - top, right - left)
    cx, cy = (left + right) / 2, (top + bottom) / 2
    corner = np.floor([cx - box_side / 2, cy - box_side / 2])
    s = CROP[1] / round(box_side)
    cam = cams["S9"]["c0"]
    K = cam.K.copy()
    K[:2, 2] -= corner
    K[:2] *= s  # published: u * s, no half-pixel offset
    P = K @ np.column_stack([cam.R, cam.t])
    assert sample["proj_matrices"].dtype == torch.float64
    np.testing.assert_allclose(sample["proj_matrices"][0].numpy(), P, rtol=1e-6)
    assert sample["cameras"][0].distortion_model == "none" and sample["cameras"][0].image_size == (64, 64)
    assert sample["subject"] == "S9" and sample["action"] == "Posing-1" and sample["frame_idx"] == 0
    torch.testing.assert_close(sample["pelvis"], sample["keypoints_3d"][6])


def test_every_nth_and_damaged_and_grouping(fixture):
    root, labels_path, _ = fixture
    ds = Human36MMultiView(root, labels_path, image_size=CROP, every_nth_frame=2)
    assert sorted(set(ds.frame_indices.tolist())) == [0, 2] and len(ds) == 8
    full = Human36MMultiView(root, labels_path, image_size=CROP)
    assert full.damaged.sum() == 3 and all(
        a == "Greeting-2" and s == "S9" for a, s, d in zip(full.actions, full.subjects, full.damaged) if d
    )
    clean = Human36MMultiView(root, labels_path, image_size=CROP, exclude_damaged=True)
    assert len(clean) == 9 and ("S9", "Greeting-2") not in set(zip(clean.subjects, clean.actions))
    test = Human36MMultiView(root, labels_path, subjects=["S9"], actions=["Posing-1"], image_size=CROP)
    assert test.actions == ["Posing-1"] * 3 and test.subjects == ["S9"] * 3
    for i in range(len(test)):
        assert test[i]["action"] == test.actions[i]
    with pytest.raises(ValueError, match="S7"):
        Human36MMultiView(root, labels_path, subjects=["S7"])


def test_missing_views_are_masked(fixture):
    root, labels_path, _ = fixture
    ds = Human36MMultiView(root, labels_path, subjects=["S1"], image_size=CROP)
    zero_box = ds[ds.actions.index("Posing-1") + 2]
    assert zero_box["view_mask"].tolist() == [True, False, True, True]
    assert (zero_box["images"][1] == 0).all() and torch.isfinite(zero_box["proj_matrices"]).all()
    missing = ds[ds.actions.index("Greeting-2") + 1]
    assert missing["frame_idx"] == 1 and missing["view_mask"].tolist() == [True, True, False, True]
    assert (missing["images"][2] == 0).all() and (missing["images"][0] != 0).any()
    strict = Human36MMultiView(root, labels_path, subjects=["S1"], image_size=CROP, missing_image="error")
    with pytest.raises(MissingImageError, match="c2/img_000002.jpg: image file not found"):
        strict[strict.actions.index("Greeting-2") + 1]
    # A frame whose only view is the one with the missing file has nothing left to show.
    single = Human36MMultiView(
        root, labels_path, subjects=["S1"], actions=["Greeting-2"], views=["c2"], image_size=CROP
    )
    with pytest.raises(MissingImageError, match="no view left"):
        single[1]
    # Rows without any box among the chosen views are left out up front and counted.
    only_c1 = Human36MMultiView(
        root, labels_path, subjects=["S1"], actions=["Posing-1"], views=["c1"], image_size=CROP
    )
    assert len(only_c1) == 2 and only_c1.num_skipped_few_views == 1


def test_undecodable_image_is_an_error(fixture, tmp_path):
    root, labels_path, _ = fixture
    copy = tmp_path / "root"
    shutil.copytree(root / "S9" / "Posing-1", copy / "S9" / "Posing-1")
    fmt.image_path(copy, "S9", "Posing-1", "c0", 0, undistorted=True).write_bytes(b"broken")
    ds = Human36MMultiView(copy, labels_path, subjects=["S9"], actions=["Posing-1"], image_size=CROP)
    with pytest.raises(ValueError, match="img_000001.jpg: cannot decode"):
        ds[0]
    assert ds[1]["view_mask"].all()


def test_view_subset_and_augmented_collate(fixture):
    root, labels_path, _ = fixture
    ds = Human36MMultiView(root, labels_path, image_size=CROP, views=["c3", "c0"])
    assert ds.camera_names == ["c3", "c0"] and ds[0]["camera_names"] == ["c3", "c0"]
    aug = Augmentation(
        random_views=True, min_views=1, max_views=3, p_jitter=0.5, p_whole_frame=0.3, cube_rotation=True
    )
    train = Human36MMultiView(root, labels_path, subjects=["S9"], image_size=CROP, augment=aug, seed=7)
    a, b = train[4], train[4]
    torch.testing.assert_close(a["images"], b["images"])
    assert a["camera_names"] == b["camera_names"] and float(a["cube_rotation"]) == float(b["cube_rotation"])
    samples = [train[i] for i in range(len(train))]
    counts = [len(s["camera_names"]) for s in samples]
    assert min(counts) >= 1 and max(counts) <= 3 and len(set(counts)) > 1
    train.set_epoch(1)
    assert any(
        len(train[i]["camera_names"]) != counts[i]
        or not torch.equal(train[i]["images"], samples[i]["images"])
        for i in range(len(train))
    )
    batch = collate_multiview(samples[:4])
    V = max(counts[:4])
    assert batch["images"].shape == (4, V, 3) + CROP and batch["proj_matrices"].shape == (4, V, 3, 4)
    assert batch["view_mask"].sum(dim=1).tolist() == [int(s["view_mask"].sum()) for s in samples[:4]]
    for k, s in enumerate(samples[:4]):
        n = len(s["camera_names"])
        assert (batch["images"][k, n:] == 0).all() and not batch["view_mask"][k, n:].any()
        assert batch["camera_names"][k][n:] == [""] * (V - n)
    assert batch["keypoints_3d"].shape == (4, 17, 3) and batch["cube_rotation"].shape == (4,)
    assert batch["frame_idx"].dtype == torch.int64 and batch["subject"] == ["S9"] * 4
    assert torch.all((batch["cube_rotation"] >= 0) & (batch["cube_rotation"] < 2 * np.pi))
    loader = torch.utils.data.DataLoader(ds, batch_size=3, collate_fn=collate_multiview)
    first = next(iter(loader))
    assert first["images"].shape == (3, 2, 3) + CROP
