"""Freed image memory goes back to the system after input that changed shape (glibc only).

Why: varied image sizes leave freed multi-megabyte buffers inside glibc's heaps (glibc raises
its mmap threshold to the largest buffer freed, up to 32 MB, so later image buffers come from the
heap, where small long-lived objects between them keep the freed pages resident). The bigger
plateau was live memory, Fast DDS's reader payloads (fixed in ``config/fastdds_profile.xml``);
after that fix ``bench_memory`` showed the main heap at 185 MB at the end of the varied input and
136 MB once valid input had settled and this trim had run. Fixing the threshold instead
(``MALLOC_MMAP_THRESHOLD_``) only moved memory into mappings and halved the node's rate.
``malloc_trim(0)`` returns the free pages of every arena without changing how memory is
allocated; it costs a walk of the free lists, so it runs at most once per ``min_interval_s``,
only while sets differ from the ones before (other image sizes, a view gone bad), and once more
when they have been steady for ``min_interval_s`` (buffers still queued at the change are freed
by then): steady valid input never pays it.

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
        self._trim()
        self._last_trim, self.trims = now, self.trims + 1
        # Steady since long enough: this was the last trim until the input changes again.
        self._pending = now - self._last_change < self.min_interval_s
        return True
