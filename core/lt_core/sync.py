"""Approximate-time synchronisation of N streams (stdlib only: a ROS node imports it).

Items arrive from named streams (one per camera), each with a timestamp, possibly out of order.
The policy emits *complete sets*, one item per stream, whose stamp spread is strictly below
``slop`` (max - min < slop), as in ROS ``message_filters``' ApproximateTimeSynchronizer (Jazzy):
so a slop of 0 matches nothing there and here, and exact matching is a slop of 1 ns.

Timestamps
    Integer **nanoseconds** (what a ROS header's ``sec * 10**9 + nanosec`` gives exactly, see
    ``stamp_ns``). A float is taken as **seconds** and rounded to the nanosecond, for convenience;
    prefer ints, which compare exactly. Negative or non-finite stamps are dropped (``bad_stamp``),
    a stamp of any other type raises ``ValueError``.

Policy (live use: emit as soon as a set exists, never wait, never fall behind)
    Invariant: after every ``add`` no complete set can be formed from the queued items. A set that
    becomes possible on an arrival therefore contains the new item, so the new item is the pivot
    and only sets containing it are searched, whatever the arrival order was. Among those, the
    policy picks the set whose oldest stamp is the newest possible and, within that window, the
    newest item of every stream. Finding it costs O(N log q) per arrival: a window start w (at
    most the pivot's stamp, above pivot - slop) is lowered to the newest queued stamp before
    w + slop of each stream until every stream has an item in [w, w + slop); typically one
    pass plus one confirming pass. After emitting, every stream drops its items at or before its
    emitted stamp (the older ones as ``unmatched``) and remembers that stamp: later arrivals at or
    before it are ``too_old`` (their time has been served). Thus an arrival yields at most one
    set, and the emitted set stamps strictly increase between resets. An item arriving after a
    set was emitted without it is lost even if it would have matched better: choose ``slop``
    below half the frame period so that neighbouring frames cannot match.

Bounded queues
    Each stream keeps at most ``queue_size`` unmatched items; on overflow its oldest item (by
    stamp) is dropped (``queue_full``), so a dead stream only costs memory of q items per stream.

Backward time jumps (bag loop, clock reset)
    An item more than ``jump_threshold`` seconds older than the newest stamp seen on its own
    stream (since the last reset) resets all queues and watermarks (queued items are counted as
    ``time_jump``) and starts afresh with that item. The check is per stream so that one stream
    lagging behind the others never triggers it. A stream whose pre-jump items are still in
    flight after another stream jumped can cause one more reset when it jumps itself, costing the
    few items queued in between. Set ``jump_threshold`` above any plausible reordering within a
    stream; ``None`` disables the detection (then call ``reset()`` yourself).

Statistics (``stats``) always satisfy, per stream: received = emitted sets + dropped + queued,
where dropped counts the reasons ``queue_full``, ``too_old``, ``unmatched``, ``bad_stamp``,
``time_jump`` and ``reset`` (items flushed by an explicit ``reset()``).
"""

from __future__ import annotations

import math
import numbers
from bisect import bisect_right
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

NS_PER_S = 1_000_000_000
DROP_REASONS = ("queue_full", "too_old", "unmatched", "bad_stamp", "time_jump", "reset")
# A stamp more than this far behind its stream's newest is a time jump (bag loop, clock reset), not
# reordering: the one threshold of the project (the synchroniser's default, the node's camera
# monitor). A SET not later than the previous set ends the tracks (PosePipeline.process).
TIME_JUMP_S = 1.0


def stamp_ns(sec: int, nanosec: int = 0) -> int:
    """Integer nanoseconds from a ROS ``builtin_interfaces/Time`` (sec, nanosec)."""
    return int(sec) * NS_PER_S + int(nanosec)


def ns_to_seconds(ns: int) -> float:
    return ns / NS_PER_S


