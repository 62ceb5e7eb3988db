"""Score pipelines on real multi-camera footage against a reference 3D.

    python -m lt_core.tools.evaluate_footage --trial balancing --out docs/results/real_footage_pipeline

For each method (a ``PipelineConfig``: by default the default pipeline
``config/pipeline/default.yaml``, algebraic then volumetric; its algebraic stage alone; its
volumetric net without the fine stage; the RANSAC + Huber baseline on the same 2D joints; the plain
BlazePose + DLT: no confidence weights, no swap repair) the trial's frames go through
``PosePipeline.process(images, cameras, color_order="bgr")`` exactly as a user calls it, one frame
after the other (tracking on). Reported: the error on the 10 limb joints (median / mean, mm, and
per joint) against the reference (``lt_core.tools.reference3d``: OpenPose's 2D of the same
footage triangulated by the project), frames with a skeleton, the share of views whose 2D joints
are far from the reference reprojected (another person chosen, or a mirrored view), and the time
per frame (tracked frames and detector frames apart), and the limb error again over the frames
after :data:`TUNING_FRAMES` (the frames before were looked at while designing the volumetric
net's fine stage; the later ones were not). Writes ``<out>.json`` and ``<out>.md``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from lt_core.camera import load_rig
from lt_core.datasets.pose2sim import TRIALS, demo_trial
from lt_core.datasets.video import VideoReader
from lt_core.metrics import LIMB_JOINTS, evaluate_against_reference
from lt_core.pipeline import PipelineConfig, PosePipeline

REPO_ROOT = Path(__file__).resolve().parents[3]
DEFAULT_CONFIG = REPO_ROOT / "config" / "pipeline" / "default.yaml"
# A view is "off the subject" when its 2D joints are this far from the reference reprojected
# (median over the joints, as a fraction of the person's image height): another person or a
# mirrored reading, not the 2D stage's usual spread (a few % of the height).
OFF_SUBJECT = 0.15
# The balancing trial's first 30 frames served as tuning frames for the fine stage of the BlazePose
# volumetric net (heatmaps or 2D joints as its evidence); the report also scores the 70 after them.
TUNING_FRAMES = 30
# The person whose mean joint error to the reference is below this is the subject (the others are
# other people, or a second skeleton of the subject: a split, which must not happen).
SUBJECT_GATE_MM = 300.0


def default_methods() -> dict[str, PipelineConfig]:
    """The default pipeline (algebraic then volumetric), its stages alone and the baselines on its
    2D stage."""
    default = PipelineConfig.from_yaml(DEFAULT_CONFIG)

    def variant(model: str, **overrides) -> PipelineConfig:
        return PipelineConfig.from_mapping({**vars(default), "model": model, "model_overrides": overrides})

    plain = {"use_confidences": False, "fix_left_right_swaps": False, "min_view_confidence": 0.0}
    return {
        f"default ({default.model})": default,
        "algebraic alone (blazepose_alg)": variant("blazepose_alg"),
        "volumetric, coarse stage only": variant("blazepose_vol_softmax", fine_cube_side=0.0),
        "RANSAC + Huber (blazepose_ransac)": variant("blazepose_ransac"),
        "plain BlazePose + DLT": variant("blazepose_alg", **plain),
    }


def run_method(config: PipelineConfig, videos: list[Path], cameras, num_frames: int) -> dict:
    """Every frame through a fresh pipeline: per frame every valid person's (J, 3) joints, (V, J, 2)
    2D, track id and crop source, and the time."""
    pipeline = PosePipeline(config)
    readers = [VideoReader(v) for v in videos]
    people, times_ms, statuses = [], [], []
    try:
        for _ in range(num_frames):
            images = [r.read() for r in readers]
            t0 = time.perf_counter()
            result = pipeline.process(images, cameras, color_order="bgr")
            times_ms.append(1000.0 * (time.perf_counter() - t0))
            people.append(
                [(p.keypoints_3d, p.keypoints_2d, p.track_id, p.box_source) for p in result.valid_people]
            )
            statuses.append([str(s) for s in result.view_status])
    finally:
        for r in readers:
            r.close()
    return {"people": people, "times_ms": times_ms, "statuses": statuses}


def subject_of(run: dict, reference: np.ndarray, num_views: int) -> dict:
    """Per frame, the person closest to the reference (mean error over the joints both have,
    below ``SUBJECT_GATE_MM``) is the subject; every other person is someone else (a bystander,
    or a second skeleton of the subject). (F, J, 3) subject joints, (F, V, J, 2) its 2D, its track
    ids (0: no subject) and crop sources, and the count of the others."""
    F, J = reference.shape[:2]
    points = np.full((F, J, 3), np.nan)
    points_2d = np.full((F, num_views, J, 2), np.nan)
    ids, sources, others = [0] * F, [""] * F, [0] * F
    for f, people in enumerate(run["people"]):
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a person with no joint in common
            errors = np.array([np.nanmean(np.linalg.norm(p[0] - reference[f], axis=-1)) for p in people])
        close = np.flatnonzero(np.nan_to_num(errors, nan=np.inf) < SUBJECT_GATE_MM)
        others[f] = len(people) - min(len(close), 1)
        if len(close):
            best = close[np.argmin(errors[close])]
            points[f], points_2d[f], ids[f], sources[f] = people[best]
    return {"points": points, "points_2d": points_2d, "track_ids": ids, "sources": sources, "others": others}


def off_subject_views(points_2d: np.ndarray, reference: np.ndarray, cameras) -> np.ndarray:
    """(F, V) bool: the view's 2D joints are far from the reference reprojected (see OFF_SUBJECT)."""
    off = np.zeros(points_2d.shape[:2], dtype=bool)
    for v, camera in enumerate(cameras):
        ref_2d = camera.project(np.nan_to_num(reference)).reshape(reference.shape[:-1] + (2,))
        ref_2d[~np.isfinite(reference).all(-1)] = np.nan
        height = np.nanmax(ref_2d[..., 1], axis=1) - np.nanmin(ref_2d[..., 1], axis=1)
        error = np.nanmedian(np.linalg.norm(points_2d[:, v] - ref_2d, axis=-1), axis=1)
        off[:, v] = error > OFF_SUBJECT * height  # NaN (view not used) compares False
    return off


