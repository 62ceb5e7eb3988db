"""The node's model side: a decoding thread and a worker thread around a ``SetProcessor``.

``SetRunner`` takes jobs (one synchronised set: its image messages, the cameras' calibrations and
the status of each camera without image) from a ``take`` callable, decodes the next one while the
worker runs the model on the current one (``node_state.DecodeSchedule`` takes it just in time,
honouring ``max_rate``), and hands each outcome to ``deliver``. Memory stays bounded: one job
decoding or decoded, one in the model.

It runs inside the node's process (``model_process: false``) or in the model process
(``model_process``), where ``take`` and ``deliver`` go through a socket to the node. No ROS node
here: image messages are only read (``conversions.decode_views``).
"""

from __future__ import annotations

import concurrent.futures
import gc
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from learnable_triangulation.conversions import decode_views
from learnable_triangulation.heap import HeapTrimmer
from learnable_triangulation.node_state import DecodeSchedule, LatestSlot, build_pipeline
from learnable_triangulation.set_processor import FilterSettings, SetOutcome, SetProcessor, SetStats
from lt_core.pipeline import ViewStatus

# The GIL switch interval while the model runs beside other Python threads (CPython's default
# 5 ms). Each of the model's few hundred torch calls gives the GIL up and must take it back; a
# thread running Python meanwhile (the ROS executor, the decoding thread, the model process's
# receiver) keeps it up to the interval each time.
SWITCH_INTERVAL_S = 0.0002


def tune_interpreter() -> str:
    """Set the process up for a long-running model: the GIL switch interval above, and every
    object alive now (the model, torch, rclpy) moved out of the garbage collector's reach, whose
    full collections otherwise traverse them all, holding the GIL. Call once the model is built.
    Returns what it did, for the log (the objects frozen, what one full collection cost)."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    start = time.perf_counter()
    gc.collect()
    took_ms = 1000.0 * (time.perf_counter() - start)
    gc.freeze()
    return (
        f"{gc.get_freeze_count()} long-lived objects frozen out of the garbage collector (a full "
        f"collection over them took {took_ms:.0f} ms); GIL switch interval {SWITCH_INTERVAL_S * 1e3:g} ms"
    )


@dataclass(frozen=True)
class Job:
    """One synchronised set to process; every tuple is in the node's ``cameras`` order."""

    stamp_ns: int
    msgs: tuple  # the camera's image message (Image or CompressedImage), None where it has none
    cameras: tuple  # its calibration in the model's unit, None where it has no usable one
    absent: tuple[ViewStatus, ...]  # the status of a camera without image (missing or stale)


@dataclass(frozen=True)
class PipelineInfo:
    """What the node reports of the pipeline it runs (its diagnostics, its start-up line)."""

    unit: str
    method: str
    precision: str  # as resolved for the device
    builtin_weights: bool
    threads: int  # torch intra-op threads

    @classmethod
    def of(cls, pipeline) -> PipelineInfo:
        import torch

        config = pipeline.model_config
        threads = torch.get_num_threads()
        return cls(config.unit, config.method, pipeline.precision, config.builtin_weights, threads)


