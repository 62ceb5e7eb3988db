"""Judge a person calibration of the vendored Pose2Sim lab against the lab's own (Qualisys) rig.

    python -m lt_core.tools.evaluate_calibration --trial balancing --stature 1.72 \\
        --out docs/results/calibration/person_balancing

Unless ``--rig`` names a rig made already, the rig is made first exactly as a user makes it:
``lt-calibrate extrinsics --method person`` on the trial's four videos with the Qualisys
intrinsics (their extrinsics ignored), into ``<out>_rig/``. The lab's extrinsics are themselves
loose (its own triangulation of the trial's OpenPose 2D leaves ~12 px), so the rig is judged by an
independent 2D detector as well as against the lab:

- **OpenPose reprojection**: the trial's OpenPose 2D (which the calibration never sees),
  triangulated with each rig by ``lt_core.tools.reference3d``: the median reprojection error.
- **Relative rotations** of every camera pair against the lab's (degrees), and their median.
- **The similarity to the lab** (``lt_core.calibration.rig.rig_similarity``, fitted to the camera
  centres and axes): the rig's scale against the lab's (per cent), the camera centres' distances
  after it (mm), how far the rig's Z (up) is from the lab's (degrees) and where its floor is.
- **The default pipeline** on the trial with the rig laid onto the lab's frame by that similarity
  vs with the lab's rig: the limb error against the lab-made reference (``evaluate_footage``).
  The lab's own rig is off by about a degree, which moves a person 3 m away by ~5 cm, so the
  error is given twice: with the rig laid on the lab's by its cameras, and after one similarity
  for the whole trial fitted from the pipeline's skeletons to the reference (a rig that is
  right up to the choice of its world frame then scores as the lab's does).

Writes ``<out>.json`` and ``<out>.md``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from lt_core.calibration.rig import relative_rotation_errors, rig_similarity, transform_rig
from lt_core.camera import load_rig
from lt_core.datasets.pose2sim import TRIALS, demo_trial
from lt_core.metrics import LIMB_JOINTS, fit_similarity
from lt_core.tools.evaluate_footage import default_methods, run_method, subject_of, summarize
from lt_core.tools.reference3d import reference_for_trial


def make_rig(trial: str, out_dir: Path, stature: float | None, extra: list[str]) -> Path:
    """The person calibration of ``trial`` by the ``lt-calibrate`` CLI; returns the rig file."""
    from lt_core.tools.calibrate import main as calibrate

    info = demo_trial(trial)
    argv = ["extrinsics", "--method", "person", "--intrinsics", str(info.calibration_toml)]
    argv += ["--out", str(out_dir), "--force"] + ([] if stature is None else ["--stature", str(stature)])
    argv += extra + [f"{name}={info.videos[name]}" for name in info.camera_names]
    status = calibrate(argv)
    if status not in (0, 1):
        raise SystemExit(f"lt-calibrate failed (status {status})")
    return out_dir / "rig.toml"


def compare_rigs(cameras, lab) -> dict:
    """The geometric comparison of a rig with the lab's (module docstring)."""
    rel = relative_rotation_errors(cameras, lab)
    s, R, t = rig_similarity(cameras, lab)
    aligned = transform_rig(cameras, s, R, t)
    centre_mm = {c.name: 1000.0 * float(np.linalg.norm(c.center - g.center)) for c, g in zip(aligned, lab)}
    up = R @ np.array([0.0, 0.0, 1.0])
    return {
        "relative_rotation_deg": rel,
        "relative_rotation_median_deg": float(np.median(list(rel.values()))),
        "relative_rotation_max_deg": float(max(rel.values())),
        "scale_error_percent": 100.0 * (1.0 / s - 1.0),
        "centre_error_mm": centre_mm,
        "centre_error_median_mm": float(np.median(list(centre_mm.values()))),
        "up_error_deg": float(np.degrees(np.arccos(np.clip(up[2], -1.0, 1.0)))),
        "floor_height_in_lab_m": float(t[2]),
        "aligned": aligned,
    }


