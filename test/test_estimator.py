"""The DMPC's estimator (core/estimator.py): off is the paper's law bit for bit, the linear
form equals the law written with the design's matrices, the poles are where they are put,
the Kalman gain is python-control's, the loop stays offset-free, the model's lightly damped
pole leaves the closed loop, and a run-time change is bumpless."""

import numpy as np
import pytest

from dmpc_pitch.analysis.margins import (
    closed_loop_poles,
    excited_poles,
    feedback_part,
    law_controller,
    plant_matrices,
)
from dmpc_pitch.config.scenario import Scenario
from dmpc_pitch.core.dmpc import DMPC, DMPCDesignError, linear_form
from dmpc_pitch.core.estimator import corrected_form, desired_poles
from dmpc_pitch.core.laws import design_for_rocket
from dmpc_pitch.core.params import ActuatorParams, DMPCParams, ParameterError, RocketParams, SensorParams
from dmpc_pitch.core.reference import ReferenceParams
from dmpc_pitch.sim.batch import simulate_plants

TS = 0.01
ROCKET = RocketParams()
CORNERS = [ROCKET.varied(a, d) for a in (0.6, 1.4) for d in (0.6, 1.4)]


def _law(**kw):
    p = DMPCParams(Tr_s=0.4, H=3, **kw)
    return DMPC(design_for_rocket(ROCKET, p, TS), 0.05, p)


def _inputs(n=400, seed=3):
    return np.random.default_rng(seed).normal(scale=[0.05, 0.05, 0.3], size=(n, 3))


