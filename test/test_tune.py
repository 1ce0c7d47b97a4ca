"""dmpc-pitch tune: the uncertainty set, requirements, fast margins, the search, the CLI
(outputs, bad input in one line, Ctrl-C)."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from checkout import ROOT

from dmpc_pitch.analysis.margins import fast_margins, margins, scenario_loop
from dmpc_pitch.config.scenario import Scenario
from dmpc_pitch.core.params import ActuatorParams, DMPCParams, ParameterError, RocketParams, TimingParams
from dmpc_pitch.tune import cli as tune_cli
from dmpc_pitch.tune.evaluate import join, make_chunks, run_chunk, summarise
from dmpc_pitch.tune.requirements import INFEASIBLE, RequirementParams, score
from dmpc_pitch.tune.scaleout import InProcess
from dmpc_pitch.tune.search import (
    SearchParams,
    base_params,
    design_scenario,
    make_problem,
    space_of,
    tune_controller,
)
from dmpc_pitch.tune.uncertainty import UncertaintyParams, plant_of, plants, sample_set

BASE = Scenario(timing=TimingParams(physics_rate_hz=400.0))
#: a search small enough for a test (a few seconds): one member per parameter, the search set
#: the nominal point and the corners, the shortest runs the settled check allows
TINY = ["--popsize", "1", "--maxiter", "1", "--search-samples", "0", "--samples", "4", "--rounds", "1",
        "--verify-top", "1", "--search-duration-s", "5.5"]


# --------------------------------------------------------------------------------------
# The uncertainty set
# --------------------------------------------------------------------------------------
def test_sample_set_has_nominal_corners_and_reproducible_draws():
    u = UncertaintyParams(samples=50, extra_delay_s=(0.0, 0.01))
    s = sample_set(u)
    assert len(s) == 1 + 2 ** 3 + 50
    assert list(s.kind[:1]) == ["nominal"] and np.sum(s.kind == "corner") == 8
    assert s.point(0)["CLalpha_factor"] == 1.0 and s.point(0)["extra_delay_s"] == 0.0
    corners = s.take(np.flatnonzero(s.kind == "corner"))
    assert set(corners.values["CLalpha_factor"]) == {0.6, 1.4}
    assert set(corners.values["extra_delay_s"]) == {0.0, 0.01}
    again = sample_set(u)
    for k in s.values:
        np.testing.assert_array_equal(s.values[k], again.values[k])
    mc = s.values["CLdelta_factor"][s.kind == "mc"]
    assert np.all((mc >= 0.6) & (mc <= 1.4)) and np.unique(mc).size == 50


def test_default_box_draws_are_those_of_the_reproduction():
    """docs/paper_reproduction.md section 6: rng.uniform(0.6, 1.4, n) for CLalpha, then CLdelta."""
    s = sample_set(UncertaintyParams(samples=100), corners=False)
    rng = np.random.default_rng(20050704)
    np.testing.assert_array_equal(s.values["CLalpha_factor"][1:], rng.uniform(0.6, 1.4, 100))
    np.testing.assert_array_equal(s.values["CLdelta_factor"][1:], rng.uniform(0.6, 1.4, 100))


def test_plant_of_a_point():
    pt = dict(CLalpha_factor=0.7, CLdelta_factor=1.2, rho_factor=0.5, u_factor=1.1, extra_delay_s=0.0061,
              actuator_bandwidth_factor=2.0)
    rocket, act = plant_of(pt, RocketParams(CLalpha_factor=1.1), ActuatorParams(), 0.0025)
    assert rocket.CLalpha_factor == pytest.approx(0.77) and rocket.CLdelta_factor == pytest.approx(1.2)
    assert rocket.rho_kg_m3 == pytest.approx(0.6125) and rocket.u_m_s == pytest.approx(82.5)
    assert act.delay_s == pytest.approx(0.02)             # 15 ms + 6.1 ms rounded to a 2.5 ms step
    assert act.omega_rad_s == pytest.approx(2 * ActuatorParams().omega_rad_s)
    assert act.tau_lag_s == pytest.approx(ActuatorParams().tau_lag_s / 2)


@pytest.mark.parametrize("kwargs, match", [
    (dict(CLalpha_factor=(1.4, 0.6)), r"CLalpha_factor = \[1.4, 0.6\]: expected \[low, high\]"),
    (dict(rho_factor=(0.0, 1.0)), "rho_factor"),
    (dict(samples=-1), "samples"),
])
def test_bad_uncertainty_is_one_line(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        UncertaintyParams(**kwargs)


def test_a_point_outside_a_parameter_range_is_named():
    s = sample_set(UncertaintyParams(rho_factor=(1.0, 2.0), samples=0))
    with pytest.raises(ParameterError, match=r"point \d \(corner\).*rho_kg_m3 = 2.45"):
        plants(s, RocketParams(), ActuatorParams(), 0.0025)


# --------------------------------------------------------------------------------------
# Margins, requirements, score
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind, Tr, Tf, a, d", [
    ("dmpc", 7.0, 0.0, 1.0, 1.0), ("dmpc", 0.5, 0.3, 0.6, 1.4), ("dmpc", 0.2, 0.0, 1.4, 0.6),
    ("compensator", 7.0, 0.0, 1.0, 1.0), ("compensator", 7.0, 0.0, 0.6, 1.4),
    ("compensator", 7.0, 0.0, 1.4, 0.6),
])
def test_fast_margins_equal_python_control_margins(kind, Tr, Tf, a, d):
    sc = Scenario(dmpc=DMPCParams(Tr_s=Tr, model_error_filter_s=Tf))
    L = scenario_loop(sc, kind, a, d)
    slow, fast = margins(L), fast_margins(L)
    assert slow["closed_loop_stable"] == fast["closed_loop_stable"]
    for k in ("gain_margin", "lower_gain_margin", "phase_margin_deg", "delay_margin_s",
              "w_gain_crossover_rad_s", "stability_margin"):
        x, y = slow[k], fast[k]
        if isinstance(x, float) and not math.isfinite(x):
            assert x == y or (math.isnan(x) and math.isnan(y)), k
        else:
            assert y == pytest.approx(x, rel=2e-3, abs=1e-9), k


def test_requirements_refuse_a_gain_margin_at_the_stability_limit():
    with pytest.raises(ParameterError, match="min_gain_margin = 1.0: expected 0 .* or a factor above 1"):
        RequirementParams(min_gain_margin=1.0)


def _summary(**changes):
    table = dict(settling_time_s=np.array([2.0, 3.0]), rise_time_s=np.array([1.0, 1.0]),
                 overshoot_pct=np.array([1.0, 4.0]), total_variation_rad=np.array([0.1, 0.2]),
                 time_at_limit_s=np.array([0.0, 0.1]), oscillation_energy=np.array([1e-6, 2e-6]),
                 settled=np.array([1.0, 1.0]), radius=np.array([0.99, 0.995]),
                 gain_factor=np.array([3.0, np.nan]), phase_margin_deg=np.array([50.0, np.nan]),
                 delay_margin_s=np.array([0.1, np.nan]), stability_margin=np.array([0.6, np.nan]),
                 stable=np.array([1.0, np.nan]))
    table.update(changes)
    return summarise(table, 15.0)


def test_score_is_the_objective_when_feasible_and_penalised_otherwise():
    req = RequirementParams()
    s = _summary()
    assert s.worst_settling_s == 3.0 and s.min_gain_margin == 3.0 and s.margin_points == 1
    val, ok, v = score(s, req)
    assert ok and val == 3.0 and not any(v.values())
    val, ok, v = score(_summary(overshoot_pct=np.array([1.0, 20.0])), req)
    assert not ok and v["overshoot"] == pytest.approx(1.0) and val > INFEASIBLE
    s2 = _summary(settled=np.array([1.0, 0.0]))
    val2, ok2, v2 = score(s2, req)
    assert not ok2 and v2["settled"] == 0.5 and math.isinf(s2.worst_settling_s)
    assert score(s2, req.replace(all_settled=False))[1]              # not required: feasible
    assert score(_summary(), req.replace(objective="worst_overshoot_pct"))[0] == 4.0


# --------------------------------------------------------------------------------------
# Design spaces and evaluation
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["dmpc", "compensator"])
def test_space_round_trip_and_the_files_design(kind):
    space = space_of(kind, SearchParams(), BASE.Ts_s, BASE)
    p0 = base_params(BASE, kind)
    x0 = space.vector(p0)
    p1 = space.params(x0)
    for k, v in p0.items():
        assert p1[k] == pytest.approx(v, rel=1e-5), k
    sc = design_scenario(BASE, kind, p1)
    assert sc.loop.controller == kind and sc.law() is not None


def test_dmpc_space_turns_the_filter_off_below_Ts():
    space = space_of("dmpc", SearchParams(), BASE.Ts_s)
    lo, hi = np.array(space.bounds).T
    assert space.params(lo)["model_error_filter_s"] == 0.0
    assert space.params(hi)["model_error_filter_s"] == pytest.approx(5.0)


def test_dmpc_space_turns_the_estimator_off_below_its_range_and_on_within_it():
    space = space_of("dmpc", SearchParams(), BASE.Ts_s)
    lo, hi = np.array(space.bounds).T
    off, on = space.params(lo), space.params(hi)
    assert off["estimator_omega_rad_s"] == 0.0
    assert on["estimator_omega_rad_s"] == pytest.approx(30.0) and on["estimator_zeta"] == pytest.approx(1.5)
    assert design_scenario(BASE, "dmpc", dict(base_params(BASE, "dmpc"), **off)).dmpc.estimator == "none"
    sc = design_scenario(BASE, "dmpc", dict(base_params(BASE, "dmpc"), estimator_omega_rad_s=3.0,
                                            estimator_zeta=0.8))
    assert (sc.dmpc.estimator, sc.dmpc.estimator_omega_rad_s, sc.dmpc.estimator_zeta) == ("poles", 3.0, 0.8)
    assert sc.law().design.estimator is not None
    # a vector round trip keeps the estimator's values
    p = space.params(space.vector(dict(base_params(BASE, "dmpc"), estimator_omega_rad_s=3.0,
                                       estimator_zeta=0.8)))
    assert p["estimator_omega_rad_s"] == pytest.approx(3.0) and p["estimator_zeta"] == pytest.approx(0.8)


def test_chunks_split_the_same_runs_whatever_their_size():
    s = sample_set(UncertaintyParams(samples=5))
    rockets, acts = plants(s, BASE.rocket, BASE.actuator, BASE.timing.dt_s)
    sc = design_scenario(BASE, "compensator", base_params(BASE, "compensator"))
    mask = np.isin(s.kind, ("nominal", "corner"))
    one = join([run_chunk(sc, c, 6.0) for c in make_chunks(rockets, acts, mask, 100)])
    many = join([run_chunk(sc, c, 6.0) for c in make_chunks(rockets, acts, mask, 3)])
    for k in one:
        np.testing.assert_allclose(one[k], many[k], rtol=1e-9, equal_nan=True)
    assert np.sum(np.isfinite(one["stable"])) == 5                  # margins on nominal + corners


def test_short_search_improves_on_the_paper_compensator():
    """The paper's gains are in the first generation: the search can only do as well or better."""
    unc = UncertaintyParams(samples=4)
    sp = SearchParams(popsize=2, maxiter=2, search_samples=0, rounds=1, verify_top=1, search_duration_s=6.0)
    h = tune_controller(InProcess(), BASE, "compensator", unc, RequirementParams(), sp, 8.0, lambda s: None)
    assert len(h.evaluations) == 2 * 4 * 3                          # population x (1 + generations)
    paper = [e for e in h.evaluations if e.params == space_of("compensator", sp, BASE.Ts_s).params(
        space_of("compensator", sp, BASE.Ts_s).vector(base_params(BASE, "compensator")))]
    assert paper and min(e.score for e in h.evaluations) <= paper[0].score
    assert h.chosen is not None and h.verified and h.chosen.summary.runs == 1 + 4 + 4


