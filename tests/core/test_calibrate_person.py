"""Extrinsics from a person (lt_core.calibration.person): synthetic rigs filming motion capture,
the rig comparison, --refine, and every refusal (a person in one view, a person standing still,
a camera that never sees them)."""

import numpy as np
import pytest

from lt_core.calibration import CalibrationError
from lt_core.calibration.person import (
    MIN_DISTINCT_POSES,
    REFERENCE_STATURE_M,
    PersonObservations,
    calibrate_person_extrinsics,
    distinct_poses,
    person_scale,
)
from lt_core.calibration.rig import (
    relative_rotation_errors,
    rig_similarity,
    rotation_angle_deg,
    transform_rig,
)
from lt_core.calibration.synthetic import person_observations, person_rig
from lt_core.datasets.mocap import load_cmu_motion


@pytest.fixture(scope="module")
def motion():
    """The held-out CMU motion at 10 Hz, metres, centred over the origin (z up, floor at 0)."""
    clip = load_cmu_motion("01_03", rate_hz=10, unit="m")
    joints = clip.joints.copy()
    joints[..., :2] -= joints[:, 6, :2].mean(axis=0)
    return joints


def _rig(n: int, seed: int):
    rng = np.random.default_rng(seed)
    return person_rig(n, rng), rng


@pytest.fixture(scope="module")
def four_cameras(motion):
    cams, rng = _rig(4, 4)
    obs = person_observations(cams, motion, rng, noise_px=2.0, swapped=0.03)
    return cams, obs, calibrate_person_extrinsics(obs, stature_m=REFERENCE_STATURE_M)


def test_synthetic_rig_recovered_within_the_issue_bounds(four_cameras, motion):
    cams, obs, result = four_cameras
    rel = relative_rotation_errors(result.cameras, cams)
    assert np.median(list(rel.values())) < 0.3  # the issue's bound: 0.3 deg median
    s, R, t = rig_similarity(result.cameras, cams)
    assert abs(1.0 / s - 1.0) < 0.01  # metric scale within 1 %
    aligned = transform_rig(result.cameras, s, R, t)
    assert max(np.linalg.norm(a.center - c.center) for a, c in zip(aligned, cams)) < 0.03
    # World frame: Z up within a few degrees of the truth's, the floor near the truth's floor.
    up = R @ np.array([0.0, 0.0, 1.0])
    assert np.degrees(np.arccos(np.clip(up[2], -1, 1))) < 6.0  # a playground climb, feet off the floor
    assert abs(t[2]) < 0.1
    assert result.method == "person" and result.stature_m == REFERENCE_STATURE_M
    assert result.path_world.shape == (len(motion), 3)
    for report in result.reports:
        assert report.rms_px < 4.0 and report.verdict.level == "ok"


def test_observations_given_are_not_modified(four_cameras, motion):
    cams, _, _ = four_cameras
    obs = person_observations(cams, motion[:60], np.random.default_rng(1), swapped=0.2)
    before = obs.points.copy(), obs.confidences.copy()
    messages = []
    calibrate_person_extrinsics(obs, stature_m=REFERENCE_STATURE_M, log=messages.append)
    assert np.array_equal(obs.points, before[0], equal_nan=True)
    assert np.array_equal(obs.confidences, before[1])
    assert any("mirrored back" in m for m in messages)  # a fifth of the readings were swapped


@pytest.mark.parametrize("n", [3, 8])
def test_three_and_eight_cameras(motion, n):
    cams, rng = _rig(n, 10 + n)
    obs = person_observations(cams, motion[::2], rng, noise_px=2.0)
    result = calibrate_person_extrinsics(obs, stature_m=REFERENCE_STATURE_M)
    rel = relative_rotation_errors(result.cameras, cams)
    assert np.median(list(rel.values())) < 0.3
    s, _, _ = rig_similarity(result.cameras, cams)
    assert abs(1.0 / s - 1.0) < 0.01


def test_default_stature_scales_by_the_guess(motion):
    """Without --stature the rig is scaled for a DEFAULT_STATURE_M adult: this short person's rig
    comes out larger by the ratio of the statures."""
    from lt_core.calibration.person import DEFAULT_STATURE_M

    cams, rng = _rig(3, 21)
    obs = person_observations(cams, motion[::2], rng)
    result = calibrate_person_extrinsics(obs)
    s, _, _ = rig_similarity(result.cameras, cams)
    assert 1.0 / s == pytest.approx(DEFAULT_STATURE_M / REFERENCE_STATURE_M, rel=0.01)
    assert "assuming a 1.7 m adult" in result.world


