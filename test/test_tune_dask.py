"""The scale-out on Dask: a local cluster on 127.0.0.1 (started and stopped here) and an
existing scheduler give the same results as the in-process run, to the bit."""

from __future__ import annotations

import numpy as np
import pytest

from dmpc_pitch.config.scenario import Scenario
from dmpc_pitch.core.params import TimingParams
from dmpc_pitch.tune.requirements import RequirementParams
from dmpc_pitch.tune.scaleout import DaskPool, InProcess
from dmpc_pitch.tune.search import SearchParams, base_params, make_problem, tune_controller, verify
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
    unc = UncertaintyParams(samples=3)
    sp = SearchParams(popsize=2, maxiter=1, search_samples=2, rounds=1, verify_top=1, search_duration_s=7.0)
    req = RequirementParams()
    h1 = tune_controller(InProcess(), BASE, "dmpc", unc, req, sp, 8.0, lambda s: None)
    h2 = tune_controller(pool, BASE, "dmpc", unc, req, sp, 8.0, lambda s: None)
    assert [e.params for e in h1.evaluations] == [e.params for e in h2.evaluations]
    assert [e.score for e in h1.evaluations] == [e.score for e in h2.evaluations]
    assert h1.chosen.params == h2.chosen.params and h1.chosen.summary == h2.chosen.summary


def test_an_existing_scheduler_by_address(capsys, tmp_path):
    """--scheduler tcp://127.0.0.1:PORT: the tool connects, uses it and leaves it running."""
    from distributed import LocalCluster

    from dmpc_pitch import cli

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster:
        rc = cli.main(["tune", "--scheduler", cluster.scheduler_address, "--controller", "compensator",
                       "--out", str(tmp_path), "--popsize", "2", "--maxiter", "1", "--search-samples", "1",
                       "--samples", "2", "--rounds", "1", "--verify-top", "1", "--search-duration-s", "7"])
        out = capsys.readouterr()
        assert rc in (0, 1), out.err
        assert f"pool: Dask scheduler {cluster.scheduler_address}" in out.out
        assert (tmp_path / "compensator_tuned.yaml").exists()
        assert cluster.scheduler.status.name == "running"        # not stopped by the tool
