"""Step, fin and oscillation metrics: pure functions on numpy arrays.

Used by the paper reproduction (``dmpc_pitch.repro``) and by the recording analysis, so
they take plain time and signal arrays (seconds, radians) and return plain dicts of
floats. Definitions (stated once here, cited by the reports):

- rise time: 10 % to 90 % of the step, python-control ``step_info`` on the shifted data;
- settling time: from the step to the last entry into the +-2 % band of the step size
  around the reference (``step_info``; NaN if the last sample is outside the band);
- overshoot / undershoot: % of the step size beyond the reference / on the wrong side
  of the start (``step_info``);
- steady-state error: reference minus the mean of the signal over the last
  ``ss_window_s`` of the record (default: the last 10 % of the time after the step);
- fin total variation: sum |u(k+1) - u(k)|; time at the limit: time with
  |u| >= limit (1 - tol_frac), each sample counting for its own sample interval;
- oscillation energy: the energy int x_hp(t)^2 dt of the part of x above a cut-off
  frequency, from the boxcar periodogram (Parseval: exact for the record as given).

Non-uniform time stamps (recordings) are resampled onto a uniform grid at the median
interval before spectral measures (``uniform``).
"""

from __future__ import annotations

import math

import control as ct
import numpy as np
import scipy.signal

#: Cut-off of the pitch-rate oscillation measure [Hz]. The body's own resonance is
#: about 0.31 Hz (1.92 rad/s at rho = 1.225); the compensator's oscillation seen in the
#: closed loop (nominal and at the +-40 % corners) sits at 1.5-1.7 Hz, and the actuator
#: (14 Hz) and sensor (27 Hz) are far above. 1 Hz separates the two: it is above 3x the
#: body resonance and below the compensator's oscillation. ``dmpc-pitch reproduce``
#: prints the measured oscillation frequencies that justify it.
OSCILLATION_CUTOFF_HZ = 1.0

#: Relative tolerance for "at the fin limit": |u| >= limit (1 - tol).
LIMIT_TOL_FRAC = 1e-3


def _arrays(t_s, x, name: str = "signal"):
    t = np.asarray(t_s, dtype=float).ravel()
    y = np.asarray(x, dtype=float).ravel()
    if t.size != y.size:
        raise ValueError(f"t_s and {name}: expected arrays of the same length ({t.size} != {y.size})")
    if t.size < 2:
        raise ValueError(f"{name}: expected at least 2 samples, got {t.size}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ValueError(f"t_s and {name}: expected finite values (found NaN or inf)")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t_s: expected strictly increasing times")
    return t, y


# --------------------------------------------------------------------------------------
# Step response
# --------------------------------------------------------------------------------------
def step_metrics(t_s, y, y_final_ref: float, y_initial: float = 0.0, t_step_s: float = 0.0,
                 settling_band: float = 0.02, ss_window_s: float | None = None) -> dict:
    """Step-response metrics of ``y`` for a reference step ``y_initial -> y_final_ref`` at ``t_step_s``.

    Only samples at or after the step are used; times in the result are measured from
    the step. Keys: ``rise_time_s`` (10-90 %), ``settling_time_s`` (``settling_band``
    of the step size), ``overshoot_pct``, ``undershoot_pct``, ``peak_time_s``,
    ``ss_error`` (reference minus mean over the last ``ss_window_s``, same unit as y),
    ``ss_window_s``, ``final_value`` (that mean) and ``settled`` (inside the band over
    the whole steady-state window). Quantities that are not reached are NaN.
    """
    t, y = _arrays(t_s, y, "y")
    step = float(y_final_ref) - float(y_initial)
    if not (math.isfinite(step) and step != 0.0):
        raise ValueError(f"y_final_ref - y_initial = {step!r}: expected a non-zero finite step")
    keep = t >= t_step_s - 1e-12
    if np.count_nonzero(keep) < 2:
        raise ValueError(f"t_step_s = {t_step_s!r}: expected at least 2 samples after the step")
    tt, e = t[keep] - t_step_s, (y[keep] - y_initial) / step      # normalized: 0 -> 1
    span = tt[-1] - tt[0]
    window = 0.1 * span if ss_window_s is None else float(ss_window_s)
    if not (0.0 < window <= span + 1e-12):
        raise ValueError(f"ss_window_s = {ss_window_s!r}: expected a value in (0, {span:g}] s")
    tail = tt >= tt[-1] - window
    final = float(np.mean(e[tail]))
    out = dict(rise_time_s=math.nan, settling_time_s=math.nan, overshoot_pct=0.0,
               undershoot_pct=0.0, peak_time_s=float(tt[np.argmax(e)]),
               ss_error=float(step * (1.0 - final)), ss_window_s=float(window),
               final_value=float(y_initial + step * final),
               settled=bool(np.all(np.abs(e[tail] - 1.0) < settling_band)))
    if np.any(e >= 0.9):
        info = ct.step_info(e, tt, final_output=1.0, SettlingTimeThreshold=settling_band)
        out.update(rise_time_s=info["RiseTime"], settling_time_s=info["SettlingTime"],
                   overshoot_pct=info["Overshoot"], undershoot_pct=info["Undershoot"])
    else:                                   # never reaches 90 %: no rise, no settling
        out["undershoot_pct"] = float(max(0.0, -100.0 * np.min(e)))
    return out


