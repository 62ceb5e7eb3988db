"""The paper's evaluation tables: run models on a Human3.6M-format dataset, per-action and
per-joint MPJPE, the camera-count sweep, and writers (Markdown, JSON, PNG plots).

Protocol (docs/REFERENCE_FORMATS.md): MPJPE absolute (world frame) and relative (both poses
minus the pelvis), mean over all joints; per action the two trials merged (``-1``/``-2``
dropped) and frame-weighted; the absolute error leaves out the frames with damaged ground truth
(S9 ``Greeting-2``, ``SittingDown-2``, ``Waiting-1``) when they are marked, the relative error
keeps every frame. The summary ``Average`` is the frame-weighted mean over all evaluated frames;
``MeanOfActionMeans`` is the unweighted mean of the action means.

Results layout (what ``evaluate_methods`` returns and the writers read)::

    {"methods": {name: evaluation_table(...)},
     "camera_sweep": {name: camera_sweep(...)}   # optional
     "meta": {...}}                               # optional, free-form
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from ..datasets.multiview import collate_multiview
from ..metrics import (
    AVERAGE_KEY,
    MEAN_OF_ACTIONS_KEY,
    _joint_names,
    count_failures,
    per_action_mpjpe,
    per_frame_errors,
    per_joint_mpjpe,
)
from ..skeleton import PELVIS

PELVIS_SOURCES = ("model", "gt")


@torch.no_grad()
def predict(
    model,
    dataset,
    *,
    batch_size: int = 4,
    device="cpu",
    view_subset: Sequence[int] | None = None,
    pelvis: str = "model",
    num_workers: int = 0,
):
    """Run ``model`` over every sample of ``dataset`` in order.

    Args:
        model: a triangulation model (``build_model``), called with the nets' common signature
            ``model(images, proj_matrices, pelvis=..., view_mask=...)``; must return an object
            with ``keypoints_3d`` (B, J, 3).
        dataset: Human3.6M-format multi-view dataset (samples as in ``datasets.multiview``).
        batch_size: samples per forward pass.
        device: torch device for the model's inputs (the model is not moved).
        view_subset: indices into each sample's views (the dataset's camera order) to keep;
            default all. A sample with none of those views present gets NaN predictions.
        pelvis: the cube centre of models that use one (the others ignore it): "model"
            (default) passes ``pelvis=None`` so the model centres its cube on its own estimate
            (the paper's evaluation: the algebraic model's pelvis); "gt" centres it on the
            ground-truth pelvis (an upper bound, not the paper's protocol).
    Returns:
        pred (N, J, 3), gt (N, J, 3) float64 numpy (gt NaN where not valid), valid (N, J) bool.
    """
    if pelvis not in PELVIS_SOURCES:
        raise ValueError(f"pelvis must be one of {PELVIS_SOURCES}, got {pelvis!r}")
    if not isinstance(batch_size, int) or isinstance(batch_size, bool) or batch_size < 1:
        raise ValueError(f"batch_size must be a positive integer, got {batch_size!r}")
    if view_subset is not None:
        view_subset = [int(v) for v in view_subset]
        if not view_subset or len(set(view_subset)) != len(view_subset) or min(view_subset) < 0:
            raise ValueError(f"view_subset must be distinct non-negative view indices, got {view_subset}")
    device = torch.device(device)
    was_training = getattr(model, "training", False)
    if hasattr(model, "eval"):
        model.eval()
    loader = DataLoader(
        dataset, batch_size=batch_size, shuffle=False, collate_fn=collate_multiview, num_workers=num_workers
    )
    preds, gts, valids = [], [], []
    try:
        for batch in loader:
            images, proj, mask = batch["images"], batch["proj_matrices"], batch["view_mask"]
            if view_subset is not None:
                if max(view_subset) >= images.shape[1]:
                    raise ValueError(
                        f"view_subset {view_subset} out of range for samples with {images.shape[1]} views"
                    )
                idx = torch.tensor(view_subset)
                images, proj, mask = images[:, idx], proj[:, idx], mask[:, idx]
            valid = batch["keypoints_valid"].bool()
            B, J = valid.shape
            pred = torch.full((B, J, 3), float("nan"), dtype=torch.float64)
            has_view = mask.any(dim=1)
            if has_view.any():
                sel = has_view.nonzero()[:, 0]
                centre = batch["pelvis"][sel].to(device) if pelvis == "gt" else None
                out = model(
                    images[sel].to(device),
                    proj[sel].to(device),
                    pelvis=centre,
                    view_mask=mask[sel].to(device),
                )
                pred[sel] = out.keypoints_3d.detach().double().cpu()
            gt = torch.where(valid[..., None], batch["keypoints_3d"].double(), torch.nan)
            preds.append(pred)
            gts.append(gt)
            valids.append(valid)
    finally:
        if was_training:
            model.train()
    if not preds:
        raise ValueError("dataset is empty: nothing to evaluate")
    return torch.cat(preds).numpy(), torch.cat(gts).numpy(), torch.cat(valids).numpy()


def _nan_to_none(x):
    return None if isinstance(x, float) and not math.isfinite(x) else x


def evaluation_table(
    pred, gt, valid, actions, damaged=None, *, root: int = PELVIS, joint_names: Sequence[str] | None = None
) -> dict:
    """The paper's table for one method.

    Args:
        pred, gt: (N, J, 3); valid: (N, J) (or None); actions: (N,) trial names per frame.
        damaged: (N,) bool, frames with damaged ground truth (``Human36MMultiView.damaged``):
            left out of every absolute number; None: no frame is left out.
    Returns:
        dict with ``mpjpe`` / ``mpjpe_relative`` (frame-weighted over all evaluated frames),
        ``mean_of_action_means`` / ``mean_of_action_means_relative``, ``per_action`` /
        ``per_action_relative`` ({action: error}, trials merged, no summary keys),
        ``per_action_frames`` ({action: frames in the absolute / relative means}),
        ``per_joint`` / ``per_joint_relative`` ({joint name: error}), ``num_frames``,
        ``num_damaged_frames``, ``counts`` / ``counts_relative`` (``metrics.count_failures``).
    """
    pred = np.asarray(pred.detach().cpu() if hasattr(pred, "detach") else pred, dtype=np.float64)
    if pred.ndim != 3 or pred.shape[-1] != 3:
        raise ValueError(f"pred must have shape (N, J, 3), got {pred.shape}")
    n = pred.shape[0]
    actions = np.asarray([str(a) for a in actions])
    if actions.shape != (n,):
        raise ValueError(f"actions must have one name per frame ({n}), got shape {actions.shape}")
    if damaged is None:
        damaged = np.zeros(n, dtype=bool)
    else:
        damaged = np.asarray(damaged)
        if damaged.shape != (n,):
            raise ValueError(f"damaged must have shape ({n},), got {damaged.shape}")
        damaged = damaged.astype(bool)
    frame_abs = per_frame_errors(pred, gt, valid)
    frame_abs = np.where(damaged, np.nan, frame_abs)
    frame_rel = per_frame_errors(pred, gt, valid, relative=True, root=root)
    abs_actions, abs_counts = per_action_mpjpe(frame_abs, actions, return_counts=True)
    rel_actions, rel_counts = per_action_mpjpe(frame_rel, actions, return_counts=True)
    summary = (AVERAGE_KEY, MEAN_OF_ACTIONS_KEY)
    keep = ~damaged
    names = _joint_names(pred.shape[1], joint_names)
    J = pred.shape[1]
    base = (
        np.ones((n, J), bool)
        if valid is None
        else np.nan_to_num(
            np.asarray(valid.detach().cpu() if hasattr(valid, "detach") else valid, dtype=np.float64).reshape(
                n, J
            )
        )
        != 0
    )
    valid_abs = base & keep[:, None]
    return {
        "num_frames": int(n),
        "num_damaged_frames": int(damaged.sum()),
        "mpjpe": abs_actions[AVERAGE_KEY],
        "mpjpe_relative": rel_actions[AVERAGE_KEY],
        "mean_of_action_means": abs_actions[MEAN_OF_ACTIONS_KEY],
        "mean_of_action_means_relative": rel_actions[MEAN_OF_ACTIONS_KEY],
        "per_action": {a: e for a, e in abs_actions.items() if a not in summary},
        "per_action_relative": {a: e for a, e in rel_actions.items() if a not in summary},
        "per_action_frames": {
            a: {"absolute": abs_counts[a]["frames"], "relative": rel_counts[a]["frames"]} for a in rel_counts
        },
        "per_joint": dict(zip(names, per_joint_mpjpe(pred, gt, valid_abs).tolist())),
        "per_joint_relative": dict(
            zip(names, per_joint_mpjpe(pred, gt, valid, relative=True, root=root).tolist())
        ),
        "counts": count_failures(pred, gt, valid_abs),
        "counts_relative": count_failures(pred, gt, valid, relative=True, root=root),
    }


def _dataset_meta(dataset):
    actions = getattr(dataset, "actions", None)
    if actions is None:
        raise ValueError(
            "dataset must have an 'actions' attribute (one trial name per sample), e.g. Human36MMultiView"
        )
    return list(actions), getattr(dataset, "damaged", None)


def evaluate_methods(
    methods: Mapping[str, torch.nn.Module],
    dataset,
    *,
    batch_size: int = 4,
    device="cpu",
    pelvis: str = "model",
    exclude_damaged: bool = True,
) -> dict:
    """``evaluation_table`` of each model on ``dataset``.

    Args:
        methods: {name: model}.
        dataset: one dataset for all, or {name: dataset} (models with different input sizes).
        exclude_damaged: leave the dataset's ``damaged`` frames out of the absolute numbers.
    Returns:
        ``{"methods": {name: table}}``.
    """
    if not methods:
        raise ValueError("methods must name at least one model")
    tables = {}
    for name, model in methods.items():
        ds = dataset[name] if isinstance(dataset, Mapping) else dataset
        actions, damaged = _dataset_meta(ds)
        pred, gt, valid = predict(model, ds, batch_size=batch_size, device=device, pelvis=pelvis)
        tables[name] = evaluation_table(pred, gt, valid, actions, damaged if exclude_damaged else None)
    return {"methods": tables}


def camera_sweep(
    model,
    dataset,
    views: Sequence[int] | None = None,
    subsets_per_count: int = 5,
    seed: int = 0,
    *,
    batch_size: int = 4,
    device="cpu",
    pelvis: str = "model",
    exclude_damaged: bool = True,
) -> dict:
    """MPJPE against the number of cameras, as in the paper's camera-scaling figure.

    For each count k in ``views`` (default 1..V, V = ``len(dataset.camera_names)``), up to
    ``subsets_per_count`` distinct camera subsets of size k are drawn at random (all of them when
    there are fewer), the model is evaluated on each, and the mean / std over subsets reported.
    With one camera the absolute position is not observable (depth is ambiguous): only
    ``mpjpe_relative`` is meaningful there; ``mpjpe`` is reported too but says little.

    A model that cannot triangulate from k views (the algebraic DLT needs 2) returns NaN
    there: those joints are failures (``failed_joints``, summed over subsets; relative metric
    policy) and a count whose every subset failed has NaN means.

    Returns:
        {k: {"mpjpe_mean", "mpjpe_std", "mpjpe_relative_mean", "mpjpe_relative_std",
             "subsets": [[camera indices], ...], "mpjpe": [...], "mpjpe_relative": [...],
             "failed_joints": int}}
    """
    num_views = len(getattr(dataset, "camera_names", []) or [])
    if num_views < 1:
        raise ValueError("dataset must have 'camera_names' (the views of each sample)")
    views = list(range(1, num_views + 1)) if views is None else [int(k) for k in views]
    bad = [k for k in views if not 1 <= k <= num_views]
    if bad:
        raise ValueError(f"views: counts {bad} are outside 1..{num_views}")
    if not isinstance(subsets_per_count, int) or subsets_per_count < 1:
        raise ValueError(f"subsets_per_count must be a positive integer, got {subsets_per_count!r}")
    actions, damaged = _dataset_meta(dataset)
    rng = np.random.default_rng(seed)
    result = {}
    for k in views:
        combos = list(itertools.combinations(range(num_views), k))
        chosen = rng.choice(len(combos), size=min(subsets_per_count, len(combos)), replace=False)
        subsets = [list(combos[i]) for i in sorted(chosen)]
        absolute, relative, failed = [], [], 0
        for subset in subsets:
            pred, gt, valid = predict(
                model, dataset, batch_size=batch_size, device=device, view_subset=subset, pelvis=pelvis
            )
            table = evaluation_table(pred, gt, valid, actions, damaged if exclude_damaged else None)
            absolute.append(table["mpjpe"])
            relative.append(table["mpjpe_relative"])
            failed += table["counts_relative"]["failed_joints"]
        result[k] = {
            "mpjpe_mean": float(np.mean(absolute)),
            "mpjpe_std": float(np.std(absolute)),
            "mpjpe_relative_mean": float(np.mean(relative)),
            "mpjpe_relative_std": float(np.std(relative)),
            "subsets": subsets,
            "mpjpe": absolute,
            "mpjpe_relative": relative,
            "failed_joints": int(failed),
        }
    return result


# ----------------------------------------------------------------------------------------- writers


def _target(path, overwrite: bool) -> Path:
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists: pass overwrite=True (CLI: --overwrite) to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _check_results(results) -> dict:
    if (
        not isinstance(results, Mapping)
        or not isinstance(results.get("methods"), Mapping)
        or not results["methods"]
    ):
        raise ValueError("results must be a dict with a non-empty 'methods' mapping (see evaluate_methods)")
    return results["methods"]


def _fmt(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.1f}"


def write_markdown(results: dict, path, *, overwrite: bool = False) -> Path:
    """Tables in the paper's layout (methods as rows, actions as columns, mm)."""
    methods = _check_results(results)
    path = _target(path, overwrite)
    actions = sorted({a for t in methods.values() for a in t["per_action_relative"]})
    lines = ["# Evaluation", ""]
    for title, key, avg in (
        ("MPJPE relative to the pelvis (mm)", "per_action_relative", "mpjpe_relative"),
        ("MPJPE absolute, damaged frames excluded (mm)", "per_action", "mpjpe"),
    ):
        lines += [
            f"## {title}",
            "",
            "| Method | " + " | ".join(actions) + " | Avg |",
            "|---" * (len(actions) + 2) + "|",
        ]
        for name, t in methods.items():
            cells = [_fmt(t[key].get(a)) for a in actions]
            lines.append(f"| {name} | " + " | ".join(cells) + f" | {_fmt(t[avg])} |")
        lines.append("")
    lines.append("Avg: frame-weighted over all evaluated frames; trials of an action merged.")
    lines.append("")
    joints = list(next(iter(methods.values()))["per_joint_relative"])
    lines += [
        "## Per joint, relative (mm)",
        "",
        "| Joint | " + " | ".join(methods) + " |",
        "|---" * (len(methods) + 1) + "|",
    ]
    for j in joints:
        lines.append(
            f"| {j} | " + " | ".join(_fmt(t["per_joint_relative"].get(j)) for t in methods.values()) + " |"
        )
    lines.append("")
    sweep = results.get("camera_sweep") or {}
    if sweep:
        lines += [
            "## Camera sweep (mean ± std over camera subsets, mm)",
            "",
            "| Method | Cameras | Subsets | Relative | Absolute | Failed joints |",
            "|---|---|---|---|---|---|",
        ]
        for name, by_count in sweep.items():
            for k, r in by_count.items():
                lines.append(
                    f"| {name} | {k} | {len(r['subsets'])} | {_fmt(r['mpjpe_relative_mean'])} ± "
                    f"{_fmt(r['mpjpe_relative_std'])} | {_fmt(r['mpjpe_mean'])} ± {_fmt(r['mpjpe_std'])} | "
                    f"{r.get('failed_joints', 0)} |"
                )
        lines += [
            "",
            "With one camera only the relative error is meaningful (absolute depth is not observable); "
            "'-': no joint evaluated (e.g. a triangulation that needs two views).",
            "",
        ]
    path.write_text("\n".join(lines))
    return path


def _jsonable(x):
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _nan_to_none(float(x))
    return x


def write_json(results: dict, path, *, overwrite: bool = False) -> Path:
    """Results as strict JSON (NaN written as null; camera counts become string keys)."""
    _check_results(results)
    path = _target(path, overwrite)
    path.write_text(json.dumps(_jsonable(results), indent=2, allow_nan=False))
    return path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_camera_sweep(results: dict, path, *, overwrite: bool = False) -> Path:
    """PNG: relative (solid) and absolute (dashed) MPJPE against the number of cameras."""
    sweep = results.get("camera_sweep") if isinstance(results, Mapping) else None
    if not sweep:
        raise ValueError("results has no 'camera_sweep' to plot (run camera_sweep / lt-eval --sweep)")
    path = _target(path, overwrite)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    for name, by_count in sweep.items():
        ks = sorted(by_count, key=int)
        x = [int(k) for k in ks]
        for key, style, label in (("mpjpe_relative", "-o", "relative"), ("mpjpe", "--s", "absolute")):
            mean = np.array([by_count[k][f"{key}_mean"] for k in ks], dtype=float)
            std = np.array([by_count[k][f"{key}_std"] for k in ks], dtype=float)
            ax.errorbar(x, mean, yerr=std, fmt=style, capsize=3, label=f"{name} ({label})")
    ax.set_xticks(sorted({int(k) for by_count in sweep.values() for k in by_count}))
    ax.set_xlabel("number of cameras")
    ax.set_ylabel("MPJPE (mm)")
    ax.set_title("MPJPE vs cameras (1 camera: only relative is meaningful)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=100)
    plt.close(fig)
    return path


def plot_per_joint(results: dict, path, *, overwrite: bool = False) -> Path:
    """PNG: grouped bars of the relative per-joint MPJPE of each method."""
    methods = _check_results(results)
    path = _target(path, overwrite)
    plt = _pyplot()
    joints = list(next(iter(methods.values()))["per_joint_relative"])
    fig, ax = plt.subplots(figsize=(max(6, 0.5 * len(joints)), 4))
    width = 0.8 / len(methods)
    for i, (name, t) in enumerate(methods.items()):
        values = [
            np.nan if t["per_joint_relative"].get(j) is None else t["per_joint_relative"][j] for j in joints
        ]
        ax.bar(np.arange(len(joints)) + i * width, values, width, label=name)
    ax.set_xticks(np.arange(len(joints)) + 0.4 - width / 2)
    ax.set_xticklabels(joints, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("MPJPE relative (mm)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, format="png", dpi=100)
    plt.close(fig)
    return path
