"""theta_r_integral_init: theta_i(t0) of the integral extension (law module docstring).

'zero' starts theta_r(t0) = s_vq(t0); 'bumpless' starts the theta loop at the neutral point
of its configured funnel,

    theta_i(t0) = clip(theta(t0) - s_vq(t0) - x_n rho_theta,0, +-theta_r_integral_limit),
    x_n = branch (1 - M_theta)/2,  branch = sign of theta(t0) - s_vq(t0) (+1 at 0).

The expected numbers are derived here from that formula and the loop equations (2), (5),
(13)-(17), not read from the law. A joint at rest at the gravity equilibrium of its setpoint
(model.gravity_equilibrium(q0, theta_kd)) has e_q(t0) = 0, so v_q(t0) = 0 (eps_q = T(0) = 0
for M_q = 1), e_vq(t0) = dq = 0 and s_vq(t0) = 0: theta_i(t0) = theta(t0) - x_n rho_theta,0.
"""
import dataclasses
import math

import numpy as np
import pytest

from vsj_msgs_py.contract import PPC_SIGNAL_INDEX
from vsj_ppc_ros.law import PPC, PPCParams
from vsj_sim_ros import model
from vsj_studies import batch
from vsj_studies.montecarlo import noise_vector
from vsj_studies.scenarios import References

ENCODER = 'config/ppc_1khz_encoder.yaml'      # the shipped set with the integral extension
THETA_KD = 2.15                               # [rad] stiffness motor setpoint
# Setpoints held from rest: the paper's pose q ~ 1 rad and poses far from it [rad].
SWEEP_Q0 = np.array([0.4, 0.6, 0.8, 1.0, 1.2, 1.4, 1.5])


def sig(ctl, label):
    return ctl.signals[PPC_SIGNAL_INDEX[label]]


def encoder(**policies):
    return dataclasses.replace(PPCParams.from_yaml(ENCODER), **policies)


def with_theta(params, **changes):
    loops = dict(params.loops)
    loops['theta'] = dataclasses.replace(loops['theta'], **changes)
    return dataclasses.replace(params, loops=loops)


def at_rest(q0):
    """x(0) at rest at the gravity equilibrium of (q0, THETA_KD), as a tuple of floats."""
    x, _ = model.gravity_equilibrium(q0, THETA_KD)
    return tuple(float(v) for v in x)


@pytest.mark.parametrize('q0', [0.4, 1.0, 1.5, -0.4])
@pytest.mark.parametrize('M', [0.0, 0.5, 1.0])
def test_bumpless_starts_the_theta_loop_at_its_neutral_point_at_rest(q0, M):
    """s_vq(t0) = 0 at rest on the setpoint, so theta_i(t0) = theta(t0) - x_n rho_theta,0 and
    e_theta(t0) = x_n rho_theta,0; under 'neutral' rho_theta(t0) = 2 |e|/(1 - M) =
    rho_theta,0 (M < 1; M = 1: x_n = 0, e = 0 and the configured rho_0). Then eps_theta = 0,
    the v_theta reference s_theta(t0) = 0, e_vtheta(t0) = dtheta = 0, and u_m(t0) = 0 V:
    the motor is asked to hold still (the holding voltage g_l sin q0 / k_theta is built up
    by the loops after t0)."""
    p = with_theta(encoder(theta_r_integral_init='bumpless'), M=M)
    rho_0 = p.loops['theta'].rho_0
    x = at_rest(q0)
    ctl = PPC(p)
    report = ctl.activate(x, (q0, THETA_KD), 0.0)
    branch = 1.0 if x[2] >= 0.0 else -1.0          # s_vq(t0) = 0
    x_n = branch * (1.0 - M) / 2.0
    assert ctl.theta_i == pytest.approx(x[2] - x_n * rho_0, rel=0, abs=1e-15)
    assert report.theta_i == ctl.theta_i
    assert 'theta_i(t0) = ' in str(report)
    u = ctl.update(x, (q0, THETA_KD), 0.0)
    assert sig(ctl, 'v_q') == 0.0 and sig(ctl, 'e_v_q') == 0.0
    assert sig(ctl, 'theta_r') == pytest.approx(x[2] - x_n * rho_0, rel=0, abs=1e-15)
    assert sig(ctl, 'ratio_theta') == pytest.approx(x_n, rel=0, abs=1e-14)
    assert sig(ctl, 'rho_theta') == pytest.approx(rho_0, rel=1e-14)
    assert abs(sig(ctl, 'v_theta')) <= 1e-12 and abs(sig(ctl, 'e_v_theta')) <= 1e-12
    assert abs(u[0]) <= 1e-10


