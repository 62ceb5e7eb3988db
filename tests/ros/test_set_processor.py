"""learnable_triangulation.set_processor: one set of N views -> the N-view result of every
person, through the real pipeline (``tiny_alg`` with seeded random weights: structure, statuses,
resets, colour handling, filtering and counters are tested, not accuracy; its renderer-trained
coarse pass finds one person), through a two-person stand-in of the pipeline around lt_core's
real tracker (people, track ids, per-track filtering), plus the views the node decodes from
messages (``conversions.decode_views``)."""

from __future__ import annotations

import subprocess
import sys
import types

import numpy as np
import pytest
import torch
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from learnable_triangulation.conversions import (
    decode_views,
    numpy_to_image,
    pose_result_to_people,
    pose_result_to_skeleton,
)
from learnable_triangulation.set_processor import (
    PROCESSING_COUNTERS,
    FilterSettings,
    SetProcessor,
    SetStats,
    View,
)
from lt_core.filters import OneEuroFilter
from lt_core.pipeline import (
    PersonPose,
    PersonTracker,
    PipelineConfig,
    PosePipeline,
    PoseResult,
    TrackerConfig,
    ViewStatus,
)
from lt_core.skeleton import JOINT_NAMES
from lt_core.units import to_metres
from lt_msgs.msg import CameraContribution

from .test_node import SIZE, render, ring_cameras

S = 1_000_000_000
PERIOD_NS = S // 10


def make_pipeline(**config) -> PosePipeline:
    torch.manual_seed(0)  # the same random weights for every pipeline of a test
    # Random weights put joints anywhere: the plausibility rules (tested below) would reject them.
    config.setdefault("plausibility", False)
    return PosePipeline(PipelineConfig(model="tiny_alg", **config))


@pytest.fixture(scope="module")
def cameras():
    """Four cameras in millimetres (the pipeline's unit), and their RGB views of a figure."""
    cams = ring_cameras(["cam0", "cam1", "cam2", "cam3"])
    return [c.with_unit("mm") for c in cams], [render(c) for c in cams]


def ok_views(cameras, order="rgb"):
    cams, images = cameras
    if order == "bgr":
        images = [np.ascontiguousarray(im[..., ::-1]) for im in images]
    return [View(im, cam, order) for im, cam in zip(images, cams)]


