"""Nonlinear body eq. (1)-(8): linearization vs eq. (10), small/large signals, step size, closed loop."""

import math

import numpy as np
import pytest
import scipy.integrate

from dmpc_pitch.config.scenario import LoopParams, Scenario
from dmpc_pitch.core.body_linear import LinearBody, coefficients
from dmpc_pitch.core.body_nonlinear import (
    NonlinearBody,
    NonlinearBodyParams,
    constants,
    drag_corrected_coefficients,
    full_vs_short_period,
    linearization_report,
    linearize,
    short_period_coefficients,
    state_derivative,
)
from dmpc_pitch.core.lti import LTIBlock, StateSpace
from dmpc_pitch.core.params import ParameterError, RocketParams, TimingParams
from dmpc_pitch.sim.closed_loop import make_body, simulate

P = RocketParams()
DERIVED = dict(a1_sign="linearized", b1_reading="CLdelta")
CORNERS = [(1.0, 1.0), (0.6, 0.6), (1.4, 1.4), (0.6, 1.4), (1.4, 0.6)]


def coeffs(c):
    return np.array([c.a1, c.a0, c.b1, c.b0])


# --------------------------------------------------------------------------------------
# (a) numerical linearization vs eq. (10)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize("a, d", CORNERS)
@pytest.mark.parametrize("rho", [1.225, 0.9])
def test_linearization_without_drag_is_eq10_with_derived_readings(a, d, rho):
    p = RocketParams(CD=0.0, rho_kg_m3=rho, **DERIVED).varied(a, d)
    np.testing.assert_allclose(coeffs(short_period_coefficients(p)), coeffs(coefficients(p)), rtol=1e-12)


@pytest.mark.parametrize("a, d", CORNERS)
def test_printed_b1_is_the_linearization_times_CLalpha_over_CLdelta(a, d):
    p = P.varied(a, d)
    b1_num = short_period_coefficients(p).b1
    b1_printed = coefficients(p.replace(b1_reading="CLalpha")).b1
    assert b1_printed / b1_num == pytest.approx(p.CLalpha / p.CLdelta, rel=1e-12)
    assert b1_printed / b1_num == pytest.approx(23.5 * a / (3.0197 * d), rel=1e-12)


def test_printed_a1_sign_is_alpha_with_minus_q_lcp():
    p = RocketParams(CD=0.0)
    minus = short_period_coefficients(p, NonlinearBodyParams(alpha_q_sign="-"))
    plus = short_period_coefficients(p, NonlinearBodyParams(alpha_q_sign="+"))
    assert minus.a1 == pytest.approx(coefficients(p.replace(a1_sign="printed")).a1, rel=1e-12)
    assert plus.a1 == pytest.approx(coefficients(p.replace(a1_sign="linearized")).a1, rel=1e-12)
    # the sign moves a1 only: the lcp term of w' cancels out of a0, b1, b0
    np.testing.assert_allclose(coeffs(minus)[1:], coeffs(plus)[1:], rtol=1e-12)


def test_drag_shifts_a1_by_qSCD_over_mu_and_b0_through_CLalpha_plus_CD():
    p = RocketParams(**DERIVED)
    num, eq10 = short_period_coefficients(p), coefficients(p)
    qS = p.q_Pa * p.S_m2
    assert num.a1 - eq10.a1 == pytest.approx(qS * p.CD / (p.m_kg * p.u_m_s), rel=1e-10)
    assert num.a0 == pytest.approx(eq10.a0, rel=1e-12)
    assert num.b1 == pytest.approx(eq10.b1, rel=1e-12)
    # b0 = q^2 S^2 CLdelta ((CLalpha + CD) lc + CMalpha l) / (m u Iy)
    b0 = (qS ** 2 * p.CLdelta * ((p.CLalpha + p.CD) * p.lc_m + p.CMalpha * p.l_m)
          / (p.m_kg * p.u_m_s * p.Iy_kg_m2))
    assert num.b0 == pytest.approx(b0, rel=1e-12)
    np.testing.assert_allclose(coeffs(num), coeffs(drag_corrected_coefficients(p)), rtol=1e-12)
    assert 0.005 < num.a1 / eq10.a1 - 1.0 < 0.02          # the size docs/nonlinear_model.md states


