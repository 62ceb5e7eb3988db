"""Tests of the multi-person metrics of lt_core.metrics: matching, PCP, AP, CLEAR MOT and IDF1."""

import json
import math

import numpy as np
import pytest

from lt_core.metrics import (
    AP_THRESHOLDS,
    PCP_LIMBS,
    average_precision,
    evaluate_people,
    match_people,
    pairwise_mpjpe,
    people_mpjpe,
    people_pcp,
    tracking_metrics,
)
from lt_core.skeleton import JOINT_NAMES, NUM_JOINTS, PELVIS

# A standing person (mm, integer coordinates so that offsets are exact). Limb lengths: head 200,
# torso 450, upper arms 250, lower arms 100, upper and lower legs 400; with alpha = 0.5 a limb
# stays correct under a whole-body shift of up to half its length.
_JOINTS = {
    "right_ankle": (-100, 0, 100),
    "right_knee": (-100, 0, 500),
    "right_hip": (-100, 0, 900),
    "left_hip": (100, 0, 900),
    "left_knee": (100, 0, 500),
    "left_ankle": (100, 0, 100),
    "pelvis": (0, 0, 900),
    "spine": (0, 0, 1100),
    "thorax": (0, 0, 1350),
    "head_top": (0, 0, 1550),
    "right_wrist": (-180, 0, 1000),
    "right_elbow": (-180, 0, 1100),
    "right_shoulder": (-180, 0, 1350),
    "left_shoulder": (180, 0, 1350),
    "left_elbow": (180, 0, 1100),
    "left_wrist": (180, 0, 1000),
    "nose": (0, 0, 1450),
}
BASE = np.array([_JOINTS[name] for name in JOINT_NAMES], dtype=np.float64)
FAR = 3000.0  # between people: far beyond every gate


def person(dx=0.0, dy=0.0):
    return BASE + np.array([dx, dy, 0.0])


def frame(*poses):
    return np.stack(poses) if poses else np.zeros((0, NUM_JOINTS, 3))


def test_limbs_are_the_ten_pcp_limbs():
    assert len(PCP_LIMBS) == 10
    lengths = {name: np.linalg.norm(BASE[s] - BASE[e]) for name, s, e in PCP_LIMBS}
    assert lengths["torso"] == 450 and lengths["head"] == 200
    assert lengths["left_lower_arm"] == lengths["right_lower_arm"] == 100


def test_pairwise_mpjpe_uses_common_joints_only():
    pred = frame(person(10), person(FAR))
    pred[0, :6] = np.nan  # legs missing in the prediction: ignored
    gt = frame(person(), person(0, 5))
    gt[1, 6:] = np.nan  # only the legs annotated: no common joint with pred[0]
    err = pairwise_mpjpe(pred, gt)
    assert err.shape == (2, 2)
    assert err[0, 0] == 10
    assert err[0, 1] == np.inf
    assert err[1, 1] == pytest.approx(math.hypot(FAR, 5))
    assert pairwise_mpjpe(frame(), gt).shape == (0, 2)
    assert pairwise_mpjpe(pred, []).shape == (2, 0)


def test_matching_is_optimal_not_greedy():
    # MPJPEs: p-a 50, p-b 150, q-a 100, q-b 300. Nearest first takes p-a and is left with q-b
    # (total 350); the optimal matching is p-b + q-a (250).
    gt = frame(person(100), person(300))
    pred = frame(person(150), person(0))
    pred_index, gt_index, errors = match_people(pred, gt)
    assert pred_index.tolist() == [0, 1]
    assert gt_index.tolist() == [1, 0]
    assert errors.tolist() == [150, 100]
    result = people_mpjpe([pred], [gt])
    assert result["mpjpe"] == 125 and result["matched_pairs"] == 2
    assert result["per_identity"] == {"0": 100.0, "1": 150.0}


def test_matching_gate_is_strict_and_needs_a_common_joint():
    gt = frame(person())
    assert match_people(frame(person(500)), gt)[0].size == 0  # at the gate: no match
    assert match_people(frame(person(499)), gt)[2].tolist() == [499]
    assert match_people(frame(person(600)), gt, max_mpjpe=np.inf)[2].tolist() == [600]
    blind = frame(person())
    blind[0, :] = np.nan
    assert match_people(blind, gt, max_mpjpe=np.inf)[0].size == 0
    assert match_people(frame(), gt)[0].size == 0