def test_the_problem_marks_margin_points():
    s = sample_set(UncertaintyParams(samples=3))
    p = make_problem(BASE, "dmpc", s, 5.0, RequirementParams(), 4)
    assert [len(c.rockets) for c in p.chunks] == [4, 4]
    assert sum(sum(c.margins) for c in p.chunks) == 5
    p_all = make_problem(BASE, "dmpc", s, 5.0, RequirementParams(margins_on="all"), 4)
    assert sum(sum(c.margins) for c in p_all.chunks) == 8


# --------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------
def _run_cli(argv, capsys):
    from dmpc_pitch import cli

    rc = cli.main(["tune", *argv])
    return rc, capsys.readouterr()


def test_help_lists_every_described_option(capsys):
    with pytest.raises(SystemExit) as exc:
        _run_cli(["--help"], capsys)
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for option in ("--max-overshoot-pct", "--CLalpha-factor", "--model-error-filter-s", "--popsize"):
        assert option in text
    assert "inf) %" in text        # a unit of % is printed, not taken as a format


def test_tune_writes_params_files_the_loop_takes_and_a_report(tmp_path, capsys):
    from dmpc_pitch.config.build import scenario_from_configs
    from dmpc_pitch.config.loading import loop_configs

    rc, out = _run_cli(["--in-process", "--out", str(tmp_path), *TINY,
                        "--compare", "dmpc_tuned_no_estimator.yaml"],
                       capsys)
    assert rc in (0, 1), out.err
    assert "generation 1/1" in out.out and "verified on 9 runs" in out.out
    data = __import__("json").loads((tmp_path / "tuning.json").read_text())
    # the --compare design: its own parameters, on the whole set, in the JSON and the report
    compared = data["results"]["dmpc"]["compared"]["dmpc_tuned_no_estimator.yaml"]
    assert compared["params"]["H"] == 12 and compared["params"]["estimator_omega_rad_s"] == 0.0
    assert compared["summary"]["runs"] == 9 and data["results"]["compensator"]["compared"] == {}
    for kind, node in (("dmpc", "controller"), ("compensator", "compensator")):
        path = tmp_path / f"{kind}_tuned.yaml"
        doc = yaml.safe_load(path.read_text())
        assert all("ros__parameters" in body for body in doc.values()) and node in doc
        chosen = data["results"][kind]["chosen"]["params"]
        files = tune_cli.loop_files([str(path)], kind)
        sc = scenario_from_configs(loop_configs(files, kind), node)
        if kind == "dmpc":
            assert sc.dmpc.Tr_s == chosen["Tr_s"] and sc.dmpc.H == chosen["H"]
            assert sc.dmpc.model_error_filter_s == chosen["model_error_filter_s"]
            assert sc.nominal_design_rocket().CLalpha_factor == chosen["design_CLalpha_factor"]
        else:
            assert sc.compensator.Kp == chosen["Kp"] and sc.compensator.zeta_f == chosen["zeta_f"]
    report = (tmp_path / "tuning.md").read_text()
    for heading in ("## Designs over the whole set", "## Speed against robustness",
                    "## The paper's claims under fair tuning of both", "## How to re-run"):
        assert heading in report
    assert "| dmpc, dmpc_tuned_no_estimator.yaml |" in report
    assert (tmp_path / "figures" / "tuning_pareto.png").stat().st_size > 1000
    assert (tmp_path / "figures" / "tuning_responses.png").stat().st_size > 1000


