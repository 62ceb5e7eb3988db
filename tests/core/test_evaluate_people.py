"""lt_core.tools.evaluate_people: the pipeline over several-person renders, scored per person.

The end-to-end test renders 2 people (and each alone) for a few 320x320 frames and runs the real
pipeline (BlazePose, the algebraic preset) over them; the scoring tests use made-up runs.
"""

import dataclasses
import json

import numpy as np
import pytest

from lt_core import skeleton as sk
from lt_core.synth import load_people
from lt_core.synth.alone import render_alone
from lt_core.synth.config import SynthConfig
from lt_core.synth.generate import generate_dataset
from lt_core.synth.people_file import PeopleLabels
from lt_core.tools.evaluate_people import SequenceRun, compare_alone, main, score_runs


def _labels(joints: np.ndarray, visible_views: np.ndarray) -> PeopleLabels:
    """A people file of one sequence: joints (F, P, J, 3), visible_views (F, P, C)."""
    f, p, j, _ = joints.shape
    c = visible_views.shape[-1]
    return PeopleLabels(
        subject_names=("S1",),
        camera_names=tuple(f"c{i}" for i in range(c)),
        subject_idx=np.zeros(f, np.int32),
        frame_idx=np.arange(f, dtype=np.int32) * 5,
        person_ids=np.arange(1, p + 1, dtype=np.int32),
        present=np.ones((f, p), bool),
        joints_mm=joints.astype(np.float32),
        motion_frames=np.zeros((f, p), np.int32),
        visible_views=visible_views,
        boxes_tlbr=np.zeros((f, p, c, 4), np.int16),
        pixel_person=np.zeros((f, p, c, j), np.int8),
    )


def _people(frames: int = 6, people: int = 2) -> np.ndarray:
    rng = np.random.default_rng(0)
    base = rng.normal(0, 200, (1, 1, sk.NUM_JOINTS, 3))
    place = np.arange(people)[None, :, None, None] * np.array([1500.0, 0, 0])
    walk = np.arange(frames)[:, None, None, None] * np.array([0, 50.0, 0])
    return base + place + walk + np.array([0, 0, 1000.0])


def _run(labels: PeopleLabels, predictions, tracks, confirmed=None) -> SequenceRun:
    f = labels.num_frames
    run = SequenceRun("S1", np.arange(f), labels.frame_idx.astype(np.int64))
    for n in range(f):
        run.joints.append(list(predictions[n]))
        run.track_ids.append(list(tracks[n]))
        run.confirmed.append([True] * len(tracks[n]) if confirmed is None else list(confirmed[n]))
        run.scores.append([1.0] * len(tracks[n]))
    return run


def test_scores_every_person_with_their_tracks():
    joints = _people()
    labels = _labels(joints, np.ones((6, 2, 4), bool))
    offset = np.array([30.0, 40.0, 0.0])  # 50 mm off at every joint
    run = _run(labels, joints + offset, [[1, 2]] * 6, confirmed=[[f > 1, f > 2] for f in range(6)])
    m = score_runs([([run], labels, None)], "all")
    assert m["num_gt"] == 12 and m["num_predictions"] == 12
    assert m["mpjpe"] == pytest.approx(50.0, abs=1e-3) and m["recall@500"] == 1.0 and m["recall@100"] == 1.0
    assert m["recall@25"] == 0.0 and m["id_switches"] == 0 and m["mota"] == 1.0 and m["idf1"] == 1.0
    assert m["per_identity_mpjpe"] == {
        "S1/1": pytest.approx(50.0, abs=1e-3),
        "S1/2": pytest.approx(50.0, abs=1e-3),
    }
    assert m["per_identity_frames"] == {"S1/1": 6, "S1/2": 6}
    assert set(m["matched_errors"]["S1/2"]) == {f"S1:{5 * f}" for f in range(6)}
    # Confirmed tracks only: the first frames of each track are misses.
    c = score_runs([([run], labels, None)], "confirmed")
    assert c["num_predictions"] == 7 and c["fn"] == 5 and c["recall@500"] == pytest.approx(7 / 12)
    # Tracks that swap people: one switch for each.
    swapped = _run(labels, joints, [[1, 2]] * 3 + [[2, 1]] * 3)
    s = score_runs([([swapped], labels, None)], "all")
    assert s["id_switches"] == 2 and s["mpjpe"] == pytest.approx(0.0, abs=1e-3)


