"""The real-image pipeline (BlazePose 2D stage + triangulation) on real footage: the vendored
Pose2Sim balancing trial (4 calibrated 1088x1920 cameras, two of its videos 1080 wide) against the
reference triangulated from OpenPose (lt_core.tools.reference3d)."""

import math
from pathlib import Path

import numpy as np
import pytest

from lt_core.camera import load_rig
from lt_core.datasets.pose2sim import demo_trial
from lt_core.datasets.video import VideoReader
from lt_core.metrics import evaluate_against_reference
from lt_core.models import blazepose_weights_path
from lt_core.pipeline import PipelineConfig, PosePipeline, ViewStatus
from lt_core.pipeline.blazepose import rois_from_3d
from lt_core.skeleton import JOINT_NAMES, PELVIS

FRAMES = 3
DEFAULT_CONFIG = Path(__file__).resolve().parents[2] / "config" / "pipeline" / "default.yaml"


@pytest.fixture(scope="module")
def trial():
    blazepose_weights_path("pose_landmark_full")  # a clear error if setup did not fetch them
    info = demo_trial("balancing")
    names = list(info.camera_names)
    by_name = {c.name: c.with_unit("mm") for c in load_rig(info.calibration_toml, unit="m")}
    frames = []
    for name in names:
        with VideoReader(info.videos[name]) as video:
            frames.append([video.read() for _ in range(FRAMES)])
    return [by_name[n] for n in names], [[f[k] for f in frames] for k in range(FRAMES)]


@pytest.fixture(scope="module")
def reference():
    from lt_core.tools.reference3d import reference_for_trial

    return reference_for_trial("balancing")["points"][:FRAMES] * 1000.0  # metres -> mm


@pytest.fixture(scope="module")
def pipeline():
    """The default pipeline, built as users (and the acceptance) build it."""
    config = PipelineConfig.from_yaml(DEFAULT_CONFIG)
    assert config.model.startswith("blazepose_")
    return PosePipeline(config)


def test_real_frames_match_the_reference(trial, reference, pipeline):
    cameras, frames = trial
    assert {im.shape[1] for im in frames[0]} == {1080, 1088}  # encoder-cropped videos among them
    pipeline.reset()
    results = [pipeline.process(images, cameras, color_order="bgr") for images in frames]
    assert [r.people[0].box_source for r in results] == ["coarse", "tracking", "tracking"]
    for r in results:
        assert r.view_status == [ViewStatus.OK] * 4, r.view_status
        assert r.people[0].valid.sum() >= 15 and np.isfinite(r.people[0].reprojection_errors).all()
    predicted = np.stack([r.people[0].keypoints_3d for r in results])
    errors = evaluate_against_reference(predicted, reference)
    # Figures on 3 frames: the whole trial is measured by lt_core.tools.evaluate_footage.
    assert errors["median"] < 50.0 and errors["failures"] <= 3, errors
    # The detector's cost is reported apart from the tracked frames'.
    assert "detector" in results[0].timings_ms and "detector" not in results[1].timings_ms


def test_while_tracking_the_previous_skeleton_goes_to_the_swap_repair(trial, pipeline, monkeypatch):
    cameras, frames = trial
    priors = []
    forward = pipeline.model.triangulate_views  # the 3D stage (the 2D one runs before association)

    def spy(*args, prior=None, **kwargs):
        priors.append(None if prior is None else prior.clone())
        return forward(*args, prior=prior, **kwargs)

    monkeypatch.setattr(pipeline.model, "triangulate_views", spy)
    pipeline.reset()
    results = [pipeline.process(images, cameras, color_order="bgr") for images in frames[:2]]
    assert [r.people[0].box_source for r in results] == ["coarse", "tracking"]
    # The coarse frame (and its whole-frame pass) has none; the tracked one gets frame 0's joints
    # in the cameras' world (mm), NaN where frame 0's joint was not valid.
    assert all(p is None for p in priors[:-1]) and priors[-1] is not None
    expected = np.where(results[0].people[0].valid[:, None], results[0].people[0].keypoints_3d, np.nan)
    np.testing.assert_allclose(priors[-1][0].numpy(), expected, rtol=1e-6)


