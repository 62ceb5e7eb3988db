"""Geometric plausibility (lt_core.pipeline.plausibility): the rules on real motion capture and on
the absurd joints a two-view path can produce, then through the pipeline's real path (an oracle
model that reports what a wrong 2D stage would: a wrist 3 m from the body, a hand 60 m away).
"""

import numpy as np
import pytest
import torch
from test_pipeline import CAMERAS, OracleModel, render

from lt_core.camera import load_h36m_camera_parameters
from lt_core.datasets import load_cmu_motion
from lt_core.models import get_config
from lt_core.pipeline import PipelineConfig, PosePipeline, boxes_from_3d
from lt_core.pipeline import plausibility as pl
from lt_core.skeleton import BONES, NUM_JOINTS

L_WRIST, L_ELBOW, R_WRIST, NOSE, PELVIS = 15, 14, 10, 16, 6
LIMITS = pl.PlausibilityLimits()


@pytest.fixture(scope="module")
def cameras():
    return [load_h36m_camera_parameters()["S9"][name] for name in CAMERAS]


@pytest.fixture(scope="module")
def clips():
    return {name: load_cmu_motion(name, rate_hz=10.0, unit="mm").joints for name in ("01_01", "01_03")}


def check(points, cameras, unit="mm", valid=None, support=None, limits=LIMITS):
    """check_plausibility with the rig's volume; ``support`` (V, J) of the views used (default:
    all ``cameras`` support every joint)."""
    valid = np.ones(NUM_JOINTS, bool) if valid is None else valid
    support = np.ones((len(cameras), NUM_JOINTS), bool) if support is None else support
    volume = pl.capture_volume(cameras, limits, unit)
    return pl.check_plausibility(points, valid, support, volume, limits, unit)


def test_reference_bone_lengths_are_the_capture_medians(clips):
    joints = clips["01_01"]
    a, b = np.array(BONES).T
    medians = np.median(np.linalg.norm(joints[:, a] - joints[:, b], axis=-1), axis=0)
    np.testing.assert_allclose(pl.REFERENCE_BONE_LENGTHS_MM, medians, atol=1.0)


def test_path_lengths_are_sums_of_bones_along_the_tree():
    path = pl.REFERENCE_PATH_LENGTHS_MM
    bone = dict(zip(BONES, pl.REFERENCE_BONE_LENGTHS_MM))
    assert path.shape == (NUM_JOINTS, NUM_JOINTS) and np.isfinite(path).all()
    np.testing.assert_array_equal(path, path.T)
    assert (np.diag(path) == 0).all()
    for (i, j), length in bone.items():
        assert path[i, j] == length
    # Wrist to wrist: both forearms, upper arms and the shoulders to the thorax.
    arms = sum(bone[k] for k in [(10, 11), (11, 12), (8, 12), (8, 13), (13, 14), (14, 15)])
    assert path[R_WRIST, L_WRIST] == pytest.approx(arms)
    # Triangle inequality through every joint.
    assert (path[:, None, :] <= path[:, :, None] + path[None, :, :] + 1e-9).all()


@pytest.mark.parametrize("unit", ["mm", "m"])
def test_real_motion_is_plausible_in_every_frame(clips, cameras, unit):
    to_unit = 1.0 if unit == "mm" else 1e-3
    cams = [c.with_unit(unit) for c in cameras] if unit != "mm" else cameras
    for name, joints in clips.items():
        for f, points in enumerate(joints * to_unit):
            result = check(points, cams, unit)
            assert result.valid.all(), (name, f, result.rejected)
            assert 0.8 < result.scale < 1.2 and result.reason == ""
            assert sum(result.rejected.values()) == 0


def test_wrist_far_from_the_body_is_the_one_rejected(clips, cameras):
    points = clips["01_03"][5].copy()
    points[L_WRIST] += [3000.0, 0.0, 0.0]
    result = check(points, cameras)
    assert not result.valid[L_WRIST] and result.valid.sum() == NUM_JOINTS - 1
    assert result.rejected[pl.BONE_LENGTH] == 1
    # Without its elbow the bound is the path through the shoulder and thorax: still far beyond.
    valid = np.ones(NUM_JOINTS, bool)
    valid[L_ELBOW] = False
    result = check(points, cameras, valid=valid)
    assert not result.valid[L_WRIST] and result.valid.sum() == NUM_JOINTS - 2
    # A bone only too short (the wrist on its elbow): one of its two ends goes, nothing else.
    points = clips["01_03"][5].copy()
    points[L_WRIST] = points[L_ELBOW] + [1.0, 1.0, 1.0]
    result = check(points, cameras)
    assert result.valid[[L_WRIST, L_ELBOW]].sum() == 1 and result.valid.sum() == NUM_JOINTS - 1
    assert result.rejected[pl.BONE_LENGTH] == 1


