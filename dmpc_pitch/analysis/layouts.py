"""Viewer layouts for the loop: Foxglove (``layouts/dmpc_pitch.foxglove.json``) and PlotJuggler
(``layouts/dmpc_pitch.plotjuggler.xml``), the same plots for the live loop and for recordings.

    python -m dmpc_pitch.analysis.layouts --write      # regenerate the files in layouts/

The plots: pitch vs reference, fin command vs deflection with the fin limits, pitch rate;
Foxglove also gets the diagnostics summary and the parameter panel (live). Topic names
come from ``config.topics``, the limit from ``ActuatorParams.limit_rad``, so a change of
either shows in ``test_live_layouts.py`` until the files are written again.

Time axis: receive time in both viewers, which is the simulated time in a sim-time
recording and on the live node in sim time (docs/recording.md), the system time otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from xml.sax.saxutils import quoteattr

from ..config.paths import SOURCE_ROOT
from ..config.topics import TOPICS
from ..core.params import ActuatorParams

LAYOUT_DIR = SOURCE_ROOT / "layouts"
FOXGLOVE = "dmpc_pitch.foxglove.json"
PLOTJUGGLER = "dmpc_pitch.plotjuggler.xml"
COLORS = {"pitch": "#1f77b4", "reference": "#000000", "command": "#d62728", "deflection": "#ff7f0e",
          "limit": "#7f7f7f", "rate": "#2ca02c", "imu": "#9467bd"}


def _t(key: str) -> str:
    return TOPICS[key].absolute


def plots(limit_rad: float | None = None) -> list[dict]:
    """The plots: title, y label, curves (topic, field, label, color), reference lines."""
    lim = ActuatorParams().limit_rad if limit_rad is None else limit_rad
    return [
        dict(id="pitch", title="Pitch vs reference [rad]", curves=[
            (_t("pitch_true"), "data", "pitch (true)", COLORS["pitch"]),
            (_t("reference"), "data", "reference", COLORS["reference"])], lines=[]),
        dict(id="fins", title=f"Fin command vs deflection [rad] (limit +-{lim:g})", curves=[
            (_t("command"), "data", "command", COLORS["command"]),
            (_t("deflection"), "data", "deflection", COLORS["deflection"])],
            lines=[lim, -lim], y=(-1.2 * lim, 1.2 * lim)),
        dict(id="rate", title="Pitch rate [rad/s] (nose-up positive; Imu: -angular_velocity.y)", curves=[
            (_t("rate_true"), "data", "rate (true)", COLORS["rate"]),
            (_t("imu"), "angular_velocity.y", "Imu angular_velocity.y (REP-103: -Q)", COLORS["imu"])],
            lines=[]),
    ]


# --------------------------------------------------------------------------------------
# Foxglove (the layout file format of "Import layout from file")
# --------------------------------------------------------------------------------------
def foxglove_layout(limit_rad: float | None = None) -> dict:
    config = {}
    for p in plots(limit_rad):
        paths = [dict(value=f"{topic}.{fld}", enabled=True, timestampMethod="receiveTime", label=label,
                      color=color) for topic, fld, label, color in p["curves"]]
        # a path that is a number is a horizontal reference line in Foxglove's Plot panel
        paths += [dict(value=f"{v:g}", enabled=True, timestampMethod="receiveTime",
                       label=f"limit {v:+g}", color=COLORS["limit"]) for v in p["lines"]]
        cfg = dict(title=p["title"], paths=paths, showLegend=True, legendDisplay="floating",
                   showXAxisLabels=True, showYAxisLabels=True, isSynced=True, xAxisVal="timestamp",
                   followingViewWidth=30)
        if "y" in p:
            cfg.update(minYValue=p["y"][0], maxYValue=p["y"][1])
        config[f"Plot!{p['id']}"] = cfg
    diag = _t("diagnostics")
    config["DiagnosticSummary!diagnostics"] = dict(topicToRender=diag, minLevel=0, pinnedIds=[],
                                                   hardwareIdFilter="", sortByLevel=True)
    config["DiagnosticStatusPanel!diagnostics"] = dict(topicToRender=diag, collapsedSections=[])
    config["Parameters!parameters"] = dict(title="Run-time parameters (live)")
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "linkedGlobalVariables": [],
        "playbackConfig": {"speed": 1.0, "messageOrder": "receiveTime"},
        "layout": {
            "direction": "row", "splitPercentage": 66,
            "first": {"direction": "column", "splitPercentage": 33, "first": "Plot!pitch",
                      "second": {"direction": "column", "first": "Plot!fins", "second": "Plot!rate"}},
            "second": {"direction": "column", "splitPercentage": 40, "first": "DiagnosticSummary!diagnostics",
                       "second": {"direction": "column", "first": "DiagnosticStatusPanel!diagnostics",
                                  "second": "Parameters!parameters"}},
        },
    }


# --------------------------------------------------------------------------------------
# PlotJuggler 3 (File > Load layout; data from an MCAP file or the ROS 2 topic subscriber)
# --------------------------------------------------------------------------------------
def plotjuggler_layout(limit_rad: float | None = None) -> str:
    ps = plots(limit_rad)
    topics = sorted({c[0] for p in ps for c in p["curves"]})
    out = ["<?xml version='1.0' encoding='UTF-8'?>", "<root>",
           ' <tabbed_widget name="Main Window" parent="main_window">',
           '  <Tab tab_name="dmpc_pitch loop" containers="1">', "   <Container>",
           f'    <DockSplitter orientation="-" count="{len(ps)}" '
           f'sizes="{";".join(f"{1 / len(ps):.6f}" for _ in ps)}">']
    snippets = []
    for p in ps:
        out += [f"     <DockArea name={quoteattr(p['title'])}>",
                '      <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">']
        if "y" in p:
            lo, hi = p["y"]
            out += [f'       <range left="0" right="1" bottom="{lo:g}" top="{hi:g}"/>',
                    f'       <limitY min="{lo:g}" max="{hi:g}"/>']
        else:
            out += ['       <range left="0" right="1" bottom="-1" top="1"/>', "       <limitY/>"]
        for topic, fld, _label, color in p["curves"]:
            series = topic + "/" + fld.replace(".", "/")        # PlotJuggler's name of a field
            out.append(f'       <curve name={quoteattr(series)} color="{color}"/>')
        for v in p["lines"]:                # a constant series: a custom function of the command
            name = f"fin limit {v:+g}"
            snippets.append((name, f"return {v!r}", p["curves"][0][0] + "/data"))
            out.append(f'       <curve name={quoteattr(name)} color="{COLORS["limit"]}"/>')
        out += ["      </plot>", "     </DockArea>"]
    out += ["    </DockSplitter>", "   </Container>", "  </Tab>", '  <currentTabIndex index="0"/>',
            " </tabbed_widget>", ' <use_relative_time_offset enabled="1"/>', " <Plugins>",
            '  <plugin ID="DataLoad MCAP"/>', '  <plugin ID="ROS2 Topic Subscriber">',
            '   <use_header_stamp value="false"/>',
            f"   <selected_topics value={quoteattr(';'.join(topics))}/>", "  </plugin>", " </Plugins>",
            " <customMathEquations>"]
    for name, body, source in snippets:
        out += [f"  <snippet name={quoteattr(name)}>", "   <global></global>",
                f"   <function>{body}</function>", f"   <linked_source>{source}</linked_source>",
                "  </snippet>"]
    out += [" </customMathEquations>", " <snippets/>", "</root>", ""]
    return "\n".join(out)


def files() -> dict[str, str]:
    """File name in layouts/ -> content."""
    return {FOXGLOVE: json.dumps(foxglove_layout(), indent=1) + "\n", PLOTJUGGLER: plotjuggler_layout()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write the files into layouts/")
    args = parser.parse_args(argv)
    for name, text in files().items():
        if args.write:
            LAYOUT_DIR.mkdir(exist_ok=True)
            (LAYOUT_DIR / name).write_text(text)
            print(f"wrote {LAYOUT_DIR / name}")
        else:
            print(f"--- {name}\n{text}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
