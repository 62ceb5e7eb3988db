"""Tests of the evaluation metrics (lt_core.metrics)."""

import math

import numpy as np
import pytest
import torch

from lt_core.metrics import (
    AVERAGE_KEY,
    MEAN_OF_ACTIONS_KEY,
    base_action_name,
    count_failures,
    evaluate_poses,
    mpjpe,
    mpjpe_relative,
    pa_mpjpe,
    pck_3d,
    per_action_mpjpe,
    per_frame_errors,
    per_joint_mpjpe,
    procrustes_align,
)
from lt_core.skeleton import JOINT_NAMES, NUM_JOINTS, PELVIS


def random_poses(rng, n=5, j=NUM_JOINTS):
    return rng.normal(scale=300.0, size=(n, j, 3))


def random_rotations(rng, n):
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    q = q * np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]
    q[np.linalg.det(q) < 0, :, 0] *= -1  # proper rotations only
    return q


def test_mpjpe_known_offsets(rng):
    gt = random_poses(rng)
    pred = gt + np.array([3.0, 4.0, 0.0])
    assert mpjpe(pred, gt) == pytest.approx(5.0)
    assert mpjpe_relative(pred, gt) == pytest.approx(0.0, abs=1e-9)  # a pure translation
    pred2 = gt.copy()
    pred2[:, 0] += [0.0, 0.0, 17.0]  # one joint off by 17 mm
    assert mpjpe(pred2, gt) == pytest.approx(17.0 / NUM_JOINTS)
    assert per_joint_mpjpe(pred2, gt)[0] == pytest.approx(17.0)
    assert np.allclose(per_joint_mpjpe(pred2, gt)[1:], 0.0)
    assert np.allclose(per_frame_errors(pred2, gt), 17.0 / NUM_JOINTS)


def test_relative_subtracts_each_root():
    gt = np.zeros((1, 3, 3))
    pred = np.zeros((1, 3, 3))
    pred[0, 1] = [10.0, 0, 0]  # the root moves: every other joint is 10 off relatively
    assert mpjpe_relative(pred, gt, root=1) == pytest.approx(20.0 / 3)  # root itself counts with 0
    assert mpjpe(pred, gt) == pytest.approx(10.0 / 3)
    assert per_joint_mpjpe(pred, gt, relative=True, root=1) == pytest.approx([10.0, 0.0, 10.0])


def test_valid_mask_excludes_joints(rng):
    gt = random_poses(rng, 4)
    pred = gt.copy()
    pred[:, 3] += 1000.0
    valid = np.ones((4, NUM_JOINTS), bool)
    valid[:, 3] = False
    assert mpjpe(pred, gt, valid) == pytest.approx(0.0)
    assert mpjpe(pred, gt, valid[..., None].astype(float)) == pytest.approx(0.0)
    assert np.isnan(per_joint_mpjpe(pred, gt, valid)[3])


def test_torch_inputs(rng):
    gt = random_poses(rng)
    pred = gt + rng.normal(size=gt.shape)
    expected = mpjpe(pred, gt)
    t_pred = torch.tensor(pred, requires_grad=True)
    assert mpjpe(t_pred, torch.tensor(gt)) == pytest.approx(expected)
    assert evaluate_poses(t_pred.float(), torch.tensor(gt))["mpjpe"] == pytest.approx(expected, rel=1e-5)


def test_nan_predictions_are_counted_and_excluded(rng):
    gt = random_poses(rng, 4)
    pred = gt + np.array([0.0, 6.0, 8.0])  # every joint 10 off
    pred[0, 2] = np.nan  # one failed joint
    pred[1] = np.nan  # a whole failed frame
    pred[2, 5, 1] = np.inf
    assert mpjpe(pred, gt) == pytest.approx(10.0)
    counts = count_failures(pred, gt)
    assert counts == {
        "evaluated_joints": 4 * NUM_JOINTS - NUM_JOINTS - 2,
        "failed_joints": NUM_JOINTS + 2,
        "frames_with_failures": 3,
        "frames_without_evaluated_joints": 1,
    }
    frame = per_frame_errors(pred, gt)
    assert np.isnan(frame[1]) and np.allclose(frame[[0, 2, 3]], 10.0)
    assert per_joint_mpjpe(pred, gt) == pytest.approx(np.full(NUM_JOINTS, 10.0))