def test_people_seen_by_fewer_cameras_are_left_out_with_their_predictions():
    joints = _people()
    seen = np.ones((6, 2, 4), bool)
    seen[:3, 1, 1:] = False  # person 2 inside one camera only in the first 3 frames
    labels = _labels(joints, seen)
    run = _run(labels, joints, [[1, 2]] * 6)
    m = score_runs([([run], labels, None)], "all", min_views=2)
    assert m["num_gt"] == 9 and m["num_predictions"] == 9 and m["ignored_predictions"] == 3
    assert m["fp"] == 0 and m["recall@500"] == 1.0
    assert score_runs([([run], labels, None)], "all", min_views=1)["num_gt"] == 12
    # A prediction far from everyone is a false positive, not left out.
    far = _run(labels, [list(joints[f]) + [joints[f, 0] + 5000.0] for f in range(6)], [[1, 2, 3]] * 6)
    assert score_runs([([far], labels, None)], "all")["fp"] == 6


def test_pooled_alone_runs_and_the_ratio():
    joints = _people()
    together = _labels(joints, np.ones((6, 2, 4), bool))
    run = _run(together, joints + np.array([60.0, 80.0, 0.0]), [[1, 2]] * 6)  # 100 mm
    t = score_runs([([run], together, None)], "all")
    sources = []
    for person, error in ((1, 50.0), (2, 80.0)):
        alone = dataclasses.replace(together, present=together.present & (together.person_ids == person))
        q = person - 1
        # Found from the second frame on, always as track 7.
        pred = [[joints[f, q] + np.array([error, 0.0, 0.0])] if f else [] for f in range(6)]
        tracks = [[7] if f else [] for f in range(6)]
        sources.append(([_run(alone, pred, tracks)], alone, person))
    a = score_runs(sources, "all")
    assert a["num_gt"] == 12 and a["num_predictions"] == 10
    assert a["per_identity_mpjpe"] == {
        "S1/1": pytest.approx(50.0, abs=1e-3),
        "S1/2": pytest.approx(80.0, abs=1e-3),
    }
    # Both alone runs use track 7: pooled, they are two tracks (no switch, IDF1 over both).
    assert a["num_track_ids"] == 2 and a["id_switches"] == 0
    ratio = compare_alone(t, a)
    assert ratio["S1/1"]["ratio"] == pytest.approx(2.0, rel=1e-4) and ratio["S1/2"]["ratio"] == pytest.approx(
        1.25, rel=1e-4
    )
    assert ratio["S1/1"]["common_frames"] == 5 and ratio["S1/1"]["frames_matched_together"] == 6
    assert ratio["S1/2"]["common_ratio"] == pytest.approx(1.25, rel=1e-4)


def test_end_to_end_on_a_tiny_render(tmp_path):
    config = SynthConfig(
        motion="01_03",
        frames=4,
        every_nth=5,
        rig="h36m",
        num_rigs=1,
        seed=1,
        image_size=(320, 320),
        num_people=2,
        occluder_prob=0.0,
    )
    data = generate_dataset(tmp_path / "people", config, progress=False).out_dir
    render_alone(data, tmp_path / "alone", progress=False)
    out = tmp_path / "report" / "people"
    code = main(
        [
            "--data",
            str(data),
            "--alone",
            str(tmp_path / "alone"),
            "--out",
            str(out),
            "--model",
            "blazepose_alg",
        ]
    )
    assert code == 0
    report = json.loads(out.with_suffix(".json").read_text())
    meta = report["meta"]
    assert meta["num_sets"] == 4 and meta["num_sequences"] == 1 and meta["model"] == "blazepose_alg"
    assert meta["sets_per_second"] == 10.0 and meta["seconds_of_motion"] == pytest.approx(0.4)
    g = load_people(data)
    for mode in ("all", "confirmed"):
        together, alone = report["together"][mode], report["alone"][mode]
        assert together["num_gt"] == 8 == alone["num_gt"]  # both people, every frame, >= 2 cameras
        for key in ("mpjpe", "pcp", "ap@25", "ap@150", "recall@500", "mota", "idf1", "id_switches"):
            assert key in together and key in alone
        assert set(report["per_person"][mode]) == {"S1/1", "S1/2"}
        for p in report["per_person"][mode].values():
            assert p["frames_gt"] == 4
            if p["mpjpe_together"] is not None and p["mpjpe_alone"] is not None:
                assert p["ratio"] == pytest.approx(p["mpjpe_together"] / p["mpjpe_alone"])
    assert report["together"]["all"]["num_predictions"] >= report["together"]["confirmed"]["num_predictions"]
    for key in ("together_per_sequence", "alone_per_sequence"):
        assert list(report[key]) == ["S1"] and report[key]["S1"]["all"]["num_gt"] == 8
    # Alone, someone is found: the real path ran (detector, 2D, triangulation, tracks).
    assert report["alone"]["all"]["num_predictions"] > 0
    assert report["alone"]["all"]["mpjpe"] < 500.0
    assert g.num_people == 2
    md = out.with_suffix(".md").read_text()
    assert "| metric | together: every valid person" in md and "| S1/2 |" in md and "| S1 |" in md
