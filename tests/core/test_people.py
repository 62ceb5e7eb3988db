"""Several people: assignment, association across views, tracks, and the pipeline's real path.

The pipeline tests run ``PosePipeline`` with the real ``blazepose_alg`` net (its 3D stage: the
confidence-weighted DLT and the left/right repair), the real association and tracker; only the
2D stage is replaced by the exact projections of known people (``Scene``), so that every outcome
(who is found, with which id, from which views) can be checked exactly. The real 2D stage on real
footage is tested in test_blazepose_pipeline.py.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lt_core.assignment import gated_assignment, linear_sum_assignment
from lt_core.camera import Camera
from lt_core.geometry import associate_people, match_readings_to_tracks
from lt_core.pipeline import PersonTracker, PipelineConfig, PosePipeline, TrackerConfig, ViewStatus
from lt_core.pipeline.blazepose import crop_patch, rois_from_3d
from lt_core.pipeline.pipeline import _Readings
from lt_core.skeleton import PELVIS

J = 17


# -- assignment ----------------------------------------------------------------------------------
def test_linear_sum_assignment_is_optimal_on_every_small_matrix():
    rng = np.random.default_rng(0)
    for _ in range(200):
        n, m = (int(k) for k in rng.integers(1, 6, 2))
        cost = rng.random((n, m)) * 10
        rows, cols = linear_sum_assignment(cost)
        k = min(n, m)
        if n <= m:
            best = min(sum(cost[i, p[i]] for i in range(n)) for p in itertools.permutations(range(m), n))
        else:
            best = min(sum(cost[p[j], j] for j in range(m)) for p in itertools.permutations(range(n), m))
        assert len(rows) == k and len(set(rows)) == k and len(set(cols)) == k
        assert cost[rows, cols].sum() == pytest.approx(best)


def test_gated_assignment_never_makes_a_forbidden_pair():
    cost = np.array([[1.0, np.inf], [0.5, 9.0]])
    rows, cols = gated_assignment(cost, gate=5.0)
    assert list(zip(rows, cols)) == [(1, 0)]  # (0, 0) and (1, 0) compete; (1, 1) is over the gate
    assert gated_assignment(np.full((2, 2), np.inf))[0].size == 0
    # Association's rule: track 0 has its reading (cost 0); track 1's own reading is over the gate.
    # Swapping gives both a reading (0.2 + 0.17) but is wrong: leaving track 1 without one (cost
    # 0.25, the gate) is cheaper.
    swap = np.array([[0.0, 0.2], [0.17, np.inf]])
    assert list(zip(*gated_assignment(swap, gate=0.25))) == [(0, 1), (1, 0)]  # as many pairs as can be
    assert list(zip(*gated_assignment(swap, gate=0.25, unmatched_cost=0.25))) == [(0, 0)]
    with pytest.raises(ValueError, match="finite"):
        linear_sum_assignment(cost)


# -- a rig and people ---------------------------------------------------------------------------
def _rig(num=4, radius=4000.0):
    cams = []
    for i in range(num):
        a = 2 * np.pi * i / num + 0.3
        centre = np.array([radius * np.cos(a), radius * np.sin(a), 1500.0])
        z = np.array([0.0, 0.0, 1000.0]) - centre
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z])
        K = [[1000.0, 0, 500], [0, 1000.0, 500], [0, 0, 1]]
        cams.append(Camera(name=f"c{i}", K=K, R=R, t=-R @ centre, width=1000, height=1000, unit="mm"))
    return cams


CAMS = _rig()


def _real_body() -> np.ndarray:
    """A real captured pose (the held-out CMU motion's first frame), pelvis over the origin, mm."""
    from lt_core.datasets import MOTIONS, load_cmu_motion

    joints = load_cmu_motion(MOTIONS["test"], rate_hz=10.0, unit="mm").joints[0].astype(np.float64)
    return joints - [joints[PELVIS, 0], joints[PELVIS, 1], 0.0]


_BODY = _real_body()


def _person(x, y):
    return _BODY + [x, y, 0.0]


class Scene:
    """The people of each set and who each camera sees; stands in for the 2D stage and detector."""

    def __init__(self, pipeline: PosePipeline):
        self.people: dict[int, np.ndarray] = {}  # ground-truth id -> (J, 3) mm
        self.hidden: dict[int, set[int]] = {}  # ground-truth id -> views that do not see it
        self.images = [np.zeros((c.height, c.width, 3), np.uint8) for c in CAMS]
        self.detector_calls = 0
        pipeline._read_2d = self._read_2d
        pipeline._finder.detect = self._detect

    def visible(self, view):
        return {k: p for k, p in self.people.items() if view not in self.hidden.get(k, set())}

    def _detect(self, rgb, cameras, color_order, hide=None):
        """Like BlazePose's detector as measured on renders: ONE person per view, the first visible
        one not painted out (``hide``), so finding several takes the pipeline's search rounds."""
        out = []
        for v, cam in enumerate(cameras):
            found = []
            for p in self.visible(v).values() if cam is not None else ():
                uv = cam.project(p)
                hidden = any(
                    np.nanmedian(np.linalg.norm(h - uv, axis=1)) < 30.0 for h in (hide or [[]] * 4)[v]
                )
                if not hidden:
                    found = [rois_from_3d(p, PELVIS, [cam])[0]]
                    break
            out.append(np.array(found).reshape(-1, 4))
        self.detector_calls += 1
        return out

    def _read_2d(self, rgb, cameras, rois, views, color_order, others=None):
        """Each crop reads the visible person whose pelvis projects nearest its centre, among
        those not painted out of it (``others``: the other tracked people)."""
        import torch

        pinhole, crop_kp, patch_cameras, conf = [], [], [], []
        for k, (roi, v) in enumerate(zip(rois, views)):
            seen = list(self.visible(v).values())
            if others is not None and others[k] is not None:
                painted = [x[PELVIS] for x in others[k][0]]
                seen = [p for p in seen if all(np.linalg.norm(p[PELVIS] - q) > 100.0 for q in painted)]
            centres = [cameras[v].project(p[PELVIS][None], distort=False)[0] for p in seen]
            inside = [np.abs(c - roi[:2]).max() < 0.5 * roi[2] for c in centres]  # in the crop
            seen = [p for p, i in zip(seen, inside) if i]
            centres = [c for c, i in zip(centres, inside) if i]
            # Nobody in the crop: BlazePose's joints are anywhere, with no confidence.
            person = seen[int(np.argmin([np.linalg.norm(c - roi[:2]) for c in centres]))] if seen else _BODY
            _, patch_camera = crop_patch(rgb[v], cameras[v], roi)
            pinhole.append(cameras[v].project(person, distort=False))
            crop_kp.append(patch_camera.project(person))
            patch_cameras.append(patch_camera)
            conf.append(0.9 if seen else 0.0)
        n, conf = len(rois), np.array(conf)
        return _Readings(
            views=np.asarray(views),
            rois=np.asarray(rois),
            patch_cameras=patch_cameras,
            keypoints_2d=torch.as_tensor(np.stack(crop_kp), dtype=torch.float32),
            confidences=torch.as_tensor(np.repeat(conf[:, None], J, axis=1), dtype=torch.float32),
            heatmaps=torch.zeros((n, J, 64, 64)),
            pinhole=np.stack(pinhole),
        )

    def process(self, pipeline, t):
        return pipeline.process(self.images, CAMS, stamp_s=t)


def _pipeline(**settings):
    pipe = PosePipeline(PipelineConfig(model="blazepose_alg", precision="fp32", **settings))
    return pipe, Scene(pipe)


def _ids_by_truth(result, scene):
    """Ground-truth id -> track id of the reported person within 1 mm of it (0: not reported)."""
    found = {}
    for k, truth in scene.people.items():
        close = [p.track_id for p in result.valid_people if np.nanmax(np.abs(p.keypoints_3d - truth)) < 1.0]
        found[k] = close[0] if close else 0
    return found


# -- association -----------------------------------------------------------------------------------
def _observe(people_per_view):
    pts = [np.stack([c.project(p) for p in ps]).reshape(-1, J, 2) for c, ps in zip(CAMS, people_per_view)]
    return pts, [np.full(p.shape[:2], 0.9) for p in pts]


def test_associate_people_finds_everyone_once_and_never_a_one_view_person():
    a, b, bystander = _person(0, 0), _person(900, -600), _person(-2200, 1500)
    pts, conf = _observe([[a, b, bystander], [b, a], [a, b], [b]])  # b in 4 views, a in 3, bystander 1
    people = associate_people(pts, conf, CAMS)
    assert len(people) == 2
    found = sorted(people, key=lambda s: s.num_views)
    np.testing.assert_allclose(found[0].points_3d, a, atol=1.0)
    np.testing.assert_allclose(found[1].points_3d, b, atol=1.0)
    assert found[0].indices.tolist() == [0, 1, 0, -1] and found[1].indices.tolist() == [1, 0, 1, 0]
    assert len(associate_people(pts, conf, CAMS, max_people=1)) == 1


def test_associate_people_does_not_split_a_person_detected_twice():
    a = _person(0, 0)
    pts, conf = _observe([[a, a + 5.0], [a, a + 5.0], [a], [a]])  # two detections of one body
    people = associate_people(pts, conf, CAMS)
    assert len(people) == 1 and people[0].num_views == 4


def test_an_overlapping_reading_goes_to_one_track_only():
    """View 0 sees b right behind a: both tracks' crops there read a. The reading counts once and
    goes to a's track; b is carried by its other views."""
    a, b = _person(0, 0), _person(0, 0) + CAMS[0].center * 0.2  # b on the line of sight of view 0
    readings = np.stack([CAMS[0].project(a, distort=False)] * 2 + [CAMS[1].project(b, distort=False)])
    views = np.array([0, 0, 1])
    owner, duplicate = match_readings_to_tracks(np.stack([a, b]), readings, np.full((3, J), 0.9), views, CAMS)
    assert duplicate.tolist() == [False, True, False]
    assert owner.tolist() == [0, -1, 1]


# -- tracker ---------------------------------------------------------------------------------------
def _walk(start, velocity, t):
    return _person(*(np.asarray(start) + np.asarray(velocity) * t))


def test_tracks_are_born_after_consecutive_sets_and_keep_their_ids():
    tracker = PersonTracker(TrackerConfig(birth_frames=3))
    valid = np.ones(J, bool)
    for k in range(6):
        t = 0.1 * k
        up = tracker.update(
            t, [(_walk((0, 0), (500, 0), t), valid, None), (_walk((0, 2000), (0, 0), t), valid, None)]
        )
        assert up.track_ids == (1, 2)
        assert up.confirmed == ((k >= 2),) * 2
        assert up.born == ((1, 2) if k == 2 else ())


def test_two_people_crossing_within_30cm_keep_their_ids():
    """Paths that cross at right angles with the pelvises 0.25 m apart at the crossing, 10 Hz,
    1.2 m/s; the people come without hints (no crops), the worst case."""
    tracker = PersonTracker(TrackerConfig(birth_frames=1))
    valid = np.ones(J, bool)
    gaps = []
    for k in range(40):
        t = 0.1 * k
        p1 = _walk((-2400, 0), (1200, 0), t)
        p2 = _walk((250, -2400), (0, 1200), t)
        gaps.append(np.linalg.norm(p1[PELVIS] - p2[PELVIS]))
        up = tracker.update(t, [(p2, valid, None), (p1, valid, None)][:: 1 if k % 2 else -1])
        ids = up.track_ids[:: 1 if k % 2 else -1]
        assert ids == (2, 1) if k else True
    assert min(gaps) < 300.0


def test_a_track_survives_a_short_occlusion_and_ends_after_the_timeout():
    tracker = PersonTracker(TrackerConfig(birth_frames=1, lost_timeout_s=1.0))
    valid = np.ones(J, bool)
    assert tracker.update(0.0, [(_person(0, 0), valid, None)]).track_ids == (1,)
    assert tracker.update(0.5, []).ended == ()  # occluded for 0.5 s
    assert tracker.update(0.9, [(_person(300, 0), valid, None)]).track_ids == (1,)  # re-identified
    assert tracker.update(1.5, []).ended == ()
    assert tracker.update(2.0, []).ended == (1,)  # unseen for 1.1 s
    assert tracker.update(2.1, [(_person(0, 0), valid, None)]).track_ids == (2,)  # a new person


def test_a_hint_far_from_its_track_is_refused():
    tracker = PersonTracker(TrackerConfig(birth_frames=1))
    valid = np.ones(J, bool)
    tracker.update(0.0, [(_person(0, 0), valid, None), (_person(3000, 0), valid, None)])
    up = tracker.update(0.1, [(_person(3000, 0), valid, 1)])  # track 1's crops read the other person
    assert up.refused_hints == 1 and up.track_ids == (2,)
    with pytest.raises(ValueError, match="birth_frames"):
        PersonTracker(TrackerConfig(birth_frames=0))


# -- the pipeline ----------------------------------------------------------------------------------
def test_two_people_are_found_tracked_and_keep_their_ids():
    pipe, scene = _pipeline()
    first_ids = None
    for k in range(8):
        scene.people = {1: _walk((-600, 0), (300, 0), 0.1 * k), 2: _walk((900, 300), (0, -300), 0.1 * k)}
        result = scene.process(pipe, 0.1 * k)
        ids = _ids_by_truth(result, scene)
        assert len(result.valid_people) == 2 and set(ids.values()) == {1, 2}, (k, ids)
        first_ids = first_ids or ids
        assert ids == first_ids  # no id switch
        assert all(p.track_confirmed == (k >= 2) for p in result.valid_people)
        assert result.view_status == [ViewStatus.OK] * 4
        assert result.detector_ran == (k == 0 or k % 5 == 0)
        if k:
            assert {p.box_source for p in result.valid_people} == {"tracking"}
    assert result.primary.track_id == 1  # the single-skeleton topics carry the first track
    assert not result.tracking_reset
    # A set not later than the one before (a bag looped): every track ends, new ids after.
    for k, (t, reset) in enumerate(((0.7, True), (0.7, True), (0.8, False))):
        result = scene.process(pipe, t)
        assert result.tracking_reset == reset
        assert all(p.track_id > 2 for p in result.valid_people)
        if k == 0:
            assert result.tracks_ended == (1, 2)


def test_max_people_caps_the_set_and_one_gives_exactly_one():
    for max_people, expected in ((1, 1), (2, 2), (8, 3)):
        pipe, scene = _pipeline(max_people=max_people)
        scene.people = {1: _person(-1200, 0), 2: _person(0, 0), 3: _person(1200, 0)}
        for t in (0.0, 0.1):
            result = scene.process(pipe, t)
            assert len(result.valid_people) == expected, (max_people, t)


def test_a_person_seen_by_one_camera_is_not_reported_and_by_two_is():
    pipe, scene = _pipeline()
    scene.people = {1: _person(0, 0), 2: _person(1200, 600), 3: _person(-1500, -900)}
    scene.hidden = {2: {1, 2, 3}, 3: {0, 1}}  # 2: one camera; 3: two cameras
    for t in (0.0, 0.1, 0.2):
        ids = _ids_by_truth(scene.process(pipe, t), scene)
        assert ids[1] and ids[3] and not ids[2]
        assert len({ids[1], ids[3]}) == 2


def test_a_track_whose_views_all_vanish_ends_and_the_search_resumes():
    pipe, scene = _pipeline(track_lost_timeout_s=0.5)
    scene.people = {1: _person(0, 0)}
    for k in range(3):
        assert _ids_by_truth(scene.process(pipe, 0.1 * k), scene) == {1: 1}
    scene.people = {}
    results = [scene.process(pipe, 0.3 + 0.1 * k) for k in range(7)]
    assert all(r.people == () and r.reason for r in results)
    # The first set still reads the track's crops; from then on nobody is tracked: the search runs.
    assert [r.detector_ran for r in results] == [False] + [True] * 6
    assert [r.tracks_ended for r in results].count((1,)) == 1
    scene.people = {1: _person(200, 0)}
    assert _ids_by_truth(scene.process(pipe, 1.1), scene) == {1: 2}  # back after the timeout: new


def test_two_people_at_one_place_in_a_view_are_not_merged():
    """In view 0 person 2 stands right behind person 1, 1 m farther on the same ray: both crops
    there read person 1 (hidden by them from the first set on). That reading counts once, for
    person 1; each person keeps its own skeleton from its own views."""
    pipe, scene = _pipeline()
    first = _person(0, 0)
    behind = first + (CAMS[0].center - first[PELVIS]) * -0.25  # farther from camera 0, same ray
    scene.people = {1: first, 2: behind}
    for t in (0.0, 0.1, 0.2, 0.3):
        scene.hidden = {} if t == 0.0 else {2: {0}}
        result = scene.process(pipe, t)
        ids = _ids_by_truth(result, scene)
        assert ids == {1: 1, 2: 2}, (t, ids)
        second = next(p for p in result.valid_people if p.track_id == 2)
        # Within 1 mm of its own truth (above): no reading of person 1 went into it.
        assert not second.view_used[0] and second.num_views_used >= 2


def test_the_people_benchmark_times_one_and_two_people_on_real_frames():
    from lt_core.benchmarks.people import bench_people, markdown_table

    rows = bench_people(counts=(1, 2), repeats=1)
    assert [r["people"] for r in rows] == [1, 2] and [r["crops"] for r in rows] == [4, 8]
    assert all(r["total_ms"] > 0 for r in rows) and np.isfinite(rows[1]["marginal_share"])
    assert "| 2 | 8 |" in markdown_table(rows)
