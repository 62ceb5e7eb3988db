"""Tests of the approximate-time stream synchroniser (lt_core.sync)."""

import math
import random
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lt_core.sync as sync
from lt_core.sync import DROP_REASONS, ApproximateTimePolicy, MatchedSet, SyncPolicy, stamp_ns

MS = 1_000_000
BASE = 1_700_000_000 * 10**9  # a realistic wall-clock stamp, where float seconds lose precision
PERIOD = 33 * MS


def run(policy, arrivals):
    """arrivals: (stream, stamp, item) -> all emitted sets in order."""
    out = []
    for stream, stamp, item in arrivals:
        out.extend(policy.add(stream, stamp, item))
    return out


def frames(names, n, jitter=None, skip=()):
    """In-order arrivals of n frames; jitter(stream_index, frame) -> ns offset; skip: (name, f)."""
    arrivals = []
    for f in range(n):
        for k, name in enumerate(names):
            if (name, f) in skip:
                continue
            offset = jitter(k, f) if jitter else 0
            arrivals.append((name, BASE + f * PERIOD + offset, (name, f)))
    return arrivals


def check_accounting(policy):
    s = policy.stats
    for name in policy.stream_names:
        dropped = sum(s.dropped_by_stream[name].values())
        assert s.received[name] == s.emitted_sets + dropped + s.queued[name], name
    assert s.total_dropped == sum(s.dropped[r] for r in DROP_REASONS)


def no_complete_set_queued(policy):
    """Independent check of the invariant: no window [w, w + slop) starting at a queued stamp
    holds an item of every stream."""
    queued = policy.queued_stamps()
    slop = policy.slop_ns
    for stamps in queued.values():
        for w in stamps:
            if all(any(w <= s < w + slop for s in other) for other in queued.values()):
                return False
    return True


# -- basic behaviour ---------------------------------------------------------------------------


def test_perfect_sync_emits_every_frame_in_order():
    names = ["a", "b", "c"]
    policy = ApproximateTimePolicy(names, 0.005, 4)
    sets = []
    for stream, stamp, item in frames(names, 10):
        got = policy.add(stream, stamp, item)
        # A set completes exactly when the last stream of a frame arrives.
        assert len(got) == (1 if stream == "c" else 0)
        sets.extend(got)
    assert [s.items["a"][1] for s in sets] == list(range(10))
    for f, s in enumerate(sets):
        assert s.items == {n: (n, f) for n in names}
        assert list(s.items) == names and list(s.stamps) == names
        assert s.spread == 0 and s.stamp == BASE + f * PERIOD
    st_ = policy.stats
    assert st_.emitted_sets == 10 and st_.total_dropped == 0 and st_.total_queued == 0
    assert st_.received == {"a": 10, "b": 10, "c": 10}


def test_jitter_within_slop_matches_all_frames():
    names = ["a", "b", "c", "d"]
    rng = random.Random(1)
    policy = ApproximateTimePolicy(names, 0.010, 4)
    sets = run(policy, frames(names, 50, jitter=lambda k, f: rng.randint(-5 * MS, 5 * MS)))
    assert len(sets) == 50
    assert all(s.spread < 10 * MS for s in sets)
    assert all(len({item[1] for item in s.items.values()}) == 1 for s in sets)
    check_accounting(policy)


def test_jitter_beyond_slop_gives_no_set():
    policy = ApproximateTimePolicy(["a", "b"], 0.010, 4)
    assert policy.add("a", BASE, "a0") == []
    assert policy.add("b", BASE + 15 * MS, "b0") == []
    assert policy.stats.queued == {"a": 1, "b": 1}
    # Exactly slop apart is no set (max - min < slop, as message_filters), 1 ns less is.
    assert policy.add("a", BASE + 25 * MS, "a1") == []
    (s,) = policy.add("a", BASE + 25 * MS - 1, "a2")
    assert s.items == {"a": "a2", "b": "b0"} and s.spread == 10 * MS - 1
    assert policy.stats.dropped["unmatched"] == 1  # a0, older than the emitted a2
    assert policy.stats.queued == {"a": 1, "b": 0}  # a1, newer than the set, waits


