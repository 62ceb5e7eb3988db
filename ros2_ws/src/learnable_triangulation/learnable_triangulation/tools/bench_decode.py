"""How long the node takes to decode a set's images, with one decoding thread or several.

    python -m learnable_triangulation.tools.bench_decode [--bag BAG] [--threads 1 2 4] [--reductions 1 2 4]

Reads complete image sets (every camera at one stamp) from a bag, as the node receives them
(CDR deserialised into rclpy messages), and times ``conversions.decode_images``, the node's own
decoding step, on a pool of each size (``decode_threads``) and, with ``--reductions``, with JPEGs
decoded at 1/2, 1/4 or 1/8 as ``reduced_decoding`` does while tracking. Without ``--bag`` it uses the demo's
JPEG bag (4 Human3.6M cameras at 1000x1000), made first if needed. Prints a Markdown table.
This times decoding alone: in the node the pool shares the cores with the executor, the model
and, in the demo, the bag player (see the README's benchmarks for the end-to-end effect).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import statistics
import sys
import time
from pathlib import Path

from learnable_triangulation.conversions import REDUCTIONS, ImageConversionError, decode_images
from learnable_triangulation.tools import bag_tools

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


def read_image_sets(bag: Path, max_sets: int) -> list[list]:
    """The first ``max_sets`` stamps at which every image topic of ``bag`` has a message, each as
    a list of rclpy messages in topic order."""
    from rclpy.serialization import deserialize_message
    from rosbags.rosbag2 import Reader

    by_stamp: dict[int, dict[str, object]] = {}
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.msgtype in IMAGE_TYPES]
        if not conns:
            raise bag_tools.BagToolError(f"{bag}: no Image or CompressedImage topic")
        topics = sorted(c.topic for c in conns)
        complete = []
        for conn, t, raw in reader.messages(connections=conns):
            entry = by_stamp.setdefault(t, {})
            entry[conn.topic] = deserialize_message(raw, bag_tools.rclpy_type(conn.msgtype))
            if len(entry) == len(topics):
                complete.append([entry[topic] for topic in topics])
                del by_stamp[t]
                if len(complete) == max_sets:
                    break
    if not complete:
        raise bag_tools.BagToolError(f"{bag}: no stamp with an image on every one of {topics}")
    return complete


def time_decoding(sets: list[list], threads: int, repeats: int, reduction: int = 1) -> float:
    """Median over ``repeats`` passes of the mean milliseconds to decode one set (JPEGs at
    ``1 / reduction``)."""
    pool = concurrent.futures.ThreadPoolExecutor(threads) if threads > 1 else None
    reductions = [reduction] * len(sets[0])
    try:
        for out in decode_images(sets[0], pool, reductions):  # warm-up; undecodable images are an error
            if isinstance(out, ImageConversionError):
                raise bag_tools.BagToolError(f"an image of the bag does not decode: {out}")
        per_pass = []
        for _ in range(repeats):
            start = time.perf_counter()
            for images in sets:
                decode_images(images, pool, reductions)
            per_pass.append((time.perf_counter() - start) / len(sets) * 1e3)
        return statistics.median(per_pass)
    finally:
        if pool is not None:
            pool.shutdown()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="bench_decode", description=__doc__.split("\n")[0])
    ap.add_argument(
        "--bag", type=Path, help="bag with image topics (default: the demo's JPEG bag, made if needed)"
    )
    ap.add_argument(
        "--out", type=Path, default=Path("out/demo"), help="the demo's folder, for the default bag"
    )
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2, 4], help="pool sizes (default 1 2 4)")
    ap.add_argument(
        "--reductions",
        type=int,
        nargs="+",
        default=[1],
        choices=REDUCTIONS,
        help="JPEG decoding reductions (default 1: whole images)",
    )
    ap.add_argument("--sets", type=int, default=20, help="image sets timed (default 20)")
    ap.add_argument(
        "--repeats", type=int, default=7, help="passes over the sets (default 7; the median is reported)"
    )
    args = ap.parse_args(argv)
    if min(args.threads) < 1 or args.sets < 1 or args.repeats < 1:
        ap.error("--threads, --sets and --repeats must be positive")
    try:
        bag = args.bag
        if bag is None:
            from learnable_triangulation.tools import demo

            bag, _ = demo.prepare_bag(demo.prepare_data(args.out, 150, 7), transport="compressed")
        if not (bag / "metadata.yaml").is_file():
            raise bag_tools.BagToolError(f"{bag} is not a rosbag2 bag (no metadata.yaml)")
        sets = read_image_sets(bag, args.sets)
    except (bag_tools.BagToolError, FileNotFoundError, ValueError) as exc:
        print(f"bench_decode: error: {exc}", file=sys.stderr)
        return 1
    first = sets[0][0]
    kind = f"{first.format} CompressedImage" if hasattr(first, "format") else f"{first.encoding} Image"
    print(f"Decoding {len(sets)} sets of {len(sets[0])} images ({kind}) from {bag}\n")
    print("| decode_threads | reduction | ms per set (median) | speed-up |")
    print("|---:|---:|---:|---:|")
    base = None
    for n in args.threads:
        for r in args.reductions:
            ms = time_decoding(sets, n, args.repeats, r)
            base = base or ms
            print(f"| {n} | 1/{r} | {ms:.1f} | {base / ms:.2f}x |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