def _seconds_to_ns(name: str, value, *, allow_zero: bool) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number of seconds, got {value!r}")
    if value < 0 or (value == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'} seconds, got {value!r}")
    return int(round(value * NS_PER_S))


def _stamp_to_ns(stamp) -> int | None:
    """int ns or float s -> int ns; None for a value that is not a usable stamp."""
    if isinstance(stamp, bool):
        raise ValueError("stamp must be int nanoseconds or float seconds, got a bool")
    if isinstance(stamp, numbers.Integral):
        stamp = int(stamp)
        return stamp if stamp >= 0 else None
    if isinstance(stamp, numbers.Real):
        stamp = float(stamp)
        return int(round(stamp * NS_PER_S)) if math.isfinite(stamp) and stamp >= 0 else None
    raise ValueError(f"stamp must be int nanoseconds or float seconds, got {type(stamp).__name__}")


@dataclass(frozen=True)
class MatchedSet:
    """One item per stream, stamp spread below slop.

    ``stamp`` is the mean of the member stamps (int ns, rounded down): the best estimate of the
    common capture instant, at most slop/2 from every member. ``spread`` = newest - oldest (ns).
    ``items`` and ``stamps`` are keyed by stream name in the policy's stream order.
    """

    stamp: int
    items: Mapping[str, Any]
    stamps: Mapping[str, int]
    spread: int

    @property
    def oldest(self) -> int:
        return min(self.stamps.values())

    @property
    def newest(self) -> int:
        return max(self.stamps.values())

    @property
    def stamp_seconds(self) -> float:
        return ns_to_seconds(self.stamp)


@dataclass(frozen=True)
class SyncStats:
    """Snapshot of the counters (cumulative; ``reset()`` does not clear them)."""

    received: Mapping[str, int]
    emitted_sets: int
    dropped: Mapping[str, int]  # reason -> count, over all streams
    dropped_by_stream: Mapping[str, Mapping[str, int]]
    queued: Mapping[str, int]
    time_jumps: int  # number of detected backward jumps (resets they caused)

    @property
    def total_received(self) -> int:
        return sum(self.received.values())

    @property
    def total_dropped(self) -> int:
        return sum(self.dropped.values())

    @property
    def total_queued(self) -> int:
        return sum(self.queued.values())


class _StreamQueue:
    """Sorted unmatched items of one stream, plus its jump and too-old references."""

    __slots__ = ("stamps", "items", "newest", "watermark")

    def __init__(self) -> None:
        self.stamps: list[int] = []  # ascending; parallel to items, so bisect works on stamps
        self.items: list[Any] = []
        self.newest: int | None = None  # newest stamp received since the last reset
        self.watermark: int | None = None  # stamp of this stream in the last emitted set

    def clear(self) -> int:
        n = len(self.stamps)
        self.stamps.clear()
        self.items.clear()
        self.newest = None
        self.watermark = None
        return n


class ApproximateTimePolicy:
    """Approximate-time synchroniser of N named streams (policy in the module docstring).

    Args:
        stream_names: distinct stream names (at least one).
        slop: a set's stamp spread must be strictly below it, seconds (>= 0; 0 matches nothing,
            as in message_filters; 1e-9, i.e. 1 ns, matches identical stamps only).
        queue_size: most unmatched items kept per stream (>= 1).
        jump_threshold: seconds a stamp may go back on its stream before it is taken as a time
            jump (> 0), or None to disable the detection.
    """

    def __init__(
        self,
        stream_names: Sequence[str],
        slop: float,
        queue_size: int,
        *,
        jump_threshold: float | None = TIME_JUMP_S,
    ) -> None:
        if isinstance(stream_names, (str, bytes)) or not isinstance(stream_names, Sequence):
            raise ValueError(f"stream_names must be a sequence of strings, got {stream_names!r}")
        names = tuple(stream_names)
        if not names:
            raise ValueError("stream_names must not be empty")
        if not all(isinstance(n, str) and n for n in names):
            raise ValueError(f"stream_names must be non-empty strings, got {names!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"stream_names must be distinct, got {names!r}")
        if isinstance(queue_size, bool) or not isinstance(queue_size, numbers.Integral) or queue_size < 1:
            raise ValueError(f"queue_size must be an integer >= 1, got {queue_size!r}")
        self._names = names
        self._slop_ns = _seconds_to_ns("slop", slop, allow_zero=True)
        self._queue_size = int(queue_size)
        self._jump_ns = (
            None
            if jump_threshold is None
            else _seconds_to_ns("jump_threshold", jump_threshold, allow_zero=False)
        )
        self._queues = {n: _StreamQueue() for n in names}
        # The other streams of each pivot, precomputed so an arrival does no set building.
        self._others = {n: [(m, self._queues[m]) for m in names if m != n] for n in names}
        self._received = dict.fromkeys(names, 0)
        self._dropped = {n: dict.fromkeys(DROP_REASONS, 0) for n in names}
        self._emitted_sets = 0
        self._time_jumps = 0

    # -- configuration -------------------------------------------------------------------------
    @property
    def stream_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def slop_ns(self) -> int:
        return self._slop_ns

    @property
    def queue_size(self) -> int:
        return self._queue_size

    # -- operation -----------------------------------------------------------------------------
    def add(self, stream: str, stamp, item: Any) -> list[MatchedSet]:
        """Offer one item; returns the sets this arrival completed (at most one).

        Args:
            stream: one of ``stream_names`` (else ``ValueError``).
            stamp: int nanoseconds or float seconds.
            item: any payload, returned untouched in the set.
        """
        if not isinstance(stream, str) or stream not in self._queues:
            raise ValueError(f"unknown stream {stream!r}; expected one of {self._names}")
        t = _stamp_to_ns(stamp)
        self._received[stream] += 1
        dropped = self._dropped[stream]
        if t is None:
            dropped["bad_stamp"] += 1
            return []
        queue = self._queues[stream]
        if self._jump_ns is not None and queue.newest is not None and t < queue.newest - self._jump_ns:
            # Checked before too_old: after a bag loop every stamp is older than the watermark.
            self._time_jumps += 1
            self._flush("time_jump")
        if queue.watermark is not None and t <= queue.watermark:
            dropped["too_old"] += 1
            return []
        if queue.newest is None or t > queue.newest:
            queue.newest = t
        match = self._find(stream, t)
        if match is None:
            self._enqueue(stream, queue, t, item)
            return []
        return [self._emit(stream, queue, t, item, match)]

    def reset(self) -> None:
        """Forget all queued items and watermarks (counted as dropped ``reset``); stats remain."""
        self._flush("reset")

    def queued_stamps(self) -> dict[str, tuple[int, ...]]:
        """Stamps (ns, ascending) of the items waiting in each stream's queue, for diagnostics."""
        return {n: tuple(q.stamps) for n, q in self._queues.items()}

    @property
    def stats(self) -> SyncStats:
        totals = {r: sum(d[r] for d in self._dropped.values()) for r in DROP_REASONS}
        return SyncStats(
            received=dict(self._received),
            emitted_sets=self._emitted_sets,
            dropped=totals,
            dropped_by_stream={n: dict(d) for n, d in self._dropped.items()},
            queued={n: len(q.stamps) for n, q in self._queues.items()},
            time_jumps=self._time_jumps,
        )

    # -- internals -----------------------------------------------------------------------------
    def _find(self, pivot: str, t: int):
        """Newest set containing the pivot stamp t: [index per other stream] or None. With
        reach = slop - 1 ns (the largest spread below slop), each pass lowers w to the newest stamp
        <= w + reach of any stream that has nothing in [w, w + reach]; w only decreases and stays a
        feasible upper bound, so the first pass that changes nothing has found the largest
        feasible window start."""
        reach = self._slop_ns - 1  # integer stamps: spread < slop <=> spread <= slop - 1 ns
        if reach < 0:
            return None  # slop 0: no spread is below it
        lowest = t - reach  # the window [w, w + reach] must still contain t
        others = self._others[pivot]
        chosen = [0] * len(others)
        w = t
        while True:
            changed = False
            for k, (_, q) in enumerate(others):
                i = bisect_right(q.stamps, w + reach) - 1
                if i < 0:
                    return None
                s = q.stamps[i]
                if s < lowest:
                    return None
                if s < w:
                    w = s
                    changed = True
                chosen[k] = i
            if not changed:
                return chosen

    def _enqueue(self, stream: str, queue: _StreamQueue, t: int, item: Any) -> None:
        i = bisect_right(queue.stamps, t)
        queue.stamps.insert(i, t)
        queue.items.insert(i, item)
        if len(queue.stamps) > self._queue_size:
            # The oldest has the least chance of matching in the future (sets only move forward).
            del queue.stamps[0]
            del queue.items[0]
            self._dropped[stream]["queue_full"] += 1

    def _emit(self, pivot: str, queue: _StreamQueue, t: int, item: Any, chosen: list[int]) -> MatchedSet:
        picked_stamps = {pivot: t}
        picked_items = {pivot: item}
        for (name, q), i in zip(self._others[pivot], chosen):
            picked_stamps[name] = q.stamps[i]
            picked_items[name] = q.items[i]
            self._dropped[name]["unmatched"] += i  # the older items before the chosen one
            del q.stamps[: i + 1]
            del q.items[: i + 1]
            q.watermark = picked_stamps[name]
        stale = bisect_right(queue.stamps, t)  # the pivot's own queued items at or before it
        self._dropped[pivot]["unmatched"] += stale
        del queue.stamps[:stale]
        del queue.items[:stale]
        queue.watermark = t
        self._emitted_sets += 1
        stamps = {n: picked_stamps[n] for n in self._names}
        values = stamps.values()
        return MatchedSet(
            stamp=sum(values) // len(stamps),
            items={n: picked_items[n] for n in self._names},
            stamps=stamps,
            spread=max(values) - min(values),
        )

    def _flush(self, reason: str) -> None:
        for name, q in self._queues.items():
            self._dropped[name][reason] += q.clear()


# The name used in the project's docs and nodes.
SyncPolicy = ApproximateTimePolicy