@pytest.mark.parametrize("gravity", [False, True])
@pytest.mark.parametrize("thrust", ["trim", "none"])
def test_u_and_theta_do_not_feed_the_short_period_at_trim(gravity, thrust):
    bp = NonlinearBodyParams(gravity=gravity, thrust=thrust)
    A, B, _ = linearize(P, bp)
    assert np.all(A[1:3, [0, 3]] == 0.0)                  # w', Q' do not see u, Theta
    assert B[0] == 0.0 and B[3] == 0.0
    assert full_vs_short_period(P, bp) < 1e-12
    assert A[0, 3] == pytest.approx(-P.g_m_s2 if gravity else 0.0)   # gravity only in u'
    assert A[0, 0] == pytest.approx(-P.rho_kg_m3 * P.u_m_s * P.S_m2 * P.CD / P.m_kg, rel=1e-12)


def test_complex_step_jacobian_matches_central_differences():
    x0 = np.array([70.0, 3.0, 0.2, 0.1])                  # off trim: every term is active
    bp = NonlinearBodyParams(gravity=True)
    A, B, _ = linearize(P, bp, x0=x0, delta0=0.02)
    c = constants(P, bp)
    f = lambda x, d: np.array(state_derivative(tuple(x), d, c))  # noqa: E731
    for j in range(4):
        h = 1e-6 * max(1.0, abs(x0[j]))
        e = np.eye(4)[j] * h
        fd = (f(x0 + e, 0.02) - f(x0 - e, 0.02)) / (2 * h)
        np.testing.assert_allclose(A[:, j], fd, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(B, (f(x0, 0.02 + 1e-7) - f(x0, 0.02 - 1e-7)) / 2e-7, rtol=1e-6, atol=1e-8)


def test_trim_balance():
    c = constants(P, NonlinearBodyParams())
    x0 = (P.u_m_s, 0.0, 0.0, 0.0)
    assert np.allclose(state_derivative(x0, 0.0, c), 0.0, atol=1e-13)
    drag = P.q_Pa * P.S_m2 * P.CD
    du, *_ = state_derivative(x0, 0.0, constants(P, NonlinearBodyParams(thrust="none")))
    assert du == pytest.approx(-drag / P.m_kg)
    _, dw, _, _ = state_derivative(x0, 0.0, constants(P, NonlinearBodyParams(gravity=True)))
    assert dw == pytest.approx(P.g_m_s2)


def test_body_forces_are_lift_normal_and_drag_along_the_flow():
    """Eq. (3) as geometry: drag opposes the flow at the cp, lift is normal to it."""
    c = constants(P, NonlinearBodyParams(thrust="none"))
    u, w, Q, Th = 60.0, 12.0, 0.3, 0.0
    du, dw, dQ, _ = state_derivative((u, w, Q, Th), 0.0, c)
    F = np.array([(du + Q * w) * P.m_kg, (dw - Q * u) * P.m_kg])  # eq. (1) solved for FX, FZ
    alpha = math.atan((w + Q * P.lcp_m) / u)
    q = 0.5 * P.rho_kg_m3 * (u * u + w * w)
    flow = np.array([math.cos(alpha), math.sin(alpha)])
    normal = np.array([-math.sin(alpha), math.cos(alpha)])
    assert F @ flow == pytest.approx(-q * P.S_m2 * P.CD, rel=1e-12)
    assert F @ normal == pytest.approx(-q * P.S_m2 * P.CLalpha * alpha, rel=1e-12)
    assert dQ * P.Iy_kg_m2 == pytest.approx(q * P.S_m2 * P.l_m * P.CMalpha * alpha, rel=1e-12)


def test_report_rows_say_which_reading_matches():
    rows = {(r["coefficient"], r["reading"]): r for r in linearization_report(P)}
    assert abs(rows[("b1", "CLdelta")]["rel_diff"]) < 1e-12
    assert rows[("b1", "CLalpha")]["rel_diff"] == pytest.approx(P.CLdelta / P.CLalpha - 1.0, rel=1e-10)
    assert abs(rows[("a1", "linearized")]["rel_diff_CD0"]) < 1e-12
    assert abs(rows[("a1", "printed")]["rel_diff_CD0"]) > 1e-2
    for r in rows.values():
        assert r["numerical"] == pytest.approx(r["explained"], rel=1e-12)


# --------------------------------------------------------------------------------------
# (b) small signals match LinearBody, large ones depart
# --------------------------------------------------------------------------------------
def doublet_runs(p, amplitude, bodies, dt_s=0.001, duration_s=6.0):
    dt_ns, n = int(round(dt_s * 1e9)), int(round(duration_s / dt_s))
    out = [np.empty((n, 2)) for _ in bodies]
    for k in range(1, n + 1):
        t = k * dt_s
        d = amplitude if 0.5 <= t < 1.5 else (-amplitude if 1.5 <= t < 2.5 else 0.0)
        for y, b in zip(out, bodies, strict=True):
            y[k - 1] = b.step(k * dt_ns, d)
    return out


def departure(p, amplitude):
    yn, yl = doublet_runs(p, amplitude, [NonlinearBody(p), LinearBody(p)])
    return float(np.max(np.abs(yn - yl)) / np.max(np.abs(yl)))


def test_small_doublet_matches_linear_body_and_large_departs():
    p = RocketParams(CD=0.0, **DERIVED)
    small, mid, large = departure(p, 1e-4), departure(p, 1e-3), departure(p, 0.05)
    assert small < 1e-6
    assert large > 3e-3                                   # at the fin limit the body is nonlinear
    assert 50.0 < mid / small < 200.0                     # odd symmetric: departure ~ amplitude^2


def test_small_doublet_with_drag_matches_the_jacobian_not_printed_eq10():
    A, B, _ = linearize(P)
    jac = LTIBlock(StateSpace(A, B[:, None], np.eye(4)[[2, 3]], np.zeros((2, 1))), hold="foh")

    class Jac:
        def step(self, t_ns, d):
            return jac.step(t_ns, d)

    yn, yj, yl = doublet_runs(P, 1e-4, [NonlinearBody(P), Jac(), LinearBody(P)])
    assert np.max(np.abs(yn - yj)) / np.max(np.abs(yj)) < 1e-6
    assert np.max(np.abs(yn - yl)) / np.max(np.abs(yl)) > 1e-3   # drag + the a1 sign


# --------------------------------------------------------------------------------------
# (c) the result does not depend on the physics step
# --------------------------------------------------------------------------------------
def ramp_input(t_s):
    """Piecewise linear with breakpoints every 10 ms: every step size below sees it exactly."""
    k = np.floor(t_s / 0.01 + 1e-9)
    v = lambda i: 0.04 * np.sin(0.7 * i * 0.01) * (i * 0.01 < 3.0)  # noqa: E731
    return v(k) + (v(k + 1) - v(k)) * (t_s / 0.01 - k)


def run_open_loop(dt_s, bp=None, duration_s=4.0):
    b = NonlinearBody(P, bp)
    dt_ns = int(round(dt_s * 1e9))
    n = int(round(duration_s / dt_s))
    per = int(round(0.01 / dt_s)) if dt_s < 0.01 else 1
    y = []
    for k in range(1, n + 1):
        b.step(k * dt_ns, float(ramp_input(k * dt_s)))
        if k % per == 0:
            y.append((*b.x,))
    return np.array(y)


def test_step_size_independent_for_the_same_input():
    y10, y1, y05 = run_open_loop(0.01), run_open_loop(0.001), run_open_loop(0.0005)
    scale = np.max(np.abs(y1), axis=0)
    np.testing.assert_allclose(y10 / scale, y1 / scale, atol=1e-10, rtol=0)
    np.testing.assert_allclose(y05 / scale, y1 / scale, atol=1e-10, rtol=0)


def test_rk4_agrees_with_an_independent_ode_solver():
    """DOP853 interval by interval (the input has a kink every 10 ms; one long call loses accuracy there)."""
    c = constants(P, NonlinearBodyParams())
    x, ref = [P.u_m_s, 0.0, 0.0, 0.0], []
    for i in range(400):
        sol = scipy.integrate.solve_ivp(lambda t, x: state_derivative(tuple(x), float(ramp_input(t)), c),
                                        (i * 0.01, (i + 1) * 0.01), x, method="DOP853",
                                        rtol=1e-12, atol=1e-14)
        x = sol.y[:, -1]
        ref.append(x)
    y = run_open_loop(0.001)
    scale = np.max(np.abs(y), axis=0)
    np.testing.assert_allclose(y / scale, np.array(ref) / scale, atol=1e-11, rtol=0)
    assert np.max(np.abs(y[:, 1])) > 1.0                  # the input was large: w in m/s


def test_closed_loop_half_and_one_ms_agree_like_the_linear_body():
    def diff(body):
        r = [simulate(Scenario(loop=LoopParams(controller="compensator", body=body),
                               timing=TimingParams(physics_rate_hz=1.0 / dt)),
                      duration_s=10.0) for dt in (0.001, 0.0005)]
        return np.max(np.abs(r[0].pitch_rad - r[1].pitch_rad))

    d_nl, d_lin = diff("nonlinear"), diff("linear")
    assert d_nl < 1e-5                                     # 1e-4 of the 0.1 rad step
    assert d_nl < 1.2 * d_lin + 1e-9                       # the body adds no step dependence


# --------------------------------------------------------------------------------------
# (d) the closed loop around the nonlinear body
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=["dmpc", "compensator"])
def loops(request):
    run = lambda body: simulate(Scenario(loop=LoopParams(controller=request.param, body=body)))  # noqa: E731
    return run("nonlinear"), run("linear")


