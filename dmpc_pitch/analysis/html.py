"""``dmpc-pitch analyze --html``: the report as one self-contained, interactive HTML page (Bokeh).

    dmpc-pitch analyze bags/sample_dmpc.mcap bags/sample_compensator.mcap \\
        --label dmpc --label compensator --html -o out/report      # + out/report/report.html

The same plots as the PNG report (``report.plot_all``), with zoom, pan and hover: pitch vs
reference, pitch rate, fin command and deflection with the fin limits, on one linked time
axis; the pitch-rate and fin-command spectra on a linked frequency axis; the controller
period and latency histograms; then the metrics tables of report.md (the same text,
``report.markdown``), every recording side by side. BokehJS is inlined (no CDN, works
offline).

Display only is decimated: a signal longer than ``2 * buckets`` points is drawn as the
minimum and the maximum of each of ``buckets`` equal time slices (the envelope, so no peak
is lost; a 1-hour recording at 400 Hz draws 8000 points per signal). The numbers in the
tables are those of ``analyze`` on every sample.
"""

from __future__ import annotations

import html
import re
from pathlib import Path

import numpy as np

from . import metrics

#: time slices per signal on screen (2 points each: min and max)
DISPLAY_BUCKETS = 4000
TOOLS = "xpan,xwheel_zoom,box_zoom,reset,save,hover"


# --------------------------------------------------------------------------------------
# Decimation for display
# --------------------------------------------------------------------------------------
def minmax_decimate(t, x, buckets: int = DISPLAY_BUCKETS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, x)`` reduced to the min and max of each of ``buckets`` equal time slices, in
    time order (each at its own sample time); unchanged if it has at most ``2 * buckets``
    points. Every local extreme of the signal that is a slice's extreme is kept, so the
    drawn envelope is the signal's at the screen's resolution."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    if t.size <= 2 * buckets:
        return t, x
    edges = np.linspace(t[0], t[-1], buckets + 1)
    idx = np.clip(np.searchsorted(t, edges[1:-1], side="left"), 0, t.size)
    starts = np.concatenate([[0], idx])
    ends = np.concatenate([idx, [t.size]])
    keep = ends > starts
    starts, ends = starts[keep], ends[keep]
    # the first sample holding each slice's min and max (reduceat on the slices)
    mins = np.minimum.reduceat(x, starts)
    maxs = np.maximum.reduceat(x, starts)
    seg = np.repeat(np.arange(starts.size), ends - starts)
    pos = np.arange(t.size)
    at_min, at_max = x == mins[seg], x == maxs[seg]
    first_min = _first_index(seg[at_min], pos[at_min], starts.size)
    first_max = _first_index(seg[at_max], pos[at_max], starts.size)
    sel = np.unique(np.concatenate([first_min, first_max, [0, t.size - 1]]))
    return t[sel], x[sel]


def _first_index(seg: np.ndarray, pos: np.ndarray, n: int) -> np.ndarray:
    """For each segment 0..n-1, the first position among ``pos`` (sorted) in that segment."""
    first = np.searchsorted(seg, np.arange(n), side="left")
    return pos[np.clip(first, 0, pos.size - 1)]


def changes_only(t, x) -> tuple[np.ndarray, np.ndarray]:
    """A staircase (the reference) by its change points and its last sample: exact, small."""
    t, x = np.asarray(t, dtype=float), np.asarray(x, dtype=float)
    if t.size < 3:
        return t, x
    keep = np.concatenate([[True], x[1:] != x[:-1]])
    keep[-1] = True
    return t[keep], x[keep]


# --------------------------------------------------------------------------------------
# The page
# --------------------------------------------------------------------------------------
def _figure(title: str, y_label: str, x_label: str = "t [s]", x_range=None, y_type="linear"):
    from bokeh.plotting import figure

    kw = dict(title=title, height=300, sizing_mode="stretch_width", tools=TOOLS,
              active_scroll="xwheel_zoom", x_axis_label=x_label, y_axis_label=y_label, y_axis_type=y_type,
              output_backend="canvas")
    if x_range is not None:
        kw["x_range"] = x_range
    return figure(**kw)


def _finish(f) -> None:
    if f.legend:
        f.legend.click_policy = "hide"
        f.legend.location = "top_right"
        f.legend.label_text_font_size = "9pt"


def _spectrum(arr: dict, key: str):
    if key not in arr or arr[key][0].size <= 16:
        return None
    t, x = arr[key]
    keep = np.concatenate([[True], np.diff(t) > 0])
    return metrics.spectrum(t[keep], x[keep], segment_s=min(20.0, (t[-1] - t[0]) / 2))