def test_matched_set_stamp_is_floor_mean_and_spread():
    policy = ApproximateTimePolicy(["a", "b", "c"], 0.010, 4)
    policy.add("a", 100 * MS, 1)
    policy.add("b", 101 * MS + 1, 2)
    (s,) = policy.add("c", 103 * MS + 1, 3)
    assert s.stamp == (100 * MS + 101 * MS + 1 + 103 * MS + 1) // 3
    assert s.oldest == 100 * MS and s.newest == 103 * MS + 1 and s.spread == 3 * MS + 1
    assert math.isclose(s.stamp_seconds, s.stamp / 1e9)
    assert isinstance(s, MatchedSet)


def test_float_seconds_equal_int_nanoseconds():
    a = ApproximateTimePolicy(["x", "y"], 0.002, 3)
    b = ApproximateTimePolicy(["x", "y"], 0.002, 3)
    a.add("x", 12.001, 0)
    (sa,) = a.add("y", 12.0025, 1)
    b.add("x", 12_001_000_000, 0)
    (sb,) = b.add("y", stamp_ns(12, 2_500_000), 1)
    assert sa == sb


def test_single_stream_exact_and_zero_slop():
    one = ApproximateTimePolicy(["only"], 0.001, 2)
    assert [s.items["only"] for s in run(one, [("only", 5, "x"), ("only", 7, "y")])] == ["x", "y"]
    # A slop of 1 ns: spread < 1 ns, identical stamps only.
    exact = ApproximateTimePolicy(["a", "b"], 1e-9, 4)
    assert exact.slop_ns == 1
    assert exact.add("a", 10, 0) == [] and exact.add("b", 11, 1) == []
    (s,) = exact.add("b", 10, 2)
    assert s.spread == 0 and s.items == {"a": 0, "b": 2}
    # Slop 0: no spread is below it, so nothing ever matches (message_filters does the same),
    # not even a single stream or identical stamps.
    for names in (["only"], ["a", "b"]):
        zero = ApproximateTimePolicy(names, 0.0, 4)
        assert run(zero, [(n, 10, n) for n in names] * 2) == []
        assert zero.stats.emitted_sets == 0
        check_accounting(zero)


# -- choice of the set -------------------------------------------------------------------------


def test_set_found_when_nearest_to_pivot_would_fail():
    # Nearest-to-pivot picks b=+5 and c=-9 (spread 14 > 10); the valid set is {0, -6, -9}.
    policy = ApproximateTimePolicy(["a", "b", "c"], 0.010, 4)
    for stream, offset in (("b", -6), ("b", 5), ("c", -9)):
        assert policy.add(stream, BASE + offset * MS, offset) == []
    (s,) = policy.add("a", BASE, 0)
    assert s.items == {"a": 0, "b": -6, "c": -9} and s.spread == 9 * MS
    assert policy.queued_stamps() == {"a": (), "b": (BASE + 5 * MS,), "c": ()}


def test_newest_set_is_preferred():
    policy = ApproximateTimePolicy(["a", "b", "c"], 0.010, 4)
    for stream, offset in (("b", -8), ("b", -2), ("c", -9), ("c", -1)):
        policy.add(stream, BASE + offset * MS, offset)
    (s,) = policy.add("a", BASE, 0)
    assert s.items == {"a": 0, "b": -2, "c": -1}
    assert policy.stats.dropped["unmatched"] == 2  # b=-8 and c=-9 are superseded


def test_reordering_across_and_within_streams():
    names = ["a", "b", "c"]
    f0, f1, f2 = (BASE + f * PERIOD for f in range(3))
    order = [
        ("a", f1, "a1"),
        ("c", f0, "c0"),
        ("a", f0, "a0"),
        ("b", f1, "b1"),
        ("c", f2, "c2"),
        ("b", f0, "b0"),
        ("c", f1, "c1"),
        ("b", f2, "b2"),
        ("a", f2, "a2"),
    ]
    policy = ApproximateTimePolicy(names, 0.005, 4)
    sets = run(policy, order)
    assert [sorted(s.items.values()) for s in sets] == [
        ["a0", "b0", "c0"],
        ["a1", "b1", "c1"],
        ["a2", "b2", "c2"],
    ]
    assert policy.stats.total_dropped == 0 and policy.stats.total_queued == 0


