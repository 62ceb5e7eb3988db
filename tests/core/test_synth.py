"""Synthetic data generator: body model, ray casting renderer, rigs, dataset writer and CLI.

Images are small (96-240 pixels) so the whole file runs in well under a minute.
"""

import dataclasses
import json
import math
import shlex
from pathlib import Path

import cv2
import numpy as np
import pytest

from lt_core import skeleton as sk
from lt_core.camera import Camera
from lt_core.datasets import h36m_format as fmt
from lt_core.datasets import load_cmu_motion, place_motion
from lt_core.synth.body import (
    LEFT_HUES,
    RIGHT_HUES,
    body_frame,
    body_items,
    random_appearance,
    random_body_shape,
)
from lt_core.synth.config import SynthConfig
from lt_core.synth.generate import (
    MANIFEST_NAME,
    check_motions,
    generate_dataset,
    random_occluders,
    visible_views,
)
from lt_core.synth.render import (
    Box,
    Capsule,
    Cylinder,
    Ellipsoid,
    Floor,
    Item,
    Material,
    NoiseField,
    Sphere,
    ViewRenderer,
    finish_image,
    random_background,
)
from lt_core.synth.rigs import h36m_rig, look_at, random_rig
from lt_core.tools.synth import _parser as synth_parser
from lt_core.tools.synth import config_from_args
from lt_core.tools.synth import main as synth_main

REPO = Path(__file__).resolve().parents[2]


def camera(
    position=(3000.0, -200.0, 1200.0),
    target=(0.0, 0.0, 1000.0),
    size=(160, 160),
    f=150.0,
    dist=(-0.25, 0.08, 0.001, -0.001, 0.0),
    name="c",
):
    R, t = look_at(position, target)
    w, h = size
    K = [[f, 0, (w - 1) / 2 + 3], [0, f, (h - 1) / 2 - 2], [0, 0, 1]]
    return Camera(name=name, K=K, R=R, t=t, dist=np.asarray(dist), width=w, height=h, unit="mm")


@pytest.fixture(scope="module")
def clip():
    return load_cmu_motion("01_01", rate_hz=50.0)


@pytest.fixture(scope="module")
def h36m_small():
    """The real Human3.6M cameras of S1 (real poses and lens distortion) rescaled to 240x240."""
    rig = h36m_rig("S1")
    return [c.resized(240, 240) for c in rig.cameras], rig.center


@pytest.fixture(scope="module")
def placed(clip, h36m_small):
    _, center = h36m_small
    turned = place_motion(clip, [0.0, 0.0], 0.7)  # rotation about the origin, then the shift
    return place_motion(turned, center[:2] - turned.joints[300, sk.PELVIS, :2], 0.0).joints[300]


# --- body ---------------------------------------------------------------------------------