def test_nan_root_fails_the_whole_relative_frame(rng):
    gt = random_poses(rng, 2)
    pred = gt + 5.0
    pred[0, PELVIS] = np.nan
    rel = count_failures(pred, gt, relative=True)
    assert rel["failed_joints"] == NUM_JOINTS and rel["evaluated_joints"] == NUM_JOINTS
    assert mpjpe_relative(pred, gt) == pytest.approx(0.0, abs=1e-9)
    assert count_failures(pred, gt)["failed_joints"] == 1


def test_nan_ground_truth_is_missing_not_failure(rng):
    gt = random_poses(rng, 2)
    pred = gt + np.array([1.0, 0.0, 0.0])
    gt[0, 4] = np.nan
    pred[0, 4] = np.nan
    counts = count_failures(pred, gt)
    assert counts["failed_joints"] == 0 and counts["evaluated_joints"] == 2 * NUM_JOINTS - 1
    assert mpjpe(pred, gt) == pytest.approx(1.0)


def test_nothing_to_evaluate_is_nan_with_counts(rng):
    gt = random_poses(rng, 2)
    pred = np.full_like(gt, np.nan)
    assert math.isnan(mpjpe(pred, gt)) and math.isnan(pa_mpjpe(pred, gt))
    assert pck_3d(pred, gt) == 0.0  # failures are misses
    assert math.isnan(pck_3d(pred, gt, valid=np.zeros((2, NUM_JOINTS))))
    result = evaluate_poses(pred, gt)
    assert result["counts"]["evaluated_joints"] == 0 and result["counts"]["failed_joints"] == 2 * NUM_JOINTS
    assert result["pa_failed_frames"] == 2


def test_pa_mpjpe_removes_similarity(rng):
    gt = random_poses(rng, 6)
    noisy = gt + rng.normal(scale=10.0, size=gt.shape)
    rot = random_rotations(rng, 6)
    scale = rng.uniform(0.5, 2.0, size=(6, 1, 1))
    moved = scale * np.einsum("nab,njb->nja", rot, noisy) + rng.normal(scale=1000.0, size=(6, 1, 3))
    assert pa_mpjpe(scale * np.einsum("nab,njb->nja", rot, gt) + 100.0, gt) == pytest.approx(0.0, abs=1e-8)
    # Invariant to any similarity of the prediction, frame by frame.
    assert pa_mpjpe(moved, gt) == pytest.approx(pa_mpjpe(noisy, gt), rel=1e-9)
    assert pa_mpjpe(noisy, gt) < mpjpe(noisy, gt)


def handedness(poses):
    """(N,) sign of the triple product of three bone vectors of each centred pose."""
    a, b, c = (poses[:, i] - poses[:, 1] for i in (0, 2, 3))
    return np.sign(np.einsum("ni,ni->n", np.cross(a, b), c))


def test_pa_excludes_reflections(rng):
    gt = random_poses(rng, 3)
    mirrored = gt * np.array([-1.0, 1.0, 1.0])
    assert pa_mpjpe(mirrored, gt) > 10.0
    aligned, ok = procrustes_align(mirrored, gt, np.ones(gt.shape[:2], bool))
    assert ok.all()
    # The fitted map is a proper rotation: the aligned pose keeps the mirrored handedness.
    assert np.all(handedness(aligned) == handedness(mirrored))
    assert np.all(handedness(aligned) == -handedness(gt))


