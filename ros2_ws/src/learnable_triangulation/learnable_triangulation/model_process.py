"""The model in its own process (node parameter ``model_process``, the default).

In one process the ROS executor (deserialising ~240 messages a second for 4 cameras at 30 Hz,
synchronising them) and the model share one GIL: each of the model's few hundred torch calls per
set must take it back from the executor's Python. Here the node keeps the ROS side
(subscriptions, synchronisation, camera monitoring, publication) and a child process runs
``set_runner.LocalModel`` (decoding thread and worker) with an interpreter of its own; a crash of
the model no longer takes the node down either.

Protocol, over a socket pair (``multiprocessing.connection.Connection``: pickled tuples):
    node -> child  ``("start", settings, preset, filter_settings, counters)`` first (``counters``:
                   the node's processing counters, which a restarted child continues), then ``("job", Job)``
                   (one per ``want``), ``("reset",)``, ``("filter", FilterSettings)``,
                   ``("min_views", n)``, ``("max_rate", hz)``, ``("stop",)``;
    child -> node  ``("ready", PipelineInfo, overridden, tuned)`` or ``("config_error", problems)``, then
                   ``("want",)`` (the decoding thread is due for a set), ``("result", stamp_ns,
                   outcome, had_image, counters)``, ``("failed", stamp_ns, error, counters)``;
                   ``counters`` are the processing counters of ``SetStats`` after that set,
                   ``tuned`` what ``tune_interpreter`` did (for the node's log).
So the node's newest-set-wins slot stays the one hand-over: a set (its compressed or raw
messages, pickled) crosses only when the child asks for it.

The child ignores SIGINT (Ctrl-C reaches the whole process group; the node stops it) and exits
when the node's end of the socket closes, so it never outlives the node. If it dies, the node logs
it, reports it in its diagnostics (``model_process_restarts``, the pipeline status ERROR while it
is down) and starts a new one; sets arriving meanwhile are dropped (newest set wins). The sets it
had been sent and not answered die with it: each is reported as a failed set (``frame_errors``),
so that every set taken ends as a result or a failure, and the counters go on across restarts.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection

from learnable_triangulation.node_state import ConfigError, LatestSlot, NodeSettings
from learnable_triangulation.set_processor import FilterSettings, SetOutcome, SetStats
from learnable_triangulation.set_runner import Job, LocalModel, PipelineInfo, tune_interpreter

# Between a child's death and the next start: doubled after each death or failed start with no
# result in between, up to the maximum, so that a crash loop (a model that cannot start again, a
# set that kills every child) costs little and logs one line per try, ever more rarely.
RESTART_DELAY_S = 1.0
RESTART_DELAY_MAX_S = 30.0
STOP_TIMEOUT_S = 5.0  # for the child to finish its set and exit before it is killed


class ModelProcess:
    """The node's handle on the model process; the same interface as ``set_runner.LocalModel``.

    Args:
        take: ``take(timeout_s)``: the node's next job, or None (runs in this object's feeder
            thread, once per set the child asks for).
        deliver: ``deliver(job_stamp_ns, outcome, had_image)``; failed: ``failed(stamp_ns,
            error)``: both run in this object's receiver thread.
        stats: the node's ``SetStats``; its processing counters are the child's, copied here.
        log: a logger (``error``, ``info``).
    """

    def __init__(
        self,
        settings: NodeSettings,
        preset: str,
        filter_settings: FilterSettings,
        stats: SetStats,
        take: Callable[[float], Job | None],
        deliver: Callable[[int, SetOutcome, list[bool]], None],
        failed: Callable[[int, str], None],
        log,
    ):
        self._settings, self._preset, self.filter_settings = settings, preset, filter_settings
        self._stats, self._take, self._deliver, self._failed, self._log = stats, take, deliver, failed, log
        self._send_lock = threading.Lock()
        self._want = threading.Event()  # the child asked for a set
        self._stop = threading.Event()
        self._conn: Connection | None = None
        self._proc: subprocess.Popen | None = None
        self._threads: list[threading.Thread] = []
        self._failures = 0  # deaths and failed starts since the last result (the restart delay)
        # Stamps of the sets sent to the child and not yet answered (result or failure).
        self._in_flight: dict[int, None] = {}
        self._in_flight_lock = threading.Lock()

    # -- start and restart ------------------------------------------------------------------------
    def build(self) -> tuple[PipelineInfo, list[str]]:
        """Start the child and wait for its model. Raises ConfigError (the child's problems, or
        its exit status if it died before answering)."""
        return self._spawn()

    def start(self) -> None:
        """Start exchanging jobs and results with the child."""
        self._threads = [
            threading.Thread(target=self._receive_loop, name="model_process_receiver", daemon=True),
            threading.Thread(target=self._feed_loop, name="model_process_feeder", daemon=True),
        ]
        for thread in self._threads:
            thread.start()

    def _spawn(self) -> tuple[PipelineInfo, list[str]]:
        ours, theirs = socket.socketpair()
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "learnable_triangulation.model_process", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),),
            )
        finally:
            theirs.close()
        conn = Connection(ours.detach())
        try:
            start = ("start", self._settings, self._preset, self.filter_settings)
            conn.send((*start, self._stats.processing_counters()))
            reply = conn.recv()
        except (EOFError, OSError):
            conn.close()
            code = proc.wait()
            problem = f"the model process exited with status {code} before its model was built"
            raise ConfigError([problem]) from None
        if reply[0] == "config_error":
            conn.close()
            proc.wait()
            raise ConfigError(list(reply[1]))
        with self._send_lock:
            self._conn, self._proc = conn, proc
        self._stats.model_process_pid = proc.pid
        _, info, overridden, tuned = reply
        self._log.info(f"model process (pid {proc.pid}) ready: {tuned}")
        return info, list(overridden)

    def _restart(self, reason: str) -> None:
        """The child died of ``reason``: fail the sets it had, start a new one."""
        self._want.clear()
        with self._send_lock:  # from here on the feeder hands nothing over (_hand_over)
            self._conn.close()
            self._conn = None  # settings sent meanwhile reach the next child with its start
        self._stats.model_process_down = reason
        self._stats.model_process_restarts += 1
        self._fail_in_flight(reason)
        while not self._stop.is_set():
            self._stop.wait(self.restart_delay())
            self._failures += 1
            if self._stop.is_set():
                return
            try:
                self._spawn()
            except ConfigError as exc:
                problems = "; ".join(exc.problems)
                self._log.error(
                    f"model process did not start again: {problems} (next try in {self.restart_delay():g} s)"
                )
                continue
            self._stats.model_process_down = ""
            self._log.info(f"model process started again (pid {self._proc.pid})")
            return

    def restart_delay(self) -> float:
        """Seconds before the next start of a dead child (see RESTART_DELAY_S)."""
        return min(RESTART_DELAY_S * 2.0**self._failures, RESTART_DELAY_MAX_S)

    # -- settings from other threads --------------------------------------------------------------
    def _send(self, message: tuple) -> None:
        with self._send_lock:
            conn = self._conn
            if conn is None:
                return
            try:
                conn.send(message)
            except OSError:
                pass  # the child is gone: the receiver restarts it with the current settings

    def _answered(self, stamp_ns: int, counters: dict) -> None:
        self._stats.set_processing_counters(counters)
        with self._in_flight_lock:
            self._in_flight.pop(stamp_ns, None)

    def _hand_over(self, job: Job) -> None:
        """Send ``job`` to the child, or fail it at once when there is none (it just died)."""
        with self._send_lock:
            if self._conn is not None:
                # Registered under the lock that _restart takes before it collects the sets in
                # flight: a job is either among those or sees no connection here.
                with self._in_flight_lock:
                    self._in_flight[job.stamp_ns] = None
                try:
                    self._conn.send(("job", job))
                except OSError:
                    pass  # the child is gone: the receiver fails this job with the others
                return
        self._failed(job.stamp_ns, f"{self._stats.model_process_down or 'model process down'}: not processed")

    def _fail_in_flight(self, reason: str) -> None:
        """The sets the dead child had and never answered: reported as failed, oldest first."""
        with self._in_flight_lock:
            lost, self._in_flight = list(self._in_flight), {}
        for stamp_ns in lost:
            self._failed(stamp_ns, f"{reason} while processing this set")

    def request_reset(self) -> None:
        self._send(("reset",))

    def set_filter(self, settings: FilterSettings) -> None:
        self.filter_settings = settings
        self._send(("filter", settings))

    def set_min_views(self, n: int) -> None:
        self._settings = dataclasses.replace(self._settings, min_views=n)
        self._send(("min_views", n))

    def set_max_rate(self, hz: float) -> None:
        self._settings = dataclasses.replace(self._settings, max_rate=hz)
        self._send(("max_rate", hz))

    def stop(self) -> None:
        """Ask the child to finish its set and exit; kill it after ``STOP_TIMEOUT_S``."""
        self._stop.set()
        self._send(("stop",))
        for thread in self._threads:  # the receiver ends when the child closes its socket
            if thread.is_alive() and thread is not threading.current_thread():
                thread.join(timeout=STOP_TIMEOUT_S)
        self._send(("stop",))  # to a child started again while the first stop was on its way
        proc = self._proc
        if proc is not None:
            try:
                proc.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        with self._send_lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    # -- the node's threads -----------------------------------------------------------------------
    def _receive_loop(self) -> None:
        while not self._stop.is_set():
            try:
                message = self._conn.recv()
            except (EOFError, OSError):
                if self._stop.is_set():
                    return
                try:
                    code = self._proc.wait(timeout=STOP_TIMEOUT_S)
                except subprocess.TimeoutExpired:  # its socket closed but it hangs
                    self._proc.kill()
                    code = self._proc.wait()
                reason = f"model process (pid {self._proc.pid}) exited with status {code}"
                self._log.error(f"{reason}: starting a new one in {self.restart_delay():g} s")
                self._restart(reason)
                continue
            kind = message[0]
            if kind == "want":
                self._want.set()
            elif kind == "result":
                _, stamp_ns, outcome, had_image, counters = message
                self._failures = 0
                self._answered(stamp_ns, counters)
                self._deliver(stamp_ns, outcome, had_image)
            elif kind == "failed":
                _, stamp_ns, error, counters = message
                self._answered(stamp_ns, counters)
                self._failed(stamp_ns, error)

    def _feed_loop(self) -> None:
        while not self._stop.is_set():
            if not self._want.wait(0.2):
                continue
            job = self._take(0.2)
            if job is None:
                continue
            self._want.clear()
            self._hand_over(job)


# == the child ======================================================================================
def child_main(fd: int) -> int:
    """The model process: builds the model, then serves the node's jobs until told to stop or
    until the node's end of the socket closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    conn = Connection(fd)
    try:
        _, settings, preset, filter_settings, counters = conn.recv()
    except EOFError:
        return 0
    send_lock = threading.Lock()

    def send(message: tuple) -> None:
        with send_lock:
            try:
                conn.send(message)
            except OSError:
                pass  # the node is gone: the receive loop below ends

    jobs, asked = LatestSlot(), threading.Event()

    def take(timeout: float) -> Job | None:
        if not asked.is_set():
            asked.set()
            send(("want",))
        job = jobs.take(timeout)
        if job is not None:
            asked.clear()
        return job

    stats = SetStats()
    stats.set_processing_counters(counters)  # a restarted child's go on from its predecessor's

    def deliver(job: Job, outcome: SetOutcome, had_image: list[bool]) -> None:
        send(("result", job.stamp_ns, outcome, had_image, stats.processing_counters()))

    def failed(job: Job, exc: BaseException) -> None:
        stats.record_error(exc)
        send(("failed", job.stamp_ns, stats.last_error, stats.processing_counters()))

    model = LocalModel(settings, preset, filter_settings, stats, take, deliver, failed)
    try:
        info, overridden = model.build()
    except ConfigError as exc:
        send(("config_error", exc.problems))
        return 2
    tuned = tune_interpreter()
    send(("ready", info, overridden, tuned))
    model.start()
    handlers = {
        "job": lambda job: jobs.put(job),
        "reset": model.request_reset,
        "filter": model.set_filter,
        "min_views": model.set_min_views,
        "max_rate": model.set_max_rate,
    }
    try:
        while True:
            message = conn.recv()
            if message[0] == "stop":
                break
            handlers[message[0]](*message[1:])
    except (EOFError, OSError):
        pass  # the node is gone
    finally:
        jobs.close()
        model.stop()
        conn.close()
    return 0


if __name__ == "__main__":
    sys.exit(child_main(int(sys.argv[1])) if len(sys.argv) == 2 else os.EX_USAGE)