def test_result_has_every_view_with_its_status(cameras):
    cams, images = cameras
    processor = SetProcessor(make_pipeline(min_views=2))
    small = np.zeros((SIZE // 2, SIZE, 3), np.uint8)
    views = [
        View(images[0], cams[0]),
        View.unusable(ViewStatus.STALE),
        View(small, cams[2]),  # its calibration is of another image size
        View(images[3], cams[3]),
        View.unusable(ViewStatus.BAD_IMAGE, "truncated data", camera=cams[0]),
        View(images[1], None),  # no calibration
        View.unusable(ViewStatus.MISSING),
    ]
    outcome = processor.process(10 * S, views)
    result = outcome.result
    assert result.view_status == (
        ViewStatus.OK,
        ViewStatus.STALE,
        ViewStatus.BAD_CALIBRATION,
        ViewStatus.OK,
        ViewStatus.BAD_IMAGE,
        ViewStatus.BAD_CALIBRATION,
        ViewStatus.MISSING,
    )
    assert result.view_used.tolist() == [True, False, False, True, False, False, False]
    (person,) = result.people  # the renderer-trained presets find one person
    assert person.keypoints_2d.shape == (7, 17, 2) and person.boxes.shape == (7, 4)
    assert person.view_used.tolist() == result.view_used.tolist()
    assert np.isnan(person.keypoints_2d[[1, 2, 4, 5, 6]]).all()
    assert np.isnan(person.reprojection_errors[[1, 2, 4, 5, 6]]).all()
    assert np.isfinite(person.reprojection_errors[[0, 3]]).all()
    assert outcome.problems[4] == "truncated data"
    assert outcome.problems[2] == f"image is {SIZE}x{SIZE // 2} but camera_info says {SIZE}x{SIZE}"
    assert [bool(p) for p in outcome.problems] == [False, False, True, False, True, False, False]
    assert result.unit == "mm" and person.keypoints_3d.shape == (17, 3)
    # Every status has a CameraContribution state (no_person included).
    skeleton = pose_result_to_skeleton(result, Header(), [f"v{i}" for i in range(7)])
    assert [c.state for c in skeleton.cameras] == [
        CameraContribution.STATE_OK,
        CameraContribution.STATE_STALE,
        CameraContribution.STATE_BAD_CALIBRATION,
        CameraContribution.STATE_OK,
        CameraContribution.STATE_BAD_IMAGE,
        CameraContribution.STATE_BAD_CALIBRATION,
        CameraContribution.STATE_MISSING,
    ]


def test_too_few_views_and_stats(cameras):
    cams, images = cameras
    stats = SetStats()
    processor = SetProcessor(make_pipeline(min_views=2, min_joint_confidence=0.0), stats)
    # Every joint the model triangulates from two good views is valid with a zero threshold.
    processor.process(1 * S, ok_views(cameras)[:2])
    assert stats.sets_processed == 1 and stats.valid_outputs == 1 and stats.last_reason == ""
    assert stats.people == stats.people_max == 1 and stats.detector_runs == 1  # nobody tracked yet
    one = [View(images[0], cams[0]), View.unusable(ViewStatus.MISSING)]
    outcome = processor.process(2 * S, one)
    # Too few usable views: nobody was searched for, and the usable view itself was fine.
    assert not outcome.result.is_valid
    assert outcome.result.view_status == (ViewStatus.OK, ViewStatus.MISSING)
    assert outcome.result.people == () and not outcome.skeleton_rejected
    assert stats.sets_processed == 2 and stats.valid_outputs == 1
    assert stats.people == 0 and stats.people_max == 1  # the last set's, and the most of any
    assert stats.last_reason == "1 usable view(s), 2 needed"
    assert stats.tracking_resets == 0
    # Every processing counter crosses from the model process.
    assert set(PROCESSING_COUNTERS) >= {
        "people", "people_max", "tracks_born", "tracks_ended", "refused_hints", "detector_runs"
    }  # fmt: skip
    copy = SetStats()
    copy.set_processing_counters(stats.processing_counters())
    assert (copy.people_max, copy.detector_runs, copy.valid_outputs) == (1, 1, 1)


def test_implausible_skeletons_are_counted_by_reason_and_flagged_not_to_publish(cameras):
    cams, images = cameras
    # With the plausibility rules off, every joint is valid; the random weights' joints fall far
    # from the figure, so with them on (and a zero confidence threshold) none is left.
    off = SetProcessor(make_pipeline(min_joint_confidence=0.0))
    kept = off.process(1 * S, ok_views(cameras))
    assert kept.result.is_valid and not kept.skeleton_rejected and off.stats.skeletons_rejected == 0
    stats = SetStats()
    processor = SetProcessor(make_pipeline(min_joint_confidence=0.0, plausibility=True), stats)
    for k in range(2):
        outcome = processor.process((2 + k) * S, ok_views(cameras))
        assert outcome.skeleton_rejected and not outcome.result.is_valid
        assert "plausible" in outcome.result.reason, outcome.result.reason  # the rule that failed
    (person,) = outcome.result.people  # reported, not tracked
    assert person.track_id == 0 and not person.is_valid
    per_frame = {r: n for r, n in person.rejected.items() if n}
    assert sum(per_frame.values()) == int(kept.result.primary.valid.sum())  # every triangulated joint, once
    assert stats.skeletons_rejected == 2 and stats.last_rejection == person.reason == outcome.result.reason
    assert stats.last_rejection_time is not None and stats.valid_outputs == 0
    assert {r: n for r, n in stats.joints_rejected.items() if n} == {r: 2 * n for r, n in per_frame.items()}
    # A skeleton invalid for another reason (too few views) is not a rejection.
    processor.process(4 * S, [View(images[0], cams[0]), View.unusable(ViewStatus.MISSING)])
    assert stats.skeletons_rejected == 2 and stats.last_reason == "1 usable view(s), 2 needed"


def test_reset_when_the_stamp_goes_back_or_is_requested(cameras, monkeypatch):
    pipeline = make_pipeline()
    resets = []
    real_reset = pipeline.reset
    monkeypatch.setattr(pipeline, "reset", lambda: (resets.append(True), real_reset()))
    processor = SetProcessor(pipeline)
    views = ok_views(cameras)[:2]
    for k in range(3):
        processor.process(100 * S + k * PERIOD_NS, views)
    assert resets == [] and processor.stats.tracking_resets == 0
    processor.process(100 * S + PERIOD_NS, views)  # a bag loop: back in time
    assert len(resets) == 1 and processor.stats.tracking_resets == 1
    processor.process(100 * S + PERIOD_NS, views)  # the same stamp again: no newer information
    assert len(resets) == 2
    processor.process(100 * S + 2 * PERIOD_NS, views)
    assert len(resets) == 2
    processor.request_reset()  # a camera's stamps jumped back (seen by the executor thread)
    processor.process(100 * S + 3 * PERIOD_NS, views)
    processor.process(100 * S + 4 * PERIOD_NS, views)
    assert len(resets) == 3 and processor.stats.tracking_resets == 3


def _spy_colour(pipeline, monkeypatch):
    seen = []
    real = pipeline.process

    def process(images, cams, *args, color_order="rgb", **kwargs):
        seen.append((color_order, [None if im is None else im.copy() for im in images]))
        return real(images, cams, *args, color_order=color_order, **kwargs)

    monkeypatch.setattr(pipeline, "process", process)
    return seen


def test_colour_order_negotiation(cameras, monkeypatch):
    cams, images = cameras
    pipeline = make_pipeline(track=False)
    seen = _spy_colour(pipeline, monkeypatch)
    processor = SetProcessor(pipeline)
    rgb = processor.process(1 * S, ok_views(cameras)).result
    # All bgr: the pipeline gets them as they are and swaps channels on its crops.
    bgr = processor.process(2 * S, ok_views(cameras, "bgr")).result
    assert seen[-1][0] == "bgr"
    np.testing.assert_array_equal(seen[-1][1][0], images[0][..., ::-1])
    # Mixed rgb / bgr / mono: one order, rgb, and only the bgr images converted whole.
    grey = np.ascontiguousarray(images[3].mean(axis=2).astype(np.uint8))
    mixed_views = [
        ok_views(cameras)[0],
        ok_views(cameras, "bgr")[1],
        ok_views(cameras)[2],
        View(grey, cams[3], "mono"),
    ]
    mixed = processor.process(3 * S, mixed_views).result
    assert seen[-1][0] == "rgb"
    np.testing.assert_array_equal(seen[-1][1][1], images[1])
    np.testing.assert_array_equal(seen[-1][1][3], grey)
    # Grey and a single colour order: that order.
    processor.process(4 * S, [ok_views(cameras, "bgr")[0], View(grey, cams[3], "mono")])
    assert seen[-1][0] == "bgr"
    # The same pixels give the same pose whichever order they came in.
    np.testing.assert_allclose(bgr.primary.keypoints_3d, rgb.primary.keypoints_3d, rtol=1e-5, atol=1e-3)
    assert mixed.view_status == (ViewStatus.OK,) * 4


def test_temporal_filter_runs_in_the_pipeline_per_track_with_beta_per_metre(cameras):
    views = ok_views(cameras)
    # Tracking off: every set is processed alike, so the raw poses do not depend on the filter.
    raw = SetProcessor(make_pipeline(track=False, min_joint_confidence=0.0))
    settings = FilterSettings(temporal_filter=True, filter_min_cutoff=0.5, filter_beta=2.0)
    smoothed = SetProcessor(make_pipeline(track=False, min_joint_confidence=0.0), filter_settings=settings)
    references = {}  # per track id: the filter's meaning, in metres and 1/m
    rng = np.random.default_rng(0)
    for k in range(6):
        # Moving views (noise on the images) so that the filter has something to smooth.
        noisy = [
            View(np.clip(v.image + rng.integers(0, 40, v.image.shape), 0, 255).astype(np.uint8), v.camera)
            for v in views
        ]
        stamp = 5 * S + k * PERIOD_NS
        a = raw.process(stamp, noisy).result.primary
        b = smoothed.process(stamp, noisy).result.primary
        assert a is not None and b is not None and a.track_id == b.track_id >= 1
        reference = references.setdefault(a.track_id, OneEuroFilter(min_cutoff=0.5, beta=2.0))
        expected = reference(stamp * 1e-9, to_metres(a.keypoints_3d, "mm"), a.valid)
        np.testing.assert_allclose(to_metres(b.keypoints_3d, "mm"), expected, rtol=1e-9, atol=1e-9)
    assert smoothed.filter_settings == settings
    # Filter off at run time: the raw pose again.
    smoothed.set_filter(FilterSettings(temporal_filter=False))
    stamp = 6 * S
    np.testing.assert_array_equal(
        smoothed.process(stamp, views).result.primary.keypoints_3d,
        raw.process(stamp, views).result.primary.keypoints_3d,
    )


def test_filter_settings_reach_the_pipeline_at_the_next_set_and_the_stamp_is_passed(cameras, monkeypatch):
    pipeline = make_pipeline()
    calls, stamps = [], []
    real_set_filter, real_process = pipeline.set_filter, pipeline.process
    monkeypatch.setattr(pipeline, "set_filter", lambda *a: (calls.append(a), real_set_filter(*a)))

    def process(*args, stamp_s=None, **kwargs):
        stamps.append(stamp_s)
        return real_process(*args, stamp_s=stamp_s, **kwargs)

    monkeypatch.setattr(pipeline, "process", process)
    processor = SetProcessor(pipeline, filter_settings=FilterSettings(filter_min_cutoff=2.0))
    assert calls == [(None, 0.0)]  # off: None, whatever the cutoff
    processor.set_filter(FilterSettings(temporal_filter=True, filter_min_cutoff=0.5, filter_beta=2.0))
    assert calls == [(None, 0.0)]  # the tracks are the worker's: not from this thread
    stamp = 1_700_000_000 * S + 123_456_789
    processor.process(stamp, ok_views(cameras)[:2])
    assert calls == [(None, 0.0), (0.5, 2.0)]  # beta in 1/m: the tracker converts it
    assert stamps == [stamp * 1e-9]
    processor.process(stamp + PERIOD_NS, ok_views(cameras)[:2])
    assert len(calls) == 2  # unchanged settings are not applied again (they would restart the filters)
    with pytest.raises(ValueError, match="min_cutoff"):
        processor.set_filter(FilterSettings(temporal_filter=True, filter_min_cutoff=0.0))
    assert processor.filter_settings.filter_min_cutoff == 0.5


# -- several people: a stand-in of the pipeline around lt_core's real tracker ---------------------

J = len(JOINT_NAMES)
# Two people standing 2 m apart (millimetres), each joint 100 mm above the previous.
PLACES_MM = {"a": np.array([-1000.0, 0.0, 0.0]), "b": np.array([1000.0, 0.0, 0.0])}
_BODY_MM = np.stack([np.zeros(J), np.zeros(J), np.linspace(0.0, 1700.0, J)], axis=1)


class TwoPeoplePipeline:
    """What ``SetProcessor`` uses of ``PosePipeline``, for two people whose raw skeletons the
    test scripts (``next_people``: name -> (J, 3) mm); ids, births, deaths and the per-track
    One-Euro filter are lt_core's ``PersonTracker``'s, as in the pipeline."""

    def __init__(self, birth_frames: int = 3):
        self.model_config = types.SimpleNamespace(unit="mm")
        self.config = types.SimpleNamespace(min_views=2)
        self.tracker = PersonTracker(TrackerConfig(birth_frames=birth_frames), "mm")
        self.tracking = False
        self.next_people: dict[str, np.ndarray] = {}
        self._ended: tuple[int, ...] = ()
        self.filters: list[tuple] = []
        self._last_stamp: float | None = None

    def set_filter(self, min_cutoff_hz, beta_per_m=0.0):
        self.filters.append((min_cutoff_hz, beta_per_m))
        self.tracker.set_filter(min_cutoff_hz, beta_per_m)

    def reset(self):
        self._ended += self.tracker.reset()
        self._last_stamp = None

    def input_reduction(self, cameras):
        return [1] * len(cameras)

    def process(self, images, cameras, boxes=None, color_order="rgb", stamp_s=None):
        # The pipeline's rule: a set not later than the previous one ends every track.
        restarted = self._last_stamp is not None and stamp_s <= self._last_stamp
        if restarted:
            self.reset()
        self._last_stamp = stamp_s
        n = len(images)
        raw = list(self.next_people.values())
        valid = np.ones(J, dtype=bool)
        searched = not self.tracker.tracks  # the whole-frame search: nobody tracked yet
        update = self.tracker.update(stamp_s, [(kp, valid, None) for kp in raw])
        people = tuple(
            PersonPose(
                keypoints_3d=smoothed,
                confidences=np.full(J, 0.9),
                valid=valid,
                keypoints_2d=np.zeros((n, J, 2)),
                view_used=np.ones(n, dtype=bool),
                reprojection_errors=np.ones(n),
                boxes=np.zeros((n, 4)),
                box_source="coarse",
                track_id=track_id,
                track_confirmed=confirmed,
            )
            for smoothed, track_id, confirmed in zip(update.keypoints_3d, update.track_ids, update.confirmed)
        )
        ended, self._ended = self._ended + update.ended, ()
        self.tracking = bool(people)
        return PoseResult(
            people=tuple(sorted(people, key=lambda p: p.track_id)),
            view_status=(ViewStatus.OK,) * n,
            method="algebraic",
            model="two_people",
            unit="mm",
            tracks_born=update.born,
            tracks_ended=tuple(sorted(ended)),
            detector_ran=searched,
            tracking_reset=restarted,
        )


def test_two_people_give_two_entries_each_with_its_own_track_and_filter(cameras):
    settings = FilterSettings(temporal_filter=True, filter_min_cutoff=0.5, filter_beta=2.0)
    stats = SetStats()
    pipeline = TwoPeoplePipeline(birth_frames=3)
    processor = SetProcessor(pipeline, stats, settings)
    assert pipeline.filters == [(0.5, 2.0)]
    views = ok_views(cameras)[:2]
    names = ["cam0", "cam1"]
    rng = np.random.default_rng(1)
    references = {name: OneEuroFilter(min_cutoff=0.5, beta=2.0) for name in PLACES_MM}  # metres, 1/m
    ids = {}
    for k in range(6):
        stamp = 10 * S + k * PERIOD_NS
        raw = {name: _BODY_MM + place + rng.normal(0.0, 20.0, (J, 3)) for name, place in PLACES_MM.items()}
        pipeline.next_people = raw
        outcome = processor.process(stamp, views)
        result = outcome.result
        assert len(result.people) == 2 and len(result.valid_people) == 2 and not outcome.skeleton_rejected
        for name, person in zip(raw, result.people):  # ids in order of first sight: a, then b
            assert ids.setdefault(name, person.track_id) == person.track_id >= 1
            # Each track smoothed on its own: the filter of that person's raw joints alone.
            expected = references[name](stamp * 1e-9, to_metres(raw[name], "mm"), np.ones(J, dtype=bool))
            np.testing.assert_allclose(to_metres(person.keypoints_3d, "mm"), expected, rtol=1e-9, atol=1e-9)
        people = pose_result_to_people(result, Header(frame_id="world"), names, "two_people")
        if k < 2:  # tentative tracks are not born yet
            assert list(people.people) == [] and not any(p.track_confirmed for p in result.people)
        else:
            assert [p.track_id for p in people.people] == [ids["a"], ids["b"]]
            assert [p.body_id for p in people.people] == [f"b{ids['a']}", f"b{ids['b']}"]
            for entry, name in zip(people.people, raw):
                assert entry.skeleton.positions[0].x == pytest.approx(
                    to_metres(result.people[list(raw).index(name)].keypoints_3d[0, 0], "mm")
                )
        if k == 2:
            assert result.tracks_born == (ids["a"], ids["b"])
    assert len(set(ids.values())) == 2
    assert stats.people == stats.people_max == 2 and stats.tracks_born == 2 and stats.valid_outputs == 6
    assert stats.detector_runs == 1 and stats.refused_hints == 0 and stats.tracks_ended == 0
    # A bag loop: every track ends (reported in that set's result), new ids after.
    pipeline.next_people = {"a": _BODY_MM + PLACES_MM["a"]}
    outcome = processor.process(10 * S, views)
    assert outcome.result.tracks_ended == (ids["a"], ids["b"]) and stats.tracks_ended == 2
    assert outcome.result.people[0].track_id > max(ids.values()) and stats.people == 1
    assert stats.tracking_resets == 1 and stats.people_max == 2


def _person(valid: bool, rejected: dict, track_id: int = 0) -> PersonPose:
    n = 2
    return PersonPose(
        keypoints_3d=np.where(valid, _BODY_MM, np.nan),
        confidences=np.full(J, 0.9 if valid else 0.0),
        valid=np.full(J, valid),
        keypoints_2d=np.zeros((n, J, 2)),
        view_used=np.ones(n, dtype=bool),
        reprojection_errors=np.ones(n),
        boxes=np.zeros((n, 4)),
        box_source="coarse",
        track_id=track_id,
        track_confirmed=valid,
        reason="" if valid else ("no plausible joint" if rejected else "no joint passed the agreement"),
        rejected=rejected,
    )


def test_rejection_is_counted_per_person_and_flags_a_set_only_when_everyone_is_rejected(cameras, monkeypatch):
    stats = SetStats()
    pipeline = make_pipeline()
    processor = SetProcessor(pipeline, stats)
    rejected = {"outside_volume": 5, "bone_length": 0}
    cases = [
        # (people of the set, skeleton_rejected, people counted as rejected)
        ((_person(False, rejected), _person(False, {"view_support": 3})), True, 2),
        ((_person(True, {}, track_id=1), _person(False, rejected)), False, 1),  # somebody valid
        ((_person(False, rejected), _person(False, {})), False, 1),  # one invalid for another reason
        ((), False, 0),  # nobody
    ]
    views = ok_views(cameras)[:2]
    total = 0
    for k, (people, flagged, counted) in enumerate(cases):
        result = PoseResult(people, (ViewStatus.OK,) * 2, "algebraic", "tiny_alg", "mm")
        monkeypatch.setattr(pipeline, "process", lambda *a, result=result, **kw: result)
        outcome = processor.process((k + 1) * S, views)
        total += counted
        assert outcome.skeleton_rejected == flagged and stats.skeletons_rejected == total, k
    assert stats.joints_rejected["outside_volume"] == 15 and stats.joints_rejected["view_support"] == 3
    assert stats.valid_outputs == 1 and stats.last_rejection == "no plausible joint"


def test_cameras_must_be_in_the_pipeline_unit(cameras):
    cams, images = cameras
    processor = SetProcessor(make_pipeline())
    with pytest.raises(ValueError, match="pipeline works in mm"):
        processor.process(S, [View(images[0], cams[0].with_unit("m")), View(images[1], cams[1])])


def test_view_rejects_inconsistent_fields(cameras):
    cams, images = cameras
    with pytest.raises(ValueError, match="cannot be"):
        View(None, cams[0])
    with pytest.raises(ValueError, match="cannot be"):
        View(images[0], cams[0], status=ViewStatus.MISSING)
    with pytest.raises(ValueError, match="order"):
        View(images[0], cams[0], order="rgba")


def test_decode_views_from_messages(cameras):
    cams, images = cameras
    good = numpy_to_image(images[0], "bgr8")
    truncated = numpy_to_image(images[1], "rgb8")
    truncated.data = bytes(truncated.data)[:100]
    msgs = [good, truncated, None, numpy_to_image(images[3], "rgb8"), Image()]
    absent = [
        ViewStatus.MISSING,
        ViewStatus.MISSING,
        ViewStatus.STALE,
        ViewStatus.MISSING,
        ViewStatus.MISSING,
    ]
    views = decode_views(msgs, [cams[0], cams[1], cams[2], cams[3], None], absent)
    assert [v.status for v in views] == [
        ViewStatus.OK,
        ViewStatus.BAD_IMAGE,
        ViewStatus.STALE,
        ViewStatus.OK,
        ViewStatus.BAD_CALIBRATION,  # not decoded: nothing could use it without a calibration
    ]
    assert views[0].order == "bgr" and views[0].camera is cams[0]
    np.testing.assert_array_equal(views[0].image, images[0])
    assert "truncated" in views[1].reason and views[1].image is None


def test_reduced_views_report_in_full_size_pixels(cameras, monkeypatch):
    """A view decoded at 1/2 (``View.reduction``) with its reduced camera: the result's 2D joints
    and reprojection errors are in the full-size image's pixels, as for the other views."""
    import cv2

    cams, images = cameras
    full = SetProcessor(make_pipeline(min_views=2)).process(S, ok_views(cameras)).result
    half = cv2.resize(images[1], (SIZE // 2, SIZE // 2), interpolation=cv2.INTER_AREA)
    views = ok_views(cameras)
    views[1] = View(half, cams[1].reduced(2), reduction=2)
    processor = SetProcessor(make_pipeline(min_views=2))
    raw = []
    process = processor.pipeline.process
    monkeypatch.setattr(
        processor.pipeline, "process", lambda *a, **k: raw.append(process(*a, **k)) or raw[-1]
    )
    result = processor.process(S, views).result
    assert result.view_status == (ViewStatus.OK,) * 4
    # The pipeline measured view 1 in its half-size pixels; the result is in full-size ones, for
    # every person (the renderer-trained presets find one).
    (mixed,), (measured,) = result.people, raw[0].people
    np.testing.assert_allclose(mixed.keypoints_2d[1], (measured.keypoints_2d[1] + 0.5) * 2 - 0.5)
    np.testing.assert_allclose(mixed.boxes[1], (measured.boxes[1] + 0.5) * 2 - 0.5)
    np.testing.assert_allclose(mixed.reprojection_errors[1], measured.reprojection_errors[1] * 2)
    np.testing.assert_array_equal(mixed.keypoints_2d[[0, 2, 3]], measured.keypoints_2d[[0, 2, 3]])
    # ... where the same net finds the joints it finds in the full-size view (the crop resampled).
    gap = np.abs(mixed.keypoints_2d[1] - full.people[0].keypoints_2d[1])
    assert np.nanmedian(gap) < 4.0, np.nanmedian(gap)
    with pytest.raises(ValueError, match="reduction must be a positive integer"):
        View(half, cams[1], reduction=0)


def test_processor_module_imports_no_ros():
    ros = ("rclpy", "sensor_msgs", "std_msgs", "lt_msgs")
    code = (
        "import sys, learnable_triangulation.set_processor; "
        f"sys.exit(int(any(m.split('.')[0] in {ros!r} for m in sys.modules)))"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


def test_a_model_process_started_again_never_reuses_track_ids(cameras):
    """The counters cross to a restarted model process (SetStats.processing_counters); its
    tracker hands out ids after the highest one its predecessor gave."""
    first = SetProcessor(make_pipeline(min_views=2, min_joint_confidence=0.0), SetStats())
    outcome = first.process(1 * S, ok_views(cameras))
    assert [p.track_id for p in outcome.result.valid_people] == [1]
    restarted_stats = SetStats()
    restarted_stats.set_processing_counters(first.stats.processing_counters())
    again = SetProcessor(make_pipeline(min_views=2, min_joint_confidence=0.0), restarted_stats)
    outcome = again.process(2 * S, ok_views(cameras))
    assert [p.track_id for p in outcome.result.valid_people] == [2]
    assert restarted_stats.last_track_id == 2
