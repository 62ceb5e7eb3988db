"""Each person of a multi-person render alone (lt_core.synth.alone, lt-synth --alone-of).

Images are small (48-256 pixels) and sequences a few frames, so the file runs in seconds.
"""

import dataclasses
import json

import cv2
import numpy as np
import pytest

from lt_core.datasets import h36m_format as fmt
from lt_core.synth import load_people
from lt_core.synth.alone import alone_dirs, config_from_manifest, render_alone
from lt_core.synth.body import Appearance, BodyShape, body_items
from lt_core.synth.config import SynthConfig
from lt_core.synth.generate import MANIFEST_NAME, generate_dataset
from lt_core.synth.people_file import NOBODY, NOT_SEEN
from lt_core.synth.render import ViewRenderer
from lt_core.synth.rigs import h36m_rig
from lt_core.synth.scene import BLUR_SIGMA_PX
from lt_core.tools.synth import main as synth_main

SIZE = (256, 256)
BASE = SynthConfig(
    motion="01_01",
    frames=3,
    every_nth=10,
    rig="h36m",
    num_rigs=1,
    seed=3,
    image_size=SIZE,
    num_people=3,
    occluder_prob=0.5,
    floor_prob=1.0,
)
# Outside the others' silhouettes, grown by the blur's reach and to the JPEG blocks (16 x 16 with
# the chroma halved) they touch, plus the decoder's chroma upsampling (2 pixels), an image is the
# same bytes whether the others are there or not.
BLOCK = 16
REACH_PX = int(np.ceil(3 * BLUR_SIGMA_PX[1])) + 1


def _manifest(folder) -> dict:
    return json.loads((folder / MANIFEST_NAME).read_text())


def _image(folder, subject, camera, frame) -> np.ndarray:
    return cv2.imread(str(fmt.image_path(folder, subject, "01_01", camera, frame))).astype(np.int16)