def test_tracked_frames_can_be_decoded_reduced(trial, reference, pipeline):
    """While tracking, ``input_reduction`` says how much smaller each view's next JPEG may be
    decoded (the crop keeps 1.25x the landmark input); processing the reduced images with the
    reduced cameras gives the full-size skeleton (within the 2D stage's resampling)."""
    import cv2

    cameras, frames = trial
    pipeline.reset()
    assert pipeline.input_reduction(cameras) == [1, 1, 1, 1]  # detection reads full frames
    first = pipeline.process(frames[0], cameras, color_order="bgr")
    factors = pipeline.input_reduction(cameras)
    rois = rois_from_3d(first.people[0].keypoints_3d, PELVIS, cameras)
    for f, side in zip(factors, rois[:, 2]):
        assert f in (1, 2, 4, 8) and side / f >= 1.25 * 256 and (f == 8 or side / (2 * f) < 1.25 * 256)
    assert max(factors) >= 2, (factors, rois[:, 2])  # a person ~1000 px tall in these views
    assert pipeline.input_reduction([None, *cameras[1:]])[0] == 1
    flags = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
             8: cv2.IMREAD_REDUCED_COLOR_8}  # fmt: skip
    jpegs = [cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_QUALITY, 95])[1] for im in frames[1]]
    full = pipeline.process([cv2.imdecode(j, cv2.IMREAD_COLOR) for j in jpegs], cameras, color_order="bgr")
    pipeline.reset()
    pipeline.process(frames[0], cameras, color_order="bgr")
    reduced = pipeline.process(
        [cv2.imdecode(j, flags[f]) for j, f in zip(jpegs, factors)],
        [c.reduced(f) for c, f in zip(cameras, factors)],
        color_order="bgr",
    )
    assert reduced.people[0].box_source == "tracking" and reduced.view_status == [ViewStatus.OK] * 4
    both = full.people[0].valid & reduced.people[0].valid
    assert both.sum() >= 15
    gap = np.linalg.norm(full.people[0].keypoints_3d[both] - reduced.people[0].keypoints_3d[both], axis=-1)
    assert np.median(gap) < 10.0 and gap.max() < 60.0, gap
    errors = evaluate_against_reference(reduced.people[0].keypoints_3d[None], reference[1:2])
    assert errors["median"] < 50.0, errors


def test_cameras_in_metres_give_the_same_skeleton_in_metres(trial, pipeline):
    """The TOML calibration as it is read (metres): the pipeline works in its model's unit (mm)
    and answers in the cameras' unit. Before, the volumetric cube was read as 2.5 km wide in a
    metre world: no valid joint at all, silently."""
    cameras_mm, frames = trial
    cameras_m = [c.with_unit("m") for c in cameras_mm]
    runs = {}
    for unit, cameras in (("mm", cameras_mm), ("m", cameras_m)):
        pipeline.reset()
        runs[unit] = [pipeline.process(images, cameras, color_order="bgr") for images in frames[:2]]
        runs[unit].append(pipeline.input_reduction(cameras))
    *results_m, reduction_m = runs["m"]
    *results_mm, reduction_mm = runs["mm"]
    assert [r.people[0].box_source for r in results_m] == [
        "coarse",
        "tracking",
    ] and reduction_m == reduction_mm
    for m, mm in zip(results_m, results_mm):
        assert m.unit == "m" and mm.unit == "mm"
        assert m.people[0].valid.sum() >= 15 and np.array_equal(m.people[0].valid, mm.people[0].valid)
        # Within 0.1 mm: fp32, and the 2D stage compiled (oneDNN Graph) in one run, not yet in the other.
        np.testing.assert_allclose(
            m.people[0].keypoints_3d[m.people[0].valid],
            mm.people[0].keypoints_3d[mm.people[0].valid] / 1000.0,
            atol=1e-4,
        )


def test_an_inconsistent_person_in_one_view_is_not_the_subject(trial, pipeline):
    """cam_01 shows, instead of the subject, another view's picture of a person pasted elsewhere:
    a person the other cameras cannot confirm. The subject comes from the other three views."""
    cameras, frames = trial
    pipeline.reset()
    full = pipeline.process(frames[0], cameras, color_order="bgr")
    assert full.view_status[0] == ViewStatus.OK
    images = [im.copy() for im in frames[0]]
    left, top, right, bottom = (int(v) for v in np.nan_to_num(full.people[0].boxes[0]).round())
    images[0][max(top, 0) : bottom, max(left, 0) : right] = 90  # the subject gone from cam_01
    l3, t3, r3, b3 = (int(v) for v in full.people[0].boxes[2].round())
    impostor = frames[0][2][max(t3, 0) : b3, max(l3, 0) : r3][::2, ::2]  # cam_03's view, half size
    h, w = impostor.shape[:2]
    images[0][1920 - h - 20 : 1920 - 20, 1080 - w - 10 : 1080 - 10] = impostor
    pipeline.reset()
    result = pipeline.process(images, cameras, color_order="bgr")
    assert result.view_status[0] == ViewStatus.NO_PERSON, result.view_status
    assert result.view_status[1:] == [ViewStatus.OK] * 3
    both = full.people[0].valid & result.people[0].valid
    moved = np.linalg.norm(result.people[0].keypoints_3d[both] - full.people[0].keypoints_3d[both], axis=1)
    assert both.sum() >= 12 and np.median(moved) < 40.0, moved


