"""Whole-pipeline latency for one synchronised set (``python -m lt_core.benchmarks.pipeline``).

Four Human3.6M cameras (S9 calibration, real lens distortion, 1000x1000 images), given person
boxes (the steady tracking state: one backbone pass per view) and the coarse whole-frame pass
(tracking lost: two passes). Random weights: speed does not depend on them. Precisions default to
fp32, plus bf16 where this CPU has bf16 units (emulated bf16 is many times slower: skipped, and
the output says so).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from lt_core.camera import load_h36m_camera_parameters
from lt_core.pipeline import PipelineConfig, PosePipeline
from lt_core.precision import PRECISIONS

from .models import default_dtypes

H36M_CAMERAS = ("54138969", "55011271", "58860488", "60457274")


def bench_pipeline(
    preset: str = "live_vol_softmax", precision: str = "auto", repeats: int = 10, threads: int = 2
) -> list[dict]:
    """Rows of median / p95 latency per box mode; ``precision`` is reported as resolved."""
    torch.set_num_threads(threads)
    cams = load_h36m_camera_parameters()["S9"]
    cameras = [cams[n] for n in H36M_CAMERAS]
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (c.height, c.width, 3), dtype=np.uint8) for c in cameras]
    boxes = [(300.0, 200.0, 700.0, 600.0)] * len(cameras)
    pipe = PosePipeline(PipelineConfig(model=preset, precision=precision, track=False))
    rows = []
    for mode, kwargs in (("given boxes", {"boxes": boxes}), ("coarse pass", {})):
        pipe.process(images, cameras, **kwargs)  # warm-up
        runs = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            res = pipe.process(images, cameras, **kwargs)
            runs.append((time.perf_counter() - t0) * 1000.0)
            stages = res.timings_ms
        rows.append(
            dict(
                preset=preset,
                precision=pipe.precision,
                mode=mode,
                median_ms=float(np.median(runs)),
                p95_ms=float(np.percentile(runs, 95)),
                stages=", ".join(f"{k} {v:.0f}" for k, v in stages.items() if k != "total"),
            )
        )
    return rows


def markdown_table(rows: list[dict]) -> str:
    lines = [
        "| preset | precision | boxes | median ms | p95 ms | last run's stages (ms) |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['preset']} | {r['precision']} | {r['mode']} | "
        f"{r['median_ms']:.0f} | {r['p95_ms']:.0f} | {r['stages']} |"
        for r in rows
    ]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["live_vol_softmax", "live_alg"])
    parser.add_argument(
        "--precisions",
        nargs="+",
        choices=PRECISIONS,
        default=None,
        help="default: fp32, and bf16 where this CPU has bf16 units",
    )
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args(argv)
    note = None
    if args.precisions is None:
        args.precisions, note = default_dtypes()
    if note:
        print(note)
    rows = []
    for preset in args.presets:
        for precision in args.precisions:
            rows += bench_pipeline(preset, precision, args.repeats, args.threads)
    print(markdown_table(rows))


if __name__ == "__main__":
    main()
