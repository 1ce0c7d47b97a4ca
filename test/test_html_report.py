"""``dmpc-pitch analyze --html``: one self-contained interactive page, checked in a real browser.

The display decimation keeps each slice's extremes (checked against a direct computation)
and never touches the numbers; the page has no external resource, and headless Chromium
(Debian's package, ``make browser``) loads it without a JavaScript error and draws every plot
(saturated pixels: the lines and bars, inside each plot's canvas).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from checkout import ROOT

from dmpc_pitch.analysis import html as report_html
from dmpc_pitch.analysis.report import AnalysisOptions, write_report

SAMPLES = [ROOT / "bags" / "sample_dmpc.mcap", ROOT / "bags" / "sample_compensator.mcap"]


@pytest.mark.parametrize("n, buckets", [(100, 50), (10_001, 37), (360_001, 4000)])
def test_minmax_decimation_keeps_every_slice_extreme(n, buckets):
    rng = np.random.default_rng(n)
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    x = np.cumsum(rng.normal(size=n))
    td, xd = report_html.minmax_decimate(t, x, buckets)
    if n <= 2 * buckets:
        assert td.size == n
        return
    assert td.size <= 2 * buckets + 2 and np.all(np.diff(td) > 0)
    assert (td[0], td[-1]) == (t[0], t[-1])
    assert xd.max() == x.max() and xd.min() == x.min()
    edges = np.linspace(t[0], t[-1], buckets + 1)
    kept = set(td.tolist())
    for k in rng.choice(buckets, 25, replace=False):          # slices checked directly
        sel = (t >= edges[k]) & ((t < edges[k + 1]) if k < buckets - 1 else (t <= edges[k + 1]))
        if sel.any():
            assert x[sel].max() in xd[np.isin(td, t[sel])] and x[sel].min() in xd[np.isin(td, t[sel])]
            assert kept & set(t[sel].tolist())


def test_staircase_is_drawn_exactly_by_its_changes():
    t = np.arange(1000) * 0.01
    w = np.where(t < 3.0, 0.0, 0.1) + np.where(t >= 7.0, -0.2, 0.0)
    tc, wc = report_html.changes_only(t, w)
    assert tc.size == 4
    held = wc[np.searchsorted(tc, t, side="right") - 1]
    assert np.array_equal(held, w)


def test_markdown_tables_become_html_tables():
    md = "# T\n\n## Steps\n\n| | a | b |\n|---|---|---|\n| x `y` | 1 | <2> |\n\n- note\n"
    out = report_html.markdown_to_html(md)
    assert out.count("<tr>") == 2 and "<code>y</code>" in out and "&lt;2&gt;" in out
    assert "<li>note</li>" in out


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("html_report")
    opts = [AnalysisOptions(label="dmpc"), AnalysisOptions(label="compensator")]
    r = write_report(SAMPLES, out, opts, plots=False, html=True)
    plain = write_report(SAMPLES, out / "plain", opts, plots=False)
    return out, r, plain


def test_page_is_self_contained_with_the_tables_and_the_same_numbers(report):
    out, r, plain = report
    text = (out / "report.html").read_text()
    assert not re.search(r"<script[^>]+src=", text) and not re.search(r"<link[^>]+href=", text)
    assert "cdn.bokeh.org" not in text
    assert (out / "report.md").read_text() == (out / "plain" / "report.md").read_text()
    def numbers(path):                                    # without the run times of the analysis
        return [{k: v for k, v in rec.items() if not k.endswith("_s")}
                for rec in json.loads(path.read_text())["recordings"]]
    assert numbers(out / "report.json") == numbers(out / "plain" / "report.json")
    for rec in r["results"]:                              # the tables carry the report's numbers
        st = rec["steps"][0]
        assert f"{st['settling_time_s']:.4g}" in text and rec["label"] in text
    for title in ("Pitch vs reference", "Pitch rate", "Fin command and deflection", "Pitch-rate spectrum",
                  "Fin-command spectrum", "Controller period", "Sensor stamp to command sent", "Steps",
                  "Tracking and fins", "Timing"):
        assert title in text, title


def test_time_axes_are_linked_and_long_signals_decimated(report):
    from bokeh.models import Span

    from dmpc_pitch.analysis.report import analyze_arrays

    results = [analyze_arrays(p, AnalysisOptions(label=p.stem)) for p in SAMPLES]
    figs, drawn, _n_time = report_html.figures(results, buckets=500)
    pitch, rate, fins, spec_q, spec_u = figs[:5]
    assert pitch.x_range is rate.x_range is fins.x_range and spec_q.x_range is spec_u.x_range
    assert pitch.x_range is not spec_q.x_range
    limits = sorted(s.location for s in fins.select(type=Span))
    assert limits == [-0.05, 0.05]
    n_full = sum(a["pitch"][0].size + a["rate"][0].size + a["command"][0].size + a["deflection"][0].size
                 for _, a in results)
    assert drawn < n_full / 4                     # 16 000-sample physics signals: 1000 points each


@pytest.fixture(scope="module")
def browser():
    from dmpc_pitch.bench.browser import Chromium, available

    why = available()
    if why:
        pytest.skip(f"no browser: {why}")
    with Chromium(width=1400, height=1000) as b:
        yield b


def test_chromium_loads_the_page_without_error_and_draws_every_plot(report, browser, tmp_path):
    from dmpc_pitch.bench.browser import colored_pixels

    out, _, _ = report
    page = browser.open(out / "report.html")
    assert page.errors == []
    assert all(u.startswith(("file:", "data:")) for u in page.requests), page.requests
    plots = page.canvases()
    figs = page.plot_data()
    assert len(plots) == len(figs) == 8, (plots, figs)   # 3 time plots, 2 spectra, 3 histograms
    # a plot shows data (a series with spread, a histogram of more than one bin), or says in
    # its frame why it has none (these are sim-time samples: every period the same); never
    # a solid block of one bin
    with_data = [f for f in figs if any(g["n"] > 1 and g["spread"] > 0 for g in f["glyphs"])]
    empty = [f for f in figs if f not in with_data]
    assert {f["title"].split(" (")[0] for f in with_data} >= {"Pitch vs reference", "Pitch rate",
                                                               "Fin command and deflection",
                                                               "Pitch-rate spectrum", "Fin-command spectrum"}
    assert all(f["labels"] and not f["glyphs"] for f in empty), empty
    assert any("sim time" in f["labels"][0] for f in empty)
    png = page.screenshot()
    (tmp_path / "report.png").write_bytes(png)
    drawn = sorted((colored_pixels(png, rect) for rect in plots), reverse=True)
    assert all(n > 1000 for n in drawn[:len(with_data)]), drawn