def _g0_zero_config(tmp_path) -> str:
    """A design model whose step response is zero at t = 40 Ts (a non-minimum-phase zero)."""
    path = tmp_path / "g0.yaml"
    path.write_text("controller:\n  ros__parameters:\n    model.lc_m: 0.006200437864065679\n")
    return str(path)


@pytest.mark.parametrize("argv, match", [
    (["--CLalpha-factor", "1.4", "0.6"], r"CLalpha_factor = \[1.4, 0.6\]: expected \[low, high\]"),
    (["--min-gain-margin", "0.5"], "min_gain_margin = 0.5"),
    (["--rho-factor", "1.0", "1.8"], r"rho_kg_m3 = 2.2"),
    (["--H", "0", "5"], "SearchParams.H"),
    (["--config", "no_such_file.yaml"], "no_such_file"),
    (["--compare", "corner_a0.6_d0.6.yaml"], "--compare corner_a0.6_d0.6.yaml: expected a params file"),
    (["--controller", "dmpc", "--param-that-is-not"], None),
    (["--scheduler", "notaurl"], r"--scheduler 'notaurl': expected a Dask scheduler address tcp://HOST:PORT"),
    (["--scheduler", "tcp://127.0.0.1"], r"--scheduler 'tcp://127.0.0.1': expected"),
])
def test_bad_input_is_one_line(argv, match, capsys, tmp_path):
    if match is None:
        with pytest.raises(SystemExit):
            _run_cli(argv, capsys)
        return
    rc, out = _run_cli(["--in-process", "--out", str(tmp_path), *argv], capsys)
    assert rc == 2
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dmpc-pitch tune: ")
    assert __import__("re").search(match, lines[0]), lines[0]
    assert not list(tmp_path.iterdir())


