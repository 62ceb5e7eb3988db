"""A stand-in for ROS ``message_filters`` (Python) where the package is not installed.

pip-based ROS 2 (see the project's setup) has no ``message_filters``; full ROS installs do. This
module offers the part of its Python interface that a multi-camera node needs, with the same
names and call signatures, so code written against ``message_filters`` runs on either:

    from learnable_triangulation.time_sync import message_filters_module
    mf, native = message_filters_module()      # native: True for the real message_filters
    subs = [mf.Subscriber(node, Image, topic, qos_profile=qos) for topic in topics]
    sync = mf.ApproximateTimeSynchronizer(subs, queue_size=10, slop=0.01)
    sync.registerCallback(on_images)          # on_images(img0, img1, ..., *args)

which is the same as ``try: import message_filters as mf`` / ``except ImportError: from
learnable_triangulation import time_sync as mf``.

Provided: ``SimpleFilter`` (``registerCallback``, ``signalMessage``), ``Subscriber``,
``ApproximateTimeSynchronizer``, ``TimeSynchronizer`` (exact stamps) and ``connectInput``.
Not provided: ``Cache``, ``TimeSequencer``, ``Chain``.

Matching is done by ``lt_core.sync.ApproximateTimePolicy`` (its docstring has the policy): a
set is emitted as soon as one message per input has been received whose stamp spread is strictly
below ``slop`` seconds, which is how ``message_filters``' Python synchroniser (Jazzy 4.11) behaves
too: no set once one input stops, and none at all with ``slop`` 0. Differences
from it: ``queue_size`` bounds each input's unmatched messages; an arrival older than the last
emitted set is dropped; a backward time jump of more than ``jump_threshold`` seconds (bag loop)
resets the queues; counters are available as ``.stats`` (an extension; real message_filters has
no such attribute, so read it with ``getattr(sync, "stats", None)``).

Threading: with a MultiThreadedExecutor, inputs in different callback groups run concurrently.
The synchroniser serialises them with a lock that it also holds while it calls the output
callbacks, so those never run concurrently and see sets in emission order (increasing stamps).
The lock is re-entrant: an output callback may feed another filter on this thread. Give each
Subscriber its own MutuallyExclusiveCallbackGroup rather than sharing a reentrant one: a
reentrant group lets two messages of one topic be handled out of order, and one that reaches the
synchroniser after the next frame's set was emitted is dropped as too old.
"""

from __future__ import annotations

import importlib
import threading
import time
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

from lt_core.sync import TIME_JUMP_S, ApproximateTimePolicy, stamp_ns

_ONE_NS = 1e-9  # seconds

__all__ = [
    "SimpleFilter",
    "Subscriber",
    "ApproximateTimeSynchronizer",
    "TimeSynchronizer",
    "message_filters_module",
]


def message_filters_module(prefer_builtin: bool = False) -> tuple[ModuleType, bool]:
    """``(module, native)``: ROS ``message_filters`` and True if importable, else this module and False.

    ``prefer_builtin=True`` returns this module even where message_filters exists (tests, or to
    get ``.stats``).
    """
    if not prefer_builtin:
        try:
            return importlib.import_module("message_filters"), True
        except ImportError:
            pass
    return importlib.import_module(__name__), False


class SimpleFilter:
    """Base of all filters: keeps output callbacks and calls them with each output."""

    def __init__(self) -> None:
        self.callbacks: dict[int, tuple[Callable, tuple]] = {}
        self._next_connection = 0

    def registerCallback(self, cb: Callable, *args: Any) -> int:  # noqa: N802 (message_filters' name)
        """Call ``cb(*outputs, *args)`` for each output; returns a connection id."""
        if not callable(cb):
            raise TypeError(f"callback must be callable, got {cb!r}")
        conn = self._next_connection
        self._next_connection += 1
        self.callbacks[conn] = (cb, args)
        return conn

    def signalMessage(self, *msgs: Any) -> None:  # noqa: N802
        # A copy of the values: a callback may register or remove callbacks.
        for cb, args in list(self.callbacks.values()):
            cb(*(msgs + args))


class Subscriber(SimpleFilter):
    """A filter that wraps an rclpy subscription.

    ``Subscriber(node, msg_type, topic, qos_profile=10, **kwargs)``; further keyword arguments
    (e.g. ``callback_group``) go to ``node.create_subscription``.
    """

    def __init__(self, node, msg_type, topic: str, qos_profile=10, **kwargs: Any) -> None:
        super().__init__()
        self.node = node
        self.msg_type = msg_type
        self.topic = topic
        self.sub = node.create_subscription(msg_type, topic, self.callback, qos_profile, **kwargs)

    def callback(self, msg) -> None:
        self.signalMessage(msg)

    def getTopic(self) -> str:  # noqa: N802
        # The resolved name (with namespace and remapping), like message_filters returns.
        return self.sub.topic_name

    def close(self) -> None:
        """Destroy the subscription."""
        if self.sub is not None:
            self.node.destroy_subscription(self.sub)
            self.sub = None

    def __getattr__(self, name: str):
        # message_filters forwards unknown attributes to the rclpy subscription.
        sub = self.__dict__.get("sub")
        if sub is None:
            raise AttributeError(name)
        return getattr(sub, name)


