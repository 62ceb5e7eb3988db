"""learnable_triangulation.time_sync: the message_filters stand-in.

In-process tests drive the synchroniser through fake input filters; the last test sends real
images over DDS from a child process.
"""

from __future__ import annotations

import sys
import threading
import types
from pathlib import Path

import pytest
from builtin_interfaces.msg import Time
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import Header

from learnable_triangulation import time_sync
from learnable_triangulation.time_sync import (
    ApproximateTimeSynchronizer,
    SimpleFilter,
    Subscriber,
    TimeSynchronizer,
    message_filters_module,
)

NS = 10**9
PUBLISHER_SCRIPT = Path(__file__).with_name("jittered_image_publisher.py")
EXACT = 1e-9  # slop of 1 ns: identical stamps only (spread < slop)


class FakeInput(SimpleFilter):
    """An input filter with a topic name, fed by hand."""

    def __init__(self, topic: str, node=None):
        super().__init__()
        self.topic = topic
        if node is not None:
            self.node = node

    def getTopic(self):  # noqa: N802
        return self.topic


def msg(stamp_ns: int, tag: str = "") -> Image:
    m = Image()
    m.header = Header(stamp=Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS), frame_id=tag)
    return m


def collect(sync):
    out = []
    sync.registerCallback(lambda *msgs: out.append(msgs))
    return out


def test_sets_in_input_order_with_extra_args():
    a, b, c = FakeInput("/a"), FakeInput("/b"), FakeInput("/c")
    sync = ApproximateTimeSynchronizer([a, b, c], queue_size=5, slop=0.01)
    got = []
    sync.registerCallback(lambda *args: got.append(args), "extra", 7)
    # Arrival order differs from the input order, and from frame to frame.
    c.signalMessage(msg(1 * NS + 3_000_000, "c1"))
    a.signalMessage(msg(1 * NS, "a1"))
    assert got == []
    b.signalMessage(msg(1 * NS - 2_000_000, "b1"))
    b.signalMessage(msg(2 * NS, "b2"))
    a.signalMessage(msg(2 * NS + 1_000_000, "a2"))
    c.signalMessage(msg(2 * NS - 8_000_000, "c2"))  # spread 9 ms, below the 10 ms slop
    assert [[m.header.frame_id for m in s[:3]] for s in got] == [["a1", "b1", "c1"], ["a2", "b2", "c2"]]
    assert all(s[3:] == ("extra", 7) for s in got)
    assert sync.stream_names == ("/a", "/b", "/c")


def test_slop_is_exclusive_and_limits_the_spread():
    # As message_filters (Jazzy): a set's spread must be strictly below slop.
    a, b = FakeInput("/a"), FakeInput("/b")
    sync = ApproximateTimeSynchronizer([a, b], queue_size=5, slop=0.01)
    got = collect(sync)
    a.signalMessage(msg(NS))
    b.signalMessage(msg(NS + 10_000_000))  # exactly slop: too far
    assert got == []
    a.signalMessage(msg(2 * NS))
    b.signalMessage(msg(2 * NS + 9_999_999))  # 1 ns below slop
    assert len(got) == 1 and got[0][0].header.stamp.sec == 2


def test_zero_slop_matches_nothing():
    # message_filters' ApproximateTimeSynchronizer never matches with slop 0.0, not even
    # identical stamps; the node therefore requires sync_slop > 0.
    a, b = FakeInput("/a"), FakeInput("/b")
    sync = ApproximateTimeSynchronizer([a, b], queue_size=5, slop=0.0)
    got = collect(sync)
    for t in (NS, 2 * NS):
        a.signalMessage(msg(t))
        b.signalMessage(msg(t))
    assert got == [] and sync.stats.emitted_sets == 0


def test_stopped_input_gives_no_sets_and_queues_stay_bounded():
    a, b, c = FakeInput("/a"), FakeInput("/b"), FakeInput("/c")
    sync = ApproximateTimeSynchronizer([a, b, c], queue_size=4, slop=0.005)
    got = collect(sync)
    for i in range(3):
        for f in (a, b, c):
            f.signalMessage(msg(NS + i * 40_000_000))
    assert len(got) == 3
    for i in range(3, 20):  # /c stopped
        a.signalMessage(msg(NS + i * 40_000_000))
        b.signalMessage(msg(NS + i * 40_000_000))
    assert len(got) == 3
    stats = sync.stats
    assert stats.emitted_sets == 3
    assert stats.queued == {"/a": 4, "/b": 4, "/c": 0}
    assert stats.dropped_by_stream["/a"]["queue_full"] == 13
    for name in sync.stream_names:
        assert stats.received[name] == 3 + sum(stats.dropped_by_stream[name].values()) + stats.queued[name]


