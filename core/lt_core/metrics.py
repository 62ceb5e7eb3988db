"""3D pose evaluation metrics (numpy in, numpy / Python floats out).

Inputs may be numpy arrays, sequences or torch tensors (converted with ``np.asarray`` after a
detach), shaped ``pred, gt: (N, J, 3)`` and ``valid: (N, J)`` or ``(N, J, 1)`` (non-zero = valid).
Errors are in the unit of the poses (mm for Human3.6M). Computation is in float64.

Which joints count (the same policy in every function):

* A joint is *evaluated* where ``valid`` is set and the ground truth is finite. Ground truth that
  is NaN/inf is treated as missing annotation: excluded, not a failure.
* An evaluated joint whose prediction has any non-finite coordinate (the triangulation returned
  NaN, e.g. too few views) is a *failure*. Failures are excluded from every mean (they have no
  error to average), counted, and reported by ``evaluate_poses`` / ``count_failures``; PCK counts
  them as misses instead, since a missing joint is not within any threshold.
* Pelvis-relative metrics also need the root: a joint is evaluated there only if the root's
  ground truth is evaluated, and fails if its own or the root's prediction is non-finite.
* A mean over zero joints is NaN, and that is the only way these functions return NaN for a
  scalar metric; the counts in ``evaluate_poses`` say when it happens.

The last section evaluates several people per frame (matching, PCP, AP, tracking; see
``evaluate_people``); its inputs are lists of frames, described there, and there NaN also marks a
metric with nothing to count (no ground-truth person, no match).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from .assignment import gated_assignment, linear_sum_assignment
from .skeleton import JOINT_NAMES, PELVIS

# Keys added by ``per_action_mpjpe`` next to the action names.
AVERAGE_KEY = "Average"
MEAN_OF_ACTIONS_KEY = "MeanOfActionMeans"

# Human3.6M trials are named "<Action>-1" / "<Action>-2"; the raw dataset also writes "<Action> 1".
_TRIAL_SUFFIX = re.compile(r"[-\s]\d+$")


def _as_array(x, name: str) -> np.ndarray:
    if hasattr(x, "detach"):  # torch tensors, without importing torch here
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {type(x).__name__}") from exc


def _prepare(pred, gt, valid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """-> pred (N, J, 3), gt (N, J, 3) float64 and the evaluated-GT mask (N, J) bool."""
    pred = _as_array(pred, "pred")
    gt = _as_array(gt, "gt")
    if pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"pred must have shape (N, J, 3), got {pred.shape}")
    if gt.shape != pred.shape:
        raise ValueError(f"gt must have the shape of pred {pred.shape}, got {gt.shape}")
    mask = np.isfinite(gt).all(axis=-1)
    if valid is not None:
        v = _as_array(valid, "valid")
        if v.ndim == 3 and v.shape[-1] == 1:
            v = v[..., 0]
        if v.shape != pred.shape[:2]:
            raise ValueError(
                f"valid must have shape {pred.shape[:2]} or {pred.shape[:2] + (1,)}, got {v.shape}"
            )
        # NaN validity would compare as True with != 0; treat it as not valid.
        mask &= np.nan_to_num(v, nan=0.0) != 0
    return pred, gt, mask


def _check_root(root: int, num_joints: int) -> None:
    if not -num_joints <= root < num_joints:
        raise ValueError(f"root {root} out of range for {num_joints} joints")


def _relative(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray, root: int):
    """Subtract the root from both poses; a NaN root prediction spreads NaN, i.e. failures."""
    _check_root(root, pred.shape[1])
    return pred - pred[:, root : root + 1], gt - gt[:, root : root + 1], mask & mask[:, root : root + 1]


def _joint_errors(pred: np.ndarray, gt: np.ndarray, mask: np.ndarray):
    """-> errors (N, J) (0 where not evaluated), evaluated (N, J), failed (N, J)."""
    failed = mask & ~np.isfinite(pred).all(axis=-1)
    evaluated = mask & ~failed
    diff = np.where(evaluated[..., None], pred - gt, 0.0)
    return np.linalg.norm(diff, axis=-1), evaluated, failed


def _errors(pred, gt, valid, relative: bool, root: int):
    pred, gt, mask = _prepare(pred, gt, valid)
    if relative:
        pred, gt, mask = _relative(pred, gt, mask, root)
    with np.errstate(invalid="ignore"):  # inf - inf in failed joints; they are masked out
        return _joint_errors(pred, gt, mask)


def _masked_mean(values: np.ndarray, weights: np.ndarray, axis=None):
    total = (values * weights).sum(axis=axis)
    count = weights.sum(axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def joint_errors(pred, gt, valid=None) -> np.ndarray:
    """(N, J) Euclidean error of every joint (absolute, the poses' unit): NaN where not evaluated
    (ground truth unknown or ``valid`` false), inf where the prediction is not finite (a failure).

    Args:
        pred, gt: (N, J, 3). valid: (N, J), (N, J, 1) or None.
    """
    err, evaluated, failed = _errors(pred, gt, valid, False, PELVIS)
    return np.where(evaluated, err, np.where(failed, np.inf, np.nan))


def mpjpe(pred, gt, valid=None) -> float:
    """Mean per-joint position error (absolute, world frame) over evaluated joints.

    Args:
        pred, gt: (N, J, 3). valid: (N, J), (N, J, 1) or None.
    Returns:
        mean Euclidean error in the poses' unit; NaN only if no joint is evaluated.
    """
    err, evaluated, _ = _errors(pred, gt, valid, False, PELVIS)
    return float(_masked_mean(err, evaluated))


def mpjpe_relative(pred, gt, valid=None, root: int = PELVIS) -> float:
    """MPJPE after subtracting each pose's root joint (protocol 1; the root, error 0, is part of
    the mean over all joints as in the published evaluation).

    Args:
        pred, gt: (N, J, 3). valid: (N, J), (N, J, 1) or None. root: root joint index.
    Returns:
        float, NaN only if no joint is evaluated.
    """
    err, evaluated, _ = _errors(pred, gt, valid, True, root)
    return float(_masked_mean(err, evaluated))


def per_joint_mpjpe(pred, gt, valid=None, *, relative: bool = False, root: int = PELVIS) -> np.ndarray:
    """(J,) mean error of each joint over frames; NaN for a joint never evaluated."""
    err, evaluated, _ = _errors(pred, gt, valid, relative, root)
    return _masked_mean(err, evaluated, axis=0)


def per_frame_errors(pred, gt, valid=None, *, relative: bool = False, root: int = PELVIS) -> np.ndarray:
    """(N,) mean error over the evaluated joints of each frame; NaN marks a frame without any
    evaluated joint (all invalid or all failed), which ``per_action_mpjpe`` then excludes."""
    err, evaluated, _ = _errors(pred, gt, valid, relative, root)
    return _masked_mean(err, evaluated, axis=1)


def count_failures(pred, gt, valid=None, *, relative: bool = False, root: int = PELVIS) -> dict[str, int]:
    """Counts behind the policy above: evaluated joints, failed joints (non-finite prediction at an
    evaluated ground truth), frames with at least one failure, and frames without any evaluated
    joint (these have no error at all)."""
    _, evaluated, failed = _errors(pred, gt, valid, relative, root)
    return {
        "evaluated_joints": int(evaluated.sum()),
        "failed_joints": int(failed.sum()),
        "frames_with_failures": int(failed.any(axis=1).sum()),
        "frames_without_evaluated_joints": int((~evaluated.any(axis=1)).sum()),
    }


def fit_similarity(source, target, mask) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per batch item, the similarity ``target ~ s R source + t`` (rotation, translation,
    isotropic scale; no reflection) fitted on the points selected by ``mask``.

    Least squares as in Umeyama (1991), batched through one SVD of the (N, 3, 3) covariances.

    Args:
        source, target: (N, K, 3); values outside ``mask`` are ignored (may be NaN).
        mask: (N, K) bool, the points used.
    Returns:
        s (N,), R (N, 3, 3), t (N, 3) and ok (N,) bool: items with at least 3 selected points and
        a non-degenerate (not all coincident) source; s and t are NaN where not ok.
    """
    source = _as_array(source, "source")
    target = _as_array(target, "target")
    mask = np.asarray(mask, dtype=bool)
    if (
        source.ndim != 3
        or source.shape[-1] != 3
        or target.shape != source.shape
        or mask.shape != source.shape[:2]
    ):
        raise ValueError(
            f"expected source, target (N, K, 3) and mask (N, K), got {source.shape}, {target.shape}, "
            f"{mask.shape}"
        )
    w = mask.astype(np.float64)[..., None]  # (N, K, 1)
    p = np.where(w > 0, source, 0.0)
    g = np.where(w > 0, target, 0.0)
    count = np.maximum(w.sum(axis=1, keepdims=True), 1.0)  # (N, 1, 1)
    mu_p = (p * w).sum(axis=1, keepdims=True) / count
    mu_g = (g * w).sum(axis=1, keepdims=True) / count
    pc = (p - mu_p) * w
    gc = (g - mu_g) * w
    var_p = (pc**2).sum(axis=(1, 2)) / count[:, 0, 0]  # (N,)
    cov = np.einsum("nja,njb->nab", gc, pc) / count  # (N, 3, 3): target x source
    u, s, vt = np.linalg.svd(cov)
    # Flip the weakest axis where the best orthogonal map would be a reflection.
    d = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    d = np.where(d == 0, 1.0, d)
    signs = np.stack([np.ones_like(d), np.ones_like(d), d], axis=-1)  # (N, 3)
    rot = np.einsum("nab,nb,nbc->nac", u, signs, vt)
    ok = (mask.sum(axis=1) >= 3) & (var_p > 1e-12 * np.maximum(1.0, np.abs(mu_p).max(axis=(1, 2)) ** 2))
    scale = np.where(ok, (s * signs).sum(axis=-1) / np.where(ok, var_p, 1.0), np.nan)
    shift = mu_g[:, 0] - scale[:, None] * np.einsum("nab,nb->na", rot, mu_p[:, 0])
    return scale, rot, shift, ok


