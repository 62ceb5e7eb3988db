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
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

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


def procrustes_align(pred, gt, mask) -> tuple[np.ndarray, np.ndarray]:
    """Align each predicted frame to its ground truth by a similarity (rotation, translation,
    isotropic scale; no reflection), fitted on the joints selected by ``mask``.

    Least squares as in Umeyama (1991), batched through one SVD of the (N, 3, 3) covariances.

    Args:
        pred, gt: (N, J, 3); values outside ``mask`` are ignored (may be NaN).
        mask: (N, J) bool, the joints used for the fit (and later for the error).
    Returns:
        aligned (N, J, 3) (NaN in frames that cannot be aligned) and ok (N,) bool: frames with at
        least 3 selected joints and a non-degenerate (not all coincident) prediction.
    """
    pred = _as_array(pred, "pred")
    gt = _as_array(gt, "gt")
    mask = np.asarray(mask, dtype=bool)
    if pred.ndim != 3 or pred.shape[-1] != 3 or gt.shape != pred.shape or mask.shape != pred.shape[:2]:
        raise ValueError(
            f"expected pred, gt (N, J, 3) and mask (N, J), got {pred.shape}, {gt.shape}, {mask.shape}"
        )
    w = mask.astype(np.float64)[..., None]  # (N, J, 1)
    p = np.where(w > 0, pred, 0.0)
    g = np.where(w > 0, gt, 0.0)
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
    aligned = scale[:, None, None] * np.einsum("nab,njb->nja", rot, pred - mu_p) + mu_g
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