def test_time_synchronizer_needs_identical_stamps():
    a, b = FakeInput("/a"), FakeInput("/b")
    sync = TimeSynchronizer([a, b], queue_size=3)
    got = collect(sync)
    a.signalMessage(msg(NS))
    b.signalMessage(msg(NS + 1))
    assert got == []
    a.signalMessage(msg(2 * NS))
    b.signalMessage(msg(2 * NS))
    assert len(got) == 1


def test_backward_jump_resets_and_sync_resumes():
    a, b = FakeInput("/a"), FakeInput("/b")
    sync = ApproximateTimeSynchronizer([a, b], queue_size=3, slop=0.001)
    got = collect(sync)
    for t in (10 * NS, 11 * NS):
        a.signalMessage(msg(t))
        b.signalMessage(msg(t))
    for t in (1 * NS, 2 * NS):  # a bag loop: stamps start again
        a.signalMessage(msg(t))
        b.signalMessage(msg(t))
    assert [s[0].header.stamp.sec for s in got] == [10, 11, 1, 2]
    assert sync.stats.time_jumps >= 1


def test_repeated_topics_get_distinct_stream_names():
    a, b = FakeInput("/same"), FakeInput("/same")
    sync = ApproximateTimeSynchronizer([a, b], queue_size=3, slop=EXACT)
    assert sync.stream_names == ("0:/same", "1:/same")
    got = collect(sync)
    a.signalMessage(msg(NS, "first"))
    b.signalMessage(msg(NS, "second"))
    assert [m.header.frame_id for m in got[0]] == ["first", "second"]


def test_headerless_messages():
    clock = types.SimpleNamespace(now=lambda: types.SimpleNamespace(nanoseconds=5 * NS))
    node = types.SimpleNamespace(get_clock=lambda: clock)
    a, b = FakeInput("/a", node=node), FakeInput("/b", node=node)
    strict = ApproximateTimeSynchronizer([a, b], queue_size=3, slop=0.1)
    with pytest.raises(TypeError, match="no header"):
        a.signalMessage(object())

    a2, b2 = FakeInput("/a", node=node), FakeInput("/b", node=node)
    lax = ApproximateTimeSynchronizer([a2, b2], queue_size=3, slop=0.1, allow_headerless=True)
    got = collect(lax)
    a2.signalMessage("no header 1")
    b2.signalMessage("no header 2")
    assert got == [("no header 1", "no header 2")]
    assert strict.stats.emitted_sets == 0


def test_reconnecting_inputs_detaches_the_old_ones():
    a, b, c = FakeInput("/a"), FakeInput("/b"), FakeInput("/c")
    sync = ApproximateTimeSynchronizer([a, b], queue_size=3, slop=EXACT)
    got = collect(sync)
    sync.connectInput([a, c])
    b.signalMessage(msg(NS))  # no longer an input: must not count
    a.signalMessage(msg(NS))
    assert got == []
    c.signalMessage(msg(NS))
    assert len(got) == 1 and sync.stream_names == ("/a", "/c")
    assert not b.callbacks


def test_concurrent_inputs_are_serialised():
    """Four threads feed four inputs; output callbacks never overlap and every frame is matched."""
    n_frames, topics = 300, ["/a", "/b", "/c", "/d"]
    inputs = [FakeInput(t) for t in topics]
    sync = ApproximateTimeSynchronizer(inputs, queue_size=n_frames, slop=EXACT)
    inside, overlaps, stamps = [0], [0], []

    def on_set(*msgs):
        inside[0] += 1
        if inside[0] > 1:
            overlaps[0] += 1
        assert len({m.header.stamp.nanosec for m in msgs}) == 1
        stamps.append(msgs[0].header.stamp.nanosec)
        inside[0] -= 1

    sync.registerCallback(on_set)
    start = threading.Barrier(len(inputs))

    def feed(f):
        start.wait()
        for i in range(n_frames):
            f.signalMessage(msg(NS + i * 1000))

    threads = [threading.Thread(target=feed, args=(f,)) for f in inputs]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert overlaps[0] == 0
    assert len(stamps) == n_frames and stamps == sorted(stamps)
    assert sync.stats.total_received == n_frames * len(inputs)


