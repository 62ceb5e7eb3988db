"""`make demo`: what the project can do today, on built-in data, in about a minute.

1. Real motion: the held-out CMU capture (01_03) as the 17-joint Human3.6M skeleton, placed in
   the Human3.6M capture volume and seen by the four real Human3.6M cameras (subject S9's
   calibration, with their lens distortion).
2. A simulated 2D detector on those views: Gaussian noise plus gross errors on a share of the
   detections (what occlusions and left/right swaps do to a real detector).
3. Triangulation of every frame with the project's batched geometry: plain DLT, the RANSAC +
   Huber baseline of the paper, and the confidence-weighted DLT with detector confidences that
   drop on the gross errors (what the paper's learned confidences are trained to do). MPJPE of each.
4. The live network preset end to end through the inference pipeline on 4 full-size frames of
   noise, for its speed only (the network's accuracy on rendered people is what `make demo`, the
   ROS demo, and `lt-eval` measure).

Writes a Markdown report and a PNG (skeletons reprojected into the four camera views, and a 3D
view) to --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from ..camera import load_h36m_camera_parameters
from ..datasets import MOTIONS, load_cmu_motion, place_motion
from ..geometry import triangulate_dlt, triangulate_ransac
from ..metrics import mpjpe, mpjpe_relative
from ..skeleton import BONES

H36M_CAMERAS = ("54138969", "55011271", "58860488", "60457274")


def simulate_detections(cameras, joints, rng, noise_px=3.0, outlier_rate=0.1, outlier_px=(40.0, 160.0)):
    """Project (F, J, 3) joints into each camera (with distortion) and corrupt them.

    Returns detections (F, V, J, 2) in raw image pixels, confidences (F, V, J) and the outlier
    mask (F, V, J).
    """
    f, j, _ = joints.shape
    uv = np.stack([cam.project(joints.reshape(-1, 3)).reshape(f, j, 2) for cam in cameras], axis=1)
    noisy = uv + rng.normal(0.0, noise_px, uv.shape)
    outlier = rng.random(uv.shape[:3]) < outlier_rate
    angle = rng.uniform(0, 2 * np.pi, uv.shape[:3])
    radius = rng.uniform(*outlier_px, uv.shape[:3])
    offset = np.stack([np.cos(angle), np.sin(angle)], axis=-1) * radius[..., None]
    noisy = np.where(outlier[..., None], noisy + offset, noisy)
    # A detector's confidence is informative but imperfect: high on good detections, low on most
    # gross errors, with overlap.
    conf = np.where(outlier, rng.uniform(0.0, 0.4, outlier.shape), rng.uniform(0.5, 1.0, outlier.shape))
    return noisy, conf, outlier


def pinhole_views(cameras, detections):
    """Undistort (F, V, J, 2) raw detections: (F, J, V, 2) points and (F, J, V, 3, 4) projections."""
    f, v, j, _ = detections.shape
    und = np.stack(
        [cameras[k].undistort_points(detections[:, k].reshape(-1, 2)).reshape(f, j, 2) for k in range(v)],
        axis=2,
    )
    proj = torch.as_tensor(np.stack([c.projection_matrix for c in cameras]), dtype=torch.float64)
    return torch.as_tensor(und, dtype=torch.float64), proj.expand(f, j, v, 3, 4)


def triangulation_table(cameras, joints, detections, confidences):
    """MPJPE (mm) and time of each triangulation method on all frames at once (batched).

    Returns the rows and the RANSAC estimate (for the figure).
    """
    pts, proj = pinhole_views(cameras, detections)
    conf = torch.as_tensor(confidences.transpose(0, 2, 1), dtype=torch.float64)
    rows = []
    timings = {}
    ransac = None
    for name, run in (
        ("DLT (all views equal)", lambda p, P, w: triangulate_dlt(p, P).points),
        ("RANSAC + Huber (paper baseline)", lambda p, P, w: triangulate_ransac(p, P).points),
        ("DLT weighted by detector confidence", lambda p, P, w: triangulate_dlt(p, P, weights=w).points),
    ):
        run(pts[:1], proj[:1], conf[:1])  # warm-up: a first call pays one-time initialisation
        t0 = time.perf_counter()
        est = run(pts, proj, conf).numpy()
        timings[name] = time.perf_counter() - t0
        rows.append((name, mpjpe(est, joints), mpjpe_relative(est, joints), timings[name] * 1000.0))
        if name.startswith("RANSAC"):
            ransac = est
    return rows, ransac


def pipeline_timing(cameras, repeats=3):
    """Run the live preset through the whole pipeline on four full-size frames."""
    from ..pipeline import PipelineConfig, PosePipeline

    # The shipped weights, or random where none ship: the timing does not depend on their values.
    pipe = PosePipeline(PipelineConfig(model="live_vol_softmax", weights="shipped", track=False))
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (c.height, c.width, 3), dtype=np.uint8) for c in cameras]
    # Given boxes: the speed of the steady (tracking) state, one backbone pass per view.
    boxes = [(300.0, 200.0, 700.0, 600.0)] * len(cameras)
    pipe.process(images, cameras, boxes=boxes)  # warm-up
    totals = []
    for _ in range(repeats):
        res = pipe.process(images, cameras, boxes=boxes)
        totals.append(res.timings_ms)
    return {k: float(np.median([t.get(k, np.nan) for t in totals])) for k in totals[0]}


def draw_figure(path, cameras, gt, est, detections, frame):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(16, 4.6))
    for k, cam in enumerate(cameras):
        ax = fig.add_subplot(1, 5, k + 1)
        ax.set_xlim(0, cam.width)
        ax.set_ylim(cam.height, 0)
        ax.set_aspect("equal")
        ax.set_facecolor("0.12")
        gt_uv = cam.project(gt[frame])
        est_uv = cam.project(est[frame])
        for a, b in BONES:
            ax.plot(*gt_uv[[a, b]].T, color="0.8", lw=3)
            ax.plot(*est_uv[[a, b]].T, color="tab:orange", lw=1.5)
        ax.scatter(*detections[frame, k].T, s=8, c="tab:red", zorder=3)
        ax.set_title(f"camera {cam.name}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    ax = fig.add_subplot(1, 5, 5, projection="3d")
    for a, b in BONES:
        ax.plot(*gt[frame][[a, b]].T, color="0.4", lw=3)
        ax.plot(*est[frame][[a, b]].T, color="tab:orange", lw=1.5)
    ax.set_title("3D (mm): truth grey, RANSAC orange", fontsize=9)
    fig.suptitle(f"Held-out CMU motion 01_03, frame {frame}: detections (red) and triangulated skeleton")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--frames", type=int, default=500, help="frames of the held-out motion (50 Hz)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-network", action="store_true", help="skip the network timing")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)

    cams = load_h36m_camera_parameters()["S9"]
    cameras = [cams[name] for name in H36M_CAMERAS]
    clip = load_cmu_motion(MOTIONS["test"], rate_hz=50.0, unit="mm")
    joints = place_motion(clip, translation_xy=(0.0, 0.0), heading_rad=0.0).joints[: args.frames]
    detections, confidences, outliers = simulate_detections(cameras, joints, rng)
    rows, est = triangulation_table(cameras, joints, detections, confidences)

    lines = [
        "# lt_core demo",
        "",
        f"Held-out CMU motion {clip.name}: {len(joints)} frames at 50 Hz, "
        "Human3.6M cameras of S9 (with distortion).",
        f"Simulated detector: 3 px noise, {outliers.mean():.0%} of detections grossly wrong (40-160 px).",
        "",
        "| triangulation | MPJPE abs (mm) | MPJPE rel. pelvis (mm) | time, all frames (ms) |",
        "|---|---|---|---|",
    ]
    lines += [f"| {n} | {a:.1f} | {r:.1f} | {t:.0f} |" for n, a, r, t in rows]
    report = {"triangulation": [dict(method=n, mpjpe_mm=a, mpjpe_rel_mm=r, time_ms=t) for n, a, r, t in rows]}

    if not args.skip_network:
        timing = pipeline_timing(cameras)
        report["pipeline_live_vol_softmax_ms"] = timing
        lines += [
            "",
            "Live network preset `live_vol_softmax` through the whole pipeline, 4 views of 1000x1000:",
            "images of noise: timing only (accuracy: `make demo` and `lt-eval`).",
            "",
            "| stage | ms (median) |",
            "|---|---|",
        ]
        lines += [f"| {k} | {v:.1f} |" for k, v in timing.items()]

    frame = int(np.argmax(outliers.sum(axis=(1, 2))))  # the frame with the most gross errors
    figure = args.out / "demo.png"
    draw_figure(figure, cameras, joints, est, detections, frame)
    lines += ["", f"Figure: {figure}"]
    text = "\n".join(lines) + "\n"
    (args.out / "report.md").write_text(text)
    (args.out / "report.json").write_text(json.dumps(report, indent=2))
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
