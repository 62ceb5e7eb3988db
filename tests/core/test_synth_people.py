"""Several people per synthetic scene: windows, placements, crossing walks, occlusion and the people file.

Images are tiny (48-96 pixels) and sequences a few frames, so the file runs in seconds.
"""

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from lt_core import skeleton as sk
from lt_core.datasets import h36m_format as fmt
from lt_core.synth import PEOPLE_FILENAME, load_people
from lt_core.synth.body import Appearance, BodyShape, body_items
from lt_core.synth.config import SynthConfig
from lt_core.synth.generate import MANIFEST_NAME, generate_dataset, visible_views
from lt_core.synth.people import (
    CROSSING_CLOSEST_MM,
    MIN_PERSON_DISTANCE_MM,
    WALK_SPEED_MM_S,
    disjoint_windows,
    pelvis_distances,
)
from lt_core.synth.people_file import PeopleLabels, save_people
from lt_core.synth.render import Box, Capsule, Item, Material, Sphere, ViewRenderer
from lt_core.synth.rigs import h36m_rig, look_at
from lt_core.tools.synth import _parser as synth_parser
from lt_core.tools.synth import config_from_args

HEAD_TOP = sk.JOINT_NAMES.index("head_top")

BASE = SynthConfig(
    motion="01_01", frames=3, every_nth=10, rig="h36m", num_rigs=2, seed=0, image_size=(64, 64)
)


def _generate(out, **settings):
    return generate_dataset(out, dataclasses.replace(BASE, **settings), progress=False)


def _manifest(summary) -> dict:
    return json.loads((summary.out_dir / MANIFEST_NAME).read_text())


def _files(root) -> dict:
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _body(joints, person: dict) -> list:
    """A person's body items from the people file's joints and the manifest's shape and clothing."""

    def tuples(d):
        return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}

    return body_items(
        joints.astype(np.float64), BodyShape(**tuples(person["shape"])), Appearance(**tuples(person["look"]))
    )


def _rig_cameras(manifest: dict, subject: str, size) -> list:
    return [c.resized(*size) for c in h36m_rig(manifest["subjects"][subject]["calibration"]).cameras]


# --- the people file -----------------------------------------------------------------------