def test_estimator_none_and_zero_gain_are_the_papers_law_bit_for_bit():
    """The estimator adds a correction and changes nothing else: a design with it, stripped of
    it, has the very gains and matrices of the paper's design (none), and a zero gain gives
    the form back as it is. With it, the law differs (the checks above could not pass by
    the estimator doing nothing)."""
    import dataclasses

    paper = _law()
    assert paper.design.estimator is None
    with_est = _law(estimator="poles")
    stripped = dataclasses.replace(with_est.design, estimator=None)
    a, b = linear_form(paper.design), linear_form(stripped)
    for k in ("L", "d", "M", "N", "E"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k                # exact
    assert (stripped.Kd, list(stripped.Kxm1)) == (paper.design.Kd, list(paper.design.Kxm1))
    assert corrected_form(a, np.zeros(a.p), np.ones(a.p)) is a
    fresh = DMPC(paper.design, 0.05, paper.params)
    u_paper = [fresh.step(0, w, y, q) for w, y, q in _inputs()]
    u_est = [with_est.step(0, w, y, q) for w, y, q in _inputs()]
    assert np.max(np.abs(np.array(u_est) - np.array(u_paper))) > 1e-6


@pytest.mark.parametrize("kw", [dict(estimator="poles"), dict(estimator="kalman", estimator_ratio_s2=1e4),
                                dict(estimator="poles", model_error_filter_s=0.5),
                                dict(estimator="poles", model_delay_s=0.02),
                                dict(estimator="poles", model_delay_s=0.0),
                                dict(estimator="poles", realization="observable")])
def test_linear_form_equals_the_law_written_with_the_design(kw):
    fast, slow = _law(**kw), _law(**kw)
    for w, y, q in _inputs():
        u1 = fast.step(0, w, y, q)
        u2 = slow.step_reference(w, y, q)
        assert u1 == pytest.approx(u2, rel=1e-9, abs=1e-12)
        assert np.allclose(fast.state(), slow.state(), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("omega, zeta", [(3.0, 0.7), (10.0, 1.3), (0.8, 0.4)])
def test_placed_poles_are_the_estimators_error_dynamics(omega, zeta):
    d = _law(estimator="poles", estimator_omega_rad_s=omega, estimator_zeta=zeta).design
    est = d.estimator
    got = np.sort_complex(np.linalg.eigvals(d.Ad @ (np.eye(d.n) - np.outer(est.Ld, est.Cq))))
    want = np.sort_complex(desired_poles(d.n, omega, zeta, TS))
    assert np.allclose(got, want, atol=1e-9)
    assert np.allclose(np.sort_complex(est.poles), want, atol=1e-9)


def test_kalman_gain_is_python_controls_dlqe():
    import control as ct

    ratio = 3e3
    d = _law(estimator="kalman", estimator_ratio_s2=ratio).design
    Bw = d.Bd_old + d.Bd_new
    Lp, _P, E = ct.dlqe(d.Ad, Bw[:, None], d.estimator.Cq[None, :], np.array([[ratio]]), np.eye(1))
    assert np.allclose(d.Ad @ d.estimator.Ld, Lp.ravel(), rtol=1e-8)     # dlqe gives the predictor gain
    assert np.allclose(np.sort_complex(d.estimator.poles), np.sort_complex(E), rtol=1e-8)


def test_the_correction_is_carried_over_the_model_delay():
    """A correction of the delayed model's state moves the undelayed model by its free
    response over the delay: the two models stay one model, tau apart."""
    import scipy.linalg

    d = _law(estimator="poles", model_delay_s=0.025).design
    from dmpc_pitch.core.estimator import coordinate_map

    T = coordinate_map(d.Ad, d.Cd, d.Am1, d.Cm1)
    assert np.allclose(T @ d.Ad, d.Am1 @ T) and np.allclose(d.Cm1 @ T, d.Cd)
    assert np.allclose(d.estimator.Lm, T @ scipy.linalg.expm(d.Ac * 0.025) @ d.estimator.Ld)
    # the undelayed model's output after the correction: the delayed one's, 25 ms later
    x = d.estimator.Ld
    y_undelayed = d.Cm1 @ d.estimator.Lm
    y_later = d.Cd @ scipy.linalg.expm(d.Ac * 0.025) @ x
    assert y_undelayed == pytest.approx(y_later, rel=1e-9)


def _closed_loop(dm: DMPCParams, rocket: RocketParams):
    sc = Scenario(dmpc=dm)
    ctrl = feedback_part(law_controller(sc.law().form))
    abc = plant_matrices(rocket, ActuatorParams(), SensorParams(), TS)
    return closed_loop_poles(abc, ctrl), excited_poles(abc, ctrl)[0]


def test_the_estimator_moves_the_slow_oscillatory_poles_of_the_loop():
    """Under a mismatch the loop's slowest poles without the estimator are the design model's
    lightly damped pair, moved by the mismatch (1.7-2.2 rad/s; at CLalpha, CLdelta x0.6 this
    fast design is unstable); with the estimator every corner is stable and its slowest pole
    decays faster. The realization of either law also holds the model's own pair exactly, in a
    mode that no response contains (the two models' difference): left out by excited_poles."""
    dm = DMPCParams(Tr_s=0.4, H=3)
    model = np.linalg.eigvals(design_for_rocket(ROCKET, dm, TS).Ad)
    s = lambda p: np.log(p) / TS                                              # noqa: E731
    for rocket in CORNERS:
        every, off = _closed_loop(dm, rocket)
        _, on = _closed_loop(dm.replace(estimator="poles", estimator_omega_rad_s=3.0), rocket)
        assert all(np.min(np.abs(every - z)) < 1e-9 for z in model)         # in the realization
        assert all(np.min(np.abs(off - z)) > 1e-6 for z in model)           # not in a response
        slow_off, slow_on = s(off[np.argmax(np.abs(off))]), s(on[np.argmax(np.abs(on))])
        assert 1.5 < abs(slow_off.imag) < 2.5
        assert slow_on.real < -0.3 and slow_on.real < slow_off.real - 0.25
    _, off = _closed_loop(dm, ROCKET.varied(0.6, 0.6))
    assert np.max(np.abs(off)) > 1.0


def test_offset_free_at_every_corner_with_the_estimator():
    """A constant model error (the +-40 % corners) leaves no steady-state pitch error."""
    ref = ReferenceParams(kind="step", amplitude_rad=0.1, duration_s=30.0)
    sc = Scenario(reference=ref, dmpc=DMPCParams(Tr_s=0.4, H=3, estimator="poles", estimator_omega_rad_s=3.0))
    r = simulate_plants(sc, CORNERS, None, duration_s=30.0, fields=("pitch_rad", "rate_rad_s"))
    for b in range(len(CORNERS)):
        tail = r.pitch_rad[b][r.t_s > 25.0]
        assert np.max(np.abs(tail - 0.1)) < 1e-5, f"corner {b}: {np.max(np.abs(tail - 0.1)):.3g} rad"


def test_run_time_change_is_bumpless_and_a_bad_one_changes_nothing():
    law = _law()
    for w, y, q in _inputs(200):
        law.step(0, w, y, q)
    z = law.state()
    law.retune(law.params.replace(estimator="poles", estimator_omega_rad_s=5.0))
    assert law.state() == z                           # the state is carried
    assert law.design.estimator is not None and law.params.estimator == "poles"
    fresh = DMPC(law.design, 0.05, law.params)
    fresh._z = list(z)
    fresh.u_rad = law.u_rad
    for w, y, q in _inputs(50, seed=9):               # and the law is the new one from there on
        assert law.step(0, w, y, q) == fresh.step(0, w, y, q)
    before = (law.design, law.params, law.state())
    with pytest.raises(DMPCDesignError):
        law.retune(law.params.replace(estimator_omega_rad_s=1e-9 + 0.0, estimator_zeta=1e-6))
    with pytest.raises(ParameterError):
        law.retune(law.params.replace(H=7))               # not a run-time field
    assert (law.design, law.params, law.state()) == before


def test_estimator_parameters_are_checked():
    with pytest.raises(ParameterError, match="estimator"):
        DMPCParams(estimator="luenberger")
    with pytest.raises(ParameterError, match="estimator_zeta"):
        DMPCParams(estimator_zeta=0.0)


def test_a_scheduled_dmpc_carries_the_estimator():
    """At the flight condition it was designed for, the scheduled DMPC with the estimator is
    the fixed one (the table holds the estimator's form at every node)."""
    from dmpc_pitch.core.flight_condition import ScheduleParams
    from dmpc_pitch.core.laws import build_law
    from dmpc_pitch.core.scheduling import build_scheduled_law

    p = DMPCParams(Tr_s=0.5, H=3, estimator="poles", estimator_omega_rad_s=3.0)
    law = build_scheduled_law("dmpc", TS, 0.05, ScheduleParams(enabled=True), design_rocket=ROCKET, dmpc=p)
    fixed = build_law("dmpc", TS, 0.05, design_rocket=ROCKET, dmpc=p)
    plain = build_law("dmpc", TS, 0.05, design_rocket=ROCKET, dmpc=p.replace(estimator="none"))
    diff_fixed = diff_plain = 0.0
    for k, (w, y, q) in enumerate(_inputs(300)):
        t = k * 10_000_000
        law.flight.airspeed(t, ROCKET.u_m_s)
        law.flight.density(t, ROCKET.rho_kg_m3)
        u = law.step(t, w, y, q)
        diff_fixed = max(diff_fixed, abs(u - fixed.step(t, w, y, q)))
        diff_plain = max(diff_plain, abs(u - plain.step(t, w, y, q)))
    assert diff_fixed < 1e-10 and diff_plain > 1e-4
