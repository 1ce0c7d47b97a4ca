"""``dmpc-pitch analyze`` / ``analyze``: a recording of a pitch loop into numbers and pictures.

    dmpc-pitch analyze bags/sample_dmpc.mcap bags/sample_compensator.mcap -o out/report

One recording, or several side by side (e.g. DMPC vs compensator). Each is read once
(``analysis.log``) into arrays; the measures are pure functions (``analysis.metrics``,
``analysis.flight``). Output: ``report.md`` with PNG plots and ``report.json`` with the
numbers. As a library: ``analyze(path, options) -> dict``.

Signals are ``/topic:field`` specs (options below), so recordings of other stacks work;
the defaults are this package's topics. The report holds the sections the log supports:
a default topic the log lacks removes its sections (named, with the reason); a topic named
by an option that the log lacks is a one-line error listing what it has. Logs: MCAP,
rosbag2 sqlite3, PX4 ULog (docs/flight_logs.md).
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

from ..config.topics import TOPICS
from ..core.params import ActuatorParams
from ..core.supervisor import LEVEL_NAMES
from . import flight, metrics
from .log import Log, LogError, parse_spec, read_log, signal, storage_of
from .reading import TIMES, find_imu, json_safe, received_live, sig


def _data(key: str) -> str:
    """The spec of the ``data`` field of this package's topic ``key`` (``config.topics``)."""
    return f"{TOPICS[key].absolute}:data"


@dataclass
class AnalysisOptions:
    """Which signals to use and how to measure. Specs are '/topic[:field]' ('-field' negates)."""

    pitch: str = _data("pitch_true")              # fallback: <imu>:pitch
    rate: str = _data("rate_true")                # fallback: <imu>:rate
    reference: str = _data("reference")
    command: str = _data("command")
    deflection: str = _data("deflection")
    imu: str = TOPICS["imu"].absolute             # sensor samples (default: else the one Imu topic)
    limit_rad: float = ActuatorParams().limit_rad  # the fin limit the loop ran with
    Ts_s: float = 0.0                            # controller period (missed ticks); 0: from the Imu
    settling_band: float = 0.02
    cutoff_hz: float = metrics.OSCILLATION_CUTOFF_HZ
    times: str = "auto"                          # auto | stamp | sequence (reading.sample_times)
    controller: str = "dmpc"                     # whose telemetry rules review the Imu samples
    allow_truncated: bool = False                # a cut PX4 ULog: read its complete messages
    label: str = ""


_FALLBACK = ("pitch", "rate")
_SIGNALS = ("pitch", "rate", "reference", "command", "deflection", "imu")
_DEFAULTS = AnalysisOptions()


def _topics_needed(o: AnalysisOptions) -> list[str]:
    specs = [o.pitch, o.rate, o.reference, o.command, o.deflection, o.imu]
    return sorted({parse_spec(s)[0] for s in specs})


def _explicit(o: AnalysisOptions) -> set:
    """The signal options set to something else than their defaults."""
    return {n for n in _SIGNALS if getattr(o, n) != getattr(_DEFAULTS, n)}


def _read(path, o: AnalysisOptions, notes: list) -> tuple[Log, str | None]:
    """The log (the topics the options name, plus the Imu found by type) and the Imu topic."""
    needed = _topics_needed(o)
    if storage_of(path) == "ulog":
        from .ulog import read_ulog_log

        log = read_ulog_log(path, o.allow_truncated)
    else:
        log = read_log(path, {t: () for t in needed})
    explicit = _explicit(o)
    for name in explicit - {"imu"}:                 # a topic asked for by name must be there
        log.get(parse_spec(getattr(o, name))[0])
    imu = find_imu(log, o.imu, "imu" in explicit, notes)
    if imu is not None and imu not in log.series:
        log = read_log(path, {t: () for t in [*needed, imu]})
    return log, imu


