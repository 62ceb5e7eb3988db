"""The two-person composite of the real balancing trial (lt_core.datasets.composite) and the
two-person scoring of lt_core.tools.evaluate_footage."""

import json

import numpy as np
import pytest

from lt_core.camera import Camera, load_rig
from lt_core.datasets import composite as comp
from lt_core.datasets.pose2sim import demo_trial
from lt_core.skeleton import BONES, JOINT_NAMES, PELVIS

T = np.asarray(comp.TRANSLATION_M)


@pytest.fixture(scope="module")
def cameras():
    info = demo_trial(comp.SOURCE_TRIAL)
    by_name = {c.name: c for c in load_rig(info.calibration_toml, unit="m")}
    return [by_name[n] for n in info.camera_names]


def standing_body(centre=(-1.0, 0.0, 0.0)) -> np.ndarray:
    """(17, 3) metres: a person standing at ``centre`` on the floor, arms out to the sides and one
    forward (depth spread, as the balancing subject's)."""
    joints = {
        "right_ankle": (0.0, -0.12, 0.10),
        "right_knee": (0.05, -0.12, 0.50),
        "right_hip": (0.0, -0.12, 0.92),
        "left_hip": (0.0, 0.12, 0.92),
        "left_knee": (-0.15, 0.14, 0.52),
        "left_ankle": (-0.30, 0.16, 0.15),
        "pelvis": (0.0, 0.0, 0.92),
        "spine": (0.0, 0.0, 1.15),
        "thorax": (0.0, 0.0, 1.42),
        "head_top": (0.0, 0.0, 1.75),
        "right_wrist": (0.45, -0.65, 1.30),
        "right_elbow": (0.20, -0.40, 1.40),
        "right_shoulder": (0.0, -0.18, 1.42),
        "left_shoulder": (0.0, 0.18, 1.42),
        "left_elbow": (0.0, 0.45, 1.45),
        "left_wrist": (0.0, 0.72, 1.50),
        "nose": (0.10, 0.0, 1.60),
    }
    return np.array([joints[n] for n in JOINT_NAMES]) + np.asarray(centre)


def test_source_frames_are_half_the_trial_away_and_continuous():
    s = comp.source_frames(100, 50)
    assert s[0] == 50 and s[49] == 99 and s[50] == 98 and s[99] == 49
    assert np.abs(np.diff(s)).max() == 1 and s.min() == 49 and s.max() == 99
    with pytest.raises(ValueError):
        comp.source_frames(10, 10)


def test_plane_homography_is_exact_on_its_plane(cameras):
    rng = np.random.default_rng(0)
    anchor = np.array([-1.0, 0.0, 0.9])
    for camera in cameras:
        for plane in ("vertical", "ray", "fronto"):
            n = comp.plane_normal(camera, anchor, plane)
            a = np.cross(n, [0.0, 0.0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0.0, 0.0])
            a /= np.linalg.norm(a)
            b = np.cross(n, a)
            X = anchor + rng.uniform(-0.8, 0.8, (50, 1)) * a + rng.uniform(-0.8, 0.8, (50, 1)) * b
            H = comp.plane_homography(camera, anchor, T, plane)
            warped = comp.warp_points(camera, H, camera.project(X))
            assert np.abs(warped - camera.project(X + T)).max() < 0.05, (camera.name, plane)


def test_body_warp_moves_the_bones_as_the_projection_does(cameras):
    """The compositor's warp (per pixel, the depth of the bone it shows) reads the moved joints and
    bone points from their own source pixels, on the trial's cameras: exactly where the pixel shows
    their own bone, within a few px where a bone up to 2 cm nearer covers it (fat capsules
    overlap at the joints); farther behind, the point is hidden. One plane through the pelvis is
    tens of pixels off for the cameras the move brings the person near (why the compositor does not
    use it alone)."""
    body = standing_body()
    samples = np.concatenate(
        [body] + [(1 - t) * body[[a for a, _ in BONES]] + t * body[[b for _, b in BONES]] for t in (0.3, 0.7)]
    )
    worst_plane = 0.0
    for camera in cameras:
        true = camera.project(samples + T)
        true_pin = camera.undistort_points(true)
        read = camera.distort_points(comp.moved_source_pixels(camera, body + T, T, true_pin))
        depth = comp.body_depth(camera, body + T, true_pin)
        own = camera.depth(samples + T)
        error = np.linalg.norm(read - camera.project(samples), axis=-1)
        exact, near = np.abs(depth - own) < 1e-3, depth > own - 0.02
        assert exact.sum() >= 15  # the others hidden behind the body (the far arm and leg), or nearly
        assert error[exact].max() < 0.05 and error[near].max() < 5.0, (camera.name, error[near].max())
        H = comp.plane_homography(camera, body[PELVIS], T)
        worst_plane = max(
            worst_plane, np.abs(comp.warp_points(camera, H, camera.project(body)) - true[:17]).max()
        )
    assert worst_plane > 10.0
    stats = comp.homography_error(cameras, body[None], T)
    assert all(s["median"] < 1.0 for s in stats["joints"]["body"].values())
    assert all(s["median"] < 40.0 for s in stats["surface"]["body"].values())


