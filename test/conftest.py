"""Test set-up: DDS traffic stays on loopback, on a domain of the test run's own."""

import os
import sys
from pathlib import Path

import pytest
from checkout import ROOT

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def _worker_domain() -> None:
    """A parallel test worker (pytest-xdist) holds a domain of its own in 50-149 for its
    lifetime (a lock file; the tests that need more take theirs from ros_helpers.free_domain,
    150-229), so two workers' graphs never see each other. A single session keeps the
    domain it was given (make test: 42) or takes 50 + pid % 100."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ.setdefault("ROS_DOMAIN_ID", str(50 + os.getpid() % 100))
        return
    import fcntl
    import tempfile

    locks = Path(tempfile.gettempdir()) / "dmpc_pitch_domains"
    locks.mkdir(exist_ok=True)
    for d in range(50, 150):
        f = open(locks / f"worker_{d}.lock", "w")  # noqa: SIM115 - held for the worker's life
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.close()
            continue
        _HELD.append(f)
        os.environ["ROS_DOMAIN_ID"] = str(d)
        return
    raise RuntimeError("no free ROS domain in 50-149 for this test worker")


_HELD: list = []
_worker_domain()
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


# --------------------------------------------------------------------------------------
# where the time goes, per file (with --durations: make test, make test-load)
# --------------------------------------------------------------------------------------
_FILE_S: dict[str, float] = {}
_FILE_N: dict[str, int] = {}
_FILE_CPU: dict[str, list[float]] = {}


def _cpu_s() -> tuple[float, float]:
    """CPU seconds (user + system) of this process and of its children that have ended."""
    t = os.times()
    return t.user + t.system, t.children_user + t.children_system


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    item._cpu_mark = _cpu_s()
    yield


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """Each phase's CPU (the test process, its ended children: node processes, CLIs) goes
    with its report, so a parallel run's controller process sums the workers' too."""
    outcome = yield
    now = _cpu_s()
    mark = getattr(item, "_cpu_mark", now)
    item._cpu_mark = now
    outcome.get_result().user_properties.append(("cpu_s", (now[0] - mark[0], now[1] - mark[1])))


def pytest_runtest_logreport(report) -> None:
    """Test time per file: setup, call and teardown of each test (in the controller process
    of a parallel run too: the workers' reports reach it)."""
    path = report.nodeid.split("::", 1)[0]
    _FILE_S[path] = _FILE_S.get(path, 0.0) + float(getattr(report, "duration", 0.0) or 0.0)
    cpu = _FILE_CPU.setdefault(path, [0.0, 0.0])
    for key, value in report.user_properties:
        if key == "cpu_s":
            cpu[0] += value[0]
            cpu[1] += value[1]
    if report.when == "call":
        _FILE_N[path] = _FILE_N.get(path, 0) + 1


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    if config.getoption("durations", None) is None or not _FILE_S:
        return
    total = sum(_FILE_S.values())
    own = sum(c[0] for c in _FILE_CPU.values())
    kids = sum(c[1] for c in _FILE_CPU.values())
    terminalreporter.section(f"test time per file ({total:.0f} s in all; CPU {own:.0f} s in the test "
                             f"processes, {kids:.0f} s in the processes they started)")
    terminalreporter.write_line("  wall s  CPU s  CPU s of its processes")
    for path, s in sorted(_FILE_S.items(), key=lambda kv: -kv[1])[:25]:
        c = _FILE_CPU.get(path, [0.0, 0.0])
        n = _FILE_N.get(path, 0)
        terminalreporter.write_line(f"{s:8.1f} {c[0]:6.1f} {c[1]:6.1f}  {n:4d} tests  {path}")
