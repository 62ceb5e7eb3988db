"""The evaluation tables: exact numbers on hand-made predictions, predict() with oracle models on a
generated dataset, the camera sweep, the writers and the lt-eval CLI."""

import json
from math import comb
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lt_core.datasets.h36m_format import LABELS_FILENAME
from lt_core.datasets.human36m import Human36MMultiView
from lt_core.metrics import base_action_name
from lt_core.skeleton import PELVIS
from lt_core.synth.generate import generate_dataset
from lt_core.tools.evaluate import main, parse_method
from lt_core.training.evaluation import (
    camera_sweep,
    evaluate_methods,
    evaluation_table,
    plot_camera_sweep,
    plot_per_joint,
    predict,
    write_json,
    write_markdown,
)

J = 17


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    generate_dataset(
        root, motion="01_01", frames=3, rig="h36m", num_rigs=1, seed=0, image_size=(160, 160), progress=False
    )
    return root


@pytest.fixture(scope="module")
def dataset(root):
    return Human36MMultiView(root, root / LABELS_FILENAME, config="tiny_alg", undistorted=False)


def _poses(n, seed=0):
    return np.random.default_rng(seed).normal(0, 300, (n, J, 3))


# ------------------------------------------------------------------------------------ the table


def test_table_merges_trials_frame_weighted_and_excludes_damaged():
    gt = _poses(6)
    pred = gt.copy()
    # Per frame, a rigid shift of every joint: absolute error = shift, relative error = 0.
    shifts = np.array([10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
    pred += shifts[:, None, None] * np.array([1.0, 0.0, 0.0])
    # Frame 5 also moves one non-root joint by 17 mm along y: relative error 1 mm per frame.
    pred[5, 0, 1] += 17.0
    actions = ["Walking-1", "Walking-1", "Walking-2", "Eating-1", "Eating-2", "Eating-2"]
    damaged = np.array([False, False, False, False, True, False])
    t = evaluation_table(pred, gt, np.ones((6, J), bool), actions, damaged)
    # Walking: trials merged, three frames weighted equally (not the mean of trial means 20 / 30).
    assert t["per_action"]["Walking"] == pytest.approx(20.0)
    # Eating: frame 4 damaged -> out of the absolute number; frame 5's joint 0 error is sqrt(60^2+17^2).
    e5 = (16 * 60.0 + np.hypot(60.0, 17.0)) / J
    assert t["per_action"]["Eating"] == pytest.approx((40.0 + e5) / 2)
    assert t["mpjpe"] == pytest.approx((10 + 20 + 30 + 40 + e5) / 5)
    assert t["mean_of_action_means"] == pytest.approx((20.0 + (40.0 + e5) / 2) / 2)
    # Relative keeps every frame.
    assert t["per_action_relative"]["Walking"] == pytest.approx(0.0, abs=1e-9)
    assert t["per_action_relative"]["Eating"] == pytest.approx(1.0 / 3)
    assert t["mpjpe_relative"] == pytest.approx(1.0 / 6)
    assert t["per_action_frames"]["Eating"] == {"absolute": 2, "relative": 3}
    assert t["num_damaged_frames"] == 1 and t["num_frames"] == 6
    # Per joint, absolute without the damaged frame; relative: only joint 0 errs (17 mm, 1 of 6 frames).
    assert t["per_joint"]["pelvis"] == pytest.approx((10 + 20 + 30 + 40 + 60) / 5)
    assert t["per_joint_relative"]["pelvis"] == 0.0
    assert t["per_joint_relative"]["right_ankle"] == pytest.approx(17.0 / 6)
    # Without the damaged mask, frame 4 counts.
    t2 = evaluation_table(pred, gt, None, actions)
    assert t2["per_action"]["Eating"] == pytest.approx((40.0 + 50.0 + e5) / 3)


def test_table_validity_and_errors():
    gt = _poses(2)
    pred = gt + np.array([0.0, 0.0, 5.0])
    valid = np.ones((2, J), bool)
    valid[1] = False  # frame 1 has no evaluated joint: excluded
    pred[1] += 1000.0
    t = evaluation_table(pred, gt, valid, ["A-1", "A-2"])
    assert t["mpjpe"] == pytest.approx(5.0) and t["per_action"]["A"] == pytest.approx(5.0)
    assert t["per_action_frames"]["A"]["absolute"] == 1
    with pytest.raises(ValueError, match="actions"):
        evaluation_table(pred, gt, valid, ["A-1"])
    with pytest.raises(ValueError, match="damaged"):
        evaluation_table(pred, gt, valid, ["A-1", "A-2"], damaged=[True])


# ------------------------------------------------------------------------------ predict + oracles


class Oracle(torch.nn.Module):
    """Returns the known keypoints of the samples in dataset order, plus an offset."""

    def __init__(self, keypoints, offset=(0.0, 0.0, 0.0)):
        super().__init__()
        self.keypoints = torch.as_tensor(keypoints, dtype=torch.float32)
        self.offset = torch.tensor(offset, dtype=torch.float32)
        self.cursor = 0
        self.calls = []

    def forward(
        self, images, proj_matrices, *, pelvis=None, view_mask=None, cube_rotation=None, generator=None
    ):
        # The nets' common signature; like the algebraic net, this oracle ignores the pelvis.
        B = images.shape[0]
        self.calls.append((tuple(images.shape), view_mask.clone()))
        out = self.keypoints[self.cursor : self.cursor + B] + self.offset
        self.cursor += B
        return SimpleNamespace(keypoints_3d=out)


class VolumetricOracle(Oracle):
    """Cube-centred: the pose is placed relative to the pelvis it is given (its own if None)."""

    def forward(
        self, images, proj_matrices, *, pelvis=None, view_mask=None, cube_rotation=None, generator=None
    ):
        out = super().forward(images, proj_matrices, view_mask=view_mask).keypoints_3d
        self.pelvis_args = getattr(self, "pelvis_args", []) + [pelvis]
        if pelvis is not None:
            out = out - out[:, PELVIS : PELVIS + 1] + pelvis[:, None]
        return SimpleNamespace(keypoints_3d=out)


def _gt(dataset):
    return np.stack([dataset[i]["keypoints_3d"].numpy() for i in range(len(dataset))])


def test_predict_with_oracle_gives_zero_and_the_offset(dataset):
    gt = _gt(dataset)
    n = len(dataset)
    assert n >= 3
    pred, gt_out, valid = predict(Oracle(gt), dataset, batch_size=2)
    assert pred.shape == gt_out.shape == (n, J, 3) and valid.shape == (n, J)
    t = evaluation_table(pred, gt_out, valid, dataset.actions, dataset.damaged)
    assert t["mpjpe"] == pytest.approx(0.0, abs=1e-3) and t["mpjpe_relative"] == pytest.approx(0.0, abs=1e-3)
    pred, gt_out, valid = predict(Oracle(gt, offset=(3.0, 4.0, 0.0)), dataset, batch_size=2)
    t = evaluation_table(pred, gt_out, valid, dataset.actions, dataset.damaged)
    assert t["mpjpe"] == pytest.approx(5.0, abs=1e-3)
    assert t["mpjpe_relative"] == pytest.approx(0.0, abs=1e-3)


def test_predict_volumetric_pelvis_source_and_view_subset(dataset):
    gt = _gt(dataset)
    # The oracle's own pose is off by 7 mm; centred on the GT pelvis it becomes exact.
    model = VolumetricOracle(gt, offset=(0.0, 7.0, 0.0))
    pred, g, v = predict(model, dataset, batch_size=3, pelvis="gt")
    assert all(p is not None for p in model.pelvis_args)
    assert evaluation_table(pred, g, v, dataset.actions)["mpjpe"] == pytest.approx(0.0, abs=1e-2)
    model = VolumetricOracle(gt, offset=(0.0, 7.0, 0.0))
    pred, g, v = predict(model, dataset, batch_size=3, pelvis="model")
    assert all(p is None for p in model.pelvis_args)
    assert evaluation_table(pred, g, v, dataset.actions)["mpjpe"] == pytest.approx(7.0, abs=1e-2)
    model = Oracle(gt)
    predict(model, dataset, batch_size=3, view_subset=[2, 0])
    assert all(shape[1] == 2 for shape, _ in model.calls)
    with pytest.raises(ValueError, match="view_subset"):
        predict(Oracle(gt), dataset, view_subset=[0, 9])
    with pytest.raises(ValueError, match="pelvis"):
        predict(Oracle(gt), dataset, pelvis="cube")


def test_evaluate_methods_tables_per_method(dataset):
    gt = _gt(dataset)
    res = evaluate_methods(
        {"exact": Oracle(gt), "off": Oracle(gt, offset=(0.0, 0.0, 2.0))}, dataset, batch_size=2
    )
    assert list(res["methods"]) == ["exact", "off"]
    assert res["methods"]["exact"]["mpjpe"] == pytest.approx(0.0, abs=1e-3)
    assert res["methods"]["off"]["mpjpe"] == pytest.approx(2.0, abs=1e-3)
    assert set(res["methods"]["off"]["per_action"]) == {base_action_name(a) for a in dataset.actions}
    assert sum(f["relative"] for f in res["methods"]["off"]["per_action_frames"].values()) == len(dataset)
    with pytest.raises(ValueError, match="methods"):
        evaluate_methods({}, dataset)


def test_camera_sweep_counts_and_subsets(dataset):
    gt = _gt(dataset)
    V = len(dataset.camera_names)
    assert V == 4
    sweep = camera_sweep(
        Oracle(np.concatenate([gt] * 40)), dataset, subsets_per_count=3, seed=1, batch_size=4
    )
    assert sorted(sweep) == list(range(1, V + 1))
    for k, r in sweep.items():
        assert len(r["subsets"]) == min(3, comb(V, k))
        assert all(len(s) == k for s in r["subsets"])
        assert len({tuple(s) for s in r["subsets"]}) == len(r["subsets"])
        assert r["mpjpe_relative_mean"] == pytest.approx(0.0, abs=1e-3) and r["mpjpe_std"] >= 0
        assert r["failed_joints"] == 0
    with pytest.raises(ValueError, match="views"):
        camera_sweep(Oracle(gt), dataset, views=[0])


class TwoViewOracle(Oracle):
    """Like a DLT: NaN for samples with fewer than two views."""

    def forward(
        self, images, proj_matrices, *, pelvis=None, view_mask=None, cube_rotation=None, generator=None
    ):
        out = super().forward(images, proj_matrices, view_mask=view_mask).keypoints_3d.clone()
        out[view_mask.sum(dim=1) < 2] = float("nan")
        return SimpleNamespace(keypoints_3d=out)


def test_camera_sweep_reports_failures_as_nan_and_counts(dataset):
    gt = _gt(dataset)
    n = len(dataset)
    sweep = camera_sweep(TwoViewOracle(np.concatenate([gt] * 10)), dataset, views=[1, 2], subsets_per_count=2)
    assert np.isnan(sweep[1]["mpjpe_relative_mean"]) and np.isnan(sweep[1]["mpjpe_mean"])
    assert sweep[1]["failed_joints"] == 2 * n * J
    assert sweep[2]["failed_joints"] == 0 and sweep[2]["mpjpe_mean"] == pytest.approx(0.0, abs=1e-3)


# -------------------------------------------------------------------------------- writers, CLI


def _results():
    gt = _poses(3)
    t = evaluation_table(gt + 1.0, gt, None, ["A-1", "B-1", "B-2"])
    return {
        "methods": {"m": t},
        "camera_sweep": {
            "m": {
                1: {
                    "mpjpe_mean": 1.0,
                    "mpjpe_std": 0.0,
                    "mpjpe_relative_mean": 0.5,
                    "mpjpe_relative_std": 0.1,
                    "subsets": [[0]],
                    "mpjpe": [1.0],
                    "mpjpe_relative": [0.5],
                }
            }
        },
    }


def test_writers_and_overwrite_refusal(tmp_path):
    res = _results()
    for writer, name in (
        (write_markdown, "r.md"),
        (write_json, "r.json"),
        (plot_per_joint, "j.png"),
        (plot_camera_sweep, "s.png"),
    ):
        path = writer(res, tmp_path / name)
        assert path.stat().st_size > 0
        with pytest.raises(FileExistsError, match="overwrite"):
            writer(res, tmp_path / name)
        writer(res, tmp_path / name, overwrite=True)
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["methods"]["m"]["per_action"]["B"] == pytest.approx(np.sqrt(3))
    assert (tmp_path / "j.png").read_bytes()[:4] == b"\x89PNG"
    assert "| m |" in (tmp_path / "r.md").read_text()
    with pytest.raises(ValueError, match="methods"):
        write_json({}, tmp_path / "x.json")


def test_parse_method():
    assert parse_method("ransac=live_ransac:runs/a/weights.pth") == (
        "ransac",
        "live_ransac",
        "runs/a/weights.pth",
    )
    assert parse_method("a=tiny_alg") == ("a", "tiny_alg", None)
    with pytest.raises(ValueError):
        parse_method("tiny_alg")


def test_cli_end_to_end(root, tmp_path):
    out = tmp_path / "eval"
    argv = [
        "--data",
        str(root),
        "--method",
        "alg=tiny_alg",
        "--method",
        "vol=tiny_vol_softmax",
        "--every-nth",
        "1",
        "--sweep",
        "--subsets-per-count",
        "1",
        "--out",
        str(out),
        "--device",
        "cpu",
    ]
    assert main(argv) == 0
    for f in ("results.md", "results.json", "camera_sweep.png", "per_joint.png"):
        assert (out / f).is_file()
    data = json.loads((out / "results.json").read_text())
    assert set(data["methods"]) == {"alg", "vol"}
    assert set(data["camera_sweep"]["alg"]) == {"1", "2", "3", "4"}
    assert "alg" in (out / "results.md").read_text()
    before = (out / "results.json").read_text()
    assert main(argv) == 1  # refuses to overwrite
    assert (out / "results.json").read_text() == before
