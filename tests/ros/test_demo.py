"""`make demo` (the real footage) and `make demo-renders` (the rendered held-out clip) through their
real path: bag -> node, recorder and player as separate processes with real DDS -> recorded bag ->
the subject's MPJPE, people and track ids, rate, latency, pictures of every person."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lt_core.models.weights import DEFAULT_WEIGHTS_DIR

REPO_ROOT = Path(__file__).resolve().parents[2]
SHIPPED = (DEFAULT_WEIGHTS_DIR / "live_alg.pth").is_file()


def _run_demo(out: Path, ros_test_env, *extra) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "learnable_triangulation.tools.demo",
            "--out",
            str(out),
            "--frames",
            "12",
            "--no-progress",
            "--domain-id",
            ros_test_env["ROS_DOMAIN_ID"],
            *extra,
        ],
        cwd=REPO_ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def _leftover_processes(marker: str) -> list[str]:
    out = subprocess.run(["pgrep", "-af", marker], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if "pgrep" not in line]


@pytest.mark.skipif(not SHIPPED, reason="needs the shipped default weights (tools/train_default_weights.sh)")
def test_demo_with_the_shipped_weights(tmp_path, ros_test_env):
    out = tmp_path / "demo"
    result = _run_demo(out, ros_test_env, "--model", "live_alg", "--precision", "fp32")
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = next((out / "runs").iterdir())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["skeletons"] >= 1 and summary["lost_outputs"] == 0
    assert summary["sets_received"] >= summary["sets_processed"] >= summary["skeletons"]
    # Shipped weights: ~86 mm on the whole held-out set (README), random ones: no valid joint or metres off.
    assert summary["matched_with_truth"] >= 1 and summary["mpjpe_mm"] < 300.0, summary
    assert (run_dir / "demo.png").stat().st_size > 10_000 and (run_dir / "demo.gif").stat().st_size > 10_000
    assert "MPJPE" in result.stdout and (run_dir / "report.md").is_file()
    _assert_sane_people(summary, (run_dir / "report.md").read_text())
    assert not _leftover_processes(str(run_dir)), "the demo left processes running"


def _assert_sane_people(summary: dict, report_md: str) -> None:
    """The people figures of a run whose clip shows one subject the node finds: someone in the sets,
    ids from 1, the subject matched to a person of ~/people, and the report says so."""
    people = summary["people"]
    assert people["sets"] >= 1 and people["sets_with_people"] >= 1 and people["max"] >= 1, people
    assert 0.0 < people["mean"] <= people["max"] <= 8, people  # max_people of the node's config
    assert people["track_ids"] and min(people["track_ids"]) >= 1, people
    assert people["distinct_tracks"] == len(people["track_ids"]) == people["tracks_born"] >= 1, people
    assert people["node_tracks_born"] >= people["tracks_born"], people
    assert set(people["ended_track_ids"]) <= set(people["track_ids"]), people
    # The subject's error is the error of persons of ~/people, by track id, one per scored set.
    ids = summary["subject_track_ids"]
    assert ids and all(int(t) in people["track_ids"] for t in ids), summary
    assert sum(ids.values()) == summary["matched_with_truth"] <= people["sets_with_people"], summary
    for row in ("people per set", "track ids seen", "tracks born / ended", "person closest to it"):
        assert row in report_md, report_md


def test_demo_on_real_footage_scores_the_default_pipeline_against_the_reference(tmp_path, ros_test_env):
    """--footage (`make demo`): the vendored real videos -> bag (with the reference 3D as ground
    truth) -> the node's default real-image pipeline -> recorded people, the subject's error,
    every person drawn with its id on the real frames."""
    out = tmp_path / "demo"
    result = _run_demo(out, ros_test_env, "--footage", "balancing", "--precision", "fp32")
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = next((out / "runs").iterdir())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["settings"]["model"] == "blazepose_vol_softmax" and summary["lost_outputs"] == 0, summary
    assert "real footage" in summary["settings"]["clip"] and summary["settings"]["rate"] == 0.1
    assert summary["matched_with_truth"] >= 1 and summary["mpjpe_mm"] < 120.0, summary
    assert summary["mpjpe_mm"] > 0.0 and summary["primary_mpjpe_mm"] < 120.0, summary
    _assert_sane_people(summary, (run_dir / "report.md").read_text())
    # While tracking, the JPEGs of these 1088x1920 views (a person ~1000 px tall) decode reduced.
    assert summary["views_decoded_reduced"] >= 1, summary
    assert "RANDOMLY INITIALISED" not in (run_dir / "node.log").read_text()  # BlazePose: built in
    assert (run_dir / "demo.png").stat().st_size > 10_000 and (run_dir / "demo.gif").stat().st_size > 10_000
    assert not _leftover_processes(str(run_dir)), "the demo left processes running"


def test_demo_runs_and_cleans_up_with_a_random_preset(tmp_path, ros_test_env):
    # A preset without shipped weights runs with a random initialisation: the pipeline, the
    # processes and the report work; accuracy is the other test's business. Random joints fall
    # anywhere, so the node may reject some skeletons as implausible (counted, not published).
    out = tmp_path / "demo"
    result = _run_demo(
        out, ros_test_env, "--model", "tiny_alg", "--precision", "fp32", "--no-pictures", "--transport", "raw"
    )
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = next((out / "runs").iterdir())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["skeletons"] + summary["skeletons_rejected"] >= 1 and summary["lost_outputs"] == 0, summary
    assert "image_transport: raw" in (run_dir / "node_params.yaml").read_text()
    assert summary["sets_received"] >= summary["sets_processed"] >= 1
    assert "RANDOMLY INITIALISED" in (run_dir / "node.log").read_text()
    assert not _leftover_processes(str(run_dir)), "the demo left processes running"
    # A second run reuses the rendered clip, writes a JPEG bag for the compressed transport (the
    # default; the node decodes CompressedImage) and a new run folder; the node used the threads
    # asked for. As a performance run (looped for --duration) it samples the memory of the node
    # and its model process and the CPU of every process.
    again = _run_demo(
        out,
        ros_test_env,
        "--model",
        "tiny_alg",
        "--precision",
        "fp32",
        "--no-pictures",
        "--transport",
        "compressed",
        "--threads",
        "2",
        "--duration",
        "8",
        "--warmup",
        "2",
    )
    assert again.returncode == 0 and "rendering" not in again.stdout, again.stdout + again.stderr
    assert "writing the bag" in again.stdout and any(p.name.endswith("-jpeg.bag") for p in out.iterdir())
    runs = sorted((out / "runs").iterdir())
    assert len(runs) == 2
    summary = json.loads((runs[1] / "summary.json").read_text())
    assert summary["skeletons"] + summary["skeletons_rejected"] >= 1, summary
    assert summary["settings"]["transport"] == "compressed", summary
    assert summary["node_threads"] == 2
    assert "image_transport: compressed" in (runs[1] / "node_params.yaml").read_text()
    assert summary["model_process"].startswith("pid ") and summary["model_process_restarts"] == 0
    assert summary["node_rss_mb"]["samples"] >= 2 and summary["node_rss_mb"]["first"] > 100.0
    cpu = summary["cpu_percent"]
    assert set(cpu) == {"node", "model process", "player", "recorder"}, cpu
    assert cpu["model process"] > 5.0 and cpu["node"] > 0.0 and cpu["player"] > 0.0, cpu  # all worked
    assert "| CPU after 2 s, % of one core" in again.stdout
    # A node that cannot start (weights file missing) fails the demo with the node's own words,
    # and leaves nothing running.
    failed = _run_demo(
        out, ros_test_env, "--model", "tiny_alg", "--weights", str(tmp_path / "missing.pth"), "--no-pictures"
    )
    assert failed.returncode == 1, failed.stdout + failed.stderr
    assert "node exited with code 2" in failed.stderr and "weights file not found" in failed.stderr, (
        failed.stderr
    )
    assert not _leftover_processes(str(out / "runs")), "the failed demo left processes running"


def test_lost_outputs_counts_only_up_to_the_last_reported_stamp():
    from types import SimpleNamespace

    from learnable_triangulation.tools.demo import lost_outputs

    recorded = [SimpleNamespace(stamp_ns=t) for t in (10, 20, 30, 40)]
    # Diagnostics sent after the skeleton of stamp 30 (the one of 40 came later): nothing lost.
    assert lost_outputs(recorded, {"outputs_published": "3", "last_output_stamp_ns": "30"}) == 0
    # The node published 4 up to stamp 40, the recorder has 3 of them.
    assert (
        lost_outputs(recorded[:2] + recorded[3:], {"outputs_published": "4", "last_output_stamp_ns": "40"})
        == 1
    )
    assert lost_outputs(recorded, {"outputs_published": "0", "last_output_stamp_ns": ""}) == 0
    assert lost_outputs(recorded, {}) != lost_outputs(recorded, {})  # NaN without the counters


def test_demo_resolves_auto_precision_as_the_node_does(monkeypatch):
    """Precision "auto" on a CPU with bf16 units: bf16 for the renderer-trained presets, fp32 for BlazePose
    (its landmarks drift in bf16), as the node's pipeline resolves it; forced values are kept."""
    from learnable_triangulation.tools import demo
    from lt_core import precision

    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: True)
    assert demo.node_precision("auto", "live_alg") == "bf16"
    assert demo.node_precision("auto", "blazepose_alg") == "fp32"
    assert demo.node_precision("bf16", "blazepose_alg") == "bf16"
    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: False)
    assert demo.node_precision("auto", "live_alg") == "fp32"
    with pytest.raises(ValueError, match="unknown model preset"):
        demo.node_precision("auto", "no_such_preset")