@pytest.mark.parametrize("num_people", [2, 3])
def test_people_datasets_hold_every_person(tmp_path, num_people):
    s = _generate(tmp_path / "d", num_people=num_people, occluder_prob=0.5)
    g = load_people(s.out_dir)
    assert s.people_path == s.out_dir / PEOPLE_FILENAME
    rows, p, c, j = 6, num_people, 4, sk.NUM_JOINTS
    assert g.num_frames == rows and g.num_people == p
    assert g.person_ids.tolist() == list(range(1, p + 1))
    assert g.joints_mm.shape == (rows, p, j, 3) and g.joints_mm.dtype == np.float32
    assert g.present.shape == (rows, p) and g.present.all() and np.isfinite(g.joints_mm).all()
    assert g.motion_frames.shape == (rows, p)
    assert g.visible_views.shape == (rows, p, c) and g.visible_views.dtype == bool
    assert g.boxes_tlbr.shape == (rows, p, c, 4) and g.pixel_person.shape == (rows, p, c, j)
    assert g.subject_names == ("S1", "S2") and g.camera_names == tuple(
        fmt.load_labels(s.labels_path)["camera_names"]
    )
    # Each person is in at least two views in every frame, and has a box in them.
    assert (g.visible_views.sum(axis=2) >= 2).all()
    assert (g.boxes_tlbr[g.visible_views][:, 2:] > g.boxes_tlbr[g.visible_views][:, :2]).all()
    # The labels file holds person 1, rows and frame numbers aligned with the people file.
    table = fmt.load_labels(s.labels_path)["table"]
    assert len(table) == rows
    assert np.array_equal(table["frame_idx"], g.frame_idx) and np.array_equal(
        table["subject_idx"], g.subject_idx
    )
    assert np.array_equal(table["keypoints"], g.joints_mm[:, 0])
    assert np.array_equal(table["bbox_by_camera_tlbr"], g.boxes_tlbr[:, 0])
    assert np.array_equal(g.motion_frames[:, 0], g.frame_idx)
    manifest = _manifest(s)
    assert manifest["num_people"] == [p, p] and manifest["paths"] == "static"
    for k, subject in enumerate(g.subject_names):
        r = g.rows(subject)
        people = manifest["subjects"][subject]["people"]
        assert [q["id"] for q in people] == list(range(1, p + 1))
        # Their own windows of the motion, never overlapping; their own bodies and clothes.
        spans = sorted(q["frames"] for q in people)
        assert all(a[1] < b[0] for a, b in zip(spans, spans[1:]))
        for q, person in enumerate(people):
            assert g.motion_frames[r, q].tolist() == list(
                range(person["frames"][0], person["frames"][1] + 1, 10)
            )
        assert (
            len({json.dumps(q["shape"]) for q in people}) == p
            and len({json.dumps(q["look"]) for q in people}) == p
        )
        assert (g.subject_idx[r] == k).all()
        # Bodies never interpenetrate: pelvises at least 0.6 m apart in every frame.
        for a in range(p):
            for b in range(a + 1, p):
                assert (
                    pelvis_distances(g.joints_mm[r, a], g.joints_mm[r, b]).min()
                    >= MIN_PERSON_DISTANCE_MM - 1e-3
                )
    # The Human3.6M reader crops person 1 out of the scene.
    from lt_core.datasets.human36m import Human36MMultiView

    sample = Human36MMultiView(s.out_dir, s.labels_path, undistorted=False, image_size=(32, 32))[0]
    np.testing.assert_allclose(sample["keypoints_3d"].numpy(), g.joints_mm[0, 0], atol=1e-3)
    # Every person's image files are there (one set of images per frame, all people in it).
    assert s.images_written == rows * c
    for row in table:
        subject = g.subject_names[row["subject_idx"]]
        assert fmt.image_path(s.out_dir, subject, "01_01", g.camera_names[0], row["frame_idx"]).is_file()


def test_people_file_is_deterministic_and_round_trips(tmp_path):
    a = _generate(tmp_path / "a", num_people=2, num_rigs=1)
    b = _generate(tmp_path / "b", num_people=2, num_rigs=1)
    assert a.people_path.read_bytes() == b.people_path.read_bytes()
    assert _files(a.out_dir) == _files(b.out_dir)
    g = load_people(a.people_path)
    again = load_people(save_people(tmp_path / "copy.npz", g))
    for field in dataclasses.fields(PeopleLabels):
        assert np.array_equal(getattr(g, field.name), getattr(again, field.name)), field.name
    # A single-person dataset has no people file.
    single = _generate(tmp_path / "single", num_rigs=1, frames=1)
    with pytest.raises(FileNotFoundError, match="num_people=1"):
        load_people(single.out_dir)


def test_one_person_renders_what_it_always_did(tmp_path):
    default = _generate(tmp_path / "default", occluder_prob=0.6, mirror_prob=0.5, pose_jitter_deg=5.0)
    one = _generate(tmp_path / "one", occluder_prob=0.6, mirror_prob=0.5, pose_jitter_deg=5.0, num_people=1)
    assert _files(default.out_dir) == _files(one.out_dir)
    manifest = _manifest(default)
    assert manifest["num_people"] == [1, 1] and manifest["paths"] == "static"
    assert "people" not in manifest["subjects"]["S1"] and not (default.out_dir / PEOPLE_FILENAME).exists()
    # (1, 1) asks for the people file: the same images and labels besides it.
    ranged = _generate(
        tmp_path / "ranged", occluder_prob=0.6, mirror_prob=0.5, pose_jitter_deg=5.0, num_people=(1, 1)
    )
    files, expected = _files(ranged.out_dir), _files(default.out_dir)
    assert PEOPLE_FILENAME in {str(name) for name in files}
    for name in (PEOPLE_FILENAME, MANIFEST_NAME):
        files.pop(Path(name), None)
        expected.pop(Path(name), None)
    assert files == expected
    g = load_people(ranged.out_dir)
    table = fmt.load_labels(default.labels_path)["table"]
    assert g.num_people == 1 and np.array_equal(g.joints_mm[:, 0], table["keypoints"])
    assert np.array_equal(g.boxes_tlbr[:, 0], table["bbox_by_camera_tlbr"])


