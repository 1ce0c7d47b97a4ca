"""``dmpc-pitch analyze`` / ``analyze``: a recording of a pitch loop into numbers and pictures.

    dmpc-pitch analyze bags/sample_dmpc.mcap bags/sample_compensator.mcap -o out/report

One recording, or several side by side (e.g. DMPC vs compensator). Each is read once
(``analysis.log``) into arrays; the measures are pure functions (``analysis.metrics``,
``analysis.flight``). Output: ``report.md`` with PNG plots and ``report.json`` with the
numbers. As a library: ``analyze(path, options) -> dict``.

Signals are ``/topic:field`` specs (options below), so recordings of other stacks work;
the defaults are this package's topics. A missing topic is a one-line error that lists
what the recording has.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from ..core.params import ActuatorParams
from ..timing.lockstep import STREAMS
from . import flight, metrics
from .log import Log, LogError, parse_spec, read_log, signal


@dataclass
class AnalysisOptions:
    """Which signals to use and how to measure. Specs are '/topic[:field]' ('-field' negates)."""

    pitch: str = "/pitch/true:data"              # fallback: /imu:pitch
    rate: str = "/pitch_rate/true:data"          # fallback: /imu:rate
    reference: str = "/pitch/reference:data"
    command: str = "/fin/command:data"
    deflection: str = "/fin/deflection:data"
    imu: str = "/imu"                            # sensor samples: timing, latency, measured pitch
    limit_rad: float = ActuatorParams().limit_rad  # the fin limit the loop ran with
    Ts_s: float = 0.0                            # controller period (missed ticks); 0: from the Imu
    settling_band: float = 0.02
    cutoff_hz: float = metrics.OSCILLATION_CUTOFF_HZ
    times: str = "auto"                          # auto | stamp | sequence (see sample_times)
    label: str = ""


_FALLBACK = {"pitch": "/imu:pitch", "rate": "/imu:rate"}
#: this package's counted topics in sim time (``timing.lockstep``): the i-th message of a
#: publisher is for t = t0 + (i + offset) * period
COUNTED = STREAMS
TIMES = ("auto", "stamp", "sequence")
_DEFAULTS = AnalysisOptions()


def _topics_needed(o: AnalysisOptions) -> list[str]:
    specs = [o.pitch, o.rate, o.reference, o.command, o.deflection, o.imu, *_FALLBACK.values()]
    return sorted({parse_spec(s)[0] for s in specs})


def sample_times(log: Log, topic: str, o: AnalysisOptions):
    """Sample times [ns] of an unstamped topic from its publisher's sequence numbers, or None.

    In sim time the graph's nodes count samples (docs/topics.md): the i-th message on a
    physics topic is for t0 + i dt, on a controller topic for t0 + k Ts. The sequence
    number is that i + 1 (DDS counts from 1), so the times are exact even if a message
    was lost; t0 and Ts come from the Imu stamps, dt = Ts / (physics steps per tick).
    'auto' uses this for the topics of ``COUNTED`` in a sim-time recording of this
    package's recorder; 'stamp' never; 'sequence' always (for those topics).
    """
    if o.times == "stamp" or topic not in COUNTED:
        return None
    rec = log.custom_data.get("dmpc_pitch.recorder")
    if o.times == "auto" and not (isinstance(rec, dict) and rec.get("clock") == "sim"):
        return None
    imu = log.series.get(parse_spec(o.imu)[0])
    s = log.series[topic]
    if imu is None or len(imu) < 3 or not len(s) or not np.all(s.sequence > 0):
        return None
    st = np.sort(imu.stamp_ns)
    Ts = float(np.median(np.diff(st)))
    kind, offset = COUNTED[topic]
    period = Ts
    if kind == "physics":
        ref = log.series.get("/pitch/true", s)
        span = (st[-1] - st[0]) / Ts
        per_tick = round((int(ref.sequence.max()) - 1) / span) if span > 0 else 1
        period = Ts / max(per_tick, 1)
    return (int(st[0]) + (s.sequence.astype(np.int64) - 1 + offset) * period).astype(np.int64)


def _increasing(t, v, name: str, notes: list):
    """Sorted by time; of samples with the same time the last one is kept (noted)."""
    t = np.asarray(t, dtype=np.int64)
    order = np.argsort(t, kind="stable")
    t, v = t[order], np.asarray(v)[order]
    keep = np.append(t[1:] != t[:-1], True)
    if not keep.all():
        notes.append(f"{name}: {int(np.count_nonzero(~keep))} samples share a time with the next; "
                     "the later one is used")
    return t[keep], v[keep]


def _sig(log: Log, o: AnalysisOptions, name: str, notes: list, required: bool):
    """(t_ns, values) of option ``name``; the default falls back; None if optional+absent."""
    spec = getattr(o, name)
    try:
        t, v = signal(log, spec)
        seq_t = sample_times(log, parse_spec(spec)[0], o)
        if seq_t is not None:
            t = seq_t
            note = "times: sample times from the publishers' sequence numbers (sim-time recording)"
            if note not in notes:
                notes.append(note)
        return _increasing(t, v, name, notes)
    except LogError as exc:
        fb = _FALLBACK.get(name)
        if fb and spec == getattr(_DEFAULTS, name):
            try:
                out = signal(log, fb)
                notes.append(f"{name}: {spec} not recorded, used {fb}")
                return _increasing(*out, name, notes)
            except LogError:
                pass
        if required:
            raise
        notes.append(f"{name}: {exc}")
        return None


def analyze_arrays(path: Path | str, options: AnalysisOptions | None = None) -> tuple[dict, dict]:
    """``(numbers, arrays)``: the JSON-able results and the signals behind the plots."""
    o = options or AnalysisOptions()
    if o.times not in TIMES:
        raise LogError(f"times = {o.times!r}: expected one of {', '.join(TIMES)}")
    t_start = time.perf_counter()
    log = read_log(path, {t: () for t in _topics_needed(o)})
    t_read = time.perf_counter() - t_start
    notes: list[str] = []
    ref = _sig(log, o, "reference", notes, True)
    pitch = _sig(log, o, "pitch", notes, True)
    cmd = _sig(log, o, "command", notes, True)
    rate = _sig(log, o, "rate", notes, False)
    defl = _sig(log, o, "deflection", notes, False)
    imu_topic = parse_spec(o.imu)[0]
    imu = log.series.get(imu_topic)
    if imu is None:
        notes.append(f"imu: no topic {imu_topic!r}: no sensor timing or latency")
    t0 = int(ref[0][0]) if len(ref[0]) else log.start_ns

    def rel(ts):
        return (np.asarray(ts, dtype=np.int64) - t0) / 1e9

    t_ref, w = rel(ref[0]), ref[1]
    t_p, y = rel(pitch[0]), pitch[1]
    t_u, u = rel(cmd[0]), cmd[1]
    arrays = dict(t0_ns=t0, reference=(t_ref, w), pitch=(t_p, y), command=(t_u, u))
    out: dict = dict(file=str(log.path), label=o.label or Path(log.path).stem,
                     options=asdict(o), notes=notes)
    out["recording"] = _recording_facts(log, o)

    # steps and tracking
    y0 = float(y[0]) if y.size else 0.0
    steps = flight.detect_steps(t_ref, w, y0=y0)
    out["steps"] = flight.step_table(t_p, y, steps, o.settling_band)
    out["tracking"] = flight.tracking(t_p, y, t_ref, w)

    # fins
    fin = dict(limit_rad=o.limit_rad)
    try:
        fin["command"] = metrics.fin_metrics(t_u, u, o.limit_rad)
    except ValueError as exc:
        fin["command"] = dict(error=str(exc))
    if defl is not None:
        t_d, d = rel(defl[0]), defl[1]
        arrays["deflection"] = (t_d, d)
        try:
            fin["deflection"] = metrics.fin_metrics(t_d, d, o.limit_rad)
        except ValueError as exc:
            fin["deflection"] = dict(error=str(exc))
        fin["deflection_vs_command"] = flight.command_vs_deflection(t_u, u, t_d, d)
        fin["deflection_exceeds_limit"] = bool(d.size and np.max(np.abs(d)) > o.limit_rad * (1 + 1e-6))
    out["fin"] = fin

    # spectra and the oscillation measure
    spec = dict(cutoff_hz=o.cutoff_hz)
    if rate is not None:
        t_q, q = rel(rate[0]), rate[1]
        arrays["rate"] = (t_q, q)
        spec["rate"] = flight.oscillation(t_q, q, o.cutoff_hz)
    spec["command"] = flight.oscillation(t_u, u, o.cutoff_hz)
    out["spectrum"] = spec

    # timing
    Ts_ns = int(round(o.Ts_s * 1e9)) if o.Ts_s > 0 else _imu_period_ns(log, o)
    cmd_series = log.get(parse_spec(o.command)[0])
    timing = dict(command_period=flight.periods(cmd[0], Ts_ns))
    if imu is not None and len(imu):
        timing["sensor_period"] = flight.periods(imu.stamp_ns, Ts_ns)
        lat_pub, lp = flight.latency(cmd_series.publish_time_ns, imu.stamp_ns)
        live = _received_live(log, cmd_series, notes)
        lat_rec, lr = flight.latency(cmd_series.log_time_ns[live], imu.stamp_ns)
        rec = log.custom_data.get("dmpc_pitch.recorder")
        if isinstance(rec, dict) and rec.get("clock") == "sim":
            # the simulated time at sending runs ahead of the samples (lockstep): no count
            for x in (lat_pub, lat_rec):
                x.pop("commands_without_new_sample", None)
        timing["latency_to_command_sent"] = lat_pub
        timing["latency_to_command_received"] = lat_rec
        arrays["latency_ms"] = lp
        t_m, pm = signal(log, f"{imu_topic}:pitch") if "orientation.w" in imu.fields else (None, None)
        if t_m is not None:
            arrays["pitch_measured"] = (rel(t_m), pm)
    arrays["command_period_ms"] = np.diff(np.asarray(cmd[0], dtype=np.int64)) / 1e6
    out["timing"] = timing
    out["read_s"] = t_read
    out["analyze_s"] = time.perf_counter() - t_start
    return _clean(out), arrays


def _imu_period_ns(log: Log, o: AnalysisOptions) -> int:
    """The controller period from the Imu stamps (median step), else the default Ts."""
    from ..core.params import TimingParams

    imu = log.series.get(parse_spec(o.imu)[0])
    if imu is not None and len(imu) > 2:
        step = float(np.median(np.diff(np.sort(imu.stamp_ns))))
        if step > 0:
            return int(round(step))
    return TimingParams().Ts_ns


def analyze(path: Path | str, options: AnalysisOptions | dict | None = None) -> dict:
    """The numbers of one recording (see ``report.json``); LogError on bad input."""
    if isinstance(options, dict):
        options = AnalysisOptions(**options)
    return analyze_arrays(path, options)[0]


def _received_live(log: Log, s, notes: list) -> np.ndarray:
    """Mask of the messages of ``s`` whose receive time is a live delivery: in a real-time
    recording of this package's recorder, what it got from the publisher's history when
    it matched late (sent up to ``history_sent_until_ns``) arrived whenever it matched."""
    rec = log.custom_data.get("dmpc_pitch.recorder")
    live = np.ones(len(s), dtype=bool)
    if not (isinstance(rec, dict) and rec.get("clock") == "system"):
        return live
    until = (rec.get("topics", {}).get(s.topic) or {}).get("history_sent_until_ns") or 0
    if until:
        live = s.publish_time_ns > until
        notes.append(f"latency to command received: {int(np.count_nonzero(~live))} {s.topic} messages "
                     "sent before the recorder matched (delivered later from the publisher's history) "
                     "left out")
    return live


def _recording_facts(log: Log, o: AnalysisOptions) -> dict:
    topics = {}
    for t, s in log.series.items():
        dur = (s.log_time_ns[-1] - s.log_time_ns[0]) / 1e9 if len(s) > 1 else 0.0
        topics[t] = dict(type=s.msgtype, count=len(s), rate_hz=(len(s) - 1) / dur if dur > 0 else None,
                         sequence_gaps=flight.sequence_gaps(s.sequence),
                         before_first=flight.before_first(s.sequence))
    ends = [(int(s.log_time_ns[0]), int(s.log_time_ns[-1])) for s in log.series.values() if len(s)]
    rec = log.custom_data.get("dmpc_pitch.recorder")
    facts = dict(topics=topics, all_topics={t: dict(type=m, count=n) for t, (m, n) in log.available.items()},
                 duration_s=(max(e for _, e in ends) - min(s for s, _ in ends)) / 1e9 if ends else 0.0,
                 dropped_by_sequence=sum(v["sequence_gaps"] for v in topics.values()),
                 before_first=sum(v["before_first"] for v in topics.values()))
    if isinstance(rec, dict):
        facts["recorder"] = dict(clock=rec.get("clock"),
                                 dropped=sum(v.get("dropped", 0) for v in rec.get("topics", {}).values()),
                                 received=sum(v.get("received", 0) for v in rec.get("topics", {}).values()))
    if "dmpc_pitch.finish_bag" in log.custom_data:
        facts["finished_by"] = log.custom_data["dmpc_pitch.finish_bag"]
    return facts


def _clean(x):
    """JSON-safe: numpy scalars to Python, NaN/inf to None."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# --------------------------------------------------------------------------------------