def test_non_decomposable_model_and_g0_zero_are_one_line(capsys, tmp_path):
    flat = tmp_path / "flat.yaml"        # lcp = 0: CMalpha = 0, a0 = 0, two poles at s = 0
    flat.write_text("controller:\n  ros__parameters:\n    model.lcp_m: 0.0\n")
    rc, out = _run_cli(["--controller", "dmpc", "--config", str(flat), "--in-process"], capsys)
    assert rc == 2 and len(out.err.strip().splitlines()) == 1
    assert "2 poles at s = 0" in out.err and "eq. (21)" in out.err
    rc, out = _run_cli(["--controller", "dmpc", "--config", _g0_zero_config(tmp_path), "--H", "40", "41",
                        "--in-process"], capsys)
    assert rc == 2 and len(out.err.strip().splitlines()) == 1
    assert "g0 = " in out.err and "is zero" in out.err and "H = 40" in out.err


def test_no_feasible_design_is_reported_and_the_best_written(tmp_path, capsys):
    """A phase margin of 89 deg over the box: no design has it."""
    rc, out = _run_cli(["--in-process", "--controller", "compensator", "--out", str(tmp_path),
                        "--min-phase-margin-deg", "89", *TINY], capsys)
    assert rc == 1
    assert out.err.strip().splitlines()[-1].startswith("dmpc-pitch tune: no design of the compensator")
    head = (tmp_path / "compensator_tuned.yaml").read_text().splitlines()[1]
    assert "DOES NOT meet the requirements" in head


