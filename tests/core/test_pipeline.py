"""The inference pipeline through its real path: boxes, crops, cameras, model call, mapping back,
confidence, tracking, missing and bad views.

An *oracle* model stands in for trained weights where exact answers are needed: it checks that each
patch it receives shows the pelvis dot where the patch's projection matrix puts the pelvis (so the
crop, undistortion and normalisation agree with the cameras), then reports the true 2D joints of
those projection matrices and triangulates them with the real DLT. Real (tiny, random) networks run
through the same pipeline for shapes, states and precisions.
"""

import contextlib
from pathlib import Path

import numpy as np
import pytest
import torch

from lt_core.camera import load_h36m_camera_parameters
from lt_core.datasets import MOTIONS, load_cmu_motion
from lt_core.geometry import project_points, triangulate_dlt
from lt_core.models import TriangulationOutput, get_config
from lt_core.pipeline import PipelineConfig, PosePipeline, boxes_from_3d
from lt_core.precision import cpu_has_bf16, resolve_precision
from lt_core.skeleton import PELVIS

CAMERAS = ("54138969", "55011271", "58860488", "60457274")
CONFIG_DIR = Path(__file__).resolve().parents[2] / "config" / "pipeline"


class OracleModel(torch.nn.Module):
    """Knows the true 3D joints; verifies the images it is given; answers exactly."""

    def __init__(self, joints_3d, config, check_images=True):
        super().__init__()
        self.joints = torch.as_tensor(joints_3d, dtype=torch.float64)
        self.config = config
        self.check_images = check_images
        self.calls = []
        self.corrupt_view = None

    def forward(self, images, proj, *, pelvis=None, view_mask=None, cube_rotation=None, generator=None):
        b, v = images.shape[:2]
        self.calls.append(dict(views=v, pelvis=None if pelvis is None else pelvis.clone()))
        proj64 = proj.double()
        uv = project_points(proj64[:, :, None], self.joints[None, None])  # (B, V, J, 2)
        if self.check_images:
            # Undo the normalisation and find the pelvis dot (the only bright blob).
            mean = torch.tensor(self.config.input_mean).view(1, 1, 3, 1, 1)
            std = torch.tensor(self.config.input_std).view(1, 1, 3, 1, 1)
            img = (images * std + mean)[..., 0, :, :]  # (B, V, H, W), channel 0
            h, w = img.shape[-2:]
            weights = torch.where(img > 0.2, img, torch.zeros_like(img))
            ys, xs = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
            total = weights.sum((-1, -2))
            found = torch.stack(
                [(weights * xs).sum((-1, -2)) / total, (weights * ys).sum((-1, -2)) / total], -1
            )
            self.pelvis_offsets = (found.double() - uv[:, :, PELVIS]).norm(dim=-1)
        if self.corrupt_view is not None:
            uv = uv.clone()
            uv[:, self.corrupt_view] += 3.0
        tri = triangulate_dlt(uv.permute(0, 2, 1, 3), proj64[:, None])
        return TriangulationOutput(
            keypoints_3d=tri.points.float(),
            keypoints_2d=uv.float(),
            heatmaps=torch.zeros(b, v, 1, 1, 1),
            confidences=torch.ones(b, v, uv.shape[2]),
            valid=tri.valid,
        )


@pytest.fixture(scope="module")
def cameras():
    cams = load_h36m_camera_parameters()["S9"]
    return [cams[n] for n in CAMERAS]


@pytest.fixture(scope="module")
def poses():
    clip = load_cmu_motion(MOTIONS["test"], rate_hz=50.0, unit="mm")
    return clip.joints[::50][:4].astype(np.float64)  # a few well separated frames


def render(cameras, joints, radius=6.0):
    """Black raw (distorted) images with a bright Gaussian dot at the pelvis."""
    images = []
    for cam in cameras:
        u, v = cam.project(joints[PELVIS][None])[0]
        yy, xx = np.mgrid[0 : cam.height, 0 : cam.width]
        dot = 255.0 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * radius**2))
        images.append(np.repeat(dot[:, :, None], 3, axis=2).astype(np.uint8))
    return images


def make_pipeline(joints, preset="tiny_alg", **settings):
    cfg = PipelineConfig(model=preset, **settings)
    oracle = OracleModel(joints, get_config(preset))
    return PosePipeline(cfg, model=oracle), oracle