def procrustes_align(pred, gt, mask) -> tuple[np.ndarray, np.ndarray]:
    """Align each predicted frame to its ground truth by a similarity (:func:`fit_similarity`,
    fitted on the joints selected by ``mask``).

    Args:
        pred, gt: (N, J, 3); values outside ``mask`` are ignored (may be NaN).
        mask: (N, J) bool, the joints used for the fit (and later for the error).
    Returns:
        aligned (N, J, 3) (NaN in frames that cannot be aligned) and ok (N,) bool: frames with at
        least 3 selected joints and a non-degenerate (not all coincident) prediction.
    """
    scale, rot, shift, ok = fit_similarity(pred, gt, mask)
    pred = _as_array(pred, "pred")
    aligned = scale[:, None, None] * np.einsum("nab,njb->nja", rot, pred) + shift[:, None]
    aligned[~ok] = np.nan
    return aligned, ok


def pa_mpjpe(pred, gt, valid=None) -> float:
    """Procrustes-aligned MPJPE (protocol 2): each frame's prediction is aligned to its ground
    truth by the similarity fitted on its evaluated joints, then MPJPE over those joints.

    Frames with fewer than 3 usable joints, or a degenerate prediction, cannot be aligned: they
    are failures (excluded, counted by ``evaluate_poses``).

    Returns:
        float, NaN only if no frame can be aligned.
    """
    pred, gt, mask = _prepare(pred, gt, valid)
    usable = mask & np.isfinite(pred).all(axis=-1)
    with np.errstate(invalid="ignore"):
        aligned, ok = procrustes_align(pred, gt, usable)
        err, evaluated, _ = _joint_errors(aligned, gt, usable & ok[:, None])
    return float(_masked_mean(err, evaluated))