@pytest.fixture(scope="module")
def trial_frames(cameras):
    """Frames 0 and 1 of every view with their sources 50 and 51, and the trial's reference."""
    from lt_core.datasets.video import VideoReader
    from lt_core.models import blazepose_weights_path
    from lt_core.tools.reference3d import reference_for_trial

    blazepose_weights_path("pose_landmark_full")  # a clear error if setup did not fetch them
    info = demo_trial(comp.SOURCE_TRIAL)
    frames = []
    for name in info.camera_names:
        with VideoReader(info.videos[name]) as video:
            read = [video.read() for _ in range(52)]
        frames.append({f: read[f] for f in (0, 1, 50, 51)})
    return frames, reference_for_trial(comp.SOURCE_TRIAL)["points"]


def test_composite_draws_the_moved_person_where_its_reference_projects(cameras, trial_frames):
    frames, reference = trial_frames
    compositor = comp.Compositor(cameras, reference)
    assert list(compositor.sources[:2]) == [50, 51]
    fronts = []
    for v, camera in enumerate(cameras):
        for f in (0, 1):
            target, source = frames[v][f], frames[v][int(compositor.sources[f])]
            out, what = compositor.compose(v, f, target, source)
            assert out.shape == target.shape and out.dtype == np.uint8
            x0, y0, x1, y1 = what["box"]
            changed = np.any(out != target, axis=-1)
            assert changed.any() and not changed[:y0].any() and not changed[y1:].any()
            assert not changed[:, :x0].any() and not changed[:, x1:].any()
            alpha = np.zeros(target.shape[:2], np.float32)
            alpha[y0:y1, x0:x1] = what["alpha"]
            h, w = target.shape[:2]

            def alpha_at(points, alpha=alpha, h=h, w=w, camera=camera):
                uv = np.rint(camera.project(points)).astype(int)
                inside = np.isfinite(points).all(-1) & (uv[:, 0] >= 0) & (uv[:, 0] < w)
                inside &= (uv[:, 1] >= 0) & (uv[:, 1] < h)
                return alpha[uv[inside, 1], uv[inside, 0]]

            moved = alpha_at(compositor.moved[f])
            own = alpha_at(reference[f])
            fronts.append(what["front"])
            if what["front"]:
                # Nearer: the second person's joints show its pasted pixels.
                assert len(moved) >= 3 and (moved > 0.5).mean() >= 0.8, (camera.name, f, moved)
            else:
                # Farther: the first person keeps their pixels, the second shows beside them.
                assert (own < 0.5).mean() >= 0.8, (camera.name, f, own)
                assert (moved > 0.5).sum() >= 3, (camera.name, f, moved)
    assert any(fronts) and not all(fronts)  # in front in some views, behind in others
    # Deterministic: a fresh compositor (masks recomputed) draws the same pixels.
    again = comp.Compositor(cameras, reference, landmarker=compositor.landmarker)
    for v in range(len(cameras)):
        a, _ = compositor.compose(v, 1, frames[v][1], frames[v][51])
        b, _ = again.compose(v, 1, frames[v][1], frames[v][51])
        assert np.array_equal(a, b)