def test_bumpless_uses_the_v_q_signal_of_the_activation():
    """Moving link (dq = 0.5 rad/s) on the setpoint: e_q = 0, v_q = 0, e_vq = 0.5 inside the
    configured v_q funnel (M = 1: not re-centred), so by (5), (13), (14), (17)
    s_vq = -kappa (vt + 1/vt) eps with x = e_vq/rho_0, eps = a ln((1 + x)/(1 - x)),
    vt = 2a/((1 + x)(1 - x) rho_0); theta_i(t0) = theta - s_vq - rho_theta,0/2."""
    p = PPCParams.paper(theta_r_integral=5.0, theta_r_integral_init='bumpless')
    vq, th = p.loops['v_q'], p.loops['theta']
    x = (1.0, 0.5, 1.0, 0.0, 2.15, 0.0)
    xr = 0.5 / vq.rho_0
    eps = vq.a * math.log((1.0 + xr) / (1.0 - xr))
    vt = 2.0 * vq.a / ((1.0 + xr) * (1.0 - xr)) / vq.rho_0
    s_vq = -vq.kappa * (vt + 1.0 / vt) * eps
    assert s_vq < 0.0
    ctl = PPC(p)
    ctl.activate(x, (1.0, 2.15), 0.0)
    assert ctl.theta_i == pytest.approx(x[2] - s_vq - 0.5 * th.rho_0, rel=1e-13)
    ctl.update(x, (1.0, 2.15), 0.0)
    assert sig(ctl, 'theta_r') - ctl.theta_i == pytest.approx(s_vq, rel=1e-13)
    assert sig(ctl, 'ratio_theta') == pytest.approx(0.5, rel=1e-13)


@pytest.mark.parametrize('funnel_init', ['neutral', 'widen'])
def test_bumpless_theta_i_is_clipped_at_the_integral_limit(funnel_init):
    """q0 = 1: theta(t0) - rho_theta,0/2 < -0.05, so theta_i(t0) = -0.05 with the limit 0.05
    rad and e_theta(t0) = theta + 0.05. 'neutral' then re-centres the theta funnel on that
    error (rho = 2 e, e/rho = 1/2); 'widen' keeps the configured rho_0 (e inside it)."""
    p = encoder(theta_r_integral_init='bumpless', theta_r_integral_limit=0.05,
                funnel_init=funnel_init)
    x = at_rest(1.0)
    assert x[2] - 0.5 * p.loops['theta'].rho_0 < -0.05
    ctl = PPC(p)
    ctl.activate(x, (1.0, THETA_KD), 0.0)
    assert ctl.theta_i == -0.05
    ctl.update(x, (1.0, THETA_KD), 0.0)
    e = x[2] + 0.05
    assert sig(ctl, 'e_theta') == pytest.approx(e, rel=1e-15)
    rho = 2.0 * e if funnel_init == 'neutral' else p.loops['theta'].rho_0
    assert sig(ctl, 'ratio_theta') == pytest.approx(e / rho, rel=1e-14)