def summarize(name: str, run: dict, reference: np.ndarray, cameras) -> dict:
    subject = subject_of(run, reference, len(cameras))
    errors = evaluate_against_reference(subject["points"], reference, LIMB_JOINTS)
    times = np.asarray(run["times_ms"])
    tracked = np.array([s == "tracking" for s in subject["sources"]])
    off = off_subject_views(subject["points_2d"], reference, cameras)
    subject_ids = sorted({i for i in subject["track_ids"] if i})
    return {
        "method": name,
        "limb_median_mm": errors["median"],
        "limb_mean_mm": errors["mean"],
        "limb_failures": errors["failures"],
        "limb_count": errors["count"],
        "per_joint_median_mm": {k: v["median"] for k, v in errors["per_joint"].items()},
        "frames": len(times),
        "frames_with_skeleton": int(np.isfinite(subject["points"]).all(-1).any(-1).sum()),
        "subject_track_ids": subject_ids,
        "frames_with_others": int(np.count_nonzero(subject["others"])),
        "max_others": int(max(subject["others"], default=0)),
        "views_off_subject": int(off.sum()),
        "views_used": int(np.isfinite(subject["points_2d"]).all(-1).any(-1).sum()),
        "ms_per_frame_median": float(np.median(times)),
        "ms_tracked_median": float(np.median(times[tracked])) if tracked.any() else float("nan"),
        "ms_detector_frames_median": float(np.median(times[~tracked])) if (~tracked).any() else float("nan"),
        "detector_frames": int((~tracked).sum()),
        **held_out_errors(subject["points"], reference),
    }


def held_out_errors(points: np.ndarray, reference: np.ndarray) -> dict:
    """Limb errors over the frames after TUNING_FRAMES (empty when there are none)."""
    if len(points) <= TUNING_FRAMES:
        return {}
    errors = evaluate_against_reference(points[TUNING_FRAMES:], reference[TUNING_FRAMES:], LIMB_JOINTS)
    return {
        "held_out_frames": [TUNING_FRAMES, len(points) - 1],
        "held_out_limb_median_mm": errors["median"],
        "held_out_limb_mean_mm": errors["mean"],
    }


