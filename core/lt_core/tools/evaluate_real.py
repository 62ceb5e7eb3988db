"""Real-footage evaluation: BlazePose 2D -> algebraic (DLT) and heatmap-volumetric 3D on the
vendored Pose2Sim trials, against the OpenPose reference (``lt_core.tools.reference3d``).

Subcommands::

    python -m lt_core.tools.evaluate_real chain --trial balancing     # run + cache the 2D stage
    python -m lt_core.tools.evaluate_real error-model                 # measure it on "static"
    python -m lt_core.tools.evaluate_real evaluate --trial balancing  # DLT vs volumetric

The 2D stage per view and frame: the BlazePose person detector on the letterboxed frame, for each
detection (at most ``max_people``) its ROI rendered as an exact pinhole crop with
``crop_rotated_view`` (centre undistorted, side and rotation of MediaPipe's ROI), the landmark model
on that crop; its 17 joints (``blazepose_to_h36m``) in the camera's pinhole image are the candidates
of ``select_subject``, which picks the person consistent across views. The chosen crops' heatmaps,
landmarks, visibilities and crop projection matrices are cached (``runs/real2d/<trial>.npz``).

Only the static trial is used to fit anything (the error model); the balancing trial is reported.
Videos narrower than the calibration (1080 vs 1088) are padded on the right with black.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np
import torch

from .. import pose2d as p2
from .. import skeleton
from ..camera import load_rig
from ..datasets.pose2sim import demo_trial
from ..datasets.video import VideoReader
from ..geometry import select_subject, triangulate_dlt
from ..metrics import evaluate_against_reference
from ..pipeline.preprocess import crop_rotated_view
from ..pose2d.evidence import CROP_TO_HEATMAP, DIRECT_JOINTS, joint_evidence, normalized_to_crop_pixels

__all__ = [
    "crop_to_image",
    "detect_rois",
    "error_model",
    "evaluate",
    "landmarks_in_crops",
    "run_chain",
]

CROP_SIZE = p2.LANDMARK_INPUT_SIZE
CACHE_DIR = Path("runs/real2d")
LIMB_NAMES = ("ankles", "knees", "hips", "wrists", "elbows", "shoulders")
# Left/right pairs of the direct joints (lt_core.skeleton indices), for swap detection.
PAIRS = tuple((j, skeleton.MIRROR[j]) for j in range(skeleton.NUM_JOINTS) if skeleton.MIRROR[j] > j)


def _frames(path: Path, width: int, height: int):
    """RGB frames of a video padded (right / bottom, black) to the calibration's size."""
    with VideoReader(path) as reader:
        for bgr in reader:
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            pad_w, pad_h = width - rgb.shape[1], height - rgb.shape[0]
            if pad_w or pad_h:
                rgb = cv2.copyMakeBorder(rgb, 0, max(pad_h, 0), 0, max(pad_w, 0), cv2.BORDER_CONSTANT)
            yield rgb


def detect_rois(rgb: np.ndarray, detector, max_people: int) -> torch.Tensor:
    """(P, 5) MediaPipe ROIs (cx, cy, w, h, rotation) in pixels (edge-based) of the people found."""
    roi, pad = p2.letterbox_roi(rgb.shape[:2])
    crop = p2.crop_rois(rgb, roi[None], p2.DETECTOR_INPUT_SIZE, border="zero")
    with torch.inference_mode():
        out = detector(p2.image_to_input(crop, (0.0, 1.0)))
    dets = p2.postprocess_detections(out["Identity"], out["Identity_1"], p2.ssd_anchors(), padding=pad)[0]
    if len(dets.scores) == 0:
        return torch.zeros(0, 5)
    kp = dets.keypoints[:max_people] * torch.tensor([rgb.shape[1], rgb.shape[0]], dtype=dets.keypoints.dtype)
    return p2.detection_to_roi(kp)


