"""DMPC, eq. (13)-(22): decomposition, gains, reference-trajectory property, kernel."""

import control as ct
import numpy as np
import pytest

from dmpc_pitch.core.body_linear import body_pitch_tf
from dmpc_pitch.core.decomposition import DecompositionError, decompose
from dmpc_pitch.core.dmpc import DMPC, DMPCDesignError, design_dmpc, dmpc_gains
from dmpc_pitch.core.laws import design_for_rocket
from dmpc_pitch.core.params import DMPCParams, RocketParams

P = RocketParams()
TS = 0.01


@pytest.mark.parametrize("num, den", [
    (body_pitch_tf(P)[0], body_pitch_tf(P)[1]),
    ([1.0, 2.0, 3.0], [1.0, 4.0, 5.0, 6.0, 0.0]),      # n = 3
    ([2.0], [1.0, 0.5, 0.0]),                             # n = 1
    ([0.3, -1.0, 2.0, 4.0], [2.0, 1.0, 3.0, 1.0, 0.0]),   # b_n != 0
])
def test_decomposition_sums_back(num, den):
    dec = decompose(num, den)
    total = ct.tf(dec.q, dec.a) + ct.tf([dec.K], [1.0, 0.0])
    w = np.logspace(-2, 2, 50)
    np.testing.assert_allclose(total(1j * w), ct.tf(num, den)(1j * w), rtol=1e-9)


@pytest.mark.parametrize("den", [[1.0, 2.0, 0.0, 0.0], [1.0, 2.0, 1.0]])
def test_decomposition_refuses_other_models(den):
    with pytest.raises(DecompositionError, match="pole"):
        decompose([1.0], den)


@pytest.mark.parametrize("H", [1, 2])
def test_g0_zero_is_a_clear_error(H):
    """A discrete model of relative order 3 (y(k) = u(k-3)) has g0 = 0 for H < 3."""
    A = np.diag([1.0, 1.0], k=-1)      # shift register
    B = np.array([1.0, 0.0, 0.0])
    C = np.array([0.0, 0.0, 1.0])
    with pytest.raises(DMPCDesignError, match="relative order"):
        dmpc_gains(A, B, C, 0.0, 0.01, H, 0.9)
    g0, Kd, _ = dmpc_gains(A, B, C, 0.0, 0.01, 3, 0.9)
    assert g0 == pytest.approx(1.0) and Kd == pytest.approx(1 - 0.9 ** 3)


def test_unstable_model_refused():
    with pytest.raises(DMPCDesignError, match="unstable"):
        design_dmpc([1.0], [1.0, -1.0], DMPCParams(), TS)


def test_gains_follow_eq20_from_independent_computation():
    """g0 is the model's step response at t = H Ts (ZOH is exact for a step)."""
    p = DMPCParams()
    d = design_for_rocket(P, p, TS)
    num, den = body_pitch_tf(P)
    resp = ct.step_response(ct.tf(num, den), T=np.linspace(0, p.H * TS, 2001))
    assert d.g0 == pytest.approx(float(np.squeeze(resp.outputs)[-1]), rel=1e-6)
    assert d.Kd == pytest.approx((1 - p.ar(TS) ** p.H) / d.g0, rel=1e-12)


@pytest.mark.parametrize("H", [2, 5, 20])
@pytest.mark.parametrize("Tr", [0.5, 7.0])
def test_reference_trajectory_property(H, Tr):
    """Unconstrained, no delay, model = plant: the H-step prediction of the error is ar^H e(k)."""
    p = DMPCParams(H=H, Tr_s=Tr, model_delay_s=0.0)
    d = design_for_rocket(P, p, TS)
    ctrl = DMPC(d, limit_rad=1e9)
    # plant: the same discrete model (xm1, xm2)
    xm1 = np.zeros(d.n)
    xm2 = 0.0
    w = 0.1
    AH = np.linalg.matrix_power(d.Am1, H)
    for _ in range(200):
        y = float(d.Cm1 @ xm1 + d.K * xm2)
        u = ctrl.step(0, w, y, 0.0)
        Km = (AH - np.eye(d.n)) @ np.linalg.solve(d.Am1 - np.eye(d.n), d.Bm1)
        y_pred = float(d.Cm1 @ (AH @ xm1 + Km * u) + d.K * (xm2 + H * d.Ts_s * u))   # eq. (16)
        assert w - y_pred == pytest.approx(p.ar(TS) ** H * (w - y), abs=1e-12)
        xm1 = d.Am1 @ xm1 + d.Bm1 * u
        xm2 += d.Ts_s * u


def test_kernel_equals_reference_implementation():
    d = design_for_rocket(P, DMPCParams(), TS)
    a, b = DMPC(d, 0.05), DMPC(d, 0.05)
    rng = np.random.default_rng(1)
    # the two sum in different orders (the generated kernel term by term, the reference with
    # numpy's matrix products, whose kernel depends on the CPU): equal to rounding, and the
    # rounding accumulates over the 500 steps (1.1e-15 on an AMD EPYC)
    for _ in range(500):
        w, y = rng.uniform(-0.3, 0.3, 2)
        assert a.step(0, w, y, 0.0) == pytest.approx(b.step_reference(w, y), rel=1e-12, abs=1e-14)
        np.testing.assert_allclose(a.state(), b.state(), rtol=1e-12, atol=1e-14)


def test_internal_model_sees_the_limited_input():
    d = design_for_rocket(P, DMPCParams(), TS)
    c = DMPC(d, 0.05)
    u = c.step(0, 10.0, 0.0, 0.0)     # huge error: saturates
    assert u == -0.05 if d.Kd < 0 else u == 0.05
    assert c.internals()["u_hist"][0] == u


def test_reset_at_a_constant_input_is_an_equilibrium():
    d = design_for_rocket(P, DMPCParams(), TS)
    c = DMPC(d, 0.05)
    c.restart(0.02)
    z0 = c.state()
    c.step_reference(0.0, 0.0)  # the command changes, but the models were at rest for 0.02
    xm1 = np.asarray(z0[:d.n])
    np.testing.assert_allclose(d.Am1 @ xm1 + d.Bm1 * 0.02, xm1, atol=1e-12)


def test_paper_gain_structure():
    """Kxm1 in the companion realization: two nearly opposite entries, as in the paper."""
    d = design_for_rocket(P, DMPCParams(), TS)
    assert d.Kd < 0
    assert d.Kxm1[0] < 0 < d.Kxm1[1]
    assert abs(d.Kxm1[0] + d.Kxm1[1]) < 0.01


def test_realization_changes_kxm1_not_the_law():
    p = DMPCParams()
    a = DMPC(design_for_rocket(P, p, TS), 0.05)
    b = DMPC(design_for_rocket(P, p.replace(realization="observable"), TS), 0.05)
    assert a.design.Kd == pytest.approx(b.design.Kd, rel=1e-9)
    assert not np.allclose(a.design.Kxm1, b.design.Kxm1)
    rng = np.random.default_rng(2)
    for _ in range(300):
        w, y = rng.uniform(-0.2, 0.2, 2)
        assert a.step(0, w, y, 0.0) == pytest.approx(b.step(0, w, y, 0.0), abs=1e-10)
