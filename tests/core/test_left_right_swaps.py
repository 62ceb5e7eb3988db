"""fix_left_right_swaps: a view that reads the person mirrored is found by the other views."""

import numpy as np
import torch

from lt_core.camera import Camera
from lt_core.geometry import fix_left_right_swaps
from lt_core.skeleton import JOINT_NAMES, MIRROR, side_of


def _skeleton() -> np.ndarray:
    """(17, 3) metres: a person at the origin facing +y, z up, left side at -x (their left)."""
    heights = {"ankle": 0.08, "knee": 0.5, "hip": 0.95, "pelvis": 0.95, "spine": 1.2, "thorax": 1.45,
               "head_top": 1.75, "nose": 1.6, "shoulder": 1.45, "elbow": 1.2, "wrist": 1.0}  # fmt: skip
    widths = {"ankle": 0.12, "knee": 0.11, "hip": 0.1, "shoulder": 0.2, "elbow": 0.3, "wrist": 0.35}
    points = np.zeros((len(JOINT_NAMES), 3))
    for j, name in enumerate(JOINT_NAMES):
        part = name.split("_", 1)[-1] if side_of(j) != "centre" else name
        sign = {"left": -1.0, "right": 1.0, "centre": 0.0}[side_of(j)]
        points[j] = (sign * widths.get(part, 0.0), 0.1 if part == "wrist" else 0.0, heights[part])
    return points


def _cameras(num: int) -> list[Camera]:
    cams = []
    for i in range(num):
        a = 2 * np.pi * i / num + 0.4
        centre = np.array([4.0 * np.cos(a), 4.0 * np.sin(a), 1.4])
        z = -centre / np.linalg.norm(centre)
        z[2] = 0.0
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        R = np.stack([x, np.cross(z, x), z])
        cams.append(Camera(name=f"c{i}", K=[[900.0, 0, 500], [0, 900.0, 500], [0, 0, 1]], R=R, t=-R @ centre,
                           width=1000, height=1000, unit="m"))  # fmt: skip
    return cams


def _views(cams, skeleton, swap=(), noise=1.0, seed=0):
    rng = np.random.default_rng(seed)
    uv = np.stack([c.project(skeleton, distort=False) for c in cams]) + rng.normal(
        scale=noise, size=(len(cams), 17, 2)
    )
    for v in swap:
        uv[v] = uv[v][list(MIRROR)]
    proj = np.stack([c.projection_matrix for c in cams])
    return (
        torch.tensor(uv[None]),
        torch.full((1, len(cams), 17), 0.9, dtype=torch.float64),
        torch.tensor(proj[None]),
    )


def test_a_mirrored_view_is_mirrored_back():
    cams, skeleton = _cameras(4), _skeleton()
    truth = _views(cams, skeleton)[0]
    points, conf, proj = _views(cams, skeleton, swap=(2,))
    fixed, fixed_conf, swapped = fix_left_right_swaps(points, conf, proj, MIRROR)
    assert swapped.tolist() == [[False, False, True, False]]
    np.testing.assert_allclose(fixed.numpy(), truth.numpy())
    assert torch.equal(fixed_conf, conf)  # equal confidences mirror onto themselves
    # Nothing to fix: nothing changes.
    same, _, none = fix_left_right_swaps(truth, conf, proj, MIRROR)
    assert not none.any() and torch.equal(same, truth)


def test_masked_views_and_too_few_views_change_nothing():
    cams, skeleton = _cameras(4), _skeleton()
    points, conf, proj = _views(cams, skeleton, swap=(1,))
    # With view 1 masked out it is never judged (nor used to judge the others).
    mask = torch.tensor([[True, False, True, True]])
    fixed, _, swapped = fix_left_right_swaps(points, conf, proj, MIRROR, mask)
    assert not swapped.any() and torch.equal(fixed, points)
    # Two views cannot tell which of them is mirrored.
    two = _views(cams[:2], skeleton, swap=(1,))
    assert not fix_left_right_swaps(*two[:2], two[2], MIRROR)[2].any()
    # Low-confidence joints are no evidence: with all of view 1's joints unsure it stays as it is.
    conf_low = conf.clone()
    conf_low[0, 1] = 0.05
    assert not fix_left_right_swaps(points, conf_low, proj, MIRROR)[2].any()


def test_two_mirrored_views_of_five_are_both_found_and_no_other():
    cams, skeleton = _cameras(5), _skeleton()
    truth = _views(cams, skeleton, noise=2.0)[0]
    points, conf, proj = _views(cams, skeleton, swap=(0, 3), noise=2.0)
    fixed, _, swapped = fix_left_right_swaps(points, conf, proj, MIRROR)
    assert swapped.tolist() == [[True, False, False, True, False]]
    np.testing.assert_allclose(fixed.numpy(), truth.numpy())


def test_the_previous_skeleton_judges_mirrored_views_even_with_two():
    cams, skeleton = _cameras(4), _skeleton()
    truth = _views(cams[:2], skeleton)[0]
    points, conf, proj = _views(cams[:2], skeleton, swap=(1,))
    # The person moved 3 cm since the previous frame, whose left wrist is unknown.
    prior = torch.tensor(skeleton + 0.03)[None]
    prior[0, JOINT_NAMES.index("left_wrist")] = float("nan")
    fixed, _, swapped = fix_left_right_swaps(points, conf, proj, MIRROR, prior_points=prior)
    assert swapped.tolist() == [[False, True]]  # two views alone could not tell (test above)
    np.testing.assert_allclose(fixed.numpy(), truth.numpy())
    # A prior that agrees with the views as read changes nothing.
    assert not fix_left_right_swaps(truth, conf, proj, MIRROR, prior_points=prior)[2].any()
    # With four views, the prior and the leave-one-out rounds together find both mirrored views.
    points4, conf4, proj4 = _views(cams, skeleton, swap=(0, 2))
    prior4 = torch.tensor(skeleton)[None]
    _, _, swapped4 = fix_left_right_swaps(points4, conf4, proj4, MIRROR, prior_points=prior4)
    assert swapped4.tolist() == [[True, False, True, False]]
    # An unknown prior (all NaN) is no evidence: the views decide alone.
    unknown = torch.full_like(prior4, float("nan"))
    one, c1, p1 = _views(cams, skeleton, swap=(3,))
    assert fix_left_right_swaps(one, c1, p1, MIRROR, prior_points=unknown)[2].tolist() == [
        [False, False, False, True]
    ]
