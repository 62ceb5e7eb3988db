"""Test helper process: publishes small images on several topics with jittered header stamps.

Frame i of every topic is stamped ``base + i * period + jitter`` (jitter uniform in
[-jitter, +jitter], seeded, different per topic) and carries ``frame_id = "<topic name>:<i>"`` so
that a receiver can tell which frame it got. After ``--frames`` frames the topic named by
``--stop`` stops while the others go on for ``--after-stop`` frames. The topics are published in
a shuffled order within each frame, so receivers see the streams interleave differently.

Publishing starts once every publisher has ``--subscribers`` matched subscriptions (nothing is
lost to discovery). When done the process prints DONE and stays alive until SIGINT/SIGTERM:
reliable samples still being acknowledged would be lost if its writers went away at once.

Run by tests/ros/test_time_sync.py through the ``spawn_ros_process`` fixture.
"""

from __future__ import annotations

import argparse
import random
import sys
import time

import rclpy
from builtin_interfaces.msg import Time
from rclpy.executors import ExternalShutdownException
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", required=True, help="topic namespace, e.g. /sync_test")
    parser.add_argument("--topics", nargs="+", required=True)
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--stop", default=None, help="topic that stops after --frames")
    parser.add_argument("--after-stop", type=int, default=0)
    parser.add_argument(
        "--period", type=float, default=0.02, help="seconds between frames (stamps and pacing)"
    )
    parser.add_argument("--jitter", type=float, default=0.003, help="largest stamp offset, seconds")
    parser.add_argument("--base-ns", type=int, default=1_700_000_000 * 10**9)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--subscribers", type=int, default=1)
    parser.add_argument("--discovery-timeout", type=float, default=30.0)
    args = parser.parse_args(argv)

    rclpy.init()
    node = rclpy.create_node("jittered_image_publisher")
    # Reliable with room for the whole run: the test checks exact set counts.
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
    pubs = {t: node.create_publisher(Image, f"{args.prefix}/{t}", qos) for t in args.topics}

    deadline = time.monotonic() + args.discovery_timeout
    while any(p.get_subscription_count() < args.subscribers for p in pubs.values()):
        if time.monotonic() > deadline:
            counts = {t: p.get_subscription_count() for t, p in pubs.items()}
            print(f"ERROR: subscribers not matched after {args.discovery_timeout} s: {counts}", flush=True)
            return 2
        time.sleep(0.01)
    print("MATCHED", flush=True)

    rng = random.Random(args.seed)
    jitter_ns = int(args.jitter * 1e9)
    period_ns = int(args.period * 1e9)
    width, height = 16, 8
    for i in range(args.frames + args.after_stop):
        order = list(args.topics)
        rng.shuffle(order)
        for topic in order:
            if i >= args.frames and topic == args.stop:
                continue
            stamp = args.base_ns + i * period_ns + rng.randint(-jitter_ns, jitter_ns)
            msg = Image()
            msg.header.stamp = Time(sec=stamp // 10**9, nanosec=stamp % 10**9)
            msg.header.frame_id = f"{topic}:{i}"
            msg.height, msg.width, msg.encoding, msg.step = height, width, "mono8", width
            msg.data = bytes([i % 256]) * (width * height)
            pubs[topic].publish(msg)
        time.sleep(args.period)
    print("DONE", flush=True)

    try:
        while rclpy.ok():
            time.sleep(0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