def perfect_sequence(num_frames=4):
    gt = [frame(person(), person(FAR)) for _ in range(num_frames)]
    pred = [g.copy() for g in gt]
    return pred, gt, [[3, 4]] * num_frames, [[7, 9]] * num_frames


def test_perfect_predictions():
    pred, gt, track_ids, gt_ids = perfect_sequence()
    r = evaluate_people(pred, gt, track_ids, gt_ids, pred_scores=[[0.9, 0.8]] * 4)
    assert (r["num_frames"], r["num_gt"], r["num_predictions"], r["num_gt_identities"]) == (4, 8, 8, 2)
    assert r["mpjpe"] == 0 and r["matched_pairs"] == 8
    assert r["per_identity_mpjpe"] == {"7": 0.0, "9": 0.0}
    assert r["pcp"] == 1 and r["per_identity_pcp"] == {"7": 1.0, "9": 1.0}
    assert set(r["per_limb_pcp"].values()) == {1.0} and r["evaluated_limbs"] == 80
    for k in AP_THRESHOLDS:
        assert r[f"ap@{k:g}"] == 1 and r[f"recall@{k:g}"] == 1
    assert r["recall@500"] == 1 and r["mpjpe@500"] == 0
    assert r["mota"] == 1 and r["motp"] == 0
    assert r["idf1"] == 1 and r["idp"] == 1 and r["idr"] == 1
    assert (r["id_switches"], r["fn"], r["fp"], r["fragmentations"]) == (0, 0, 0, 0)
    assert (r["idtp"], r["idfp"], r["idfn"], r["tracking_matches"]) == (8, 0, 0, 8)
    assert (r["mostly_tracked"], r["mostly_lost"], r["num_track_ids"]) == (2, 0, 2)
    json.dumps(r)  # plain Python types only


def test_offset_prediction_ap_below_and_above():
    gt = [frame(person(), person(FAR))]
    pred = [frame(person(60), person(FAR + 60))]
    ap = average_precision(pred, gt)
    assert ap["ap"] == {"25": 0.0, "50": 0.0, "100": 1.0, "150": 1.0}
    assert ap["recall"] == {"25": 0.0, "50": 0.0, "100": 1.0, "150": 1.0}
    assert ap["mpjpe"] == 60 and ap["recall_at_mpjpe_threshold"] == 1
    # The threshold is strict: an MPJPE of exactly 50 is not within 50.
    at = average_precision([frame(person(50))], [frame(person())], thresholds=(50, 51))
    assert at["ap"] == {"50": 0.0, "51": 1.0}


@pytest.mark.parametrize(
    "offset, expected, wrong",
    [
        (50.0, 1.0, set()),  # exactly alpha * lower arm: still correct
        (60.0, 0.8, {"left_lower_arm", "right_lower_arm"}),
        (101.0, 0.7, {"left_lower_arm", "right_lower_arm", "head"}),
        (130.0, 0.5, {"left_lower_arm", "right_lower_arm", "head", "left_upper_arm", "right_upper_arm"}),
    ],
)
def test_pcp_limbs_correct_iff_offset_within_alpha_length(offset, expected, wrong):
    r = people_pcp([frame(person(0, offset))], [frame(person())])
    assert r["pcp"] == pytest.approx(expected)
    assert r["per_identity"] == {"0": pytest.approx(expected)}
    assert {limb for limb, v in r["per_limb"].items() if v == 0} == wrong
    assert {limb for limb, v in r["per_limb"].items() if v == 1} == {n for n, _, _ in PCP_LIMBS} - wrong
    # alpha scales the tolerance: at 1.5 even the lower arms (150 mm) allow a 130 mm shift.
    assert people_pcp([frame(person(0, offset))], [frame(person())], alpha=1.5)["pcp"] == 1


def test_pcp_uses_the_closest_prediction_per_person():
    # Two predictions near one actor; the closer one is scored, the other one is ignored.
    gt = [frame(person(), person(FAR))]
    pred = [frame(person(0, 130), person(0, 10), person(FAR, 60))]
    r = people_pcp(pred, gt, gt_ids=[[1, 2]])
    assert r["per_identity"] == {"1": 1.0, "2": pytest.approx(0.8)}
    assert r["pcp"] == pytest.approx(0.9)