def test_composite_trial_does_nothing_when_current(tmp_path, monkeypatch):
    info = demo_trial(comp.SOURCE_TRIAL)
    for path in comp._outputs(tmp_path, info):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"made before")
    manifest = tmp_path / comp.MANIFEST
    manifest.write_text(json.dumps({"cache_key": comp.cache_key()}))
    assert comp.is_current(tmp_path)
    monkeypatch.setattr(comp, "Compositor", None)  # building would fail
    assert comp.composite_trial(tmp_path) == tmp_path
    assert all(p.read_bytes() == b"made before" for p in comp._outputs(tmp_path, info))
    stale = comp.cache_key()
    stale["translation_m"] = [0.0, 0.0, 0.0]
    manifest.write_text(json.dumps({"cache_key": stale}))
    assert not comp.is_current(tmp_path)
    manifest.write_text(json.dumps({"cache_key": comp.cache_key()}))
    (tmp_path / comp.REFERENCE_FILE).unlink()
    assert not comp.is_current(tmp_path)
    trial = comp.composite_demo_trial(tmp_path, build=False)
    assert list(trial.videos) == list(info.videos)
    assert [p.name for p in trial.videos.values()] == [p.name for p in info.videos.values()]


# --- evaluate_footage on two people ---------------------------------------------------------------


def _two_camera_rig():
    K = [[1000.0, 0.0, 500.0], [0.0, 1000.0, 500.0], [0.0, 0.0, 1.0]]
    # Looking along +y and along -x at the people (mm), z up.
    R1 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    R2 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    return [
        Camera(name="a", K=K, R=R1, t=-R1 @ [0.0, -5000.0, 1000.0], width=1000, height=1000),
        Camera(name="b", K=K, R=R2, t=-R2 @ [5000.0, 0.0, 1000.0], width=1000, height=1000),
    ]


def test_two_person_scoring_matches_people_and_counts_a_swapped_id():
    from lt_core.tools import evaluate_footage as ef

    cams = _two_camera_rig()
    F = 6
    a = standing_body((0.0, 0.0, 0.0)) * 1000.0
    b = standing_body((0.0, 1200.0, 0.0)) * 1000.0
    refs = np.stack([np.stack([a + [10.0 * f, 0, 0], b - [10.0 * f, 0, 0]]) for f in range(F)])

    def person(points, track_id, offset=20.0):
        p = points + offset  # 35 mm from its reference
        return (p, np.stack([c.project(p) for c in cams]), track_id, "tracking")

    run = {"people": [], "times_ms": [10.0] * F, "statuses": [["ok", "ok"]] * F}
    ids_a = [1, 1, 1, 2, 2, 2]
    ids_b = [2, 2, 2, 1, 1, 0]
    for f in range(F):
        people = [person(refs[f, 1], ids_b[f]), person(refs[f, 0], ids_a[f])]  # not in reference order
        if f == 4:  # a skeleton mixing both people: matched to neither
            mixed = np.where(np.arange(17)[:, None] % 2 == 0, refs[f, 0], refs[f, 1])
            people.append(person(mixed, 3))
        if f == 5:  # person 2 not reported
            people = people[1:]
        run["people"].append(people)
    row = ef.summarize_people("m", run, refs, cams)
    p1, p2 = row["people"]
    assert p1["frames_reported"] == 6 and p2["frames_reported"] == 5
    assert p1["track_ids"] == [1, 2] and p2["track_ids"] == [1, 2]
    assert p1["id_switches"] == 1 and p2["id_switches"] == 1
    assert p1["track_id_per_frame"] == ids_a and p2["track_id_per_frame"] == ids_b
    assert abs(p1["limb_median_mm"] - 20.0 * np.sqrt(3)) < 1e-6 and p1["limb_failures"] == 0
    assert p1["views_off_person"] == 0 and p1["views_used"] == 2 * F
    assert row["frames_with_unmatched"] == 1 and row["unmatched_people"] == 1 and row["max_unmatched"] == 1
    assert row["shared_track_ids"] == [1, 2]
    assert ef.id_switches([1, 0, 1, 2, 0, 2, 1]) == 2
    text = ef.markdown_people("balancing_two", [row], "note")
    assert (
        "| m | 1 | 34.6 / 34.6 mm |" in text
        and "| m | 2 |" in text
        and "| m | 1 / 6 (most at once 1) |" in text
    )
    # The single-person view of the same run: the first reference person is the subject, every
    # other reported person (the second one, the mixed skeleton) is someone else.
    subject = ef.subject_of(run, refs[:, 0], len(cams))
    assert subject["track_ids"] == ids_a and subject["others"] == [1, 1, 1, 1, 2, 0]
