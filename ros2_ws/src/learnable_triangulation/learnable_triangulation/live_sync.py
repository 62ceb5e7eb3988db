"""Synchronisation over the *live* cameras only: a ``message_filters``-style
``ApproximateTimeSynchronizer`` over the cameras that deliver, rebuilt when that set changes.

A camera silent for ``camera_timeout`` seconds (missing), or none of whose stamps could be matched
with the other cameras' within ``sync_slop`` for that long (stale: ``CameraMonitor``), is left out
so the others keep producing sets; it is taken back at its next image (missing) or at the first
check after one of its stamps fits again (stale). At start-up the cameras come up one by one, so the
first synchroniser waits (up to ``camera_timeout`` after the first image) for all of them rather
than matching sets of the first few.

Plain Python: the message_filters module (real or ``time_sync``) is passed in; messages only
need a ``header.stamp``. Runs in the executor thread.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from learnable_triangulation.node_state import CameraMonitor, NodeSettings, describe_rebuild
from learnable_triangulation.set_processor import SetStats
from lt_core.sync import stamp_ns


@dataclass
class SyncedSet:
    """One complete set of images."""

    stamp_ns: int  # the mean stamp: the best estimate of the capture instant, within slop/2 of each
    msgs: dict[str, Any]  # camera name -> image message, for the live cameras


@dataclass
class _Generation:
    """One synchroniser over one set of live cameras; replaced when that set changes."""

    names: tuple[str, ...]
    relays: dict[str, Any]
    sync: Any


class LiveSynchronizer:
    """Feeds images to a synchroniser over the live cameras and ``on_set(SyncedSet)`` its sets.

    Args:
        mf: ``message_filters`` or ``learnable_triangulation.time_sync``.
        log: a logger (``info``, ``warning``) for the rebuilds.
    """

    def __init__(
        self,
        mf: ModuleType,
        settings: NodeSettings,
        monitor: CameraMonitor,
        stats: SetStats,
        on_set: Callable[[SyncedSet], None],
        log,
    ):
        self.mf = mf
        self._settings = settings
        self._monitor = monitor
        self._stats = stats
        self._on_set = on_set
        self._log = log
        self._generation: _Generation | None = None
        self._ever_live: set[str] = set()
        self._first_image_time: float | None = None

    @property
    def live_cameras(self) -> tuple[str, ...]:
        """The cameras the current synchroniser waits for."""
        gen = self._generation
        return gen.names if gen is not None else ()

    @property
    def dropped(self) -> Mapping[str, int] | None:
        """The synchroniser's dropped messages by reason, where it counts them (``time_sync``)."""
        gen = self._generation
        stats = getattr(gen.sync, "stats", None) if gen is not None else None
        return stats.dropped if stats is not None else None

    def on_image(self, name: str, msg, now: float) -> None:
        """An image of camera ``name`` (already recorded in the monitor) at monotonic ``now``."""
        if self._first_image_time is None:
            self._first_image_time = now
        gen = self._generation
        if gen is None or name not in gen.relays:
            live = self._monitor.live_cameras(now)
            if name in live and not self._starting(live, now):
                self._rebuild(live, now)
                gen = self._generation
        if gen is not None and name in gen.relays:
            gen.relays[name].signalMessage(msg)

    def check(self, now: float) -> None:
        """Periodic: rebuild when the live cameras changed (the monitor updated first)."""
        live = self._monitor.live_cameras(now)
        if live != self.live_cameras and not (live and self._starting(live, now)):
            self._rebuild(live, now)

    def _starting(self, live: tuple[str, ...], now: float) -> bool:
        return (
            self._generation is None
            and not self._ever_live
            and len(live) < len(self._settings.cameras)
            and now - self._first_image_time < self._settings.camera_timeout
        )

    def _rebuild(self, live: tuple[str, ...], now: float) -> None:
        previous = self.live_cameras
        self._generation = None
        if live:
            relays = {n: self.mf.SimpleFilter() for n in live}
            s = self._settings
            sync = self.mf.ApproximateTimeSynchronizer(
                [relays[n] for n in live], s.sync_queue_size, s.sync_slop
            )
            self._generation = _Generation(names=live, relays=relays, sync=sync)
            sync.registerCallback(self._on_synced, self._generation)
        self._stats.sync_rebuilds += 1
        message, warn = describe_rebuild(previous, live, self._ever_live, self._monitor.states(now))
        self._ever_live.update(live)
        # Two calls: rclpy ties a logging call site to one severity.
        if warn:
            self._log.warning(message)
        else:
            self._log.info(message)

    def _on_synced(self, *args) -> None:
        *msgs, gen = args
        if gen is not self._generation:
            return  # a set from a synchroniser that was just replaced
        stamp = sum(stamp_ns(m.header.stamp.sec, m.header.stamp.nanosec) for m in msgs) // len(msgs)
        self._monitor.on_matched(gen.names)
        self._on_set(SyncedSet(stamp, dict(zip(gen.names, msgs))))