def test_late_item_after_its_frame_was_served_is_too_old():
    policy = ApproximateTimePolicy(["a", "b"], 0.005, 4)
    run(policy, frames(["a", "b"], 2))
    assert policy.add("a", BASE, "late") == []  # frame 0 was emitted already
    assert policy.add("b", BASE + PERIOD, "dup") == []  # same stamp as the emitted b1
    assert policy.stats.dropped["too_old"] == 2
    check_accounting(policy)


# -- gaps, drops, bounds ------------------------------------------------------------------------


def test_gap_in_one_stream_drops_others_and_resumes():
    names = ["a", "b", "c"]
    skip = {("c", f) for f in (3, 4, 5)}
    policy = ApproximateTimePolicy(names, 0.005, 8)
    sets = run(policy, frames(names, 10, skip=skip))
    assert [s.items["a"][1] for s in sets] == [0, 1, 2, 6, 7, 8, 9]
    st_ = policy.stats
    # a3..a5 and b3..b5 wait in their queues until frame 6 is emitted, then are superseded.
    assert st_.dropped["unmatched"] == 6
    assert st_.dropped_by_stream["a"]["unmatched"] == 3 and st_.dropped_by_stream["c"]["unmatched"] == 0
    check_accounting(policy)


def test_random_drops_every_emitted_set_is_one_frame():
    names = ["a", "b", "c", "d"]
    rng = random.Random(3)
    skip = {(n, f) for n in names for f in range(200) if rng.random() < 0.1}
    policy = ApproximateTimePolicy(names, 0.005, 5)
    sets = run(policy, frames(names, 200, jitter=lambda k, f: rng.randint(-2 * MS, 2 * MS), skip=skip))
    complete = [f for f in range(200) if not any((n, f) in skip for n in names)]
    assert [s.items["a"][1] for s in sets] == complete
    check_accounting(policy)


def test_queue_bound_under_flood():
    policy = ApproximateTimePolicy(["a", "b"], 0.001, 5)
    for i in range(1000):
        assert policy.add("a", BASE + i * MS * 10, i) == []
        assert policy.stats.queued["a"] <= 5
    st_ = policy.stats
    assert st_.queued["a"] == 5 and st_.dropped["queue_full"] == 995
    (s,) = policy.add("b", BASE + 999 * MS * 10, "b")  # the newest items are the ones kept
    assert s.items["a"] == 999
    check_accounting(policy)


def test_full_queue_drops_an_older_newcomer():
    policy = ApproximateTimePolicy(["a", "b"], 0.001, 2)
    policy.add("a", 10 * MS, "a10")
    policy.add("a", 20 * MS, "a20")
    policy.add("a", 5 * MS, "a5")  # older than both queued: it is the one dropped
    assert policy.queued_stamps()["a"] == (10 * MS, 20 * MS)
    assert policy.add("b", 5 * MS, "b5") == []
    assert policy.stats.dropped["queue_full"] == 1


# -- time jumps and reset --------------------------------------------------------------------------


def test_backward_jump_resets_and_recovers():
    names = ["a", "b", "c"]
    policy = ApproximateTimePolicy(names, 0.005, 4, jump_threshold=1.0)
    first = frames(names, 40)
    run(policy, first[:-1])  # frame 39 left incomplete: a39, b39 are queued
    assert policy.stats.emitted_sets == 39
    loop = frames(names, 5)  # the bag starts again at BASE
    sets = run(policy, loop)
    assert [s.items["a"][1] for s in sets] == list(range(5))
    st_ = policy.stats
    assert st_.time_jumps == 1 and st_.dropped["time_jump"] == 2 and st_.dropped["too_old"] == 0
    check_accounting(policy)


