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

``--trial balancing_two``: the same lab with a second participant composited into all four views
(``lt_core.datasets.composite``, made first when it is not there), and the reference of BOTH
people. Per frame the reported people are matched one to one to the reference people (mean joint
error below ``SUBJECT_GATE_MM``, the optimal assignment); per reference person: the limb error,
the frames it is reported in, its track ids and id switches, its views off it; and the frames with
a reported person matched to nobody (a ghost, or a skeleton mixing both people).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from lt_core.assignment import gated_assignment
from lt_core.camera import load_rig
from lt_core.datasets import composite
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


def match_reference_people(run: dict, references: np.ndarray, num_views: int) -> dict:
    """Per frame, the reported people matched one to one to the reference people: the pairs of
    least total mean joint error (over the joints both have), each below ``SUBJECT_GATE_MM``
    (``lt_core.assignment.gated_assignment``). A reported person matched to nobody is someone
    else (a bystander, a ghost, a skeleton mixing two people, or a second skeleton of one).

    Args:
        run: ``run_method``'s output.
        references: (F, R, J, 3) the reference people (NaN where missing), the run's unit.

    Returns ``{"people": [per reference person {"points" (F, J, 3), "points_2d" (F, V, J, 2),
    "track_ids" (0: not matched), "sources"}], "unmatched": per frame the reported people matched
    to nobody}``.
    """
    F, R, J = references.shape[:3]
    people = [
        {
            "points": np.full((F, J, 3), np.nan),
            "points_2d": np.full((F, num_views, J, 2), np.nan),
            "track_ids": [0] * F,
            "sources": [""] * F,
        }
        for _ in range(R)
    ]
    unmatched = [0] * F
    for f, reported in enumerate(run["people"][:F]):
        cost = np.full((R, len(reported)), np.inf)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a person with no joint in common
            for r in range(R):
                for p, person in enumerate(reported):
                    cost[r, p] = np.nanmean(np.linalg.norm(person[0] - references[f, r], axis=-1))
        rows, cols = gated_assignment(np.nan_to_num(cost, nan=np.inf), SUBJECT_GATE_MM)
        unmatched[f] = len(reported) - len(rows)
        for r, p in zip(rows, cols):
            out = people[r]
            out["points"][f], out["points_2d"][f], out["track_ids"][f], out["sources"][f] = reported[p]
    return {"people": people, "unmatched": unmatched}


def subject_of(run: dict, reference: np.ndarray, num_views: int) -> dict:
    """Per frame, the person closest to the reference (mean error over the joints both have,
    below ``SUBJECT_GATE_MM``) is the subject; every other person is someone else (a bystander,
    or a second skeleton of the subject). (F, J, 3) subject joints, (F, V, J, 2) its 2D, its track
    ids (0: no subject) and crop sources, and the count of the others. (``match_reference_people``
    with one reference person.)"""
    matched = match_reference_people(run, reference[:, None], num_views)
    return {**matched["people"][0], "others": matched["unmatched"]}


def id_switches(track_ids) -> int:
    """Changes of track id between successive frames a person is matched in (0: not matched;
    frames without a match in between do not reset it, as in CLEAR MOT)."""
    seen = [i for i in track_ids if i]
    return sum(a != b for a, b in zip(seen, seen[1:]))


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


def summarize_people(name: str, run: dict, references: np.ndarray, cameras) -> dict:
    """``summarize`` for several reference people (F, R, J, 3): per person its limb error, frames
    reported, track ids and id switches, views off it; and the reported people matched to nobody."""
    matched = match_reference_people(run, references, len(cameras))
    times = np.asarray(run["times_ms"])
    people = []
    for r, person in enumerate(matched["people"]):
        errors = evaluate_against_reference(person["points"], references[:, r], LIMB_JOINTS)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # frames the person is not reported in
            off = off_subject_views(person["points_2d"], references[:, r], cameras)
        people.append(
            {
                "person": r + 1,
                "limb_median_mm": errors["median"],
                "limb_mean_mm": errors["mean"],
                "limb_failures": errors["failures"],
                "limb_count": errors["count"],
                "per_joint_median_mm": {k: v["median"] for k, v in errors["per_joint"].items()},
                "frames_reported": int(np.isfinite(person["points"]).all(-1).any(-1).sum()),
                "track_ids": sorted({i for i in person["track_ids"] if i}),
                "id_switches": id_switches(person["track_ids"]),
                "views_off_person": int(off.sum()),
                "views_used": int(np.isfinite(person["points_2d"]).all(-1).any(-1).sum()),
                "track_id_per_frame": [int(i) for i in person["track_ids"]],
            }
        )
    ids = [set(p["track_ids"]) for p in people]
    unmatched = np.asarray(matched["unmatched"])
    # Tracked frames: every reported person's crops came from its track (no whole-frame search).
    tracked = np.array([bool(p) and all(q[3] == "tracking" for q in p) for p in run["people"]])
    return {
        "method": name,
        "people": people,
        "frames": len(times),
        "frames_with_unmatched": int(np.count_nonzero(unmatched)),
        "unmatched_people": int(unmatched.sum()),
        "max_unmatched": int(unmatched.max(initial=0)),
        "reported_per_frame": [len(p) for p in run["people"]],
        # A track id matched to two reference people (at different frames): an identity swap.
        "shared_track_ids": sorted(set.intersection(*ids)) if len(ids) > 1 else [],
        "ms_per_frame_median": float(np.median(times)),
        "ms_tracked_median": float(np.median(times[tracked])) if tracked.any() else float("nan"),
        "ms_detector_frames_median": float(np.median(times[~tracked])) if (~tracked).any() else float("nan"),
        "detector_frames": int((~tracked).sum()),
    }