def test_missing_views_bad_calibration_and_given_boxes(trial, pipeline):
    cameras, frames = trial
    pipeline.reset()
    tracked = pipeline.process(frames[0], cameras, color_order="bgr")
    images = list(frames[1])
    images[3] = None
    cams = list(cameras)
    cams[2] = None
    pipeline.reset()
    result = pipeline.process(images, cams, boxes=list(tracked.people[0].boxes), color_order="bgr")
    assert result.people[0].box_source == "given"
    assert result.view_status == [
        ViewStatus.OK,
        ViewStatus.OK,
        ViewStatus.BAD_CALIBRATION,
        ViewStatus.MISSING,
    ]
    assert result.people[0].valid.sum() >= 12
    # An image far from its calibrated size cannot be an encoder's crop of it.
    images = [im[:-100] for im in frames[1]]
    assert (
        pipeline.process(images, cameras, color_order="bgr").view_status == [ViewStatus.BAD_CALIBRATION] * 4
    )


def test_rois_from_3d_turn_the_person_upright(trial):
    cameras, _ = trial
    cam = cameras[2]
    # A skeleton standing 3 m in front of the camera, then the same lying along the image's x.
    centre = cam.center + 3000.0 * cam.R[2]
    height = np.linspace(-900.0, 800.0, len(JOINT_NAMES))  # along the body, pelvis at 0
    height[PELVIS], height[JOINT_NAMES.index("thorax")] = 0.0, 500.0
    up = -cam.R[1]  # the camera's "up" (image -y) in the world
    standing = centre + height[:, None] * up
    lying = centre + height[:, None] * cam.R[0]  # head towards the image's +x
    rois = rois_from_3d(standing, PELVIS, [cam, None])
    assert np.isnan(rois[1]).all()
    cx, cy, side, angle = rois[0]
    assert abs(angle) < 1e-6
    uv = cam.project(standing, distort=False)
    assert side > np.ptp(uv[:, 1]) and np.allclose([cx, cy], uv[PELVIS])
    angle_lying = rois_from_3d(lying, PELVIS, [cam])[0, 3]
    assert angle_lying == pytest.approx(math.pi / 2, abs=1e-6)


def test_auto_precision_keeps_blazepose_in_fp32_even_where_bf16_is_native(monkeypatch):
    import lt_core.precision

    monkeypatch.setattr(lt_core.precision, "cpu_has_bf16", lambda: True)
    assert PosePipeline(PipelineConfig(model="blazepose_alg")).precision == "fp32"
    assert lt_core.precision.resolve_precision("auto", "cpu") == "bf16"  # other models do take it


def test_evaluate_footage_scores_the_default_pipeline(tmp_path):
    import json

    from lt_core.tools import evaluate_footage

    out = tmp_path / "real"
    assert (
        evaluate_footage.main(
            ["--trial", "balancing", "--frames", "2", "--out", str(out), "--methods", "default"]
        )
        == 0
    )
    report = json.loads(out.with_suffix(".json").read_text())
    (row,) = report["methods"]
    assert row["method"].startswith("default (blazepose_") and row["frames"] == 2
    assert row["frames_with_skeleton"] == 2 and row["views_off_subject"] == 0
    # One person, one track, nobody else (the trial's bystanders are too small for the detector).
    assert row["subject_track_ids"] == [1] and row["frames_with_others"] == 0
    assert row["limb_median_mm"] < 60.0 and row["detector_frames"] == 1
    assert "| default (blazepose_" in out.with_suffix(".md").read_text()