class ApproximateTimeSynchronizer(SimpleFilter):
    """Emits one message per input whose header stamps spread strictly less than ``slop`` seconds.

    Args:
        fs: input filters (e.g. ``Subscriber``s); the output callback gets their messages in
            this order.
        queue_size: most unmatched messages kept per input.
        slop: a set's stamp spread must be below it, seconds (> 0; 0 matches nothing, as in
            message_filters).
        allow_headerless: accept messages without ``header`` and stamp them with the receive
            time (the first input's node clock if it has one, else the system clock); otherwise
            such messages raise ``TypeError`` (message_filters drops them with a log line; a
            wrong message type is a programming error better seen at once).
        jump_threshold: see ``lt_core.sync.ApproximateTimePolicy`` (extension).
    """

    def __init__(
        self,
        fs: Sequence,
        queue_size: int,
        slop: float,
        allow_headerless: bool = False,
        *,
        jump_threshold: float | None = TIME_JUMP_S,
    ) -> None:
        super().__init__()
        self.queue_size = queue_size
        self.slop = slop
        self.allow_headerless = allow_headerless
        self._jump_threshold = jump_threshold
        self._lock = threading.RLock()
        self._policy: ApproximateTimePolicy | None = None
        self._clock = None
        self._names: tuple[str, ...] = ()
        self.input_connections: list[tuple[Any, int]] = []
        self.connectInput(fs)

    def connectInput(self, fs: Sequence) -> None:  # noqa: N802
        """(Re)connect the inputs; forgets queued messages."""
        fs = list(fs)
        if not fs:
            raise ValueError("ApproximateTimeSynchronizer needs at least one input filter")
        with self._lock:
            for f, conn in self.input_connections:
                f.callbacks.pop(conn, None)
            # Stream names for the policy's stats: the topics where they are distinct.
            topics = [_input_name(f, i) for i, f in enumerate(fs)]
            names = topics if len(set(topics)) == len(topics) else [f"{i}:{t}" for i, t in enumerate(topics)]
            self._names = tuple(names)
            self._policy = ApproximateTimePolicy(
                names, self.slop, self.queue_size, jump_threshold=self._jump_threshold
            )
            node = getattr(fs[0], "node", None)
            self._clock = node.get_clock() if node is not None and hasattr(node, "get_clock") else None
            self.input_connections = [(f, f.registerCallback(self.add, i)) for i, f in enumerate(fs)]

    @property
    def stream_names(self) -> tuple[str, ...]:
        """Names of the inputs in ``stats`` (topics, or "index:topic" where topics repeat)."""
        return self._names

    @property
    def stats(self):
        """``lt_core.sync.SyncStats`` of the matching (extension)."""
        with self._lock:
            return self._policy.stats

    def reset(self) -> None:
        """Forget queued messages and watermarks (e.g. after a bag loop or clock reset)."""
        with self._lock:
            self._policy.reset()

    def _stamp(self, msg) -> int:
        header = getattr(msg, "header", None)
        if header is not None:
            return stamp_ns(header.stamp.sec, header.stamp.nanosec)
        if not self.allow_headerless:
            raise TypeError(
                f"{type(msg).__name__} message has no header: pass allow_headerless=True to stamp it "
                "with its arrival time"
            )
        if self._clock is not None:
            return self._clock.now().nanoseconds
        return time.time_ns()

    def add(self, msg, my_queue_index: int, *_ignored) -> None:
        """Input callback: offer ``msg`` from input number ``my_queue_index``."""
        t = self._stamp(msg)
        with self._lock:
            for matched in self._policy.add(self._names[my_queue_index], t, msg):
                self.signalMessage(*(matched.items[n] for n in self._names))


class TimeSynchronizer(ApproximateTimeSynchronizer):
    """Emits one message per input with identical header stamps."""

    def __init__(self, fs: Sequence, queue_size: int) -> None:
        # Stamps are integer nanoseconds: a spread below 1 ns is a spread of 0.
        super().__init__(fs, queue_size, slop=_ONE_NS)


def _input_name(f, index: int) -> str:
    get_topic = getattr(f, "getTopic", None)
    if callable(get_topic):
        try:
            topic = get_topic()
        except (AttributeError, RuntimeError):  # a closed subscription or a filter that has none
            topic = None
        if isinstance(topic, str) and topic:
            return topic
    return f"input{index}"