def test_body_frame_is_right_handed_and_faces_forward():
    joints = np.zeros((17, 3))
    joints[:, 2] = 1000
    # A person facing +y: the right side is +x (z up).
    for j, _name in enumerate(sk.JOINT_NAMES):
        side = sk.side_of(j)
        joints[j, 0] = 150 if side == "right" else -150 if side == "left" else 0
    joints[sk.JOINT_NAMES.index("thorax"), 2] = 1500
    right, forward, up = body_frame(joints)
    np.testing.assert_allclose(right, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(up, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(forward, [0, 1, 0], atol=1e-12)


def test_body_items_cover_every_bone_and_joint(placed):
    rng = np.random.default_rng(3)
    items = body_items(placed, random_body_shape(rng), random_appearance(rng))
    names = [it.name for it in items]
    for part in ("thigh", "shin", "upper_arm", "forearm", "hand", "foot"):
        assert f"left_{part}" in names and f"right_{part}" in names
    for part in ("head", "neck", "chest", "waist", "hips", "shoulders"):
        assert part in names
    assert all(it.is_body for it in items)
    with pytest.raises(ValueError, match="joints"):
        body_items(placed[:16])


def test_body_shapes_vary_within_human_ranges():
    shapes = [random_body_shape(np.random.default_rng(s)) for s in range(40)]
    thighs = np.array([s.thigh for s in shapes])
    heads = np.array([s.head for s in shapes])
    chest = np.array([s.chest[0] for s in shapes])
    assert 45 < thighs.min() < thighs.max() < 100 and np.ptp(thighs) > 15
    assert 70 <= heads.min() and heads.max() <= 120 and np.ptp(heads[:, 2]) > 8
    assert 110 < chest.min() and chest.max() < 200


def test_side_tints_lie_in_their_fixed_hue_ranges():
    import colorsys

    for s in range(30):
        look = random_appearance(np.random.default_rng(s))
        for tint, (lo, hi) in ((look.left_tint, LEFT_HUES), (look.right_tint, RIGHT_HUES)):
            hue = colorsys.rgb_to_hsv(*tint)[0] * 360
            hue = hue - 360 if hue > 180 and lo < 0 else hue
            assert lo - 1e-6 <= hue <= hi + 1e-6


# --- renderer: geometry -------------------------------------------------------------------


def test_joints_project_onto_the_body(h36m_small, placed):
    """Every joint lies inside a body volume: its (distorted) projection is a body pixel."""
    cams, _ = h36m_small
    rng = np.random.default_rng(0)
    items = body_items(placed, random_body_shape(rng), random_appearance(rng))
    background = random_background(240, 240, rng)
    head_top = sk.JOINT_NAMES.index("head_top")
    for cam in cams:
        view = ViewRenderer(cam, background=background).render(items)
        uv = cam.project(placed)
        assert np.isfinite(uv).all()
        for j, (u, v) in enumerate(np.rint(uv).astype(int)):
            assert 0 <= u < cam.width and 0 <= v < cam.height
            if j == head_top:
                # The head reaches 8 mm (under a pixel here) past this joint: a body pixel next to it.
                assert view.body_mask[v - 1 : v + 2, u - 1 : u + 2].any()
                continue
            assert view.body_mask[v, u], (cam.name, sk.JOINT_NAMES[j])
            assert not np.array_equal(view.rgb[v, u], np.rint(background[v, u] * 255)), (
                "body pixel shows background"
            )


def test_sphere_centroid_matches_the_distorted_projection():
    cam = camera(size=(200, 200), f=160.0, dist=(-0.3, 0.1, 0.0, 0.0, 0.0))
    # Off the optical axis, where the lens moves the image of the point by several pixels: the
    # point 2.5 m deep on the ray of pixel (40, 45).
    pin = cam.undistort_points([40.0, 45.0])
    ray = np.linalg.solve(cam.K, [pin[0], pin[1], 1.0])
    centre = cam.center + 2500.0 * cam.R.T @ ray
    view = ViewRenderer(cam).render([Item(Sphere(centre, 120.0), Material((1, 0, 0)))])
    v, u = np.nonzero(view.body_mask)
    centroid = np.array([u.mean(), v.mean()])
    distorted = cam.project(centre)
    pinhole = cam.project(centre, distort=False)
    assert np.linalg.norm(distorted - pinhole) > 3.0
    assert np.linalg.norm(centroid - distorted) < 0.3
    # The silhouette's area is the one of a disc of the sphere's apparent radius (up to the
    # lens's local magnification): the radius is right, not only the centre.
    assert 0.6 < len(u) / (np.pi * (cam.fx * 120.0 / cam.depth(centre)) ** 2) < 1.1


@pytest.mark.parametrize("order", [0, 1])
def test_nearer_primitive_hides_the_one_behind(order):
    cam = camera(position=(0.0, -4000.0, 1000.0), target=(0.0, 0.0, 1000.0), dist=(0, 0, 0, 0, 0))
    near = Item(Sphere([0.0, -1500.0, 1000.0], 150.0), Material((1, 0, 0)), name="near")
    far = Item(Capsule([0.0, 0.0, 500.0], [0.0, 0.0, 1500.0], 800.0), Material((0, 0, 1)), name="far")
    items = [near, far] if order == 0 else [far, near]
    view = ViewRenderer(cam).render(items)
    u, v = np.rint(cam.project([0.0, 0.0, 1000.0])).astype(int)
    seen = items[view.item_index[v, u]]
    assert seen.name == "near"
    assert view.rgb[v, u, 0] > 100 and view.rgb[v, u, 2] == 0
    # Around the small near sphere (9 pixels radius) the far capsule (30) shows.
    assert view.item_index[v, u + 20] >= 0 and items[view.item_index[v, u + 20]].name == "far"


def test_every_primitive_kind_renders_where_it_projects():
    cam = camera(position=(0.0, -4000.0, 1000.0), target=(0.0, 0.0, 1000.0), size=(200, 200), f=400.0)
    # (primitive, its width along world x through (0, 0, 1000), depth of that silhouette)
    cases = [
        (Sphere([0, 0, 1000], 200), 400, 4000),
        (Capsule([-200, 0, 800], [200, 0, 1200], 120), 340, 4000),
        (Ellipsoid([0, 0, 1000], np.eye(3), (250, 150, 100)), 500, 4000),
        (Box([0, 0, 1000], np.eye(3), (200, 200, 300)), 400, 3800),
        (Cylinder([0, 0, 700], [0, 0, 1300], 200), 400, 4000),
    ]
    centre_px = np.rint(cam.project([0.0, 0.0, 1000.0])).astype(int)
    for prim, width_mm, depth_mm in cases:
        view = ViewRenderer(cam).render([Item(prim, Material((0.8, 0.8, 0.8)))])
        assert view.body_mask[centre_px[1], centre_px[0]], type(prim).__name__
        # The camera looks along +y: world x is image u, so the centre row spans the width.
        row = np.flatnonzero(view.body_mask[centre_px[1]])
        assert abs(len(row) - width_mm * cam.fx / depth_mm) <= 2.0, (type(prim).__name__, len(row))
        assert abs(row.mean() - centre_px[0]) <= 1.0


def test_floor_hides_what_is_below_it_and_lies_at_z0():
    cam = camera(position=(0.0, -4000.0, 1500.0), target=(0.0, 0.0, 0.0), dist=(0, 0, 0, 0, 0))
    floor = Floor(extent=5000.0)
    renderer = ViewRenderer(cam, floor=floor)
    buried = Sphere([0.0, 0.0, -300.0], 250.0)  # completely under the floor
    view = renderer.render([Item(buried, Material((1, 0, 0)))])
    assert not view.body_mask.any() and view.box == (0, 0, 0, 0)
    half = Sphere([0.0, 0.0, 0.0], 300.0)  # the upper half sticks out
    view = renderer.render([Item(half, Material((1, 0, 0)))])
    v, u = np.nonzero(view.body_mask)
    # Every visible pixel's ray hits the sphere above the floor: its centre row is the top.
    top = cam.project([0.0, 0.0, 300.0])
    bottom = cam.project([0.0, 0.0, -300.0])
    assert v.min() <= top[1] + 1.5 and v.max() < bottom[1] - 5


def test_boxes_contain_every_body_pixel_and_are_tight(h36m_small, placed):
    cams, _ = h36m_small
    rng = np.random.default_rng(1)
    items = body_items(placed, random_body_shape(rng), random_appearance(rng))
    for cam in cams:
        view = ViewRenderer(cam).render(items)
        top, left, bottom, right = view.box
        v, u = np.nonzero(view.body_mask)
        pin = cam.undistort_points(np.stack([u, v], axis=-1).astype(float))
        assert 0 < left and 0 < top and right < cam.width and bottom < cam.height  # not clipped here
        # Box: whole pixels of the undistorted image, bottom/right exclusive, one pixel of
        # margin around the body pixel centres (the silhouette lies up to a pixel beyond them).
        assert (pin[:, 0] >= left + 0.5 - 1e-6).all() and (pin[:, 0] <= right - 1.5 + 1e-6).all()
        assert (pin[:, 1] >= top + 0.5 - 1e-6).all() and (pin[:, 1] <= bottom - 1.5 + 1e-6).all()
        assert pin[:, 0].min() < left + 1.5 and pin[:, 0].max() > right - 2.5
        assert pin[:, 1].min() < top + 1.5 and pin[:, 1].max() > bottom - 2.5
        # The joints (in the undistorted plane) are inside it.
        jp = cam.project(placed, distort=False)
        assert (jp[:, 0] >= left - 0.5).all() and (jp[:, 0] <= right - 0.5).all()
        assert (jp[:, 1] >= top - 0.5).all() and (jp[:, 1] <= bottom - 0.5).all()


def test_box_is_zero_when_the_person_is_out_of_view(h36m_small, placed):
    cams, _ = h36m_small
    behind = placed + (cams[0].center - placed.mean(axis=0)) * 2.0  # far behind the camera
    view = ViewRenderer(cams[0]).render(body_items(behind))
    assert view.box == (0, 0, 0, 0) and not view.body_mask.any()


def test_left_and_right_limbs_look_different(h36m_small, placed):
    """Left limbs are warm (red minus blue high), right limbs cool, for any clothing."""
    cams, _ = h36m_small
    for seed in range(6):
        rng = np.random.default_rng(seed)
        items = body_items(placed, random_body_shape(rng), random_appearance(rng))
        view = ViewRenderer(cams[1]).render(items)
        chroma = {}
        for side in ("left", "right"):
            ids = [i for i, it in enumerate(items) if it.name.startswith(side) and "foot" not in it.name]
            rgb = view.rgb[np.isin(view.item_index, ids)].astype(float)
            assert len(rgb) > 50
            chroma[side] = np.mean((rgb[:, 0] - rgb[:, 2]) / (rgb.sum(axis=1) + 1))
        assert chroma["left"] - chroma["right"] > 0.1, (seed, chroma)


def test_occluders_hide_the_body_but_not_its_box(h36m_small, placed):
    cams, _ = h36m_small
    body = body_items(placed)
    cam = cams[2]
    wall = Item(
        Box(0.5 * (cam.center + placed[sk.PELVIS]) * [1, 1, 0] + [0, 0, 900], np.eye(3), (300, 300, 900)),
        Material((0.2, 0.9, 0.2)),
        is_body=False,
    )
    clear, blocked = ViewRenderer(cam).render(body), ViewRenderer(cam).render(body + [wall])
    assert blocked.body_mask.sum() < 0.8 * clear.body_mask.sum()
    assert not (blocked.body_mask & ~clear.body_mask).any()
    assert blocked.box == clear.box != (0, 0, 0, 0)
    # Random occluders stand between a camera and the person, clear of the body.
    rng = np.random.default_rng(0)
    occ = [o for _ in range(10) for o in random_occluders(rng, placed, cams)]
    assert occ and all(not o.is_body for o in occ)


def test_finish_image_noise_blur_and_determinism():
    img = np.full((64, 80, 3), 100, dtype=np.uint8)
    field = NoiseField(64, 80, np.random.default_rng(0))
    a = finish_image(img, np.random.default_rng(1), noise_sigma=0.02, noise=field)
    b = finish_image(img, np.random.default_rng(1), noise_sigma=0.02, noise=field)
    assert a.dtype == np.uint8 and a.shape == img.shape and np.array_equal(a, b)
    assert 3.5 < a.astype(float).std() < 6.5  # 0.02 x 255 = 5.1 grey levels
    edge = np.zeros((40, 40, 3), np.uint8)
    edge[:, 20:] = 200
    blurred = finish_image(edge, np.random.default_rng(0), blur_sigma=1.5)
    assert 0 < blurred[0, 19, 0] < 200 and blurred[0, 0, 0] == 0


def test_rendering_is_deterministic(h36m_small, placed):
    cams, _ = h36m_small

    def once(seed):
        rng = np.random.default_rng(seed)
        items = body_items(placed, random_body_shape(rng), random_appearance(rng))
        view = ViewRenderer(cams[0], background=random_background(240, 240, rng), floor=Floor()).render(items)
        return finish_image(view.rgb, rng, noise_sigma=0.01, blur_sigma=0.5), view.box

    a, b, c = once(5), once(5), once(6)
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    assert not np.array_equal(a[0], c[0])


# --- rigs -----------------------------------------------------------------------------------


def test_h36m_rig_is_the_real_one():
    rig = h36m_rig("S9")
    assert [c.name for c in rig.cameras] == ["54138969", "55011271", "58860488", "60457274"]
    assert [(c.width, c.height) for c in rig.cameras] == [
        (1000, 1002),
        (1000, 1000),
        (1000, 1000),
        (1000, 1002),
    ]
    assert all(c.has_distortion and c.unit == "mm" for c in rig.cameras)
    for cam in rig.cameras:
        uv = cam.project(rig.center)
        assert 0.3 * cam.width < uv[0] < 0.7 * cam.width and 0.3 * cam.height < uv[1] < 0.7 * cam.height
    with pytest.raises(ValueError, match="subject"):
        h36m_rig("S99")


@pytest.mark.parametrize("n", [2, 8])
def test_random_rig_cameras_see_the_volume_centre(n):
    for seed in range(2):
        rig = random_rig(n, np.random.default_rng([n, seed]), image_size=(320, 240))
        assert len(rig.cameras) == n and len({c.name for c in rig.cameras}) == n
        for cam in rig.cameras:
            assert (cam.width, cam.height) == (320, 240) and cam.unit == "mm"
            horizontal = np.linalg.norm(cam.center[:2] - rig.center[:2])
            assert 2500 - 1e-6 <= horizontal <= 6000 + 1e-6 and 500 <= cam.center[2] <= 2500
            assert cam.depth(rig.center) > 0
            u, v = cam.project(rig.center)
            assert 0.2 * cam.width < u < 0.8 * cam.width and 0.2 * cam.height < v < 0.8 * cam.height
            fov = np.degrees(2 * np.arctan(0.5 * max(cam.width, cam.height) / cam.fx))
            assert 30 - 1e-6 <= fov <= 100 + 1e-6
            # The lens is one-to-one over the image: every border pixel has a ray.
            s = np.linspace(0, 1, 21)
            border = np.concatenate([np.stack([s * 319, 0 * s], -1), np.stack([s * 319, 0 * s + 239], -1)])
            assert np.isfinite(cam.undistort_points(border)).all()
    with pytest.raises(ValueError, match="num_cameras"):
        random_rig(9, np.random.default_rng(0))


# --- generator --------------------------------------------------------------------------------


TINY = SynthConfig(
    motion="01_01", frames=3, every_nth=10, rig="h36m", num_rigs=2, seed=0, image_size=(96, 96)
)


def _generate(out, overwrite=False, **settings):
    return generate_dataset(out, dataclasses.replace(TINY, **settings), overwrite=overwrite, progress=False)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "train"
    return _generate(out, occluder_prob=0.5)


def test_generator_writes_a_readable_dataset(dataset):
    s = dataset
    labels = fmt.load_labels(s.labels_path)
    assert s.labels_path.name == fmt.LABELS_FILENAME
    assert labels["subject_names"] == ["S1", "S2"] and labels["action_names"] == ["01_01"]
    assert labels["camera_names"] == ["54138969", "55011271", "58860488", "60457274"]
    table = labels["table"]
    assert len(table) == s.num_frames == 6 and labels["cameras"].shape == (2, 4)
    assert table.dtype == fmt.table_dtype(4)
    for row in table:
        subject = labels["subject_names"][row["subject_idx"]]
        assert row["frame_idx"] % 10 == 0
        for _c, name in enumerate(labels["camera_names"]):
            img = cv2.imread(str(fmt.image_path(s.out_dir, subject, "01_01", name, row["frame_idx"])))
            assert img is not None and img.shape == (96, 96, 3)
    assert s.images_written == 24
    # Sequences are consecutive frames of the motion, 10 frames apart.
    for k in range(2):
        frames = table["frame_idx"][table["subject_idx"] == k]
        assert np.array_equal(np.diff(frames), [10, 10])


def test_generated_labels_match_the_images(dataset):
    """Cameras in the file reproduce the geometry: the keypoints project into the boxes, the
    person is fully in at least two views, and the images show the person inside the box."""
    labels = fmt.load_labels(dataset.labels_path)
    from lt_core.camera import cameras_from_h36m_labels

    cams = cameras_from_h36m_labels(labels, image_sizes={n: (96, 96) for n in labels["camera_names"]})
    manifest = json.loads((dataset.out_dir / MANIFEST_NAME).read_text())
    assert manifest["split"] == "train" and manifest["motion"] == "01_01"
    for row in labels["table"]:
        subject = labels["subject_names"][row["subject_idx"]]
        views = [cams[subject][n] for n in labels["camera_names"]]
        assert visible_views(row["keypoints"][None].astype(float), views).sum() >= 2
        for c, cam in enumerate(views):
            top, left, bottom, right = row["bbox_by_camera_tlbr"][c]
            jp = cam.project(row["keypoints"].astype(float), distort=False)
            inside = (
                (jp[:, 0] >= left - 0.5)
                & (jp[:, 0] <= right - 0.5)
                & (jp[:, 1] >= top - 0.5)
                & (jp[:, 1] <= bottom - 0.5)
            )
            if visible_views(row["keypoints"][None].astype(float), [cam])[0, 0]:
                assert inside.all()
    # A person is placed differently in each sequence.
    t = labels["table"]
    p0 = t["keypoints"][t["subject_idx"] == 0][0, sk.PELVIS]
    p1 = t["keypoints"][t["subject_idx"] == 1][0, sk.PELVIS]
    assert np.linalg.norm(p0[:2] - p1[:2]) > 1.0


def test_generator_is_deterministic(dataset, tmp_path):
    # Settings given as keywords (no config) are the same settings.
    settings = {**dataclasses.asdict(TINY), "occluder_prob": 0.5}
    again = generate_dataset(tmp_path / "again", progress=False, **settings)
    # Keywords replace fields of a given config.
    other = generate_dataset(tmp_path / "other", TINY, occluder_prob=0.5, seed=1, progress=False)
    a, b, c = (fmt.load_labels(s.labels_path) for s in (dataset, again, other))
    assert np.array_equal(a["table"], b["table"]) and np.array_equal(a["cameras"], b["cameras"])
    assert not np.array_equal(a["table"]["keypoints"], c["table"]["keypoints"])
    row = a["table"][0]
    path = fmt.image_path(dataset.out_dir, "S1", "01_01", "54138969", row["frame_idx"])
    same = fmt.image_path(again.out_dir, "S1", "01_01", "54138969", row["frame_idx"])
    assert path.read_bytes() == same.read_bytes()
    assert (dataset.out_dir / MANIFEST_NAME).read_text() == (again.out_dir / MANIFEST_NAME).read_text()


def test_random_rigs_with_fewer_used_cameras_mark_missing_views(tmp_path):
    s = _generate(
        tmp_path / "rand",
        rig="random",
        num_cameras=(2, 3),
        num_rigs=3,
        frames=2,
        image_size=(96, 80),
        lens_pool=2,
    )
    labels = fmt.load_labels(s.labels_path)
    assert labels["camera_names"] == ["cam0", "cam1", "cam2"]
    manifest = json.loads((s.out_dir / MANIFEST_NAME).read_text())
    for row in labels["table"]:
        subject = labels["subject_names"][row["subject_idx"]]
        used = manifest["subjects"][subject]["used_cameras"]
        assert 2 <= len(used) <= 3
        for c, name in enumerate(labels["camera_names"]):
            path = fmt.image_path(s.out_dir, subject, "01_01", name, row["frame_idx"])
            if name in used:
                assert cv2.imread(str(path)).shape == (80, 96, 3)
            else:
                assert not path.exists() and not row["bbox_by_camera_tlbr"][c].any()
    # Fewer lenses than cameras: the intrinsics repeat across rigs (each lens's rays are cached).
    assert len({rec["K"].tobytes() for rec in labels["cameras"].reshape(-1)}) <= 2


def test_train_and_test_motions_never_mix(tmp_path, dataset):
    assert check_motions("01_03") == "01_03"
    with pytest.raises(ValueError, match="mixes"):
        check_motions(["01_01", "01_03"])
    with pytest.raises(ValueError, match="mixes"):
        generate_dataset(tmp_path / "mixed", motion=["01_01", "01_03"], frames=1, progress=False)
    with pytest.raises(ValueError, match="split"):
        generate_dataset(tmp_path / "unknown", motion="02_01", frames=1, progress=False)
    assert not (tmp_path / "mixed").exists()
    # The held-out motion goes to its own folder, with its split recorded.
    test = _generate(tmp_path / "test", motion="01_03", num_rigs=1, frames=1)
    assert json.loads((test.out_dir / MANIFEST_NAME).read_text())["split"] == "test"
    assert fmt.load_labels(test.labels_path)["action_names"] == ["01_03"]
    # Adding the other motion to an existing dataset is refused...
    with pytest.raises(FileExistsError):
        _generate(dataset.out_dir, motion="01_03", frames=1)
    # ... and overwriting replaces it as a whole: no frame of the earlier motion stays behind.
    _generate(test.out_dir, motion="01_01", num_rigs=1, frames=1, overwrite=True)
    assert not list(test.out_dir.glob("*/01_03"))


def test_cli_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "cli"
    args = [
        "--out",
        str(out),
        "--motion",
        "01_01",
        "--frames",
        "1",
        "--image-size",
        "64",
        "64",
        "--no-progress",
    ]
    assert synth_main(args) == 0
    printed = capsys.readouterr().out
    assert "frames/s" in printed and "1 frames" in printed
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert synth_main(args + ["--seed", "3"]) == 2
    assert "not empty" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    assert synth_main(args + ["--seed", "3", "--overwrite"]) == 0
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} != before
    with pytest.raises(SystemExit):
        synth_main(["--out", str(tmp_path / "x"), "--motion", "01_02", "--frames", "1"])


BAD_SETTINGS = [
    ("motion", ["01_01", "01_03"], {}),
    ("motion", [], {}),
    ("rig", "ring", {}),
    ("num_rigs", 0, {}),
    ("num_rigs", 129, {}),
    ("num_rigs", True, {}),
    ("num_rigs", 1.5, {}),
    ("every_nth", 0, {}),
    ("rate_hz", 0.0, {}),
    ("rate_hz", math.nan, {}),
    ("rate_hz", "50", {}),
    ("lens_pool", 0, {}),
    ("frames", 0, {}),
    ("seed", -1, {}),
    ("num_cameras", 3, {}),  # the Human3.6M rig has 4
    ("num_cameras", 9, {"rig": "random"}),
    ("num_cameras", (3, 2), {"rig": "random"}),
    ("num_cameras", "four", {"rig": "random"}),
    ("occluder_prob", 1.5, {}),
    ("floor_prob", -0.1, {}),
    ("mirror_prob", math.nan, {}),
    ("pose_jitter_deg", 91.0, {}),
    ("pose_jitter_deg", -3.0, {}),
    ("jpeg_quality", 0, {}),
    ("jpeg_quality", 101, {}),
    ("undistorted_copies", "yes", {}),
    ("image_size", (8, 8), {}),
    ("image_size", (64, 64, 3), {}),
    ("image_size", "big", {"rig": "random"}),
    ("image_size", "random", {}),  # random sizes are for random rigs
]


@pytest.mark.parametrize(("field", "value", "others"), BAD_SETTINGS)
def test_synth_config_validate_names_the_bad_field(field, value, others, tmp_path):
    config = dataclasses.replace(SynthConfig(), **others, **{field: value})
    with pytest.raises(ValueError, match=field) as caught:
        config.validate()
    if field != "motion":  # the motion's message shows the captures' splits instead
        assert repr(value) in str(caught.value) or str(value) in str(caught.value)
    # The generator checks the settings before it touches the output folder.
    with pytest.raises(ValueError, match=field):
        generate_dataset(tmp_path / "bad", config, progress=False)
    assert not (tmp_path / "bad").exists()


def test_synth_config_defaults_and_good_settings_validate():
    SynthConfig().validate()
    SynthConfig(rig="random", num_cameras=(2, 8), image_size="random", lens_pool=None).validate()
    SynthConfig(rig="random", num_cameras=np.int64(3), seed=np.int64(7), image_size=[64, 48]).validate()
    assert SynthConfig(rig="random").camera_range == (4, 4)
    assert SynthConfig(rig="random", num_cameras=(2, 3)).camera_range == (2, 3)
    assert SynthConfig(image_size=[64, 48]).image_size_wh == (64, 48)
    with pytest.raises(TypeError):
        generate_dataset("unused", TINY, no_such_setting=1)


def test_cli_flags_map_to_the_config():
    def config(*flags):
        return config_from_args(synth_parser().parse_args(["--out", "x", "--motion", "01_01", *flags]))

    # The CLI's defaults are the config's.
    assert config() == SynthConfig(motion="01_01")
    flags = (
        "--frames 7 --rate-hz 25 --every-nth 3 --rig random --num-rigs 5 --num-cameras 2 6 --seed 9 "
        "--image-size 320 240 --lens-pool 3 --occluder-prob 0.1 --floor-prob 0.2 --mirror-prob 0.5 "
        "--pose-jitter-deg 12 --jpeg-quality 80 --undistorted-copies"
    )
    assert config(*flags.split()) == SynthConfig(
        motion="01_01",
        frames=7,
        rate_hz=25.0,
        every_nth=3,
        rig="random",
        num_rigs=5,
        num_cameras=(2, 6),
        seed=9,
        image_size=(320, 240),
        lens_pool=3,
        occluder_prob=0.1,
        floor_prob=0.2,
        mirror_prob=0.5,
        pose_jitter_deg=12.0,
        jpeg_quality=80,
        undistorted_copies=True,
    )
    assert config("--num-cameras", "3").num_cameras == 3
    assert config("--lens-pool", "0").lens_pool is None  # 0: a lens per camera
    with pytest.raises(ValueError, match="num-cameras"):
        config("--num-cameras", "2", "3", "4")


def test_cli_reports_bad_settings(tmp_path, capsys):
    base = ["--out", str(tmp_path / "o"), "--motion", "01_01", "--no-progress"]
    assert synth_main(base + ["--num-cameras", "2", "3", "4", "--rig", "random"]) == 2
    assert "--num-cameras takes N or LO HI" in capsys.readouterr().err
    assert synth_main(base + ["--jpeg-quality", "0"]) == 2
    assert "jpeg_quality" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_the_training_script_flags_make_valid_configs():
    """tools/train_default_weights.sh renders its datasets with lt-synth: its flags still parse."""
    script = (REPO / "tools" / "train_default_weights.sh").read_text().replace("\\\n", " ")
    commands = [
        shlex.split(line.split("lt-synth ", 1)[1]) for line in script.splitlines() if "lt-synth " in line
    ]
    assert commands
    for argv in commands:
        config_from_args(synth_parser().parse_args(argv)).validate()


def test_the_dataset_reader_crops_the_person(dataset):
    """Read back through the Human3.6M reader (raw images, undistorted while cropping): the
    keypoints project into every crop that has a box, through the crop's projection matrix."""
    from lt_core.datasets.human36m import Human36MMultiView

    ds = Human36MMultiView(dataset.out_dir, dataset.labels_path, undistorted=False, image_size=(64, 64))
    assert len(ds) == dataset.num_frames
    for i in (0, len(ds) - 1):
        sample = ds[i]
        assert tuple(sample["images"].shape) == (4, 3, 64, 64)
        P = sample["proj_matrices"].double().numpy()
        X = np.append(sample["keypoints_3d"].double().numpy(), np.ones((17, 1)), axis=1)
        for v in np.flatnonzero(sample["view_mask"].numpy()):
            h = X @ P[v].T
            uv = h[:, :2] / h[:, 2:]
            assert (uv > -1).all() and (uv < 65).all()
        assert float(sample["images"].std()) > 0.05  # a picture, not an empty (black) crop