def test_missing_person():
    gt = [frame(person(), person(FAR)) for _ in range(3)]
    pred = [frame(person()) for _ in range(3)]
    r = evaluate_people(pred, gt, [[5]] * 3)
    for k in AP_THRESHOLDS:
        assert r[f"recall@{k:g}"] == 0.5 and r[f"ap@{k:g}"] == 0.5
    assert r["per_identity_pcp"] == {"0": 1.0, "1": 0.0} and r["pcp"] == 0.5
    assert r["per_identity_mpjpe"]["0"] == 0 and math.isnan(r["per_identity_mpjpe"]["1"])
    assert (r["fn"], r["fp"], r["id_switches"]) == (3, 0, 0)
    assert r["mota"] == 0.5
    assert r["idf1"] == pytest.approx(2 * 3 / (6 + 3))
    assert (r["mostly_tracked"], r["mostly_lost"]) == (1, 1)


def test_false_positive_lowers_precision_by_hand():
    gt = [frame(person(), person(FAR))]
    pred = [frame(person(), person(-FAR), person(FAR))]  # the middle one is nobody
    # Ranked: TP (0.9), FP (0.7), TP (0.5): precision 1, 1/2, 2/3 -> interpolated 1, 2/3, 2/3;
    # AP = (1 + 2/3) / 2.
    r = evaluate_people(pred, gt, [[1, 2, 3]], pred_scores=[[0.9, 0.7, 0.5]])
    for k in AP_THRESHOLDS:
        assert r[f"ap@{k:g}"] == pytest.approx(5 / 6) and r[f"recall@{k:g}"] == 1
    assert (r["fp"], r["fn"]) == (1, 0) and r["mota"] == 0.5
    assert r["idp"] == pytest.approx(2 / 3) and r["idr"] == 1
    # Ranked last, the false positive costs nothing.
    ap = average_precision(pred, gt, [[0.9, 0.1, 0.5]])
    assert ap["ap"] == {k: 1.0 for k in ap["ap"]}


def test_ap_ranks_across_frames_by_score():
    # Frame 0: a false positive (score 0.8) and an exact one (0.6); frame 1: 40 mm off (0.9).
    gt = [frame(person()), frame(person(FAR))]
    pred = [frame(person(-FAR), person()), frame(person(FAR + 40))]
    ap = average_precision(pred, gt, [[0.8, 0.6], [0.9]], thresholds=(25, 50))
    # K = 25: ranked F, F, T -> precision 1/3 at the only TP: AP = (1/3) / 2.
    # K = 50: ranked T, F, T -> interpolated 1, 2/3, 2/3: AP = (1 + 2/3) / 2.
    assert ap["ap"]["25"] == pytest.approx(1 / 6) and ap["recall"]["25"] == 0.5
    assert ap["ap"]["50"] == pytest.approx(5 / 6) and ap["recall"]["50"] == 1
    assert ap["mpjpe"] == 20 and ap["num_predictions"] == 3 and ap["num_gt"] == 2
    # Without scores: the order given (F, T, T at K = 50): precision 0, 1/2, 2/3 -> AP 2/3.
    assert average_precision(pred, gt, thresholds=(50,))["ap"]["50"] == pytest.approx((2 / 3 + 2 / 3) / 2)
    # Equal scores keep that order too.
    tied = average_precision(pred, gt, [[0.5, 0.5], [0.5]], thresholds=(50,))
    assert tied["ap"]["50"] == pytest.approx(2 / 3)


def test_ap_a_taken_person_makes_a_false_positive():
    gt = [frame(person())]
    pred = [frame(person(40), person())]  # both closest to the one person
    ap = average_precision(pred, gt, [[0.9, 0.5]], thresholds=(25, 50))
    assert ap["ap"] == {"25": 0.5, "50": 1.0}  # at 25 the 2nd is TP at rank 2; at 50 it is taken
    assert ap["mpjpe"] == 40  # the true positive at 500 mm is the higher-ranked one


def swapping_sequence(swap_from, num_frames=4):
    gt = [frame(person(), person(FAR)) for _ in range(num_frames)]
    ids = [[10, 11] if f < swap_from else [11, 10] for f in range(num_frames)]
    return [g.copy() for g in gt], gt, ids


@pytest.mark.parametrize("swap_from, idf1", [(2, 0.5), (1, 0.75), (3, 0.75)])
def test_track_ids_swap_mid_sequence(swap_from, idf1):
    pred, gt, ids = swapping_sequence(swap_from)
    r = tracking_metrics(pred, gt, ids)
    assert r["id_switches"] == 2  # both people change track
    assert r["mota"] == 1 - 2 / 8
    assert (r["fn"], r["fp"], r["fragmentations"]) == (0, 0, 0)
    # Swap at 2: each identity spends 2 frames on each track -> IDTP 4 of 8. At 1 or 3: 6 of 8.
    assert r["idf1"] == pytest.approx(idf1)
    assert r["idtp"] == round(idf1 * 8)


