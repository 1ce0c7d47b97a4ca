"""One control-law interface: both laws behave the same way where the interface says so."""

import math

import numpy as np
import pytest
import scipy.signal

from dmpc_pitch.core.compensator import rate_filter_tf
from dmpc_pitch.core.laws import ControlLaw, build_law
from dmpc_pitch.core.linear_law import LawInputError
from dmpc_pitch.core.params import CompensatorParams, DMPCParams, ParameterError

TS = 0.01
KINDS = ("dmpc", "compensator")


def law(kind, **kw):
    return build_law(kind, TS, 0.05, **kw)


@pytest.mark.parametrize("kind", KINDS)
def test_both_laws_are_control_laws(kind):
    assert isinstance(law(kind), ControlLaw)


@pytest.mark.parametrize("kind", KINDS)
def test_restart_is_an_equilibrium(kind):
    """At rest for a constant past input and constant measurements, the state stays."""
    c = law(kind)
    c.restart(0.02, 0.1, 0.3)
    z0 = np.array(c.state())
    f = c.form
    u = 0.02
    z1 = f.M @ z0 + f.N * u + f.E @ np.array([0.0, 0.1, 0.3])
    np.testing.assert_allclose(z1, z0, atol=1e-12)
    assert c.u_rad == pytest.approx(0.02)


@pytest.mark.parametrize("kind", KINDS)
def test_step_equals_the_state_space_of_its_form(kind):
    """Unsaturated, the kernel is the form's (A, B, C, D) system from [w, yp, q] to u."""
    c = law(kind)
    A, B, C, D = c.form.state_space()
    z = np.array(c.state())
    rng = np.random.default_rng(3)
    for _ in range(300):
        v = rng.uniform(-0.002, 0.002, 3)
        u = c.step(0, *v)
        assert abs(u) < 0.05
        assert u == pytest.approx(float((C @ z + D @ v)[0]), abs=1e-14)
        z = A @ z + B @ v


def test_compensator_is_eq_23_with_an_independent_filter():
    """u = Kp (w - theta) - Kr Gf(z) q, Gf discretized by scipy (Tustin) independently."""
    p = CompensatorParams()
    c = law("compensator", compensator=p)
    num, den = rate_filter_tf(p)
    nd, dd, _ = scipy.signal.cont2discrete((num, den), TS, method="bilinear")
    rng = np.random.default_rng(4)
    n = 200
    w, th, q = rng.uniform(-0.002, 0.002, (3, n))
    yf = scipy.signal.lfilter(np.squeeze(nd), dd, q)
    expected = p.Kp * (w - th) - p.Kr * yf
    got = [c.step(0, w[k], th[k], q[k]) for k in range(n)]
    np.testing.assert_allclose(got, expected, atol=1e-13)


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_input_is_refused_by_the_law(kind, bad):
    c = law(kind)
    before = c.state()
    with pytest.raises(LawInputError):
        c.step(0, 0.1, bad, 0.0 if kind == "dmpc" else bad)
    assert c.state() == before


def test_dmpc_retune_keeps_the_models_and_changes_kd():
    c = law("dmpc", dmpc=DMPCParams())
    for k in range(50):
        c.step(k, 0.1, 0.001 * k, 0.0)
    z = c.state()
    kd = c.design.Kd
    c.retune(DMPCParams(Tr_s=2.0))
    assert c.state() == z                          # the internal models are not reset
    assert c.design.Kd == pytest.approx(kd * (1 - math.exp(-TS / 2.0) ** 5) / (1 - math.exp(-TS / 7.0) ** 5))
    fresh = law("dmpc", dmpc=DMPCParams(Tr_s=2.0))
    assert fresh.design.Kd == pytest.approx(c.design.Kd, rel=1e-12)


def test_compensator_retune_keeps_the_filter():
    c = law("compensator")
    for k in range(50):
        c.step(k, 0.1, 0.001 * k, 0.01)
    z = c.state()
    c.retune(CompensatorParams(Kp=-1.5, Kr=-0.5))
    assert c.state() == z
    assert c.form.d[0] == -1.5


@pytest.mark.parametrize("kind, params", [("dmpc", DMPCParams(H=7)),
                                          ("compensator", CompensatorParams(zeta_f=0.7))])
def test_retune_refuses_fields_fixed_at_start(kind, params):
    c = law(kind)
    with pytest.raises(ParameterError, match="fixed at start"):
        c.retune(params)


def test_explicit_gains_cannot_be_retuned_from_tr():
    c = law("dmpc")
    explicit = law("dmpc", design=c.design)
    with pytest.raises(ParameterError, match="explicit gains"):
        explicit.set_reference_time(2.0)


@pytest.mark.parametrize("kind", KINDS)
def test_applied_input_corrects_the_state_linearly(kind):
    a, b = law(kind), law(kind)
    u = a.step(0, 0.1, 0.0, 0.0)
    b.step(0, 0.1, 0.0, 0.0)
    a.applied(u + 0.01)
    diff = np.array(a.state()) - np.array(b.state())
    np.testing.assert_allclose(diff, 0.01 * a.form.N, atol=1e-15)
