"""`make demo` through its real path: rendered held-out clip -> bag -> node, recorder and player
as separate processes with real DDS -> recorded bag -> MPJPE, rate, latency, pictures."""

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
            "learnable_triangulation.demo",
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
    assert not _leftover_processes(str(run_dir)), "the demo left processes running"


def test_demo_on_real_footage_scores_the_default_pipeline_against_the_reference(tmp_path, ros_test_env):
    """--footage: the vendored real videos -> bag (with the reference 3D as ground truth) -> the
    node's default real-image pipeline -> recorded skeletons, error, pictures on the real frames."""
    out = tmp_path / "demo"
    result = _run_demo(out, ros_test_env, "--footage", "balancing", "--precision", "fp32")
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = next((out / "runs").iterdir())
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["settings"]["model"] == "blazepose_vol_softmax" and summary["lost_outputs"] == 0, summary
    assert "real footage" in summary["settings"]["clip"] and summary["settings"]["rate"] == 0.1
    assert summary["matched_with_truth"] >= 1 and summary["mpjpe_mm"] < 120.0, summary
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

    from learnable_triangulation.demo import lost_outputs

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
    from learnable_triangulation import demo
    from lt_core import precision

    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: True)
    assert demo.node_precision("auto", "live_alg") == "bf16"
    assert demo.node_precision("auto", "blazepose_alg") == "fp32"
    assert demo.node_precision("bf16", "blazepose_alg") == "bf16"
    monkeypatch.setattr(precision, "cpu_has_bf16", lambda: False)
    assert demo.node_precision("auto", "live_alg") == "fp32"
    with pytest.raises(ValueError, match="unknown model preset"):
        demo.node_precision("auto", "no_such_preset")
