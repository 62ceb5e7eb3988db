"""lt-bag (learnable_triangulation.tools.bag_tools): dataset -> bag, play, record, eval."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from learnable_triangulation.tools import bag_tools
from lt_core.datasets import h36m_format as fmt
from lt_core.synth.generate import generate_dataset

NS = 1_000_000_000


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    generate_dataset(root, frames=3, num_rigs=1, image_size=(160, 160), progress=False)
    labels = fmt.load_labels(root / fmt.LABELS_FILENAME)
    return root, labels


@pytest.fixture(scope="module")
def bag(dataset, tmp_path_factory):
    root, labels = dataset
    out = tmp_path_factory.mktemp("bags") / "raw"
    assert (
        bag_tools.main(
            [
                "from-h36m",
                "--root",
                str(root),
                "--subject",
                labels["subject_names"][0],
                "--action",
                labels["action_names"][0],
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    return out


def _read(path):
    ts = bag_tools.make_typestore()
    msgs = {}
    with Reader(path) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for c, t, raw in reader.messages():
            msgs.setdefault(c.topic, []).append((t, ts.deserialize_cdr(raw, c.msgtype)))
    return types, msgs


def test_from_h36m_bag_contents(dataset, bag):
    root, labels = dataset
    raw_cams = list(labels["camera_names"])
    cams = [bag_tools.ros_camera_name(c) for c in raw_cams]
    assert all(c == r or c == "cam_" + r for c, r in zip(cams, raw_cams))
    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap"))
    types, msgs = _read(bag)
    expected = (
        {f"/{c}/image_raw" for c in cams}
        | {f"/{c}/camera_info" for c in cams}
        | {"/camera_rig", "/ground_truth/skeleton"}
    )
    assert set(types) == expected
    assert types["/camera_rig"] == "lt_msgs/msg/CameraRig"
    meta = (bag / "metadata.yaml").read_text()
    assert "version: 9" in meta and "storage_identifier: mcap" in meta
    with Reader(bag) as reader:
        rig_conn = next(c for c in reader.connections if c.topic == "/camera_rig")
        assert rig_conn.ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    assert types["/ground_truth/skeleton"] == "lt_msgs/msg/Skeleton3D"
    frames = np.sort(labels["table"]["frame_idx"])
    want_ns = [int(round(f / 50.0 * NS)) for f in frames]
    for c_idx, cam in enumerate(cams):
        imgs = msgs[f"/{cam}/image_raw"]
        assert [t for t, _ in imgs] == want_ns
        for t, m in imgs:
            assert (m.width, m.height, m.encoding) == (160, 160, "rgb8")
            assert m.header.stamp.sec * NS + m.header.stamp.nanosec == t
            assert len(m.data) == 160 * 160 * 3
        infos = msgs[f"/{cam}/camera_info"]
        assert len(infos) == 3
        info = infos[0][1]
        rec = labels["cameras"][0, c_idx]
        np.testing.assert_allclose(np.asarray(info.k).reshape(3, 3), rec["K"], rtol=1e-6)
        np.testing.assert_allclose(info.d, rec["dist"], rtol=1e-6, atol=1e-9)
        assert info.distortion_model == "plumb_bob" and (info.width, info.height) == (160, 160)
        # The first image decodes to the stored JPEG's pixels.
        import cv2

        jpg = cv2.imread(
            str(
                fmt.image_path(
                    root,
                    labels["subject_names"][0],
                    labels["action_names"][0],
                    raw_cams[c_idx],
                    int(frames[0]),
                )
            )
        )
        np.testing.assert_array_equal(np.asarray(imgs[0][1].data).reshape(160, 160, 3), jpg[:, :, ::-1])
    rigs = msgs["/camera_rig"]
    assert len(rigs) == 1
    rig = rigs[0][1]
    assert rig.header.frame_id == "world" and [c.name for c in rig.cameras] == cams
    for c_idx, cal in enumerate(rig.cameras):
        rec = labels["cameras"][0, c_idx]
        centre_mm = -rec["R"].T.astype(np.float64) @ rec["t"].astype(np.float64).reshape(3)
        pos = np.array([cal.pose.position.x, cal.pose.position.y, cal.pose.position.z])
        np.testing.assert_allclose(pos, centre_mm / 1000.0, atol=1e-5)
    sks = msgs["/ground_truth/skeleton"]
    assert [t for t, _ in sks] == want_ns
    rows = labels["table"][np.argsort(labels["table"]["frame_idx"])]
    for (_, sk), row in zip(sks, rows):
        pos = np.array([[p.x, p.y, p.z] for p in sk.positions])
        np.testing.assert_allclose(pos, row["keypoints"] / 1000.0, atol=1e-6)
        assert len(sk.joint_names) == 17 and all(sk.valid)


def test_compressed_and_synthetic_defaults(dataset, tmp_path):
    root, labels = dataset
    out = tmp_path / "jpeg"
    assert (
        bag_tools.main(
            [
                "from-synthetic",
                "--root",
                str(root),
                "--compressed",
                "--rate",
                "25",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    types, msgs = _read(out)
    cam = labels["camera_names"][0]
    topic = f"/{bag_tools.ros_camera_name(cam)}/image_raw/compressed"
    assert types[topic] == "sensor_msgs/msg/CompressedImage"
    frames = np.sort(labels["table"]["frame_idx"])
    assert [t for t, _ in msgs[topic]] == [int(round(f / 25.0 * NS)) for f in frames]
    stored = fmt.image_path(
        root, labels["subject_names"][0], labels["action_names"][0], cam, int(frames[0])
    ).read_bytes()
    assert bytes(msgs[topic][0][1].data) == stored and msgs[topic][0][1].format == "jpeg"


def test_bench_decode_times_the_sets_of_a_bag(dataset, bag, tmp_path, capsys):
    from learnable_triangulation.tools import bench_decode

    root, labels = dataset
    out = tmp_path / "jpeg"
    assert (
        bag_tools.main(
            ["from-synthetic", "--root", str(root), "--compressed", "--out", str(out), "--no-progress"]
        )
        == 0
    )
    sets = bench_decode.read_image_sets(out, max_sets=10)
    n_cams = len(labels["camera_names"])
    assert len(sets) == 3 and all(len(s) == n_cams for s in sets)  # 3 frames, every camera
    stamps = [{(m.header.stamp.sec, m.header.stamp.nanosec) for m in s} for s in sets]
    assert all(len(s) == 1 for s in stamps)  # one stamp per set
    argv = [
        "--bag",
        str(out),
        "--threads",
        "1",
        "2",
        "--reductions",
        "1",
        "4",
        "--sets",
        "2",
        "--repeats",
        "1",
    ]
    assert bench_decode.main(argv) == 0
    text = capsys.readouterr().out
    assert f"2 sets of {n_cams} images (jpeg CompressedImage)" in text
    rows = [line for line in text.splitlines() if line.startswith("| 1 |") or line.startswith("| 2 |")]
    assert [r.split("|")[2].strip() for r in rows] == ["1/1", "1/4", "1/1", "1/4"]
    assert all(float(r.split("|")[3]) > 0.0 for r in rows)
    # The raw bag works too; a folder that is no bag is a clear error.
    assert bench_decode.main(["--bag", str(bag), "--threads", "1", "--sets", "1", "--repeats", "1"]) == 0
    assert "rgb8 Image" in capsys.readouterr().out
    assert bench_decode.main(["--bag", str(tmp_path), "--threads", "1"]) == 1
    assert "not a rosbag2 bag" in capsys.readouterr().err


def test_errors(dataset, tmp_path, capsys):
    root, labels = dataset
    base = ["from-h36m", "--root", str(root), "--out", str(tmp_path / "x"), "--no-progress"]
    assert bag_tools.main(base + ["--subject", "S99", "--action", labels["action_names"][0]]) == 2
    err = capsys.readouterr().err
    assert "unknown subject 'S99'" in err and labels["subject_names"][0] in err
    assert bag_tools.main(base + ["--subject", labels["subject_names"][0], "--action", "Nope-1"]) == 2
    err = capsys.readouterr().err
    assert "unknown action 'Nope-1'" in err and labels["action_names"][0] in err
    assert (
        bag_tools.main(
            [
                "from-h36m",
                "--root",
                str(tmp_path / "missing"),
                "--subject",
                "S1",
                "--action",
                "a",
                "--out",
                str(tmp_path / "y"),
            ]
        )
        == 2
    )
    assert "does not exist" in capsys.readouterr().err
    assert (
        bag_tools.main(
            [
                "from-h36m",
                "--root",
                str(tmp_path),
                "--subject",
                "S1",
                "--action",
                "a",
                "--out",
                str(tmp_path / "z"),
            ]
        )
        == 2
    )
    assert "labels file not found" in capsys.readouterr().err
    assert bag_tools.main(["play", "--bag", str(tmp_path / "nobag")]) == 2
    assert not (tmp_path / "x").exists()


def test_ros_camera_name():
    assert bag_tools.ros_camera_name("54138969") == "cam_54138969"
    assert bag_tools.ros_camera_name("left") == "left"


def test_restamp_rewrites_header_stamp():
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message
    from std_msgs.msg import Header

    from lt_msgs.msg import Skeleton3D

    raw = serialize_message(
        Skeleton3D(header=Header(stamp=Time(sec=1, nanosec=2), frame_id="world"), method="m")
    )
    out = deserialize_message(bag_tools._restamp(raw, 7 * NS + 123), Skeleton3D)
    assert (out.header.stamp.sec, out.header.stamp.nanosec, out.header.frame_id, out.method) == (
        7,
        123,
        "world",
        "m",
    )


@pytest.mark.parametrize("restamp", [False, True])
def test_play_round_trip(bag, ros_node, spawn_ros_process, wait_for, restamp):
    import time

    types, recorded = _read(bag)
    counts = {t: 0 for t in types}
    stamps = []
    stamps_by_topic = {t: [] for t in types}

    def cb(topic):
        def f(msg):
            counts[topic] += 1
            if hasattr(msg, "header"):
                stamps_by_topic[topic].append(msg.header.stamp.sec * NS + msg.header.stamp.nanosec)
            if topic == "/ground_truth/skeleton":
                stamps.append(msg.header.stamp.sec * NS + msg.header.stamp.nanosec)

        return f

    for topic, msgtype in types.items():
        qos = bag_tools._qos_for(topic, msgtype)
        ros_node.create_subscription(bag_tools.rclpy_type(msgtype), topic, cb(topic), qos)
    t_start = time.time_ns()
    proc = spawn_ros_process(
        [
            "-m",
            "learnable_triangulation.tools.bag_tools",
            "play",
            "--bag",
            str(bag),
            "--rate",
            "0.1",
            "--wait-subscribers",
            "15",
            *(["--restamp"] if restamp else []),
        ],
        name="player",
    )
    ok = wait_for(
        lambda: all(n >= (1 if t == "/camera_rig" else 3) for t, n in counts.items()),
        timeout=30,
        spin_node=ros_node,
    )
    assert ok, (counts, proc.read_output())
    assert counts["/camera_rig"] == 1
    assert len(stamps) == 3 and stamps == sorted(stamps)
    if restamp:
        assert all(t_start <= t <= time.time_ns() for t in stamps)
        # Frames 20 ms apart played at rate 0.1: 400 ms from the first to the last frame on the
        # player's schedule; only a first frame published over 200 ms late could shrink it below 200.
        assert stamps[-1] - stamps[0] >= 200_000_000
        # One shift for the whole bag: each frame's images carry its ground truth's stamp.
        for topic, got in stamps_by_topic.items():
            if topic.endswith(("image_raw", "camera_info")):
                assert got == stamps, topic
    else:
        assert stamps == [t for t, _ in recorded["/ground_truth/skeleton"]]
    proc.wait(timeout=15)
    assert proc.returncode == 0 and "published" in proc.read_output()


def test_record_and_eval(bag, tmp_path, ros_node, spawn_ros_process, wait_for):
    from rclpy.qos import QoSProfile

    from lt_msgs.msg import Skeleton3D

    _, msgs = _read(bag)
    gt_pub = ros_node.create_publisher(Skeleton3D, "/ground_truth/skeleton", QoSProfile(depth=10))
    pred_pub = ros_node.create_publisher(Skeleton3D, "/triangulation_node/skeleton", QoSProfile(depth=10))
    out = tmp_path / "rec"
    proc = spawn_ros_process(
        [
            "-m",
            "learnable_triangulation.tools.bag_tools",
            "record",
            "--out",
            str(out),
            "--topics",
            "/ground_truth/skeleton",
            "/triangulation_node/skeleton",
            "--duration",
            "40",
        ],
        name="recorder",
    )
    assert wait_for(
        lambda: gt_pub.get_subscription_count() > 0 and pred_pub.get_subscription_count() > 0,
        timeout=30,
        spin_node=ros_node,
    ), proc.read_output()
    from geometry_msgs.msg import Point
    from rclpy.serialization import deserialize_message, serialize_message

    ts = bag_tools.make_typestore()
    for _, sk in msgs["/ground_truth/skeleton"]:
        # rosbags message -> rclpy message through CDR
        msg = deserialize_message(bytes(ts.serialize_cdr(sk, "lt_msgs/msg/Skeleton3D")), Skeleton3D)
        gt_pub.publish(msg)
        pred = deserialize_message(serialize_message(msg), Skeleton3D)
        pred.positions = [Point(x=p.x + 0.010, y=p.y, z=p.z) for p in msg.positions]  # 10 mm off
        pred_pub.publish(pred)
    # An unmatched prediction (stamp not in the ground truth) must not count.
    extra = deserialize_message(serialize_message(pred), Skeleton3D)
    extra.header.stamp.sec = 1000
    pred_pub.publish(extra)
    wait_for(lambda: False, timeout=1.5, spin_node=ros_node)
    proc.send_signal(2)
    proc.wait(timeout=15)
    assert proc.returncode == 0, proc.read_output()
    r = bag_tools.evaluate_bag(out)
    assert r["matched"] == 3 and r["predictions"] == 4 and r["ground_truth"] == 3
    from rosbags.rosbag2 import Reader

    with Reader(out) as reader:  # a topic the bag lacks reads as nothing, not as every message
        assert bag_tools.read_skeletons(reader, ts, "/no/such/topic") == []
    assert r["mpjpe_mm"] == pytest.approx(10.0, abs=1e-3)
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "learnable_triangulation.tools.bag_tools",
            "eval",
            "--bag",
            str(out),
            "--topic",
            "/ground_truth/skeleton",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0 and "MPJPE 0.00 mm over 3 matched" in res.stdout, res.stderr
    assert bag_tools.main(["eval", "--bag", str(out), "--topic", "/nope"]) == 2


def test_play_loop_with_start_offset(bag, ros_node, spawn_ros_process, wait_for):
    import signal

    from lt_msgs.msg import Skeleton3D

    types, recorded = _read(bag)
    gt = [t for t, _ in recorded["/ground_truth/skeleton"]]
    stamps = []
    # The player waits for a subscriber on every topic of the bag.
    for topic, msgtype in types.items():
        if topic != "/ground_truth/skeleton":
            ros_node.create_subscription(
                bag_tools.rclpy_type(msgtype), topic, lambda m: None, bag_tools._qos_for(topic, msgtype)
            )
    ros_node.create_subscription(
        Skeleton3D,
        "/ground_truth/skeleton",
        lambda m: stamps.append(m.header.stamp.sec * NS + m.header.stamp.nanosec),
        bag_tools._qos_for("/ground_truth/skeleton", "lt_msgs/msg/Skeleton3D"),
    )
    # The first frame is at the bag's start; 10 ms in skips it, every pass plays frames 2 and 3.
    proc = spawn_ros_process(
        [
            "-m",
            "learnable_triangulation.tools.bag_tools",
            "play",
            "--bag",
            str(bag),
            "--loop",
            "--start-offset",
            "0.01",
            "--wait-subscribers",
            "15",
        ],
        name="looper",
    )
    assert wait_for(lambda: len(stamps) >= 6, timeout=30, spin_node=ros_node), (stamps, proc.read_output())
    assert stamps[:6] == gt[1:] * 3
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=15)
    assert proc.returncode == 0, proc.read_output()


def test_several_person_renders_carry_every_person_and_eval_scores_them(tmp_path):
    """lt-bag from-synthetic writes /ground_truth/people for a several-person render; the
    multi-person metrics of recorded people against it: exact, offset and swapped ids."""
    from lt_core.synth import load_people

    root = tmp_path / "two"
    generate_dataset(root, frames=3, num_rigs=1, image_size=(160, 160), num_people=2, progress=False)
    out = tmp_path / "bag"
    assert bag_tools.main(["from-synthetic", "--root", str(root), "--out", str(out), "--no-progress"]) == 0
    types, msgs = _read(out)
    assert types[bag_tools.GT_PEOPLE_TOPIC] == "lt_msgs/msg/People"
    people = load_people(root)
    rows = np.flatnonzero(people.subject_idx == 0)
    assert len(msgs[bag_tools.GT_PEOPLE_TOPIC]) == len(rows)
    first = msgs[bag_tools.GT_PEOPLE_TOPIC][0][1]
    assert [p.track_id for p in first.people] == [1, 2]
    r0 = rows[np.argmin(people.frame_idx[rows])]
    pos = np.array([[q.x, q.y, q.z] for q in first.people[1].skeleton.positions])
    np.testing.assert_allclose(pos, people.joints_mm[r0, 1] / 1000.0, atol=1e-6)

    with Reader(out) as reader:
        truth = bag_tools.read_people(reader, bag_tools.make_typestore(), bag_tools.GT_PEOPLE_TOPIC)
    assert len(truth) == len(rows) and all(len(t.people) == 2 for t in truth)
    exact = bag_tools.people_metrics(truth, truth)
    assert exact["mpjpe"] == pytest.approx(0.0) and exact["ap@25"] == 1.0 and exact["id_switches"] == 0

    def moved(t, dx_m, swap):
        people = [
            (
                3 - i if swap else i,
                bag_tools.RecordedSkeleton(
                    s.stamp_ns, s.received_ns, s.positions_m + [dx_m, 0, 0], s.valid, 0.0
                ),
            )
            for i, s in t.people
        ]
        return bag_tools.RecordedPeople(t.stamp_ns, t.received_ns, tuple(people), ())

    predicted = [moved(t, 0.02, swap=k == len(truth) - 1) for k, t in enumerate(truth)]  # ids swap last
    m = bag_tools.people_metrics(predicted[1:], truth)  # the first set unanswered: nobody found
    assert m["mpjpe"] == pytest.approx(20.0, abs=1e-3) and m["ap@25"] < 1.0 and m["ap@50"] > 0.0
    assert m["id_switches"] == 2 and m["sets_answered"] == len(truth) - 1 and m["fn"] == 2
