"""Score the pipeline on several-person renders: everyone found, matched, tracked.

    python -m lt_core.tools.evaluate_people --data data/synth/people2 \\
        --alone data/synth/people2-alone --out docs/results/renders_people/static2

Every sequence (subject) of an ``lt-synth`` dataset of several people goes through a fresh
``PosePipeline`` (``config/pipeline/default.yaml`` unless ``--config``; ``--model`` replaces its
preset) frame by frame, exactly as a user calls it: the raw (distorted) images of the dataset's
``imageSequence`` folders in BGR, the cameras of the labels file (``cameras_from_h36m_labels``:
K, R, t and the distortion, the size of each camera's images), ``stamp_s`` the frame's time in
the motion (``frame_idx / rate_hz``). Per frame the valid people (``result.valid_people``: their
joints, NaN where invalid, and track ids) are scored against the ground-truth people of the
people file (``lt_core.synth.load_people``) that are present and inside at least ``--min-views``
(2) cameras (``visible_views``) with ``lt_core.metrics.evaluate_people``: per-person MPJPE of the
optimal one-to-one matching (500 mm gate), PCP, AP and recall at 25/50/100/150 mm (and recall at
500 mm, "found"), MOTA, IDF1 and identity switches. A prediction whose closest person (matched
within the gate) is present but seen by fewer cameras is not counted (neither a hit nor a false
positive). Predictions are ranked for AP by their mean confidence over valid joints. Scored twice:
every valid person, and the confirmed tracks only (``track_confirmed``: what the node's
``~/people`` carries).

Identities are made unique over the dataset: person ``p`` of sequence ``S<k>`` is ``1000 k + p``
(``S<k>/<p>`` in the report), track ``t`` of that sequence's pipeline ``100000 k + t``; so the
metrics of all sequences together are those of the concatenated frames, with no identity shared
between sequences.

``--alone DIR`` (repeatable): the same people rendered alone (``lt-synth --alone-of``,
``lt_core.synth.alone``: a folder of ``person<id>`` datasets, or one of them), run and scored the
same way, each against its one person; the report then has per person the MPJPE together and
alone and their ratio (together / alone), over each one's matched frames and over the frames
matched in both. Writes ``<out>.json`` and ``<out>.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..camera import cameras_from_h36m_labels
from ..datasets import h36m_format as fmt
from ..metrics import AP_THRESHOLDS, evaluate_people, match_people
from ..pipeline import PipelineConfig, PosePipeline
from ..synth.alone import alone_dirs
from ..synth.generate import MANIFEST_NAME
from ..synth.people_file import load_people

__all__ = [
    "DEFAULT_CONFIG",
    "SequenceRun",
    "evaluate_dataset",
    "main",
    "run_sequence",
    "score_runs",
]

REPO_ROOT = Path(__file__).resolve().parents[3]
DEFAULT_CONFIG = REPO_ROOT / "config" / "pipeline" / "default.yaml"
MATCH_GATE_MM = 500.0  # people_mpjpe's gate; a prediction this close to an ignored person is ignored
GT_ID_STRIDE = 1000  # identity of person p of sequence S<k>: 1000 k + p
TRACK_ID_STRIDE = 100000  # track t of sequence S<k>: 100000 k + t
SOURCE_ID_STRIDE = 1000  # pooled sources: tracks of source n get 100000 (k + 1000 n) + t
MODES = ("all", "confirmed")  # every valid person / the confirmed tracks only


@dataclass
class SequenceRun:
    """One sequence through one pipeline: per frame the valid people.

    Attributes:
        subject: "S<k>"; rows: (F,) rows of the labels and people files, in frame order.
        frame_idx: (F,) image numbers. joints: F lists of (J, 3) mm (NaN: invalid joint).
        track_ids, confirmed, scores: F lists (one value per person) of the track id, whether
            the track is confirmed, the mean confidence over valid joints.
        times_ms: (F,) ``process`` time of each set.
    """

    subject: str
    rows: np.ndarray
    frame_idx: np.ndarray
    joints: list = field(default_factory=list)
    track_ids: list = field(default_factory=list)
    confirmed: list = field(default_factory=list)
    scores: list = field(default_factory=list)
    times_ms: list = field(default_factory=list)


def _rate_hz(data: Path) -> float:
    return float(json.loads((data / MANIFEST_NAME).read_text(encoding="utf-8"))["rate_hz"])


def _image_sizes(data: Path, labels: dict, action: str, subject: str, frame: int) -> dict:
    """{camera: (width, height)} of the sequence's images (the labels file has no image size);
    cameras without an image at ``frame`` are left out."""
    sizes = {}
    for name in labels["camera_names"]:
        image = cv2.imread(os.fspath(fmt.image_path(data, subject, action, name, frame)))
        if image is not None:
            sizes[name] = (image.shape[1], image.shape[0])
    return sizes


def sequence_cameras(data: Path, labels: dict, subject: str, frame: int) -> list:
    """The sequence's cameras in the labels' order (None for a camera with no image: unused)."""
    action = labels["action_names"][0]
    sizes = _image_sizes(data, labels, action, subject, frame)
    names = list(labels["camera_names"])
    # A size for every camera (the reader wants one); unused cameras get their principal point's.
    index = labels["subject_names"].index(subject)
    all_sizes = {}
    for c, name in enumerate(names):
        k = labels["cameras"][index, c]["K"]
        all_sizes[name] = sizes.get(name, (max(1, round(2 * k[0, 2])), max(1, round(2 * k[1, 2]))))
    cams = cameras_from_h36m_labels(labels, all_sizes)[subject]
    return [cams[name] if name in sizes else None for name in names]


def run_sequence(
    config: PipelineConfig, data, subject: str, frames: int | None = None, progress: bool = False
) -> SequenceRun:
    """Every frame of sequence ``subject`` of the dataset ``data`` through a fresh pipeline."""
    data = Path(os.fspath(data))
    labels = fmt.load_labels(data / fmt.LABELS_FILENAME)
    table = labels["table"]
    rows = np.flatnonzero(table["subject_idx"] == labels["subject_names"].index(subject))
    rows = rows[np.argsort(table["frame_idx"][rows], kind="stable")]
    if frames is not None:
        rows = rows[:frames]
    run = SequenceRun(subject, rows, table["frame_idx"][rows].astype(np.int64))
    if not len(rows):
        return run
    action = labels["action_names"][0]
    rate = _rate_hz(data)
    cameras = sequence_cameras(data, labels, subject, int(run.frame_idx[0]))
    names = list(labels["camera_names"])
    pipeline = PosePipeline(config)
    for n, frame in enumerate(run.frame_idx.tolist()):
        images = [
            None if cam is None else cv2.imread(os.fspath(fmt.image_path(data, subject, action, name, frame)))
            for name, cam in zip(names, cameras)
        ]
        t0 = time.perf_counter()
        result = pipeline.process(images, cameras, color_order="bgr", stamp_s=frame / rate)
        run.times_ms.append(1000.0 * (time.perf_counter() - t0))
        people = result.valid_people
        run.joints.append([np.asarray(p.keypoints_3d, dtype=np.float64) for p in people])
        run.track_ids.append([int(p.track_id) for p in people])
        run.confirmed.append([bool(p.track_confirmed) for p in people])
        run.scores.append([float(np.mean(p.confidences[p.valid])) for p in people])
        if progress and (n + 1) % 25 == 0:
            print(f"  {data.name}/{subject}: {n + 1}/{len(rows)} sets", file=sys.stderr, flush=True)
    return run


def _ground_truth(people, row: int, min_views: int, only=None):
    """(scored (G, J, 3), their ids (G,) within the sequence, ignored (I, J, 3)) of one row."""
    present = people.present[row].copy()
    if only is not None:
        present &= people.person_ids == only
    seen = present & (people.visible_views[row].sum(axis=-1) >= min_views)
    joints = people.joints_mm[row].astype(np.float64)
    return joints[seen], people.person_ids[seen].astype(np.int64), joints[present & ~seen]


def _frames(sources, mode: str, min_views: int) -> dict:
    """The inputs of ``evaluate_people`` over all runs of all sources (see ``score_runs``)."""
    out = {"pred": [], "gt": [], "pred_ids": [], "gt_ids": [], "scores": [], "ignored": 0, "keys": []}
    runs_of = [(n, run, people, only) for n, (runs, people, only) in enumerate(sources) for run in runs]
    for n, run, people, only in runs_of:
        k = int(run.subject.lstrip("S"))
        for f, row in enumerate(run.rows.tolist()):
            out["keys"].append((run.subject, int(run.frame_idx[f])))
            gt, ids, ignored = _ground_truth(people, row, min_views, only)
            keep = [c or mode == "all" for c in run.confirmed[f]]
            pred = [j for j, ok in zip(run.joints[f], keep) if ok]
            tracks = [t for t, ok in zip(run.track_ids[f], keep) if ok]
            scores = [s for s, ok in zip(run.scores[f], keep) if ok]
            if pred and len(ignored):
                # Predictions of a person the scoring leaves out are left out too.
                both = np.concatenate([gt, ignored]) if len(gt) else ignored
                p_idx, g_idx, _ = match_people(np.stack(pred), both, MATCH_GATE_MM)
                drop = set(p_idx[g_idx >= len(gt)].tolist())
                out["ignored"] += len(drop)
                pred = [x for i, x in enumerate(pred) if i not in drop]
                tracks = [x for i, x in enumerate(tracks) if i not in drop]
                scores = [x for i, x in enumerate(scores) if i not in drop]
            j = people.joints_mm.shape[-2]
            out["pred"].append(np.stack(pred) if pred else np.zeros((0, j, 3)))
            out["gt"].append(gt if len(gt) else np.zeros((0, j, 3)))
            offset = TRACK_ID_STRIDE * (k + SOURCE_ID_STRIDE * n)
            out["pred_ids"].append(np.asarray(tracks, dtype=np.int64) + offset)
            out["gt_ids"].append(ids + GT_ID_STRIDE * k)
            out["scores"].append(np.asarray(scores, dtype=np.float64))
    return out


def _identity_name(identity: int) -> str:
    return f"S{identity // GT_ID_STRIDE}/{identity % GT_ID_STRIDE}"


def _matched_errors(frames: dict) -> dict:
    """{identity: {frame key: matched MPJPE}}, frame key = (identity's sequence, frame number)."""
    out: dict = {}
    for f, (pred, gt, ids) in enumerate(zip(frames["pred"], frames["gt"], frames["gt_ids"])):
        if not len(pred) or not len(gt):
            continue
        _, g_idx, err = match_people(pred, gt, MATCH_GATE_MM)
        for g, e in zip(g_idx.tolist(), err.tolist()):
            out.setdefault(int(ids[g]), {})[frames["keys"][f]] = float(e)
    return out


def score_runs(sources, mode: str = "all", min_views: int = 2) -> dict:
    """``evaluate_people`` of runs against their people files.

    Args:
        sources: (runs, people, only) triples: a dataset's ``SequenceRun`` list, its
            ``PeopleLabels`` and None, or a person id (an alone dataset: that person is scored).
            Several sources are pooled, each source's tracks its own ids; an identity must be
            in one source only.
        mode: "all" (every valid person) or "confirmed" (confirmed tracks only).
        min_views: GT people scored are inside this many cameras.
    Returns:
        the metrics, with per-identity names ``S<k>/<p>``, the GT frames of each identity
        (``per_identity_frames``), the predictions left out (``ignored_predictions``) and the
        matched error of every identity in every frame (``matched_errors``: {name: {"S<k>:<frame>":
        mm}}, for the together / alone ratio).
    """
    frames = _frames(sources, mode, min_views)
    metrics = evaluate_people(
        frames["pred"],
        frames["gt"],
        pred_ids=frames["pred_ids"],
        gt_ids=frames["gt_ids"],
        pred_scores=frames["scores"],
    )
    for key in ("per_identity_mpjpe", "per_identity_pcp"):
        if key in metrics:
            metrics[key] = {_identity_name(int(i)): v for i, v in metrics[key].items()}
    metrics["ignored_predictions"] = frames["ignored"]
    per_identity_gt: dict = {}
    for ids in frames["gt_ids"]:
        for i in ids.tolist():
            per_identity_gt[_identity_name(i)] = per_identity_gt.get(_identity_name(i), 0) + 1
    metrics["per_identity_frames"] = per_identity_gt
    errors = _matched_errors(frames)
    metrics["matched_errors"] = {
        _identity_name(i): {f"{s}:{fr}": e for (s, fr), e in sorted(v.items())} for i, v in errors.items()
    }
    return metrics


def _subjects(data: Path, people, subjects) -> list[str]:
    rows = np.unique(people.subject_idx)
    present = [people.subject_names[i] for i in rows]
    if subjects is None:
        return present
    unknown = [s for s in subjects if s not in present]
    if unknown:
        raise ValueError(f"{data}: subjects {unknown} have no frames (it has {present})")
    return [s for s in present if s in subjects]


def evaluate_dataset(
    config: PipelineConfig,
    data,
    *,
    subjects=None,
    frames: int | None = None,
    min_views: int = 2,
    only=None,
    progress: bool = False,
) -> dict:
    """Run and score one dataset (``only``: the person of an alone dataset, or None).

    Returns:
        ``{"runs": [SequenceRun], "metrics": {mode: score_runs(...)}, "people": PeopleLabels,
        "only": only, "timing": {"sets", "median_ms", "mean_ms"}}``.
    """
    data = Path(os.fspath(data))
    people = load_people(data)
    runs = [
        run_sequence(config, data, s, frames, progress=progress) for s in _subjects(data, people, subjects)
    ]
    times = np.concatenate([np.zeros(0), *[np.asarray(r.times_ms) for r in runs]])
    return {
        "runs": runs,
        "metrics": {mode: score_runs([(runs, people, only)], mode, min_views) for mode in MODES},
        "people": people,
        "only": only,
        "timing": {
            "sets": int(times.size),
            "median_ms": float(np.median(times)) if times.size else float("nan"),
            "mean_ms": float(times.mean()) if times.size else float("nan"),
        },
    }


SEQUENCE_KEYS = (
    "num_gt",
    "num_predictions",
    "mpjpe",
    "recall@500",
    "pcp",
    "mota",
    "idf1",
    "id_switches",
    "fp",
    "fn",
    "num_track_ids",
)


def per_sequence(sources, min_views: int = 2) -> dict:
    """``{subject: {mode: the main metrics (SEQUENCE_KEYS) of that sequence alone}}`` of ``score_runs``
    sources (an alone set pools its people's datasets per sequence)."""
    subjects = sorted({run.subject for runs, _, _ in sources for run in runs}, key=lambda s: int(s[1:]))
    out = {}
    for subject in subjects:
        mine = [([r for r in runs if r.subject == subject], people, only) for runs, people, only in sources]
        out[subject] = {}
        for mode in MODES:
            m = score_runs(mine, mode, min_views)
            out[subject][mode] = {k: m[k] for k in SEQUENCE_KEYS if k in m}
    return out


def _ratio(a: float, b: float) -> float:
    return a / b if np.isfinite(a) and np.isfinite(b) and b > 0 else float("nan")


def compare_alone(together: dict, alone: dict) -> dict:
    """Per identity: MPJPE together, alone, their ratio (each over its matched frames) and the
    same over the frames matched in both (``common_*``)."""
    out = {}
    names = sorted(set(together["per_identity_mpjpe"]) | set(alone["per_identity_mpjpe"]))
    for name in names:
        t = together["per_identity_mpjpe"].get(name, float("nan"))
        a = alone["per_identity_mpjpe"].get(name, float("nan"))
        te = together["matched_errors"].get(name, {})
        ae = alone["matched_errors"].get(name, {})
        common = sorted(set(te) & set(ae))
        ct = float(np.mean([te[k] for k in common])) if common else float("nan")
        ca = float(np.mean([ae[k] for k in common])) if common else float("nan")
        out[name] = {
            "mpjpe_together": t,
            "mpjpe_alone": a,
            "ratio": _ratio(t, a),
            "frames_gt": together["per_identity_frames"].get(name, 0),
            "frames_matched_together": len(te),
            "frames_matched_alone": len(ae),
            "common_frames": len(common),
            "common_mpjpe_together": ct,
            "common_mpjpe_alone": ca,
            "common_ratio": _ratio(ct, ca),
        }
    return out


# --- report ----------------------------------------------------------------------------------


def _fmt(value, digits: int = 1, scale: float = 1.0) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return f"{value * scale:.{digits}f}"


def _summary_rows(metrics: dict) -> list[tuple[str, str]]:
    aps = " / ".join(_fmt(metrics.get(f"ap@{t:g}"), 1, 100) for t in AP_THRESHOLDS)
    return [
        ("GT people (frames x people seen by >= 2 cameras)", _fmt(metrics["num_gt"])),
        ("predictions", _fmt(metrics["num_predictions"])),
        ("MPJPE of the matched people (500 mm gate)", f"{_fmt(metrics['mpjpe'])} mm"),
        ("recall at 500 mm (found)", f"{_fmt(metrics.get('recall@500'), 1, 100)} %"),
        ("recall at 150 mm", f"{_fmt(metrics.get('recall@150'), 1, 100)} %"),
        (
            "AP at " + " / ".join(f"{t:g}" for t in AP_THRESHOLDS) + " mm",
            aps + " %",
        ),
        ("PCP (alpha 0.5)", f"{_fmt(metrics.get('pcp'), 1, 100)} %"),
        ("MOTA", f"{_fmt(metrics.get('mota'), 1, 100)} %"),
        ("IDF1", f"{_fmt(metrics.get('idf1'), 1, 100)} %"),
        ("identity switches", _fmt(metrics.get("id_switches"))),
        ("false positives / misses", f"{_fmt(metrics.get('fp'))} / {_fmt(metrics.get('fn'))}"),
        ("track ids", _fmt(metrics.get("num_track_ids"))),
    ]


def write_markdown(report: dict, path: Path) -> Path:
    """The report as Markdown tables (summary both ways, per person together vs alone)."""
    meta = report["meta"]
    lines = [
        "# Several people on renders",
        "",
        f"Data `{meta['data']}` ({meta['num_sequences']} sequences, {meta['num_sets']} sets, "
        f"{meta['rate_hz']:g} Hz motion at a stride of {meta['every_nth']}: "
        f"{meta['sets_per_second']:g} sets/s, {meta['seconds_of_motion']:.1f} s of motion), "
        f"pipeline `{meta['config']}` with model `{meta['model']}`; "
        f"{meta['timing']['median_ms']:.0f} ms median per set.",
        "",
    ]
    columns = [("together", "every valid person"), ("together", "confirmed tracks")]
    if "alone" in report:
        columns += [("alone", "every valid person"), ("alone", "confirmed tracks")]
    lines += [
        "| metric | " + " | ".join(f"{where}: {who}" for where, who in columns) + " |",
        "|---|" + "---:|" * len(columns),
    ]
    tables = [
        _summary_rows(report[where]["all" if who.startswith("every") else "confirmed"])
        for where, who in columns
    ]
    for r, (name, _) in enumerate(tables[0]):
        lines.append(f"| {name} | " + " | ".join(t[r][1] for t in tables) + " |")
    lines += [
        "",
        "Per sequence (every valid person; alone: its people each rendered alone, pooled).",
        "",
        "| sequence | GT people | recall at 500 mm | MPJPE | PCP | MOTA | IDF1 | identity switches "
        "| track ids | alone: recall / MPJPE / switches |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for subject, modes in report["together_per_sequence"].items():
        m = modes["all"]
        a = report.get("alone_per_sequence", {}).get(subject, {}).get("all")
        alone_cell = (
            f"{_fmt(a['recall@500'], 1, 100)} % / {_fmt(a['mpjpe'])} mm / {_fmt(a.get('id_switches'))}"
            if a
            else "-"
        )
        lines.append(
            f"| {subject} | {m['num_gt']} | {_fmt(m['recall@500'], 1, 100)} % | {_fmt(m['mpjpe'])} mm | "
            f"{_fmt(m.get('pcp'), 1, 100)} % | {_fmt(m.get('mota'), 1, 100)} % | "
            f"{_fmt(m.get('idf1'), 1, 100)} % | "
            f"{_fmt(m.get('id_switches'))} | {_fmt(m.get('num_track_ids'))} | {alone_cell} |"
        )
    for mode in MODES if "per_person" in report else ():
        per_person = report["per_person"][mode]
        lines += [
            "",
            f"Per person, {'every valid person' if mode == 'all' else 'confirmed tracks only'}: MPJPE "
            "together (the scene) and alone (the same person rendered without the others).",
            "",
            "| person | frames | matched together | matched alone | together | alone | ratio "
            "| frames matched in both: together / alone, ratio |",
            "|---|---:|---:|---:|---:|---:|---:|---|",
        ]
        for name, p in per_person.items():
            lines.append(
                f"| {name} | {p['frames_gt']} | {p['frames_matched_together']} | "
                f"{p['frames_matched_alone']} | {_fmt(p['mpjpe_together'])} | {_fmt(p['mpjpe_alone'])} | "
                f"{_fmt(p['ratio'], 3)} | {p['common_frames']}: {_fmt(p['common_mpjpe_together'])} / "
                f"{_fmt(p['common_mpjpe_alone'])}, {_fmt(p['common_ratio'], 3)} |"
            )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _json_ready(value):
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _strip(metrics: dict) -> dict:
    """The metrics without the per-frame errors (kept out of the JSON: its size)."""
    return {k: v for k, v in metrics.items() if k != "matched_errors"}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m lt_core.tools.evaluate_people", description=__doc__.split("\n\n")[0]
    )
    p.add_argument("--data", required=True, help="an lt-synth dataset of several people")
    p.add_argument(
        "--alone",
        action="append",
        default=[],
        metavar="DIR",
        help="its people rendered alone (lt-synth --alone-of output, or one person<id> folder); repeatable",
    )
    p.add_argument("--out", required=True, help="output path without extension: writes OUT.json and OUT.md")
    p.add_argument("--config", default=os.fspath(DEFAULT_CONFIG), help="pipeline YAML (default: %(default)s)")
    p.add_argument("--model", default=None, help="replace the config's preset (e.g. blazepose_alg)")
    p.add_argument(
        "--frames", type=int, default=None, help="the first N frames of every sequence (default all)"
    )
    p.add_argument("--subjects", nargs="+", default=None, help="sequences to run (default all)")
    p.add_argument("--min-views", type=int, default=2, help="GT people scored: inside this many cameras")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default %(default)s)")
    p.add_argument("--progress", action="store_true", help="report every 25 sets on stderr")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    config = PipelineConfig.from_yaml(args.config)
    overrides = {"max_threads": args.threads}
    if args.model:
        overrides["model"] = args.model
        overrides["model_overrides"] = {}
    config = PipelineConfig.from_mapping({**vars(config), **overrides})
    cv2.setNumThreads(max(1, args.threads))
    data = Path(args.data)
    try:
        alone_sets = {}
        for folder in args.alone:
            alone_sets.update(alone_dirs(folder))
    except FileNotFoundError as exc:
        print(f"evaluate_people: {exc}", file=sys.stderr)
        return 2
    common = dict(
        subjects=args.subjects, frames=args.frames, min_views=args.min_views, progress=args.progress
    )
    t0 = time.perf_counter()
    together = evaluate_dataset(config, data, **common)
    alone = {p: evaluate_dataset(config, d, only=p, **common) for p, d in alone_sets.items()}
    manifest = json.loads((data / MANIFEST_NAME).read_text(encoding="utf-8"))
    rate, every = float(manifest["rate_hz"]), int(manifest["every_nth"])
    num_sets = together["timing"]["sets"]
    report = {
        "meta": {
            "data": os.fspath(data),
            "alone": {str(p): os.fspath(d) for p, d in alone_sets.items()},
            "config": os.path.relpath(args.config, REPO_ROOT) if args.config else None,
            "model": config.model,
            "num_people": manifest["num_people"],
            "paths": manifest["paths"],
            "rate_hz": rate,
            "every_nth": every,
            "sets_per_second": rate / every,
            "num_sequences": len(together["runs"]),
            "num_sets": num_sets,
            "seconds_of_motion": num_sets * every / rate,
            "min_views": args.min_views,
            "timing": together["timing"],
            "seconds_total": time.perf_counter() - t0,
        },
        "together": {mode: _strip(m) for mode, m in together["metrics"].items()},
        "together_per_sequence": per_sequence([(together["runs"], together["people"], None)], args.min_views),
    }
    if alone:
        # Every person alone, pooled: each person's own dataset and tracks, scored together.
        sources = [(r["runs"], r["people"], r["only"]) for r in alone.values()]
        pooled = {mode: score_runs(sources, mode, args.min_views) for mode in MODES}
        report["alone"] = {mode: _strip(m) for mode, m in pooled.items()}
        report["alone_per_sequence"] = per_sequence(sources, args.min_views)
        report["alone_timing"] = {str(p): r["timing"] for p, r in alone.items()}
        report["per_person"] = {
            mode: compare_alone(together["metrics"][mode], pooled[mode]) for mode in MODES
        }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    json_path = out.with_name(out.name + ".json")
    json_path.write_text(json.dumps(_json_ready(report), indent=1) + "\n", encoding="utf-8")
    md_path = write_markdown(report, out.with_name(out.name + ".md"))
    m = report["together"]["all"]
    print(
        f"evaluate_people: {num_sets} sets, MPJPE {m['mpjpe']:.1f} mm, recall@500 {m['recall@500']:.3f}, "
        f"id switches {m.get('id_switches')}, IDF1 {m.get('idf1', float('nan')):.3f}"
    )
    for name, p in report.get("per_person", {}).get("all", {}).items():
        print(
            f"  {name}: together {p['mpjpe_together']:.1f} mm, alone {p['mpjpe_alone']:.1f}, "
            f"ratio {p['ratio']:.3f}"
        )
    print(f"wrote {json_path}, {md_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