def test_closed_loop_converges_on_the_nonlinear_body(loops):
    nl, lin = loops
    assert nl.pitch_rad[-1] == pytest.approx(0.1, abs=2e-4)
    assert np.ptp(nl.pitch_rad[nl.t_s > 45.0]) < 1e-3
    assert np.all(np.abs(nl.command_rad) <= 0.05)
    diff = np.max(np.abs(nl.pitch_rad - lin.pitch_rad))
    assert 1e-5 < diff < 1e-2                              # a different plant, the same behaviour


def test_make_body_builds_the_nonlinear_block():
    assert isinstance(make_body(Scenario(loop=LoopParams(body="nonlinear"))), NonlinearBody)


# --------------------------------------------------------------------------------------
# interface and errors
# --------------------------------------------------------------------------------------
def test_reset_and_interface_like_linear_body():
    b = NonlinearBody(P)
    b.reset(t_ns=5_000_000, pitch_rad=0.2)
    assert b.output() == (0.0, 0.2)
    rate, pitch = b.step(6_000_000, 0.0)
    assert rate == 0.0 and pitch == pytest.approx(0.2, abs=1e-15)   # trimmed: stays put
    with pytest.raises(ValueError, match="backwards"):
        b.step(1_000_000, 0.0)


@pytest.mark.parametrize("field, value", [("max_substep_s", 0.0), ("thrust", "full"),
                                          ("gravity", 1), ("alpha_q_sign", "plus")])
def test_bad_options_name_the_field(field, value):
    with pytest.raises(ParameterError, match=f"NonlinearBodyParams.{field}"):
        NonlinearBodyParams(**{field: value})
