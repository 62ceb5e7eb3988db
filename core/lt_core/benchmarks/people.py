"""The marginal cost of each extra person (``python -m lt_core.benchmarks.people``).

What a tracked set costs with P people, for the default real-image pipeline on the vendored real
footage (4 cameras, 1088x1920): the crops and the ONE 2D call over every person's crops of every
view (4 P crops), then the ONE batched 3D call (algebraic, volumetric cube at each pelvis, V2V,
fine stage) and the per-person agreement and plausibility. These are the pipeline's own stages
(``PosePipeline._read_2d`` and ``_lift``), called with P copies of the subject's tracked crops:
the cost does not depend on who is in the crops. Association and tracking (below a millisecond for
a few people) and the detector (on its schedule, see the README) are not included.

The landmark model is compiled by oneDNN Graph for at most two batch shapes (the first two seen
twice: ``lt_core.models.tflite``); other shapes run eager. Each row is measured after two warm-up
calls of its shape, on a fresh pipeline, so every row shows the compiled graph's speed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

REPO_ROOT = Path(__file__).resolve().parents[3]
DEFAULT_CONFIG = REPO_ROOT / "config" / "pipeline" / "default.yaml"


def _tracked_subject(pipeline, images, cameras):
    """Process the first frames until the subject is tracked; its (J, 3) skeleton (model unit)."""
    for _ in range(3):
        result = pipeline.process(images, cameras, color_order="bgr")
    person = result.primary
    if person is None:
        raise RuntimeError(f"no person in the benchmark's frame: {result.reason}")
    return person.keypoints_3d


def _people(count: int, rois: np.ndarray, views: np.ndarray, skeleton: np.ndarray) -> list:
    """``count`` people, each read from its own copy of the subject's crops (readings in order)."""
    from lt_core.pipeline.pipeline import _Person

    out = []
    for k in range(count):
        readings = np.full(len(rois), -1)
        readings[views] = np.arange(len(views)) + k * len(views)
        out.append(_Person(rois.copy(), "tracking", readings=readings, prior=skeleton))
    return out


def bench_people(counts=(1, 2, 3, 4), repeats: int = 10, threads: int = 1, frame: int = 0) -> list[dict]:
    """Rows of median / p95 ms of a tracked set's crops + 2D call and of its 3D call, per count."""
    from lt_core.camera import load_rig, pad_to_camera
    from lt_core.datasets.pose2sim import demo_trial
    from lt_core.datasets.video import VideoReader
    from lt_core.pipeline import PipelineConfig, PosePipeline
    from lt_core.pipeline.blazepose import rois_from_3d

    torch.set_num_threads(threads)
    trial = demo_trial("balancing")
    by_name = {c.name: c.with_unit("mm") for c in load_rig(trial.calibration_toml, unit="m")}
    cameras = [by_name[n] for n in trial.camera_names]
    readers = [VideoReader(trial.videos[n]) for n in trial.camera_names]
    try:
        for _ in range(frame + 1):
            images = [r.read() for r in readers]
    finally:
        for r in readers:
            r.close()
    config = PipelineConfig.from_yaml(DEFAULT_CONFIG)
    rows = []
    for count in counts:
        pipeline = PosePipeline(config)  # fresh: its compiled shapes are this row's
        skeleton = _tracked_subject(pipeline, images, cameras)
        rgb = [
            pad_to_camera(np.ascontiguousarray(im[..., ::-1]), c, config.max_pad_px)
            for im, c in zip(images, cameras)
        ]
        rois = rois_from_3d(skeleton, pipeline.model_config.pelvis_index, cameras)
        views = np.flatnonzero(np.isfinite(rois).all(axis=1))
        all_rois = np.tile(rois[views], (count, 1))
        all_views = np.tile(views, count)

        read_ms, lift_ms = [], []
        for r in range(repeats + 2):
            t0 = time.perf_counter()
            readings = pipeline._read_2d(rgb, cameras, all_rois, all_views, "rgb")
            t1 = time.perf_counter()
            poses = pipeline._lift(
                rgb, cameras, _people(count, rois, views, skeleton), readings, "rgb", "mm", {}
            )
            t2 = time.perf_counter()
            if r >= 2:  # two warm-up calls: the second compiles the shape
                read_ms.append(1000 * (t1 - t0))
                lift_ms.append(1000 * (t2 - t1))
        assert len(poses) == count and all(p.is_valid for p in poses)
        total = np.array(read_ms) + np.array(lift_ms)
        rows.append(
            dict(
                people=count,
                crops=len(all_rois),
                read_ms=float(np.median(read_ms)),
                lift_ms=float(np.median(lift_ms)),
                total_ms=float(np.median(total)),
                p95_ms=float(np.percentile(total, 95)),
            )
        )
    one = rows[0]["total_ms"] if rows and rows[0]["people"] == 1 else None
    for row in rows:
        extra = row["people"] - 1
        row["marginal_share"] = (
            (row["total_ms"] - one) / extra / one if one is not None and extra > 0 else float("nan")
        )
    return rows


def markdown_table(rows: list[dict]) -> str:
    lines = [
        "| people | crops | crops + 2D call ms | 3D call + post ms | total ms (median) | p95 ms | "
        "each extra person / one-person set |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        share = "" if np.isnan(r["marginal_share"]) else f"{100 * r['marginal_share']:.0f} %"
        lines.append(
            f"| {r['people']} | {r['crops']} | {r['read_ms']:.0f} | {r['lift_ms']:.0f} | "
            f"{r['total_ms']:.0f} | {r['p95_ms']:.0f} | {share} |"
        )
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--people", type=int, nargs="+", default=[1, 2, 3, 4])
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1, help="torch threads (the node's model process: 1)")
    args = parser.parse_args(argv)
    print(markdown_table(bench_people(tuple(args.people), args.repeats, args.threads)))


if __name__ == "__main__":
    main()