def _fake_people_recording(num_sets: int = 6):
    """A recording of two people per set: a bystander with the lower track id (1, 2 m beside the
    subject) and the subject (id 2, 10 mm off its ground truth), in metres like the bag."""
    import numpy as np

    from learnable_triangulation.tools import bag_tools
    from learnable_triangulation.tools.bag_tools import RecordedPeople

    rng = np.random.default_rng(0)
    body = rng.uniform(-0.4, 0.4, size=(17, 3)) + [0.0, 0.0, 0.9]
    ok = np.ones(17, bool)

    def sk(stamp, pos):
        return bag_tools.RecordedSkeleton(stamp, stamp + 10**8, pos, ok.copy(), 0.1)

    truth, sets, frames = {}, [], []
    for k in range(num_sets):
        stamp = (k + 1) * 40_000_000
        gt = body + [0.01 * k, 0.0, 0.0]
        truth[stamp] = sk(stamp, gt)
        frames.append(gt * 1000.0)
        bystander = sk(stamp, gt + [2.0, 0.0, 0.0])
        subject = sk(stamp, gt + [0.0, 0.01, 0.0])
        sets.append(RecordedPeople(stamp, stamp + 10**8, ((1, bystander), (2, subject)), ()))
    sets[-1] = RecordedPeople(sets[-1].stamp_ns, sets[-1].received_ns, sets[-1].people[1:], (1,))
    primary = [s.people[0][1] for s in sets]  # the bystander: ~/skeleton is not the subject here
    return {"skeletons": primary, "people": sets, "truth": truth, "pipeline": {}}, np.array(frames)