def analyze_arrays(path: Path | str, options: AnalysisOptions | None = None) -> tuple[dict, dict]:
    """``(numbers, arrays)``: the JSON-able results and the signals behind the plots.

    The report holds the sections the log supports; ``numbers['omitted']`` says which were
    left out and why (docs/flight_logs.md). LogError if the log has no telemetry at all."""
    o = options or AnalysisOptions()
    if o.times not in TIMES:
        raise LogError(f"times = {o.times!r}: expected one of {', '.join(TIMES)}")
    t_start = time.perf_counter()
    notes: list[str] = []
    log, imu_topic = _read(path, o, notes)
    t_read = time.perf_counter() - t_start
    imu_spec = imu_topic or parse_spec(o.imu)[0]

    def get(name):
        spec = getattr(o, name)
        fb = f"{imu_topic}:{name}" if imu_topic and name in _FALLBACK and spec == getattr(_DEFAULTS, name) \
            else None
        return sig(log, spec, name, notes, fb, o.times, imu_spec)

    ref, pitch, cmd, rate, defl = (get(n) for n in ("reference", "pitch", "command", "rate", "deflection"))
    imu = log.series.get(imu_topic) if imu_topic else None
    if imu is None and pitch is None and cmd is None:
        have = ", ".join(f"{t} ({m}, {n})" for t, (m, n) in sorted(log.available.items()) if n)
        raise LogError(f"{Path(log.path).name}: no telemetry: no sensor_msgs/Imu topic, no pitch "
                       f"({o.pitch}) and no fin command ({o.command}); "
                       + (f"it has {have}" if have else "it has no messages"))
    omitted: dict = {}
    t0 = int(ref[0][0]) if ref is not None and len(ref[0]) else (
        int(np.min(imu.stamp_ns)) if imu is not None and len(imu) else
        int(pitch[0][0]) if pitch is not None and len(pitch[0]) else log.start_ns)

    def rel(ts):
        return (np.asarray(ts, dtype=np.int64) - t0) / 1e9

    arrays: dict = dict(t0_ns=t0)
    out: dict = dict(file=str(log.path), label=o.label or Path(log.path).stem, storage=log.storage,
                     options=asdict(o), notes=notes, omitted=omitted)
    out["recording"] = _recording_facts(log, o)
    if imu is not None and len(imu):
        out["telemetry"] = _telemetry(log, imu, o, ref, rel, arrays, notes)
    else:
        omitted["telemetry"] = f"no sensor_msgs/Imu topic ({parse_spec(o.imu)[0]})"

    # steps and tracking
    if pitch is not None:
        arrays["pitch"] = (rel(pitch[0]), pitch[1])
    if ref is not None:
        arrays["reference"] = (rel(ref[0]), ref[1])
    if ref is not None and pitch is not None:
        t_p, y = arrays["pitch"]
        t_ref, w = arrays["reference"]
        steps = flight.detect_steps(t_ref, w, y0=float(y[0]) if y.size else 0.0)
        out["steps"] = flight.step_table(t_p, y, steps, o.settling_band)
        out["tracking"] = flight.tracking(t_p, y, t_ref, w)
    else:
        why = f"no reference ({parse_spec(o.reference)[0]})" if ref is None else \
            f"no pitch ({parse_spec(o.pitch)[0]}, nor an Imu orientation)"
        omitted["steps"] = omitted["tracking"] = why

    # fins
    if cmd is not None:
        t_u, u = rel(cmd[0]), cmd[1]
        arrays["command"] = (t_u, u)
        out["fin"] = _fins(o, t_u, u, defl, rel, arrays)
    else:
        omitted["fin"] = f"no fin command ({parse_spec(o.command)[0]})"

    # spectra and the oscillation measure
    spec = dict(cutoff_hz=o.cutoff_hz)
    if rate is not None:
        t_q, q = rel(rate[0]), rate[1]
        arrays["rate"] = (t_q, q)
        spec["rate"] = flight.oscillation(t_q, q, o.cutoff_hz)
    if cmd is not None:
        spec["command"] = flight.oscillation(*arrays["command"], o.cutoff_hz)
    if rate is not None or cmd is not None:
        out["spectrum"] = spec
    else:
        omitted["spectrum"] = "no pitch rate and no fin command"

    # timing
    if cmd is not None or imu is not None:
        out["timing"] = _timing(log, o, cmd, imu, rel, arrays, notes)
    else:
        omitted["timing"] = "no fin command and no Imu"
    for name, why in omitted.items():
        notes.append(f"{name}: left out: {why}")
    out["read_s"] = t_read
    out["analyze_s"] = time.perf_counter() - t_start
    return json_safe(out), arrays