def test_a_range_of_people_varies_per_sequence(tmp_path):
    s = _generate(tmp_path / "r", num_people=(1, 3), num_rigs=6, frames=1, image_size=(48, 48))
    g = load_people(s.out_dir)
    counts = g.present.sum(axis=1)
    assert g.num_people == 3 and len(set(counts.tolist())) >= 2 and counts.min() >= 1
    absent = ~g.present
    assert np.isnan(g.joints_mm[absent]).all() and (g.motion_frames[absent] == -1).all()
    assert (g.pixel_person[absent] == -1).all() and not g.visible_views[absent].any()
    assert g.present[:, 0].all()  # person 1 is in every scene


# --- crossing paths ------------------------------------------------------------------------


def _cross(o, a, b) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _path_crossing(p: np.ndarray, q: np.ndarray):
    """The first point where ground polylines (F, 2) ``p`` and ``q`` intersect, or None."""
    for i in range(len(p) - 1):
        for k in range(len(q) - 1):
            a, b, c, d = p[i], p[i + 1], q[k], q[k + 1]
            d1, d2, d3, d4 = _cross(c, d, a), _cross(c, d, b), _cross(a, b, c), _cross(a, b, d)
            if d1 * d2 <= 0 and d3 * d4 <= 0 and (d1 != d2):
                return a + (b - a) * d1 / (d1 - d2)
    return None


@pytest.mark.parametrize("num_people", [2, 3])
def test_crossing_paths_cross_without_touching(tmp_path, num_people):
    s = _generate(
        tmp_path / "x",
        num_people=num_people,
        paths="crossing",
        frames=16,
        every_nth=5,
        image_size=(48, 48),
        occluder_prob=0.0,
    )
    g, manifest = load_people(s.out_dir), _manifest(s)
    assert manifest["paths"] == "crossing"
    for subject in g.subject_names:
        r = g.rows(subject)
        pelvis = g.joints_mm[r][:, :, sk.PELVIS].astype(np.float64)  # (F, P, 3)
        people = manifest["subjects"][subject]["people"]
        for person in people:
            assert WALK_SPEED_MM_S[0] <= np.linalg.norm(person["walk_velocity_mm_s"]) <= WALK_SPEED_MM_S[1]
        # Persons 1 and 2 cross inside the volume (where cameras see the crossing point)...
        point = _path_crossing(pelvis[:, 0, :2], pelvis[:, 1, :2])
        assert point is not None, subject
        cams = _rig_cameras(manifest, subject, (48, 48))
        at = np.array([[[point[0], point[1], pelvis[:, :2, 2].mean()]]])
        assert visible_views(at, cams, margin_mm=0.0).sum() >= 2
        # ... their pelvises 0.3 m apart in 3D at least, closer than 0.6 m on the ground once.
        closest = pelvis_distances(g.joints_mm[r, 0], g.joints_mm[r, 1]).min()
        ground = np.linalg.norm(pelvis[:, 0, :2] - pelvis[:, 1, :2], axis=-1).min()
        assert closest >= CROSSING_CLOSEST_MM[0] - 1e-3 and ground < CROSSING_CLOSEST_MM[1]
        # They pass each other at different times: the crossing is not a collision.
        first_at = np.argmin(np.linalg.norm(pelvis[:, 0, :2] - point, axis=-1))
        second_at = np.argmin(np.linalg.norm(pelvis[:, 1, :2] - point, axis=-1))
        assert first_at != second_at
        # Others keep the static distance from the pair.
        for other in range(2, num_people):
            for q in (0, 1):
                assert (
                    pelvis_distances(g.joints_mm[r, q], g.joints_mm[r, other]).min()
                    >= MIN_PERSON_DISTANCE_MM - 1e-3
                )
        # Walks are straight lines on top of the capture: the root moves on (not back and forth).
        for q in range(num_people):
            travel = np.linalg.norm(pelvis[-1, q, :2] - pelvis[0, q, :2])
            assert travel > 0.5 * WALK_SPEED_MM_S[0] * (len(r) - 1) * 5 / 50.0