def markdown(trial: str, rows: list[dict], reference_note: str) -> str:
    held_out = "held_out_frames" in rows[0]
    lines = [
        f"# Real footage: Pose2Sim {trial} trial, 4 cameras 1088x1920",
        "",
        reference_note,
        "",
        "| method | limb joints median / mean | "
        + (
            f"frames {rows[0]['held_out_frames'][0]}-{rows[0]['held_out_frames'][1]} only | "
            if held_out
            else ""
        )
        + "failed joints | frames with a skeleton | subject's track ids | frames with other people "
        "(most at once) | views off the subject | ms per frame: tracked / detector frames |",
        "|---|---:|" + ("---:|" if held_out else "") + "---:|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['limb_median_mm']:.1f} / {r['limb_mean_mm']:.1f} mm | "
            + (
                f"{r['held_out_limb_median_mm']:.1f} / {r['held_out_limb_mean_mm']:.1f} mm | "
                if held_out
                else ""
            )
            + f"{r['limb_failures']} of {r['limb_count'] + r['limb_failures']} | "
            f"{r['frames_with_skeleton']} / {r['frames']} | "
            f"{', '.join(map(str, r['subject_track_ids'])) or '-'} | "
            f"{r['frames_with_others']} ({r['max_others']}) | "
            f"{r['views_off_subject']} of {r['views_used']} | "
            f"{r['ms_tracked_median']:.0f} / {r['ms_detector_frames_median']:.0f} ({r['detector_frames']}) |"
        )
    lines += [
        "",
        "Per joint (median, mm):",
        "",
        "| method | " + " | ".join(rows[0]["per_joint_median_mm"]) + " |",
    ]
    lines.append("|---|" + "---:|" * len(rows[0]["per_joint_median_mm"]))
    for r in rows:
        lines.append(
            f"| {r['method']} | " + " | ".join(f"{v:.1f}" for v in r["per_joint_median_mm"].values()) + " |"
        )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lt_core.tools.evaluate_footage", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--trial", choices=TRIALS, default="balancing")
    ap.add_argument("--frames", type=int, default=None, help="first N frames (default: all)")
    ap.add_argument("--out", type=Path, required=True, help="output path without extension")
    ap.add_argument("--methods", nargs="*", help="only the methods whose names start with these")
    args = ap.parse_args(argv)
    from lt_core.tools.reference3d import reference_for_trial

    info = demo_trial(args.trial)
    names = list(info.camera_names)
    by_name = {c.name: c.with_unit("mm") for c in load_rig(info.calibration_toml, unit="m")}
    cameras = [by_name[n] for n in names]
    reference = reference_for_trial(args.trial)
    ref_points = reference["points"] * 1000.0  # metres -> mm
    num_frames = min(args.frames or len(ref_points), len(ref_points))
    ref_points = ref_points[:num_frames]
    note = (
        f"Reference: OpenPose BODY_25B 2D of the same footage, the subject chosen across views and "
        f"triangulated by `lt_core.tools.reference3d` (median reprojection error "
        f"{reference['summary']['reprojection_px']['median']:.1f} px); {num_frames} frames. "
        f"Cameras from the Pose2Sim TOML calibration; videos as they are (two are 1080 wide, padded to "
        f"the calibrated 1088 by the pipeline)."
        + (
            f" Frames 0-{TUNING_FRAMES - 1} were tuning frames of the volumetric net's fine stage: its "
            f"column 'frames {TUNING_FRAMES}-{num_frames - 1} only' scores the others."
            if num_frames > TUNING_FRAMES
            else ""
        )
    )
    rows = []
    for name, config in default_methods().items():
        if args.methods and not any(name.startswith(m) for m in args.methods):
            continue
        print(f"[evaluate_footage] {name} ...", flush=True)
        run = run_method(config, [info.videos[n] for n in names], cameras, num_frames)
        rows.append(summarize(name, run, ref_points, cameras))
        r = rows[-1]
        print(f"  limb median {r['limb_median_mm']:.1f} mean {r['limb_mean_mm']:.1f} mm, failures "
              f"{r['limb_failures']}, off-subject views {r['views_off_subject']}", flush=True)  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"trial": args.trial, "methods": rows}, indent=2))
    args.out.with_suffix(".md").write_text(markdown(args.trial, rows, note))
    print(markdown(args.trial, rows, note))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