def test_one_id_switch_when_one_track_id_changes():
    gt = [frame(person()) for _ in range(4)]
    r = tracking_metrics(gt, gt, [[5], [5], [6], [6]])
    assert r["id_switches"] == 1 and r["mota"] == 0.75
    assert r["idf1"] == 0.5 and r["num_track_ids"] == 2


def test_previous_correspondence_is_kept_within_threshold():
    gt = [frame(person()), frame(person())]
    # Frame 1: track 1 is still within 500 mm (300), track 2 is closer (10): track 1 stays.
    pred = [frame(person(100)), frame(person(300), person(10))]
    r = tracking_metrics(pred, gt, [[1], [1, 2]])
    assert (r["id_switches"], r["fp"], r["matches"]) == (0, 1, 2)
    assert r["motp"] == 200
    # Once track 1 is beyond the threshold the person goes to track 2: one switch.
    pred[1] = frame(person(600), person(10))
    r = tracking_metrics(pred, gt, [[1], [1, 2]])
    assert (r["id_switches"], r["fp"]) == (1, 1)
    assert r["motp"] == 55


def test_switch_after_a_gap_and_fragmentation():
    gt = [frame(person())] * 3
    pred = [frame(person()), frame(), frame(person())]
    r = tracking_metrics(pred, gt, [[1], [], [2]])
    assert (r["id_switches"], r["fragmentations"], r["fn"]) == (1, 1, 1)  # the last track counts
    r = tracking_metrics(pred, gt, [[1], [], [1]])
    assert (r["id_switches"], r["fragmentations"]) == (0, 1)
    # Absent from the ground truth in the middle frame: not a fragmentation.
    r = tracking_metrics(pred, [gt[0], frame(), gt[2]], [[1], [], [1]])
    assert (r["id_switches"], r["fragmentations"], r["fn"], r["mota"]) == (0, 0, 0, 1.0)


def test_idf1_maximises_frames_not_pairs():
    # A is on track 1 for 5 frames; in frame 5 track 2 is on A and track 1 on B. Frames
    # together: A-1 5, A-2 1, B-1 1. The best identity matching is A-1 (IDTP 5), not the two
    # pairs A-2, B-1 (IDTP 2).
    gt = [frame(person()) for _ in range(5)] + [frame(person(), person(FAR))]
    pred = [frame(person()) for _ in range(5)] + [frame(person(FAR), person())]
    r = tracking_metrics(pred, gt, [[1]] * 5 + [[1, 2]], [[0]] * 5 + [[0, 1]])
    assert r["idtp"] == 5 and r["idf1"] == pytest.approx(10 / 14)
    assert r["id_switches"] == 1 and r["mota"] == pytest.approx(6 / 7)
    assert (r["num_gt_identities"], r["num_track_ids"]) == (2, 2)


def test_pelvis_distance():
    gt = [frame(person())]
    pred = person()
    pred[np.arange(NUM_JOINTS) != PELVIS] += 1000.0  # far in MPJPE, exact at the pelvis
    r = tracking_metrics([frame(pred)], gt, [[1]], distance="pelvis")
    assert (r["matches"], r["motp"]) == (1, 0)
    assert tracking_metrics([frame(pred)], gt, [[1]])["fn"] == 1
    no_pelvis = person()
    no_pelvis[PELVIS] = np.nan
    assert tracking_metrics([frame(no_pelvis)], gt, [[1]], distance="pelvis")["matches"] == 0


def test_nan_joints_are_ignored():
    pred = person(0, 10)
    pred[:6] = np.nan  # no legs predicted
    r = evaluate_people([frame(pred)], [frame(person())], [[1]])
    assert r["mpjpe"] == 10 and r["ap@25"] == 1 and r["mota"] == 1
    assert r["pcp"] == pytest.approx(0.6)  # the 4 leg limbs are wrong, the other 6 right
    assert {k for k, v in r["per_limb_pcp"].items() if v == 0} == {
        f"{side}_{part}_leg" for side in ("left", "right") for part in ("upper", "lower")
    }
    # A missing ground-truth joint removes its limbs from the count.
    gt = person()
    gt[JOINT_NAMES.index("head_top")] = np.nan
    r = people_pcp([frame(person())], [frame(gt)])
    assert r["pcp"] == 1 and r["evaluated_limbs"] == 9 and math.isnan(r["per_limb"]["head"])
    # A prediction without any valid joint is no prediction.
    blind = np.full((1, NUM_JOINTS, 3), np.nan)
    r = evaluate_people([blind], [frame(person())], [[1]])
    assert math.isnan(r["mpjpe"]) and r["pcp"] == 0 and r["ap@150"] == 0
    assert (r["fn"], r["fp"]) == (1, 1)


