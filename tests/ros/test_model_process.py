"""The model process's accounting (model_process.ModelProcess with a real child process, no DDS).

Every set the node hands to the model side must end as a result or a failure, also when the
model process dies with sets in it; and the processing counters a restarted child reports
must go on from its predecessor's, never back to zero (a monitor computing rates from them would
see the node's history vanish).
"""

from __future__ import annotations

import os
import queue
import signal
import threading
import time

from learnable_triangulation.model_process import ModelProcess
from learnable_triangulation.node_state import NodeSettings
from learnable_triangulation.set_processor import FilterSettings, SetStats
from learnable_triangulation.set_runner import Job
from lt_core.pipeline import ViewStatus

TIMEOUT_S = 120.0  # upper bound for failure only (a child builds its model in a few seconds)
CAMERAS = ("cam0", "cam1")


class _Log:
    def __init__(self):
        self.lines: list[str] = []

    def info(self, text: str) -> None:
        self.lines.append(f"info: {text}")

    def error(self, text: str) -> None:
        self.lines.append(f"error: {text}")


def _job(stamp_ns: int) -> Job:
    # No images: the set still goes through decoding and the model (an invalid skeleton, "no
    # view"), which is all the accounting needs.
    return Job(stamp_ns, (None, None), (None, None), (ViewStatus.MISSING, ViewStatus.MISSING))


class _Harness:
    """A ModelProcess fed from a queue of jobs; its answers in a queue of (kind, stamp_ns, ...)."""

    def __init__(self, before_handing_over=None):
        self.jobs: queue.Queue[Job] = queue.Queue()
        self.answers: queue.Queue[tuple] = queue.Queue()
        self.stats, self.log = SetStats(), _Log()
        self.before_handing_over = before_handing_over  # (job) -> None, in the feeder thread
        settings = NodeSettings(cameras=CAMERAS, model="tiny_alg", num_threads=1)
        self.model = ModelProcess(
            settings, "tiny_alg", FilterSettings(), self.stats, self._take,
            lambda stamp, outcome, had_image: self.answers.put(("result", stamp, outcome)),
            lambda stamp, error: self.answers.put(("failed", stamp, error)),
            self.log,
        )  # fmt: skip

    def _take(self, timeout: float) -> Job | None:
        try:
            job = self.jobs.get(timeout=timeout)
        except queue.Empty:
            return None
        if self.before_handing_over is not None:
            self.before_handing_over(job)
        return job

    def answer(self) -> tuple:
        return self.answers.get(timeout=TIMEOUT_S)

    def __enter__(self):
        self.model.build()
        self.model.start()
        return self

    def __exit__(self, *exc):
        self.model.stop()


def _kill_and_wait(pid: int) -> None:
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + TIMEOUT_S
    while time.monotonic() < deadline:  # dead once a zombie (its parent has not reaped it yet)
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().split(") ", 1)[1].startswith("Z"):
                    return
        except FileNotFoundError:
            return
        time.sleep(0.01)
    raise AssertionError(f"process {pid} did not die")


def test_a_set_in_a_dying_model_process_is_reported_failed_and_counters_go_on():
    doomed = 2_000

    def kill_the_child_first(job: Job) -> None:
        if job.stamp_ns == doomed:  # handed over to a process that is already dead
            _kill_and_wait(harness.stats.model_process_pid)

    harness = _Harness(before_handing_over=kill_the_child_first)
    with harness:
        first_pid = harness.stats.model_process_pid
        harness.jobs.put(_job(1_000))
        kind, stamp, _ = harness.answer()
        assert (kind, stamp) == ("result", 1_000)
        assert harness.stats.sets_processed == 1

        harness.jobs.put(_job(doomed))
        kind, stamp, error = harness.answer()
        assert (kind, stamp) == ("failed", doomed), (kind, stamp, error)
        # "... while processing this set", or "...: not processed" if it was noticed dead first.
        assert error.startswith(f"model process (pid {first_pid}) exited with status -9"), error

        harness.jobs.put(_job(3_000))  # served by the new child, once it is up
        kind, stamp, _ = harness.answer()
        assert (kind, stamp) == ("result", 3_000)
        assert harness.stats.model_process_pid != first_pid
        assert harness.stats.model_process_restarts == 1
        # The new child's counters continue the first one's: 1 + 1, not 1.
        assert harness.stats.sets_processed == 2
    assert harness.answers.empty()
    assert any("exited with status -9: starting a new one" in line for line in harness.log.lines)