def test_a_few_wrong_joints_never_take_the_good_ones(clips, cameras):
    rng = np.random.default_rng(0)
    joints = clips["01_03"]
    for f in range(0, len(joints), 7):
        points = joints[f].copy()
        wrong = rng.choice(NUM_JOINTS, size=3, replace=False)
        points[wrong] += rng.normal(size=(3, 3)) * 1500.0 + np.sign(rng.normal(size=(3, 3))) * 1500.0
        result = check(points, cameras)
        good = np.setdiff1d(np.arange(NUM_JOINTS), wrong)
        assert result.valid[good].all(), (f, wrong, result.valid)
        assert not result.valid[wrong].any(), (f, wrong, result.valid)


def test_giant_skeleton_rejected_whole(clips, cameras):
    points = clips["01_03"][3]
    pelvis = points[PELVIS]
    giant = pelvis + (points - pelvis) * 10.0
    result = check(giant, cameras)
    assert not result.valid.any() and result.rejected[pl.IMPLAUSIBLE_SKELETON] > 0
    assert sum(result.rejected.values()) == NUM_JOINTS  # the feet 10 m under the floor: outside
    assert "10 times an adult" in result.reason
    child = pelvis + (points - pelvis) * 0.6
    assert check(child, cameras).valid.all()


def test_a_unit_mix_up_is_named(clips, cameras):
    # Metre numbers read as millimetres (a Pose2Sim file loaded with unit="mm"): a 2 mm person.
    mislabelled = [c.with_unit("m").replace(unit="mm") for c in cameras]
    result = check(clips["01_03"][3] / 1000.0, mislabelled)
    assert not result.valid.any() and "are the cameras in m, not mm?" in result.reason, result.reason
    assert "load_rig(path, unit='m')" in result.reason


def test_outside_the_volume_and_unsupported(clips, cameras):
    points = clips["01_03"][3]
    far = points + [100_000.0, 0.0, 0.0]  # the whole person 100 m away
    result = check(far, cameras)
    assert not result.valid.any() and result.rejected[pl.OUTSIDE_VOLUME] == NUM_JOINTS
    # A configured box in metres, converted to the cameras' unit.
    box = pl.PlausibilityLimits(capture_volume_m=(-1, -1, 0, 1, 1, 0.5))
    result = check(points, cameras, limits=box)
    assert result.valid.sum() == (points[:, 2] <= 500).sum() and result.rejected[pl.OUTSIDE_VOLUME] > 0
    # One supporting view of two is not enough; one of one is.
    support = np.ones((2, NUM_JOINTS), bool)
    support[1, NOSE] = False
    result = check(points, cameras, support=support)
    assert not result.valid[NOSE] and result.rejected[pl.UNSUPPORTED] == 1
    assert not check(points, cameras, support=support[1:]).valid[NOSE]
    assert check(points, cameras, support=support[:1]).valid.all()


def test_view_support_needs_depth_and_agreement(clips, cameras):
    points = clips["01_03"][3].copy()
    cam = cameras[0]
    points[NOSE] = cam.center - 1000.0 * cam.R[2]  # a metre behind camera 0
    errors = np.zeros((4, NUM_JOINTS))
    errors[1, PELVIS] = 60.0
    support = pl.view_support(points, errors, cameras, np.full(4, 200.0), max_reprojection=0.25)
    assert not support[0, NOSE] and support[1:, NOSE].all()
    assert not support[1, PELVIS] and support[[0, 2, 3], PELVIS].all()  # 60 px > 0.25 x 200 px
    unknown = np.full((4, NUM_JOINTS), np.nan)  # no 2D joint to compare with
    assert not pl.view_support(points, unknown, cameras, np.full(4, 200.0), 0.25).any()