def landmarks_in_crops(rgb: np.ndarray, camera, rois: torch.Tensor, landmarker) -> dict:
    """Render each ROI as an exact pinhole crop and run the landmark model on it.

    Returns a dict of numpy arrays: ``proj`` (P, 3, 4) crop-pixel projection matrices, ``crop_K_turn``
    (P, 3, 3) the crop-pixel -> camera pinhole-pixel homography, ``landmarks`` (P, 39, 2) regressed,
    ``refined`` (P, 39, 2) MediaPipe-refined (crop-normalised), ``visibility`` (P, 39), ``flag`` (P,),
    ``heatmaps`` (P, 39, 64, 64) float16 logits, ``crops`` (P, 4) (centre x, y, side, angle).
    """
    pinhole = camera.undistorted()
    patches, proj, homs, params = [], [], [], []
    for cx, cy, w, _, rot in rois.tolist():
        # MediaPipe's pixel coordinates are edge-based; the cameras' have centres at integers.
        centre = camera.undistort_points(np.array([[cx - 0.5, cy - 0.5]]))[0]
        patch, crop_cam = crop_rotated_view(rgb, camera, centre, w, rot, CROP_SIZE)
        patches.append(patch)
        proj.append(crop_cam.projection_matrix)
        turn = crop_cam.R @ camera.R.T
        homs.append(pinhole.K @ turn.T @ np.linalg.inv(crop_cam.K))
        params.append([centre[0], centre[1], w, rot])
    with torch.inference_mode():
        o = landmarker(p2.image_to_input(np.stack(patches), (0.0, 1.0)))
    xyz, vis, _ = p2.decode_landmarks(o["Identity"])
    refined = p2.refine_landmarks_from_heatmap(xyz[..., :2], o["Identity_3"])
    return {
        "proj": np.stack(proj),
        "crop_to_pinhole": np.stack(homs),
        "landmarks": xyz[..., :2].numpy(),
        "refined": refined.numpy(),
        "visibility": vis.numpy(),
        "flag": o["Identity_1"].reshape(-1).numpy(),
        "heatmaps": _chw(o["Identity_3"]).numpy().astype(np.float16),
        "crops": np.array(params),
    }


def _chw(heatmaps: torch.Tensor) -> torch.Tensor:
    """The converted model gives (B, 39, 64, 64); the TFLite layout is (B, 64, 64, 39)."""
    return heatmaps if heatmaps.shape[1] == p2.NUM_LANDMARKS else heatmaps.permute(0, 3, 1, 2)


def crop_to_image(points_crop: np.ndarray, homography: np.ndarray) -> np.ndarray:
    """(..., J, 2) crop pixels -> (..., J, 2) pinhole image pixels through (..., 3, 3)."""
    hom = np.concatenate([points_crop, np.ones_like(points_crop[..., :1])], -1) @ np.swapaxes(
        homography, -1, -2
    )
    return hom[..., :2] / hom[..., 2:]


def _cameras(trial):
    # The TOML file holds metres without saying so: read it as metres, then convert to mm
    # (``unit="mm"`` would only relabel the numbers).
    by_name = {c.name: c.with_unit("mm") for c in load_rig(trial.calibration_toml, unit="m")}
    return [by_name[n] for n in trial.camera_names]


