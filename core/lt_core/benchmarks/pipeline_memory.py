"""Does the pipeline's per-set state grow? (``python -m lt_core.benchmarks.pipeline_memory``)

The vendored real footage (balancing, 4 cameras) through ONE ``PosePipeline`` in this process, as
the node's model process runs it: ``--warmup`` sets, then ``--passes`` passes over the clip
forwards and back (continuous motion: one track, never restarted), 30 sets/s of stamps. After each
pass: the process's RSS and the Python heap traced by ``tracemalloc`` (started after the warm-up),
then the heap's largest growths by source line. Memory, not speed: the figures do not depend on
the host's speed. The frames are decoded once and kept (about 2.4 GB for the 100 sets).
"""

from __future__ import annotations

import argparse
import gc
import tracemalloc
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[3]
DEFAULT_CONFIG = REPO_ROOT / "config" / "pipeline" / "default.yaml"


def rss_mb() -> float:
    """This process's resident set size (MB, from /proc)."""
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def main(argv=None) -> int:
    from lt_core.camera import load_rig
    from lt_core.datasets.pose2sim import demo_trial
    from lt_core.datasets.video import VideoReader
    from lt_core.pipeline import PipelineConfig, PosePipeline

    ap = argparse.ArgumentParser(
        prog="python -m lt_core.benchmarks.pipeline_memory", description=__doc__.split("\n")[0]
    )
    ap.add_argument("--warmup", type=int, default=100, help="sets before the measurement (default 100)")
    ap.add_argument("--passes", type=int, default=4, help="forward-and-back passes measured (default 4)")
    ap.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    args = ap.parse_args(argv)
    info = demo_trial("balancing")
    names = list(info.camera_names)
    by_name = {c.name: c.with_unit("mm") for c in load_rig(info.calibration_toml, unit="m")}
    cameras = [by_name[n] for n in names]
    views = []
    for name in names:
        with VideoReader(info.videos[name]) as reader:
            views.append([reader.read() for _ in range(100)])
    sets = [[v[k] for v in views] for k in range(100)]
    order = list(range(100)) + list(range(98, 0, -1))  # forwards and back: no jump
    pipeline = PosePipeline(PipelineConfig.from_yaml(args.config))
    stamp = 0.0
    for k in range(args.warmup):
        pipeline.process(sets[order[k % len(order)]], cameras, color_order="bgr", stamp_s=stamp)
        stamp += 1 / 30
    gc.collect()
    tracemalloc.start(10)
    start_heap = tracemalloc.take_snapshot()
    start_rss = rss_mb()
    print(f"after {args.warmup} warm-up sets: RSS {start_rss:.1f} MB", flush=True)
    born = 0
    for n in range(args.passes):
        for k in order:
            born += len(pipeline.process(sets[k], cameras, color_order="bgr", stamp_s=stamp).tracks_born)
            stamp += 1 / 30
        gc.collect()
        heap = tracemalloc.get_traced_memory()[0] / 1e6
        grown = rss_mb() - start_rss
        print(
            f"pass {n + 1} ({len(order)} sets): RSS {rss_mb():.1f} MB ({grown:+.1f}), "
            f"Python heap +{heap:.2f} MB"
        )
    print("largest heap growths:")
    for stat in tracemalloc.take_snapshot().compare_to(start_heap, "lineno")[:8]:
        print(f"  {stat}")
    print(f"tracks born during the measured passes: {born}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
