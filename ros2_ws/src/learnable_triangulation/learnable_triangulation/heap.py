"""Freed image memory goes back to the system after input that changed shape (glibc only).

Why: the node's caches are bounded by design (one calibration, one undistortion map pair and one
stamp history per configured camera; bounded synchroniser queues; one set in hand-over), yet with
raw ``Image`` input of many sizes glibc's heap kept ~250 MB more after the input returned to normal
(``bench_memory``: main heap 177 -> 384 MB). glibc raises its mmap threshold to the largest
buffer freed so far (up to 32 MB), so later multi-megabyte image buffers come from the heap, where
small long-lived objects allocated between them keep the freed pages from being returned. Fixing
the threshold instead (``MALLOC_MMAP_THRESHOLD_``) moved the growth into the thread arenas and
halved the node's rate (every large buffer paid fresh page faults). ``malloc_trim(0)`` returns
the free pages of every arena, also inside the heap, without changing how memory is allocated; it
costs a walk of the free lists, so it runs at most once per ``min_interval_s``, only while sets
differ from the ones before (other image sizes, a view gone bad), and once more when they have
been steady for ``min_interval_s`` (buffers still queued at the change are freed by then):
steady valid input never pays it.

Where the C library has no ``malloc_trim`` (musl, macOS) the trimmer does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from collections.abc import Callable, Hashable


def _malloc_trim() -> Callable[[], int] | None:
    """glibc's ``malloc_trim(0)``, or None where the C library lacks it."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else ctypes.CDLL(None)
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes, trim.restype = [ctypes.c_size_t], ctypes.c_int
    return lambda: trim(0)


class HeapTrimmer:
    """``note(key)`` once per set with a key of its shape; ``maybe_trim()`` after it. Trims at
    most once per ``min_interval_s`` while keys change, and a last time once the key has not
    changed for ``min_interval_s``. One thread."""

    def __init__(self, min_interval_s: float = 1.0, trim: Callable[[], int] | None = None):
        self.min_interval_s = float(min_interval_s)
        self._trim = trim if trim is not None else _malloc_trim()
        self._last_key: Hashable = None
        self._pending = False
        self._last_change = self._last_trim = -float("inf")
        self.trims = 0  # how often it trimmed
        self.trim_ms = 0.0  # the time those trims took, ms

    @property
    def available(self) -> bool:
        return self._trim is not None

    def note(self, key: Hashable, now: float | None = None) -> None:
        if key != self._last_key:
            self._pending, self._last_key = True, key
            self._last_change = time.monotonic() if now is None else now

    def maybe_trim(self, now: float | None = None) -> bool:
        """Trim if sets changed shape and ``min_interval_s`` has passed since the last trim."""
        now = time.monotonic() if now is None else now
        if not self._pending or self._trim is None or now - self._last_trim < self.min_interval_s:
            return False
        start = time.perf_counter()
        self._trim()
        self.trim_ms += (time.perf_counter() - start) * 1000.0
        self._last_trim, self.trims = now, self.trims + 1
        # Steady since long enough: this was the last trim until the input changes again.
        self._pending = now - self._last_change < self.min_interval_s
        return True