def run_chain(trial_name: str, *, max_people: int = 3, cache: Path | None = None, log=print) -> dict:
    """Run (or load from ``cache``) the 2D stage on every frame and view of a trial, choose the
    subject, and return per (frame, view) arrays of the chosen person (NaN / -1 where none)."""
    cache = cache or CACHE_DIR / f"{trial_name}.npz"
    if cache.exists():
        return dict(np.load(cache))
    torch.set_num_threads(max(1, min(2, torch.get_num_threads())))
    trial = demo_trial(trial_name)
    cameras = _cameras(trial)
    detector, landmarker = p2_models()
    readers = [_frames(trial.videos[n], c.width, c.height) for n, c in zip(trial.camera_names, cameras)]
    keys = ("proj", "crop_to_pinhole", "landmarks", "refined", "visibility", "flag", "heatmaps", "crops")
    rows: dict[str, list] = {k: [] for k in keys}
    chosen, people, dlt_subject = [], [], []
    previous = None
    t0 = time.perf_counter()
    for f, images in enumerate(zip(*readers)):
        per_view = []
        for rgb, cam in zip(images, cameras, strict=True):
            rois = detect_rois(rgb, detector, max_people)
            per_view.append(landmarks_in_crops(rgb, cam, rois, landmarker) if len(rois) else None)
        cands, confs = [], []
        for d in per_view:
            if d is None:
                cands.append(np.zeros((0, skeleton.NUM_JOINTS, 2)))
                confs.append(np.zeros((0, skeleton.NUM_JOINTS)))
                continue
            j, c = p2.blazepose_to_h36m(
                torch.from_numpy(d["refined"][:, :33]), torch.from_numpy(d["visibility"][:, :33])
            )
            cands.append(crop_to_image(normalized_to_crop_pixels(j.numpy()), d["crop_to_pinhole"]))
            confs.append(c.numpy())
        sel = select_subject(cands, confs, [c.undistorted() for c in cameras], previous, undistort=False)
        if sel.found:
            previous = sel.points_3d
        chosen.append(sel.indices)
        people.append([0 if d is None else len(d["flag"]) for d in per_view])
        dlt_subject.append(sel.points_3d)
        for v, d in enumerate(per_view):
            i = sel.indices[v]
            for k in keys:
                if d is not None and i >= 0:
                    rows[k].append(d[k][i])
                else:
                    shape = {
                        "proj": (3, 4), "crop_to_pinhole": (3, 3), "landmarks": (39, 2), "refined": (39, 2),
                        "visibility": (39,), "flag": (), "heatmaps": (39, 64, 64), "crops": (4,),
                    }[k]  # fmt: skip
                    rows[k].append(
                        np.full(shape, np.nan, dtype=np.float16 if k == "heatmaps" else np.float64)
                    )
        log(f"{trial_name} frame {f}: chosen {sel.indices.tolist()} ({time.perf_counter() - t0:.0f} s)")
    num_frames, num_views = len(chosen), len(cameras)
    out = {k: np.stack(v).reshape(num_frames, num_views, *np.shape(v[0])) for k, v in rows.items()}
    out["chosen"] = np.array(chosen)
    out["people"] = np.array(people)
    out["select_subject_3d"] = np.array(dlt_subject)
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(cache, **out)
    return out


def p2_models():
    from ..models.blazepose import load_pose_detector, load_pose_landmarker

    return load_pose_detector().eval(), load_pose_landmarker().eval()