def markdown_people(trial: str, rows: list[dict], reference_note: str) -> str:
    """The report of ``summarize_people`` rows: one line per method and reference person."""
    lines = [
        f"# Real footage, two people: {trial} (the Pose2Sim balancing trial's lab, a second participant "
        "composited in), 4 cameras 1088x1920",
        "",
        reference_note,
        "",
        "| method | person | limb joints median / mean | failed joints | frames reported | track ids | "
        "id switches | views off the person |",
        "|---|---:|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        for p in r["people"]:
            lines.append(
                f"| {r['method']} | {p['person']} | {p['limb_median_mm']:.1f} / {p['limb_mean_mm']:.1f} mm | "
                f"{p['limb_failures']} of {p['limb_count'] + p['limb_failures']} | "
                f"{p['frames_reported']} / {r['frames']} | {', '.join(map(str, p['track_ids'])) or '-'} | "
                f"{p['id_switches']} | {p['views_off_person']} of {p['views_used']} |"
            )
    lines += [
        "",
        "| method | frames with a person matched to nobody (ghost or mixed skeleton) | such people | "
        "track ids shared by both people | ms per frame: tracked / detector frames |",
        "|---|---:|---:|---|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['frames_with_unmatched']} / {r['frames']} "
            f"(most at once {r['max_unmatched']}) | "
            f"{r['unmatched_people']} | {', '.join(map(str, r['shared_track_ids'])) or '-'} | "
            f"{r['ms_tracked_median']:.0f} / {r['ms_detector_frames_median']:.0f} ({r['detector_frames']}) |"
        )
    return "\n".join(lines) + "\n"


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


def _two_person_trial(args) -> tuple:
    """The composited two-person trial: its DemoTrial, reference people (F, 2, J, 3) mm, the note."""
    info = composite.composite_demo_trial(args.composite_dir)  # made first when not current
    data = composite.load_composite_reference(info.root)
    manifest = json.loads((info.root / composite.MANIFEST).read_text(encoding="utf-8"))
    T = ", ".join(f"{x:g}" for x in manifest["translation_m"])
    note = (
        f"Footage: `lt_core.datasets.composite` ({info.root}): the balancing trial's four views with a "
        f"second participant composited in, the same subject {manifest['time_offset']} frames away "
        f"(reflected at the trial's end) moved by T = ({T}) m. Reference: person 1 the trial's "
        f"(`lt_core.tools.reference3d`), person 2 the source frame's + T. Each reference person is "
        f"matched to the reported person of least mean joint error (one to one per frame, below "
        f"{SUBJECT_GATE_MM:.0f} mm); a view is off a person when its 2D joints are over "
        f"{OFF_SUBJECT:.0%} of the person's image height from the reference reprojected."
    )
    return info, data["points"] * 1000.0, note


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m lt_core.tools.evaluate_footage", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--trial", choices=(*TRIALS, composite.NAME), default="balancing")
    ap.add_argument("--frames", type=int, default=None, help="first N frames (default: all)")
    ap.add_argument("--out", type=Path, required=True, help="output path without extension")
    ap.add_argument("--methods", nargs="*", help="only the methods whose names start with these")
    ap.add_argument(
        "--composite-dir",
        type=Path,
        default=None,
        help=f"the {composite.NAME} trial's folder (default {composite.DEFAULT_DIR}; made when not current)",
    )
    args = ap.parse_args(argv)
    if args.trial == composite.NAME:
        return _main_two_people(args)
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
    for name, run in _runs(args, info, names, cameras, num_frames):
        rows.append(summarize(name, run, ref_points, cameras))
        r = rows[-1]
        print(f"  limb median {r['limb_median_mm']:.1f} mean {r['limb_mean_mm']:.1f} mm, failures "
              f"{r['limb_failures']}, off-subject views {r['views_off_subject']}", flush=True)  # fmt: skip
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"trial": args.trial, "methods": rows}, indent=2))
    args.out.with_suffix(".md").write_text(markdown(args.trial, rows, note))
    print(markdown(args.trial, rows, note))
    return 0


def _runs(args, info, names, cameras, num_frames):
    """(name, run) of every method of ``default_methods`` that ``--methods`` selects, run in turn."""
    for name, config in default_methods().items():
        if args.methods and not any(name.startswith(m) for m in args.methods):
            continue
        print(f"[evaluate_footage] {name} ...", flush=True)
        yield name, run_method(config, [info.videos[n] for n in names], cameras, num_frames)


def _main_two_people(args) -> int:
    info, ref_points, note = _two_person_trial(args)
    names = list(info.camera_names)
    by_name = {c.name: c.with_unit("mm") for c in load_rig(info.calibration_toml, unit="m")}
    cameras = [by_name[n] for n in names]
    num_frames = min(args.frames or len(ref_points), len(ref_points))
    ref_points = ref_points[:num_frames]
    note += f" {num_frames} frames."
    rows = []
    for name, run in _runs(args, info, names, cameras, num_frames):
        rows.append(summarize_people(name, run, ref_points, cameras))
        for p in rows[-1]["people"]:
            print(
                f"  person {p['person']}: limb median {p['limb_median_mm']:.1f} mean "
                f"{p['limb_mean_mm']:.1f} mm, frames {p['frames_reported']}, ids {p['track_ids']}, "
                f"switches {p['id_switches']}",
                flush=True,
            )
        print(f"  frames with a person matched to nobody: {rows[-1]['frames_with_unmatched']}", flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps({"trial": args.trial, "methods": rows}, indent=2))
    args.out.with_suffix(".md").write_text(markdown_people(args.trial, rows, note))
    print(markdown_people(args.trial, rows, note))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
