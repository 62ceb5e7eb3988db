"""lt-bag from-video: synchronised videos + a calibration -> MCAP bag (videos made here)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from learnable_triangulation.tools import bag_tools
from lt_core.camera import Camera, load_qualisys_calibration, save_toml_rig
from lt_core.datasets.pose2sim import demo_trial

NS = 1_000_000_000
QCA = demo_trial("static").calibration_qca


def _frame(width, height, i, c):
    """A frame with content everywhere (a gradient and a bright square that moves with i)."""
    x = np.linspace(40, 200, width, dtype=np.float32)[None, :, None]
    y = np.linspace(30, 90, height, dtype=np.float32)[:, None, None]
    img = np.broadcast_to(x + y * 0.5 + 20 * c, (height, width, 3)).astype(np.uint8).copy()
    s = max(4, width // 8)
    img[10 + 5 * i : 10 + 5 * i + s, 10 : 10 + s] = (255, 255, 255)
    return img


def _video(path, width, height, frames=3, fps=30.0, c=0):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (width, height))
    assert writer.isOpened()
    for i in range(frames):
        writer.write(_frame(width, height, i, c))
    writer.release()
    return path


def _read(path):
    ts = bag_tools.make_typestore()
    types, msgs = {}, {}
    with Reader(path) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for c, t, raw in reader.messages():
            msgs.setdefault(c.topic, []).append((t, ts.deserialize_cdr(raw, c.msgtype)))
    return types, msgs


@pytest.fixture(scope="module")
def qca_bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("videos")
    # cam_01 1080 wide (the demo's encoder crop: padded), cam_02 at half size (scaled K).
    sizes = [(1080, 1920), (544, 960), (1088, 1920), (1088, 1920)]
    videos = [_video(d / f"cam{c + 1:02d}.avi", w, h, c=c) for c, (w, h) in enumerate(sizes)]
    out = d / "bag"
    summary = bag_tools.write_video_bag(videos, QCA, out, progress=False)
    return out, videos, summary


def test_from_video_raw_bag(qca_bag, capfd):
    out, videos, summary = qca_bag
    cams = ["cam_01", "cam_02", "cam_03", "cam_04"]
    assert summary["frames"] == 3 and summary["cameras"] == cams and summary["rate"] == 30.0
    assert summary["size_fits"] == {"cam_01": "pad", "cam_02": "scale", "cam_03": "same", "cam_04": "same"}
    types, msgs = _read(out)
    assert set(types) == {f"/{c}/image_raw" for c in cams} | {f"/{c}/camera_info" for c in cams} | {
        "/camera_rig"
    }
    assert types["/cam_01/image_raw"] == "sensor_msgs/msg/Image"
    want_ns = [int(round(i / 30.0 * NS)) for i in range(3)]
    calib = {c.name: c for c in load_qualisys_calibration(QCA)}
    expected_size = {
        "cam_01": (1088, 1920),
        "cam_02": (544, 960),
        "cam_03": (1088, 1920),
        "cam_04": (1088, 1920),
    }
    for cam in cams:
        imgs, infos = msgs[f"/{cam}/image_raw"], msgs[f"/{cam}/camera_info"]
        assert [t for t, _ in imgs] == want_ns and [t for t, _ in infos] == want_ns
        w, h = expected_size[cam]
        for t, m in imgs:
            assert (m.width, m.height, m.encoding) == (w, h, "rgb8")
            assert m.header.stamp.sec * NS + m.header.stamp.nanosec == t
            assert m.header.frame_id == f"{cam}_optical_frame"
        info = infos[0][1]
        assert (info.width, info.height, info.distortion_model) == (w, h, "plumb_bob")
        K = np.asarray(info.k).reshape(3, 3)
        scale = 0.5 if cam == "cam_02" else 1.0  # cam_02's video is the calibrated frame at half size
        np.testing.assert_allclose(K[:2, :2], calib[cam].K[:2, :2] * scale, rtol=1e-9)
        if cam != "cam_02":
            np.testing.assert_allclose(K, calib[cam].K, rtol=1e-12)
        np.testing.assert_allclose(info.d, calib[cam].dist, atol=1e-15)
    # The padded camera: the video's pixels unchanged on the left, 8 black columns on the right.
    first = np.asarray(msgs["/cam_01/image_raw"][0][1].data).reshape(1920, 1088, 3)
    decoded = cv2.VideoCapture(str(videos[0])).read()[1]
    np.testing.assert_array_equal(first[:, :1080], decoded[:, :, ::-1])
    assert not first[:, 1080:].any() and first[:, 1072:1080].any()
    # The rig, in metres.
    ((t, rig),) = msgs["/camera_rig"]
    assert t == 0 and rig.header.frame_id == "world" and [c.name for c in rig.cameras] == cams
    for cal in rig.cameras:
        pos = np.array([cal.pose.position.x, cal.pose.position.y, cal.pose.position.z])
        np.testing.assert_allclose(pos, calib[cal.name].center / 1000.0, atol=1e-9)


def test_size_warnings_are_printed(tmp_path, capfd):
    videos = [_video(tmp_path / "a.avi", 1080, 1920, frames=1)] + [
        _video(tmp_path / f"{c}.avi", 1088, 1920, frames=1) for c in "bcd"
    ]
    assert (
        bag_tools.main(
            [
                "from-video",
                "--videos",
                *map(str, videos),
                "--calibration",
                str(QCA),
                "--out",
                str(tmp_path / "bag"),
                "--no-progress",
            ]
        )
        == 0
    )
    err = capfd.readouterr().err
    assert "a.avi is 1080x1920, camera cam_01 is calibrated at 1088x1920: padded with 8 black columns" in err


def test_from_video_compressed_toml_rate_and_names(tmp_path):
    cams = [
        Camera(
            name=name,
            K=[[60.0, 0, 32], [0, 60.0, 24], [0, 0, 1]],
            t=[0.1 * i, 0, 2.0],
            width=64,
            height=48,
            unit="m",
        )
        for i, name in enumerate(["0left", "right-1"])
    ]
    save_toml_rig(cams, tmp_path / "rig.toml")
    videos = [_video(tmp_path / f"v{i}.avi", 64, 48, frames=4, fps=25.0, c=i) for i in range(2)]
    out = tmp_path / "bag"
    argv = [
        "from-video",
        "--videos",
        *map(str, videos),
        "--calibration",
        str(tmp_path / "rig.toml"),
        "--out",
        str(out),
        "--compressed",
        "--rate",
        "10",
        "--max-frames",
        "2",
        "--no-progress",
    ]
    assert bag_tools.main(argv) == 0
    types, msgs = _read(out)
    names = ["cam_0left", "right_1"]  # valid ROS names
    assert set(types) == {f"/{n}/image_raw/compressed" for n in names} | {
        f"/{n}/camera_info" for n in names
    } | {"/camera_rig"}
    for n in names:
        imgs = msgs[f"/{n}/image_raw/compressed"]
        assert [t for t, _ in imgs] == [0, NS // 10]
        m = imgs[1][1]
        assert m.format == "jpeg"
        img = cv2.imdecode(np.asarray(m.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (48, 64, 3)
        assert len(msgs[f"/{n}/camera_info"]) == 2
    ((_, rig),) = msgs["/camera_rig"]
    assert [c.name for c in rig.cameras] == names
    assert rig.cameras[1].pose.position.x == pytest.approx(-0.1)  # centre -R^T t, metres


def test_from_video_errors(tmp_path, capsys):
    ok = [_video(tmp_path / f"{c}.avi", 1088, 1920, frames=1) for c in "abc"]
    wrong = _video(tmp_path / "w.avi", 1000, 1920, frames=1)

    def run(videos, *extra):
        code = bag_tools.main(
            [
                "from-video",
                "--videos",
                *map(str, videos),
                "--calibration",
                str(QCA),
                "--out",
                str(tmp_path / f"bag{len(list(tmp_path.iterdir()))}"),
                "--no-progress",
                *extra,
            ]
        )
        return code, capsys.readouterr().err

    code, err = run([*ok, wrong])
    assert code == 2 and "different aspect ratio" in err
    code, err = run(ok)
    assert code == 2 and "3 videos but the calibration has 4 cameras" in err
    code, err = run([*ok, tmp_path / "missing.mp4"])
    assert code == 2 and "missing.mp4: video file not found" in err
    code, err = run(ok, "--cameras", "cam_01", "cam_02", "cam_09")
    assert code == 2 and "cam_09" in err
    code, err = run(ok[:2], "--cameras", "cam_03", "cam_04")
    assert code == 0