def _fins(o: AnalysisOptions, t_u, u, defl, rel, arrays) -> dict:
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
    return fin


def _telemetry(log: Log, imu, o: AnalysisOptions, ref, rel, arrays: dict, notes: list) -> dict:
    """The telemetry review: the stream's timing and what the controller's rules did to it."""
    from .controller import build_controller
    from .telemetry_review import review, stream_facts

    facts = stream_facts(imu.stamp_ns, imu.log_time_ns)
    facts["topic"] = imu.topic
    facts["undecodable"] = int(log.undecodable.get(imu.topic, 0))
    if "orientation.w" not in imu.fields:
        facts["error"] = "the Imu fields were not decoded"
        return facts
    ctl = build_controller(o.controller)
    r = review(imu, ctl.law, ctl.limit_rad, ctl.Ts_s, ctl.supervisor, ctl.telemetry,
               reference=ref, hold_first_pitch=True)
    c = r.counts
    facts["rules"] = dict(controller=o.controller, config=[Path(f).name for f in ctl.files],
                          law_rate_hz=1.0 / ctl.Ts_s)
    facts["accepted"] = int(c.get("accepted", 0))
    facts["refused"] = r.refused
    facts["refused_total"] = int(sum(r.refused.values()))
    for k in ("law_ticks", "held_ticks", "between_ticks", "watchdog_trips", "rate_low_trips",
              "failsafe_ticks", "recoveries", "stamp_resyncs"):
        facts[k] = int(c.get(k, 0))
    facts["saturation_time_s"] = float(c.get("saturation_time_s", 0.0))
    facts["source_rate_hz"] = c.get("telemetry_source_rate_hz")
    if r.held_reference_rad is not None and ref is None:
        facts["reference"] = f"held at the first valid pitch {r.held_reference_rad:.4g} rad (no reference)"
    facts["events"] = [dict(t_s=float(rel(t)), level=LEVEL_NAMES[lvl], text=txt)
                       for t, lvl, txt in r.events[:20]]
    facts["events_total"] = len(r.events)
    no_q = int(np.count_nonzero(imu.fields.get("orientation_covariance.0", np.zeros(0)) == -1.0))
    if no_q:
        facts["without_orientation"] = no_q
        notes.append(f"telemetry: {no_q} of {len(imu)} Imu samples carry no orientation "
                     "(orientation_covariance[0] = -1): the controller integrates the rate for those; "
                     "the plots show Theta only where the orientation is given")
    t_m, th = signal(log, f"{imu.topic}:pitch")
    _, q = signal(log, f"{imu.topic}:rate")
    ok = np.isfinite(th)
    arrays["imu_pitch"] = (rel(t_m[ok]), th[ok])
    arrays["imu_rate"] = (rel(t_m), q)
    arrays["imu_interval_ms"] = np.diff(np.sort(imu.stamp_ns)) / 1e6
    bad = r.reasons != ""
    arrays["imu_refused"] = (rel(r.stamp_ns[bad]), r.reasons[bad])
    return facts