# --------------------------------------------------------------------------------------
# Fin command
# --------------------------------------------------------------------------------------
def fin_metrics(t_s, command_rad, limit_rad: float, tol_frac: float = LIMIT_TOL_FRAC) -> dict:
    """Total variation, time at the limit and peak of a fin command.

    Keys: ``total_variation_rad`` (sum |du|), ``time_at_limit_s`` (samples with
    |u| >= limit (1 - tol_frac), each weighted by its interval to the next sample; the
    last one by the median interval), ``fraction_at_limit`` (of the record's length)
    and ``max_abs_rad``.
    """
    t, u = _arrays(t_s, command_rad, "command_rad")
    if not (limit_rad > 0.0 and math.isfinite(limit_rad)):
        raise ValueError(f"limit_rad = {limit_rad!r}: expected a finite value > 0")
    if not 0.0 <= tol_frac < 1.0:
        raise ValueError(f"tol_frac = {tol_frac!r}: expected a value in [0, 1)")
    dt = np.diff(t)
    weights = np.append(dt, np.median(dt))
    at = np.abs(u) >= limit_rad * (1.0 - tol_frac)
    time_at = float(np.sum(weights[at]))
    return dict(total_variation_rad=float(np.sum(np.abs(np.diff(u)))), time_at_limit_s=time_at,
                fraction_at_limit=time_at / float(np.sum(weights)),
                max_abs_rad=float(np.max(np.abs(u))))


# --------------------------------------------------------------------------------------
# Oscillation (spectra)
# --------------------------------------------------------------------------------------
def uniform(t_s, x):
    """``(dt_s, x)`` on a uniform grid: as given if the steps agree to 1e-6, else interpolated."""
    t, y = _arrays(t_s, x, "x")
    dt = np.diff(t)
    step = float(np.median(dt))
    if np.max(np.abs(dt - step)) <= 1e-6 * step:
        return step, y
    grid = t[0] + step * np.arange(int(np.floor((t[-1] - t[0]) / step + 1e-9)) + 1)
    return step, np.interp(grid, t, y)


def spectrum(t_s, x, method: str = "welch", segment_s: float | None = None):
    """One-sided power spectral density of ``x``: ``(f_hz, psd)`` in [unit^2/Hz].

    ``method`` 'welch' (Hann segments of ``segment_s``, default a quarter of the record,
    for plotting) or 'periodogram' (boxcar, whole record: Parseval exact).
    """
    dt, y = uniform(t_s, x)
    fs = 1.0 / dt
    if method == "periodogram":
        return scipy.signal.periodogram(y, fs=fs, window="boxcar", detrend=False)
    if method == "welch":
        nper = y.size // 4 if segment_s is None else int(round(segment_s * fs))
        nper = max(8, min(nper, y.size))
        return scipy.signal.welch(y, fs=fs, nperseg=nper, detrend="constant")
    raise ValueError(f"method = {method!r}: expected 'welch' or 'periodogram'")


def oscillation_energy(t_s, x, f_above_hz: float = OSCILLATION_CUTOFF_HZ) -> float:
    """Energy int x_hp^2 dt of the part of ``x`` above ``f_above_hz`` [unit^2 s].

    From the boxcar periodogram of the record: sum of the PSD bins strictly above the
    cut-off times the bin width times the record length. By Parseval the total over all
    bins is int x^2 dt, so a sinusoid A sin(2 pi f t) over T seconds gives A^2 T / 2
    when f > f_above_hz and 0 otherwise. Energy, not power: a decaying transient gives
    a value that does not shrink as the record gets longer.
    """
    if not (f_above_hz >= 0.0 and math.isfinite(f_above_hz)):
        raise ValueError(f"f_above_hz = {f_above_hz!r}: expected a finite value >= 0")
    dt, y = uniform(t_s, x)
    f, p = scipy.signal.periodogram(y, fs=1.0 / dt, window="boxcar", detrend=False)
    df = f[1] - f[0]
    return float(np.sum(p[f > f_above_hz]) * df * (y.size * dt))


def dominant_frequency_hz(t_s, x, f_above_hz: float = 0.0) -> float:
    """Frequency of the largest periodogram bin above ``f_above_hz`` [Hz], if it is a peak
    of the whole spectrum (above the bin below it); NaN if none. A spectrum that only
    decays has its largest bin of the band at the band's edge: that is no oscillation."""
    f, p = spectrum(t_s, x, method="periodogram")
    sel = np.flatnonzero(f > f_above_hz)
    if not sel.size or not np.any(p[sel] > 0.0):
        return math.nan
    k = int(sel[np.argmax(p[sel])])
    if k > 0 and not p[k] > p[k - 1]:
        return math.nan
    return float(f[k])
