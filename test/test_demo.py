"""The main job (`make demo` = `dmpc-pitch demo`) end to end, shortened: graph run, recording, report."""

import json
import subprocess
import sys

import pytest
from ros_helpers import free_domain, ros_env


@pytest.mark.ros
def test_demo_records_and_analyses_both_controllers(tmp_path):
    out = tmp_path / "demo"
    with free_domain() as d:
        done = subprocess.run([sys.executable, "-m", "dmpc_pitch.cli", "demo", "--duration", "4",
                               "--out", str(out)], env=ros_env(d, tmp_path), capture_output=True,
                              text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    recs = json.loads((out / "report" / "report.json").read_text())["recordings"]
    assert [r["label"] for r in recs] == ["dmpc", "compensator"]
    for r in recs:
        assert list((out / r["label"]).glob("*.mcap")), r["label"]
        topics = r["recording"]["topics"]
        # the whole 4 s run at 100 Hz is in the file, nothing lost on the loop topics
        assert topics["/fin/command"]["count"] >= 400 and topics["/imu"]["count"] >= 400
        assert r["recording"]["dropped_by_sequence"] == 0
        assert 0.0 < r["fin"]["command"]["max_abs_rad"] <= 0.05
    # the compensator hits the fin limit at the 0.1 rad step, the DMPC (Kd = -0.47) does not
    assert recs[1]["fin"]["command"]["time_at_limit_s"] > 0.5
    assert recs[0]["fin"]["command"]["time_at_limit_s"] == 0.0
    assert (out / "report" / "report.md").read_text().count("|") > 20
    assert list((out / "report").glob("*.png"))


def test_the_demo_says_what_an_incomplete_recording_lacks(tmp_path):
    """A recording whose recorder counted losses is reported, one line per topic; a complete one
    says nothing; an unreadable one says so."""
    import json as _json

    from dmpc_pitch.analysis.log import RECORDER_KEY
    from dmpc_pitch.bag.writer import BagWriter
    from dmpc_pitch.demo import incomplete

    def write(path, topics):
        w = BagWriter(path)
        w.open()
        w.set_custom_data(RECORDER_KEY, _json.dumps(dict(clock="sim", topics=topics)))
        w.close()
        return path

    lossy = write(tmp_path / "lossy.mcap", {"/fin/deflection": dict(dropped=15, before_start=650),
                                            "/imu": dict(dropped=0, before_start=0)})
    assert incomplete(lossy) == "/fin/deflection 15 dropped, 650 sent before it matched"
    assert incomplete(write(tmp_path / "whole.mcap", {"/imu": dict(dropped=0, before_start=0)})) == ""
    (tmp_path / "junk.mcap").write_text("not a recording")
    assert incomplete(tmp_path / "junk.mcap").startswith("unreadable: ")