def test_empty_inputs_never_raise():
    for pred_ids in (None, []):
        r = evaluate_people([], [], pred_ids)
        assert (r["num_frames"], r["num_gt"], r["num_predictions"], r["matched_pairs"]) == (0, 0, 0, 0)
        for key in ("mpjpe", "pcp", "ap@25", "recall@150", "recall@500", "mpjpe@500"):
            assert math.isnan(r[key])
        assert r["per_identity_mpjpe"] == {} and r["per_identity_pcp"] == {}
        json.dumps(r)
    r = evaluate_people([[], np.zeros((0, NUM_JOINTS, 3))], [np.zeros((0, NUM_JOINTS, 3)), []], [[], []])
    assert r["num_frames"] == 2 and math.isnan(r["mota"]) and math.isnan(r["idf1"])
    assert (r["fn"], r["fp"], r["id_switches"], r["num_track_ids"]) == (0, 0, 0, 0)
    # Only predictions: no ground truth to score them against.
    r = evaluate_people([frame(person())], [[]], [[4]], [[]], [[0.5]])
    assert math.isnan(r["ap@50"]) and math.isnan(r["mota"]) and math.isnan(r["pcp"])
    assert (r["fp"], r["idf1"], r["num_predictions"]) == (1, 0.0, 1)
    # Only ground truth: nothing found.
    r = evaluate_people([[]], [frame(person())], [[]])
    assert (r["ap@50"], r["recall@50"], r["pcp"], r["mota"], r["fn"]) == (0.0, 0.0, 0.0, 0.0, 1)
    assert math.isnan(r["mpjpe@500"]) and math.isnan(r["motp"])


def test_bad_inputs_raise_value_error():
    g = [frame(person())]
    with pytest.raises(ValueError, match="same number of joints"):
        evaluate_people([np.zeros((1, 16, 3))], g)
    with pytest.raises(ValueError, match="frames"):
        evaluate_people(g + g, g)
    with pytest.raises(ValueError, match=r"pred_ids\[0\]"):
        evaluate_people(g, g, pred_ids=[[1, 2]])
    with pytest.raises(ValueError, match="pred_ids has 2 frames"):
        evaluate_people(g, g, pred_ids=[[1], [2]])
    with pytest.raises(ValueError, match=r"gt_ids\[0\]"):
        evaluate_people(g, g, gt_ids=[[]])
    with pytest.raises(ValueError, match="repeats"):
        evaluate_people([frame(person(), person(FAR))], g, pred_ids=[[3, 3]])
    with pytest.raises(ValueError, match="integer"):
        evaluate_people(g, g, pred_ids=[[1.5]])
    with pytest.raises(ValueError, match=r"pred_scores\[0\]"):
        evaluate_people(g, g, pred_scores=[[0.1, 0.2]])
    with pytest.raises(ValueError, match="finite"):
        average_precision(g, g, [[np.nan]])
    with pytest.raises(ValueError, match=r"\(P, J, 3\)"):
        evaluate_people([person()], g)  # one pose without the people axis
    with pytest.raises(ValueError, match=r"\(P, J, 3\)"):
        pairwise_mpjpe(np.zeros((1, NUM_JOINTS, 2)), g[0])
    with pytest.raises(ValueError, match="sequence of frames"):
        evaluate_people(None, g)
    with pytest.raises(ValueError, match="distance"):
        tracking_metrics(g, g, [[1]], distance="centroid")
    with pytest.raises(ValueError, match="pred_ids"):
        tracking_metrics(g, g, None)
    with pytest.raises(ValueError, match="threshold"):
        average_precision(g, g, thresholds=(25, -1))
    with pytest.raises(ValueError, match="alpha"):
        people_pcp(g, g, alpha=0)
    with pytest.raises(ValueError, match="max_mpjpe"):
        match_people(g[0], g[0], max_mpjpe=float("nan"))
    # Another skeleton: PCP needs the H36M-17 limbs, everything else works.
    five = [np.zeros((1, 5, 3))]
    with pytest.raises(ValueError, match="PCP"):
        evaluate_people(five, five)
    r = evaluate_people(five, five, [[1]], pcp_limbs=None)
    assert "pcp" not in r and r["mpjpe"] == 0 and r["mota"] == 1