def _laid_on(run: dict, reference: np.ndarray, num_views: int) -> dict:
    """``run`` with every skeleton moved by the one similarity that best lays its subject's limb
    joints, over all frames, onto the reference's (Umeyama)."""
    points = subject_of(run, reference, num_views)["points"][:, list(LIMB_JOINTS)]
    target = reference[: len(points)][:, list(LIMB_JOINTS)]
    both = np.isfinite(points).all(-1) & np.isfinite(target).all(-1)
    s, R, t, _ = fit_similarity(points.reshape(1, -1, 3), target.reshape(1, -1, 3), both.reshape(1, -1))
    moved = [[(s[0] * p[0] @ R[0].T + t[0], *p[1:]) for p in frame] for frame in run["people"]]
    return {**run, "people": moved}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lt_core.tools.evaluate_calibration", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--trial", choices=TRIALS, default="balancing")
    ap.add_argument("--rig", type=Path, help="a rig made already (default: make it with lt-calibrate)")
    ap.add_argument("--stature", type=float, help="passed to lt-calibrate --stature")
    ap.add_argument("--no-pipeline", action="store_true", help="skip the default pipeline's runs")
    ap.add_argument("--out", type=Path, required=True, help="output path without extension")
    args, extra = ap.parse_known_args(argv)
    info = demo_trial(args.trial)
    names = list(info.camera_names)
    lab_by_name = {c.name: c for c in load_rig(info.calibration_toml, unit="m")}
    lab = [lab_by_name[n] for n in names]
    rig_path = args.rig or make_rig(args.trial, args.out.parent / f"{args.out.name}_rig", args.stature, extra)
    mine_by_name = {c.name: c.with_unit("m") for c in load_rig(rig_path, unit="m")}
    mine = [mine_by_name[n] for n in names]

    geometry = compare_rigs(mine, lab)
    aligned = geometry.pop("aligned")
    openpose = {}
    for label, cams in (("lab", lab), ("self", mine)):
        summary = reference_for_trial(args.trial, cameras=cams)["summary"]
        openpose[label] = {
            "median_px": summary["reprojection_px"]["median"],
            "median_px_body25b": summary["reprojection_px_body25b"]["median"],
            "per_view_median_px": summary["reprojection_px"]["per_view_median"],
            "frames": summary["frames_with_reference"],
        }
    pipeline = {}
    if not args.no_pipeline:
        reference = reference_for_trial(args.trial)["points"] * 1000.0
        name, config = next(iter(default_methods().items()))
        for label, cams in (("lab", lab), ("self (aligned to the lab)", aligned)):
            print(f"[evaluate_calibration] {name} with the {label} rig ...", flush=True)
            cams_mm = [c.with_unit("mm") for c in cams]
            run = run_method(config, [info.videos[n] for n in names], cams_mm, len(reference))
            runs = {label: run}
            if label != "lab":
                runs["self (one similarity for the trial)"] = _laid_on(run, reference, len(names))
            for key, r in runs.items():
                row = summarize(name, r, reference, cams_mm)
                pipeline[key] = {
                    k: row[k] for k in ("limb_median_mm", "limb_mean_mm", "frames_with_skeleton")
                }
    result = {
        "trial": args.trial,
        "rig": str(rig_path),
        "stature_m": args.stature,
        **geometry,
        "openpose_reprojection": openpose,
        "pipeline": pipeline,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    text = markdown(result)
    args.out.with_suffix(".md").write_text(text)
    print(text)
    return 0


def markdown(r: dict) -> str:
    op = r["openpose_reprojection"]
    lines = [
        f"# Person calibration of the Pose2Sim lab, {r['trial']} trial, against the lab's Qualisys rig",
        "",
        "| figure | self-made rig | lab (Qualisys) |",
        "|---|---|---|",
        f"| OpenPose 2D triangulated, median reprojection, 25 keypoints / 17 joints (px) | "
        f"{op['self']['median_px_body25b']:.2f} / {op['self']['median_px']:.2f} | "
        f"{op['lab']['median_px_body25b']:.2f} / {op['lab']['median_px']:.2f} |",
        f"| relative rotation to the lab's, median / max over pairs (deg) | "
        f"{r['relative_rotation_median_deg']:.2f} / {r['relative_rotation_max_deg']:.2f} | 0 |",
        f"| scale against the lab's (%) | {r['scale_error_percent']:+.2f} | 0 |",
        f"| camera centres after the similarity fit, median (mm) | {r['centre_error_median_mm']:.0f} | 0 |",
        f"| Z (up) against the lab's (deg) | {r['up_error_deg']:.2f} | 0 |",
        f"| floor height in the lab's frame (m) | {r['floor_height_in_lab_m']:+.3f} | 0 |",
    ]
    if r["pipeline"]:
        lab = r["pipeline"]["lab"]
        for key, how in (
            ("self (aligned to the lab)", "rig laid on the lab's by its cameras"),
            ("self (one similarity for the trial)", "one similarity for the trial"),
        ):
            mine = r["pipeline"][key]
            lines.append(
                f"| default pipeline, limb median / mean (mm), {how} | {mine['limb_median_mm']:.1f} / "
                f"{mine['limb_mean_mm']:.1f} | {lab['limb_median_mm']:.1f} / {lab['limb_mean_mm']:.1f} |"
            )
    lines += ["", "Per pair, relative rotation to the lab's (deg): " + ", ".join(
        f"{k} {v:.2f}" for k, v in r["relative_rotation_deg"].items())]  # fmt: skip
    lines += ["", "Per camera, centre after the fit (mm): " + ", ".join(
        f"{k} {v:.0f}" for k, v in r["centre_error_mm"].items())]  # fmt: skip
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
