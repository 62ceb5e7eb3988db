"""Reference 3D skeletons of the vendored Pose2Sim trials, from their OpenPose detections.

    python -m lt_core.tools.reference3d --trial balancing --out out/reference/balancing

Per frame: the OpenPose BODY_25B people of the four views, the subject picked across views by
``lt_core.geometry.association.select_subject`` (tracked over frames), its 25 keypoints
undistorted and triangulated by the confidence-weighted DLT (OpenPose confidences as weights,
observations below ``--min-confidence`` dropped), then mapped to the 17 Human3.6M joints in 3D
(derived joints such as the pelvis are means of triangulated keypoints, exact in 3D, rather than
triangulations of 2D midpoints). Writes

- ``reference_<trial>.npz`` (``lt_core.datasets.markers.load_reference_npz``): ``points``
  (F, 17, 3) metres, world frame of the calibration (z up), NaN where not triangulated;
  ``reprojection_errors`` (F, V, 17) pixels (NaN: not observed); ``chosen`` (F, V) person
  index per view (-1: none); ``num_views`` (F,); ``camera_names``.
- ``reference_<trial>.trc`` (metres, 60 Hz) for OpenSim / Pose2Sim viewers.
- ``summary.json``: frames with a reference, reprojection error median / p90, chosen people.

Frames: the OpenPose files are numbered per camera; a frame is used when every camera has its
JSON and its video has the frame (the static trial has 12 JSON files per camera for 11 video
frames: the 12th has no image and is left out).
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
from pathlib import Path

import numpy as np

from lt_core.camera import load_rig
from lt_core.datasets.markers import save_reference_npz, save_trc
from lt_core.datasets.pose2sim import (
    BODY_25B_NAMES,
    BODY_25B_TO_H36M,
    TRIALS,
    demo_trial,
    load_openpose_folder,
    map_keypoints,
    mapping_matrix,
    openpose_to_h36m,
)
from lt_core.datasets.video import video_info
from lt_core.geometry.association import select_subject
from lt_core.skeleton import JOINT_NAMES

_TO_H36M = mapping_matrix(BODY_25B_NAMES, BODY_25B_TO_H36M)


def reference_for_trial(
    trial: str,
    *,
    calibration: str = "qca",
    cameras=None,
    min_confidence: float = 0.3,
    threshold: float = 0.1,
) -> dict:
    """Triangulate the subject of a vendored trial. Returns arrays and a summary (see module doc).

    ``calibration``: "qca" (the Qualisys file, read by ``load_qualisys_calibration``) or "toml"
    (Pose2Sim's conversion); they agree to 1e-9 px. ``cameras``: another rig of the trial's
    cameras (named as the lab's, metres) to triangulate with instead, e.g. a self-made one
    (``lt_core.tools.evaluate_calibration``).
    """
    info = demo_trial(trial)
    path = {"qca": info.calibration_qca, "toml": info.calibration_toml}[calibration]
    given = cameras is not None
    cameras = [c.with_unit("m") for c in cameras] if given else load_rig(path, unit="m")
    by_name = {c.name: c for c in cameras}
    names = list(info.camera_names)
    missing = [n for n in names if n not in by_name]
    if missing:
        raise ValueError(f"{path}: no calibration for cameras {missing}")
    cameras = [by_name[n] for n in names]
    detections = [load_openpose_folder(info.openpose[n]) for n in names]
    video_frames = [video_info(info.videos[n])["frame_count"] for n in names]
    num_frames = min(min(len(d) for d in detections), min(video_frames))

    V, J = len(names), len(JOINT_NAMES)
    points = np.full((num_frames, J, 3), np.nan)
    errors = np.full((num_frames, V, J), np.nan)
    errors_25 = np.full((num_frames, V, len(BODY_25B_NAMES)), np.nan)
    chosen = np.full((num_frames, V), -1)
    tracked = np.zeros(num_frames, dtype=bool)
    previous = None
    for f in range(num_frames):
        people = [d[f] for d in detections]  # per view (P_v, 25, 3)
        sel = select_subject(
            [p[..., :2] for p in people],
            [p[..., 2] for p in people],
            cameras,
            previous_3d=previous,
            min_confidence=min_confidence,
            threshold=threshold,
        )
        chosen[f], tracked[f] = sel.indices, sel.tracked
        if not sel.found:
            continue
        previous = sel.points_3d
        errors_25[f] = sel.reprojection_errors
        joints, _ = map_keypoints(sel.points_3d, sel.valid.astype(np.float64), _TO_H36M)
        points[f] = joints
        # Reprojection errors of the 17 joints against the chosen people's 17 joints (derived
        # 2D joints are 2D means: within a small fraction of a pixel of the projected 3D mean).
        for v in np.flatnonzero(sel.indices >= 0):
            uv, conf = openpose_to_h36m(people[v][sel.indices[v]])
            uv = np.where((conf >= min_confidence)[:, None], uv, np.nan)
            errors[f, v] = np.linalg.norm(cameras[v].project(joints) - uv, axis=-1)

    finite = errors[np.isfinite(errors)]
    finite_25 = errors_25[np.isfinite(errors_25)]
    complete = np.isfinite(points).all(-1)
    summary = {
        "trial": trial,
        "calibration": "given" if given else path.name,
        "cameras": names,
        "frames": int(num_frames),
        "frames_with_reference": int(complete.any(1).sum()),
        "frames_all_17_joints": int(complete.all(1).sum()),
        "reprojection_px": {
            "median": float(np.median(finite)) if finite.size else float("nan"),
            "p90": float(np.percentile(finite, 90)) if finite.size else float("nan"),
            "mean": float(finite.mean()) if finite.size else float("nan"),
            "per_view_median": {
                n: float(np.nanmedian(errors[:, v])) if np.isfinite(errors[:, v]).any() else float("nan")
                for v, n in enumerate(names)
            },
        },
        # The same over the 25 triangulated BODY_25B keypoints (the figure of a plain DLT check).
        "reprojection_px_body25b": {
            "median": float(np.median(finite_25)) if finite_25.size else float("nan"),
            "p90": float(np.percentile(finite_25, 90)) if finite_25.size else float("nan"),
        },
        "chosen_person_per_view": {
            n: {str(k): int(c) for k, c in sorted(collections.Counter(chosen[:, v].tolist()).items())}
            for v, n in enumerate(names)
        },
        "people_per_view": {
            n: {
                str(k): int(c) for k, c in sorted(collections.Counter(len(p) for p in d[:num_frames]).items())
            }
            for n, d in zip(names, detections, strict=True)
        },
        "tracked_frames": int(tracked.sum()),
        "min_confidence": min_confidence,
        "threshold": threshold,
    }
    return {
        "points": points,
        "reprojection_errors": errors,
        "chosen": chosen,
        "camera_names": names,
        "fps": info.fps,
        "summary": summary,
    }


def write_reference(result: dict, out: Path, trial: str) -> dict:
    """Write the npz, TRC and summary of ``reference_for_trial`` into ``out``; returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    npz, trc, summary = out / f"reference_{trial}.npz", out / f"reference_{trial}.trc", out / "summary.json"
    save_reference_npz(
        npz,
        result["points"],
        unit="m",
        fps=result["fps"],
        reprojection_errors=result["reprojection_errors"],
        chosen=result["chosen"],
        num_views=(result["chosen"] >= 0).sum(1),
        camera_names=np.array(result["camera_names"]),
    )
    save_trc(trc, result["points"], JOINT_NAMES, fps=result["fps"], unit="m", overwrite=True)
    summary.write_text(json.dumps(result["summary"], indent=2) + "\n", encoding="utf-8")
    return {"npz": npz, "trc": trc, "summary": summary}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lt_core.tools.reference3d", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--trial", choices=TRIALS, required=True)
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--calibration", choices=("qca", "toml"), default="qca")
    ap.add_argument(
        "--min-confidence", type=float, default=0.3, help="drop 2D keypoints below this (default 0.3)"
    )
    ap.add_argument(
        "--threshold", type=float, default=0.1, help="view support: median error / person size (default 0.1)"
    )
    args = ap.parse_args(argv)
    result = reference_for_trial(
        args.trial, calibration=args.calibration, min_confidence=args.min_confidence, threshold=args.threshold
    )
    paths = write_reference(result, Path(args.out), args.trial)
    s = result["summary"]
    r = s["reprojection_px"]
    print(
        f"{args.trial}: {s['frames_with_reference']}/{s['frames']} frames with a reference "
        f"({s['frames_all_17_joints']} with all 17 joints); reprojection median {r['median']:.2f} px, "
        f"p90 {r['p90']:.2f} px; chosen person per view: {s['chosen_person_per_view']}"
    )
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