# Report: markdown + PNG + JSON
# --------------------------------------------------------------------------------------
def _f(v, fmt="{:.4g}", scale=1.0):
    if v is None:
        return "-"
    return fmt.format(v if scale == 1.0 else v * scale)


def _decimate(t, x, n_max=20000):
    t, x = np.asarray(t), np.asarray(x)
    if t.size <= n_max:
        return t, x
    k = int(math.ceil(t.size / n_max))
    return t[::k], x[::k]


def plot_all(results: list[tuple[dict, dict]], out_dir: Path) -> list[str]:
    """pitch.png, rate.png, fins.png, spectra.png, timing.png; overlaid for several recordings."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = []
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out_dir / name, dpi=110)
        plt.close(fig)
        names.append(name)

    fig, ax = plt.subplots(figsize=(9, 4))
    for i, (num, arr) in enumerate(results):
        c = colors[i % len(colors)]
        ax.plot(*_decimate(*arr["pitch"]), color=c, label=f"{num['label']}: pitch")
        if "pitch_measured" in arr:
            ax.plot(*_decimate(*arr["pitch_measured"]), color=c, ls=":", lw=0.8,
                    label=f"{num['label']}: measured")
    ax.step(*_decimate(*results[0][1]["reference"]), where="post", color="k", lw=0.8, label="reference")
    ax.set(xlabel="t [s]", ylabel="pitch [rad]", title="Pitch vs reference")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "pitch.png")

    if any("rate" in a for _, a in results):
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for i, (num, arr) in enumerate(results):
            if "rate" in arr:
                ax.plot(*_decimate(*arr["rate"]), color=colors[i % len(colors)], label=num["label"])
        ax.set(xlabel="t [s]", ylabel="pitch rate [rad/s]", title="Pitch rate")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, "rate.png")

    fig, ax = plt.subplots(figsize=(9, 4))
    for i, (num, arr) in enumerate(results):
        c = colors[i % len(colors)]
        ax.step(*_decimate(*arr["command"]), where="post", color=c, lw=0.9, label=f"{num['label']}: command")
        if "deflection" in arr:
            ax.plot(*_decimate(*arr["deflection"]), color=c, ls="--", lw=0.9,
                    label=f"{num['label']}: deflection")
    lim = results[0][0]["fin"]["limit_rad"]
    for s in (1, -1):
        ax.axhline(s * lim, color="r", lw=0.8, ls=":")
    for i, (_num, arr) in enumerate(results):         # the largest command, marked: a spike at
        t, u = arr["command"]                          # t = 0 would hide on the axis otherwise
        if len(u):
            k = int(np.argmax(np.abs(u)))
            ax.plot([t[k]], [u[k]], marker="o", ms=5, mfc="none", color=colors[i % len(colors)])
            ax.annotate(f"{u[k]:+.3g} rad at {t[k]:.2f} s", (t[k], u[k]), textcoords="offset points",
                        xytext=(8, -12 if u[k] < 0 else 6), fontsize=7, color=colors[i % len(colors)])
    t_all = np.concatenate([a["command"][0] for _, a in results if len(a["command"][0])] or [np.zeros(1)])
    span = float(t_all.max() - t_all.min()) or 1.0
    ax.set_xlim(float(t_all.min()) - 0.02 * span, float(t_all.max()) + 0.02 * span)
    ax.set_ylim(-1.25 * lim, 1.25 * lim)
    ax.set(xlabel="t [s]", ylabel="fin [rad]", title=f"Fin command and deflection (limit +-{lim:g} rad)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "fins.png")

    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    top = {0: 0.0, 1: 0.0}
    for i, (num, arr) in enumerate(results):
        c = colors[i % len(colors)]
        panels = ((axs[0], "rate", "(rad/s)^2/Hz"), (axs[1], "command", "rad^2/Hz"))
        for j, (ax, key, unit) in enumerate(panels):
            if key in arr and arr[key][0].size > 16:
                t, x = arr[key]
                keep = np.concatenate([[True], np.diff(t) > 0])
                f, p = metrics.spectrum(t[keep], x[keep], segment_s=min(20.0, (t[-1] - t[0]) / 2))
                shown = f[1:] <= min(f[-1], 10.0)
                ax.semilogy(f[1:], p[1:], color=c, lw=0.9, label=num["label"])
                ax.set(xlabel="f [Hz]", ylabel=unit, xlim=(0, min(f[-1], 10.0)))
                top[j] = max(top[j], float(np.max(p[1:][shown])) if np.any(shown) else 0.0)
    for j, ax in enumerate(axs):                    # nine decades below the peak, not the rounding floor
        if top[j] > 0:
            ax.set_ylim(top[j] * 1e-9, top[j] * 3)
    cut = results[0][0]["spectrum"]["cutoff_hz"]
    for ax, title in zip(axs, ("Pitch-rate spectrum", "Fin-command spectrum"), strict=True):
        ax.axvline(cut, color="r", ls=":", lw=0.8)
        ax.set_title(title + f" (oscillation above {cut:g} Hz)", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save(fig, "spectra.png")

    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    drawn = [False, False]
    for i, (num, arr) in enumerate(results):
        c = colors[i % len(colors)]
        per = arr["command_period_ms"]
        sim = (num["recording"].get("recorder") or {}).get("clock") == "sim"
        if per.size and np.ptp(per) > 0:
            axs[0].hist(per, bins=60, color=c, alpha=0.6, label=num["label"])
            drawn[0] = True
        lat = arr.get("latency_ms")
        if not sim and lat is not None and lat.size and np.ptp(lat) > 0:
            axs[1].hist(lat, bins=60, color=c, alpha=0.6, label=num["label"])
            drawn[1] = True
    axs[0].set(xlabel="period [ms]", ylabel="count", title="Controller period (command send times)")
    axs[1].set(xlabel="latency [ms]", ylabel="count", title="Sensor stamp to command sent")
    for ax, ok, why in ((axs[0], drawn[0], "every period the same (sim time: one command per tick)"),
                        (axs[1], drawn[1], "sim time: the command is sent at its sample's simulated\n"
                                           "time (lockstep); latency is a real-time figure")):
        ax.grid(alpha=0.3)
        if ok:
            ax.set_yscale("log")
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, why, ha="center", va="center", transform=ax.transAxes, fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
    save(fig, "timing.png")
    return names


def markdown(results: list[dict], images: list[str]) -> str:
    """The report text: one column per recording."""
    labels = [r["label"] for r in results]
    lines = [f"# Flight-log analysis: {' vs '.join(labels)}", ""]

    def table(title, rows):
        lines.extend([f"## {title}", "", "| | " + " | ".join(labels) + " |",
                      "|---|" + "---|" * len(labels)])
        for name, get in rows:
            lines.append(f"| {name} | " + " | ".join(get(r) for r in results) + " |")
        lines.append("")

    def g(*keys, fmt="{:.4g}", scale=1.0):
        def get(r):
            v = r
            for k in keys:
                if not isinstance(v, dict) or k not in v:
                    return "-"
                v = v[k]
            return _f(v, fmt, scale) if not isinstance(v, str) else v
        return get

    table("Recording", [
        ("file", lambda r: f"`{Path(r['file']).name}`"),
        ("duration [s]", g("recording", "duration_s", fmt="{:.1f}")),
        ("topics", lambda r: ", ".join(f"{t} ({v['count']})" for t, v in r["recording"]["topics"].items())),
        ("dropped (sequence gaps in the file)", g("recording", "dropped_by_sequence", fmt="{:d}")),
        ("sent before the first recorded (sequence numbers)", g("recording", "before_first", fmt="{:d}")),
        ("dropped (recorder's count)", g("recording", "recorder", "dropped", fmt="{:d}")),
        ("clock", g("recording", "recorder", "clock")),
    ])
    n_steps = max(len(r["steps"]) for r in results)
    rows = []
    for i in range(min(n_steps, 12)):
        def step(key, i=i, fmt="{:.4g}", scale=1.0):
            return lambda r: _f(r["steps"][i].get(key), fmt, scale) if i < len(r["steps"]) else "-"
        rows += [(f"step {i + 1}: t [s], {'from -> to'}", lambda r, i=i: (
                    f"{r['steps'][i]['t_step_s']:.2f}: {r['steps'][i]['from_rad']:.3g} -> "
                    f"{r['steps'][i]['to_rad']:.3g}") if i < len(r["steps"]) else "-"),
                 (f"step {i + 1}: rise time [s]", step("rise_time_s")),
                 (f"step {i + 1}: settling time [s] ({results[0]['options']['settling_band']:.0%})",
                  step("settling_time_s")),
                 (f"step {i + 1}: overshoot [%]", step("overshoot_pct", fmt="{:.3g}")),
                 (f"step {i + 1}: steady-state error [mrad]", step("ss_error_rad", fmt="{:.3g}", scale=1e3))]
    if n_steps > 12:
        rows.append(("further steps", lambda r: f"{max(0, len(r['steps']) - 12)} more in report.json"))
    table("Steps", rows)
    table("Tracking and fins", [
        ("tracking error RMS [mrad]", g("tracking", "rms_rad", fmt="{:.4g}", scale=1e3)),
        ("tracking error max [mrad]", g("tracking", "max_abs_rad", fmt="{:.4g}", scale=1e3)),
        ("fin command max abs [rad]", g("fin", "command", "max_abs_rad")),
        ("fin command time at limit [s]", g("fin", "command", "time_at_limit_s")),
        ("fin command total variation [rad]", g("fin", "command", "total_variation_rad")),
        ("deflection max abs [rad]", g("fin", "deflection", "max_abs_rad")),
        ("deflection time at limit [s]", g("fin", "deflection", "time_at_limit_s")),
        ("deflection - command RMS [mrad]", g("fin", "deflection_vs_command", "rms_rad", scale=1e3)),
        ("deflection lag (least RMS) [ms]", g("fin", "deflection_vs_command", "best_lag_s", scale=1e3)),
    ])
    cut = results[0]["spectrum"]["cutoff_hz"]
    table(f"Oscillation (energy above {cut:g} Hz, analysis.metrics)", [
        ("pitch-rate energy [(rad/s)^2 s]", g("spectrum", "rate", "energy")),
        ("pitch-rate dominant frequency [Hz]", g("spectrum", "rate", "dominant_hz")),
        ("fin-command energy [rad^2 s]", g("spectrum", "command", "energy")),
        ("fin-command dominant frequency [Hz]", g("spectrum", "command", "dominant_hz")),
    ])
    table("Timing", [
        ("controller period p50 / p99 [ms]", lambda r: "{} / {}".format(
            g("timing", "command_period", "p50_ms")(r), g("timing", "command_period", "p99_ms")(r))),
        ("controller period max [ms]", g("timing", "command_period", "max_ms")),
        ("controller missed ticks", g("timing", "command_period", "missed_ticks", fmt="{:d}")),
        ("sensor period p50 / p99 [ms]", lambda r: "{} / {}".format(
            g("timing", "sensor_period", "p50_ms")(r), g("timing", "sensor_period", "p99_ms")(r))),
        ("sensor missed ticks", g("timing", "sensor_period", "missed_ticks", fmt="{:d}")),
        ("sensor stamp -> command sent p50 / p99 / max [ms]", lambda r: " / ".join(
            g("timing", "latency_to_command_sent", k)(r) for k in ("p50_ms", "p99_ms", "max_ms"))),
        ("sensor stamp -> command received p50 / p99 [ms]", lambda r: " / ".join(
            g("timing", "latency_to_command_received", k)(r) for k in ("p50_ms", "p99_ms"))),
        ("commands answering no new sample (watchdog, before / after the loop)",
         g("timing", "latency_to_command_sent", "commands_without_new_sample", fmt="{:d}")),
    ])
    notes = [f"- {r['label']}: {n}" for r in results for n in r["notes"]]
    if notes:
        lines += ["## Notes", "", *notes, ""]
    lines += ["## Plots", ""] + [f"![{n[:-4]}]({n})" for n in images] + [""]
    lines += ["Definitions: `dmpc_pitch/analysis/metrics.py` (steps, fins, oscillation) and "
              "`dmpc_pitch/analysis/flight.py` (timing, latency). Times: Imu header stamps; unstamped "
              "topics at their send times, or in a sim-time recording at their sample times "
              "(sequence numbers); see docs/recording.md.", ""]
    return "\n".join(lines)


def write_report(paths: list, out_dir: Path | str, options: list[AnalysisOptions],
                 plots: bool = True, html: bool = False) -> dict:
    """Analyse ``paths`` and write report.md, report.json and the plots into ``out_dir``
    (``html``: also report.html, interactive and self-contained, ``analysis.html``)."""
    out_dir = Path(out_dir)
    results = [analyze_arrays(p, o) for p, o in zip(paths, options, strict=True)]
    out_dir.mkdir(parents=True, exist_ok=True)
    images = plot_all(results, out_dir) if plots else []
    nums = [r[0] for r in results]
    (out_dir / "report.md").write_text(markdown(nums, images))
    (out_dir / "report.json").write_text(json.dumps(nums[0] if len(nums) == 1 else
                                                    {"recordings": nums}, indent=1))
    if html:
        from .html import write_html

        write_html(results, out_dir / "report.html", markdown(nums, []))
    return dict(report=str(out_dir / "report.md"), json=str(out_dir / "report.json"), images=images,
                results=nums)


# --------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", help="MCAP recordings (two or more: side by side)")
    parser.add_argument("-o", "--out", help="output directory (default: out/report_<first stem>)")
    parser.add_argument("--label", action="append", help="label per recording (repeat)")
    d = AnalysisOptions()
    for f in fields(AnalysisOptions):
        if f.name == "label":
            continue
        parser.add_argument("--" + f.name.replace("_", "-"), dest=f.name, type=type(getattr(d, f.name)),
                            default=getattr(d, f.name), help=f"default {getattr(d, f.name)!r}")
    parser.add_argument("--no-plots", action="store_true", help="numbers only (report.md + report.json)")
    parser.add_argument("--html", action="store_true", help="also report.html: the plots interactive "
                        "(zoom, linked time axes) and the tables, one self-contained file")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")


def run(args: argparse.Namespace) -> int:
    labels = args.label or []
    if labels and len(labels) != len(args.recordings):
        print(f"analyze: --label given {len(labels)} times for {len(args.recordings)} recordings",
              file=sys.stderr)
        return 2
    base = {f.name: getattr(args, f.name) for f in fields(AnalysisOptions) if f.name != "label"}
    opts = [AnalysisOptions(**base, label=labels[i] if labels else "") for i in range(len(args.recordings))]
    out = Path(args.out) if args.out else Path("out") / f"report_{Path(args.recordings[0]).stem}"
    try:
        for p in args.recordings:
            if not Path(p).exists():
                raise LogError(f"{p}: no such file or directory")
        r = write_report(args.recordings, out, opts, plots=not args.no_plots, html=args.html)
    except LogError as exc:
        if args.debug:
            raise
        print(f"analyze: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:            # damaged input the reader did not foresee: still one line
        if args.debug:
            raise
        print(f"analyze: cannot analyse {', '.join(args.recordings)}: {type(exc).__name__}: {exc}",
              file=sys.stderr)
        return 1
    for num in r["results"]:
        st = num["steps"][0] if num["steps"] else {}
        print(f"{num['label']}: {len(num['steps'])} steps; first: rise {_f(st.get('rise_time_s'))} s, "
              f"settling {_f(st.get('settling_time_s'))} s, overshoot {_f(st.get('overshoot_pct'))} %; "
              f"tracking RMS {_f(num['tracking']['rms_rad'], scale=1e3)} mrad; "
              f"dropped {num['recording']['dropped_by_sequence']}")
    print(f"wrote {r['report']}, {r['json']} and {len(r['images'])} plots"
          + (f"; {out / 'report.html'}" if args.html else ""))
    return 0