def test_coarse_then_tracking_recovers_the_pose(cameras, poses):
    pipe, oracle = make_pipeline(poses[0], box_margin=1.3)
    result = pipe.process(render(cameras, poses[0]), cameras)
    assert result.people[0].box_source == "coarse"
    assert len(oracle.calls) == 2  # the whole-frame pass, then the crops
    assert result.people[0].valid.all() and result.is_valid and result.people[0].num_views_used == 4
    np.testing.assert_allclose(result.people[0].keypoints_3d, poses[0], atol=0.05)  # mm
    # Per-view 2D joints come back in raw (distorted) image pixels.
    for k, cam in enumerate(cameras):
        np.testing.assert_allclose(result.people[0].keypoints_2d[k], cam.project(poses[0]), atol=0.05)
    assert np.all(result.people[0].confidences > 0.99)
    assert np.all(result.people[0].reprojection_errors < 0.05)
    # The patches showed the pelvis where their cameras project it (crop/undistort/normalise).
    assert float(oracle.pelvis_offsets.max()) < 1.0
    # Boxes contain every joint of their view (pinhole plane).
    for k, cam in enumerate(cameras):
        uv = cam.project(poses[0], distort=False)
        box = result.people[0].boxes[k]
        assert np.all((uv >= box[:2]) & (uv <= box[2:]))
    assert pipe.tracking

    # Next frame: boxes from the previous 3D result, one model call.
    oracle.joints = torch.as_tensor(poses[1])
    result2 = pipe.process(render(cameras, poses[1]), cameras)
    assert result2.people[0].box_source == "tracking" and len(oracle.calls) == 3
    np.testing.assert_allclose(result2.people[0].keypoints_3d, poses[1], atol=0.05)
    assert {"crop", "model", "post", "total"} <= set(result2.timings_ms)


def test_given_boxes_and_published_convention(cameras, poses):
    joints = poses[2]
    pipe, oracle = make_pipeline(joints, preset="tiny_alg", model_overrides={"pixel_convention": "published"})
    boxes = list(boxes_from_3d(joints, cameras, 1.25, 32.0))
    result = pipe.process(render(cameras, joints), cameras, boxes=boxes)
    assert result.people[0].box_source == "given" and len(oracle.calls) == 1
    np.testing.assert_allclose(result.people[0].keypoints_3d, joints, atol=0.05)
    assert float(oracle.pelvis_offsets.max()) < 1.5  # published K differs by < 0.5 px from exact


def test_given_boxes_are_squared_like_the_training_crops(cameras, poses):
    """A detector's tall box is squared about its centre (the networks never saw squeezed people);
    unusable boxes mean no person in that view, not an exception."""
    joints = poses[1]
    pipe, oracle = make_pipeline(joints, preset="tiny_alg")
    square = boxes_from_3d(joints, cameras, 1.25, 32.0)
    tall = square.copy()
    centre_x, width = square[:, [0, 2]].mean(1), square[:, 2] - square[:, 0]
    tall[:, 0], tall[:, 2] = centre_x - width / 4, centre_x + width / 4  # half as wide as high
    result = pipe.process(render(cameras, joints), cameras, boxes=list(tall))
    side = np.maximum(tall[:, 2] - tall[:, 0], tall[:, 3] - tall[:, 1])
    np.testing.assert_allclose(result.people[0].boxes[:, 2] - result.people[0].boxes[:, 0], side)
    np.testing.assert_allclose(result.people[0].boxes[:, 3] - result.people[0].boxes[:, 1], side)
    np.testing.assert_allclose(result.people[0].boxes[:, [0, 2]].mean(1), tall[:, [0, 2]].mean(1))
    np.testing.assert_allclose(result.people[0].keypoints_3d, joints, atol=0.05)
    bad = [square[0], (np.nan, 0, 10, 10), (50, 50, 40, 60), None]
    result = pipe.process(render(cameras, joints), cameras, boxes=bad)
    assert result.view_status == ["ok", "no_person", "no_person", "no_person"]


def test_missing_and_bad_views(cameras, poses):
    joints = poses[0]
    pipe, _ = make_pipeline(joints, track=False)
    images = render(cameras, joints)
    images[1] = None
    images[2] = images[2][:-40]  # size does not match its camera: a calibration problem
    result = pipe.process(images, cameras)
    assert result.view_status == ["ok", "missing", "bad_calibration", "ok"]
    assert result.view_used.tolist() == [True, False, False, True]
    assert np.isnan(result.people[0].keypoints_2d[1]).all() and np.isnan(
        result.people[0].reprojection_errors[2]
    )
    np.testing.assert_allclose(result.people[0].keypoints_3d, joints, atol=0.05)

    pipe3, _ = make_pipeline(joints, track=False, min_views=3)
    result3 = pipe3.process(images, cameras)
    assert not result3.is_valid and "usable view" in result3.reason
    assert result3.people == ()  # nobody: an empty list, the reason says why

    float_images = [img.astype(np.float32) if img is not None else None for img in render(cameras, joints)]
    result4 = pipe.process(float_images, cameras)
    assert result4.view_status == ["bad_image"] * 4 and not result4.is_valid