def test_every_set_ends_as_one_result_or_failure_across_restarts():
    # Sets in a stream, the child killed twice at random moments: the node's failures (sets that
    # died with a child, or handed over as it died) + the results = the sets handed over.
    harness = _Harness()
    with harness:
        handed_over = 0
        for kill in range(2):
            for k in range(20):
                harness.jobs.put(_job(1_000 * (handed_over + 1)))
                handed_over += 1
                if k == 10:
                    pid = harness.stats.model_process_pid
                    threading.Timer(0.005 * kill, os.kill, (pid, signal.SIGKILL)).start()
                time.sleep(0.01)
            while harness.stats.model_process_restarts < kill + 1 or harness.stats.model_process_down:
                time.sleep(0.05)
        # Every set answered.
        ends: dict[str, int] = {"result": 0, "failed": 0}
        deadline = time.monotonic() + TIMEOUT_S
        while ends["result"] + ends["failed"] < handed_over:
            assert time.monotonic() < deadline, (ends, handed_over)
            try:
                ends[harness.answers.get(timeout=0.1)[0]] += 1
            except queue.Empty:
                pass
        time.sleep(0.5)  # and nothing more
        while not harness.answers.empty():
            ends[harness.answer()[0]] += 1
    assert ends["result"] == harness.stats.sets_processed
    assert ends["result"] + ends["failed"] == handed_over, ends
    # At most what two children held (decoding, decoded, in the model) and one set handed over to
    # each as it died.
    assert ends["failed"] <= 2 * 4


def test_a_model_process_that_cannot_start_again_is_retried_ever_more_rarely(tmp_path):
    from lt_core.models import build_model, save_weights

    weights = tmp_path / "tiny_alg.pth"
    save_weights(build_model("tiny_alg"), weights)
    harness = _Harness()
    harness.model._settings = NodeSettings(
        cameras=CAMERAS, model="tiny_alg", weights=str(weights), num_threads=1
    )
    with harness:
        first_pid = harness.stats.model_process_pid
        hidden = weights.rename(tmp_path / "elsewhere.pth")  # the next child cannot build its model
        _kill_and_wait(first_pid)

        def failed_starts() -> list[str]:
            return [line for line in harness.log.lines if "did not start again" in line]

        deadline = time.monotonic() + TIMEOUT_S
        while len(failed_starts()) < 2:
            assert time.monotonic() < deadline, harness.log.lines
            time.sleep(0.05)
        assert harness.stats.model_process_down.startswith(f"model process (pid {first_pid}) exited")
        hidden.rename(weights)  # back: the third try starts it
        while not any("started again" in line for line in harness.log.lines):
            assert time.monotonic() < deadline, harness.log.lines
            time.sleep(0.05)
        harness.jobs.put(_job(1_000))
        assert harness.answer()[:2] == ("result", 1_000)
        assert harness.stats.model_process_down == "" and harness.stats.model_process_restarts == 1
    lines = harness.log.lines
    assert any(f"pid {first_pid}) exited with status -9: starting a new one in 1 s" in line for line in lines)
    first, second = failed_starts()[:2]
    assert first.startswith("error: model process did not start again: ") and "weights" in first, first
    assert first.endswith("(next try in 2 s)") and second.endswith("(next try in 4 s)"), (first, second)
    assert harness.model.restart_delay() == 1.0  # a result since: the next death waits 1 s again