def test_small_backward_step_is_not_a_jump():
    policy = ApproximateTimePolicy(["a", "b"], 0.005, 4, jump_threshold=1.0)
    run(policy, frames(["a", "b"], 40))  # 40 frames = 1.32 s
    assert policy.add("a", BASE + 39 * PERIOD - 500 * MS, "x") == []
    st_ = policy.stats
    assert st_.time_jumps == 0 and st_.dropped["too_old"] == 1


def test_jump_detection_disabled_then_manual_reset():
    policy = ApproximateTimePolicy(["a", "b"], 0.005, 4, jump_threshold=None)
    run(policy, frames(["a", "b"], 40))
    policy.add("b", BASE + 40 * PERIOD, "queued")
    assert run(policy, frames(["a", "b"], 3)) == []
    assert policy.stats.dropped["too_old"] == 6 and policy.stats.time_jumps == 0
    policy.reset()
    assert policy.stats.dropped["reset"] == 1 and policy.stats.total_queued == 0
    assert len(run(policy, frames(["a", "b"], 3))) == 3
    check_accounting(policy)


def test_lagging_stream_does_not_trigger_jumps():
    # Stream b is delivered 2 s late (more than jump_threshold) but in order on its own stream.
    names = ["a", "b"]
    policy = ApproximateTimePolicy(names, 0.005, 100, jump_threshold=1.0)
    arrivals = []
    for f in range(120):
        arrivals.append(("a", BASE + f * PERIOD, f))
        if f >= 60:
            arrivals.append(("b", BASE + (f - 60) * PERIOD, f - 60))
    sets = run(policy, arrivals)
    assert policy.stats.time_jumps == 0
    assert [s.items["b"] for s in sets] == list(range(60))


# -- validation ------------------------------------------------------------------------------------


@pytest.mark.parametrize("stamp", [float("nan"), float("inf"), -1, -0.5])
def test_bad_stamps_are_counted(stamp):
    policy = ApproximateTimePolicy(["a", "b"], 0.005, 4)
    assert policy.add("a", stamp, None) == []
    assert policy.stats.dropped["bad_stamp"] == 1 and policy.stats.received["a"] == 1
    check_accounting(policy)


@pytest.mark.parametrize("stamp", ["1.0", None, True, 1j])
def test_stamp_of_wrong_type_raises(stamp):
    with pytest.raises(ValueError, match="stamp"):
        ApproximateTimePolicy(["a"], 0.005, 4).add("a", stamp, None)


def test_unknown_stream_raises():
    policy = ApproximateTimePolicy(["a", "b"], 0.005, 4)
    with pytest.raises(ValueError, match="unknown stream 'c'"):
        policy.add("c", 1, None)
    with pytest.raises(ValueError, match="unknown stream"):
        policy.add(["a"], 1, None)
    assert policy.stats.total_received == 0


