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