def test_evaluate_footage_scores_the_frames_after_the_tuning_frames_apart():
    from lt_core.metrics import LIMB_JOINTS
    from lt_core.tools import evaluate_footage as ef

    frames = ef.TUNING_FRAMES + 10
    reference = np.random.default_rng(0).normal(0, 300, (frames, 17, 3))
    points = reference.copy()
    points[: ef.TUNING_FRAMES, :, 0] += 50.0  # tuning frames 50 mm off, the others exact
    held = ef.held_out_errors(points, reference)
    assert held["held_out_frames"] == [ef.TUNING_FRAMES, frames - 1]
    assert held["held_out_limb_median_mm"] == held["held_out_limb_mean_mm"] == 0.0
    assert ef.held_out_errors(points[: ef.TUNING_FRAMES], reference[: ef.TUNING_FRAMES]) == {}
    row = {
        "method": "m", "limb_median_mm": 50.0, "limb_mean_mm": 50.0, "limb_failures": 0,
        "limb_count": len(LIMB_JOINTS) * frames, "per_joint_median_mm": {"a": 1.0}, "frames": frames,
        "frames_with_skeleton": frames, "views_off_subject": 0, "views_used": 4 * frames,
        "subject_track_ids": [1], "frames_with_others": 0, "max_others": 0,
        "ms_tracked_median": 1.0, "ms_detector_frames_median": 2.0, "detector_frames": 1, **held,
    }  # fmt: skip
    text = ef.markdown("balancing", [row], "note")
    assert (
        f"frames {ef.TUNING_FRAMES}-{frames - 1} only" in text
        and "| m | 50.0 / 50.0 mm | 0.0 / 0.0 mm |" in text
    )


def test_volumetric_on_the_evidence_maps_places_its_cube_at_the_algebraic_pelvis(trial, reference):
    cameras, frames = trial
    pipe = PosePipeline(PipelineConfig(model="blazepose_vol_softmax"))
    assert pipe.model.uses_cube and pipe.model_config.method == "volumetric"
    assert pipe.model.fine_cube_side == 400.0  # coarse V2V, then the fine per-joint cubes
    outputs, lift = [], pipe.model.triangulate_views
    pipe.model.triangulate_views = lambda *a, **k: outputs.append(lift(*a, **k)) or outputs[-1]
    results = [pipe.process(images, cameras, color_order="bgr") for images in frames[:2]]
    # The fine stage says which views it read each joint from; RANSAC's inliers are not that.
    assert outputs[-1].inliers is None and outputs[-1].views_used.shape == (1, 4, 17)
    assert outputs[-1].views_used.sum(dim=1).min() >= 2
    assert [r.people[0].box_source for r in results] == ["coarse", "tracking"]
    errors = evaluate_against_reference(np.stack([r.people[0].keypoints_3d for r in results]), reference[:2])
    assert errors["failures"] == 0 and errors["median"] < 60.0, errors
    # The coarse stage alone (78 mm voxels) is further from the reference than coarse + fine.
    coarse = PosePipeline(
        PipelineConfig(model="blazepose_vol_softmax", model_overrides={"fine_cube_side": 0})
    )
    assert coarse.model.fine_cube_side == 0.0
    coarse_points = np.stack(
        [coarse.process(images, cameras, color_order="bgr").people[0].keypoints_3d for images in frames[:2]]
    )
    coarse_errors = evaluate_against_reference(coarse_points, reference[:2])
    assert coarse_errors["failures"] == 0 and errors["median"] < coarse_errors["median"] - 3.0, (
        errors,
        coarse_errors,
    )


def test_a_person_painted_out_is_no_longer_detected_as_someone_new(trial, pipeline):
    """The search rounds' premise on real frames: BlazePose's detector finds the subject in every
    view; with the subject's 2D joints painted out of its input, whatever it still reports lies
    where the subject was (what the pipeline takes as the person already known), never elsewhere.
    (The trial's bystander in cam01 / cam02 is not found either way: she wears a face mask, and
    the detector keys on faces.)"""
    from lt_core.camera import pad_to_camera
    from lt_core.pipeline.blazepose import paint_out
    from lt_core.pipeline.pipeline import TRACKED_OVERLAP

    cameras, frames = trial
    pipeline.reset()
    result = pipeline.process(frames[0], cameras, color_order="bgr")
    person = result.people[0]
    rgb = [pad_to_camera(np.ascontiguousarray(im[..., ::-1]), c, 16) for im, c in zip(frames[0], cameras)]
    found = pipeline._finder.detect(rgb, cameras, "rgb")
    assert [len(f) for f in found] == [1, 1, 1, 1]
    hidden = pipeline._finder.detect(rgb, cameras, "rgb", hide=[[kp] for kp in person.keypoints_2d])
    for before, after in zip(found, hidden):
        assert all(np.linalg.norm(roi[:2] - before[0, :2]) < TRACKED_OVERLAP * before[0, 2] for roi in after)
    painted = paint_out(rgb[0], person.keypoints_2d[:1])
    changed = np.abs(painted.astype(int) - rgb[0].astype(int)).sum(-1) > 0
    assert painted.shape == rgb[0].shape and 0.01 < changed.mean() < 0.3  # the person, not the frame
    assert result.detector_ran and result.timings_ms["detector"] > 0