def test_zero_starts_theta_r_at_the_v_q_signal():
    """'zero' (the default): theta_i(t0) = 0, theta_r(t0) = s_vq(t0) = 0 at rest, so e_theta(t0)
    = theta(t0). At q0 = 0.4 rad, 2 theta(t0) <= rho_theta,inf: the neutral point is out of
    reach and the configured rho_0 is kept, e/rho = theta/rho_0 < 1/2, eps_theta < 0 and
    v_theta(t0) > 0 (eq 16)."""
    p = encoder()
    assert p.theta_r_integral_init == 'zero' and p.theta_r_integral > 0.0
    x = at_rest(0.4)
    th = p.loops['theta']
    assert 2.0 * x[2] <= th.rho_inf
    ctl = PPC(p)
    report = ctl.activate(x, (0.4, THETA_KD), 0.0)
    assert ctl.theta_i == 0.0 and report.theta_i == 0.0
    ctl.update(x, (0.4, THETA_KD), 0.0)
    assert sig(ctl, 'theta_r') == 0.0
    assert sig(ctl, 'ratio_theta') == pytest.approx(x[2] / th.rho_0, rel=1e-14)
    assert sig(ctl, 'v_theta') > 0.0


def test_without_the_integral_bumpless_has_no_effect():
    x = at_rest(0.4)
    a = PPC(PPCParams.paper())
    b = PPC(PPCParams.paper(theta_r_integral_init='bumpless'))
    ra = a.activate(x, (0.4, THETA_KD), 0.0)
    rb = b.activate(x, (0.4, THETA_KD), 0.0)
    assert ra.theta_i is None and rb.theta_i is None and b.theta_i == 0.0
    for t in (0.0, 1e-3, 2e-3):
        assert np.array_equal(a.update(x, (0.4, THETA_KD), t), b.update(x, (0.4, THETA_KD), t))
        assert np.array_equal(a.signals, b.signals)


def test_bumpless_vectorized_equals_scalar_with_per_system_gains():
    """k_I = 0 in one system of a batch: no integral there, theta_i stays 0."""
    gains = np.array([0.0, 5.0, 50.0])
    q0 = np.array([0.4, 1.0, 1.5])
    X = np.array([at_rest(q) for q in q0])
    R = np.column_stack((q0, np.full(3, THETA_KD)))
    vec = PPC(encoder(theta_r_integral=gains, theta_r_integral_init='bumpless'), n=3)
    vec.activate(X, R, 0.0)
    one = [PPC(encoder(theta_r_integral=float(g), theta_r_integral_init='bumpless'))
           for g in gains]
    for c, x, r in zip(one, X, R):
        c.activate(x, r, 0.0)
    assert vec.theta_i[0] == 0.0 and one[0].theta_i == 0.0
    rho_0 = vec.params.loops['theta'].rho_0
    np.testing.assert_allclose(vec.theta_i[1:], X[1:, 2] - 0.5 * rho_0, rtol=0, atol=1e-15)
    for k in range(3):
        U = vec.update(X, R, 1e-3 * k)
        for j, c in enumerate(one):
            np.testing.assert_allclose(U[j], c.update(X[j], R[j], 1e-3 * k), rtol=1e-13,
                                       atol=1e-12)
    np.testing.assert_allclose(vec.theta_i, [c.theta_i for c in one], rtol=1e-13, atol=1e-15)


def test_a_rearm_keeps_theta_i_and_a_reactivation_sets_it_again():
    """on_violation 'rearm': the update of the violation re-arms, then integrates as always
    (theta_i + k_I s_vq dt), it does not re-initialize theta_i. deactivate + activate (the
    node's ~/deactivate, ~/activate) goes through activate: theta_i(t0) from the new state."""
    k_i = 20.0
    ctl = PPC(encoder(theta_r_integral=k_i, theta_r_integral_init='bumpless',
                      on_violation='rearm'))
    x = at_rest(1.0)
    rho_0 = ctl.params.loops['theta'].rho_0
    ctl.activate(x, (1.0, THETA_KD), 0.0)
    ctl.update(x, (1.0, THETA_KD), 0.0)
    before = ctl.theta_i
    far = (1.3,) + x[1:]                          # e_q = 0.3 rad: outside the q funnel
    ctl.update(far, (1.0, THETA_KD), 1e-3)
    assert ctl.rearms == 1 and ctl.report.cause == 'rearm'
    s_vq = sig(ctl, 'theta_r') - before
    assert ctl.theta_i == pytest.approx(before + k_i * s_vq * 1e-3, rel=0, abs=1e-15)
    assert ctl.theta_i != pytest.approx(far[2] - s_vq - 0.5 * rho_0, abs=1e-3)
    ctl.deactivate()
    y = at_rest(0.6)
    ctl.activate(y, (0.6, THETA_KD), 2.0)
    assert ctl.theta_i == pytest.approx(y[2] - 0.5 * rho_0, rel=0, abs=1e-15)


