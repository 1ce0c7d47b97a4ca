"""The quick reproduction runs, writes the report and figures, and its numbers are the core's."""

import re

import numpy as np
import pytest

from dmpc_pitch.cli import main
from dmpc_pitch.core.body_linear import coefficients
from dmpc_pitch.core.laws import design_for_rocket
from dmpc_pitch.core.params import DMPCParams, RocketParams
from dmpc_pitch.repro import readings
from dmpc_pitch.repro.report import f, vec


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    # the physics at 2.5 ms (the package default; the reproduction's own default is 1 ms):
    # what is checked here is the report's make-up and the gains, not the fidelity of the sims
    assert main(["reproduce", "--quick", "--quiet", "--physics-dt", "0.0025", "--out-dir", str(out)]) == 0
    return out, (out / "paper_reproduction.md").read_text(encoding="utf-8")


def _row(md: str, name: str) -> list[str]:
    line = next(ln for ln in md.splitlines() if ln.startswith(f"| {name} |"))
    return [c.strip() for c in line.strip("|").split("|")]


def test_gain_table_equals_the_core(quick):
    _out, md = quick
    d = design_for_rocket(RocketParams(), DMPCParams(), 0.01)
    c = coefficients(RocketParams())
    assert _row(md, "Kd")[1:3] == [f(d.Kd), "-0.9297"]
    assert _row(md, "Kxm1, companion (MATLAB tf2ss)")[1:3] == [vec(d.Kxm1), "[-0.3959, 0.3967]"]
    for name, value in (("a1 [1/s]", c.a1), ("a0 [1/s^2]", c.a0), ("b1 [1/s]", c.b1), ("b0 [1/s^2]", c.b0)):
        assert _row(md, name)[1] == f(value)
    assert _row(md, "Kp")[1] == "-2.2383"


def test_readings_table_matches_an_independent_fit(quick):
    """rho(Kd) for the default reading: Kd is about proportional to 1/rho, so a secant on
    Kd(rho) from two designs gives it; it must agree with the report's brentq fit."""
    _out, md = quick
    row = _row(md, "b1 CLdelta, a1 printed, ar = exp(-Ts/Tr)")
    rho_report = float(row[2])
    rhos = np.array([0.5, 0.7])
    kd = [design_for_rocket(RocketParams(rho_kg_m3=r), DMPCParams(), 0.01).Kd for r in rhos]
    inv = np.interp(1 / readings.PAPER["Kd"], 1 / np.array(kd)[::-1], rhos[::-1])
    assert rho_report == pytest.approx(inv, abs=0.01)
    assert row[1] == f(design_for_rocket(RocketParams(), DMPCParams(), 0.01).Kd)


def test_report_sections_and_figures(quick):
    out, md = quick
    for heading in ("## 1. Model and gains", "## 4. Metrics at the nine corners", "## 5. Loop margins",
                    "## 6. Monte Carlo", "## 8. Tr and H", "## 9. Verdict"):
        assert heading in md
    figs = re.findall(r"\]\((figures/[^)]+\.png)\)", md)
    assert len(figs) >= 9
    for rel in figs:
        p = out / rel
        assert p.exists() and 1000 < p.stat().st_size < 200_000
    # nine corners for each controller in the metrics table
    corner_row = re.compile(r"\| (dmpc|compensator) \| [0-9.]+ / [0-9.]+ \|")
    assert sum(1 for ln in md.splitlines() if corner_row.match(ln)) == 36
    # no unformatted value leaked into the text
    assert re.search(r"\bnan\b", md, re.IGNORECASE) is None
    assert "{" not in md.replace("e^{-s Td}", "").replace("{0.6, 1, 1.4}", "")


def test_bad_argument_is_a_clean_error(capsys):
    assert main(["reproduce", "--samples", "0", "--quiet"]) == 2
    assert "--samples" in capsys.readouterr().err