# --- occlusion and the joints on the images -----------------------------------------------


@pytest.fixture(scope="module")
def crowd(tmp_path_factory):
    """Four people, no floor or objects (so re-rendering the people alone reproduces the scene)."""
    out = tmp_path_factory.mktemp("crowd") / "d"
    s = _generate(
        out, num_people=4, num_rigs=1, frames=4, image_size=(96, 96), occluder_prob=0.0, floor_prob=0.0
    )
    return s, load_people(s.out_dir), _manifest(s)


def _rerender(crowd, row: int, view: int):
    """(all people's view, per-person views alone, the camera) of one frame rebuilt from the files."""
    s, g, manifest = crowd
    subject = g.subject_names[g.subject_idx[row]]
    cam = _rig_cameras(manifest, subject, (96, 96))[view]
    people = manifest["subjects"][subject]["people"]
    bodies = [_body(g.joints_mm[row, p], people[p]) for p in range(g.num_people)]
    renderer = ViewRenderer(cam)
    groups = [p for p, body in enumerate(bodies) for _ in body]
    together = renderer.render([it for body in bodies for it in body], groups=groups)
    alone = [renderer.render(body) for body in bodies]
    return together, groups, alone, cam


def test_people_hide_each_other_in_some_view(crowd):
    s, g, _ = crowd
    hidden = 0
    for row in range(g.num_frames):
        for v in range(len(g.camera_names)):
            together, groups, alone, cam = _rerender(crowd, row, v)
            pelvis_uv = np.rint(cam.project(g.joints_mm[row, :, sk.PELVIS].astype(np.float64))).astype(int)
            for p, (u, w) in enumerate(pelvis_uv):
                if not g.visible_views[row, p, v]:
                    continue
                seen = together.item_index[w, u]
                if seen < 0 or groups[seen] == p:
                    continue
                q = groups[seen]
                # Another person covers p's pelvis: p alone is there, and q is nearer the camera.
                assert alone[p].body_mask[w, u]
                assert cam.depth(g.joints_mm[row, q, sk.PELVIS].astype(np.float64)) < cam.depth(
                    g.joints_mm[row, p, sk.PELVIS].astype(np.float64)
                )
                # The people file says so too.
                assert g.pixel_person[row, p, v, sk.PELVIS] == q + 1
                assert not g.joints_visible[row, p, v, sk.PELVIS]
                hidden += 1
    assert hidden >= 1


def test_joints_fall_on_their_person_where_unoccluded(crowd):
    s, g, _ = crowd
    agree = total = unoccluded = 0
    for row in range(g.num_frames):
        for v in range(len(g.camera_names)):
            together, groups, alone, cam = _rerender(crowd, row, v)
            for p in range(g.num_people):
                # Each person's own box is the box of the person rendered alone.
                assert np.abs(g.boxes_tlbr[row, p, v] - np.array(alone[p].box)).max() <= 1
                if not g.visible_views[row, p, v]:
                    continue
                uv = np.rint(cam.project(g.joints_mm[row, p].astype(np.float64))).astype(int)
                for j, (u, w) in enumerate(uv):
                    if j == HEAD_TOP:  # 8 mm inside the hair: may fall a pixel off the silhouette
                        continue
                    # Alone, every joint lands on the person's body; together, on the person
                    # unless another one is in front (never on the background).
                    assert alone[p].body_mask[w, u], (row, v, p, sk.JOINT_NAMES[j])
                    seen = together.item_index[w, u]
                    assert seen >= 0
                    unoccluded += groups[seen] == p
                    total += 1
                    agree += g.pixel_person[row, p, v, j] == groups[seen] + 1
    assert unoccluded > 0.5 * total
    assert agree >= 0.99 * total  # the file's record of whose body each joint shows


# --- renderer groups and window draws ------------------------------------------------------