def test_the_parameter_is_validated_and_read_and_written(tmp_path):
    with pytest.raises(ValueError, match=r"theta_r_integral_init = 'warm' .*one of zero \| "
                                         r"bumpless"):
        PPCParams.paper(theta_r_integral_init='warm')
    with pytest.raises(ValueError, match='theta_r_integral_init'):
        PPCParams.from_mapping({'theta_r_integral_init': 1.0})
    p = encoder(theta_r_integral_init='bumpless')
    p.to_yaml(tmp_path / 'p.yaml')
    assert PPCParams.from_yaml(tmp_path / 'p.yaml') == p
    assert PPCParams.from_yaml(ENCODER).theta_r_integral_init == 'zero'


def _sweep(init, engine):
    """Setpoints SWEEP_Q0 held from rest for 3 s, config/ppc_1khz_encoder.yaml, 1 kHz, 24 V,
    1e-9 rad of seeded measurement noise (its velocity filter and integral on)."""
    n = len(SWEEP_Q0)
    refs = References(q_off=SWEEP_Q0, q_amp=0.0, tk_off=THETA_KD, tk_step=0.0)
    x0, _ = model.gravity_equilibrium(SWEEP_Q0, THETA_KD)
    return batch.simulate(encoder(theta_r_integral_init=init), model.TABLE_I, refs,
                          rate_hz=1000.0, duration=3.0, voltage_limit=24.0, x0=x0,
                          noise_std=noise_vector(1e-9), noise_seed=3, engine=engine, n=n)


@pytest.mark.parametrize('engine', ['numpy', 'kernel'])
def test_setpoints_from_rest_hold_every_funnel_with_bumpless(engine):
    """With 'zero', e_theta(t0) = theta(t0) (s_vq(t0) = 0 at rest, theta_r = s_vq): where
    2 theta(t0) <= rho_theta,inf (the low poses) the theta loop cannot start neutral, the
    configured funnel puts e/rho below 1/2, v_theta(t0) is large, the motor saturates and
    v_theta leaves its funnel within the first 0.1 s; the poses where the neutral point is
    attainable hold. With 'bumpless' the theta loop starts at the same point of the same
    funnel at every pose (e_theta(t0) = rho_theta,0/2), v_theta(t0) = 0, and every setpoint
    holds every funnel for 3 s, with nearly the same worst output ratio at every pose."""
    th = encoder().loops['theta']
    x0, _ = model.gravity_equilibrium(SWEEP_Q0, THETA_KD)
    reachable = 2.0 * x0[:, 2] > th.rho_inf
    assert not reachable.all() and reachable.any()
    zero = _sweep('zero', engine)
    np.testing.assert_array_equal(zero.ok, reachable)
    for i in np.flatnonzero(~zero.ok):
        loop, tau = zero.first(i)
        assert loop == 'v_theta' and tau < 0.1, (SWEEP_Q0[i], loop, tau)
    bumpless = _sweep('bumpless', engine)
    assert bumpless.ok.all(), [bumpless.first(i) for i in range(bumpless.n)]
    worst = bumpless.worst_output_ratio
    assert worst.max() < 1.0 and worst.max() - worst.min() < 0.05
