"""Associating detected 2D people across views into 3D people, consistently.

``associate_people`` finds every person of a frame: the best cross-view hypothesis (below),
its 2D candidates removed, repeated until no hypothesis has ``min_views`` supporting views or
``max_people`` are found; the single subject of one-person callers is its first element
(``select_subject``). ``match_readings_to_tracks`` gives 2D people to known 3D tracks first (per
view, an optimal gated assignment on the same robust reprojection distance), so that only the
leftovers are associated anew.

With several people in a view, which detection is the subject is decided by cross-view
consistency, never per view: a person seen by one or two cameras (a bystander) or a detector's
spurious person must not move the subject's joints, and two people must never be mixed into
one skeleton (each view contributes one whole detection or nothing).

``select_subject`` (one frame):

1. Hypotheses: every pair of candidates of every pair of views, triangulated (the batched,
   confidence-weighted DLT of ``lt_core.geometry.triangulation``, all pairs in one call), plus
   the previous frame's 3D skeleton when given.
2. Support: each hypothesis is projected into every view and compared with every candidate
   there. The robust distance is the median over the joints both have of the pixel error,
   divided by the candidate's size (the diagonal of its joints' bounding box), so one
   threshold serves near and far people. A view supports the hypothesis when its closest
   candidate is within ``threshold`` (with at least ``min_joints`` joints in common).
3. Choice: the hypothesis with the most supporting views (at least ``min_views``), ties broken
   by the mean distance; with ``previous_3d``, hypotheses within ``track_threshold`` of it
   (median joint distance / skeleton size) are preferred, so the same person is kept while they
   stay consistent.
4. Refinement: the supporting candidates are triangulated together, the views are matched
   again against that estimate (a view may join or leave), and the final skeleton is
   triangulated from the matched candidates. Views with no consistent candidate get -1.

Loops run over views and candidate pairs only (few); joints are always batched.

``fix_left_right_swaps``: a view whose 2D pose reads the person mirrored (every left joint
reported as the right one) is found by leave-one-out triangulation of the other views and
mirrored back, batched over views and joints.
"""

from __future__ import annotations

import dataclasses
import itertools
import warnings
from collections.abc import Sequence

import numpy as np
import torch

from lt_core.assignment import gated_assignment
from lt_core.geometry.triangulation import triangulate_dlt


@dataclasses.dataclass
class SubjectSelection:
    """Result of :func:`select_subject` (V views, J joints).

    Attributes:
        indices: (V,) int, the chosen candidate per view, -1 where no candidate is consistent.
        points_3d: (J, 3) triangulated joints in the cameras' unit, NaN where not triangulable.
        valid: (J,) bool.
        view_errors: (V,) median reprojection error of the chosen candidate relative to its
            size (NaN for -1 views).
        reprojection_errors: (V, J) pixel distance, in each camera's (distorted) image, between
            the projected 3D joint and the chosen candidate's joint (NaN where not observed).
        num_hypotheses: hypotheses scored.
        tracked: the choice is consistent with ``previous_3d``.
    """

    indices: np.ndarray
    points_3d: np.ndarray
    valid: np.ndarray
    view_errors: np.ndarray
    reprojection_errors: np.ndarray
    num_hypotheses: int
    tracked: bool

    @property
    def found(self) -> bool:
        return bool((self.indices >= 0).sum() >= 2 and self.valid.any())

    @property
    def num_views(self) -> int:
        return int((self.indices >= 0).sum())


def _nanmedian(x: np.ndarray, axis: int) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slices give NaN, as wanted
        return np.nanmedian(x, axis=axis)