@pytest.mark.parametrize(
    "args, kwargs, match",
    [
        (([], 0.01, 4), {}, "empty"),
        (("ab", 0.01, 4), {}, "sequence"),
        ((["a", "a"], 0.01, 4), {}, "distinct"),
        ((["a", ""], 0.01, 4), {}, "non-empty"),
        ((["a", 3], 0.01, 4), {}, "strings"),
        ((["a"], -0.01, 4), {}, "slop"),
        ((["a"], float("nan"), 4), {}, "slop"),
        ((["a"], "0.01", 4), {}, "slop"),
        ((["a"], 0.01, 0), {}, "queue_size"),
        ((["a"], 0.01, 2.5), {}, "queue_size"),
        ((["a"], 0.01, True), {}, "queue_size"),
        ((["a"], 0.01, 4), {"jump_threshold": 0}, "jump_threshold"),
        ((["a"], 0.01, 4), {"jump_threshold": float("inf")}, "jump_threshold"),
    ],
)
def test_constructor_validation(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ApproximateTimePolicy(*args, **kwargs)


def test_alias_and_stats_are_snapshots():
    assert SyncPolicy is ApproximateTimePolicy
    policy = SyncPolicy(("a", "b"), 0.005, 4)
    snap = policy.stats
    policy.add("a", 1, None)
    assert snap.received["a"] == 0 and policy.stats.received["a"] == 1


def test_module_imports_without_numpy_or_torch():
    code = "import sys, lt_core.sync; sys.exit(int(any(m in sys.modules for m in ('numpy', 'torch'))))"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0


# -- properties ------------------------------------------------------------------------------------


@st.composite
def scenarios(draw):
    num_streams = draw(st.integers(1, 4))
    num_frames = draw(st.integers(1, 12))
    slop_ms = draw(st.integers(0, 20))
    queue_size = draw(st.integers(1, 6))
    seed = draw(st.integers(0, 2**32 - 1))
    jitter_ms = draw(st.integers(0, 25))
    loss = draw(st.sampled_from([0.0, 0.1, 0.3]))
    local = draw(st.booleans())  # locally shuffled or fully random arrival order
    rng = random.Random(seed)
    names = [f"s{i}" for i in range(num_streams)]
    arrivals = []
    for f in range(num_frames):
        for name in names:
            if rng.random() >= loss:
                stamp = BASE + f * PERIOD + rng.randint(-jitter_ms, jitter_ms) * MS + rng.randint(0, 999)
                arrivals.append((name, stamp, (name, f, len(arrivals))))
    if local:
        keys = [i + rng.uniform(0, 2 * num_streams) for i in range(len(arrivals))]
        arrivals = [a for _, a in sorted(zip(keys, arrivals))]
    else:
        rng.shuffle(arrivals)
    return names, slop_ms * MS, queue_size, arrivals


@settings(max_examples=150, deadline=None)
@given(scenarios())
def test_random_arrivals_keep_the_invariants(scenario):
    names, slop_ns, queue_size, arrivals = scenario
    policy = ApproximateTimePolicy(names, slop_ns / 1e9, queue_size, jump_threshold=None)
    stamp_of = {item: stamp for _, stamp, item in arrivals}
    emitted_items = set()
    last = None
    for stream, stamp, item in arrivals:
        got = policy.add(stream, stamp, item)
        assert len(got) <= 1
        for s in got:
            assert set(s.items) == set(names)
            assert s.spread < slop_ns
            assert max(s.stamps.values()) - min(s.stamps.values()) == s.spread
            for name, it in s.items.items():
                assert it[0] == name and stamp_of[it] == s.stamps[name]
                assert it not in emitted_items
                emitted_items.add(it)
            assert item in s.items.values()  # the arrival is always the pivot
            assert last is None or s.stamp > last
            last = s.stamp
        for q in policy.queued_stamps().values():
            assert len(q) <= queue_size and list(q) == sorted(q)
        # Completeness: nothing that could form a set is left waiting.
        assert no_complete_set_queued(policy)
    check_accounting(policy)
    assert policy.stats.emitted_sets * len(names) == len(emitted_items)


def test_work_per_arrival_is_linear_in_streams(monkeypatch):
    calls = 0
    real = sync.bisect_right

    def counting(*args):
        nonlocal calls
        calls += 1
        return real(*args)

    monkeypatch.setattr(sync, "bisect_right", counting)
    names = [f"cam{i}" for i in range(8)]
    rng = random.Random(5)
    arrivals = frames(
        names,
        10_000,
        jitter=lambda k, f: rng.randint(-3 * MS, 3 * MS),
        skip={("cam0", f) for f in range(0, 10_000, 37)},
    )
    keys = [i + rng.uniform(0, 8) for i in range(len(arrivals))]
    arrivals = [a for _, a in sorted(zip(keys, arrivals))]
    policy = ApproximateTimePolicy(names, 0.010, 16)
    sets = run(policy, arrivals)
    # Every search pass is one bisection per other stream; a bounded number of passes keeps the
    # total at O(N) per arrival (a combinatorial search would be orders of magnitude above).
    assert calls <= 3 * len(names) * len(arrivals)
    assert len(sets) >= 9_000
    check_accounting(policy)