def test_ctrl_c_stops_cleanly_and_writes_what_was_found(tmp_path):
    """SIGINT during the search (after the first generation's line): exit 130, files written."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "dmpc_pitch.tune.cli", "--in-process", "--controller", "dmpc",
           "--out", str(tmp_path), "--popsize", "1", "--maxiter", "50", "--search-samples", "0",
           "--samples", "4", "--search-duration-s", "5.5"]
    err_path = tmp_path / "stderr.txt"
    err_file = open(err_path, "w")     # noqa: SIM115 - a file, not a pipe: it never fills up
    # SIGINT at its default in the child (a test run started in the background ignores it)
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err_file, text=True, env=env, cwd=ROOT,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # noqa: PLW1509
    try:
        lines = []
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
            if "generation 1/50" in line:
                p.send_signal(signal.SIGINT)
                break
        assert any("generation 1/50" in ln for ln in lines), "".join(lines) + err_path.read_text()
        rest, _ = p.communicate(timeout=240)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        err_file.close()
    err = err_path.read_text()
    assert p.returncode == 130, err
    assert "Traceback" not in err
    assert "interrupted" in rest
    assert (tmp_path / "dmpc_tuned.yaml").exists()
    report = (tmp_path / "tuning.md").read_text()
    assert "interrupted (Ctrl-C)" in report
    # interrupted in round 1, before any verification: the figures are the search set's and
    # say so (they were labelled as the whole uncertainty set's), and no "0 round(s)"
    head = (tmp_path / "dmpc_tuned.yaml").read_text()
    assert "runs of the search set only (interrupted before it was verified" in head, head[:600]
    assert "runs of the uncertainty set:" not in head
    assert "dmpc, tuned (search set only: not verified, interrupted)" in report
    assert "evaluated before the interrupt, in round 1" in report and "0 round(s)" not in report


def test_sigint_is_held_until_the_block_ends():
    """Ctrl-C inside ``sigint_held`` (where the Dask pool calls distributed): no
    KeyboardInterrupt inside the block, where it could leave a lock of distributed's held; one
    as the block ends, from the package's own code; none with ``raise_at_end=False``."""
    from dmpc_pitch.tune.scaleout import sigint_held

    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        seen = []
        with pytest.raises(KeyboardInterrupt), sigint_held() as held:
            os.kill(os.getpid(), signal.SIGINT)
            while not held.pending:               # the handler runs in this thread, soon
                time.sleep(0.001)
            seen.append("the block went on")
        assert seen == ["the block went on"]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        with sigint_held(raise_at_end=False) as held:
            os.kill(os.getpid(), signal.SIGINT)
            while not held.pending:
                time.sleep(0.001)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, old)