TIMING_KEYS = ("command_period_ms", "latency_ms", "imu_interval_ms")
#: what an empty timing histogram means (one value, or none: sim time)
TIMING_EMPTY = ("every period the same (sim time: one command per tick)",
                "sim time: the command is sent at its sample's simulated time (lockstep); "
                "latency is a real-time figure",
                "every interval the same")


def figures(results: list[tuple[dict, dict]], buckets: int = DISPLAY_BUCKETS) -> tuple[list, int]:
    """The Bokeh figures (time plots sharing one x range) and the number of points drawn."""
    from bokeh.models import HoverTool, Span
    from bokeh.palettes import Category10

    colors = Category10[10]
    drawn = 0

    def line(f, t, x, label, color, **kw):
        nonlocal drawn
        t, x = minmax_decimate(t, x, buckets)
        drawn += t.size
        return f.line(t, x, legend_label=label, color=color, line_width=kw.pop("line_width", 1.5), **kw)

    refs = [a["reference"] for _, a in results if "reference" in a]
    pitch = _figure("Pitch vs reference" if refs else "Pitch (no reference in the log)",
                    "pitch [rad] (nose-up +)")
    shared = pitch.x_range
    for i, (num, arr) in enumerate(results):
        c = colors[i % 10]
        if "pitch" in arr:
            line(pitch, *arr["pitch"], f"{num['label']}: pitch", c)
        if "pitch_measured" in arr:
            line(pitch, *arr["pitch_measured"], f"{num['label']}: measured", c, line_dash="dotted",
                 line_width=1)
    if refs:
        t_ref, w = changes_only(*refs[0])
        drawn += t_ref.size
        pitch.step(t_ref, w, mode="after", color="black", legend_label="reference", line_width=1)
    figs = [pitch]

    if any("rate" in a for _, a in results):
        rate = _figure("Pitch rate", "pitch rate [rad/s]", x_range=shared)
        for i, (num, arr) in enumerate(results):
            if "rate" in arr:
                line(rate, *arr["rate"], num["label"], colors[i % 10])
        figs.append(rate)

    if any("command" in a for _, a in results):
        lim = next(num["fin"]["limit_rad"] for num, _a in results if "fin" in num)
        fins = _figure(f"Fin command and deflection (limit +-{lim:g} rad)", "fin [rad]", x_range=shared)
        for i, (num, arr) in enumerate(results):
            c = colors[i % 10]
            if "command" in arr:
                line(fins, *arr["command"], f"{num['label']}: command", c)
            if "deflection" in arr:
                line(fins, *arr["deflection"], f"{num['label']}: deflection", c, line_dash="dashed",
                     line_width=1)
        for s in (1, -1):
            fins.add_layout(Span(location=s * lim, dimension="width", line_color="red", line_dash="dotted"))
        figs.append(fins)
    for f in figs:
        f.select_one(HoverTool).tooltips = [("t", "$x{0.000} s"), ("value", "$y{0.00000}")]

    cut = results[0][0]["options"]["cutoff_hz"]
    spec = []
    for key, title, unit in (("rate", "Pitch-rate spectrum", "(rad/s)^2/Hz"),
                             ("command", "Fin-command spectrum", "rad^2/Hz")):
        f = _figure(f"{title} (oscillation above {cut:g} Hz)", unit, x_label="f [Hz]",
                    x_range=spec[0].x_range if spec else None, y_type="log")
        for i, (num, arr) in enumerate(results):
            s = _spectrum(arr, key)
            if s is not None:
                fr, p = s[0][1:], s[1][1:]
                ok = (p > 0) & (fr <= 10.0)
                drawn += int(np.count_nonzero(ok))
                f.line(fr[ok], p[ok], legend_label=num["label"], color=colors[i % 10])
        f.add_layout(Span(location=cut, dimension="height", line_color="red", line_dash="dotted"))
        f.select_one(HoverTool).tooltips = [("f", "$x{0.000} Hz"), ("PSD", "$y")]
        if not f.renderers:
            from bokeh.models import Label

            why = "no pitch rate in the log" if key == "rate" else "no fin command in the log"
            f.add_layout(Label(x=20, y=60, x_units="screen", y_units="screen", text_font_size="11px",
                               text=why))
        spec.append(f)

    timing = []
    for key, title, x_label in zip(TIMING_KEYS, (
            "Controller period (command send times)", "Sensor stamp to command sent",
            "Telemetry: intervals between Imu stamps"), ("period [ms]", "latency [ms]", "interval [ms]"),
            strict=True):
        f = _figure(title, "count", x_label=x_label, y_type="log")
        for i, (num, arr) in enumerate(results):
            v = arr.get(key)
            if v is None or not np.asarray(v).size or np.ptp(v) == 0:
                continue        # one value (sim time): no histogram, the table says so
            counts, edges = np.histogram(v, bins=60)
            nz = counts > 0
            drawn += int(np.count_nonzero(nz))
            f.quad(left=edges[:-1][nz], right=edges[1:][nz], bottom=0.5, top=counts[nz], alpha=0.6,
                   color=colors[i % 10], legend_label=num["label"])
        f.select_one(HoverTool).tooltips = [("bin", "@left{0.000} - @right{0.000}"), ("count", "@top")]
        timing.append(f)
    for f in [*figs, *spec, *timing]:
        _finish(f)
    for f, why in zip(timing, TIMING_EMPTY, strict=True):
        if not f.renderers:              # nothing to draw: say why, never a one-bin block
            from bokeh.models import Label

            f.add_layout(Label(x=20, y=60, x_units="screen", y_units="screen", text=why,
                               text_font_size="11px"))
            f.yaxis.visible = f.xaxis.visible = False
    timing = [f for f, key in zip(timing, TIMING_KEYS, strict=True)
              if f.renderers or any(key in a for _, a in results)]
    return [*figs, *spec, *timing], drawn, len(figs)