def _sizes(points: np.ndarray) -> np.ndarray:
    """(..., J, D) points with NaN -> (...,) bounding-box diagonal of the finite ones (NaN if < 2)."""
    if points.size == 0:
        return np.full(points.shape[:-2], np.nan)
    finite = np.isfinite(points).all(-1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        span = np.nanmax(points, axis=-2) - np.nanmin(points, axis=-2)
    size = np.linalg.norm(span, axis=-1)
    return np.where(finite.sum(-1) >= 2, size, np.nan)


def _project(X: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(..., 3) world points, (3, 4) projection -> (..., 2) pixels (NaN behind the camera)."""
    h = X @ P[:, :3].T + P[:, 3]
    z = h[..., 2:]
    return np.where(z > 0, h[..., :2] / np.where(z > 0, z, 1.0), np.nan)


def _match(X: np.ndarray, uv: np.ndarray, sizes: np.ndarray, P: np.ndarray, min_joints: int) -> np.ndarray:
    """Relative distances (H, P_v) between hypotheses X (H, J, 3) and one view's candidates
    uv (P_v, J, 2): median pixel error over common joints / candidate size; inf with fewer than
    ``min_joints`` common joints."""
    err = np.linalg.norm(_project(X, P)[:, None] - uv[None], axis=-1)  # (H, P_v, J)
    common = np.isfinite(err).sum(-1)
    rel = _nanmedian(err, axis=-1) / sizes[None]
    return np.where((common >= min_joints) & np.isfinite(rel), rel, np.inf)


def _triangulate(uv: np.ndarray, conf: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., J, V, 2) pixels, (..., J, V) weights, (..., 1, V, 3, 4) -> (..., J, 3), (..., J)."""
    tri = triangulate_dlt(
        torch.from_numpy(np.ascontiguousarray(uv)),
        torch.from_numpy(np.ascontiguousarray(P)),
        weights=torch.from_numpy(np.ascontiguousarray(conf)),
    )
    return tri.points.numpy(), tri.valid.numpy()


def select_subject(
    candidates: Sequence[np.ndarray],
    confidences: Sequence[np.ndarray],
    cameras: Sequence,
    previous_3d: np.ndarray | None = None,
    *,
    min_confidence: float = 0.3,
    threshold: float = 0.1,
    min_views: int = 2,
    min_joints: int = 4,
    track_threshold: float = 0.25,
    undistort: bool = True,
) -> SubjectSelection:
    """Pick the subject's detection in every view by cross-view consistency, and triangulate it.

    Args:
        candidates: per view v, (P_v, J, 2) pixels of the P_v detected people in camera v's image
            (P_v may be 0; NaN for undetected joints).
        confidences: per view, (P_v, J) detector confidences; joints below ``min_confidence``
            are ignored (in the scores and the triangulation). Used as the DLT weights.
        cameras: per view, an ``lt_core.camera.Camera`` (one unit for all).
        previous_3d: (J, 3) the previous frame's skeleton (same unit), to keep the same person.
        threshold: support threshold, median pixel error / the candidate's size (the bounding-box
            diagonal of its joints). 0.1 of a 1000-pixel-tall person is 100 px.
        min_views: views that must agree (at least 2).
        min_joints: joints a hypothesis and a candidate must share to be compared.
        track_threshold: a hypothesis is "the previous subject" when its median joint distance
            to ``previous_3d`` is below this fraction of the previous skeleton's size.
        undistort: the candidates are in the cameras' distorted images (default) and are
            undistorted before triangulation; False: they are already pinhole pixels.

    Returns:
        :class:`SubjectSelection`; ``found`` is False (all -1, NaN joints) when no hypothesis
        has ``min_views`` supporting views.
    """
    num_views = len(cameras)
    if len(candidates) != num_views or len(confidences) != num_views:
        raise ValueError(
            f"candidates ({len(candidates)}), confidences ({len(confidences)}) and cameras "
            f"({num_views}) must have one entry per view"
        )
    if min_views < 2:
        raise ValueError(f"min_views must be at least 2 (triangulation), got {min_views}")
    uvs, confs, raw = [], [], []
    num_joints = None
    for v, (pts, conf, cam) in enumerate(zip(candidates, confidences, cameras, strict=True)):
        pts = np.asarray(pts, dtype=np.float64)
        conf = np.asarray(conf, dtype=np.float64)
        if pts.size == 0:
            pts = pts.reshape(0, num_joints or 0, 2)
            conf = conf.reshape(0, pts.shape[1])
        if pts.ndim != 3 or pts.shape[-1] != 2 or conf.shape != pts.shape[:2]:
            raise ValueError(
                f"view {v}: candidates must be (P, J, 2) with confidences (P, J), got {pts.shape} "
                f"and {conf.shape}"
            )
        if len(pts):
            if num_joints is None:
                num_joints = pts.shape[1]
            elif pts.shape[1] != num_joints:
                raise ValueError(f"view {v}: {pts.shape[1]} joints, other views have {num_joints}")
        keep = (conf >= min_confidence) & np.isfinite(pts).all(-1)
        masked = np.where(keep[..., None], pts, np.nan)
        raw.append(masked)
        if undistort and len(pts):
            masked = cam.undistort_points(masked)
        uvs.append(masked)
        confs.append(np.where(keep, conf, 0.0))
    if num_joints is None:
        num_joints = 0 if previous_3d is None else len(previous_3d)
    proj = np.stack([np.asarray(c.projection_matrix, dtype=np.float64) for c in cameras])
    sizes = [_sizes(u) for u in uvs]

    # 1. Hypotheses from every candidate pair of every view pair, triangulated in one call.
    pair_uv, pair_w, pair_P = [], [], []
    for a, b in itertools.combinations(range(num_views), 2):
        for i, j in itertools.product(range(len(uvs[a])), range(len(uvs[b]))):
            pair_uv.append(np.stack([uvs[a][i], uvs[b][j]], axis=1))  # (J, 2, 2)
            pair_w.append(np.stack([confs[a][i], confs[b][j]], axis=1))  # (J, 2)
            pair_P.append(proj[[a, b]])
    hyps = []
    if pair_uv:
        X, _ = _triangulate(np.stack(pair_uv), np.stack(pair_w), np.stack(pair_P)[:, None])
        hyps.append(X)
    if previous_3d is not None:
        previous_3d = np.asarray(previous_3d, dtype=np.float64)
        if previous_3d.shape != (num_joints, 3):
            raise ValueError(f"previous_3d must have shape ({num_joints}, 3), got {previous_3d.shape}")
        hyps.append(previous_3d[None])
    empty = SubjectSelection(
        indices=np.full(num_views, -1),
        points_3d=np.full((num_joints, 3), np.nan),
        valid=np.zeros(num_joints, dtype=bool),
        view_errors=np.full(num_views, np.nan),
        reprojection_errors=np.full((num_views, num_joints), np.nan),
        num_hypotheses=0,
        tracked=False,
    )
    if not hyps:
        return empty
    X = np.concatenate(hyps)  # (H, J, 3)
    H = len(X)

    # 2. Support of every hypothesis in every view.
    def assign(X):
        best = np.full((len(X), num_views), -1)
        dist = np.full((len(X), num_views), np.inf)
        for v in range(num_views):
            if len(uvs[v]):
                rel = _match(X, uvs[v], sizes[v], proj[v], min_joints)
                best[:, v] = rel.argmin(1)
                dist[:, v] = rel.min(1)
        supported = dist < threshold
        return np.where(supported, best, -1), np.where(supported, dist, np.nan)

    best, dist = assign(X)
    support = (best >= 0).sum(1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        mean_dist = np.nan_to_num(np.nanmean(dist, axis=1), nan=np.inf)

    # 3. Choice: tracked first (when asked), then support, then the mean distance.
    tracked = np.zeros(H, dtype=bool)
    if previous_3d is not None:
        prev_size = _sizes(previous_3d)
        gap = _nanmedian(np.linalg.norm(X - previous_3d[None], axis=-1), axis=-1)
        tracked = np.isfinite(gap) & (gap < track_threshold * prev_size)
    eligible = support >= min_views
    if not eligible.any():
        empty.num_hypotheses = H
        return empty
    order = np.lexsort((mean_dist, -support, ~(tracked & eligible)))
    h = int(order[0])
    indices = best[h]

    # 4. Refinement: triangulate the supporting candidates, match again, triangulate again.
    def triangulate(indices):
        uv = np.full((num_joints, num_views, 2), np.nan)
        w = np.zeros((num_joints, num_views))
        for v in np.flatnonzero(indices >= 0):
            uv[:, v] = uvs[v][indices[v]]
            w[:, v] = confs[v][indices[v]]
        return _triangulate(uv, w, proj[None])

    points, valid = triangulate(indices)
    refined, refined_dist = assign(points[None])
    if (refined[0] >= 0).sum() >= min_views:
        indices, view_dist = refined[0], refined_dist[0]
        points, valid = triangulate(indices)
    else:
        view_dist = dist[h]

    errors = np.full((num_views, num_joints), np.nan)
    for v in np.flatnonzero(indices >= 0):
        errors[v] = np.linalg.norm(cameras[v].project(points) - raw[v][indices[v]], axis=-1)
    return SubjectSelection(
        indices=indices,
        points_3d=points,
        valid=valid,
        view_errors=np.where(indices >= 0, view_dist, np.nan),
        reprojection_errors=errors,
        num_hypotheses=H,
        tracked=bool(tracked[h]),
    )


def associate_people(
    candidates: Sequence[np.ndarray],
    confidences: Sequence[np.ndarray],
    cameras: Sequence,
    *,
    max_people: int = 8,
    duplicate_threshold: float = 0.1,
    **select_kwargs,
) -> list[SubjectSelection]:
    """Every person of a frame, by cross-view consistency: :func:`select_subject` on the
    candidates left, its candidates removed, repeated.

    Each 2D candidate belongs to at most one person, a person is supported by at least
    ``min_views`` views, and a person whose skeleton repeats one already found (median joint
    distance below ``duplicate_threshold`` x that person's size: the same body detected twice in
    some views) is dropped with its candidates, so one person never splits into two.

    Args:
        candidates, confidences, cameras: as :func:`select_subject`.
        max_people: at most this many people (>= 1).
        select_kwargs: ``select_subject``'s keywords (``min_confidence``, ``threshold``,
            ``min_views``, ``min_joints``, ``undistort``); not ``previous_3d``.

    Returns:
        One :class:`SubjectSelection` per person (``indices`` into the given candidates), in the
        order found: the best supported first.
    """
    if max_people < 1:
        raise ValueError(f"max_people must be >= 1, got {max_people}")
    if "previous_3d" in select_kwargs:
        raise ValueError("associate_people finds people anew; match tracks with match_readings_to_tracks")
    left = [np.arange(len(c)) for c in candidates]
    people: list[SubjectSelection] = []
    for _ in range(sum(len(k) for k in left)):  # each round removes at least one candidate
        if len(people) >= max_people:
            break
        selection = select_subject(
            [np.asarray(c)[k] for c, k in zip(candidates, left)],
            [np.asarray(w)[k] for w, k in zip(confidences, left)],
            cameras,
            **select_kwargs,
        )
        if not selection.found:
            break
        chosen = selection.indices
        indices = np.array([k[i] if i >= 0 else -1 for k, i in zip(left, chosen)])
        left = [np.delete(k, i) if i >= 0 else k for k, i in zip(left, chosen)]
        if not any(same_person(selection.points_3d, p.points_3d, duplicate_threshold) for p in people):
            people.append(dataclasses.replace(selection, indices=indices))
    return people


def same_person(a: np.ndarray, b: np.ndarray, threshold: float = 0.1) -> bool:
    """Whether two (J, 3) skeletons (NaN where unknown) are one body: median joint distance below
    ``threshold`` x the size of ``b``."""
    gap = _nanmedian(np.linalg.norm(a - b, axis=-1)[None], axis=-1)[0]
    return bool(np.isfinite(gap) and gap < threshold * _sizes(b))


def match_readings_to_tracks(
    tracks_3d: np.ndarray,
    readings: np.ndarray,
    confidences: np.ndarray,
    reading_views: np.ndarray,
    cameras: Sequence,
    *,
    threshold: float = 0.25,
    duplicate_threshold: float = 0.1,
    min_confidence: float = 0.3,
    min_joints: int = 4,
) -> tuple[np.ndarray, np.ndarray]:
    """Give 2D people ("readings") to known 3D people ("tracks"), per view.

    In each view, readings of the same body (median joint distance below ``duplicate_threshold``
    x the reading's size: two tracks' crops that both read the person in front) count once, the
    most confident; then tracks and readings are matched by an optimal assignment on the robust
    reprojection distance of :func:`select_subject` (median pixel error of the track's projected
    joints / the reading's size), pairs at or above ``threshold`` never made. So a track gets at
    most one reading per view and a reading belongs to at most one track: two people who overlap
    in one image are never both given the same 2D person.

    Args:
        tracks_3d: (T, J, 3) the tracks' (predicted) skeletons, NaN where unknown.
        readings: (R, J, 2) pinhole pixels (undistorted) of the readings in their views.
        confidences: (R, J); joints below ``min_confidence`` are not compared.
        reading_views: (R,) int, each reading's view (index into ``cameras``).
        cameras: per view, a camera (``projection_matrix``: the pinhole projection).

    Returns:
        owner: (R,) int, the track index of each reading, -1 for none.
        duplicate: (R,) bool, readings dropped as a repeat of a more confident one.
    """
    tracks_3d = np.asarray(tracks_3d, dtype=np.float64)
    readings = np.asarray(readings, dtype=np.float64)
    confidences = np.asarray(confidences, dtype=np.float64)
    reading_views = np.asarray(reading_views, dtype=np.int64)
    R = len(readings)
    if readings.shape[:1] != confidences.shape[:1] or reading_views.shape != (R,):
        raise ValueError(
            f"readings {readings.shape}, confidences {confidences.shape} and reading_views "
            f"{reading_views.shape} must have one entry per reading"
        )
    owner = np.full(R, -1)
    duplicate = np.zeros(R, dtype=bool)
    if R == 0:
        return owner, duplicate
    seen = (confidences >= min_confidence) & np.isfinite(readings).all(-1)
    uv = np.where(seen[..., None], readings, np.nan)
    sizes = _sizes(uv)
    strength = np.where(seen, confidences, 0.0).mean(-1)
    for v in np.unique(reading_views):
        members = np.flatnonzero(reading_views == v)
        members = members[np.argsort(-strength[members], kind="stable")]
        kept: list[int] = []
        for r in members:  # most confident first: a repeat of a kept reading is a duplicate
            gaps = _nanmedian(np.linalg.norm(uv[kept] - uv[r][None], axis=-1), axis=-1) if kept else []
            if len(kept) and np.any(np.asarray(gaps) < duplicate_threshold * sizes[r]):
                duplicate[r] = True
            else:
                kept.append(int(r))
        if len(tracks_3d) == 0 or not kept:
            continue
        P = np.asarray(cameras[v].projection_matrix, dtype=np.float64)
        cost = _match(tracks_3d, uv[kept], sizes[kept], P, min_joints)  # (T, len(kept))
        rows, cols = gated_assignment(cost, threshold, unmatched_cost=threshold)
        owner[np.asarray(kept)[cols]] = rows
    return owner, duplicate


def fix_left_right_swaps(
    points_2d: torch.Tensor,
    confidences: torch.Tensor,
    proj: torch.Tensor,
    mirror: Sequence[int],
    view_mask: torch.Tensor | None = None,
    *,
    prior_points: torch.Tensor | None = None,
    min_confidence: float = 0.2,
    ratio: float = 0.5,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Undo whole-body left/right swaps of single views, by cross-view consistency.

    A 2D pose estimator can read a person as facing the other way in one view (BlazePose does in
    side views): every left joint is then reported as the right one. Per view, the other views
    are triangulated (leave-one-out, confidence-weighted DLT) and projected into it; the view is a
    swap candidate when its mirrored joints are closer to that projection than ``ratio`` x its
    joints as given (median over the lateral joints seen with ``min_confidence``). A swapped view
    also corrupts the others' leave-one-out estimates, so only the clearest candidate (lowest
    ratio) is mirrored per round and the rest judged again, until none is left. Needs 3 views (2
    others to triangulate); with fewer nothing is changed by this judge.

    While tracking, ``prior_points`` (the previous frame's skeleton) is a second judge that the
    views cannot corrupt: first every view whose mirrored joints are closer to the prior's
    projection than ``ratio`` x its joints as given is mirrored (any number of views, also with
    two), then the leave-one-out rounds judge the others. A reading right at the margin of one
    judge is then decided by the other rather than by numerical noise.

    Args:
        points_2d: (B, V, J, 2) pixels in the images of ``proj``.
        confidences: (B, V, J) in [0, 1] (also the DLT weights).
        proj: (B, V, 3, 4).
        mirror: (J,) the index of each joint's mirror image (``lt_core.skeleton.MIRROR``).
        view_mask: (B, V) bool, False for views to leave out.
        prior_points: (B, J, 3) world joints of the previous frame, NaN where unknown, or None.

    Returns:
        points_2d (B, V, J, 2) and confidences (B, V, J) with the swapped views' joints mirrored,
        and swapped (B, V) bool.
    """
    B, V, J, _ = points_2d.shape
    mirror_t = torch.as_tensor(list(mirror), device=points_2d.device)
    lateral = mirror_t != torch.arange(J, device=points_2d.device)
    if view_mask is None:
        view_mask = torch.ones(B, V, dtype=torch.bool, device=points_2d.device)
    swapped = torch.zeros(B, V, dtype=torch.bool, device=points_2d.device)
    if prior_points is not None:
        seen = view_mask[..., None] & (confidences >= min_confidence) & torch.isfinite(points_2d).all(-1)
        swapped = _prior_ratios(points_2d, seen, proj, prior_points, mirror_t, lateral) < ratio
        points_2d = torch.where(swapped[..., None, None], points_2d[:, :, mirror_t], points_2d)
        confidences = torch.where(swapped[..., None], confidences[:, :, mirror_t], confidences)
    if V < 3:
        return points_2d, confidences, swapped
    for _ in range(V - 2):  # each round mirrors at most one view per sample
        ratios = _mirror_ratios(points_2d, confidences, proj, mirror_t, lateral, view_mask, min_confidence)
        best, view = ratios.min(dim=1)  # (B,)
        flip = (best < ratio) & ~swapped.gather(1, view[:, None])[:, 0]
        if not bool(flip.any()):
            break
        chosen = torch.zeros_like(swapped).scatter_(1, view[:, None], flip[:, None])
        swapped |= chosen
        points_2d = torch.where(chosen[..., None, None], points_2d[:, :, mirror_t], points_2d)
        confidences = torch.where(chosen[..., None], confidences[:, :, mirror_t], confidences)
    return points_2d, confidences, swapped


def _ratio_of_errors(points_2d, uv, usable, mirror):
    """(B, V): median error of the mirrored joints / of the joints as given, against ``uv``
    (B, V, J, 2), over the ``usable`` (B, V, J) ones; inf with fewer than 4."""
    nan = torch.full(usable.shape, float("nan"), dtype=uv.dtype, device=uv.device)
    error = torch.where(usable, torch.linalg.vector_norm(points_2d - uv, dim=-1), nan)
    error_mirrored = torch.where(usable, torch.linalg.vector_norm(points_2d[:, :, mirror] - uv, dim=-1), nan)
    ratios = error_mirrored.nanmedian(dim=-1).values / error.nanmedian(dim=-1).values.clamp_min(1e-9)
    return torch.where(usable.sum(-1) >= 4, ratios, torch.full_like(ratios, float("inf")))


def _prior_ratios(points_2d, seen, proj, prior_points, mirror, lateral):
    """(B, V) per view: the mirror ratio against the prior skeleton projected into it."""
    known = torch.isfinite(prior_points).all(-1)  # (B, J)
    X = torch.cat([torch.nan_to_num(prior_points), torch.ones_like(prior_points[..., :1])], dim=-1)
    uvw = torch.einsum("bvij,bkj->bvki", proj, X)  # (B, V, J, 3)
    in_front = uvw[..., 2] > 0
    uv = uvw[..., :2] / torch.where(in_front, uvw[..., 2], torch.ones_like(uvw[..., 2]))[..., None]
    usable = seen & seen[:, :, mirror] & lateral & (known & known[:, mirror])[:, None] & in_front
    return _ratio_of_errors(points_2d, uv, usable & usable[:, :, mirror], mirror)


def _mirror_ratios(points_2d, confidences, proj, mirror, lateral, view_mask, min_confidence):
    """(B, V) per view: median error of its mirrored lateral joints / of them as given, against the
    other views' leave-one-out triangulation (inf where it cannot be judged)."""
    B, V, J, _ = points_2d.shape
    seen = view_mask[..., None] & (confidences >= min_confidence) & torch.isfinite(points_2d).all(-1)
    others = ~torch.eye(V, dtype=torch.bool, device=points_2d.device)  # (V_out, V_in)
    # (B, V_out, J, V_in): view v_out's problem triangulates every other view's joint.
    mask = seen.transpose(1, 2)[:, None] & others[None, :, None, :]
    points = torch.nan_to_num(points_2d).transpose(1, 2)[:, None].expand(B, V, J, V, 2)
    weights = confidences.transpose(1, 2)[:, None].expand(B, V, J, V)
    held_out = triangulate_dlt(points, proj[:, None, None], weights=weights, view_mask=mask)
    X = torch.cat([held_out.points, torch.ones_like(held_out.points[..., :1])], dim=-1)  # (B, V, J, 4)
    uv = torch.einsum("bvij,bvkj->bvki", proj, X)
    uv = uv[..., :2] / uv[..., 2:]
    usable = held_out.valid & lateral & seen & seen[:, :, mirror]
    return _ratio_of_errors(points_2d, uv, usable, mirror)