def test_disagreeing_view_lowers_confidence(cameras, poses):
    joints = poses[0]
    pipe, oracle = make_pipeline(joints, track=False)
    boxes = list(boxes_from_3d(joints, cameras, 1.25, 32.0))
    oracle.corrupt_view = 3
    result = pipe.process(render(cameras, joints), cameras, boxes=boxes)
    # Three views agree, one is off by a few patch pixels: agreement falls below 1 for every joint.
    assert result.people[0].confidences.max() < 0.9 and result.people[0].confidences.min() > 0.0
    assert result.people[0].reprojection_errors[3] > result.people[0].reprojection_errors[:3].max()


def test_lost_person_resets_tracking(cameras, poses):
    joints = poses[0]
    pipe, oracle = make_pipeline(joints)
    pipe.process(render(cameras, joints), cameras)
    assert pipe.tracking
    # The person disappears: the oracle sees nothing sensible (points behind every camera).
    oracle.joints = torch.full_like(oracle.joints, np.nan)
    oracle.check_images = False
    result = pipe.process(render(cameras, joints), cameras)
    assert not result.is_valid and not pipe.tracking
    assert result.reason


def test_volumetric_takes_cube_centre_from_tracking(cameras, poses):
    joints = poses[0]
    pipe, oracle = make_pipeline(joints, preset="tiny_vol_softmax")
    pipe.process(render(cameras, joints), cameras)
    assert oracle.calls[-1]["pelvis"] is None  # not tracking yet: the model finds the pelvis
    pipe.process(render(cameras, joints), cameras)
    np.testing.assert_allclose(oracle.calls[-1]["pelvis"][0].numpy(), joints[PELVIS], atol=0.1)
    pipe.reset()
    assert not pipe.tracking


@pytest.mark.parametrize("preset", ["tiny_alg", "tiny_vol_softmax", "tiny_ransac"])
@pytest.mark.parametrize("precision", ["auto", "fp32", "bf16"])
def test_real_networks_run_through_the_pipeline(cameras, poses, preset, precision):
    # Forced bf16 runs even where it is emulated (slowly, so with a warning).
    emulated = precision == "bf16" and not cpu_has_bf16()
    with pytest.warns(RuntimeWarning, match="emulated") if emulated else contextlib.nullcontext():
        pipe = PosePipeline(PipelineConfig(model=preset, precision=precision, track=False))
    assert pipe.precision == resolve_precision(precision, "cpu")
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (c.height, c.width, 3), dtype=np.uint8) for c in cameras]
    result = pipe.process(images, cameras, boxes=[(300, 200, 700, 600)] * 4)
    assert result.people[0].keypoints_3d.shape == (17, 3) and result.people[0].keypoints_2d.shape == (
        4,
        17,
        2,
    )
    assert result.method == get_config(preset).method and result.unit == "mm"
    assert result.view_used.all()
    assert np.all((result.people[0].confidences >= 0) & (result.people[0].confidences <= 1))
    assert np.isnan(result.people[0].keypoints_3d[~result.people[0].valid]).all()
    assert result.timings_ms["model"] > 0


def test_grey_images_are_accepted(cameras, poses):
    joints = poses[0]
    pipe, _ = make_pipeline(joints, track=False)
    grey = [img[:, :, 0].copy() for img in render(cameras, joints)]
    result = pipe.process(grey, cameras)
    assert result.view_status == ["ok"] * 4
    np.testing.assert_allclose(result.people[0].keypoints_3d, joints, atol=0.05)


def test_input_errors(cameras):
    pipe = PosePipeline(PipelineConfig(model="tiny_alg"))
    with pytest.raises(ValueError, match="cameras"):
        pipe.process([None, None], cameras)
    with pytest.raises(ValueError, match="units"):
        pipe.process([None, None], [cameras[0], cameras[1].with_unit("m")])


@pytest.mark.parametrize("path", sorted(CONFIG_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_pipeline_configs_are_valid(path):
    cfg = PipelineConfig.from_yaml(path)
    assert get_config(cfg.model).name == cfg.model


def test_config_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown pipeline setting"):
        PipelineConfig.from_mapping({"modle": "live_alg"})
    with pytest.raises(ValueError, match="precision"):
        PipelineConfig.from_mapping({"precision": "fp8"})
    with pytest.raises(ValueError):
        PipelineConfig.from_mapping({"model": "no_such_preset"})
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: [unclosed\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        PipelineConfig.from_yaml(bad)
    with pytest.raises(FileNotFoundError):
        PipelineConfig.from_yaml(tmp_path / "missing.yaml")
