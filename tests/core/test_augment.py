"""Training augmentation: determinism from a seed, ranges, subsets, boxes."""

import math

import numpy as np
import pytest

from lt_core.camera import Camera
from lt_core.datasets.augment import (
    Augmentation,
    jitter_box,
    random_cube_rotation,
    random_view_subset,
    whole_frame_box,
)


def rng(seed=0):
    return np.random.default_rng(seed)


def test_cube_rotation_range_and_determinism():
    r = rng(1)
    angles = np.array([random_cube_rotation(r) for _ in range(2000)])
    assert np.all((angles >= 0) & (angles < 2 * math.pi))
    # Every heading is likely: each quadrant gets about a quarter.
    counts = np.histogram(angles, bins=4, range=(0, 2 * math.pi))[0]
    assert counts.min() > 400
    assert random_cube_rotation(rng(5)) == random_cube_rotation(rng(5))
    assert random_cube_rotation(rng(5)) != random_cube_rotation(rng(6))
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        random_cube_rotation(np.random.RandomState(0))


def test_view_subsets_are_sorted_distinct_and_cover_all_counts():
    r = rng(2)
    seen_counts, seen_subsets = set(), set()
    for _ in range(500):
        idx = random_view_subset(6, r, min_views=2, max_views=5)
        assert idx.dtype == np.int64
        assert np.all(np.diff(idx) > 0) and idx.min() >= 0 and idx.max() < 6
        seen_counts.add(len(idx))
        seen_subsets.add(tuple(idx))
    assert seen_counts == {2, 3, 4, 5}
    assert len(seen_subsets) > 30  # not a fixed few subsets
    np.testing.assert_array_equal(random_view_subset(6, rng(9), 2, 5), random_view_subset(6, rng(9), 2, 5))
    assert random_view_subset(3, rng(), min_views=3).tolist() == [0, 1, 2]
    # max_views above the count available is capped.
    assert max(len(random_view_subset(2, r, 1, 10)) for _ in range(50)) == 2


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(num_views=3, min_views=4), "exceeds"),
        (dict(num_views=0), "num_views"),
        (dict(num_views=4, min_views=3, max_views=2), "max_views"),
    ],
)
def test_view_subset_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        random_view_subset(rng=rng(), **kwargs)


def test_jitter_box_ranges_and_centre_region():
    box = np.array([100.0, 50.0, 300.0, 350.0])  # 200 x 300
    w, h = 200.0, 300.0
    cx, cy = 200.0, 200.0
    r = rng(3)
    scales, shifts = [], []
    for _ in range(1000):
        out = jitter_box(box, r)
        ow, oh = out[2] - out[0], out[3] - out[1]
        assert ow / w == pytest.approx(oh / h)  # one factor for both sides
        scales.append(ow / w)
        shifts.append(((out[0] + out[2]) / 2 - cx) / w)
        # The central region (half-size 0.8 / 2 - 0.15 = 0.25 of the box) always stays inside.
        assert out[0] <= cx - 0.25 * w and out[2] >= cx + 0.25 * w
        assert out[1] <= cy - 0.25 * h and out[3] >= cy + 0.25 * h
    assert 0.8 <= min(scales) < 0.82 and 1.28 < max(scales) <= 1.3
    assert -0.15 <= min(shifts) < -0.14 and 0.14 < max(shifts) <= 0.15
    np.testing.assert_array_equal(jitter_box(box, rng(4)), jitter_box(box, rng(4)))
    np.testing.assert_allclose(jitter_box(box, rng(), scale_range=(1, 1), shift_fraction=0.0), box)
    with pytest.raises(ValueError, match="right > left"):
        jitter_box([10, 10, 5, 20], rng())
    with pytest.raises(ValueError, match="scale_range"):
        jitter_box(box, rng(), scale_range=(1.2, 0.9))


def test_whole_frame_box_covers_the_image():
    cam = Camera(K=[[100, 0, 80], [0, 100, 45], [0, 0, 1]], width=160, height=90)
    left, top, right, bottom = whole_frame_box(cam)
    assert right - left == bottom - top == 160  # square: letterboxed
    assert left <= 0 and top <= 0 and right >= 160 and bottom >= 90
    assert (left + right) / 2 == 80 and (top + bottom) / 2 == 45


def test_augmentation_bundle():
    cam = Camera(K=[[100, 0, 50], [0, 100, 50], [0, 0, 1]], width=100, height=100)
    box = np.array([20.0, 20.0, 60.0, 60.0])
    off = Augmentation()
    d = off.draw(4, rng())
    assert d.views.tolist() == [0, 1, 2, 3] and not d.whole_frame.any() and not d.jitter.any()
    assert d.cube_rotation == 0.0
    np.testing.assert_array_equal(off.box(box, cam, False, False, rng()), box)

    aug = Augmentation(
        random_views=True, min_views=2, max_views=3, p_jitter=0.5, p_whole_frame=0.25, cube_rotation=True
    )
    draws = [aug.draw(4, rng(k)) for k in range(400)]
    assert {len(d.views) for d in draws} == {2, 3}
    whole = np.concatenate([d.whole_frame for d in draws])
    jitter = np.concatenate([d.jitter for d in draws])
    assert not (whole & jitter).any()  # whole frame takes precedence
    assert 0.2 < whole.mean() < 0.3 and 0.32 < jitter.mean() < 0.43  # 0.5 x (1 - 0.25)
    assert (
        all(0 <= d.cube_rotation < 2 * math.pi for d in draws)
        and len({d.cube_rotation for d in draws}) == 400
    )
    a, b = aug.draw(4, rng(11)), aug.draw(4, rng(11))
    np.testing.assert_array_equal(a.views, b.views)
    assert a.cube_rotation == b.cube_rotation
    np.testing.assert_array_equal(aug.box(box, cam, True, False, rng()), whole_frame_box(cam))
    assert not np.array_equal(aug.box(box, cam, False, True, rng(1)), box)
    # Too few views for the subset: all are kept.
    assert aug.draw(1, rng()).views.tolist() == [0]
    for bad in (
        dict(p_jitter=1.5),
        dict(min_views=0),
        dict(min_views=3, max_views=2),
        dict(scale_range=(0, 1)),
    ):
        with pytest.raises(ValueError, match="Augmentation"):
            Augmentation(**bad)