def _project(proj: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(..., 3, 4) x (..., J, 3) -> (..., J, 2)."""
    hom = np.concatenate([points, np.ones_like(points[..., :1])], -1) @ np.swapaxes(proj, -1, -2)
    return hom[..., :2] / hom[..., 2:]


def _robust_std(x: np.ndarray, axis=None) -> np.ndarray:
    """1.4826 x median absolute deviation about the median (NaN ignored)."""
    med = np.nanmedian(x, axis=axis, keepdims=True)
    return 1.4826 * np.nanmedian(np.abs(x - med), axis=axis)


def _peak_stats(
    evidence: np.ndarray, centres_hm: np.ndarray, window: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude (max) and second-moment sigma of each (.., 64, 64) map around its maximum.

    sigma^2 = mean over x / y of sum(c d^2) / sum(c) over a (2 window + 1)^2 window at the
    argmax (the map minus its median, clipped at 0, so the flat background does not count)."""
    del centres_hm
    flat = evidence.reshape(*evidence.shape[:-2], -1)
    amp = flat.max(-1)
    arg = flat.argmax(-1)
    h, w = evidence.shape[-2:]
    r0, c0 = arg // w, arg % w
    d = np.arange(-window, window + 1)
    rows = np.clip(r0[..., None, None] + d[:, None], 0, h - 1)
    cols = np.clip(c0[..., None, None] + d[None, :], 0, w - 1)
    idx = rows * w + cols
    patch = np.take_along_axis(flat, idx.reshape(*idx.shape[:-2], -1), -1).reshape(idx.shape)
    patch = np.clip(patch - np.median(flat, -1)[..., None, None], 0, None)
    tot = patch.sum((-2, -1))
    dy, dx = np.meshgrid(d, d, indexing="ij")
    var = ((patch * dx**2).sum((-2, -1)) + (patch * dy**2).sum((-2, -1))) / (2 * np.maximum(tot, 1e-9))
    return amp, np.sqrt(var)


def error_model(trial_name: str = "static", out: Path | None = None) -> dict:
    """Measure the 2D stage's errors per joint on a trial (the static one), in body radii.

    The vendored static trial's OpenPose reference does not match its videos (it reprojects
    200-300 px away from the person in the frames), so the reference of each view is the
    leave-one-view-out DLT of the other views' BlazePose joints, projected into its crop."""
    chain = run_chain(trial_name)
    seen = np.isfinite(chain["proj"]).all((-2, -1))  # (F, V)
    num_frames, num_views = seen.shape
    proj = np.where(seen[..., None, None], chain["proj"], 0.0)
    lms = torch.from_numpy(np.nan_to_num(chain["landmarks"][..., :33, :]))
    vis = torch.from_numpy(np.nan_to_num(chain["visibility"][..., :33]))
    j_raw, c_bp = p2.blazepose_to_h36m(lms, vis)
    j_ref, _ = p2.blazepose_to_h36m(torch.from_numpy(np.nan_to_num(chain["refined"][..., :33, :])), vis)
    bp_crop = normalized_to_crop_pixels(j_raw.numpy())
    bp_refined = normalized_to_crop_pixels(j_ref.numpy())
    conf = np.where(seen[..., None], c_bp.numpy(), 0.0)
    # The reference of view v: the joints triangulated (visibility-weighted DLT) from the OTHER
    # views, projected into v's crop. (The trial's OpenPose reference does not match its videos,
    # see the report; leave-one-view-out needs no external reference. Its own error is part of
    # what is measured: the spreads are upper bounds.)
    loo = 1.0 - np.eye(num_views)  # (V_target, V_source) weights
    pts = torch.from_numpy(bp_crop).permute(0, 2, 1, 3)[:, None]  # (F, 1, 17, V, 2)
    w = torch.from_numpy(conf.transpose(0, 2, 1)[:, None] * loo[None, :, None])  # (F, Vt, 17, V)
    P = torch.from_numpy(proj)[:, None, None]  # (F, 1, 1, V, 3, 4)
    X_loo = triangulate_dlt(pts, P, w).points.numpy()  # (F, Vt, 17, 3)
    ref_crop = _project(proj, X_loo)  # (F, V, 17, 2)
    ref_crop = np.where(seen[..., None, None], ref_crop, np.nan)
    # The person's size: the largest distance of a reference joint from the pelvis in the crop.
    radius = np.nanmax(
        np.linalg.norm(ref_crop - ref_crop[..., skeleton.PELVIS : skeleton.PELVIS + 1, :], axis=-1), -1
    )
    err = (bp_crop - ref_crop) / radius[..., None, None]  # (F, V, 17, 2) in body radii
    dist = np.linalg.norm(err, axis=-1)
    swapped_err = (
        np.linalg.norm(bp_crop[..., list(skeleton.MIRROR), :] - ref_crop, axis=-1) / radius[..., None]
    )
    ok = np.isfinite(dist)

    # Gross errors: further than GROSS body radii; swaps: a left/right joint nearer its mirror's reference.
    gross_thr = 0.25
    per_joint = {}
    spread_all = _robust_std(err[ok.all(-1)].reshape(-1, 2)[:, 0])
    for j, name in enumerate(skeleton.JOINT_NAMES):
        m = ok[..., j]
        e = err[..., j, :][m]
        d = dist[..., j][m]
        inlier = d < gross_thr
        entry = {
            "samples": int(m.sum()),
            "bias_radii": np.round(np.median(e[inlier], 0), 4).tolist() if inlier.any() else None,
            "spread_radii": float(np.round(np.median(_robust_std(e[inlier], 0)), 4))
            if inlier.sum() > 2
            else None,
            "median_error_radii": float(np.round(np.median(d), 4)),
            "gross_rate": float(np.round((~inlier).mean(), 4)),
            "median_visibility": float(np.round(np.median(conf[..., j][m]), 3)),
        }
        if skeleton.MIRROR[j] != j:
            s = swapped_err[..., j][m]
            entry["swap_rate"] = float(np.round(((s < d) & (s < gross_thr) & (d > gross_thr)).mean(), 4))
        per_joint[name] = entry

    # Per view, all left/right pairs swapped at once (the typical BlazePose front/back confusion).
    lr = [j for j in range(17) if skeleton.MIRROR[j] != j]
    view_ok = ok[..., lr].all(-1)
    own = dist[..., lr].mean(-1)
    mirrored = swapped_err[..., lr].mean(-1)
    view_swap = (mirrored < own) & view_ok

    # Visibility vs error.
    direct = list(DIRECT_JOINTS)
    vis_d = conf[..., direct][ok[..., direct]]
    dist_d = dist[..., direct][ok[..., direct]]
    bins = [0.0, 0.5, 0.8, 0.95, 1.01]
    vis_table = []
    for lo, hi in zip(bins[:-1], bins[1:]):
        m = (vis_d >= lo) & (vis_d < hi)
        vis_table.append(
            {
                "visibility": [lo, min(hi, 1.0)],
                "samples": int(m.sum()),
                "median_error_radii": float(np.round(np.median(dist_d[m]), 4)) if m.any() else None,
                "gross_rate": float(np.round((dist_d[m] > gross_thr).mean(), 4)) if m.any() else None,
            }
        )

    # Heatmap peaks of the direct joints (sigmoid), and the pixel-grid check.
    hm = chain["heatmaps"].astype(np.float32)
    valid_views = seen
    ev = torch.sigmoid(torch.from_numpy(hm[valid_views][:, list(p2.evidence.DIRECT_LANDMARK)])).numpy()
    amp, sigma = _peak_stats(ev, None)
    vis_direct = conf[valid_views][:, direct]
    good = vis_direct > 0.5
    # Grid check: the heatmap's local centre of mass vs the regressed landmark, 64 x + b.
    lm = chain["landmarks"][valid_views][:, list(p2.evidence.DIRECT_LANDMARK)] * 64.0
    com = _local_com(ev)
    fit_mask = good & (amp > 0.5) & np.isfinite(com).all(-1)
    offset = np.median(com[fit_mask] - lm[fit_mask], 0)
    slope = [float(np.polyfit(lm[fit_mask][:, a], com[fit_mask][:, a], 1)[0]) for a in range(2)]
    refined_shift = np.median((bp_refined - bp_crop)[..., direct, :][ok[..., direct]], 0) / 4.0

    # Spread of the algebraic pelvis: the 3-view (leave-one-out) pelvis triangulations about
    # their mean, per axis (the 4-view estimate's error is smaller by about sqrt(3/4)).
    pel = X_loo[:, :, skeleton.PELVIS]  # (F, V, 3)
    pelvis_err = (pel - np.nanmean(pel, 1, keepdims=True)).reshape(-1, 3)

    amp_good = amp[good]
    result = {
        "trial": trial_name,
        "frames": int(num_frames),
        "views": int(seen.shape[1]),
        "crops_with_subject": int(seen.sum()),
        "units": "errors in body radii: the largest distance of a reference joint from the reference "
        "pelvis in the crop (the pipeline's crop side is 2.5 radii; x 25.6 = 64x64 heatmap pixels)",
        "median_body_radius_crop_px": float(np.round(np.nanmedian(radius), 2)),
        "gross_threshold_radii": gross_thr,
        "spread_radii_all_joints": float(np.round(np.median(spread_all), 4)),
        "per_joint": per_joint,
        "view_swap_rate": float(np.round(view_swap[view_ok].mean(), 4)),
        "view_swap_samples": int(view_ok.sum()),
        "visibility_vs_error": vis_table,
        "heatmap": {
            "samples": int(good.sum()),
            "sigma_hm": float(np.round(np.median(sigma[good]), 3)),
            "sigma_hm_iqr": np.round(np.percentile(sigma[good], [25, 75]), 3).tolist(),
            "amplitude_median": float(np.round(np.median(amp_good), 3)),
            "amplitude_iqr": np.round(np.percentile(amp_good, [25, 75]), 3).tolist(),
            "amplitude_low_visibility_median": float(np.round(np.median(amp[~good]), 3))
            if (~good).any()
            else None,
            "low_visibility_samples": int((~good).sum()),
            "amplitude_visibility_corr": float(
                np.round(np.corrcoef(amp.ravel(), vis_direct.ravel())[0, 1], 3)
            ),
        },
        "grid": {
            "samples": int(fit_mask.sum()),
            "heatmap_com_minus_64x": np.round(offset, 3).tolist(),
            "slope": np.round(slope, 4).tolist(),
            "offset_if_heatmap_px_is_crop_px_over_4": [-0.125, -0.125],
            "offset_if_exact_resize_grid": [-0.5, -0.5],
            "mediapipe_refined_minus_regressed_hm_px": np.round(refined_shift, 3).tolist(),
        },
        "pelvis_loo_spread_mm": {
            "samples": int(np.isfinite(pelvis_err).all(-1).sum()),
            "median_norm": float(np.round(np.nanmedian(np.linalg.norm(pelvis_err, axis=-1)), 1)),
            "per_axis_robust_std": np.round(_robust_std(pelvis_err, 0), 1).tolist(),
            "per_axis_median": np.round(np.nanmedian(pelvis_err, 0), 1).tolist(),
        },
    }
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=1) + "\n")
    return result


