"""analysis.rerun: open-loop re-run of the sample recordings through the core laws (no ROS)."""

import json

import numpy as np
import pytest
from checkout import ROOT
from cli_helpers import run_cli

from dmpc_pitch.analysis.log import LogError
from dmpc_pitch.analysis.rerun import recorded_controller, rerun

SAMPLE = {c: ROOT / "bags" / f"sample_{c}.mcap" for c in ("dmpc", "compensator")}


@pytest.mark.parametrize("c", ["dmpc", "compensator"])
def test_recorded_configuration_reproduces_the_recorded_commands(c):
    assert recorded_controller(SAMPLE[c]) == c
    num, arr = rerun(SAMPLE[c])
    assert num["controller"] == c and num["paired"] == num["samples"] > 3000
    assert num["diff_max_abs_rad"] < 1e-12
    assert num["rerun_fin"]["total_variation_rad"] == pytest.approx(
        num["recorded_fin"]["total_variation_rad"], rel=1e-9)


def test_other_controller_and_parameters_give_other_commands():
    other, arr = rerun(SAMPLE["dmpc"], controller="compensator")
    assert other["diff_max_abs_rad"] > 1e-3
    assert np.all(np.abs(arr["rerun"]) <= 0.05 + 1e-15)            # fin limit of the config
    slow, _ = rerun(SAMPLE["dmpc"], params={"Tr_s": 3.0})
    assert slow["diff_max_abs_rad"] > 1e-4
    with pytest.raises(LogError, match="Tr_s"):
        rerun(SAMPLE["dmpc"], params={"Tr_s": -1.0})


def test_cli_writes_numbers_and_plot(tmp_path):
    done = run_cli("rerun", SAMPLE["compensator"], "--param", "Kp:=-2.0", "-o", tmp_path)
    assert done.returncode == 0, done.stderr
    num = json.loads((tmp_path / "rerun.json").read_text())
    assert num["params"] == {"Kp": -2.0} and num["diff_rms_rad"] > 0
    assert (tmp_path / "rerun.png").read_bytes()[:4] == b"\x89PNG"
    bad = run_cli("rerun", tmp_path / "x.mcap")
    assert bad.returncode == 2 and bad.stderr.startswith("rerun: ") and "Traceback" not in bad.stderr