def small_rotation(rng, angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def test_procrustes_is_least_squares_optimal(rng):
    gt = random_poses(rng, 4)
    pred = 0.8 * gt + rng.normal(scale=40.0, size=gt.shape)
    aligned, ok = procrustes_align(pred, gt, np.ones(gt.shape[:2], bool))
    assert ok.all()
    best = ((aligned - gt) ** 2).sum(axis=(1, 2))
    centre = aligned.mean(axis=1, keepdims=True)
    for _ in range(20):
        # Perturb the fitted similarity slightly: rotate about the centroid, rescale, shift.
        r = small_rotation(rng, 0.02)
        shift = rng.normal(scale=2.0, size=(1, 1, 3))
        other = (1 + rng.uniform(-0.02, 0.02)) * (aligned - centre) @ r.T + centre + shift
        assert np.all(((other - gt) ** 2).sum(axis=(1, 2)) >= best - 1e-6)


def test_pa_uses_only_usable_joints_and_flags_frames(rng):
    gt = random_poses(rng, 3)
    rot = random_rotations(rng, 3)
    pred = np.einsum("nab,njb->nja", rot, gt)
    pred[0, 4] = np.nan  # ignored in the fit of frame 0
    pred[1, 2:] = np.nan  # two joints left: cannot be aligned
    assert pa_mpjpe(pred, gt) == pytest.approx(0.0, abs=1e-8)
    result = evaluate_poses(pred, gt)
    assert result["pa_failed_frames"] == 1


def test_pck(rng):
    gt = np.zeros((1, 4, 3))
    pred = np.zeros((1, 4, 3))
    pred[0, :, 0] = [0.0, 100.0, 150.0, 151.0]
    assert pck_3d(pred, gt) == pytest.approx(0.75)  # 150 inclusive
    assert pck_3d(pred, gt, threshold=120.0) == pytest.approx(0.5)
    pred[0, 0] = np.nan
    assert pck_3d(pred, gt) == pytest.approx(0.5)  # the failed joint is a miss
    with pytest.raises(ValueError, match="threshold"):
        pck_3d(pred, gt, threshold=-1.0)


def test_base_action_name():
    assert base_action_name("Directions-1") == "Directions"
    assert base_action_name("WalkTogether-2") == "WalkTogether"
    assert base_action_name("Walking 1") == "Walking"
    assert base_action_name("Posing") == "Posing"


def test_per_action_merges_trials_frame_weighted():
    errors = np.array([10.0, 10.0, 10.0, 40.0, 20.0, np.nan])
    actions = ["Directions-1", "Directions-1", "Directions-1", "Directions-2", "Eating-1", "Eating-2"]
    result, counts = per_action_mpjpe(errors, actions, return_counts=True)
    assert list(result) == ["Directions", "Eating", AVERAGE_KEY, MEAN_OF_ACTIONS_KEY]
    assert result["Directions"] == pytest.approx(17.5)  # (3 x 10 + 40) / 4, not (10 + 40) / 2
    assert result["Eating"] == pytest.approx(20.0)
    assert result[AVERAGE_KEY] == pytest.approx(90.0 / 5)
    assert result[MEAN_OF_ACTIONS_KEY] == pytest.approx((17.5 + 20.0) / 2)
    assert counts == {"Directions": {"frames": 4, "excluded": 0}, "Eating": {"frames": 1, "excluded": 1}}
    assert per_action_mpjpe(errors, np.array(actions)) == result


def test_per_action_without_evaluated_frames():
    result, counts = per_action_mpjpe([np.nan, 5.0], ["Sitting-1", "Posing-2"], return_counts=True)
    assert math.isnan(result["Sitting"]) and counts["Sitting"] == {"frames": 0, "excluded": 1}
    assert result[AVERAGE_KEY] == 5.0 and result[MEAN_OF_ACTIONS_KEY] == 5.0


def test_per_action_validation():
    with pytest.raises(ValueError, match="action_names"):
        per_action_mpjpe([1.0, 2.0], ["a"])
    with pytest.raises(ValueError, match="errors_per_frame"):
        per_action_mpjpe([[1.0]], [["a"]])
    with pytest.raises(ValueError, match="collides"):
        per_action_mpjpe([1.0], ["Average-1"])


def test_evaluate_poses_gathers_everything(rng):
    gt = random_poses(rng, 6)
    pred = gt + rng.normal(scale=20.0, size=gt.shape)
    pred[5, 1] = np.nan
    actions = ["Greeting-1", "Greeting-2", "Greeting-1", "Waiting-1", "Waiting-2", "Waiting-2"]
    r = evaluate_poses(pred, gt, actions=actions)
    assert r["num_frames"] == 6
    assert r["mpjpe"] == pytest.approx(mpjpe(pred, gt))
    assert r["mpjpe_relative"] == pytest.approx(mpjpe_relative(pred, gt))
    assert r["pa_mpjpe"] == pytest.approx(pa_mpjpe(pred, gt))
    assert r["pck_3d"] == pytest.approx(pck_3d(pred, gt))
    assert r["pck_3d_relative"] == pytest.approx(pck_3d(pred, gt, relative=True))
    assert list(r["per_joint"]) == list(JOINT_NAMES)
    assert r["per_joint"]["pelvis"] == pytest.approx(per_joint_mpjpe(pred, gt)[PELVIS])
    assert r["per_joint_relative"]["pelvis"] == 0.0
    assert r["counts"]["failed_joints"] == 1 and r["counts"]["frames_with_failures"] == 1
    assert set(r["per_action"]) == {"Greeting", "Waiting", AVERAGE_KEY, MEAN_OF_ACTIONS_KEY}
    frame_rel = per_frame_errors(pred, gt, relative=True)
    assert r["per_action_relative"]["Greeting"] == pytest.approx(frame_rel[:3].mean())
    assert r["per_action_relative"][AVERAGE_KEY] == pytest.approx(frame_rel.mean())
    assert r["per_action_counts"]["Waiting"] == {"frames": 3, "excluded": 0}
    assert all(np.isfinite(v) for k, v in r.items() if isinstance(v, float))


def test_evaluate_other_skeletons_and_names(rng):
    gt = random_poses(rng, 2, j=5)
    r = evaluate_poses(gt, gt, root=0)
    assert list(r["per_joint"]) == [f"joint_{i}" for i in range(5)]
    with pytest.raises(ValueError, match="joint_names"):
        evaluate_poses(gt, gt, root=0, joint_names=["a"])
    with pytest.raises(ValueError, match="root"):
        evaluate_poses(gt, gt)  # the pelvis index 6 does not exist with 5 joints


def test_bad_shapes_raise(rng):
    gt = random_poses(rng, 2)
    with pytest.raises(ValueError, match="pred"):
        mpjpe(gt[..., :2], gt[..., :2])
    with pytest.raises(ValueError, match="gt"):
        mpjpe(gt, gt[:1])
    with pytest.raises(ValueError, match="valid"):
        mpjpe(gt, gt, np.ones((2, 3)))
    with pytest.raises(ValueError, match="pred"):
        mpjpe([["a"]], gt)


def test_joint_errors_per_joint_nan_where_not_evaluated_inf_where_failed():
    from lt_core.metrics import joint_errors

    gt = np.zeros((2, 3, 3))
    pred = gt.copy()
    pred[0, 0] = (3.0, 4.0, 0.0)  # 5 away
    pred[1, 1] = np.nan  # a failure
    gt[1, 2] = np.nan  # no ground truth
    valid = np.array([[True, True, False], [True, True, True]])
    err = joint_errors(pred, gt, valid)
    assert err[0, 0] == 5.0 and err[0, 1] == 0.0 and np.isnan(err[0, 2])  # not valid: not evaluated
    assert err[1, 0] == 0.0 and np.isinf(err[1, 1]) and np.isnan(err[1, 2])
    assert np.mean(err[0][np.isfinite(err[0])]) == pytest.approx(mpjpe(pred[:1], gt[:1], valid[:1]))