def _local_com(evidence: np.ndarray, window: int = 2) -> np.ndarray:
    """(..., 2) (x, y) centre of mass of each map in a (2 window + 1)^2 window at its argmax."""
    flat = evidence.reshape(*evidence.shape[:-2], -1)
    h, w = evidence.shape[-2:]
    arg = flat.argmax(-1)
    r0, c0 = arg // w, arg % w
    d = np.arange(-window, window + 1)
    rows = r0[..., None, None] + d[:, None] + 0 * d[None, :]
    cols = c0[..., None, None] + d[None, :] + 0 * d[:, None]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    idx = np.clip(rows, 0, h - 1) * w + np.clip(cols, 0, w - 1)
    c = np.take_along_axis(flat, idx.reshape(*idx.shape[:-2], -1), -1).reshape(idx.shape) * inside
    tot = c.sum((-2, -1))
    return np.stack([(c * cols).sum((-2, -1)) / tot, (c * rows).sum((-2, -1)) / tot], -1)


def evaluate(trial_name: str, weights: Path, out_dir: Path, aggregation: str | None = None) -> dict:
    """DLT (confidence weighted) vs the heatmap-volumetric net on a trial, against the reference."""
    from ..models.heatmap_volumetric import load_heatmap_volumetric
    from .reference3d import reference_for_trial

    chain = run_chain(trial_name)
    ref = reference_for_trial(trial_name)["points"] * 1000.0
    num_frames = min(len(ref), chain["proj"].shape[0])
    ref, chain = ref[:num_frames], {k: v[:num_frames] for k, v in chain.items()}
    seen = np.isfinite(chain["proj"]).all((-2, -1))
    F, V = seen.shape
    proj = torch.from_numpy(np.where(seen[..., None, None], chain["proj"], 0.0))
    lms = torch.from_numpy(np.nan_to_num(chain["landmarks"]))
    vis = torch.from_numpy(np.nan_to_num(chain["visibility"]))
    joints, conf = p2.blazepose_to_h36m(lms[..., :33, :], vis[..., :33])
    pts = torch.from_numpy(normalized_to_crop_pixels(joints.numpy()))
    w = torch.where(torch.from_numpy(seen)[..., None], conf, torch.zeros_like(conf))
    # The crops are exact pinhole views: their projections triangulate undistorted points.
    dlt = triangulate_dlt(pts.permute(0, 2, 1, 3), proj[:, None], w.permute(0, 2, 1)).points.double()

    model = load_heatmap_volumetric(weights, aggregation=aggregation).eval()
    hm = torch.from_numpy(np.nan_to_num(chain["heatmaps"].astype(np.float32)))
    evidence = joint_evidence(hm.flatten(0, 1), lms.flatten(0, 1), vis.flatten(0, 1)).unflatten(0, (F, V))
    proj_hm = CROP_TO_HEATMAP.to(proj.dtype) @ proj
    view_mask = torch.from_numpy(seen)
    pelvis = dlt[:, skeleton.PELVIS]
    has_pelvis = torch.isfinite(pelvis).all(-1)
    vol = torch.full((F, 17, 3), float("nan"), dtype=torch.float64)
    t0 = time.perf_counter()
    with torch.inference_mode():
        for s in range(0, F, 8):
            sl = slice(s, min(F, s + 8))
            o = model(
                evidence[sl],
                proj_hm[sl].float(),
                pelvis=torch.nan_to_num(pelvis[sl]).float(),
                view_mask=view_mask[sl] & has_pelvis[sl, None],
                confidences=w[sl].float(),
            )
            vol[sl] = o.keypoints_3d.double()
    seconds = time.perf_counter() - t0
    vol[~has_pelvis] = float("nan")
    res = {
        "trial": trial_name,
        "frames": int(F),
        "views": int(V),
        "views_with_subject": {str(k): int(v) for k, v in zip(*np.unique(seen.sum(1), return_counts=True))},
        "reference": "reference_for_trial (OpenPose BODY_25B, Pose2Sim calibration), metres -> mm",
        "joints": "the 10 limb joints (metrics.LIMB_JOINTS)",
        "weights": str(weights),
        "aggregation": model.volume_aggregation,
        "volumetric_seconds_per_frame": seconds / max(F, 1),
        "dlt": evaluate_against_reference(dlt.numpy(), ref),
        "volumetric": evaluate_against_reference(vol.numpy(), ref),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "real_footage.json").write_text(json.dumps(res, indent=1) + "\n")
    (out_dir / "real_footage.md").write_text(_markdown(res))
    return res