def _timing(log: Log, o: AnalysisOptions, cmd, imu, rel, arrays: dict, notes: list) -> dict:
    Ts_ns = int(round(o.Ts_s * 1e9)) if o.Ts_s > 0 else _imu_period_ns(imu)
    timing: dict = {}
    if cmd is not None:
        timing["command_period"] = flight.periods(cmd[0], Ts_ns)
        arrays["command_period_ms"] = np.diff(np.asarray(cmd[0], dtype=np.int64)) / 1e6
    if imu is None or not len(imu):
        return timing
    timing["sensor_period"] = flight.periods(imu.stamp_ns, Ts_ns)
    if "orientation.w" in imu.fields:
        t_m, pm = signal(log, f"{imu.topic}:pitch")
        arrays["pitch_measured"] = (rel(t_m), pm)
    if cmd is None:
        return timing
    cmd_series = log.get(parse_spec(o.command)[0])
    lat_pub, lp = flight.latency(cmd_series.publish_time_ns, imu.stamp_ns)
    live = received_live(log, cmd_series, notes)
    lat_rec, _lr = flight.latency(cmd_series.log_time_ns[live], imu.stamp_ns)
    rec = log.recorder
    if rec is not None and rec.sim_time:
        # the simulated time at sending runs ahead of the samples (lockstep): no count
        for x in (lat_pub, lat_rec):
            x.pop("commands_without_new_sample", None)
    timing["latency_to_command_sent"] = lat_pub
    timing["latency_to_command_received"] = lat_rec
    arrays["latency_ms"] = lp
    return timing


def _imu_period_ns(imu) -> int:
    """The controller period from the Imu stamps (median step), else the default Ts."""
    from ..core.params import TimingParams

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