# --------------------------------------------------------------------------------------
# report.md -> HTML (the tables are the markdown report's, so they cannot differ)
# --------------------------------------------------------------------------------------
def _inline(text: str) -> str:
    text = html.escape(text)
    return re.sub(r"`([^`]+)`", r"<code>\1</code>", text)


def markdown_to_html(md: str) -> str:
    """The subset report.md uses: headings, pipe tables, bullet lists, paragraphs."""
    out, lines, i = [], md.splitlines(), 0
    while i < len(lines):
        ln = lines[i]
        if ln.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                cells = [c.strip() for c in lines[i].strip().strip("|").split("|")]
                if not all(set(c) <= set("-: ") for c in cells):
                    rows.append(cells)
                i += 1
            head, *body = rows
            out.append("<table><thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head)
                       + "</tr></thead>")
            out.append("<tbody>" + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>"
                                           for r in body) + "</tbody></table>")
            continue
        if ln.startswith("#"):
            level = len(ln) - len(ln.lstrip("#"))
            out.append(f"<h{level + 1}>{_inline(ln[level:].strip())}</h{level + 1}>")
        elif ln.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{_inline(lines[i][2:])}</li>")
                i += 1
            out.append("<ul>" + "".join(items) + "</ul>")
            continue
        elif ln.strip() and not ln.startswith("!["):
            out.append(f"<p>{_inline(ln)}</p>")
        i += 1
    return "\n".join(out)


STYLE = """<style>
.dmpc-report { font: 13px/1.4 system-ui, sans-serif; max-width: 1400px; }
.dmpc-report table { border-collapse: collapse; margin: 4px 0 12px; }
.dmpc-report th, .dmpc-report td { border: 1px solid #ccc; padding: 2px 8px; text-align: left; }
.dmpc-report th { background: #f0f0f0; }
.dmpc-report code { font-size: 12px; }
</style>"""


def write_html(results: list[tuple[dict, dict]], path: Path | str, markdown_text: str,
               buckets: int = DISPLAY_BUCKETS) -> dict:
    """Write the page; ``{"path", "bytes", "points"}`` (points drawn, after decimation)."""
    from bokeh.embed import file_html
    from bokeh.layouts import column, gridplot
    from bokeh.models import Div
    from bokeh.resources import INLINE

    figs, drawn, n_time = figures(results, buckets)
    labels = " vs ".join(r[0]["label"] for r in results)
    head = Div(text=f"{STYLE}<div class='dmpc-report'><h1>Flight-log analysis: {html.escape(labels)}</h1>"
               "<p>Zoom: mouse wheel (time axis), box zoom, pan; the time plots share one axis, the "
               "spectra another; click a legend entry to hide a line. Long signals are drawn as the "
               f"min/max envelope of {buckets} time slices; the tables use every sample.</p></div>",
               sizing_mode="stretch_width")
    body = "\n".join(ln for ln in markdown_text.splitlines() if not ln.startswith("# "))   # title: above
    tables = Div(text=f"{STYLE}<div class='dmpc-report'>{markdown_to_html(body)}</div>",
                 sizing_mode="stretch_width")
    page = column(head, *figs[:n_time],
                  gridplot([figs[n_time:n_time + 2], figs[n_time + 2:]] if figs[n_time + 2:] else
                           [figs[n_time:n_time + 2]], sizing_mode="stretch_width"),
                  tables, sizing_mode="stretch_width")
    text = file_html(page, INLINE, title=f"dmpc_pitch: {labels}")
    path = Path(path)
    path.write_text(text, encoding="utf-8")
    return dict(path=str(path), bytes=path.stat().st_size, points=drawn)
