"""Shared infrastructure of the ROS-side tests (tests/ros).

Environment
    The tests need the project's ROS environment (``source tools/env.sh``; ``make test`` does it).
    Without it importing rclpy or the workspace's messages fails, and this conftest stops the
    run with a message saying so instead of skipping anything.

Isolation (session-scoped, autouse: ``ros_test_env``)
    Every pytest process (each xdist worker, and each concurrent pytest run on the machine)
    claims its own ``ROS_DOMAIN_ID`` in 100..232 through a lock file, so parallel runs never see
    each other's topics. ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps discovery on this
    host, ``ROS_LOG_DIR`` points at a temporary directory and ``FASTRTPS_DEFAULT_PROFILES_FILE``
    defaults to the repository's config/fastdds_profile.xml (large shared-memory segments for
    images). The variables are set in ``os.environ`` before any test calls ``rclpy.init`` and are
    inherited by child processes. ``LT_TEST_ROS_DOMAIN_ID`` forces a domain (debugging).

Fixtures
    ``ros_context``: a fresh, initialised ``rclpy.context.Context`` per test, shut down after.
    ``ros_node``: a node in that context, destroyed after the test.
    ``spawn_ros_process(args, name=..., env=..., cwd=...)``: starts ``python *args`` (the venv's
        interpreter) with the test environment; output goes to a log file (``proc.log_path``,
        ``proc.read_output()``) that is attached to the report of a failing test. At teardown the
        process gets SIGINT (rclpy shuts down cleanly), then SIGTERM, then SIGKILL.
    ``wait_for(predicate, timeout=10.0, spin_node=None)``: spins ``spin_node`` (a Node or an
        Executor; None: just polls) until ``predicate()`` is true. Returns True when it held, False
        on timeout. Timeouts are upper bounds for failure only: assert on the returned value,
        never on elapsed time.

Killed processes may leave ``/dev/shm/fastrtps_*`` segments behind. They cost only /dev/shm
space and do not disturb later tests (each participant opens segments of its own), so no
per-test cleanup is done; ``$VIRTUAL_ENV/bin/fastdds shm clean`` removes them by hand.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import pytest

try:
    import rclpy
    import rclpy.context
    import rclpy.executors
    import rclpy.node

    import lt_msgs.msg  # noqa: F401  (built by colcon: proves the workspace is sourced)
except ImportError as exc:  # pragma: no cover - depends on the shell
    raise ImportError(
        f"the ROS tests need rclpy and the workspace messages ({exc}). Run them from a shell where "
        "`source tools/env.sh` was done (make test does it), after `make setup`."
    ) from exc

REPO_ROOT = Path(__file__).resolve().parents[2]
FASTDDS_PROFILE = REPO_ROOT / "config" / "fastdds_profile.xml"

# ROS 2 allows domain ids 0..232 (higher ones overflow Fast DDS's port range). Domains below 100
# are left to people's interactive use.
DOMAIN_MIN, DOMAIN_MAX = 100, 232
_LOCK_DIR = Path(tempfile.gettempdir()) / "lt_ros_test_domains"


def _worker_index() -> int:
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    digits = "".join(ch for ch in worker if ch.isdigit())
    return int(digits) if digits else 0


def claim_domain_id(start_offset: int = 0) -> tuple[int, object]:
    """A ROS domain id no other process using this function holds, and the open lock file that
    holds it (keep it open for as long as the domain is in use; closing it releases the id)."""
    _LOCK_DIR.mkdir(exist_ok=True)
    count = DOMAIN_MAX - DOMAIN_MIN + 1
    for k in range(count):
        domain = DOMAIN_MIN + (start_offset + k) % count
        lock = open(_LOCK_DIR / f"domain_{domain}.lock", "w")
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        return domain, lock
    raise RuntimeError(
        f"all ROS domain ids {DOMAIN_MIN}..{DOMAIN_MAX} are held by other test processes "
        f"(lock files in {_LOCK_DIR})"
    )


@pytest.fixture(scope="session", autouse=True)
def ros_test_env(tmp_path_factory):
    """Per-process ROS environment (see the module docstring); yields the variables it set."""
    forced = os.environ.get("LT_TEST_ROS_DOMAIN_ID")
    lock = None
    if forced:
        domain = int(forced)
        if not 0 <= domain <= DOMAIN_MAX:
            raise pytest.UsageError(f"LT_TEST_ROS_DOMAIN_ID must be 0..{DOMAIN_MAX}, got {forced}")
    else:
        # Spread the workers' first choices so they rarely contend for the same lock.
        domain, lock = claim_domain_id(start_offset=7 * _worker_index())
    values = {
        "ROS_DOMAIN_ID": str(domain),
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_LOG_DIR": str(tmp_path_factory.mktemp("ros_log")),
        "RCUTILS_COLORIZED_OUTPUT": "0",
    }
    if not os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE"):
        values["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(FASTDDS_PROFILE)
        values["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"  # its reader memory policy (see the file)
    saved = {k: os.environ.get(k) for k in [*values, "ROS_STATIC_PEERS", "ROS_LOCALHOST_ONLY"]}
    # Static peers or the deprecated localhost switch from the user's shell would widen or
    # contradict the discovery range.
    os.environ.pop("ROS_STATIC_PEERS", None)
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.update(values)
    try:
        yield dict(values)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        if lock is not None:
            lock.close()


@pytest.fixture
def ros_context(ros_test_env):
    """An initialised rclpy context of its own, shut down after the test."""
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def ros_node(ros_context, request):
    """A node (unique name) in ``ros_context``."""
    name = (
        "test_"
        + "".join(ch if ch.isalnum() else "_" for ch in request.node.name)[:40]
        + "_"
        + uuid.uuid4().hex[:6]
    )
    node = rclpy.create_node(name, context=ros_context)
    try:
        yield node
    finally:
        node.destroy_node()


def wait_for(predicate, timeout: float = 10.0, spin_node=None, poll: float = 0.02) -> bool:
    """Spin ``spin_node`` (Node or Executor, or None to only poll) until ``predicate()`` is true.

    Returns True as soon as it holds, False if ``timeout`` seconds pass first.
    """
    executor, own = None, False
    if isinstance(spin_node, rclpy.executors.Executor):
        executor = spin_node
    elif isinstance(spin_node, rclpy.node.Node):
        executor, own = rclpy.executors.SingleThreadedExecutor(context=spin_node.context), True
        executor.add_node(spin_node)
    elif spin_node is not None:
        raise TypeError(f"spin_node must be an rclpy Node or Executor, got {type(spin_node).__name__}")
    deadline = time.monotonic() + timeout
    try:
        while True:
            if predicate():
                return True
            if time.monotonic() >= deadline:
                return False
            if executor is None:
                time.sleep(poll)
            else:
                executor.spin_once(timeout_sec=poll)
    finally:
        if own:
            executor.remove_node(spin_node)
            executor.shutdown()


@pytest.fixture(name="wait_for")
def wait_for_fixture():
    """The ``wait_for`` function (see the module docstring)."""
    return wait_for


_CHILD_LOGS = pytest.StashKey[list]()
_OUTPUT_TAIL = 20_000  # characters of a child's output shown in a failure report


@pytest.fixture
def harness_factory(ros_node, wait_for):
    """``make(cameras, **kwargs)``: test_node's camera publisher and output listener (``Harness``)
    on this test's node, closed after the test."""
    from .test_node import Harness  # imports rclpy: only once ros_test_env has set the environment

    made = []

    def make(cameras, **kwargs):
        made.append(Harness(ros_node, cameras, wait_for, **kwargs))
        return made[-1]

    yield make
    for h in made:
        h.close()