def test_nan_joints_and_empty_skeleton(clips, cameras):
    points = clips["01_03"][3].copy()
    valid = np.ones(NUM_JOINTS, bool)
    points[:4], valid[:4] = np.nan, False
    result = check(points, cameras, valid=valid)
    assert result.valid.tolist() == valid.tolist() and sum(result.rejected.values()) == 0
    empty = check(np.full((NUM_JOINTS, 3), np.nan), cameras, valid=np.zeros(NUM_JOINTS, bool))
    assert not empty.valid.any() and np.isnan(empty.scale)
    # Too few bones to know the scale: the human range bounds the pairs.
    two = np.zeros(NUM_JOINTS, bool)
    two[[L_WRIST, L_ELBOW]] = True
    assert check(clips["01_03"][3], cameras, valid=two).valid.sum() == 2


@pytest.mark.parametrize(
    "field, value",
    [
        ("capture_volume_m", (0, 0, 0, 1, 1)),
        ("capture_volume_m", (0, 0, 0, -1, 1, 1)),
        ("capture_volume_m", (0, 0, 0, np.inf, 1, 1)),
        ("capture_margin_m", -1.0),
        ("max_reprojection", 0.0),
        ("bone_tolerance", 1.0),
        ("bone_slack_m", np.nan),
    ],
)
def test_limit_errors(field, value):
    with pytest.raises(ValueError, match=field):
        pl.PlausibilityLimits(**{field: value}).validate()
    with pytest.raises(ValueError, match=field):
        PipelineConfig(model="tiny_alg", **{field: value}).validate()


# -- through the pipeline -------------------------------------------------------------------------
def _two_view_pipeline(joints, cameras, reported, **settings):
    cfg = PipelineConfig(model="tiny_alg", track=False, **settings)
    oracle = OracleModel(reported, get_config("tiny_alg"))
    pipe = PosePipeline(cfg, model=oracle)
    images = render(cameras, joints)
    images[1] = images[3] = None  # two cameras facing each other are left (54138969, 58860488)
    boxes = list(boxes_from_3d(joints, cameras, 1.25, 32.0))
    return pipe.process(images, cameras, boxes=boxes)


@pytest.mark.parametrize("plausibility", [True, False])
def test_pipeline_rejects_what_a_wrong_2d_stage_reports(clips, cameras, plausibility):
    joints = clips["01_03"][3]
    reported = joints.copy()
    reported[L_WRIST] += [3000.0, 0.0, 0.0]  # a wrist 3 m from the body, seen so by both views
    reported[R_WRIST] += [60_000.0, 0.0, 0.0]  # a hand 60 m away
    result = _two_view_pipeline(joints, cameras, torch.as_tensor(reported), plausibility=plausibility)
    assert (
        result.people[0].num_views_used == 2
        and np.isfinite(result.people[0].reprojection_errors[[0, 2]]).all()
    )
    if not plausibility:  # the precondition: both views agree with the absurd joints
        assert result.people[0].valid.all() and result.people[0].rejected == {}
        return
    assert result.people[0].valid.tolist() == [j not in (L_WRIST, R_WRIST) for j in range(NUM_JOINTS)]
    assert (
        result.people[0].rejected[pl.OUTSIDE_VOLUME] == 1 and result.people[0].rejected[pl.BONE_LENGTH] == 1
    )
    assert np.isnan(result.people[0].keypoints_3d[[L_WRIST, R_WRIST]]).all()
    assert (result.people[0].confidences[[L_WRIST, R_WRIST]] == 0).all()
    np.testing.assert_allclose(
        result.people[0].keypoints_3d[result.people[0].valid], joints[result.people[0].valid], atol=0.05
    )


def test_pipeline_rejected_skeleton_says_why(clips, cameras):
    joints = clips["01_03"][3]
    giant = joints[PELVIS] + (joints - joints[PELVIS]) * 10.0
    result = _two_view_pipeline(joints, cameras, torch.as_tensor(giant))
    assert not result.is_valid and not result.people[0].valid.any()
    assert result.people[0].rejected[pl.IMPLAUSIBLE_SKELETON] > 0 and "implausible skeleton" in result.reason
    # No plausible joint to measure a view's reprojection error on.
    assert np.isnan(result.people[0].reprojection_errors).all()