def pck_3d(
    pred, gt, threshold: float = 150.0, valid=None, *, relative: bool = False, root: int = PELVIS
) -> float:
    """Fraction of evaluated joints whose error is at most ``threshold`` (same unit as the poses;
    150 mm is the usual 3DPCK). Failed (non-finite) predictions count as misses.

    Returns:
        fraction in [0, 1]; NaN only if no joint is evaluated or failed.
    """
    if not (np.isscalar(threshold) and np.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold must be a positive finite number, got {threshold!r}")
    err, evaluated, failed = _errors(pred, gt, valid, relative, root)
    hits = (evaluated & (err <= threshold)).sum()
    total = evaluated.sum() + failed.sum()
    return float(hits / total) if total else float("nan")


def base_action_name(name: str) -> str:
    """Drop the Human3.6M trial suffix: "Directions-1" -> "Directions"."""
    return _TRIAL_SUFFIX.sub("", str(name))


def per_action_mpjpe(errors_per_frame, action_names, *, return_counts: bool = False):
    """Mean error per action, the two trials of each Human3.6M action merged.

    Trials are merged by dropping the suffix (``base_action_name``) and averaging over all their
    frames (frame-weighted, as the published evaluation does). Frames whose error is NaN (no
    evaluated joint, see ``per_frame_errors``) are excluded and counted.

    Args:
        errors_per_frame: (N,) per-frame errors, e.g. from ``per_frame_errors``.
        action_names: (N,) action name of each frame.
        return_counts: also return ``{action: {"frames": evaluated, "excluded": NaN frames}}``.
    Returns:
        dict action -> mean error (sorted by action; NaN for an action without evaluated frames),
        plus ``"Average"``: the frame-weighted mean over all evaluated frames, and
        ``"MeanOfActionMeans"``: the unweighted mean of the action means (over actions that have
        evaluated frames). The paper's tables do not say which of the two their "Avg" column is.
    """
    errors = _as_array(errors_per_frame, "errors_per_frame")
    names = np.asarray(action_names)
    if errors.ndim != 1:
        raise ValueError(f"errors_per_frame must have shape (N,), got {errors.shape}")
    if names.shape != errors.shape:
        raise ValueError(f"action_names must have shape {errors.shape}, got {names.shape}")
    # Strip suffixes on the distinct names only (a few dozen), not once per frame.
    trial_names, trial_of_frame = np.unique(names.astype(str), return_inverse=True)
    bases = [base_action_name(n) for n in trial_names]
    for reserved in (AVERAGE_KEY, MEAN_OF_ACTIONS_KEY):
        if reserved in bases:
            raise ValueError(f"action name {reserved!r} collides with a summary key")
    actions, action_of_trial = np.unique(np.asarray(bases, dtype=str), return_inverse=True)
    action_of_frame = action_of_trial[trial_of_frame]
    ok = np.isfinite(errors)
    n = len(actions)
    sums = np.bincount(action_of_frame[ok], weights=errors[ok], minlength=n)
    frames = np.bincount(action_of_frame[ok], minlength=n)
    excluded = np.bincount(action_of_frame[~ok], minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        means = np.where(frames > 0, sums / np.maximum(frames, 1), np.nan)
    result = {str(a): float(m) for a, m in zip(actions, means)}
    result[AVERAGE_KEY] = float(errors[ok].mean()) if ok.any() else float("nan")
    has = frames > 0
    result[MEAN_OF_ACTIONS_KEY] = float(means[has].mean()) if has.any() else float("nan")
    if not return_counts:
        return result
    counts = {str(a): {"frames": int(f), "excluded": int(e)} for a, f, e in zip(actions, frames, excluded)}
    return result, counts


def _joint_names(num_joints: int, joint_names: Sequence[str] | None) -> tuple[str, ...]:
    if joint_names is None:
        joint_names = (
            JOINT_NAMES if num_joints == len(JOINT_NAMES) else [f"joint_{i}" for i in range(num_joints)]
        )
    if len(joint_names) != num_joints:
        raise ValueError(f"joint_names has {len(joint_names)} names for {num_joints} joints")
    return tuple(joint_names)


def evaluate_poses(
    pred,
    gt,
    valid=None,
    actions=None,
    *,
    root: int = PELVIS,
    pck_threshold: float = 150.0,
    joint_names: Sequence[str] | None = None,
) -> dict:
    """All metrics of the paper's protocol and a few common ones, with the failure counts.

    Args:
        pred, gt: (N, J, 3). valid: (N, J), (N, J, 1) or None.
        actions: (N,) action name per frame (Human3.6M trials are merged), or None.
        root: root joint for the relative metrics (pelvis).
        pck_threshold: PCK threshold in the poses' unit.
        joint_names: names for the per-joint entries; default ``skeleton.JOINT_NAMES`` for 17
            joints, ``joint_<i>`` otherwise.
    Returns:
        dict with ``num_frames``, ``mpjpe`` (absolute), ``mpjpe_relative``, ``pa_mpjpe``,
        ``pck_3d`` / ``pck_3d_relative`` (and ``pck_threshold``), ``per_joint`` /
        ``per_joint_relative`` ({name: error}), ``counts`` / ``counts_relative`` (see
        ``count_failures``), ``pa_failed_frames`` (frames with evaluated joints that could not be
        aligned) and, with ``actions``, ``per_action`` / ``per_action_relative`` (see
        ``per_action_mpjpe``) with ``per_action_counts`` / ``per_action_counts_relative``.
    """
    pred, gt, mask = _prepare(pred, gt, valid)  # converts once; the helpers below see arrays
    names = _joint_names(pred.shape[1], joint_names)
    _check_root(root, pred.shape[1])
    usable = mask & np.isfinite(pred).all(axis=-1)
    with np.errstate(invalid="ignore"):
        _, pa_ok = procrustes_align(pred, gt, usable)
    result = {
        "num_frames": int(pred.shape[0]),
        "mpjpe": mpjpe(pred, gt, mask),
        "mpjpe_relative": mpjpe_relative(pred, gt, mask, root=root),
        "pa_mpjpe": pa_mpjpe(pred, gt, mask),
        "pck_3d": pck_3d(pred, gt, pck_threshold, mask),
        "pck_3d_relative": pck_3d(pred, gt, pck_threshold, mask, relative=True, root=root),
        "pck_threshold": float(pck_threshold),
        "per_joint": dict(zip(names, per_joint_mpjpe(pred, gt, mask).tolist())),
        "per_joint_relative": dict(
            zip(names, per_joint_mpjpe(pred, gt, mask, relative=True, root=root).tolist())
        ),
        "counts": count_failures(pred, gt, mask),
        "counts_relative": count_failures(pred, gt, mask, relative=True, root=root),
        "pa_failed_frames": int((mask.any(axis=1) & ~pa_ok).sum()),
    }
    if actions is not None:
        frame_abs = per_frame_errors(pred, gt, mask)
        frame_rel = per_frame_errors(pred, gt, mask, relative=True, root=root)
        result["per_action"], result["per_action_counts"] = per_action_mpjpe(
            frame_abs, actions, return_counts=True
        )
        result["per_action_relative"], result["per_action_counts_relative"] = per_action_mpjpe(
            frame_rel, actions, return_counts=True
        )
    return result


# --- against a reference skeleton (e.g. triangulated 2D detections of real footage) -----------

# The 10 limb joints (knees, ankles, shoulders, elbows, wrists): the joints every 2D detector and
# skeleton convention place alike. Hips, pelvis, spine, thorax, head top and nose differ between
# conventions (a mocap hip joint centre is not a detector's "hip"), so a comparison against a
# reference from another convention is fair on these only.
LIMB_JOINT_NAMES: tuple[str, ...] = (
    "right_knee",
    "left_knee",
    "right_ankle",
    "left_ankle",
    "right_shoulder",
    "left_shoulder",
    "right_elbow",
    "left_elbow",
    "right_wrist",
    "left_wrist",
)
LIMB_JOINTS: tuple[int, ...] = tuple(JOINT_NAMES.index(n) for n in LIMB_JOINT_NAMES)


def evaluate_against_reference(pred, ref, joints: Sequence[int] = LIMB_JOINTS, valid=None) -> dict:
    """Joint position errors of predictions against a reference, on a subset of joints.

    Args:
        pred, ref: (F, 17, 3) (any J with ``joints`` indexing it), one unit; NaN in ``ref`` is
            "no reference" (excluded), NaN in ``pred`` where the reference exists is a failure
            (excluded from the statistics, counted), as in the rest of this module.
        joints: joint indices evaluated (default the 10 limb joints).
        valid: optional (F, J) mask of reference joints to use.

    Returns:
        ``{"median", "mean", "count", "failures", "frames", "per_joint": {name: {"median",
        "mean", "count", "failures"}}}`` in the unit of the inputs; NaN statistics where nothing
        was evaluated.
    """
    pred, ref, mask = _prepare(pred, ref, valid)
    joints = [int(j) for j in joints]
    if not joints or min(joints) < 0 or max(joints) >= pred.shape[1]:
        raise ValueError(f"joints must index the {pred.shape[1]} joints, got {joints}")
    names = _joint_names(pred.shape[1], None)
    pred, ref, mask = pred[:, joints], ref[:, joints], mask[:, joints]
    ok = mask & np.isfinite(pred).all(-1)
    err = np.where(ok, np.linalg.norm(np.where(ok[..., None], pred - ref, 0.0), axis=-1), np.nan)

    def stats(e, m, o):
        vals = e[o]
        return {
            "median": float(np.median(vals)) if vals.size else float("nan"),
            "mean": float(vals.mean()) if vals.size else float("nan"),
            "count": int(o.sum()),
            "failures": int((m & ~o).sum()),
        }

    result = stats(err, mask, ok)
    result["frames"] = int(ok.any(axis=1).sum())
    result["per_joint"] = {names[j]: stats(err[:, k], mask[:, k], ok[:, k]) for k, j in enumerate(joints)}
    return result


# --- several people per frame: matching, PCP (Shelf, Campus), AP (CMU Panoptic), tracking ------
#
# A sequence is a list of F frames. Frame f holds the predictions ``frames_pred[f]``: (P, J, 3),
# P >= 0 people, with optional track ids ``pred_ids[f]``: (P,) int and confidence scores
# ``pred_scores[f]``: (P,); and the ground truth ``frames_gt[f]``: (G, J, 3) with identities
# ``gt_ids[f]``: (G,) int (default: each person's index in its frame, as on Shelf and Campus, whose
# actors are stored in a fixed order). An empty frame may be given as ``[]`` or ``np.zeros((0, J,
# 3))``. Ids are unique within a frame. All poses share one J and one unit (mm); NaN (any
# coordinate) marks a missing joint on either side.
#
# The distance of a prediction to a ground-truth person is their MPJPE over the joints both have
# (``pairwise_mpjpe``): a pair without any common joint is at distance inf and never matches.

# The 10 limbs of the Shelf / Campus PCP (Belagiannis et al. 2014) on the Human3.6M-17 joints:
# (name, start joint, end joint). Their 14-joint skeleton's torso runs from the hip centre to the
# neck and the head from the neck to the head top; here the pelvis joint is the hip centre and the
# thorax the base of the neck (the H36M "nose" joint between thorax and head top is not used).
PCP_LIMBS: tuple[tuple[str, int, int], ...] = tuple(
    (limb, JOINT_NAMES.index(start), JOINT_NAMES.index(end))
    for limb, start, end in (
        ("head", "thorax", "head_top"),
        ("torso", "pelvis", "thorax"),
        ("right_upper_arm", "right_shoulder", "right_elbow"),
        ("left_upper_arm", "left_shoulder", "left_elbow"),
        ("right_lower_arm", "right_elbow", "right_wrist"),
        ("left_lower_arm", "left_elbow", "left_wrist"),
        ("right_upper_leg", "right_hip", "right_knee"),
        ("left_upper_leg", "left_hip", "left_knee"),
        ("right_lower_leg", "right_knee", "right_ankle"),
        ("left_lower_leg", "left_knee", "left_ankle"),
    )
)

# The MPJPE thresholds (mm) of VoxelPose's AP / recall table on CMU Panoptic.
AP_THRESHOLDS: tuple[float, ...] = (25.0, 50.0, 100.0, 150.0)

TRACKING_DISTANCES = ("mpjpe", "pelvis")


def _check_positive(value, name: str, *, allow_inf: bool = False) -> float:
    ok = np.isscalar(value) and not isinstance(value, bool | str) and value > 0
    if not ok or not (np.isfinite(value) or (allow_inf and value == np.inf)):
        raise ValueError(f"{name} must be a positive{'' if allow_inf else ' finite'} number, got {value!r}")
    return float(value)


def _frame_list(frames, name: str) -> list:
    if frames is None or isinstance(frames, str | bytes | dict):
        raise ValueError(f"{name} must be a sequence of frames, got {type(frames).__name__}")
    try:
        return list(frames)
    except TypeError as exc:
        raise ValueError(f"{name} must be a sequence of frames, got {type(frames).__name__}") from exc


def _people_array(x, name: str) -> np.ndarray | None:
    """-> (P, J, 3) float64, or None for an empty frame given without a joint count."""
    a = _as_array(x, name)
    if a.size == 0 and a.ndim < 3:
        return None
    if a.ndim != 3 or a.shape[-1] != 3:
        raise ValueError(f"{name} must have shape (P, J, 3), got {a.shape}")
    return a


def _as_ids(x, count: int, name: str) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    a = np.asarray(x)
    if a.shape != (count,):
        raise ValueError(f"{name} must have shape ({count},), got {a.shape}")
    if a.size == 0:
        return np.zeros(0, dtype=np.int64)
    if a.dtype.kind == "f" and np.isfinite(a).all() and (a == np.round(a)).all():
        a = a.astype(np.int64)
    if a.dtype.kind not in "iu":
        raise ValueError(f"{name} must hold integer ids, got {a.dtype}")
    ids = a.astype(np.int64)
    if np.unique(ids).size != ids.size:
        raise ValueError(f"{name} repeats an id within the frame: {ids.tolist()}")
    return ids


def _as_scores(x, count: int, name: str) -> np.ndarray:
    s = _as_array(x, name)
    if s.shape != (count,):
        raise ValueError(f"{name} must have shape ({count},), got {s.shape}")
    if not np.isfinite(s).all():
        raise ValueError(f"{name} must be finite")
    return s


def _pairwise_mpjpe(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(P, J, 3), (G, J, 3) checked arrays -> (P, G) MPJPE over common joints, inf where none."""
    both = np.isfinite(pred).all(axis=-1)[:, None] & np.isfinite(gt).all(axis=-1)[None]  # (P, G, J)
    with np.errstate(invalid="ignore"):  # inf - inf at missing joints; masked out
        diff = pred[:, None] - gt[None]  # (P, G, J, 3)
    dist = np.linalg.norm(np.where(both[..., None], diff, 0.0), axis=-1)
    count = both.sum(axis=-1)
    return np.where(count > 0, dist.sum(axis=-1) / np.maximum(count, 1), np.inf)


def _pelvis_distance(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(P, J, 3), (G, J, 3) -> (P, G) pelvis-to-pelvis distance, inf where a pelvis is missing."""
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(pred[:, None, PELVIS] - gt[None, :, PELVIS], axis=-1)
    return np.where(np.isfinite(d), d, np.inf)


class _People:
    """The frames of a multi-person sequence, checked and converted once (see the section note).

    Attributes: ``pred`` / ``gt``: lists of (P, J, 3) / (G, J, 3) float64; ``pred_ids`` /
    ``pred_scores``: lists of (P,) or None; ``gt_ids``: list of (G,) int64; ``num_joints`` (None if
    no frame says); ``identities``: sorted distinct GT ids; ``gt_index``: per frame (G,) index of
    each person's id in ``identities``.
    """

    def __init__(self, frames_pred, frames_gt, pred_ids=None, gt_ids=None, pred_scores=None):
        preds = _frame_list(frames_pred, "frames_pred")
        gts = _frame_list(frames_gt, "frames_gt")
        if len(preds) != len(gts):
            raise ValueError(f"frames_pred has {len(preds)} frames but frames_gt has {len(gts)}")
        pred = [_people_array(x, f"frames_pred[{f}]") for f, x in enumerate(preds)]
        gt = [_people_array(x, f"frames_gt[{f}]") for f, x in enumerate(gts)]
        joints = sorted({a.shape[1] for a in pred + gt if a is not None})
        if len(joints) > 1:
            raise ValueError(f"all poses must have the same number of joints, got J in {joints}")
        self.num_joints = joints[0] if joints else None
        empty = np.zeros((0, self.num_joints or 0, 3))
        self.pred = [empty if a is None else a for a in pred]
        self.gt = [empty if a is None else a for a in gt]
        self.pred_ids = self._per_frame(pred_ids, self.pred, "pred_ids", _as_ids)
        self.pred_scores = self._per_frame(pred_scores, self.pred, "pred_scores", _as_scores)
        if gt_ids is None:
            self.gt_ids = [np.arange(len(g), dtype=np.int64) for g in self.gt]
        else:
            self.gt_ids = self._per_frame(gt_ids, self.gt, "gt_ids", _as_ids)
        self.identities = np.unique(np.concatenate([np.zeros(0, np.int64), *self.gt_ids]))
        self.gt_index = [np.searchsorted(self.identities, ids) for ids in self.gt_ids]
        self._mpjpe: list[np.ndarray] | None = None

    @staticmethod
    def _per_frame(values, people: list[np.ndarray], name: str, convert) -> list[np.ndarray] | None:
        if values is None:
            return None
        values = _frame_list(values, name)
        if len(values) != len(people):
            raise ValueError(f"{name} has {len(values)} frames, expected {len(people)}")
        return [convert(v, len(a), f"{name}[{f}]") for f, (v, a) in enumerate(zip(values, people))]

    def __len__(self) -> int:
        return len(self.gt)

    @property
    def mpjpe(self) -> list[np.ndarray]:
        """Per frame the (P, G) ``pairwise_mpjpe`` (computed once)."""
        if self._mpjpe is None:
            self._mpjpe = [_pairwise_mpjpe(p, g) for p, g in zip(self.pred, self.gt)]
        return self._mpjpe

    def num_gt(self) -> int:
        return int(sum(len(g) for g in self.gt))

    def num_pred(self) -> int:
        return int(sum(len(p) for p in self.pred))

    def check_joints(self, joints, what: str) -> None:
        if (
            self.num_joints is not None
            and np.size(joints)
            and not (0 <= np.min(joints) and np.max(joints) < self.num_joints)
        ):
            raise ValueError(
                f"{what} needs joints {sorted(set(np.ravel(joints).tolist()))}, "
                f"the poses have J = {self.num_joints}"
            )


def _id_dict(identities: np.ndarray, values) -> dict[str, float]:
    return {str(int(i)): float(v) for i, v in zip(identities, values)}


def pairwise_mpjpe(pred, gt) -> np.ndarray:
    """MPJPE of every prediction against every ground-truth person of one frame.

    Args:
        pred: (P, J, 3), gt: (G, J, 3) (P or G may be 0); NaN = missing joint.
    Returns:
        (P, G) mean joint distance over the joints both poses have; inf where they have none.
    """
    return _People([pred], [gt]).mpjpe[0]


def _match(errors: np.ndarray, max_mpjpe: float):
    rows, cols = gated_assignment(errors, max_mpjpe)
    return rows, cols, errors[rows, cols]


def match_people(pred, gt, max_mpjpe: float = 500.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Optimal one-to-one matching of one frame's predictions to its ground-truth people.

    Only pairs with MPJPE (``pairwise_mpjpe``) below ``max_mpjpe`` and at least one common joint
    may match; of those, as many pairs as possible are made, with the least total MPJPE among such
    matchings (``assignment.gated_assignment``), not nearest-first.

    Args:
        pred: (P, J, 3), gt: (G, J, 3). max_mpjpe: the gate (may be inf).
    Returns:
        pred_index (M,), gt_index (M,) int (pred_index ascending) and their MPJPEs (M,).
    """
    max_mpjpe = _check_positive(max_mpjpe, "max_mpjpe", allow_inf=True)
    return _match(pairwise_mpjpe(pred, gt), max_mpjpe)


def _people_mpjpe(people: _People, max_mpjpe: float) -> dict:
    n = len(people.identities)
    sums, counts = np.zeros(n), np.zeros(n, dtype=np.int64)
    for errors, gt_index in zip(people.mpjpe, people.gt_index):
        _, cols, err = _match(errors, max_mpjpe)
        np.add.at(sums, gt_index[cols], err)
        np.add.at(counts, gt_index[cols], 1)
    total = int(counts.sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        per_identity = np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)
    return {
        "mpjpe": float(sums.sum() / total) if total else float("nan"),
        "matched_pairs": total,
        "per_identity": _id_dict(people.identities, per_identity),
    }


def people_mpjpe(frames_pred, frames_gt, gt_ids=None, *, max_mpjpe: float = 500.0) -> dict:
    """MPJPE of the people matched in each frame by ``match_people``.

    Args:
        frames_pred: F frames of (P, J, 3). frames_gt: F frames of (G, J, 3). gt_ids: F frames
            of (G,) int, or None (index in frame). max_mpjpe: matching gate.
    Returns:
        ``{"mpjpe": mean over all matched pairs of their MPJPE, "matched_pairs": int,
        "per_identity": {str(id): mean over that identity's matched pairs}}``; NaN where there is
        no matched pair.
    """
    max_mpjpe = _check_positive(max_mpjpe, "max_mpjpe", allow_inf=True)
    return _people_mpjpe(_People(frames_pred, frames_gt, gt_ids=gt_ids), max_mpjpe)


def _people_pcp(people: _People, alpha: float, limbs) -> dict:
    names = [str(limb[0]) for limb in limbs]
    start = np.array([limb[1] for limb in limbs], dtype=np.int64)
    end = np.array([limb[2] for limb in limbs], dtype=np.int64)
    people.check_joints(np.concatenate([start, end]), "PCP")
    n, num_limbs = len(people.identities), len(names)
    correct = np.zeros((n, num_limbs), dtype=np.int64)
    evaluated = np.zeros((n, num_limbs), dtype=np.int64)
    for pred, gt, errors, gt_index in zip(people.pred, people.gt, people.mpjpe, people.gt_index):
        g = len(gt)
        if g == 0:
            continue
        gs, ge = gt[:, start], gt[:, end]  # (G, L, 3)
        has_limb = np.isfinite(gs).all(axis=-1) & np.isfinite(ge).all(axis=-1)  # (G, L)
        if len(pred):
            best = np.argmin(errors, axis=0)  # (G,) the closest prediction of each person
            found = np.isfinite(errors[best, np.arange(g)])
            best_pose = pred[best]  # (G, J, 3)
        else:
            found = np.zeros(g, dtype=bool)
            best_pose = np.full_like(gt, np.nan)
        with np.errstate(invalid="ignore"):
            length = np.linalg.norm(gs - ge, axis=-1)
            err = 0.5 * (
                np.linalg.norm(best_pose[:, start] - gs, axis=-1)
                + np.linalg.norm(best_pose[:, end] - ge, axis=-1)
            )
            ok = has_limb & found[:, None] & (err <= alpha * length)  # NaN endpoints: not correct
        np.add.at(correct, gt_index, ok)
        np.add.at(evaluated, gt_index, has_limb)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_identity = np.where(
            evaluated.sum(1) > 0, correct.sum(1) / np.maximum(evaluated.sum(1), 1), np.nan
        )
        per_limb = np.where(evaluated.sum(0) > 0, correct.sum(0) / np.maximum(evaluated.sum(0), 1), np.nan)
    scored = np.isfinite(per_identity)
    return {
        "pcp": float(per_identity[scored].mean()) if scored.any() else float("nan"),
        "per_identity": _id_dict(people.identities, per_identity),
        "per_limb": dict(zip(names, per_limb.tolist())),
        "evaluated_limbs": int(evaluated.sum()),
    }


def people_pcp(
    frames_pred, frames_gt, gt_ids=None, *, alpha: float = 0.5, limbs: Sequence = PCP_LIMBS
) -> dict:
    """Percentage of correct parts as reported on Shelf / Campus (VoxelPose, mvpose).

    For each ground-truth person of each frame the prediction with the lowest MPJPE is taken (not
    one-to-one: two people may be scored against the same prediction); a limb (s, e) is correct if
    ``(|s_pred - s_gt| + |e_pred - e_gt|) / 2 <= alpha * |s_gt - e_gt|``. A limb is evaluated where
    both its ground-truth endpoints exist; a person without any prediction (none in the frame, or
    none sharing a joint) and a predicted endpoint that is NaN make it incorrect.

    Args:
        frames_pred, frames_gt, gt_ids: see ``people_mpjpe``. alpha: the PCP factor.
        limbs: (name, start joint, end joint) triples; default ``PCP_LIMBS`` (H36M-17).
    Returns:
        ``{"pcp": mean of the identities' PCP (the tables' "Average"), "per_identity": {str(id):
        correct / evaluated limbs over all its frames (the per-actor columns)}, "per_limb":
        {limb: fraction correct over everyone}, "evaluated_limbs": int}``; NaN where nothing was
        evaluated.
    """
    alpha = _check_positive(alpha, "alpha")
    return _people_pcp(_People(frames_pred, frames_gt, gt_ids=gt_ids), alpha, limbs)


def _threshold_key(threshold: float) -> str:
    return f"{float(threshold):g}"


def _people_ap(people: _People, thresholds, mpjpe_threshold: float) -> dict:
    # Every prediction of every frame with the MPJPE and global index of its closest GT person.
    closest, gt_of, offset = [], [], 0
    for errors in people.mpjpe:
        p, g = errors.shape
        if g:
            best = np.argmin(errors, axis=1)
            closest.append(errors[np.arange(p), best])
            gt_of.append(offset + best)
        else:
            closest.append(np.full(p, np.inf))
            gt_of.append(np.full(p, -1, dtype=np.int64))
        offset += g
    num_gt = offset
    closest = np.concatenate([np.zeros(0), *closest])
    gt_of = np.concatenate([np.zeros(0, np.int64), *gt_of])
    if people.pred_scores is None:
        order = np.arange(len(closest))
    else:
        order = np.argsort(-np.concatenate([np.zeros(0), *people.pred_scores]), kind="stable")
    closest, gt_of = closest[order], gt_of[order]
    rank = np.arange(1, len(closest) + 1)

    def true_positives(threshold: float) -> np.ndarray:
        # In score order, the first prediction within the threshold of a GT person takes it.
        candidates = np.flatnonzero(closest < threshold)
        _, first = np.unique(gt_of[candidates], return_index=True)
        tp = np.zeros(len(closest), dtype=bool)
        tp[candidates[first]] = True
        return tp

    nan = float("nan")
    ap, recall = {}, {}
    for threshold in thresholds:
        key = _threshold_key(threshold)
        tp = true_positives(threshold)
        if num_gt == 0:
            ap[key] = recall[key] = nan
            continue
        precision = np.cumsum(tp) / rank
        # Non-increasing from the right, summed over the recall steps (one per true positive).
        interpolated = np.maximum.accumulate(precision[::-1])[::-1]
        ap[key] = float(interpolated[tp].sum() / num_gt)
        recall[key] = float(tp.sum() / num_gt)
    tp = true_positives(mpjpe_threshold)
    return {
        "ap": ap,
        "recall": recall,
        "recall_at_mpjpe_threshold": float(tp.sum() / num_gt) if num_gt else nan,
        "mpjpe": float(closest[tp].mean()) if tp.any() else nan,
        "num_predictions": int(len(closest)),
        "num_gt": int(num_gt),
    }


def _check_thresholds(thresholds) -> tuple[float, ...]:
    return tuple(
        _check_positive(t, "every threshold") for t in np.ravel(np.asarray(thresholds, dtype=object))
    )


def average_precision(
    frames_pred,
    frames_gt,
    pred_scores=None,
    *,
    thresholds: Sequence[float] = AP_THRESHOLDS,
    mpjpe_threshold: float = 500.0,
) -> dict:
    """AP and recall at MPJPE thresholds, as VoxelPose reports them on CMU Panoptic.

    All predictions of all frames are ranked by score (descending; without scores, or on equal
    scores, in the order given: frame by frame, person by person). Each is assigned the
    ground-truth person of its frame with the smallest MPJPE (none if the frame has nobody, or
    nobody sharing a joint) and is a true positive at threshold K if that MPJPE is below K and no
    higher-ranked prediction took that person at K. Precision is made non-increasing from the right
    and summed over the recall steps: ``AP = sum over true positives of precision / num_gt``
    (VoxelPose's sum, without its 1e-5 guards).

    Args:
        frames_pred, frames_gt: see ``people_mpjpe``. pred_scores: F frames of (P,) finite
            scores, or None. thresholds: the K in mm. mpjpe_threshold: the K of the reported MPJPE.
    Returns:
        ``{"ap": {"25": ..}, "recall": {"25": ..} (TP / number of GT people), "mpjpe": mean
        MPJPE of the true positives at ``mpjpe_threshold`` (VoxelPose's "MPJPE"),
        "recall_at_mpjpe_threshold", "num_predictions", "num_gt"}``, keys ``f"{K:g}"``. AP and
        recall are NaN without ground truth (0 without predictions), the MPJPE without a true
        positive.
    """
    thresholds = _check_thresholds(thresholds)
    mpjpe_threshold = _check_positive(mpjpe_threshold, "mpjpe_threshold")
    people = _People(frames_pred, frames_gt, pred_scores=pred_scores)
    return _people_ap(people, thresholds, mpjpe_threshold)


def _people_tracking(people: _People, threshold: float, distance: str) -> dict:
    if distance not in TRACKING_DISTANCES:
        raise ValueError(f"distance must be one of {TRACKING_DISTANCES}, got {distance!r}")
    if people.pred_ids is None:
        raise ValueError("tracking needs pred_ids (the track id of every prediction)")
    if distance == "pelvis":
        people.check_joints([PELVIS], "the pelvis distance")
    tracks = np.unique(np.concatenate([np.zeros(0, np.int64), *people.pred_ids]))
    # together[GT identity, track]: frames where the two are within the threshold (for IDF1).
    together = np.zeros((len(people.identities), len(tracks)), dtype=np.int64)
    previous: dict[int, int] = {}  # GT id -> track id, matched in the previous frame
    last: dict[int, int] = {}  # GT id -> the last track it was matched to, ever
    history: dict[int, list[bool]] = {}  # GT id -> matched or not, in each frame it is present
    matches = fn = fp = switches = 0
    distance_sum = 0.0
    for f in range(len(people)):
        pred, gt = people.pred[f], people.gt[f]
        d = (people.mpjpe[f] if distance == "mpjpe" else _pelvis_distance(pred, gt)).T  # (G, P)
        gt_ids, track_ids = people.gt_ids[f].tolist(), people.pred_ids[f].tolist()
        within = d < threshold
        rows, cols = np.nonzero(within)
        np.add.at(together, (people.gt_index[f][rows], np.searchsorted(tracks, people.pred_ids[f][cols])), 1)
        # Keep last frame's correspondences that are still within the threshold, then match the
        # rest optimally (gated).
        column = {t: p for p, t in enumerate(track_ids)}
        track_of = np.full(len(gt_ids), -1, dtype=np.int64)  # matched prediction of each GT person
        for g, gid in enumerate(gt_ids):
            p = column.get(previous[gid]) if gid in previous else None
            if p is not None and within[g, p]:
                track_of[g] = p
        free_gt = np.flatnonzero(track_of < 0)
        free_pred = np.setdiff1d(np.arange(len(track_ids)), track_of[track_of >= 0])
        r, c = gated_assignment(d[np.ix_(free_gt, free_pred)], threshold)
        track_of[free_gt[r]] = free_pred[c]
        hit = track_of >= 0
        matched = int(hit.sum())
        matches += matched
        fn += len(gt_ids) - matched
        fp += len(track_ids) - matched
        distance_sum += float(d[np.flatnonzero(hit), track_of[hit]].sum())
        previous = {}
        for g in np.flatnonzero(hit).tolist():
            gid, tid = gt_ids[g], track_ids[track_of[g]]
            if gid in last and last[gid] != tid:
                switches += 1
            last[gid] = previous[gid] = tid
        for g, gid in enumerate(gt_ids):
            history.setdefault(gid, []).append(bool(hit[g]))
    fragmentations = mostly_tracked = mostly_lost = 0
    for tracked in map(np.asarray, history.values()):
        hits = np.flatnonzero(tracked)
        if hits.size:  # a fragmentation: tracked, then lost, inside its tracked span
            span = tracked[hits[0] : hits[-1] + 1]
            fragmentations += int((span[:-1] & ~span[1:]).sum())
        ratio = tracked.mean()
        mostly_tracked += int(ratio >= 0.8)
        mostly_lost += int(ratio < 0.2)
    # IDF1: the one-to-one GT identity <-> track matching with the most frames together. Plain
    # linear_sum_assignment on -frames (zero-count pairs add nothing): gated_assignment would make
    # as many pairs as possible first, which is not the most frames.
    r, c = linear_sum_assignment(-together.astype(np.float64))
    idtp = int(together[r, c].sum())
    num_gt, num_pred = people.num_gt(), people.num_pred()
    nan = float("nan")
    return {
        "mota": 1.0 - (fn + fp + switches) / num_gt if num_gt else nan,
        "motp": distance_sum / matches if matches else nan,
        "idf1": 2 * idtp / (num_gt + num_pred) if num_gt + num_pred else nan,
        "idp": idtp / num_pred if num_pred else nan,
        "idr": idtp / num_gt if num_gt else nan,
        "idtp": idtp,
        "idfp": num_pred - idtp,
        "idfn": num_gt - idtp,
        "matches": matches,
        "fn": fn,
        "fp": fp,
        "id_switches": switches,
        "fragmentations": fragmentations,
        "mostly_tracked": mostly_tracked,
        "mostly_lost": mostly_lost,
        "num_gt": num_gt,
        "num_predictions": num_pred,
        "num_gt_identities": len(people.identities),
        "num_track_ids": len(tracks),
    }


def tracking_metrics(
    frames_pred,
    frames_gt,
    pred_ids,
    gt_ids=None,
    *,
    threshold: float = 500.0,
    distance: str = "mpjpe",
) -> dict:
    """CLEAR MOT (Bernardin & Stiefelhagen 2008) and IDF1 (Ristani et al. 2016) of 3D tracks.

    A prediction and a GT person may match when their 3D distance is below ``threshold``:
    ``distance="mpjpe"`` (default; ``pairwise_mpjpe``) or ``"pelvis"`` (pelvis to pelvis; a missing
    pelvis never matches). In each frame a GT person keeps the track it was matched to in the
    previous frame if that track is present and within the threshold; the others are matched
    optimally (``gated_assignment``). Unmatched GT people are misses (FN), unmatched predictions
    false positives (FP); an identity switch is a GT person matched to another track id than the
    last one it was matched to (in any earlier frame). ``MOTA = 1 - (FN + FP + IDSW) / num_gt``;
    MOTP is the mean distance of the matches (mm). A fragmentation is a tracked -> untracked change
    of a GT identity between its first and last matched frame (frames where it is absent do not
    count); mostly tracked / lost: matched in >= 80% / < 20% of its frames.

    IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN) = 2 IDTP / (num_gt + num_predictions), where IDTP is
    the number of frames together (within the threshold) of the one-to-one matching between GT
    identities and track ids that maximises it; IDP = IDTP / num_predictions, IDR = IDTP / num_gt.

    Args:
        frames_pred, frames_gt, gt_ids: see ``people_mpjpe``. pred_ids: F frames of (P,) int
            track ids. threshold: mm. distance: "mpjpe" or "pelvis".
    Returns:
        dict with ``mota, motp, idf1, idp, idr`` (float, NaN when undefined: no GT, no match),
        ``idtp, idfp, idfn, matches, fn, fp, id_switches, fragmentations, mostly_tracked,
        mostly_lost, num_gt, num_predictions, num_gt_identities, num_track_ids`` (int).
    """
    threshold = _check_positive(threshold, "threshold")
    people = _People(frames_pred, frames_gt, pred_ids=pred_ids, gt_ids=gt_ids)
    return _people_tracking(people, threshold, distance)


def evaluate_people(
    frames_pred,
    frames_gt,
    pred_ids=None,
    gt_ids=None,
    pred_scores=None,
    *,
    max_mpjpe: float = 500.0,
    alpha: float = 0.5,
    pcp_limbs: Sequence | None = PCP_LIMBS,
    ap_thresholds: Sequence[float] = AP_THRESHOLDS,
    ap_mpjpe_threshold: float = 500.0,
    tracking_threshold: float = 500.0,
    tracking_distance: str = "mpjpe",
) -> dict:
    """All the multi-person metrics of this section in one flat, JSON-serialisable dict.

    Args:
        frames_pred: F frames of (P, J, 3). frames_gt: F frames of (G, J, 3).
        pred_ids: F frames of (P,) int track ids, or None (no tracking metrics).
        gt_ids: F frames of (G,) int identities, or None (each person's index in its frame).
        pred_scores: F frames of (P,) scores for the AP ranking, or None (order given).
        max_mpjpe: gate of ``people_mpjpe``. alpha, pcp_limbs: of ``people_pcp`` (``pcp_limbs=
        None``: no PCP, e.g. for another skeleton). ap_thresholds, ap_mpjpe_threshold: of
        ``average_precision``. tracking_threshold, tracking_distance: of ``tracking_metrics``.
    Returns:
        ``num_frames, num_gt, num_predictions, num_gt_identities``;
        ``mpjpe, matched_pairs, per_identity_mpjpe`` ({str(id): float}) from ``people_mpjpe``;
        ``pcp, per_identity_pcp, per_limb_pcp, evaluated_limbs`` from ``people_pcp``;
        ``ap@K, recall@K`` for each K, ``recall@M, mpjpe@M`` for M = ap_mpjpe_threshold (keys
        ``f"{K:g}"``: ``ap@25``, ``mpjpe@500``) from ``average_precision``; with ``pred_ids``
        also ``mota, motp, idf1, idp, idr, idtp, idfp, idfn, tracking_matches, fn, fp,
        id_switches, fragmentations, mostly_tracked, mostly_lost, num_track_ids`` from
        ``tracking_metrics``. Empty input gives zero counts and NaN metrics, never an error.
    """
    max_mpjpe = _check_positive(max_mpjpe, "max_mpjpe", allow_inf=True)
    alpha = _check_positive(alpha, "alpha")
    ap_thresholds = _check_thresholds(ap_thresholds)
    ap_mpjpe_threshold = _check_positive(ap_mpjpe_threshold, "ap_mpjpe_threshold")
    tracking_threshold = _check_positive(tracking_threshold, "tracking_threshold")
    if tracking_distance not in TRACKING_DISTANCES:
        raise ValueError(f"tracking_distance must be one of {TRACKING_DISTANCES}, got {tracking_distance!r}")
    people = _People(frames_pred, frames_gt, pred_ids=pred_ids, gt_ids=gt_ids, pred_scores=pred_scores)
    result: dict = {
        "num_frames": len(people),
        "num_gt": people.num_gt(),
        "num_predictions": people.num_pred(),
        "num_gt_identities": len(people.identities),
    }
    matched = _people_mpjpe(people, max_mpjpe)
    result.update(
        mpjpe=matched["mpjpe"],
        matched_pairs=matched["matched_pairs"],
        per_identity_mpjpe=matched["per_identity"],
    )
    if pcp_limbs is not None:
        pcp = _people_pcp(people, alpha, pcp_limbs)
        result.update(
            pcp=pcp["pcp"],
            per_identity_pcp=pcp["per_identity"],
            per_limb_pcp=pcp["per_limb"],
            evaluated_limbs=pcp["evaluated_limbs"],
        )
    ap = _people_ap(people, ap_thresholds, ap_mpjpe_threshold)
    for key, value in ap["ap"].items():
        result[f"ap@{key}"] = value
    for key, value in ap["recall"].items():
        result[f"recall@{key}"] = value
    top = _threshold_key(ap_mpjpe_threshold)
    result[f"recall@{top}"] = ap["recall_at_mpjpe_threshold"]
    result[f"mpjpe@{top}"] = ap["mpjpe"]
    if people.pred_ids is not None:
        tracking = _people_tracking(people, tracking_threshold, tracking_distance)
        for key in ("num_gt", "num_predictions", "num_gt_identities"):
            del tracking[key]
        tracking["tracking_matches"] = tracking.pop("matches")
        result.update(tracking)
    return result