def _read_tail(path: Path) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError as exc:
        return f"<cannot read {path}: {exc}>"
    return text if len(text) <= _OUTPUT_TAIL else "...\n" + text[-_OUTPUT_TAIL:]


def _stop(proc: subprocess.Popen) -> None:
    # SIGINT first: rclpy's handler shuts the context down, so the child leaves DDS cleanly.
    for sig, grace in ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            return
        proc.send_signal(sig)
        try:
            proc.wait(timeout=grace)
            return
        except subprocess.TimeoutExpired:
            continue


@pytest.fixture
def spawn_ros_process(request, tmp_path, ros_test_env):
    """Factory: ``spawn_ros_process(args, name=None, env=None, cwd=None) -> Popen`` running
    ``sys.executable *args`` (the venv's python) in the test's ROS environment."""
    procs: list[subprocess.Popen] = []
    logs = request.node.stash.setdefault(_CHILD_LOGS, [])

    def spawn(args, *, name: str | None = None, env: dict | None = None, cwd=None) -> subprocess.Popen:
        args = [str(a) for a in args]
        name = name or Path(args[0]).stem or f"child{len(procs)}"
        log_path = tmp_path / f"{name}_{len(procs)}.log"
        child_env = dict(os.environ)
        child_env["PYTHONUNBUFFERED"] = "1"  # the log shows everything up to a crash or a kill
        child_env.update(env or {})
        with open(log_path, "wb") as log:
            proc = subprocess.Popen(
                [sys.executable, *args],
                stdout=log,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                env=child_env,
                cwd=cwd or REPO_ROOT,
            )
        proc.log_path = log_path
        proc.read_output = lambda: log_path.read_text(errors="replace")
        procs.append(proc)
        logs.append((f"{name} (pid {proc.pid}, {' '.join(args)})", log_path))
        return proc

    try:
        yield spawn
    finally:
        for proc in procs:
            _stop(proc)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.failed:
        for title, path in item.stash.get(_CHILD_LOGS, []):
            report.sections.append((f"output of child process {title}", _read_tail(path)))