def _recording_facts(log: Log, o: AnalysisOptions) -> dict:
    topics = {}
    for t, s in log.series.items():
        dur = (s.log_time_ns[-1] - s.log_time_ns[0]) / 1e9 if len(s) > 1 else 0.0
        topics[t] = dict(type=s.msgtype, count=len(s), rate_hz=(len(s) - 1) / dur if dur > 0 else None,
                         sequence_gaps=flight.sequence_gaps(s.sequence),
                         before_first=flight.before_first(s.sequence))
    ends = [(int(s.log_time_ns[0]), int(s.log_time_ns[-1])) for s in log.series.values() if len(s)]
    rec = log.recorder
    facts = dict(storage=log.storage, topics=topics,
                 all_topics={t: dict(type=m, count=n) for t, (m, n) in log.available.items()},
                 duration_s=(max(e for _, e in ends) - min(s for s, _ in ends)) / 1e9 if ends else 0.0,
                 dropped_by_sequence=sum(v["sequence_gaps"] for v in topics.values()),
                 before_first=sum(v["before_first"] for v in topics.values()),
                 undecodable=dict(log.undecodable))
    if rec is not None:
        facts["recorder"] = dict(clock=rec.clock, dropped=rec.total("dropped"),
                                 received=rec.total("received"))
    if "dmpc_pitch.finish_bag" in log.custom_data:
        facts["finished_by"] = log.custom_data["dmpc_pitch.finish_bag"]
    if "dmpc_pitch.ulog" in log.custom_data:
        facts["ulog"] = log.custom_data["dmpc_pitch.ulog"]
    return facts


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
    """pitch.png, telemetry.png, rate.png, fins.png, spectra.png, timing.png, each where the
    recordings have its signals; overlaid for several recordings."""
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

    if any("pitch" in a for _, a in results):
        fig, ax = plt.subplots(figsize=(9, 4))
        for i, (num, arr) in enumerate(results):
            c = colors[i % len(colors)]
            if "pitch" in arr:
                ax.plot(*_decimate(*arr["pitch"]), color=c, label=f"{num['label']}: pitch")
            if "pitch_measured" in arr:
                ax.plot(*_decimate(*arr["pitch_measured"]), color=c, ls=":", lw=0.8,
                        label=f"{num['label']}: measured")
        refs = [a["reference"] for _, a in results if "reference" in a]
        if refs:
            ax.step(*_decimate(*refs[0]), where="post", color="k", lw=0.8, label="reference")
        ax.set(xlabel="t [s]", ylabel="pitch [rad] (nose-up +)",
               title="Pitch vs reference" if refs else "Pitch (no reference in the log)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, "pitch.png")

    if any("imu_pitch" in a for _, a in results):
        _plot_telemetry(plt, results, colors, save)

    if any("rate" in a for _, a in results):
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for i, (num, arr) in enumerate(results):
            if "rate" in arr:
                ax.plot(*_decimate(*arr["rate"]), color=colors[i % len(colors)], label=num["label"])
        ax.set(xlabel="t [s]", ylabel="pitch rate [rad/s]", title="Pitch rate")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        save(fig, "rate.png")

    if any("command" in a for _, a in results):
        _plot_fins(plt, results, colors, save)
    if any("rate" in a or "command" in a for _, a in results):
        _plot_spectra(plt, results, colors, save)
    if any(np.asarray(a.get("command_period_ms", [])).size or "latency_ms" in a for _, a in results):
        _plot_timing(plt, results, colors, save)
    return names


def _plot_telemetry(plt, results, colors, save) -> None:
    """The Imu stream in the paper's signs, with the samples the rules refused, and its intervals."""
    fig, axs = plt.subplots(3, 1, figsize=(9, 7.5), height_ratios=(3, 2.2, 2))
    for i, (num, arr) in enumerate(results):
        if "imu_pitch" not in arr:
            continue
        c = colors[i % len(colors)]
        axs[0].plot(*_decimate(*arr["imu_pitch"]), color=c, lw=0.9, label=f"{num['label']}: Theta")
        axs[1].plot(*_decimate(*arr["imu_rate"]), color=c, lw=0.9, label=f"{num['label']}: Q")
        t_bad, why = arr["imu_refused"]
        if len(t_bad):
            t_p, th = arr["imu_pitch"]
            y = np.interp(t_bad, t_p, th) if t_p.size else np.zeros(len(t_bad))
            axs[0].plot(t_bad, y, "x", color="r", ms=4, label=f"{num['label']}: refused ({len(t_bad)})")
        iv = arr["imu_interval_ms"]
        if iv.size:
            axs[2].hist(iv, bins=80, color=c, alpha=0.6, label=num["label"])
    axs[0].set(xlabel="t [s]", ylabel="Theta [rad] (nose-up +)", title="Telemetry: pitch from the Imu "
               "orientation (as the controller reads it)")
    axs[1].set(xlabel="t [s]", ylabel="Q [rad/s] (nose-up +)", title="Telemetry: pitch rate")
    axs[2].set(xlabel="interval between stamps [ms]", ylabel="count", title="Telemetry: sample intervals")
    axs[2].set_yscale("log")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save(fig, "telemetry.png")


def _plot_fins(plt, results, colors, save) -> None:
    fig, ax = plt.subplots(figsize=(9, 4))
    for i, (num, arr) in enumerate(results):
        if "command" not in arr:
            continue
        c = colors[i % len(colors)]
        ax.step(*_decimate(*arr["command"]), where="post", color=c, lw=0.9, label=f"{num['label']}: command")
        if "deflection" in arr:
            ax.plot(*_decimate(*arr["deflection"]), color=c, ls="--", lw=0.9,
                    label=f"{num['label']}: deflection")
    lim = next(num["fin"]["limit_rad"] for num, _a in results if "fin" in num)
    for s in (1, -1):
        ax.axhline(s * lim, color="r", lw=0.8, ls=":")
    for i, (_num, arr) in enumerate(results):         # the largest command, marked: a spike at
        t, u = arr.get("command", ((), ()))            # t = 0 would hide on the axis otherwise
        if len(u):
            k = int(np.argmax(np.abs(u)))
            ax.plot([t[k]], [u[k]], marker="o", ms=5, mfc="none", color=colors[i % len(colors)])
            ax.annotate(f"{u[k]:+.3g} rad at {t[k]:.2f} s", (t[k], u[k]), textcoords="offset points",
                        xytext=(8, -12 if u[k] < 0 else 6), fontsize=7, color=colors[i % len(colors)])
    t_all = np.concatenate([a["command"][0] for _, a in results if "command" in a and len(a["command"][0])]
                           or [np.zeros(1)])
    span = float(t_all.max() - t_all.min()) or 1.0
    ax.set_xlim(float(t_all.min()) - 0.02 * span, float(t_all.max()) + 0.02 * span)
    ax.set_ylim(-1.25 * lim, 1.25 * lim)
    ax.set(xlabel="t [s]", ylabel="fin [rad]", title=f"Fin command and deflection (limit +-{lim:g} rad)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "fins.png")


def _plot_spectra(plt, results, colors, save) -> None:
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
    cut = results[0][0]["options"]["cutoff_hz"]
    for ax, title in zip(axs, ("Pitch-rate spectrum", "Fin-command spectrum"), strict=True):
        ax.axvline(cut, color="r", ls=":", lw=0.8)
        ax.set_title(title + f" (oscillation above {cut:g} Hz)", fontsize=9)
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    save(fig, "spectra.png")


def _plot_timing(plt, results, colors, save) -> None:
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    drawn = [False, False]
    for i, (num, arr) in enumerate(results):
        c = colors[i % len(colors)]
        per = np.asarray(arr.get("command_period_ms", []))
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

    def has(key):
        return any(key in r for r in results)

    table("Recording", [
        ("file", lambda r: f"`{Path(r['file']).name}`"),
        ("storage", g("recording", "storage")),
        ("duration [s]", g("recording", "duration_s", fmt="{:.1f}")),
        ("topics", lambda r: ", ".join(f"{t} ({v['count']})" for t, v in r["recording"]["topics"].items())),
        ("dropped (sequence gaps in the file)", g("recording", "dropped_by_sequence", fmt="{:d}")),
        ("sent before the first recorded (sequence numbers)", g("recording", "before_first", fmt="{:d}")),
        ("dropped (recorder's count)", g("recording", "recorder", "dropped", fmt="{:d}")),
        ("clock", g("recording", "recorder", "clock")),
        ("messages that did not decode (skipped)", lambda r: ", ".join(
            f"{t}: {n}" for t, n in r["recording"].get("undecodable", {}).items()) or "0"),
    ])
    if has("telemetry"):
        _telemetry_table(table, g)
    n_steps = max((len(r.get("steps", [])) for r in results), default=0)
    rows = []
    for i in range(min(n_steps, 12)):
        def step(key, i=i, fmt="{:.4g}", scale=1.0):
            return lambda r: _f(r["steps"][i].get(key), fmt, scale) if i < len(r.get("steps", [])) else "-"
        rows += [(f"step {i + 1}: t [s], {'from -> to'}", lambda r, i=i: (
                    f"{r['steps'][i]['t_step_s']:.2f}: {r['steps'][i]['from_rad']:.3g} -> "
                    f"{r['steps'][i]['to_rad']:.3g}") if i < len(r.get("steps", [])) else "-"),
                 (f"step {i + 1}: rise time [s]", step("rise_time_s")),
                 (f"step {i + 1}: settling time [s] ({results[0]['options']['settling_band']:.0%})",
                  step("settling_time_s")),
                 (f"step {i + 1}: overshoot [%]", step("overshoot_pct", fmt="{:.3g}")),
                 (f"step {i + 1}: steady-state error [mrad]", step("ss_error_rad", fmt="{:.3g}", scale=1e3))]
    if n_steps > 12:
        rows.append(("further steps", lambda r: f"{max(0, len(r['steps']) - 12)} more in report.json"))
    if has("steps"):
        table("Steps", rows)
    if has("tracking") or has("fin"):
        _fin_table(table, g)
    if has("spectrum"):
        cut = results[0]["options"]["cutoff_hz"]
        table(f"Oscillation (energy above {cut:g} Hz, analysis.metrics)", [
            ("pitch-rate energy [(rad/s)^2 s]", g("spectrum", "rate", "energy")),
            ("pitch-rate dominant frequency [Hz]", g("spectrum", "rate", "dominant_hz")),
            ("fin-command energy [rad^2 s]", g("spectrum", "command", "energy")),
            ("fin-command dominant frequency [Hz]", g("spectrum", "command", "dominant_hz")),
        ])
    if has("timing"):
        _timing_table(table, g)
    left = [f"- {r['label']}: {name}: {why}" for r in results for name, why in r.get("omitted", {}).items()]
    if left:
        lines += ["## Left out (the log does not have what they need)", "", *left, ""]
    notes = [f"- {r['label']}: {n}" for r in results for n in r["notes"] if ": left out: " not in n]
    if notes:
        lines += ["## Notes", "", *notes, ""]
    lines += ["## Plots", ""] + [f"![{n[:-4]}]({n})" for n in images] + [""]
    lines += ["Definitions: `dmpc_pitch/analysis/metrics.py` (steps, fins, oscillation), "
              "`dmpc_pitch/analysis/flight.py` (timing, latency) and "
              "`dmpc_pitch/analysis/telemetry_review.py` (the telemetry rules). Times: Imu header "
              "stamps; unstamped topics at their send times, or in a sim-time recording at their "
              "sample times (sequence numbers); see docs/recording.md.", ""]
    return "\n".join(lines)


def _telemetry_table(table, g) -> None:
    def refused(r):
        t = r.get("telemetry") or {}
        if "refused" not in t:
            return "-"
        return ", ".join(f"{k} {v}" for k, v in t["refused"].items()) or "none"

    def gaps(r):
        gp = (r.get("telemetry") or {}).get("gaps")
        if not gp:
            return "-"
        if not gp["count"]:
            return f"none (> {gp['threshold_ms']:.3g} ms)"
        return (f"{gp['count']} (> {gp['threshold_ms']:.3g} ms); longest {gp['longest_ms']:.4g} ms "
                f"at {gp['longest_at_s']:.2f} s")

    table("Telemetry (the Imu stream, and what the controller's rules did to each sample)", [
        ("topic", g("telemetry", "topic")),
        ("samples", g("telemetry", "samples", fmt="{:d}")),
        ("rate [Hz] (delivered / source)", lambda r: "{} / {}".format(
            g("telemetry", "rate_hz", fmt="{:.4g}")(r), g("telemetry", "source_rate_hz", fmt="{:.4g}")(r))),
        ("interval p1 / p50 / p99 [ms]", lambda r: " / ".join(
            g("telemetry", "interval_ms", k, fmt="{:.4g}")(r) for k in ("p1", "p50", "p99"))),
        ("interval max [ms]", g("telemetry", "interval_ms", "max", fmt="{:.4g}")),
        ("gaps", gaps),
        ("log time - stamp: min / median / max [s]", lambda r: " / ".join(
            g("telemetry", "clock_offset_s", k, fmt="{:.6g}")(r) for k in ("min", "median", "max"))),
        ("rules of", lambda r: "{} ({})".format(g("telemetry", "rules", "controller")(r), ", ".join(
            (r.get("telemetry") or {}).get("rules", {}).get("config", [])))),
        ("accepted", g("telemetry", "accepted", fmt="{:d}")),
        ("refused, by reason", refused),
        ("did not decode", g("telemetry", "undecodable", fmt="{:d}")),
        ("law ticks / held ticks (at the law's Ts)", lambda r: "{} / {}".format(
            g("telemetry", "law_ticks", fmt="{:d}")(r), g("telemetry", "held_ticks", fmt="{:d}")(r))),
        ("samples between ticks (faster than the law)", g("telemetry", "between_ticks", fmt="{:d}")),
        ("watchdog trips / too-slow trips", lambda r: "{} / {}".format(
            g("telemetry", "watchdog_trips", fmt="{:d}")(r),
            g("telemetry", "rate_low_trips", fmt="{:d}")(r))),
        ("ticks at the safe value", g("telemetry", "failsafe_ticks", fmt="{:d}")),
        ("time base resyncs", g("telemetry", "stamp_resyncs", fmt="{:d}")),
    ])


def _fin_table(table, g) -> None:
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


def _timing_table(table, g) -> None:
    def lat(keys, which):
        def get(r):
            if ((r.get("recording") or {}).get("recorder") or {}).get("clock") == "sim":
                return "sim time: not measured"
            return " / ".join(g("timing", which, k)(r) for k in keys)
        return get

    table("Timing", [
        ("controller period p50 / p99 [ms]", lambda r: "{} / {}".format(
            g("timing", "command_period", "p50_ms")(r), g("timing", "command_period", "p99_ms")(r))),
        ("controller period max [ms]", g("timing", "command_period", "max_ms")),
        ("controller missed ticks", g("timing", "command_period", "missed_ticks", fmt="{:d}")),
        ("sensor period p50 / p99 [ms]", lambda r: "{} / {}".format(
            g("timing", "sensor_period", "p50_ms")(r), g("timing", "sensor_period", "p99_ms")(r))),
        ("sensor missed ticks", g("timing", "sensor_period", "missed_ticks", fmt="{:d}")),
        ("sensor stamp -> command sent p50 / p99 / max [ms]",
         lat(("p50_ms", "p99_ms", "max_ms"), "latency_to_command_sent")),
        ("sensor stamp -> command received p50 / p99 [ms]",
         lat(("p50_ms", "p99_ms"), "latency_to_command_received")),
        ("commands answering no new sample (watchdog, before / after the loop)",
         g("timing", "latency_to_command_sent", "commands_without_new_sample", fmt="{:d}")),
    ])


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
def summary_line(num: dict) -> str:
    """One line per recording for the terminal: the step response, or the telemetry review."""
    parts = []
    if "steps" in num:
        st = num["steps"][0] if num["steps"] else {}
        parts.append(f"{len(num['steps'])} steps; first: rise {_f(st.get('rise_time_s'))} s, settling "
                     f"{_f(st.get('settling_time_s'))} s, overshoot {_f(st.get('overshoot_pct'))} %; "
                     f"tracking RMS {_f(num['tracking']['rms_rad'], scale=1e3)} mrad")
    tel = num.get("telemetry")
    if tel and "fin" not in num:                 # not this package's loop: the telemetry review
        iv = tel.get("interval_ms") or {}
        refused = ", ".join(f"{k} {v}" for k, v in (tel.get("refused") or {}).items()) or "none"
        parts.append(f"telemetry {tel.get('samples', 0)} samples at {_f(tel.get('rate_hz'))} Hz, intervals "
                     f"p1/p50/p99 {_f(iv.get('p1'))}/{_f(iv.get('p50'))}/{_f(iv.get('p99'))} ms, "
                     f"{(tel.get('gaps') or {}).get('count', 0)} gaps; accepted {tel.get('accepted', 0)}, "
                     f"refused: {refused}; held ticks {tel.get('held_ticks', 0)}, watchdog trips "
                     f"{tel.get('watchdog_trips', 0)}")
    parts.append(f"dropped {num['recording']['dropped_by_sequence']}")
    if num.get("omitted"):
        parts.append("left out: " + ", ".join(num["omitted"]))
    return f"{num['label']}: " + "; ".join(parts)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recordings", nargs="+", help="recordings (two or more: side by side): an .mcap "
                        "file, a rosbag2 directory (MCAP or sqlite3), a .db3 file or a PX4 ULog .ulg")
    parser.add_argument("-o", "--out", help="output directory (default: out/report_<first stem>)")
    parser.add_argument("--label", action="append", help="label per recording (repeat)")
    d = AnalysisOptions()
    for f in fields(AnalysisOptions):
        if f.name == "label":
            continue
        if isinstance(getattr(d, f.name), bool):
            parser.add_argument("--" + f.name.replace("_", "-"), dest=f.name, action="store_true",
                                help="a PX4 ULog cut short: read its complete messages"
                                if f.name == "allow_truncated" else None)
            continue
        if f.name == "controller":
            parser.add_argument("--controller", choices=("dmpc", "compensator"), default=d.controller,
                                help="whose telemetry rules (params file) review the Imu samples "
                                "(default dmpc)")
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
        return 2
    except Exception as exc:            # damaged input the reader did not foresee: still one line
        if args.debug:
            raise
        print(f"analyze: cannot analyse {', '.join(args.recordings)}: {type(exc).__name__}: {exc}",
              file=sys.stderr)
        return 2
    for num in r["results"]:
        print(summary_line(num))
    print(f"wrote {r['report']}, {r['json']} and {len(r['images'])} plots"
          + (f"; {out / 'report.html'}" if args.html else ""))
    return 0
