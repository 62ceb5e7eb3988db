"""No absurd skeleton marked valid (issue 11): the installed node in its own process, real DDS,
this test process publishing the cameras (test_node's harness) and listening to the outputs.

The fuzzer's case, reproduced: a rendered frame of the held-out motion in the Human3.6M rig, the
shipped renderer-trained ``live_alg``, two cameras sending an unusable encoding and the two that
face each other valid, tracking (re)starting from nothing. Without the plausibility rules the core
triangulates an elbow ~130 m from the rig and calls it valid (checked here first, in this process,
so the test cannot pass without exercising the case). Through the node that skeleton is rejected
(counted by reason, warned, not published: the set's ``~/people`` comes without anybody); once the
other cameras are back, skeletons are published again. Whatever is published is finite, in range
and near the person.

Timeouts are upper bounds for failure only.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import Image

from learnable_triangulation.conversions import stamp_to_ns
from lt_core.camera import cameras_from_h36m_labels
from lt_core.datasets import h36m_format as fmt
from lt_core.models.weights import DEFAULT_WEIGHTS_DIR
from lt_core.pipeline import PipelineConfig, PosePipeline
from lt_core.synth.generate import generate_dataset

from .test_node import (
    OK,
    START_TIMEOUT,
    assert_alive,
    base_params,
    camera_states,
    start_node,
    values,
)

pytestmark = pytest.mark.skipif(
    not (DEFAULT_WEIGHTS_DIR / "live_alg.pth").is_file(), reason="needs the shipped live_alg weights"
)

# Seed 12, one frame, no occluders: the shipped live_alg on Human3.6M cameras 2 and 3 (indices 1
# and 2, facing each other) puts the left elbow 128 m away (found by a search over seeds).
SEED = 12
VALID_VIEWS = (1, 2)
FAR_MM = 20_000.0
NEAR_TRUTH_MM = 1_500.0  # a valid joint this close to its ground truth at most (the worst seen: 0.7 m)
MAX_REPROJECTION_PX = 1e4


def _far_frame(root: Path):
    """Cameras (mm), RGB images and the ground-truth joints (mm) of the rendered frame."""
    generate_dataset(
        root, motion="01_03", frames=1, every_nth=2, rig="h36m", seed=SEED, occluder_prob=0.0, progress=False
    )
    labels = fmt.load_labels(root / fmt.LABELS_FILENAME)
    subject, action = labels["subject_names"][0], labels["action_names"][0]
    names = list(labels["camera_names"])
    cams = cameras_from_h36m_labels(labels)[subject]
    row = labels["table"][0]
    images = [
        cv2.cvtColor(
            cv2.imread(str(fmt.image_path(root, subject, action, c, int(row["frame_idx"])))),
            cv2.COLOR_BGR2RGB,
        )
        for c in names
    ]
    return [cams[c] for c in names], images, row["keypoints"].reshape(-1, 3).astype(np.float64)


def _two_views(images):
    return [img if i in VALID_VIEWS else None for i, img in enumerate(images)]


def test_two_view_far_away_joint_is_never_published_valid(tmp_path, spawn_ros_process, harness_factory):
    cams_mm, images, truth_mm = _far_frame(tmp_path / "frame")
    # The case exists: the rules off, a joint tens of metres away is "valid".
    unchecked = PosePipeline(
        PipelineConfig(model="live_alg", weights="shipped", precision="fp32", plausibility=False)
    )
    person = unchecked.process(_two_views(images), cams_mm).primary
    assert person is not None
    distance = np.linalg.norm(person.keypoints_3d, axis=-1)
    assert np.any(person.valid & (distance > FAR_MM)), np.round(distance[person.valid])

    # ROS names (a topic token cannot start with a digit, as the Human3.6M serial numbers do).
    cams = [c.with_unit("m").replace(name=f"cam{i}") for i, c in enumerate(cams_mm)]
    names = [c.name for c in cams]
    params = base_params(
        tmp_path, cams, model="live_alg", weights="shipped", precision="fp32", pipeline_config=""
    )
    proc = start_node(spawn_ros_process, tmp_path, params)
    h = harness_factory(cams, rate_hz=5.0)
    for i, name in enumerate(names):
        h.images[name] = images[i]
        if i not in VALID_VIEWS:
            # An encoding the node cannot decode: the camera is bad_image, the other two go on.
            h.make_image[name] = lambda header: Image(
                header=header, width=8, height=8, encoding="16UC1", step=16, data=bytes(128)
            )

    def processed(n):
        return lambda st: int(values(st).get("sets_processed", "0")) >= n

    # 1. Two views, no tracking yet: the far joint and its company fail the rules; this frame's
    # skeleton is rejected as a whole (counted, warned, not published) every time; ~/people still
    # goes out for each set, without anybody.
    pipe = h.wait_status("pipeline", processed(6), timeout=START_TIMEOUT)
    v = values(pipe)
    assert sum(int(n) for k, n in v.items() if k.startswith("joints_rejected_")) >= 1, v
    assert int(v["skeletons_rejected"]) >= 1 and int(v["frame_errors"]) == 0, v
    assert pipe.level == DiagnosticStatus.WARN, pipe.message
    assert "implausible skeletons rejected" in pipe.message, pipe.message
    assert int(v["outputs_published"]) + int(v["skeletons_rejected"]) <= int(v["sets_processed"]), v
    _check_published(h.snapshot(h.skeletons), truth_mm / 1000.0)
    assert "skeleton rejected as implausible" in proc.read_output()
    assert h.wait_for(lambda: h.count(h.people) >= 1, timeout=START_TIMEOUT)
    skeleton_stamps = {stamp_to_ns(s.header.stamp) for s in h.snapshot(h.skeletons)}
    rejected_sets = [m for m in h.snapshot(h.people) if stamp_to_ns(m.header.stamp) not in skeleton_stamps]
    assert rejected_sets and all(list(m.people) == [] for m in rejected_sets)

    # 2. The other two cameras come back: plausible skeletons are published again, near the person.
    for name in names:
        h.make_image[name] = h._default_image(name)
    n = h.count(h.skeletons)
    everyone = {name: OK for name in names}
    h.wait_outputs(3, after=n, pred=lambda s: camera_states(s) == everyone and any(s.valid))
    assert _check_published(h.snapshot(h.skeletons), truth_mm / 1000.0) > 0
    # ... and, once its track is born, the person on ~/people, as plausible.
    assert h.wait_for(lambda: any(m.people for m in h.snapshot(h.people)), timeout=START_TIMEOUT)
    people = [p.skeleton for m in h.snapshot(h.people) for p in m.people]
    assert _check_published(people, truth_mm / 1000.0) > 0
    assert "Traceback" not in proc.read_output()
    assert_alive(proc)


def _check_published(skeletons, truth_m: np.ndarray) -> int:
    """Every published figure finite and in range, every valid joint near its ground truth
    (metres), invalid joints NaN; returns the number of valid joints."""
    valid_joints = 0
    for s in skeletons:
        for p, ok, t in zip(s.positions, s.valid, truth_m):
            xyz = np.array([p.x, p.y, p.z])
            if ok:
                valid_joints += 1
                assert np.all(np.isfinite(xyz)) and np.linalg.norm(xyz - t) * 1000.0 < NEAR_TRUTH_MM, (xyz, t)
            else:
                assert np.all(np.isnan(xyz))
        assert all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in s.confidences)
        for c in s.cameras:
            e = c.mean_reprojection_error
            if c.used and any(s.valid):
                assert 0.0 <= e < MAX_REPROJECTION_PX, (c.name, e)
            else:
                assert math.isnan(e), (c.name, e)
    return valid_joints
