"""The envelope study (repro/envelope.py, repro/envelope_study.py): ``dmpc-pitch envelope``."""


# --------------------------------------------------------------------------------------
# The comparison verb
# --------------------------------------------------------------------------------------
def test_envelope_verb_writes_the_report_from_its_own_numbers(tmp_path):
    import json

    from dmpc_pitch.cli import main

    assert main(["envelope", "--quick", "-o", str(tmp_path)]) == 0
    md = (tmp_path / "envelope.md").read_text()
    data = json.loads((tmp_path / "figures" / "envelope.json").read_text())
    for name in ("profile", "time", "margins", "box", "air_data_lost"):
        assert (tmp_path / "figures" / f"envelope_{name}.png").stat().st_size > 1000
    assert "`dmpc-pitch envelope --quick` (6 runs of the nonlinear body" in md
    assert main(["envelope", "--quick", "--docs"]) == 2            # a smoke run never writes docs/
    for key in ("dmpc/fixed", "dmpc/scheduled", "compensator/fixed", "compensator/scheduled"):
        r = data["runs"][f"{key}/nominal"]
        assert f"| {key} | {r['rms_mrad']:.2f} |" in md
    lost = data["runs"]["compensator/air-data-lost/nominal"]["schedule_counts"]
    assert lost["fallbacks"] == 1 and lost["rejected_nonfinite"] > 0
    assert main(["envelope", "--quick", "-o", str(tmp_path), "--param", "plant:profile.enabled:=false"]) == 2