class SetRunner:
    """Decoding and worker threads (see the module docstring).

    Args:
        take: ``take(timeout_s)`` the next job, or None when there is none yet.
        deliver: ``deliver(job, outcome, had_image)`` with ``had_image`` per camera; runs in the
            worker thread.
        failed: ``failed(job, exc)`` for a job whose decoding or processing raised (a bug: bad
            input becomes unusable views); runs in the thread that raised.

    Every job taken ends in exactly one ``deliver`` or ``failed``: the decoding thread takes no
    job while a decoded one waits for the worker (``DecodeSchedule``), so none is replaced.
    """

    def __init__(
        self,
        processor: SetProcessor,
        take: Callable[[float], Job | None],
        deliver: Callable[[Job, SetOutcome, list[bool]], None],
        failed: Callable[[Job, BaseException], None],
        decode_threads: int = 1,
        reduced_decoding: bool = True,
        max_rate: float = 0.0,
    ):
        self.processor = processor
        self._take, self._deliver, self._failed = take, deliver, failed
        self._reduced = reduced_decoding
        self.max_rate = max_rate
        self._decoded, self._stop = LatestSlot(), threading.Event()
        self._schedule = DecodeSchedule()
        self._heap = HeapTrimmer()
        # The views decode one after the other (a 1088x1920 JPEG ~6 ms whole, ~3.5 ms at 1/4:
        # bench_decode) unless a pool runs them side by side.
        self._pool = (
            concurrent.futures.ThreadPoolExecutor(decode_threads, thread_name_prefix="decode")
            if decode_threads > 1
            else None
        )
        self._threads = [
            threading.Thread(target=self._decode_loop, name="triangulation_decoder", daemon=True),
            threading.Thread(target=self._work, name="triangulation_worker", daemon=True),
        ]

    def start(self) -> None:
        for thread in self._threads:
            thread.start()

    def stop(self, timeout: float = 3.0) -> None:
        """Stop both threads; a set in the model finishes (the threads are daemons)."""
        self._stop.set()
        self._decoded.close()
        for thread in self._threads:
            if thread.is_alive():
                thread.join(timeout=timeout)
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)

    def _decode_loop(self) -> None:
        while self._schedule.wait_until_due(self._stop, time.monotonic):
            # Timed from the request: fetching a set is part of its lead time (from the model
            # process, a round trip to the node: the worker waited for it otherwise).
            start = time.monotonic()
            job = self._take(0.2)
            if job is None:
                continue
            try:
                # While tracking, the crops ahead need less than full size (JPEGs decode reduced).
                reductions = self.processor.input_reductions(job.cameras) if self._reduced else None
                views = decode_views(job.msgs, job.cameras, job.absent, self._pool, reductions)
            except Exception as exc:  # never let one set stop the thread
                self._failed(job, exc)
                continue
            self._schedule.decoded(time.monotonic() - start)
            self._decoded.put((job, views))  # into an empty slot: nothing is due while one waits

    def _work(self) -> None:
        last_start = -math.inf
        while not self._stop.is_set():
            interval = 1.0 / self.max_rate if self.max_rate > 0.0 else 0.0
            wait = last_start + interval - time.monotonic()
            if wait > 0.0:
                self._stop.wait(wait)
                continue
            decoded = self._decoded.take(timeout=0.2)
            if decoded is None:
                continue
            last_start = time.monotonic()
            self._schedule.started(last_start, interval)
            job, views = decoded
            try:
                self._process(job, views)
            except Exception as exc:  # never let one set stop the thread
                self._failed(job, exc)
            finally:
                self._schedule.finished(time.monotonic())

    def _process(self, job: Job, views: Sequence) -> None:
        outcome = self.processor.process(job.stamp_ns, views)
        # After input of other sizes or bad views, give the freed image buffers back (heap.py).
        self._heap.note(tuple((v.status, None if v.image is None else v.image.shape) for v in views))
        self._heap.maybe_trim()
        self._deliver(job, outcome, [v.image is not None for v in views])


class LocalModel:
    """The model in this process: ``node_state.build_pipeline``, a ``SetProcessor`` and a
    ``SetRunner``; ``model_process.ModelProcess`` has the same interface (and runs one of these).

    ``build`` raises ConfigError (unreadable pipeline_config, missing or mismatched weights);
    ``start`` starts the threads. The setters may be called from any thread.
    """

    def __init__(
        self,
        settings,
        preset: str,
        filter_settings: FilterSettings,
        stats: SetStats,
        take: Callable[[float], Job | None],
        deliver: Callable[[Job, SetOutcome, list[bool]], None],
        failed: Callable[[Job, BaseException], None],
    ):
        self._settings, self._preset, self._filter, self._stats = settings, preset, filter_settings, stats
        self._callbacks = (take, deliver, failed)
        self.runner: SetRunner | None = None

    def build(self) -> tuple[PipelineInfo, list[str]]:
        s = self._settings
        pipeline, overridden = build_pipeline(s, self._preset)
        processor = SetProcessor(pipeline, self._stats, self._filter)
        self.runner = SetRunner(
            processor, *self._callbacks, s.decode_pool_size, s.reduced_decoding, s.max_rate
        )
        return PipelineInfo.of(pipeline), overridden

    def start(self) -> None:
        self.runner.start()

    @property
    def filter_settings(self) -> FilterSettings:
        return self.runner.processor.filter_settings

    def request_reset(self) -> None:
        self.runner.processor.request_reset()

    def set_filter(self, settings: FilterSettings) -> None:
        self.runner.processor.set_filter(settings)

    def set_min_views(self, n: int) -> None:
        self.runner.processor.pipeline.config.min_views = int(n)

    def set_max_rate(self, hz: float) -> None:
        self.runner.max_rate = float(hz)

    def stop(self) -> None:
        if self.runner is not None:
            self.runner.stop()