def _markdown(res: dict) -> str:
    """A short table of ``evaluate``'s result."""
    lines = [
        f"# Real footage: Pose2Sim {res['trial']} trial ({res['frames']} frames, {res['views']} cameras)",
        "",
        "Written by `python -m lt_core.tools.evaluate_real evaluate` (figures: `real_footage.json`).",
        "BlazePose 2D on exact pinhole crops, subject chosen by `select_subject`; errors against",
        f"{res['reference']}, on {res['joints']}, in mm. Views with the subject per frame: "
        f"{res['views_with_subject']}. Weights: `{Path(res['weights']).name}` ({res['aggregation']}).",
        "",
        "| method | median | mean | joints | failures |",
        "|---|---|---|---|---|",
    ]
    for key, name in (("dlt", "algebraic (confidence-weighted DLT)"), ("volumetric", "heatmap volumetric")):
        r = res[key]
        lines.append(f"| {name} | {r['median']:.1f} | {r['mean']:.1f} | {r['count']} | {r['failures']} |")
    header = "| joint | DLT median | DLT mean | volumetric median | volumetric mean |"
    lines += ["", header, "|---|---|---|---|---|"]
    for j, d in res["dlt"]["per_joint"].items():
        v = res["volumetric"]["per_joint"][j]
        lines.append(f"| {j} | {d['median']:.1f} | {d['mean']:.1f} | {v['median']:.1f} | {v['mean']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lt_core.tools.evaluate_real", description=__doc__.split("\n")[0]
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("chain")
    c.add_argument("--trial", default="balancing")
    e = sub.add_parser("error-model")
    e.add_argument("--out", type=Path, default=Path("docs/results/blazepose_error_model.json"))
    v = sub.add_parser("evaluate")
    v.add_argument("--trial", default="balancing")
    v.add_argument("--weights", type=Path, default=None)
    v.add_argument("--aggregation", default=None)
    v.add_argument("--out-dir", type=Path, default=Path("docs/results"))
    args = ap.parse_args(argv)
    torch.set_num_threads(2)
    if args.cmd == "chain":
        run_chain(args.trial)
    elif args.cmd == "error-model":
        print(json.dumps(error_model("static", args.out), indent=1))
    else:
        from ..models.heatmap_volumetric import DEFAULT_WEIGHTS

        res = evaluate(args.trial, args.weights or DEFAULT_WEIGHTS, args.out_dir, args.aggregation)
        print(json.dumps({k: res[k] for k in ("dlt", "volumetric")}, indent=1, default=str)[:3000])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
