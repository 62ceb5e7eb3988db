"""select_subject: choosing one subject among several people across views (synthetic people)."""

from __future__ import annotations

import numpy as np
import pytest

from lt_core.camera import Camera
from lt_core.geometry import select_subject

J = 17


def _look_at(centre, target=(0.0, 0.0, 1.0)):
    """World-to-camera R, t of a camera at ``centre`` looking at ``target`` (z-up world)."""
    centre, target = np.asarray(centre, float), np.asarray(target, float)
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ centre


def _rig(num=4, radius=4.0):
    cams = []
    for i in range(num):
        a = 2 * np.pi * i / num + 0.3
        R, t = _look_at([radius * np.cos(a), radius * np.sin(a), 1.5])
        cams.append(
            Camera(
                name=f"c{i}",
                K=[[1000.0, 0, 500], [0, 1000.0, 500], [0, 0, 1]],
                R=R,
                t=t,
                dist=[-0.05, 0.02, 0.001, 0.0, 0.0],
                width=1000,
                height=1000,
                unit="m",
            )
        )
    return cams


def _person(offset, seed):
    """A 17-joint stick person (1.7 m tall) standing at ``offset`` (x, y)."""
    rng = np.random.default_rng(seed)
    base = np.stack(
        [
            np.r_[0.15, 0.05, 0.10] * 0 + [0.1 * ((j % 3) - 1), 0.05 * ((j % 2) - 0.5), 1.7 * j / (J - 1)]
            for j in range(J)
        ]
    )
    return base + np.r_[offset, 0.0] + rng.normal(scale=0.02, size=(J, 3))


def _observe(cams, people, noise=1.0, seed=0):
    """Per view, the (P, J, 2) projections of ``people[v]`` (a list per view of 3D persons) with
    pixel noise, and confidences."""
    rng = np.random.default_rng(seed)
    pts, conf = [], []
    for cam, persons in zip(cams, people, strict=True):
        uv = np.stack([cam.project(p) for p in persons]) if persons else np.zeros((0, J, 2))
        uv = uv + rng.normal(scale=noise, size=uv.shape)
        pts.append(uv)
        conf.append(np.full(uv.shape[:2], 0.9))
    return pts, conf


CAMS = _rig()
A = _person((0.0, 0.0), 1)
B = _person((0.9, -0.6), 2)  # a second person close by
BYSTANDER = _person((-2.2, 1.5), 3)


def _err(points, truth):
    return np.linalg.norm(points - truth, axis=-1).max()


def test_single_person_all_views():
    pts, conf = _observe(CAMS, [[A]] * 4)
    sel = select_subject(pts, conf, CAMS)
    assert sel.found and sel.indices.tolist() == [0, 0, 0, 0]
    assert _err(sel.points_3d, A) < 0.01  # 1 px noise at 4 m: millimetres
    assert sel.reprojection_errors.shape == (4, J) and np.nanmedian(sel.reprojection_errors) < 3


def test_two_people_swapped_order_are_never_mixed():
    # A first in views 0 and 2, B first in views 1 and 3.
    order = [[A, B], [B, A], [A, B], [B, A]]
    pts, conf = _observe(CAMS, order)
    sel = select_subject(pts, conf, CAMS)
    assert sel.found and sel.num_views == 4
    chosen = [order[v][sel.indices[v]] for v in range(4)]
    assert all(c is chosen[0] for c in chosen)  # one person in every view
    assert min(_err(sel.points_3d, A), _err(sel.points_3d, B)) < 0.01
    # With the previous frame's skeleton, the tracked person is kept, whichever it is.
    for person in (A, B):
        tracked = select_subject(pts, conf, CAMS, previous_3d=person + 0.03)
        assert tracked.tracked
        assert [order[v][tracked.indices[v]] is person for v in range(4)] == [True] * 4
        assert _err(tracked.points_3d, person) < 0.01


@pytest.mark.parametrize("bystander_views", [(0,), (0, 1)])
def test_bystander_in_one_or_two_views_is_ignored(bystander_views):
    alone, alone_conf = _observe(CAMS, [[A]] * 4)
    extra, extra_conf = _observe(CAMS, [[BYSTANDER]] * 4, seed=1)
    # The same observations of the subject, with the bystander put first where it is seen.
    pts = [np.concatenate([extra[v], alone[v]]) if v in bystander_views else alone[v] for v in range(4)]
    conf = [
        np.concatenate([extra_conf[v], alone_conf[v]]) if v in bystander_views else alone_conf[v]
        for v in range(4)
    ]
    sel = select_subject(pts, conf, CAMS)
    ref = select_subject(alone, alone_conf, CAMS)
    assert sel.indices.tolist() == [1 if v in bystander_views else 0 for v in range(4)]
    # The bystander does not move the subject's joints at all.
    np.testing.assert_allclose(sel.points_3d, ref.points_3d, atol=1e-9)


def test_missing_view_and_a_view_with_only_the_bystander():
    people = [[A], [], [BYSTANDER], [A]]  # view 1: nobody; view 2: the subject is hidden
    people[3] = [A]
    people.append([A])
    cams = CAMS + [_rig(5, 5.0)[2]]
    pts, conf = _observe(cams, people)
    sel = select_subject(pts, conf, cams)
    assert sel.indices.tolist() == [0, -1, -1, 0, 0]
    assert _err(sel.points_3d, A) < 0.02
    assert np.isnan(sel.reprojection_errors[[1, 2]]).all() and np.isnan(sel.view_errors[[1, 2]]).all()


def test_low_confidence_joints_are_dropped_not_triangulated():
    pts, conf = _observe(CAMS, [[A]] * 4)
    for v in range(3):
        conf[v][0, 5] = 0.05  # joint 5 seen confidently in one view only
        pts[v][0, 5] += 300  # and badly placed where it is not confident
    sel = select_subject(pts, conf, CAMS)
    assert sel.found and not sel.valid[5] and np.isnan(sel.points_3d[5]).all()
    assert _err(np.delete(sel.points_3d, 5, 0), np.delete(A, 5, 0)) < 0.01


def test_one_view_only_is_not_enough():
    pts, conf = _observe(CAMS, [[A], [], [], [BYSTANDER]])
    sel = select_subject(pts, conf, CAMS)
    assert not sel.found and sel.indices.tolist() == [-1] * 4 and np.isnan(sel.points_3d).all()
    empty = select_subject([np.zeros((0, J, 2))] * 4, [np.zeros((0, J))] * 4, CAMS)
    assert not empty.found


def test_a_person_who_vanishes_is_not_replaced_by_the_other_when_tracking():
    # Frame 1: A and B everywhere; frame 2: A only in one view, B in all: tracking A fails
    # cleanly (A has no two views), so the best-supported person, B, is taken, untracked.
    pts, conf = _observe(CAMS, [[A, B], [B], [B], [B]])
    sel = select_subject(pts, conf, CAMS, previous_3d=A)
    assert not sel.tracked and sel.indices.tolist() == [1, 0, 0, 0]
    assert _err(sel.points_3d, B) < 0.01


def test_bad_arguments():
    pts, conf = _observe(CAMS, [[A]] * 4)
    with pytest.raises(ValueError, match="one entry per view"):
        select_subject(pts[:3], conf, CAMS)
    with pytest.raises(ValueError, match="min_views"):
        select_subject(pts, conf, CAMS, min_views=1)
    with pytest.raises(ValueError, match="view 1"):
        select_subject([pts[0], pts[1][:, :5]], [conf[0], conf[1][:, :5]], CAMS[:2])