def test_the_detector_score_threshold_is_a_pipeline_setting(trial):
    """``detector_min_score`` reaches BlazePose's detector: above every score nobody is found in the
    real frames (and the set says why), at MediaPipe's 0.5 the subject is; outside (0, 1) it is a
    config error."""
    cameras, frames = trial
    config = PipelineConfig.from_yaml(DEFAULT_CONFIG)
    strict = PosePipeline(PipelineConfig.from_mapping({**vars(config), "detector_min_score": 0.9999}))
    result = strict.process(frames[0], cameras, color_order="bgr")
    assert strict._finder.min_score == 0.9999 and result.people == () and result.reason
    assert result.detector_ran
    default = PosePipeline(config)
    assert default._finder.min_score == 0.5 and default.process(frames[0], cameras, color_order="bgr").people
    with pytest.raises(ValueError, match="detector_min_score"):
        PipelineConfig.from_mapping({**vars(config), "detector_min_score": 1.5})


def test_read_2d_alone_reads_one_person_per_view_without_a_rig(trial, reference, pipeline):
    """The 2D stage alone (what lt-calibrate --method person reads): the detector's crops, the 17
    joints or BlazePose's 33 landmarks in them, a mirrored second reading that agrees."""
    from lt_core.pose2d import BLAZEPOSE_MIRROR, BLAZEPOSE_TO_H36M

    cameras, sets = trial
    bare = [c.with_pose(np.eye(3), np.zeros(3)) for c in cameras]  # no extrinsics needed
    images = sets[0]
    found = pipeline.detect_people(images, bare, "bgr")
    assert [len(f) >= 1 for f in found] == [True] * 4  # the subject in every view
    rois = np.stack([f[0] for f in found])
    joints, conf = pipeline.read_2d(images, bare, rois, "bgr")
    assert joints.shape == (4, 17, 2) and conf.shape == (4, 17)
    # The joints are where the reference's joints project (the lab's cameras).
    for cam, uv, c in zip(cameras, joints, conf):
        truth = cam.project(reference[0], distort=False)
        seen = c > 0.5
        assert np.median(np.linalg.norm(uv[seen] - truth[seen], axis=1)) < 40.0
    landmarks, lconf = pipeline.read_2d(images, bare, rois, "bgr", landmarks=True)
    assert landmarks.shape == (4, 33, 2)
    # The landmarks combine into the joints (the same reading of the same crops).
    assert np.allclose(np.einsum("jl,vlc->vjc", BLAZEPOSE_TO_H36M, landmarks), joints, atol=1e-6)
    mirrored, mconf = pipeline.read_2d(images, bare, rois, "bgr", landmarks=True, mirrored=True)
    both = (lconf > 0.5) & (mconf > 0.5)
    gap = np.linalg.norm(mirrored - landmarks, axis=-1)[both]
    assert np.median(gap) < 15.0  # a second reading of the same person, not its mirror image
    # ... with left and right put back: exchanged, the lateral landmarks would be far apart.
    lateral = np.array(BLAZEPOSE_MIRROR) != np.arange(33)
    exchanged = np.linalg.norm(mirrored[:, list(BLAZEPOSE_MIRROR)] - landmarks, axis=-1)
    assert np.median(exchanged[both & lateral]) > 3 * np.median(gap)
    # A view with no person has no crop and reads nothing; bad input is a clear error.
    dark = [np.zeros_like(images[0])] + list(images[1:])
    assert len(pipeline.detect_people(dark, bare, "bgr")[0]) == 0
    none = rois.copy()
    none[0] = np.nan
    joints_none, conf_none = pipeline.read_2d(images, bare, none, "bgr")
    assert np.isnan(joints_none[0]).all() and (conf_none[0] == 0).all() and np.isfinite(joints_none[1:]).all()
    with pytest.raises(ValueError, match="a 540x960 image for a camera calibrated at 1088x1920"):
        pipeline.read_2d([images[0][::2, ::2]] + list(images[1:]), bare, rois, "bgr")
    with pytest.raises(ValueError, match="no separate 2D stage"):
        PosePipeline(PipelineConfig(model="live_vol_softmax")).read_2d(images, bare, rois)
