"""The shipped tuned designs (config/dmpc_tuned.yaml, config/compensator_tuned.yaml): they
load as the loop's params files, name the command that made them (the one docs/tuning.md
gives), and meet the requirements they were tuned for on the nominal point, the box's
corners and a few Monte Carlo points of the same set (the whole set: docs/tuning_report.md)."""

from __future__ import annotations

import argparse
import shlex
from pathlib import Path

import pytest
import yaml
from checkout import ROOT

from dmpc_pitch.config.build import scenario_from_configs
from dmpc_pitch.config.kinds import CONTROLLER_NODE
from dmpc_pitch.config.loading import loop_configs
from dmpc_pitch.tune import cli as tune_cli
from dmpc_pitch.tune.requirements import RequirementParams
from dmpc_pitch.tune.search import SearchParams, base_params, evaluate_design, make_problem
from dmpc_pitch.tune.uncertainty import UncertaintyParams, sample_set

KINDS = ("dmpc", "compensator")
#: Monte Carlo points checked here (besides the nominal point and the corners)
SAMPLES = 12


def _path(kind: str) -> Path:
    return ROOT / "config" / f"{kind}_tuned.yaml"


def _head(kind: str) -> list[str]:
    return [line[2:] for line in _path(kind).read_text().splitlines() if line.startswith("# ")]


def _command(kind: str) -> str:
    first = _head(kind)[0]
    return first.split("`")[1]


def _tuning_args(command: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    tune_cli.add_arguments(parser)
    words = shlex.split(command)
    assert words[:2] == ["dmpc-pitch", "tune"]
    return parser.parse_args(words[2:])


@pytest.mark.parametrize("kind", KINDS)
def test_shipped_file_is_a_loop_params_file(kind):
    doc = yaml.safe_load(_path(kind).read_text())
    assert all(set(body) == {"ros__parameters"} for body in doc.values())
    assert CONTROLLER_NODE[kind] in doc and "plant" in doc
    files = tune_cli.loop_files([str(_path(kind))], kind)
    sc = scenario_from_configs(loop_configs(files, kind), CONTROLLER_NODE[kind])
    assert sc.loop.controller == kind
    sc.law()                                        # the design builds


def test_shipped_files_name_the_command_that_docs_give():
    commands = {_command(k) for k in KINDS}
    assert len(commands) == 1                       # one run made both
    command = commands.pop()
    assert "--out config" in command
    assert command in (ROOT / "docs" / "tuning.md").read_text()
    assert command in (ROOT / "docs" / "tuning_report.md").read_text()


def test_simulate_takes_the_shipped_file(capsys):
    from dmpc_pitch import cli

    assert cli.main(["simulate", "--config", str(_path("dmpc"))]) == 0
    out = capsys.readouterr().out
    assert out.startswith("dmpc, linear body")


@pytest.mark.parametrize("kind", KINDS)
def test_shipped_design_meets_its_requirements_on_corners_and_samples(kind):
    args = _tuning_args(_command(kind))
    unc = tune_cli.params_of(args, UncertaintyParams)
    req = tune_cli.params_of(args, RequirementParams)
    sp = tune_cli.params_of(args, SearchParams)
    files = tune_cli.loop_files([str(_path(kind))], kind)
    base = tune_cli.base_scenario(files, kind)
    s = sample_set(unc, samples=SAMPLES)
    problem = make_problem(base, kind, s, base.reference.duration_s, req, sp.chunk_runs)
    e = evaluate_design(problem, base_params(base, kind), stage="verify")
    claims_met = "Meets the requirements" in _head(kind)[1]
    assert e.feasible == claims_met, e.violations
    if claims_met:
        assert e.summary.settled == e.summary.runs == len(s)