def test_refine_keeps_the_given_world_frame(motion, four_cameras):
    cams, obs, _ = four_cameras
    rng = np.random.default_rng(3)
    # The given rig: the truth moved into another world frame (turned, shifted, in mm), with every
    # camera then turned about its centre by about a degree (bumped).
    import cv2

    from lt_core.calibration.rig import stable_rotation

    turn = cv2.Rodrigues(np.array([0.3, -0.5, 2.0]))[0]
    moved = transform_rig(cams, 1.0, turn, np.array([5.0, -2.0, 0.5]))
    bumped = []
    for c in moved:
        R = stable_rotation(cv2.Rodrigues(rng.normal(0, np.radians(1.0), 3))[0] @ c.R)
        bumped.append(c.replace(R=R, t=-R @ c.center).with_unit("mm"))
    result = calibrate_person_extrinsics(obs, refine=bumped, unit="mm")
    assert result.unit == "mm"
    rel = relative_rotation_errors(result.cameras, moved)
    assert np.median(list(rel.values())) < 0.3  # the bumps are undone ...
    for mine, truth in zip(result.cameras, moved):  # ... in the given rig's world frame and scale
        assert np.linalg.norm(mine.center / 1000.0 - truth.center) < 0.1
        assert rotation_angle_deg(mine.R, truth.R) < 1.0
    assert "--refine" in result.world and result.stature_m is None
    with pytest.raises(CalibrationError, match="--refine has 3 cameras"):
        calibrate_person_extrinsics(obs, refine=bumped[:3])


def test_person_in_one_view_refused(four_cameras):
    _, obs, _ = four_cameras
    conf = obs.confidences.copy()
    conf[1:] = 0.0
    one = PersonObservations(obs.cameras, obs.points, conf, obs.frame_labels)
    with pytest.raises(CalibrationError, match="fewer than 2 cameras"):
        calibrate_person_extrinsics(one)


def test_camera_that_never_sees_the_person_named(four_cameras):
    _, obs, _ = four_cameras
    conf = obs.confidences.copy()
    conf[2] = 0.0
    blind = PersonObservations(obs.cameras, obs.points, conf, obs.frame_labels)
    with pytest.raises(
        CalibrationError, match=f"too few confident joints of the person in {obs.cameras[2].name}"
    ):
        calibrate_person_extrinsics(blind)


def test_person_standing_still_refused(four_cameras, motion):
    cams, _, _ = four_cameras
    still = np.repeat(motion[:1], 40, axis=0)
    obs = person_observations(cams, still, np.random.default_rng(0), noise_px=1.0)
    assert distinct_poses(obs.points, obs.usable()) < MIN_DISTINCT_POSES
    with pytest.raises(CalibrationError, match="hardly moves"):
        calibrate_person_extrinsics(obs)


def test_distinct_poses_counts_moving_frames(four_cameras, motion):
    cams, _, _ = four_cameras
    obs = person_observations(cams, motion[:100], np.random.default_rng(0), noise_px=0.0, missed=0.0)
    assert distinct_poses(obs.points, obs.usable()) >= MIN_DISTINCT_POSES


def test_scale_from_bones_and_bad_stature(motion, four_cameras):
    assert person_scale(motion, REFERENCE_STATURE_M) == pytest.approx(1.0, abs=0.02)
    assert person_scale(motion / 2.0, REFERENCE_STATURE_M) == pytest.approx(2.0, rel=0.02)
    _, obs, _ = four_cameras
    with pytest.raises(CalibrationError, match="--stature is the person's height in metres"):
        calibrate_person_extrinsics(obs, stature_m=172.0)
    nan = np.full_like(motion, np.nan)
    with pytest.raises(CalibrationError, match="no scale"):
        person_scale(nan)


def test_observations_shapes_checked(four_cameras):
    _, obs, _ = four_cameras
    with pytest.raises(ValueError, match="do not agree"):
        PersonObservations(obs.cameras[:3], obs.points, obs.confidences, obs.frame_labels)
    with pytest.raises(ValueError, match="joint_names"):
        PersonObservations(
            obs.cameras, obs.points, obs.confidences, obs.frame_labels, tuple("abcdefghijklmnopq")
        )


def test_rig_similarity_recovers_a_known_similarity(four_cameras):
    cams, _, _ = four_cameras
    from lt_core.calibration.rig import stable_rotation

    R = stable_rotation(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    moved = transform_rig(cams, 2.0, R, np.array([1.0, 2.0, 3.0]))
    for a, b in zip(cams, moved):  # the images are unchanged
        X = np.array([[0.3, -0.2, 1.1]])
        assert np.allclose(a.project(X), b.project(2.0 * X @ R.T + [1.0, 2.0, 3.0]), atol=1e-6)
    for rig in (cams, cams[:2]):  # two cameras: the axes make it determined
        s, R_fit, t_fit = rig_similarity(rig, [m for m, _ in zip(moved, rig)])
        assert s == pytest.approx(2.0) and np.allclose(R_fit, R, atol=1e-8)
        assert np.allclose(t_fit, [1.0, 2.0, 3.0], atol=1e-8)


def test_split_half_check_in_the_verdict(four_cameras, monkeypatch):
    """The two halves of a 37 s recording agree on the rig; a stricter limit turns the same
    figure into a warning with advice (never a failure by itself)."""
    import lt_core.calibration.person as person

    _, obs, result = four_cameras
    assert result.stability_deg is not None and result.stability_deg < 1.0
    assert result.verdict.level == "ok" and result.to_dict()["stability_deg"] == result.stability_deg
    monkeypatch.setattr(person, "RIG_STABILITY_DEG", (0.0, float("inf")))
    strict = calibrate_person_extrinsics(obs, stature_m=REFERENCE_STATURE_M)
    assert strict.verdict.level == "warn"
    assert any("two halves of the recording" in r and "record longer" in r for r in strict.verdict.reasons)
