"""The scale-out on Dask: a local cluster on 127.0.0.1 (started and stopped here) and an
existing scheduler give the same results as the in-process run, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
from checkout import ROOT

from dmpc_pitch.config.scenario import Scenario
from dmpc_pitch.core.params import TimingParams
from dmpc_pitch.tune.requirements import RequirementParams
from dmpc_pitch.tune.scaleout import LEAN_WORKER_CONFIG, DaskPool, InProcess
from dmpc_pitch.tune.search import SearchParams, base_params, make_problem, space_of, tune_controller, verify
from dmpc_pitch.tune.uncertainty import UncertaintyParams, sample_set

BASE = Scenario(timing=TimingParams(physics_rate_hz=400.0))


@pytest.fixture(scope="module")
def pool():
    p = DaskPool(workers=2)
    yield p
    p.close()
    assert p.cluster is None and p.client.status == "closed"


def test_cluster_is_local_on_loopback(pool):
    info = pool.client.scheduler_info()
    assert pool.client.scheduler.address.startswith("tcp://127.0.0.1:")
    assert len(info["workers"]) == 2 and all(a.startswith("tcp://127.0.0.1:") for a in info["workers"])
    assert all(w["nthreads"] == 1 for w in info["workers"].values())
    assert pool.cluster.scheduler.http_server.address == "127.0.0.1"


def test_embedded_workers_run_lean(pool):
    """The workers got the lean configuration (no statistical profiler on the work's thread)."""
    import dask

    for key, value in LEAN_WORKER_CONFIG.items():
        assert set(pool.client.run(dask.config.get, key).values()) == {value}, key
    assert dask.config.get("distributed.worker.profile.enabled") is True     # this process: untouched


@pytest.mark.parametrize("kind", ["dmpc", "compensator"])
def test_monte_carlo_on_dask_equals_in_process_to_the_bit(pool, kind):
    problem = make_problem(BASE, kind, sample_set(UncertaintyParams(samples=30)), 6.0, RequirementParams(), 8)
    params = dict(base_params(BASE, kind), **({"Tr_s": 0.5} if kind == "dmpc" else {}))
    e1, t1 = verify(InProcess(), problem, params)
    e2, t2 = verify(pool, problem, params)
    assert len(problem.chunks) == 5 and set(t1) == set(t2)
    for k in t1:
        np.testing.assert_array_equal(t1[k], t2[k], err_msg=k)
    assert e1.score == e2.score and e1.summary == e2.summary


def test_search_on_dask_equals_in_process_to_the_bit(pool):
    """Two generations after the first (the deferred update through the pool), the smallest
    population (one per parameter) on the nominal point and the corners, the shortest runs the
    settled check allows: what is compared is the order and the bits, not the design."""
    unc = UncertaintyParams(samples=3)
    sp = SearchParams(popsize=1, maxiter=2, search_samples=0, rounds=1, verify_top=1, search_duration_s=5.5)
    req = RequirementParams()
    h1 = tune_controller(InProcess(), BASE, "dmpc", unc, req, sp, 6.0, lambda s: None)
    h2 = tune_controller(pool, BASE, "dmpc", unc, req, sp, 6.0, lambda s: None)
    assert len(h1.evaluations) == 3 * len(space_of("dmpc", sp, BASE.Ts_s).bounds)
    assert [e.params for e in h1.evaluations] == [e.params for e in h2.evaluations]
    assert [e.score for e in h1.evaluations] == [e.score for e in h2.evaluations]
    assert h1.chosen.params == h2.chosen.params and h1.chosen.summary == h2.chosen.summary


def test_an_existing_scheduler_by_address(pool, capsys, tmp_path):
    """--scheduler tcp://127.0.0.1:PORT: the tool connects, uses it and leaves it running (the
    module's cluster: one cluster start less; it must still serve the tests after this one)."""
    from dmpc_pitch import cli

    cluster = pool.cluster
    rc = cli.main(["tune", "--scheduler", cluster.scheduler_address, "--controller", "compensator",
                   "--out", str(tmp_path), "--popsize", "2", "--maxiter", "1", "--search-samples", "1",
                   "--samples", "2", "--rounds", "1", "--verify-top", "1", "--search-duration-s", "5.5"])
    out = capsys.readouterr()
    assert rc in (0, 1), out.err
    assert f"pool: Dask scheduler {cluster.scheduler_address}" in out.out
    assert (tmp_path / "compensator_tuned.yaml").exists()
    assert cluster.scheduler.status.name == "running"            # not stopped by the tool
    assert len(pool.client.scheduler_info()["workers"]) == 2      # nor its workers
    assert pool.client.submit(sum, [1, 2]).result(timeout=60) == 3


def test_ctrl_c_to_the_process_group_stops_search_and_cluster_cleanly(tmp_path):
    """A terminal's Ctrl-C reaches the tool and its worker processes: the tool writes what it
    found and exits 130, the workers ignore it and are stopped by the tool; no traceback."""
    import os
    import signal
    import subprocess
    import sys
    import time

    import psutil

    cmd = [sys.executable, "-m", "dmpc_pitch.tune.cli", "--controller", "dmpc", "--workers", "2",
           "--out", str(tmp_path), "--popsize", "1", "--maxiter", "50", "--search-samples", "0",
           "--samples", "4", "--search-duration-s", "5.5"]
    err_path = tmp_path / "stderr.txt"
    with open(err_path, "w") as err:
        # SIGINT at its default in the child (a test run started in the background ignores it)
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True, start_new_session=True,
                             cwd=ROOT,
                             env=dict(os.environ, PYTHONUNBUFFERED="1"),
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # noqa: PLW1509
        try:
            children = []
            deadline = time.monotonic() + 300
            for line in p.stdout:
                if not children:
                    children = psutil.Process(p.pid).children(recursive=True)
                if "generation 1/50" in line:
                    children = psutil.Process(p.pid).children(recursive=True)
                    os.killpg(p.pid, signal.SIGINT)
                    break
                assert time.monotonic() < deadline, "no generation line"
            rest, _ = p.communicate(timeout=240)
        finally:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    assert p.returncode == 130, err_path.read_text()
    assert "Traceback" not in err_path.read_text()
    assert "interrupted" in rest and (tmp_path / "dmpc_tuned.yaml").exists()
    assert len(children) >= 2                              # the worker processes existed ...
    gone, alive = psutil.wait_procs(children, timeout=30)
    assert not alive, alive                                # ... and are gone


def test_ctrl_c_at_any_moment_of_a_map_leaves_the_cluster_serving(pool):
    """SIGINT at random moments of 30 maps on the module's cluster: each map returns its
    results or raises KeyboardInterrupt, none hangs (a KeyboardInterrupt raised inside
    distributed's calls could leave one of its locks held and hang the next call), and the
    cluster still serves afterwards."""
    import os
    import random
    import signal
    import threading
    import time

    def _busy_2ms(shared, x):            # local: sent to the workers by value
        import time

        t = time.perf_counter()
        while time.perf_counter() - t < 0.002:
            pass
        return 2 * x

    rng = random.Random(3)
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    outcomes = {"results": 0, "interrupted": 0}
    try:
        for _ in range(30):
            timer = threading.Timer(rng.uniform(0.0, 0.2), os.kill, (os.getpid(), signal.SIGINT))
            try:
                timer.start()
                try:
                    assert pool.map(_busy_2ms, list(range(20))) == [2 * x for x in range(20)]
                    outcomes["results"] += 1
                except KeyboardInterrupt:
                    outcomes["interrupted"] += 1
                timer.join()                 # the signal is sent: let its handler run here
                time.sleep(0.01)
            except KeyboardInterrupt:
                pass                         # it came after the map had returned
    finally:
        signal.signal(signal.SIGINT, old)
    assert outcomes["interrupted"] >= 5, outcomes
    assert pool.map(_busy_2ms, [1, 2, 3]) == [2, 4, 6]
    assert pool.client.submit(sum, [1, 2]).result(timeout=60) == 3