def test_group_boxes_are_each_persons_own_box():
    R, t = look_at((0.0, -4000.0, 1000.0), (0.0, 0.0, 1000.0))
    from lt_core.camera import Camera

    cam = Camera(
        name="c", K=[[150, 0, 79.5], [0, 150, 79.5], [0, 0, 1]], R=R, t=t, width=160, height=160, unit="mm"
    )
    near = [Item(Sphere([0.0, -1500.0, 1000.0], 150.0), Material((1, 0, 0)))]
    far = [Item(Capsule([0.0, 0.0, 500.0], [0.0, 0.0, 1500.0], 300.0), Material((0, 0, 1)))]
    wall = [
        Item(Box([300.0, -2500.0, 1000.0], np.eye(3), (100, 100, 900)), Material((0, 1, 0)), is_body=False)
    ]
    renderer = ViewRenderer(cam)
    view = renderer.render(near + far + wall, groups=[0, 1, -1])
    plain = renderer.render(near + far + wall)
    assert np.array_equal(view.rgb, plain.rgb) and view.box == plain.box and plain.group_boxes is None
    assert view.group_boxes.tolist() == [list(renderer.render(near).box), list(renderer.render(far).box)]
    with pytest.raises(ValueError, match="groups"):
        renderer.render(near + far, groups=[0])


def test_disjoint_windows_never_overlap():
    for seed in range(50):
        rng = np.random.default_rng(seed)
        starts = disjoint_windows(40, 9, 4, rng)
        spans = sorted((s, s + 9) for s in starts)
        assert spans[0][0] >= 0 and spans[-1][1] <= 40
        assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:]))
    with pytest.raises(ValueError, match="overlap"):
        disjoint_windows(40, 11, 4, np.random.default_rng(0))


# --- settings ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("value", "others"),
    [
        (0, {}),
        (5, {}),
        (1.5, {}),
        ("2", {}),
        (True, {}),
        (None, {}),
        ((3, 2), {}),
        ((0, 2), {}),
        ((1, 5), {}),
        ((1, 2, 3), {}),
        ((1.0, 2), {}),
    ],
)
def test_bad_num_people_raise(value, others, tmp_path):
    config = dataclasses.replace(BASE, num_people=value, **others)
    with pytest.raises(ValueError, match="num_people"):
        config.validate()
    with pytest.raises(ValueError, match="num_people"):
        generate_dataset(tmp_path / "bad", config, progress=False)
    assert not (tmp_path / "bad").exists()


def test_bad_paths_and_windows_raise(tmp_path):
    with pytest.raises(ValueError, match="paths"):
        dataclasses.replace(BASE, paths="zigzag").validate()
    for people in (1, (1, 3)):  # a crossing needs two people in every scene
        with pytest.raises(ValueError, match="crossing"):
            dataclasses.replace(BASE, num_people=people, paths="crossing").validate()
    SynthConfig(num_people=(2, 4), paths="crossing").validate()
    SynthConfig(num_people=np.int64(3)).validate()
    # Windows that do not overlap must fit in the motion (01_01: 1146 frames at 50 Hz).
    with pytest.raises(ValueError, match="num_people"):
        generate_dataset(tmp_path / "long", BASE, num_people=2, frames=600, every_nth=1, progress=False)
    with pytest.raises(ValueError, match="num_people"):
        generate_dataset(tmp_path / "all", BASE, num_people=2, frames=None, progress=False)
    assert not (tmp_path / "long").exists() and not (tmp_path / "all").exists()


def test_cli_people_flags():
    def config(*flags):
        return config_from_args(synth_parser().parse_args(["--out", "x", "--motion", "01_03", *flags]))

    assert config().num_people == 1 and config().paths == "static"
    assert config("--num-people", "3").num_people == 3
    assert config("--num-people", "2", "4", "--paths", "crossing") == SynthConfig(
        motion="01_03", num_people=(2, 4), paths="crossing"
    )
    with pytest.raises(ValueError, match="num-people"):
        config("--num-people", "1", "2", "3")
    with pytest.raises(SystemExit):
        config("--paths", "zigzag")