def test_message_filters_module_selection(monkeypatch):
    fake = types.ModuleType("message_filters")
    monkeypatch.setitem(sys.modules, "message_filters", fake)
    assert message_filters_module() == (fake, True)
    assert message_filters_module(prefer_builtin=True) == (time_sync, False)
    monkeypatch.setitem(sys.modules, "message_filters", None)  # None in sys.modules: ImportError
    assert message_filters_module() == (time_sync, False)


def test_subscriber_wraps_an_rclpy_subscription(ros_node):
    sub = Subscriber(ros_node, Image, "camera/image", qos_profile=5)
    assert sub.msg_type is Image
    assert sub.getTopic() == "/camera/image"
    assert sub.topic_name == "/camera/image"  # forwarded to the rclpy subscription
    assert ros_node.count_subscribers("/camera/image") == 1
    sub.close()
    assert ros_node.count_subscribers("/camera/image") == 0


def test_real_dds_three_cameras(ros_node, spawn_ros_process, wait_for):
    """Images from another process: complete sets only, in input order, within slop; none once
    one camera stops."""
    frames, after_stop, slop = 25, 15, 0.008  # jitter 3 ms, period 20 ms: frames cannot mix
    prefix = "/sync_test"
    input_order = ["cam2", "cam0", "cam1"]  # not the publisher's order
    qos = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    # One mutually exclusive group per input: the executor's threads feed different inputs
    # concurrently (the synchroniser's lock is exercised) while each topic stays in order. A
    # shared reentrant group could reorder one topic's messages, and a message handled after
    # the next frame's set was emitted is dropped as too old.
    subs = [
        Subscriber(
            ros_node,
            Image,
            f"{prefix}/{name}",
            qos_profile=qos,
            callback_group=MutuallyExclusiveCallbackGroup(),
        )
        for name in input_order
    ]
    sync = ApproximateTimeSynchronizer(subs, queue_size=10, slop=slop)
    sets = []
    sync.registerCallback(lambda *args: sets.append(args), "tag")
    received = dict.fromkeys(input_order, 0)
    lock = threading.Lock()

    def count(_msg, name):
        with lock:
            received[name] += 1

    # Registered after the synchroniser: a message is counted once the synchroniser has seen it.
    for name, sub in zip(input_order, subs):
        sub.registerCallback(count, name)

    proc = spawn_ros_process(
        [
            PUBLISHER_SCRIPT,
            "--prefix",
            prefix,
            "--topics",
            "cam0",
            "cam1",
            "cam2",
            "--frames",
            frames,
            "--stop",
            "cam1",
            "--after-stop",
            after_stop,
            "--period",
            "0.02",
            "--jitter",
            "0.003",
            "--seed",
            "3",
        ],
        name="publisher",
    )
    expected = {"cam0": frames + after_stop, "cam1": frames, "cam2": frames + after_stop}
    executor = MultiThreadedExecutor(num_threads=3, context=ros_node.context)
    executor.add_node(ros_node)
    try:
        # DONE: the publisher has sent everything, so the counts below are final.
        done = wait_for(
            lambda: (received == expected and "DONE" in proc.read_output()) or proc.poll() is not None,
            timeout=60,
            spin_node=executor,
        )
    finally:
        executor.remove_node(ros_node)
        executor.shutdown()
    assert proc.poll() is None, f"publisher exited with {proc.returncode}:\n{proc.read_output()}"
    assert done, f"timed out: received {received}, expected {expected}"

    # Every frame of the first phase forms one set; the second phase (cam1 stopped) none.
    assert len(sets) == frames, sync.stats
    previous = -1
    for s in sets:
        *msgs, tag = s
        assert tag == "tag"
        names = [m.header.frame_id.split(":")[0] for m in msgs]
        assert names == input_order
        assert len({m.header.frame_id.split(":")[1] for m in msgs}) == 1, [m.header.frame_id for m in msgs]
        ns = [m.header.stamp.sec * NS + m.header.stamp.nanosec for m in msgs]
        assert max(ns) - min(ns) < slop * NS
        assert min(ns) > previous
        previous = max(ns)
    stats = sync.stats
    assert stats.emitted_sets == frames
    assert stats.received == {f"{prefix}/{n}": expected[n] for n in input_order}
