"""Learning curves from training logs (lt_core.training.curves)."""

import json

import pytest

from lt_core.training.curves import _run_name, main, read_log


def _write_log(path, steps=30):
    lines = [
        json.dumps({"step": s, "loss": 100.0 / s, "train_mpjpe_mm": 500.0 / s}) for s in range(1, steps + 1)
    ]
    lines.insert(10, json.dumps({"step": 10, "val": {"mpjpe_mm": 80.0, "samples": 5}}))
    lines.append(json.dumps({"step": steps, "final_val": {"mpjpe_mm": 40.0, "samples": 5}}))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_read_and_plot(tmp_path):
    run = tmp_path / "runs" / "stage1"
    run.mkdir(parents=True)
    log = _write_log(run / "train_log.jsonl")
    parsed = read_log(log)
    assert len(parsed["train"]) == 30 and parsed["val"] == [(10, 80.0), (30, 40.0)]
    assert _run_name(log) == "stage1" and _run_name(tmp_path / "live_alg.train_log.jsonl") == "live_alg"
    out = tmp_path / "curves.png"
    assert main([str(log), str(_write_log(tmp_path / "other.train_log.jsonl")), "--out", str(out)]) == 0
    assert out.stat().st_size > 5000


def test_bad_logs_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.jsonl"):
        read_log(tmp_path / "nope.jsonl")
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"step": 1, "loss": 2}\nnot json\n')
    with pytest.raises(ValueError, match="bad.jsonl:2"):
        read_log(bad)