def _tuples(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def _silhouettes(manifest: dict, people, row: int, subject: str):
    """((P, C, H, W) bool: each person's body alone in each camera's raw image, (C, H, W) int:
    the person (index) seen at each pixel with everyone there, -1 for none; objects left out)."""
    cams = [c.resized(*SIZE) for c in h36m_rig(manifest["subjects"][subject]["calibration"]).cameras]
    bodies = [
        body_items(
            people.joints_mm[row, p].astype(np.float64),
            BodyShape(**_tuples(person["shape"])),
            Appearance(**_tuples(person["look"])),
        )
        for p, person in enumerate(manifest["subjects"][subject]["people"])
    ]
    masks = np.array([[ViewRenderer(cam).render(body).body_mask for cam in cams] for body in bodies])
    groups = np.array([p for p, body in enumerate(bodies) for _ in body] + [-1])
    front = [groups[ViewRenderer(cam).render([it for b in bodies for it in b]).item_index] for cam in cams]
    return masks, np.array(front)


def _touched_blocks(mask: np.ndarray) -> np.ndarray:
    """The JPEG blocks ``mask`` (grown by the blur's reach) touches, grown by 2 pixels."""
    grown = cv2.dilate(mask.astype(np.uint8), np.ones((2 * REACH_PX + 1,) * 2, np.uint8)) > 0
    h, w = mask.shape
    hb, wb = -(-h // BLOCK), -(-w // BLOCK)
    padded = np.zeros((hb * BLOCK, wb * BLOCK), bool)
    padded[:h, :w] = grown
    blocks = padded.reshape(hb, BLOCK, wb, BLOCK).any(axis=(1, 3))
    touched = np.kron(blocks, np.ones((BLOCK, BLOCK), bool))[:h, :w]
    return cv2.dilate(touched.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = tmp_path_factory.mktemp("alone")
    full = generate_dataset(root / "full", BASE, progress=False)
    alone = render_alone(full.out_dir, root / "alone", progress=False)
    return full, alone, root


def test_alone_render_is_the_scene_without_the_others(scene):
    full, alone, _ = scene
    g, manifest = load_people(full.out_dir), _manifest(full.out_dir)
    assert sorted(alone) == [1, 2, 3]
    compared = {}  # person k's own pixels compared
    revealed, removed = [], []  # |alone - full| where another person hid k / stood alone
    for person, summary in alone.items():
        q = person - 1
        for row in range(g.num_frames):
            subject = g.subject_names[g.subject_idx[row]]
            frame = int(g.frame_idx[row])
            masks, front = _silhouettes(manifest, g, row, subject)
            for v, camera in enumerate(g.camera_names):
                a = _image(summary.out_dir, subject, camera, frame)
                f = _image(full.out_dir, subject, camera, frame)
                others = np.delete(masks[:, v], q, axis=0).any(axis=0)
                untouched = ~_touched_blocks(others)
                # Where only person k (and the backdrop, floor and objects) is seen: the same image.
                assert np.array_equal(a[untouched], f[untouched]), (person, row, camera)
                compared[person] = compared.get(person, 0) + int((untouched & masks[q, v]).sum())
                # Where another person was in front of k, k is seen now; where another one stood
                # before the backdrop, the backdrop is (objects, not re-rendered here, may cover both).
                near_k = cv2.dilate(masks[q, v].astype(np.uint8), np.ones((9, 9), np.uint8)) > 0
                hidden = masks[q, v] & (front[v] >= 0) & (front[v] != q)
                gone = others & ~near_k
                revealed.append(np.abs(a[hidden] - f[hidden]).ravel())
                removed.append(np.abs(a[gone] - f[gone]).ravel())
    assert min(compared.values()) > 1000  # a good share of each person's pixels was compared
    revealed, removed = np.concatenate(revealed), np.concatenate(removed)
    assert revealed.size > 100 and removed.size > 1000
    assert revealed.mean() > 10 and removed.mean() > 10


def test_alone_ground_truth_is_the_persons(scene):
    full, alone, _ = scene
    g = load_people(full.out_dir)
    full_manifest = _manifest(full.out_dir)
    for person, summary in alone.items():
        q = person - 1
        a = load_people(summary.out_dir)
        assert summary.people_path == summary.out_dir / "people.npz"
        assert a.subject_names == g.subject_names and a.camera_names == g.camera_names
        assert np.array_equal(a.person_ids, g.person_ids)
        assert np.array_equal(a.frame_idx, g.frame_idx) and np.array_equal(a.subject_idx, g.subject_idx)
        # Person k's own ground truth is the scene's ...
        for name in ("present", "joints_mm", "motion_frames", "visible_views", "boxes_tlbr"):
            assert np.array_equal(getattr(a, name)[:, q], getattr(g, name)[:, q], equal_nan=True), name
        # ... the others are absent ...
        others = np.delete(np.arange(g.num_people), q)
        assert not a.present[:, others].any() and np.isnan(a.joints_mm[:, others]).all()
        assert (a.motion_frames[:, others] == -1).all() and not a.visible_views[:, others].any()
        assert (a.boxes_tlbr[:, others] == 0).all() and (a.pixel_person[:, others] == NOT_SEEN).all()
        # ... and hide nothing: joints the scene showed stay shown, hidden ones are seen now.
        mine, theirs = a.pixel_person[:, q], g.pixel_person[:, q]
        assert (mine[theirs == person] == person).all()
        by_others = (theirs != person) & (theirs != NOBODY) & (theirs != NOT_SEEN)
        assert np.isin(mine[by_others], [person, NOBODY]).all()
        if by_others.any():
            assert (mine[by_others] == person).mean() > 0.8
        # The labels file holds person k (keypoints, its own boxes).
        table = fmt.load_labels(summary.labels_path)["table"]
        assert np.array_equal(table["keypoints"], g.joints_mm[:, q])
        assert np.array_equal(table["bbox_by_camera_tlbr"], g.boxes_tlbr[:, q])
        # Same scene: the manifest is the source's plus the person.
        manifest = _manifest(summary.out_dir)
        assert manifest.pop("alone") == person and manifest == full_manifest
    assert alone_dirs(full.out_dir.parent / "alone") == {p: s.out_dir for p, s in alone.items()}
    assert alone_dirs(alone[2].out_dir) == {2: alone[2].out_dir}


def test_config_from_manifest_round_trips(tmp_path):
    small = dataclasses.replace(BASE, image_size=(48, 48))
    for config in (
        small,
        dataclasses.replace(small, num_people=(1, 3), image_size=None, frames=1),  # the real sizes
        dataclasses.replace(
            small, rig="random", num_cameras=(2, 3), lens_pool=None, num_people=2, paths="crossing", frames=4
        ),
    ):
        s = generate_dataset(
            tmp_path / "d", dataclasses.replace(config, num_rigs=1), overwrite=True, progress=False
        )
        rebuilt = config_from_manifest(_manifest(s.out_dir))
        again = generate_dataset(tmp_path / "e", rebuilt, overwrite=True, progress=False)
        assert _manifest(again.out_dir) == _manifest(s.out_dir)
        assert load_people(again.out_dir).joints_mm.tobytes() == load_people(s.out_dir).joints_mm.tobytes()
    # 1 and (1, 1) have the same [1, 1]; the people recorded tell them apart.
    single = generate_dataset(tmp_path / "one", small, num_people=1, frames=1, progress=False)
    assert config_from_manifest(_manifest(single.out_dir)).num_people == 1
    lone = generate_dataset(tmp_path / "lone", small, num_people=(1, 1), frames=1, progress=False)
    assert config_from_manifest(_manifest(lone.out_dir)).num_people == (1, 1)


def test_alone_leaves_out_scenes_without_the_person(tmp_path):
    config = dataclasses.replace(BASE, num_people=(1, 3), num_rigs=5, frames=1, image_size=(48, 48))
    full = generate_dataset(tmp_path / "full", config, progress=False)
    g = load_people(full.out_dir)
    counts = g.present.sum(axis=1)
    assert len(set(counts.tolist())) >= 2  # the draw has scenes with fewer people
    three = render_alone(full.out_dir, tmp_path / "alone", [3], progress=False)[3]
    a = load_people(three.out_dir)
    with_three = np.flatnonzero(g.present[:, 2])
    assert a.num_frames == len(with_three) == three.num_frames and three.num_sequences == len(with_three)
    assert a.subject_names == g.subject_names  # every subject named, those without person 3 no rows
    assert np.array_equal(a.subject_idx, g.subject_idx[with_three])
    assert np.array_equal(a.joints_mm[:, 2], g.joints_mm[with_three, 2])
    assert a.present[:, 2].all() and not a.present[:, :2].any()
    labels = fmt.load_labels(three.labels_path)
    assert np.array_equal(labels["table"]["keypoints"], g.joints_mm[with_three, 2])
    subject = g.subject_names[g.subject_idx[with_three[0]]]
    assert fmt.image_path(
        three.out_dir, subject, "01_01", g.camera_names[0], g.frame_idx[with_three[0]]
    ).is_file()


def test_alone_refuses_what_it_cannot_do(tmp_path, scene):
    full, _, _ = scene
    single = generate_dataset(
        tmp_path / "single", BASE, num_people=1, frames=1, image_size=(48, 48), progress=False
    )
    with pytest.raises(ValueError, match="single-person"):
        render_alone(single.out_dir, tmp_path / "x", progress=False)
    for ids in ([0], [4], [1, 1], []):
        with pytest.raises(ValueError, match="person_ids"):
            render_alone(full.out_dir, tmp_path / "x", ids, progress=False)
    with pytest.raises(ValueError, match="alone"):
        generate_dataset(tmp_path / "y", BASE, alone=4, progress=False)
    with pytest.raises(ValueError, match="alone"):
        generate_dataset(tmp_path / "y", BASE, num_people=1, alone=1, progress=False)
    with pytest.raises(FileNotFoundError, match="manifest"):
        render_alone(tmp_path, tmp_path / "x", progress=False)
    # An alone render is not a scene of several people to take apart again.
    with pytest.raises(ValueError, match="already"):
        render_alone(scene[1][1].out_dir, tmp_path / "z", progress=False)


def test_cli_alone_of(tmp_path, scene, capsys):
    full, alone, _ = scene
    out = tmp_path / "cli"
    assert (
        synth_main(["--alone-of", str(full.out_dir), "--out", str(out), "--people", "2", "--no-progress"])
        == 0
    )
    assert "person 2" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["person2"]
    # The same files as the library call wrote.
    files = {
        p.relative_to(out / "person2"): p.read_bytes() for p in (out / "person2").rglob("*") if p.is_file()
    }
    ref = alone[2].out_dir
    assert files == {p.relative_to(ref): p.read_bytes() for p in ref.rglob("*") if p.is_file()}
    # Not empty: refused without --overwrite.
    assert (
        synth_main(["--alone-of", str(full.out_dir), "--out", str(out), "--people", "2", "--no-progress"])
        == 2
    )
    assert "not empty" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        synth_main(["--out", str(tmp_path / "m")])  # neither --motion nor --alone-of
    with pytest.raises(SystemExit):  # the scene is the source's
        synth_main(["--alone-of", str(full.out_dir), "--out", str(tmp_path / "m"), "--frames", "2"])
    with pytest.raises(SystemExit):
        synth_main(["--out", str(tmp_path / "m"), "--motion", "01_01", "--people", "1"])
