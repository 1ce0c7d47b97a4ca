"""Test set-up: DDS traffic stays on loopback, on a domain of the test run's own."""

import os
import sys
from pathlib import Path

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


def pytest_runtest_logreport(report) -> None:
    """Test time per file: setup, call and teardown of each test (in the controller process
    of a parallel run too: the workers' reports reach it)."""
    path = report.nodeid.split("::", 1)[0]
    _FILE_S[path] = _FILE_S.get(path, 0.0) + float(getattr(report, "duration", 0.0) or 0.0)
    if report.when == "call":
        _FILE_N[path] = _FILE_N.get(path, 0) + 1


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    if config.getoption("durations", None) is None or not _FILE_S:
        return
    total = sum(_FILE_S.values())
    terminalreporter.section(f"test time per file ({total:.0f} s in all)")
    for path, s in sorted(_FILE_S.items(), key=lambda kv: -kv[1])[:25]:
        terminalreporter.write_line(f"{s:8.1f} s {_FILE_N.get(path, 0):4d} tests  {path}")
