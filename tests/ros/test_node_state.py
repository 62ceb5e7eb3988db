"""The triangulation node's pure logic (no DDS): settings, preset rule, camera states, hand-over
slot, rates, diagnostics, parameter specs, and the One-Euro filter."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from learnable_triangulation import diagnostics as diag
from learnable_triangulation import node_state as ns
from learnable_triangulation.parameters import PARAMETERS
from learnable_triangulation.set_processor import SetStats
from lt_core.filters import OneEuroFilter
from lt_core.models import PRESETS, resolve_preset
from lt_core.pipeline import ViewStatus

OK, MISSING, STALE = ViewStatus.OK, ViewStatus.MISSING, ViewStatus.STALE
BAD_CALIBRATION, BAD_IMAGE = ViewStatus.BAD_CALIBRATION, ViewStatus.BAD_IMAGE

# -- settings and the method rule --------------------------------------------------------------------


def _settings(tmp_path, **values):
    rig = tmp_path / "rig.toml"
    rig.write_text("")
    base = dict(cameras=["a", "b", "c"], rig_file=str(rig), model="tiny_vol_softmax")
    base.update(values)
    return ns.validate_settings(base)


def test_valid_settings_and_topics(tmp_path):
    settings, preset = _settings(tmp_path)
    assert preset == "tiny_vol_softmax"
    assert settings.image_topics() == {c: f"/{c}/image_raw" for c in "abc"}
    assert settings.camera_info_topics()["b"] == "/b/camera_info"
    compressed, _ = _settings(tmp_path, image_transport="compressed")
    assert compressed.image_topics()["a"] == "/a/image_raw/compressed"


def test_weights_resolution(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text("")
    shipped = tmp_path / "tiny_alg.pth"
    shipped.write_bytes(b"x")
    base = dict(cameras=["a", "b"], rig_file=str(rig), model="tiny_alg")
    lookup = {"tiny_alg": str(shipped)}.get
    # 'shipped' (the default) = the preset's shipped weights, where the package ships some ...
    assert ns.validate_settings({**base, "weights": "shipped"}, lookup)[0].weights == str(shipped)
    assert ns.validate_settings(base, lookup)[0].weights == str(shipped)
    # ... else a random initialisation; 'random' asks for one explicitly.
    no_file = {**base, "model": "tiny_alg_noconf", "weights": "shipped"}
    assert ns.validate_settings(no_file, lookup)[0].weights == ""
    assert ns.validate_settings({**base, "weights": "random"}, lookup)[0].weights == ""
    assert ns.validate_settings({**base, "weights": str(shipped)}, lookup)[0].weights == str(shipped)
    # Nothing else: no empty value, no missing file, no file for a preset built with its weights.
    for bad, words in (
        ("", "weights must be 'shipped', 'random' or a weights file"),
        (str(tmp_path / "none.pth"), "weights file not found"),
    ):
        with pytest.raises(ns.ConfigError, match=words):
            ns.validate_settings({**base, "weights": bad}, lookup)
    with pytest.raises(ns.ConfigError, match="comes with its trained weights"):
        ns.validate_settings({**base, "model": "blazepose_alg", "weights": str(shipped)}, lookup)
    # The preset the method rule picks is the one looked up.
    settings, preset = ns.validate_settings(
        {**base, "model": "tiny_vol_softmax", "method": "algebraic"}, lookup
    )
    assert preset == "tiny_alg" and settings.weights == str(shipped)


def test_shipped_weights_of_the_real_image_presets_are_built_in():
    # The BlazePose presets load their own files (the volumetric one its V2V, which lt_core ships
    # under the preset's name): the node must pass no weights path for them.
    assert ns.shipped_weights("live_alg").endswith("live_alg.pth")
    for preset in ("blazepose_alg", "blazepose_vol_softmax"):
        assert ns.shipped_weights(preset) is None
    assert ns.shipped_weights("no_such_preset") is None


def test_every_problem_is_reported_at_once(tmp_path):
    with pytest.raises(ns.ConfigError) as err:
        _settings(
            tmp_path,
            cameras=["a", "a"],
            image_transport="theora",
            precision="fp8",
            min_views=0,
            camera_timeout=0.0,
            weights=str(tmp_path / "missing.pt"),
            world_frame="/world",
            image_topic="/cam/image",
            sync_slop=-1.0,
            num_threads=-2,
            decode_threads=0,
        )
    text = str(err.value)
    for needle in (
        "distinct",
        "image_transport",
        "precision",
        "min_views",
        "camera_timeout",
        "weights file not found",
        "world_frame",
        "'{camera}' placeholder",
        "sync_slop",
        "num_threads",
        "decode_threads",
    ):
        assert needle in text, needle
    assert len(err.value.problems) >= 11


@pytest.mark.parametrize(
    "values, needle",
    [
        (dict(cameras=[]), "cameras is required"),
        (dict(rig_file="", rig_topic=""), "no extrinsics"),
        (dict(rig_file="/nonexistent/rig.toml"), "does not exist"),
        (dict(rig_file="rig.json"), "must end in"),
        (dict(min_views=4), "more than the 3 configured"),
        (dict(model="nope"), "unknown preset 'nope'"),
        (dict(method="dlt"), "method must be"),
        (dict(image_topic="/{camera}/{stream}"), "only placeholder"),
        (dict(pipeline_config="/nonexistent.yaml"), "pipeline_config"),
        (dict(unknown_thing=1), "unknown setting"),
        (dict(max_people=0), "max_people must be >= 1 and <= 64"),
        (dict(max_people=65), "max_people must be >= 1 and <= 64"),
        (dict(track_birth_frames=0), "track_birth_frames must be >= 1"),
        (dict(track_birth_frames=1.5), "track_birth_frames must be an integer"),
    ],
)
def test_invalid_settings(tmp_path, values, needle):
    with pytest.raises(ns.ConfigError, match=None) as err:
        _settings(tmp_path, **values)
    assert needle in str(err.value)


def test_people_parameters_reach_the_pipeline_config_and_override_its_file(tmp_path):
    settings, preset = _settings(tmp_path, model="tiny_alg", weights="random")
    assert (settings.max_people, settings.track_birth_frames) == (8, 3)  # the PipelineConfig defaults
    config = tmp_path / "pipeline.yaml"
    config.write_text("max_people: 5\ntrack_birth_frames: 2\ndetect_interval: 7\n")
    settings, preset = _settings(
        tmp_path,
        model="tiny_alg",
        weights="random",
        pipeline_config=str(config),
        max_people=2,
        track_birth_frames=1,
    )
    pipeline, overridden = ns.build_pipeline(settings, preset)
    assert pipeline.config.max_people == 2 and pipeline.config.track_birth_frames == 1
    assert pipeline.tracker.config.birth_frames == 1
    assert pipeline.config.detect_interval == 7  # the file's other tracking settings stay
    assert "max_people: 5 -> 2" in overridden and "track_birth_frames: 2 -> 1" in overridden
    specs = {p.name: p for p in PARAMETERS}
    for name, default in (("max_people", 8), ("track_birth_frames", 3)):
        assert specs[name].default == default and specs[name].read_only  # fixed at start
        assert specs[name].descriptor().integer_range[0].from_value == 1


def test_single_camera_topic_needs_no_placeholder(tmp_path):
    settings, _ = _settings(tmp_path, cameras=["only"], image_topic="/image_raw", min_views=1)
    assert settings.image_topics() == {"only": "/image_raw"}


@pytest.mark.parametrize(
    "model, method, expected",
    [
        ("live_vol_softmax", "", "live_vol_softmax"),
        ("live_vol_softmax", "ransac", "live_ransac"),
        ("live_vol_softmax", "algebraic", "live_alg"),
        ("live_vol_sum", "volumetric", "live_vol_sum"),  # already volumetric: kept
        ("tiny_alg_noconf", "algebraic", "tiny_alg_noconf"),
        ("tiny_alg", "volumetric", "tiny_vol_softmax"),
        ("paper_h36m_alg", "ransac", "paper_h36m_ransac"),
    ],
)
def test_method_selects_within_the_preset_family(model, method, expected):
    assert resolve_preset(model, method) == expected
    assert PRESETS[expected].method == (method or PRESETS[model].method)


def test_method_rule_errors(monkeypatch):
    with pytest.raises(ValueError, match="unknown preset"):
        resolve_preset("huge", "")
    monkeypatch.setitem(PRESETS, "custom_thing", PRESETS["tiny_alg"])
    with pytest.raises(ValueError, match="has no ransac preset"):
        resolve_preset("custom_thing", "ransac")


@pytest.mark.parametrize("precision", ["auto", "fp32", "bf16"])
def test_precision_values(tmp_path, precision):
    assert _settings(tmp_path, precision=precision)[0].precision == precision
    assert ns.NodeSettings(cameras=("a",)).precision == "auto"


def test_zero_sync_slop_is_rejected_in_words(tmp_path):
    # message_filters never matches a set with slop 0: a node configured so would publish nothing.
    with pytest.raises(ns.ConfigError) as err:
        _settings(tmp_path, sync_slop=0.0)
    assert err.value.problems == [ns.SYNC_SLOP_PROBLEM]
    assert "sync_slop must be > 0" in str(err.value) and "strictly below" in str(err.value)
    assert _settings(tmp_path, sync_slop=1e-6)[0].sync_slop == 1e-6
    # The declared range stops 0 already at declaration (rclpy ranges are closed: from 1 ns).
    (slop,) = [p for p in PARAMETERS if p.name == "sync_slop"]
    low = slop.descriptor().floating_point_range[0].from_value
    assert 0.0 < low <= 1e-9 and "> 0" in slop.additional_constraints


# -- camera monitor ---------------------------------------------------------------------------------

S = 1_000_000_000


def test_camera_missing_after_timeout_and_back():
    mon = ns.CameraMonitor(["a", "b"], timeout=1.0)
    assert mon.state("a", 0.0)[0] == MISSING and mon.live_cameras(0.0) == ()
    for t in (0.0, 0.1, 0.2):
        mon.on_image("a", int(t * S), t)
        mon.on_image("b", int(t * S), t)
    mon.set_calibration("a", object())
    assert mon.state("a", 0.3) == (OK, "")
    assert mon.state("b", 0.3)[0] == BAD_CALIBRATION  # no camera_info yet
    assert mon.live_cameras(0.3) == ("a", "b")
    # b stops; a goes on.
    for t in (0.4, 0.8, 1.25):
        mon.on_image("a", int(t * S), t)
    state, reason = mon.state("b", 1.25)
    assert state == MISSING and "no image for" in reason
    assert mon.live_cameras(1.25) == ("a",)
    mon.on_image("b", int(1.3 * S), 1.3)
    assert mon.live_cameras(1.3) == ("a", "b")


def test_stale_camera_is_the_odd_one_out_for_long_enough():
    mon = ns.CameraMonitor(["a", "b", "c"], timeout=0.5, slop=0.02)
    for name in "abc":
        mon.set_calibration(name, object())

    def feed(t, c_lag_s):
        mon.on_image("a", int(t * S), t)
        mon.on_image("b", int(t * S), t)
        mon.on_image("c", int((t - c_lag_s) * S), t)
        mon.update(t)

    feed(0.0, 0.0)
    assert mon.state("c", 0.0)[0] == OK
    feed(0.1, 5.0)  # c's stamps now 5 s behind; its fitting stamp at 0.0 is still recent
    assert mon.state("c", 0.1)[0] == OK and mon.live_cameras(0.1) == ("a", "b", "c")
    feed(1.2, 5.0)  # the fitting stamp is older than STAMP_HISTORY_S: the grace starts
    assert mon.state("c", 1.2)[0] == OK and mon.live_cameras(1.2) == ("a", "b", "c")
    feed(1.8, 5.0)
    state, reason = mon.state("c", 1.8)
    assert state == STALE and reason.startswith("stamps -5.0 s off the other cameras' (slop 20 ms)")
    assert mon.live_cameras(1.8) == ("a", "b")
    assert mon.state("a", 1.8)[0] == OK
    feed(1.9, 0.0)  # stamps line up again
    assert mon.state("c", 1.9)[0] == OK and mon.live_cameras(1.9) == ("a", "b", "c")


def _calibrated_monitor(names, timeout=0.5, slop=0.02) -> ns.CameraMonitor:
    mon = ns.CameraMonitor(names, timeout=timeout, slop=slop)
    for name in names:
        mon.set_calibration(name, object())
    return mon


def _feed_10hz(mon, k: int, offsets_ms: dict) -> float:
    """Frame k (10 Hz, stamps on the arrival clock) of every camera in ``offsets_ms`` (None: no image)."""
    t = k / 10
    for name, offset in offsets_ms.items():
        if offset is not None:
            mon.on_image(name, k * S // 10 + offset * 1_000_000 + 1_000 * S, t)
    mon.update(t)
    return t


def test_camera_off_by_more_than_the_slop_is_left_out_after_the_grace_and_taken_back():
    # The fuzzer's case: one camera 60 ms off (3x the slop, far less than camera_timeout).
    names = ["c0", "c1", "c2", "late"]
    mon = _calibrated_monitor(names)
    for k in range(10):
        _feed_10hz(mon, k, dict(c0=0, c1=1, c2=-1, late=2))  # jitter well within the slop
    assert mon.live_cameras(0.9) == tuple(names)
    states = {}
    for k in range(10, 40):
        t = _feed_10hz(mon, k, dict(c0=0, c1=1, c2=-1, late=60))
        states[k] = mon.state("late", t)
    # Still live while a fitting stamp is recent (until 1.0 s after frame 9), then the grace.
    assert all(states[k][0] == OK for k in range(10, 23))
    assert all(states[k][0] == STALE for k in range(27, 40))
    assert states[39][1] == "stamps +60 ms off the other cameras' (slop 20 ms): left out of synchronisation"
    t = 3.9
    assert mon.live_cameras(t) == ("c0", "c1", "c2")
    assert mon.absent_status("late", t) == STALE
    assert all(mon.state(n, t)[0] == OK for n in ("c0", "c1", "c2"))
    # Back in time with the others: taken back at the first update after a fitting stamp.
    t = _feed_10hz(mon, 40, dict(c0=0, c1=1, c2=-1, late=3))
    assert mon.state("late", t) == (OK, "") and mon.live_cameras(t) == tuple(names)
    # Off again, then silent: missing (not stale) once it has sent nothing for the timeout.
    for k in range(41, 70):
        t = _feed_10hz(mon, k, dict(c0=0, c1=1, c2=-1, late=-60))
    assert mon.state("late", t)[0] == STALE and "-60 ms off" in mon.state("late", t)[1]
    for k in range(70, 80):
        t = _feed_10hz(mon, k, dict(c0=0, c1=1, c2=-1, late=None))
    assert mon.state("late", t)[0] == MISSING and mon.live_cameras(t) == ("c0", "c1", "c2")


def test_consensus_is_the_largest_group_then_the_earlier_cameras():
    def stale_after(names, offsets_ms):
        mon = _calibrated_monitor(names)
        for k in range(40):
            t = _feed_10hz(mon, k, offsets_ms)
        return {n for n in names if mon.state(n, t)[0] == STALE}, mon.live_cameras(t)

    # The larger group wins even against the first configured camera.
    assert stale_after(["a", "b", "c", "d"], dict(a=60, b=0, c=0, d=0)) == ({"a"}, ("b", "c", "d"))
    # A tie goes to the group of the earlier configured cameras, whatever the dict order.
    assert stale_after(["a", "b", "c", "d"], dict(c=60, d=60, a=0, b=0)) == ({"c", "d"}, ("a", "b"))
    assert stale_after(["c", "d", "a", "b"], dict(a=0, b=0, c=60, d=60)) == ({"a", "b"}, ("c", "d"))
    # A minority that agrees beats cameras that agree with nobody.
    assert stale_after(["a", "b", "c", "d"], dict(a=0, b=60, c=120, d=0)) == ({"b", "c"}, ("a", "d"))
    # Each camera within the slop of a neighbour but the ends beyond it: the larger end group stays.
    assert stale_after(["a", "b", "c", "d", "e"], dict(a=0, b=0, c=0, d=15, e=30)) == (
        {"e"},
        ("a", "b", "c", "d"),
    )


def test_no_consensus_no_stale_camera():
    # Nothing can be matched (the node test's step 4: 0, 35, 70 ms at 10 Hz): no camera is to
    # blame; all stay live and the synchronisation diagnostics report that no set forms.
    mon = _calibrated_monitor(["a", "b", "c"])
    for k in range(40):
        t = _feed_10hz(mon, k, dict(a=0, b=35, c=70))
    assert mon.live_cameras(t) == ("a", "b", "c")
    assert all(mon.state(n, t) == (OK, "") for n in "abc")


def test_stamp_history_is_bounded_by_age_and_count():
    mon = ns.CameraMonitor(["a", "b"], timeout=0.5, slop=0.02)
    for k in range(1000):  # 1 kHz for 1 s: more than STAMP_HISTORY_MAX images
        mon.on_image("a", k * 1_000_000 + S, k / 1000)
    assert len(mon.records["a"].stamps) == ns.STAMP_HISTORY_MAX
    assert mon.records["a"].stamps[-1] == (0.999, 999 * 1_000_000 + S)  # the newest are kept
    for k in range(50):  # 10 Hz for 5 s: only the last STAMP_HISTORY_S seconds
        mon.on_image("b", k * S // 10 + S, k / 10)
    assert len(mon.records["b"].stamps) <= ns.STAMP_HISTORY_S * 10 + 1
    assert all(arrival >= 4.9 - ns.STAMP_HISTORY_S for arrival, _ in mon.records["b"].stamps)
    mon.update(10.0)  # trimmed on updates too: a silent camera keeps none
    assert not mon.records["a"].stamps and not mon.records["b"].stamps


def test_bad_stamps_are_counted_and_named():
    mon = ns.CameraMonitor(["a", "b"], timeout=0.5, slop=0.02)
    for name in "ab":
        mon.set_calibration(name, object())
    assert mon.on_bad_stamp("b", ns.stamp_problem(-3, 0), 0.0) == 1
    state, reason = mon.state("b", 0.1)
    assert state == MISSING and "negative stamp (sec -3)" in reason and "1 so far" in reason
    for k in range(1, 11):
        mon.on_image("a", k * S // 10 + S, k / 10)
        assert mon.on_bad_stamp("b", ns.stamp_problem(0, 0), k / 10) == k + 1
    state, reason = mon.state("b", 1.0)
    assert state == MISSING and "zero stamp" in reason and "11 so far" in reason
    assert mon.live_cameras(1.0) == ("a",) and mon.records["b"].received == 0
    snap = mon.snapshot(1.0)["b"]
    assert snap["bad_stamps"] == 11 and "zero stamp" in snap["stamp_problem"]
    # A camera with usable images and a few bad ones is ok; the last bad stamp shows for a while.
    mon.on_image("b", 11 * S // 10 + S, 1.1)
    assert mon.state("b", 1.1) == (OK, "") and mon.snapshot(1.1)["b"]["stamp_problem"]
    mon.on_image("b", 17 * S // 10 + S, 1.7)
    assert mon.snapshot(1.7)["b"]["stamp_problem"] == "" and mon.snapshot(1.7)["b"]["bad_stamps"] == 11
    # Silent long after its last bad stamp: plainly missing.
    assert mon.state("b", 5.0)[1].startswith("no image for")


def test_stamp_problem():
    assert ns.stamp_problem(1_700_000_000, 5) == ""
    assert ns.stamp_problem(0, 1) == ""  # simulation time starts at 0
    assert ns.stamp_problem(3, 999_999_999) == ""
    assert "negative" in ns.stamp_problem(-1, 0)
    assert "negative" in ns.stamp_problem(-1, 2_000_000_000)
    assert "nanosec 1000000000" in ns.stamp_problem(5, 1_000_000_000)
    assert "10^9" in ns.stamp_problem(5, 4_294_967_295)
    assert "zero stamp" in ns.stamp_problem(0, 0)


def test_matching_groups():
    ms = 1_000_000
    stamps = {"a": [0, 100 * ms], "b": [5 * ms, 105 * ms], "c": [60 * ms, 160 * ms]}
    groups = ns.matching_groups(stamps, 20 * ms)
    assert groups == {frozenset("ab"), frozenset("b"), frozenset("c")}
    # The spread must be strictly below the slop, as the synchroniser matches.
    assert ns.matching_groups({"a": [0], "b": [20 * ms]}, 20 * ms) == {frozenset("a"), frozenset("b")}
    assert frozenset("ab") in ns.matching_groups({"a": [0], "b": [20 * ms]}, 20 * ms + 1)
    # Unsorted input, a chain of cameras each within the slop of the next.
    chain = {"e": [30 * ms], "d": [15 * ms], "a": [0], "b": [1 * ms]}
    assert max(ns.matching_groups(chain, 20 * ms), key=len) == frozenset("abd")
    assert ns.matching_groups({}, 20 * ms) == set() and ns.matching_groups({"a": []}, 1) == set()


def test_two_cameras_out_of_sync_are_not_stale():
    # No majority: neither can be blamed; both stay and the synchroniser reports no sets.
    mon = ns.CameraMonitor(["a", "b"], timeout=0.5)
    for t in (0.0, 1.0, 2.0):
        mon.on_image("a", int(t * S), t)
        mon.on_image("b", int((t + 10) * S), t)
        mon.update(t)
    assert mon.live_cameras(2.0) == ("a", "b")


def test_time_jump_detection_and_frame_states():
    mon = ns.CameraMonitor(["a"], timeout=1.0)
    assert not mon.on_image("a", 100 * S, 0.0)
    assert not mon.on_image("a", 100 * S - S // 2, 0.1)  # reordering, not a jump
    assert mon.on_image("a", 50 * S, 0.2)
    assert mon.snapshot(0.2)["a"]["time_jumps"] == 1
    mon.set_calibration("a", object())
    mon.report_frame("a", BAD_IMAGE, "truncated", 0.2)
    assert mon.state("a", 0.3) == (BAD_IMAGE, "truncated")
    mon.on_image("a", 51 * S, 1.5)
    assert mon.state("a", 1.5)[0] == OK  # the bad frame is older than the timeout
    mon.report_frame("a", BAD_CALIBRATION, "image is 10x10", 1.5)
    assert mon.state("a", 1.5)[0] == BAD_CALIBRATION
    mon.report_frame("a", OK, "", 1.6)
    assert mon.state("a", 1.6)[0] == OK
    mon.set_calibration("a", None, "invalid camera_info: K has NaN")
    assert mon.state("a", 1.6) == (BAD_CALIBRATION, "invalid camera_info: K has NaN")


def test_snapshot_counts():
    mon = ns.CameraMonitor(["a", "b"], timeout=1.0)
    for k in range(5):
        mon.on_image("a", k * S // 10, k * 0.1)
    mon.on_matched(["a"])
    mon.count_info("a")
    snap = mon.snapshot(0.45)
    assert snap["a"]["received"] == 5 and snap["a"]["matched"] == 1 and snap["a"]["camera_info_received"] == 1
    assert snap["a"]["rate_hz"] == pytest.approx(2.5)  # 5 events in the 2 s window
    assert snap["b"]["last_image_age_s"] == math.inf


# -- hand-over, rates, latency -----------------------------------------------------------------------


def test_latest_slot_keeps_the_newest_and_counts_drops():
    slot = ns.LatestSlot()
    assert slot.take(timeout=0.0) is None
    assert slot.put(1) is False
    assert slot.put(2) is True and slot.put(3) is True
    assert slot.dropped == 2 and slot.put_count == 3
    assert slot.take() == 3 and slot.take(timeout=0.0) is None
    slot.put(4)
    assert slot.clear() and slot.dropped == 2 and slot.take(timeout=0.0) is None


def test_latest_slot_wakes_a_waiting_consumer_and_closes():
    slot = ns.LatestSlot()
    got = []
    t = threading.Thread(target=lambda: got.append(slot.take(timeout=30.0)))
    t.start()
    slot.put("set")
    t.join(timeout=30.0)
    assert got == ["set"]
    t = threading.Thread(target=lambda: got.append(slot.take(timeout=30.0)))
    t.start()
    slot.close()
    t.join(timeout=30.0)
    assert got == ["set", None] and slot.closed


def test_decode_schedule_takes_the_next_set_just_in_time():
    sched = ns.DecodeSchedule()
    assert sched.due() == -math.inf  # worker free, nothing known: at once
    sched.decoded(0.04)
    assert sched.due() == math.inf  # a decoded set waits for the worker: nothing more to decode
    sched.started(10.0)
    assert sched.due() == pytest.approx(10.0 - 0.04)  # no run measured yet: at once
    sched.finished(10.1)
    assert sched.process_s == pytest.approx(0.1) and sched.due() == pytest.approx(
        10.0 - 0.04
    )  # past: at once
    sched.decoded(0.02)  # running mean: 0.04 + 0.2 * (0.02 - 0.04)
    assert sched.decode_s == pytest.approx(0.036)
    sched.started(11.0)
    assert sched.due() == pytest.approx(11.0 + 0.1 - 0.036)  # decoded as the worker gets free
    sched.finished(11.3)
    assert sched.process_s == pytest.approx(0.1 + 0.2 * 0.2)
    sched.started(20.0, min_interval=0.5)  # max_rate 2 Hz: the next start is 20.5 at the earliest
    assert sched.due() == pytest.approx(20.5 - 0.036)


def test_decode_schedule_waits_until_due_wakes_on_start_and_stops():
    sched, stop = ns.DecodeSchedule(), threading.Event()
    assert sched.wait_until_due(stop, clock=lambda: 0.0)  # due at once
    sched.decoded(0.01)
    results = []
    t = threading.Thread(
        target=lambda: results.append(sched.wait_until_due(stop, clock=lambda: 5.0, poll=30.0))
    )
    t.start()
    t.join(timeout=0.2)
    assert t.is_alive()  # a decoded set waits: not due
    sched.started(5.0)  # the worker takes it: due (5.0 - 0.01), the waiting thread wakes
    t.join(timeout=30.0)
    assert results == [True]
    sched.decoded(0.01)
    t = threading.Thread(
        target=lambda: results.append(sched.wait_until_due(stop, clock=lambda: 5.0, poll=0.05))
    )
    t.start()
    stop.set()
    t.join(timeout=30.0)
    assert results == [True, False]


def test_rate_meter_decays_when_events_stop():
    rm = ns.RateMeter(window=2.0)
    for k in range(40):
        rm.tick(k * 0.05)  # 20 Hz for 2 s
    assert rm.rate(1.99) == pytest.approx(20.0, rel=0.05)
    assert rm.rate(5.0) == 0.0
    assert rm.count == 40


def test_latency_stats():
    ls = ns.LatencyStats(size=100)
    assert math.isnan(ls.mean()) and math.isnan(ls.p95())
    for v in range(1, 101):
        ls.add(v / 1000.0)
    ls.add(float("nan"))
    assert len(ls) == 100
    assert ls.mean() == pytest.approx(0.0505)
    assert ls.p95() == pytest.approx(0.09505)


# -- results and diagnostics -------------------------------------------------------------------------


def test_camera_diagnostic_levels():
    info = dict(
        state=OK,
        reason="",
        rate_hz=10.0,
        received=5,
        matched=4,
        camera_info_received=5,
        last_image_age_s=0.1,
        time_jumps=0,
    )
    ok = diag.camera_diagnostic("node", "cam0", info)
    assert ok.level == diag.LEVEL_OK and ok.name == "node: camera cam0" and ok.hardware_id == "cam0"
    assert dict(ok.values)["input_rate_hz"] == "10.000"
    for state, level in (
        (MISSING, diag.LEVEL_ERROR),
        (BAD_CALIBRATION, diag.LEVEL_ERROR),
        (STALE, diag.LEVEL_WARN),
        (BAD_IMAGE, diag.LEVEL_WARN),
    ):
        entry = diag.camera_diagnostic("node", "cam0", {**info, "state": state, "reason": "why"})
        assert entry.level == level and entry.message == f"{state}: why"
    assert dict(ok.values)["bad_stamps"] == "0"
    # An ok camera with images dropped for their stamps just now: a warning naming the problem.
    dropped = diag.camera_diagnostic("node", "cam0", {**info, "bad_stamps": 4, "stamp_problem": "zero stamp"})
    assert dropped.level == diag.LEVEL_WARN and "zero stamp" in dropped.message
    assert dict(dropped.values)["bad_stamps"] == "4"
    missing = {**info, "state": MISSING, "reason": "images dropped", "stamp_problem": "zero stamp"}
    assert diag.camera_diagnostic("node", "cam0", missing).level == diag.LEVEL_ERROR


def _info(**changes) -> diag.NodeInfo:
    base = dict(
        model="tiny_alg",
        method="algebraic",
        device="cpu",
        precision="fp32",
        precision_requested="auto",
        weights="w.pt",
        threads=2,
        decode_threads=1,
        reduced_decoding=True,
        slop_s=0.02,
        synchronizer="x",
        camera_timeout=1.0,
    )
    base.update(changes)
    return diag.NodeInfo(**base)


def _stats(now: float, **changes) -> SetStats:
    stats = SetStats(sets_received=10, sets_dropped=2, sets_processed=8, valid_outputs=8, sync_rebuilds=1)
    for k in range(10):  # 5 Hz output for the last 2 s
        stats.record_output(0.1 if k < 5 else 0.2, now - 2.0 + 0.2 * (k + 1) - 1e-6)
    stats.set_rate.tick(now - 0.5)
    stats.last_set_time = now - 0.1
    for key, value in changes.items():
        setattr(stats, key, value)
    return stats


def _cameras(*states):
    return {
        f"c{i}": dict(state=state, received=5, matched=4 if state == OK else 0)
        for i, state in enumerate(states)
    }


def _diagnostics(info=None, stats=None, cameras=None, now=100.0, **kwargs):
    return diag.pipeline_diagnostics(
        "node",
        info or _info(),
        stats or _stats(now),
        cameras or _cameras(OK, OK),
        live_cameras=kwargs.get("live_cameras", ("a", "b")),
        min_views=kwargs.get("min_views", 2),
        now=now,
        start_time=kwargs.get("start_time", 0.0),
        sync_drops=kwargs.get("sync_drops"),
    )


def test_pipeline_and_sync_diagnostics():
    pipe, sync = _diagnostics(sync_drops={"too_old": 3})
    assert pipe.level == diag.LEVEL_OK and sync.level == diag.LEVEL_OK
    assert dict(pipe.values)["latency_p95_ms"] == "200.000" and dict(sync.values)["live_cameras"] == "a,b"
    values = dict(pipe.values)
    assert values["precision"] == "fp32" and values["precision_requested"] == "auto"
    assert (
        values["sets_processed"] == "8" and values["sets_dropped"] == "2" and values["usable_cameras"] == "2"
    )
    # Several people: the last set's, the most of any, tracks, id conflicts (refused hints), searches.
    people = _stats(
        100.0, people=2, people_max=3, tracks_born=4, tracks_ended=1, refused_hints=5, detector_runs=6
    )
    values = dict(_diagnostics(stats=people)[0].values)
    keys = ("people", "people_max", "tracks_born", "tracks_ended", "id_conflicts", "detector_runs")
    assert [values[k] for k in keys] == ["2", "3", "4", "1", "5", "6"]
    sync_values = dict(sync.values)
    assert sync_values["images_unmatched"] == "2" and sync_values["dropped_too_old"] == "3"
    assert sync_values["sets_received"] == "10" and sync_values["rebuilds"] == "1"
    pipe, _ = _diagnostics(info=_info(weights=""))
    assert pipe.level == diag.LEVEL_WARN and "random weights" in pipe.message
    pipe, _ = _diagnostics(cameras=_cameras(OK, MISSING))
    assert pipe.level == diag.LEVEL_ERROR
    _, sync = _diagnostics(stats=_stats(100.0, last_set_time=95.0))
    assert sync.level == diag.LEVEL_WARN and "no synchronised set" in sync.message
    _, sync = _diagnostics(cameras=_cameras(MISSING, MISSING))
    assert sync.level == diag.LEVEL_ERROR


# -- One-Euro filter ----------------------------------------------------------------------------------


def test_one_euro_first_sample_passes_and_still_signal_is_smoothed():
    f = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    rng = np.random.default_rng(0)
    x0 = np.array([[1.0, 2.0, 3.0]])
    np.testing.assert_array_equal(f(0.0, x0), x0)
    noisy = [x0 + rng.normal(0, 0.01, (1, 3)) for _ in range(200)]
    out = np.array([f(0.01 * (k + 1), x) for k, x in enumerate(noisy)])
    raw_err = np.abs(np.array(noisy) - x0).mean()
    assert np.abs(out[50:] - x0).mean() < 0.3 * raw_err


def test_one_euro_matches_the_first_order_lowpass_when_beta_is_zero():
    f = OneEuroFilter(min_cutoff=2.0, beta=0.0)
    dt = 0.05
    alpha = dt / (dt + 1.0 / (2 * math.pi * 2.0))
    f(0.0, np.zeros((1, 1)))
    y = f(dt, np.ones((1, 1)))
    assert y[0, 0] == pytest.approx(alpha)
    y2 = f(2 * dt, np.ones((1, 1)))
    assert y2[0, 0] == pytest.approx(alpha + alpha * (1 - alpha))


def test_one_euro_beta_reduces_lag_on_fast_motion():
    def lag(beta):
        f = OneEuroFilter(min_cutoff=0.5, beta=beta)
        out = None
        for k in range(100):
            out = f(k * 0.02, np.array([[k * 0.02 * 2.0, 0.0, 0.0]]))  # 2 m/s
        return 2.0 * 99 * 0.02 - out[0, 0]

    assert lag(5.0) < 0.3 * lag(0.0)


def test_one_euro_resets_on_invalid_joints_backward_time_and_gaps():
    f = OneEuroFilter(min_cutoff=0.1, beta=0.0, max_gap=0.5)
    f(0.0, np.zeros((2, 3)))
    # Joint 1 invalid: NaN out, and its next value passes through unfiltered.
    out = f(0.1, np.ones((2, 3)), valid=np.array([True, False]))
    assert 0.0 < out[0, 0] < 1.0 and np.isnan(out[1]).all()
    out = f(0.2, np.full((2, 3), 5.0))
    assert out[1, 0] == 5.0 and out[0, 0] < 5.0
    # Time going back (a looping bag): restart, the sample passes through.
    np.testing.assert_array_equal(f(0.1, np.full((2, 3), 7.0)), np.full((2, 3), 7.0))
    # A gap longer than max_gap: restart too.
    np.testing.assert_array_equal(f(1.0, np.full((2, 3), -1.0)), np.full((2, 3), -1.0))
    # NaN rows are invalid without a mask.
    x = np.full((2, 3), 1.0)
    x[0, 1] = np.nan
    out = f(1.1, x)
    assert np.isnan(out[0]).all() and np.isfinite(out[1]).all()
    f.reset()
    assert not f.initialised


def test_one_euro_rejects_bad_arguments():
    with pytest.raises(ValueError, match="min_cutoff"):
        OneEuroFilter(min_cutoff=0.0)
    with pytest.raises(ValueError, match="beta"):
        OneEuroFilter(beta=-1.0)
    f = OneEuroFilter()
    with pytest.raises(ValueError, match="shape"):
        f(0.0, np.zeros(3))
    with pytest.raises(ValueError, match="valid"):
        f(0.0, np.zeros((2, 3)), valid=np.ones(3, bool))


def test_node_settings_defaults_are_the_declared_parameters():
    """PARAMETERS is the one place a default is written: NodeSettings has the same fields with the
    same defaults (the YAML is checked against PARAMETERS in test_node.py)."""
    import dataclasses

    from rclpy.parameter import Parameter

    fields = {f.name: f for f in dataclasses.fields(ns.NodeSettings)}
    specs = {p.name: p for p in PARAMETERS}
    assert set(fields) == set(specs)
    for name, spec in specs.items():
        field = fields[name]
        if isinstance(spec.default, Parameter.Type):  # required: no default on either side
            assert field.default is dataclasses.MISSING, name
        else:
            assert field.default == spec.default and type(field.default) is type(spec.default), name