def test_the_subject_is_the_person_closest_to_the_reference_not_the_primary():
    import numpy as np

    from learnable_triangulation.tools.demo import Session, summarize

    recording, _ = _fake_people_recording()
    summary = summarize(recording, Session(Path("."), Path(".")))
    assert np.isclose(summary["mpjpe_mm"], 10.0) and summary["matched_with_truth"] == 6, summary
    assert summary["subject_track_ids"] == {"2": 6} and summary["primary_mpjpe_mm"] > 1500.0, summary
    people = summary["people"]
    assert people["track_ids"] == [1, 2] and people["max"] == 2 and np.isclose(people["mean"], 11 / 6)
    assert people["tracks_born"] == 2 and people["tracks_ended"] == 1 and people["ended_track_ids"] == [1]
    assert people["sets_with_people"] == 6


def test_every_person_is_drawn_in_its_track_colour(tmp_path):
    import numpy as np

    from learnable_triangulation.tools.demo import DemoClip, draw
    from lt_core.camera import Camera
    from lt_core.tools.visualize import overlay_people, track_color

    recording, frames_mm = _fake_people_recording()
    K = [[400.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]]
    R = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # looking along +y, z up
    cams = [
        Camera(
            name=f"c{k}", K=K, R=R, t=-R @ np.array([1000.0 + 300 * k, -6000.0, 900.0]), width=640, height=480
        )
        for k in range(4)
    ]
    blank = np.full((480, 640, 3), 60, np.uint8)
    people = [(t, s.positions_m * 1000.0, s.valid) for t, s in recording["people"][0].people]
    tiled = overlay_people(
        [blank] * 4, cams, people, frames_mm[0], tile_width=320, labels=["a", "b", "c", "d"]
    )
    assert tiled.shape == (480, 640, 3)
    for track_id in (1, 2):
        assert (tiled == track_color(track_id)).all(axis=2).sum() > 50, track_id  # bones and its label
    clip = DemoClip(
        Path("."), ["a", "b", "c", "d"], cams, frames_mm, lambda idx: {r: [blank] * 4 for r in idx}, "t"
    )
    paths = draw(recording, clip, tmp_path)
    assert [p.name for p in paths] == ["demo.png", "demo.gif"] and all(
        p.stat().st_size > 5_000 for p in paths
    )


def test_make_demo_plays_the_real_footage_and_demo_renders_the_rendered_clip():
    def commands(target):
        out = subprocess.run(
            ["make", "-n", target], cwd=REPO_ROOT, capture_output=True, text=True, check=True
        )
        return [line for line in out.stdout.splitlines() if "learnable_triangulation.tools.demo" in line]

    assert len(commands("demo")) == 1 and "--footage balancing" in commands("demo")[0]
    assert commands("demo-real") == commands("demo")
    assert len(commands("demo-renders")) == 1 and "--footage" not in commands("demo-renders")[0]


def test_a_set_without_the_subject_is_counted_apart_not_scored_as_someone_else():
    """After a loop of the bag only the bystander's track may be confirmed for a few sets: that
    set has no subject (the bystander is 2 m away, beyond the 300 mm gate), it is not 2 m of error."""
    import numpy as np

    from learnable_triangulation.tools.bag_tools import RecordedPeople
    from learnable_triangulation.tools.demo import Session, summarize

    recording, _ = _fake_people_recording()
    first = recording["people"][0]
    recording["people"][0] = RecordedPeople(first.stamp_ns, first.received_ns, first.people[:1], ())
    summary = summarize(recording, Session(Path("."), Path(".")))
    assert np.isclose(summary["mpjpe_mm"], 10.0) and summary["matched_with_truth"] == 5, summary
    assert summary["sets_with_reference"] == 6 and summary["subject_track_ids"] == {"2": 5}
