"""Throughput of the stream synchroniser (``python -m lt_core.benchmarks.sync``).

The workload imitates cameras at 30 Hz with a few milliseconds of stamp jitter, delivered with
arrivals shuffled within a short window (as several subscriber callbacks would interleave), and
one stream losing some frames so that the drop paths run too.
"""

from __future__ import annotations

import argparse
import random
import time

from lt_core.sync import ApproximateTimePolicy

PERIOD_NS = 33_333_333
JITTER_NS = 3_000_000
SLOP_S = 0.010


def _arrivals(num_streams: int, frames: int, seed: int, loss: float = 0.02):
    rng = random.Random(seed)
    names = [f"cam{i}" for i in range(num_streams)]
    events = []
    for f in range(frames):
        base = 10**15 + f * PERIOD_NS  # about 11.6 days: stamps of a live clock are this large
        for n, name in enumerate(names):
            if n == 0 and rng.random() < loss:
                continue
            events.append((name, base + rng.randint(-JITTER_NS, JITTER_NS), f))
    # Bounded local shuffling: an event moves by less than one frame's worth of arrivals.
    keys = [i + rng.uniform(0, num_streams) for i in range(len(events))]
    return names, [e for _, e in sorted(zip(keys, events))]


def benchmark_sync(
    stream_counts=(4, 16), frames: int = 20_000, queue_size: int = 16, seed: int = 0
) -> list[dict]:
    """One row per stream count: items, seconds, items_per_s, sets, dropped."""
    rows = []
    for num_streams in stream_counts:
        names, events = _arrivals(num_streams, frames, seed)
        policy = ApproximateTimePolicy(names, SLOP_S, queue_size)
        add = policy.add
        start = time.perf_counter()
        for name, stamp, item in events:
            add(name, stamp, item)
        seconds = time.perf_counter() - start
        stats = policy.stats
        rows.append(
            {
                "streams": num_streams,
                "items": len(events),
                "seconds": seconds,
                "items_per_s": len(events) / seconds,
                "sets": stats.emitted_sets,
                "dropped": stats.total_dropped,
            }
        )
    return rows


def markdown_table(rows: list[dict]) -> str:
    lines = ["| streams | items | seconds | items/s | sets | dropped |", "|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['streams']} | {r['items']} | {r['seconds']:.3f} | {r['items_per_s']:,.0f} "
            f"| {r['sets']} | {r['dropped']} |"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--streams", type=int, nargs="+", default=[4, 16])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--queue-size", type=int, default=16)
    args = parser.parse_args()
    print(markdown_table(benchmark_sync(args.streams, args.frames, args.queue_size)))
