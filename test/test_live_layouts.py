"""The shipped viewer layouts (layouts/): generated from the topic table and the fin limit,
installed into share/dmpc_pitch/layouts, and every plotted series exists in a recording."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from checkout import ROOT

from dmpc_pitch.analysis import layouts
from dmpc_pitch.analysis.log import read_log, signal
from dmpc_pitch.config.topics import LOOP_TOPICS

SAMPLE = ROOT / "bags" / "sample_dmpc.mcap"


def test_shipped_layouts_are_the_generated_ones():
    for name, text in layouts.files().items():
        assert (ROOT / "layouts" / name).read_text() == text, \
            f"layouts/{name} is stale: python -m dmpc_pitch.analysis.layouts --write"


def test_layouts_are_installed():
    installed = ROOT / "install" / "dmpc_pitch" / "share" / "dmpc_pitch" / "layouts"
    if not installed.is_dir():
        pytest.skip("no colcon install (make install)")
    assert {p.name for p in installed.iterdir()} >= set(layouts.files())


def _series_in_recording(topic: str, fld: str) -> np.ndarray:
    log = read_log(SAMPLE, {topic: (fld,)})
    return signal(log, f"{topic}:{fld}")[1]


def test_foxglove_layout_plots_what_a_recording_has():
    lay = json.loads((ROOT / "layouts" / layouts.FOXGLOVE).read_text())
    cfg = lay["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])
    assert sorted(leaves(lay["layout"])) == sorted(cfg)       # every panel placed, none missing
    values = [p["value"] for k, c in cfg.items() if k.startswith("Plot!") for p in c["paths"]]
    lines = sorted(float(v) for v in values if v.lstrip("-").replace(".", "").isdigit())
    assert lines == [-0.05, 0.05]                              # the fin limits as reference lines
    for v in values:
        if v.lstrip("-")[0].isdigit():
            continue
        topic, _, fld = v.partition(".")
        assert topic in LOOP_TOPICS, v
        x = _series_in_recording(topic, fld)
        assert x.size > 1000 and np.all(np.isfinite(x)), v
    assert cfg["DiagnosticSummary!diagnostics"]["topicToRender"] == "/diagnostics"
    assert "/diagnostics" in {t for t, _ in read_log(SAMPLE, {"/diagnostics": ()}).available.items()}


def test_plotjuggler_layout_curves_are_recorded_series_or_its_limit_functions():
    root = ET.parse(ROOT / "layouts" / layouts.PLOTJUGGLER).getroot()
    snippets = {s.get("name"): s for s in root.iter("snippet")}
    assert {float(s.findtext("function").split()[1]) for s in snippets.values()} == {0.05, -0.05}
    curves = [c.get("name") for c in root.iter("curve")]
    assert len(curves) == 8
    selected = root.find(".//selected_topics").get("value").split(";")
    for name in curves:
        if name in snippets:
            assert snippets[name].findtext("linked_source") in curves
            continue
        topic = next(t for t in LOOP_TOPICS if name.startswith(t + "/"))   # PlotJuggler: /topic/field/sub
        assert topic in selected
        x = _series_in_recording(topic, name[len(topic) + 1:].replace("/", "."))
        assert x.size > 1000, name
