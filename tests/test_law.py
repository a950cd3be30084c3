"""Unit tests of the ROS-free PPC law (vsj_ppc_ros.law) and the reference profiles.

Fake time throughout: every update gets an explicit t [s]. Expected numbers are computed
here from closed forms written out in the test, not by calling the law.
"""
import ast
import dataclasses
import math
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import yaml

from vsj_msgs_py.contract import PPC_LOOPS, PPC_SIGNAL_INDEX, PPC_SIGNAL_LABELS
from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.law import (LOOPS, FunnelInitError, LoopParams, PPC, PPCParams, band,
                             performance, performance_rate, transform, transform_dx,
                             transform_inv)
from vsj_ppc_ros.profiles import PAPER_SIGMA, paper_reference

ROOT = pathlib.Path(__file__).resolve().parents[1]
X0 = (1.0, 0.0, 1.0248, 0.0, 2.15, 0.0)     # x(0) of Section IV
# A state inside every configured funnel of Table II at tau = 0 (and for tau <~ 1e-4 s):
# e_q = 0 gives v_q = theta_r = 0; theta = 1 puts x_theta at 1/2, eps_theta = 0 for M = 0,
# so v_theta = 0; the motor velocities 0.1 rad/s make u_m, u_k nonzero.
X_IN = (1.0, 0.0, 1.0, 0.1, 2.15, 0.1)
R_IN = (1.0, 2.15)
T_V = 1e-4      # [s] time of a forced violation (X_IN is still inside at T_V)
M_V = 1e-3                                   # default violation_margin


def sig(ctl, label):
    return ctl.signals[PPC_SIGNAL_INDEX[label]]


def with_loop(params, loop, **changes):
    loops = dict(params.loops)
    loops[loop] = dataclasses.replace(loops[loop], **changes)
    return dataclasses.replace(params, loops=loops)


# --- profiles ---------------------------------------------------------------------------
def test_paper_reference_closed_form_scalar_and_vector():
    ts = np.linspace(-3.0, 12.0, 301)
    q_vec, k_vec = paper_reference(ts)
    for t, qv, kv in zip(ts, q_vec, k_vec):
        q_expected = 1.0 + 0.1745 * math.sin(t)
        k_expected = 2.3 + sum((-1) ** i * 0.15 / (1.0 + math.exp(-20.0 * (t - s)))
                               for i, s in enumerate(PAPER_SIGMA, start=1))
        q_s, k_s = paper_reference(float(t))
        assert isinstance(q_s, float) and isinstance(k_s, float)
        assert q_s == pytest.approx(q_expected, rel=1e-13)
        assert k_s == pytest.approx(k_expected, rel=1e-13, abs=1e-13)
        assert (qv, kv) == pytest.approx((q_s, k_s), rel=1e-13)
    assert PAPER_SIGMA == (-0.3, 0.4, 0.906, 3.526, 4.032, 6.652, 7.158)
    assert paper_reference(0.0)[1] == pytest.approx(2.15042, abs=5e-6)
    assert paper_reference(math.pi / 2)[0] == pytest.approx(1.1745, abs=1e-12)
    assert paper_reference(50.0)[1] == pytest.approx(2.15, abs=1e-12)   # after all 7 steps


def test_paper_reference_never_overflows():
    with np.errstate(over='raise', invalid='raise', divide='raise'):
        _, k = paper_reference(np.array([-1e5, 1e5]))
    assert np.all(np.isfinite(k))
    assert paper_reference(-1e5)[1] == pytest.approx(2.3, abs=1e-12)


# --- formulas (2), (5), (14) ---------------------------------------------------------------
def test_performance_function_and_rate():
    rho_0, rho_inf, l = 9.0, 7.0, 13.4
    assert performance(0.0, rho_0, rho_inf, l) == pytest.approx(9.0)
    assert performance(50.0, rho_0, rho_inf, l) == pytest.approx(7.0, abs=1e-12)
    taus = np.linspace(0.0, 1.0, 11)
    expected = (rho_0 - rho_inf) * np.exp(-l * taus) + rho_inf
    assert np.allclose(performance(taus, rho_0, rho_inf, l), expected, rtol=1e-14)
    h = 1e-6
    fd = (performance(taus + h, rho_0, rho_inf, l) - performance(taus - h, rho_0, rho_inf, l)
          ) / (2 * h)
    assert np.allclose(performance_rate(taus, rho_0, rho_inf, l), fd, rtol=1e-6)


@pytest.mark.parametrize('branch', [1.0, -1.0])
@pytest.mark.parametrize('M', [0.0, 0.25, 1.0])
@pytest.mark.parametrize('a', [0.018, 13.5])
def test_transform_closed_form_inverse_and_derivative(branch, M, a):
    lo, hi = (-M, 1.0) if branch > 0 else (-1.0, M)
    assert tuple(map(float, band(M, branch))) == (lo, hi)
    width = hi - lo
    x = lo + width * np.linspace(1e-3, 1.0 - 1e-3, 201)
    if branch > 0:
        expected = a * np.log((M + x) / (1.0 - x))
    else:
        expected = a * np.log((1.0 + x) / (M - x))
    eps = transform(x, a, M, branch)
    assert np.allclose(eps, expected, rtol=1e-13, atol=1e-13)
    assert np.all(np.diff(eps) > 0)                                    # strictly increasing
    assert np.allclose(transform_inv(eps, a, M, branch), x, rtol=0, atol=1e-12)
    h = 1e-7 * width
    fd = (transform(x + h, a, M, branch) - transform(x - h, a, M, branch)) / (2 * h)
    dx = transform_dx(x, a, M, branch)
    assert np.all(dx > 0)
    assert np.allclose(dx, fd, rtol=1e-5)
    # Far ends of eps map onto the band edges, without overflow.
    with np.errstate(over='raise', invalid='raise', divide='raise'):
        ends = transform_inv(np.array([-1e6, 1e6]), a, M, branch)
    assert tuple(ends) == (lo, hi)


# --- activation at the paper's x(0) ----------------------------------------------------------
def _paper_t0_hand():
    """The cascade at t = 0 from closed forms (Table II, Section IV gains)."""
    q_d, theta_kd = paper_reference(0.0)
    h = {}
    # q, v_q: e = 0 with M = 1 -> T(0) = a ln(1) = 0 -> v_q = theta_r = 0.
    # theta: e = 1.0248, rho = 2, M = 0, e >= 0: T(x) = a ln(x / (1 - x)).
    x = 1.0248 / 2.0
    h['x_theta'] = x
    h['eps_theta'] = 13.5 * math.log(x / (1.0 - x))
    h['vt_theta'] = 13.5 * (1.0 / x + 1.0 / (1.0 - x)) / 2.0
    h['v_theta'] = -1.1 * (h['vt_theta'] + 1.0 / h['vt_theta']) * h['eps_theta']
    h['e_v_theta'] = 0.0 - h['v_theta']
    h['ratio_v_theta'] = h['e_v_theta'] / 9.0
    # v_theta widened: rho = e / (1 - 0.1), x = 0.9, M = 1: T = a ln((1 + x)/(1 - x)).
    rho = h['e_v_theta'] / 0.9
    h['rho_v_theta'] = rho
    h['eps_v_theta'] = 12.0 * math.log(1.9 / 0.1)
    vt = 12.0 * (1.0 / 1.9 + 1.0 / 0.1) / rho
    h['u_m_demand'] = -16.88 * (vt + 1.0 / vt) * h['eps_v_theta']
    # theta_k: e < 0, M = 1: T(x) = a ln((1 + x)/(1 - x)), rho = 0.1.
    e = 2.15 - theta_kd
    x = e / 0.1
    h['e_theta_k'] = e
    h['eps_theta_k'] = 0.078 * math.log((1.0 + x) / (1.0 - x))
    vt = 0.078 * (1.0 / (1.0 + x) + 1.0 / (1.0 - x)) / 0.1
    h['v_theta_k'] = -16.72 * (vt + 1.0 / vt) * h['eps_theta_k']
    h['e_v_k'] = 0.0 - h['v_theta_k']
    x = h['e_v_k'] / 14.0
    h['eps_v_k'] = 3.0 * math.log((1.0 + x) / (1.0 - x))
    vt = 3.0 * (1.0 / (1.0 + x) + 1.0 / (1.0 - x)) / 14.0
    h['u_k'] = -8.66 * (vt + 1.0 / vt) * h['eps_v_k']
    return (q_d, theta_kd), h


def test_paper_t0_hand_numbers_match_the_paper_notes():
    _, h = _paper_t0_hand()
    assert h['x_theta'] == pytest.approx(0.5124, abs=1e-15)
    assert h['eps_theta'] == pytest.approx(0.670, abs=5e-4)
    assert h['vt_theta'] == pytest.approx(27.0, abs=0.05)
    assert h['v_theta'] == pytest.approx(-19.93, abs=5e-3)
    assert h['e_v_theta'] == pytest.approx(19.93, abs=5e-3)
    assert h['ratio_v_theta'] == pytest.approx(2.21, abs=5e-3)
    assert h['ratio_v_theta'] > 1.0


def test_paper_t0_strict_refuses_naming_v_theta():
    ref, h = _paper_t0_hand()
    ctl = PPC(PPCParams.paper(funnel_init='strict'))
    with pytest.raises(FunnelInitError) as err:
        ctl.activate(X0, ref, 0.0)
    assert err.value.loops == ('v_theta',)
    msg = str(err.value)
    assert 'v_theta' in msg and '19.93' in msg and '2.21' in msg and 'rho_0 = 9' in msg
    assert not ctl.active
    with pytest.raises(RuntimeError):
        ctl.update(X0, ref, 0.0)


def test_paper_t0_neutral_starts_theta_at_its_neutral_point_and_widens_nothing():
    # docs/findings.md#neutral-point-of-a-band: rho_theta(t0) = 2 e_theta(t0) / (1 - M) = 2.0496
    # puts x_theta at the neutral point 1/2 of the band (0, 1): eps_theta = 0, so v_theta = 0,
    # e_v_theta = 0.
    ref, h = _paper_t0_hand()
    ctl = PPC(PPCParams.paper())
    assert ctl.params.funnel_init == 'neutral'            # the default
    report = ctl.activate(X0, ref, 0.0)
    assert report.widened == () and report.neutral == ('theta',)
    li = report.loops['theta']
    assert li.how == 'neutral' and li.neutral and not li.widened
    assert li.rho_0 == 2.0 and li.rho_0_used == pytest.approx(2.0496, rel=1e-15)
    assert all(report.loops[k].rho_0_used == report.loops[k].rho_0
               for k in LOOPS if k != 'theta')
    assert 'theta: e(t0) = 1.0248, neutral: rho_0 2 -> 2.0496' in str(report)
    assert 'neutral point is e = 0 (M = 1)' in str(report)    # theta_k: e != 0 and M = 1
    u = ctl.update(X0, ref, 0.0)
    assert sig(ctl, 'ratio_theta') == pytest.approx(0.5, rel=1e-15)
    for label in ('eps_theta', 'v_theta', 'e_v_theta', 'eps_v_theta', 'u_m_demand', 'u_m'):
        assert sig(ctl, label) == pytest.approx(0.0, abs=1e-12), label
    assert sig(ctl, 'rho_theta') == pytest.approx(2.0496, rel=1e-15)
    assert sig(ctl, 'rho_v_theta') == 9.0
    # The stiffness chain does not depend on the link chain: the hand values of widen hold.
    for label in ('e_theta_k', 'eps_theta_k', 'v_theta_k', 'e_v_k', 'eps_v_k'):
        assert sig(ctl, label) == pytest.approx(h[label], rel=1e-10), label
    assert u[0] == 0.0 and u[1] == pytest.approx(h['u_k'], rel=1e-10)
    assert not any(sig(ctl, f'violated_{loop}') for loop in LOOPS)


def test_neutral_falls_back_to_widen_where_the_neutral_point_is_not_attainable():
    params = PPCParams.paper()
    # M = 1 (q): only e = 0 is neutral. e_q = 0.5 is outside rho_q(0) = 0.1: widened.
    report = PPC(params).activate((1.5,) + X_IN[1:], R_IN, 0.0)
    assert report.loops['q'].how == 'widened'
    assert report.loops['q'].rho_0_used == pytest.approx(0.5 / 0.9, rel=1e-12)
    # M = 0 (theta) with 2 |e| = 1.6 <= rho_inf = 1.7: not attainable; e inside -> configured.
    report = PPC(params).activate((1.0, 0.0, 0.8, 0.0, 2.15, 0.0), R_IN, 0.0)
    li = report.loops['theta']
    assert li.how == 'configured' and li.rho_0_used == 2.0
    assert 'neutral rho = 2|e|/(1 - M) = 1.6 <= rho_inf = 1.7' in str(report)
    # M = 0.5: neutral x_n = (1 - M)/2 = 0.25, rho = 2 |e| / (1 - M) = 4 |e|; e < 0 works too.
    p = with_loop(params, 'theta', M=0.5)
    li = PPC(p).activate((1.0, 0.0, -0.6, 0.0, 2.15, 0.0), R_IN, 0.0).loops['theta']
    assert li.how == 'neutral' and li.branch == -1.0
    assert li.rho_0_used == pytest.approx(2.4, rel=1e-14)    # -0.6 / 2.4 = -0.25 = -x_n
    # Per-loop widen_margin: the v_theta funnel at the paper's x(0) under 'widen'.
    p = with_loop(PPCParams.paper(funnel_init='widen'), 'v_theta', widen_margin=0.5)
    li = PPC(p).activate(X0, paper_reference(0.0), 0.0).loops['v_theta']
    assert li.widened and li.rho_0_used == pytest.approx(li.e0 / 0.5, rel=1e-14)


def test_neutral_keeps_an_output_funnel_as_configured_unless_allowed():
    """M_q = 0.9, e_q(t0) = 0.05 rad: re-centring would give rho_q(t0) = 2 |e| / (1 - M) =
    1.0 rad, ten times the 0.1 rad output specification. By default the output loop keeps
    its configured funnel (e/rho = 0.5, inside the band (-0.9, 1)); funnel_init_outputs
    'neutral' allows it, and the report and the supervisor's notes warn."""
    from vsj_ppc_ros.supervisor import activation_notes

    x = (1.05,) + X_IN[1:]
    p = with_loop(PPCParams.paper(), 'q', M=0.9)
    report = PPC(p).activate(x, R_IN, 0.0)
    li = report.loops['q']
    assert li.how == 'configured' and li.rho_0_used == 0.1 and report.outputs_replaced == ()
    assert 'an output funnel is the specification' in str(report)
    assert [k for k, _ in activation_notes((True, 'ok', report))] == ['activated']
    allowed = dataclasses.replace(p, funnel_init_outputs='neutral')
    report = PPC(allowed).activate(x, R_IN, 0.0)
    li = report.loops['q']
    assert li.how == 'neutral' and li.rho_0_used == pytest.approx(1.0, rel=1e-12)
    assert report.outputs_replaced == ('q',) and 'WARNING' in str(report)
    assert [k for k, _ in activation_notes((True, 'ok', report))] == [
        'activated', 'output_funnel_replaced']
    # Intermediate loops are re-centred either way (the theta loop at the paper's x(0)).
    assert PPC(p).activate(X0, paper_reference(0.0), 0.0).neutral == ('theta',)
    with pytest.raises(ValueError, match='funnel_init_outputs'):
        PPCParams.paper(funnel_init_outputs='always')


def test_paper_t0_widen_widens_v_theta_only_and_matches_hand_values():
    ref, h = _paper_t0_hand()
    ctl = PPC(PPCParams.paper(funnel_init='widen'))
    report = ctl.activate(X0, ref, 0.0)
    assert report.widened == ('v_theta',)
    li = report.loops['v_theta']
    assert li.widened is True and li.rho_0 == 9.0
    assert li.rho_0_used == pytest.approx(h['rho_v_theta'], rel=1e-12)
    assert li.e0 == pytest.approx(h['e_v_theta'], rel=1e-12)
    assert li.ratio0 == pytest.approx(h['ratio_v_theta'], rel=1e-12)
    assert report.loops['theta_k'].branch == -1.0 and report.loops['theta'].branch == 1.0
    assert 'widened: rho_0 9 -> 22.1452' in str(report)
    u = ctl.update(X0, ref, 0.0)
    assert ctl.signals.shape == (len(PPC_SIGNAL_LABELS),)
    for label in ('e_q', 'v_q', 'e_v_q', 'theta_r', 't'):
        assert sig(ctl, label) == 0.0
    assert sig(ctl, 'e_theta') == pytest.approx(1.0248, rel=1e-15)
    assert sig(ctl, 'ratio_theta') == pytest.approx(0.5124, rel=1e-15)
    expected = {label: h[label] for label in (
        'eps_theta', 'v_theta', 'e_v_theta', 'rho_v_theta', 'eps_v_theta', 'u_m_demand',
        'e_theta_k', 'eps_theta_k', 'v_theta_k', 'e_v_k', 'eps_v_k', 'u_k')}
    expected['ratio_v_theta'] = 0.9
    expected['u_k_demand'] = h['u_k']
    for label, value in expected.items():
        assert sig(ctl, label) == pytest.approx(value, rel=1e-10), label
    assert h['u_m_demand'] < -24.0 and sig(ctl, 'u_m') == -24.0    # saturated
    assert u.shape == (2,) and tuple(u) == (-24.0, pytest.approx(h['u_k'], rel=1e-10))
    assert not any(sig(ctl, f'violated_{loop}') for loop in LOOPS)


def test_strict_activates_inside_without_widening():
    ctl = PPC(PPCParams.paper(funnel_init='strict'))
    report = ctl.activate(X_IN, R_IN, 3.0)
    assert report.widened == () and ctl.active and ctl.t0 == 3.0
    assert all(li.rho_0_used == li.rho_0 for li in report.loops.values())


def test_widening_applies_to_one_activation_and_reactivation_resets_funnels():
    ref = paper_reference(0.0)
    ctl = PPC(PPCParams.paper(funnel_init='widen'))
    ctl.activate(X0, ref, 0.0)
    ctl.update(X0, ref, 0.0)
    assert sig(ctl, 'rho_v_theta') > 20.0
    report = ctl.activate(X_IN, R_IN, 5.0)          # mid-run, from the current state
    assert report.widened == () and ctl.t0 == 5.0
    ctl.update(X_IN, R_IN, 5.0)
    assert sig(ctl, 't') == 0.0 and sig(ctl, 'rho_v_theta') == 9.0
    ctl.update(X_IN, R_IN, 5.25)
    assert sig(ctl, 't') == 0.25
    assert sig(ctl, 'rho_q') == pytest.approx(0.09 * math.exp(-1.0) + 0.01, rel=1e-14)


def test_time_before_activation_is_evaluated_at_tau_zero():
    ctl = PPC(PPCParams.paper())
    ctl.activate(X_IN, R_IN, 10.0)
    ctl.update(X_IN, R_IN, 9.0)
    assert sig(ctl, 't') == 0.0 and sig(ctl, 'rho_q') == 0.1


@pytest.mark.parametrize('mode', ['strict', 'widen', 'neutral'])
def test_M_zero_with_zero_error_is_refused(mode):
    # theta has M = 0 in Table II; theta = theta_r = 0 gives e_theta(t0) = 0 exactly.
    ctl = PPC(PPCParams.paper(funnel_init=mode))
    with pytest.raises(FunnelInitError) as err:
        ctl.activate((1.0, 0.0, 0.0, 0.0, 2.15, 0.0), R_IN, 0.0)
    assert err.value.loops == ('theta',)
    assert 'loop theta: M = 0 and e(t0) = 0' in str(err.value)
    assert not ctl.active
    # The same state can be activated with M > 0 (widening the loops downstream of theta).
    report = PPC(with_loop(PPCParams.paper(), 'theta', M=0.5)).activate(
        (1.0, 0.0, 0.0, 0.0, 2.15, 0.0), R_IN, 0.0)
    assert report.loops['theta'].e0 == 0.0 and not report.loops['theta'].widened
    assert report.loops['theta'].branch == 1.0            # e(t0) = 0 selects the e >= 0 branch


def test_strict_reports_first_failing_loop_of_each_chain():
    ctl = PPC(PPCParams.paper(funnel_init='strict'))
    with pytest.raises(FunnelInitError) as err:
        ctl.activate((1.5, 0.0, 1.0, 0.0, 2.15, 40.0), R_IN, 0.0)
    assert err.value.loops == ('q', 'v_k')


# --- parameters -------------------------------------------------------------------------------
@pytest.mark.parametrize('field, value', [
    ('rho_0', 0.005), ('rho_0', float('nan')), ('rho_inf', 0.0), ('rho_inf', -1.0),
    ('l', 0.0), ('M', -0.1), ('M', 1.5), ('a', 0.0), ('kappa', -2.0), ('kappa', math.inf),
    ('widen_margin', 1.0), ('widen_margin', 0.0)])
def test_loop_params_validation_names_loop_field_and_range(field, value):
    with pytest.raises(ValueError) as err:
        with_loop(PPCParams.paper(), 'theta_k', **{field: value})
    msg = str(err.value)
    assert f'theta_k.{field} = {value!r}' in msg and 'allowed' in msg
    with pytest.raises(ValueError, match=rf'^parameters? (v_q\.rho_inf = .*, )?v_q\.{field} '):
        LoopParams(**{**vars(PPCParams.paper().loops['v_q']), field: value}).validate('v_q')


@pytest.mark.parametrize('name, value', [
    ('funnel_init', 'loose'), ('on_violation', 'stop'), ('voltage_limit', 0.0),
    ('violation_margin', 0.5)])
def test_policy_validation(name, value):
    with pytest.raises(ValueError, match=name):
        PPCParams.paper(**{name: value})


def test_yaml_is_table_ii_and_paper_gains():
    path = ROOT / 'config' / 'ppc_paper.yaml'
    section = yaml.safe_load(path.read_text())['vsj_ppc']['ros__parameters']
    assert set(section) == set(LOOPS) | {'funnel_init', 'on_violation', 'voltage_limit',
                                         'state_timeout', 'reference_envelope'}
    # The default envelope, as floats (ROS double and double array).
    assert {f'reference_envelope.{k}': v for k, v in section['reference_envelope'].items()} \
        == Envelope().params()
    assert all(type(x) is float for v in section['reference_envelope'].values()
               for x in (v if isinstance(v, list) else [v]))
    for loop in LOOPS:
        assert set(section[loop]) == {'rho_0', 'rho_inf', 'l', 'M', 'a', 'kappa'}
        assert all(type(v) is float for v in section[loop].values())   # ROS double
    assert (section['funnel_init'], section['on_violation'], section['voltage_limit'],
            section['state_timeout']) == ('neutral', 'continue', 24.0, 0.1)
    table_ii = {'q': (0.1, 0.01, 4, 1), 'v_q': (10, 6, 2, 1), 'theta': (2, 1.7, 16.26, 0),
                'v_theta': (9, 7, 13.4, 1), 'theta_k': (0.1, 0.01, 4, 1),
                'v_k': (14, 12, 5.92, 1)}
    kappa = {'q': 19.85, 'v_q': 0.2, 'theta': 1.1, 'v_theta': 16.88, 'theta_k': 16.72,
             'v_k': 8.66}
    a = {'q': 0.018, 'v_q': 0.6, 'theta': 13.5, 'v_theta': 12, 'theta_k': 0.078, 'v_k': 3}
    for loop in LOOPS:
        got = section[loop]
        assert (got['rho_0'], got['rho_inf'], got['l'], got['M']) == table_ii[loop]
        assert (got['a'], got['kappa']) == (a[loop], kappa[loop])
    from_file = PPCParams.from_yaml(path)
    assert from_file.to_flat_dict() == PPCParams.paper().to_flat_dict()
    assert from_file == PPCParams.paper()


def test_mapping_flat_nested_partial_and_unknown_keys():
    paper = PPCParams.paper()
    flat = paper.to_flat_dict()
    assert len(flat) == 6 * 7 + 10 and flat["v_theta.kappa"] == 16.88   # 7 per loop, 10 policies
    assert flat['theta.widen_margin'] == 0.1
    assert PPCParams.from_mapping(flat) == paper
    p = PPCParams.from_mapping({'q': {'kappa': 5}, 'v_theta.rho_0': 30.0,
                                'on_violation': 'rearm', 'state_timeout': 0.1})
    assert p.loops['q'].kappa == 5.0 and p.loops['v_theta'].rho_0 == 30.0
    assert p.loops['q'].rho_0 == 0.1 and p.on_violation == 'rearm'
    with pytest.raises(ValueError, match="unknown parameter 'q.rho0'"):
        PPCParams.from_mapping({'q': {'rho0': 1.0}})
    with pytest.raises(ValueError, match='unknown parameter'):
        PPCParams.from_mapping({'funnel': 'widen'})
    with pytest.raises(ValueError, match='q.M = True must be a number'):
        PPCParams.from_mapping({'q.M': True})
    with pytest.raises(ValueError, match='q.rho_0'):
        PPCParams.from_mapping({'q': {'rho_0': 0.001}})


# --- runtime violations -----------------------------------------------------------------------
def _violate(ctl, t=T_V):
    """Update with the link 0.5 rad off its reference: e_q/rho_q ~ 5, far outside (-1, 1)."""
    return ctl.update((1.5,) + X_IN[1:], R_IN, t)


@pytest.mark.parametrize('mode', ['continue', 'zero_output', 'rearm', 'recover'])
def test_forced_violation_is_finite_flagged_counted_and_logged(mode):
    ctl = PPC(PPCParams.paper(on_violation=mode))
    ctl.activate(X_IN, R_IN, 0.0)
    u = _violate(ctl)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 24.0)
    assert np.all(np.isfinite(ctl.signals))
    assert sig(ctl, 'violated_q') == 1.0
    assert ctl.violations['q'] == 1
    assert sig(ctl, 'violations_total') == sum(ctl.violations.values())
    ev = ctl.violation_events[0]
    assert ev.loop == 'q' and ev.tau == T_V and ev.system == 0
    rho_q = 0.09 * math.exp(-4 * T_V) + 0.01
    assert ev.ratio == pytest.approx(0.5 / rho_q, rel=1e-12)
    assert ev.ratio > 1.0


def test_continue_clamps_with_the_documented_worst_case_eps():
    ctl = PPC(PPCParams.paper())
    ctl.activate(X_IN, R_IN, 0.0)
    _violate(ctl)
    a_q = 0.018
    # x clamped to hi - m W (W = 2): eps = a ln((W - m W)/(m W)) = a ln((1 - m)/m).
    assert sig(ctl, 'eps_q') == pytest.approx(a_q * math.log((1 - M_V) / M_V), rel=1e-12)
    assert sig(ctl, 'ratio_q') > 1.0                        # the unclamped ratio is published
    u = ctl.update(X_IN, R_IN, T_V)                         # back inside: normal operation
    assert not any(sig(ctl, f'violated_{loop}') for loop in LOOPS)
    assert ctl.violations['q'] == 1 and np.all(u != 0.0) and not ctl.latched
    # Wildly off states stay finite too (both sides, every loop).
    for k in range(6):
        for s in (-1e6, 1e6):
            x = list(X_IN)
            x[k] += s
            u = ctl.update(x, R_IN, T_V)
            assert np.all(np.isfinite(u)) and np.all(np.isfinite(ctl.signals))
            assert sig(ctl, f'violated_{PPC_LOOPS[k]}') == 1.0


def test_clamp_inside_the_band_edge_is_not_a_violation():
    ctl = PPC(PPCParams.paper())
    ctl.activate(X_IN, R_IN, 0.0)
    ctl.update((1.0 + 0.1 * (1 - 1e-5),) + X_IN[1:], R_IN, 0.0)
    assert sig(ctl, 'violated_q') == 0.0
    assert sig(ctl, 'eps_q') == pytest.approx(0.018 * math.log((1 - M_V) / M_V), rel=1e-12)


def test_zero_output_is_latched_until_reactivation():
    ctl = PPC(PPCParams.paper(on_violation='zero_output'))
    ctl.activate(X_IN, R_IN, 0.0)
    assert np.all(ctl.update(X_IN, R_IN, 0.0) != 0.0)
    assert tuple(_violate(ctl)) == (0.0, 0.0) and ctl.latched
    u = ctl.update(X_IN, R_IN, T_V)                          # back inside: still 0 V
    assert not any(sig(ctl, f'violated_{loop}') for loop in LOOPS)
    assert tuple(u) == (0.0, 0.0)
    assert sig(ctl, 'u_m') == 0.0 and sig(ctl, 'u_k') == 0.0 and sig(ctl, 'u_m_demand') != 0.0
    ctl.activate(X_IN, R_IN, 1.0)
    assert not ctl.latched and np.all(ctl.update(X_IN, R_IN, 1.0) != 0.0)


def test_rearm_reactivates_widened_from_the_current_state():
    ctl = PPC(PPCParams.paper(on_violation='rearm', funnel_init='strict'))
    ctl.activate(X_IN, R_IN, 0.0)
    ctl.update((1.5,) + X_IN[1:], R_IN, 0.05)
    assert ctl.t0 == 0.05 and ctl.rearms == 1 and ctl.active
    assert ctl.report.cause == 'rearm' and 'q' in ctl.report.widened
    assert ctl.report.loops['q'].rho_0_used == pytest.approx(0.5 / 0.9, rel=1e-12)
    assert sig(ctl, 'violated_q') == 1.0 and ctl.violations['q'] == 1
    assert sig(ctl, 't') == 0.0 and sig(ctl, 'ratio_q') == pytest.approx(0.9, rel=1e-12)
    ctl.update((1.5,) + X_IN[1:], R_IN, 0.06)
    assert sig(ctl, 'violated_q') == 0.0 and ctl.violations['q'] == 1
    # The next explicit activation starts from the configured funnels again.
    assert ctl.activate(X_IN, R_IN, 1.0).loops['q'].rho_0_used == 0.1


def test_recover_keeps_the_output_funnels_that_hold_and_re_arms_the_rest():
    """An inner violation (the link 40 rad/s fast: v_q far outside) at t = 0.05 s: q and
    theta_k keep their funnels (rho on the curve of eq 2 from t0 = 0, by hand), the inner
    loops are re-armed at t0 = 0.05 s; then an output violation re-arms q as 'rearm' does."""
    ctl = PPC(PPCParams.paper(on_violation='recover'))
    ctl.activate(X_IN, R_IN, 0.0)
    fast = (X_IN[0], 40.0) + X_IN[2:]
    ctl.update(fast, R_IN, 0.05)
    assert sig(ctl, 'violated_v_q') == 1.0 and sig(ctl, 'violated_q') == 0.0
    assert ctl.rearms == 1 and ctl.t0 == 0.05 and ctl.report.cause == 'rearm'
    assert ctl.report.loops['q'].how == 'kept' and ctl.report.loops['theta_k'].how == 'kept'
    assert ctl.report.loops['v_q'].how != 'kept'
    assert "kept: the funnel as it was" in str(ctl.report)
    for t in (0.05, 0.06, 0.3):
        ctl.update(fast, R_IN, t)                    # the state the inner loops re-armed at
        assert sig(ctl, 'rho_q') == pytest.approx(0.09 * math.exp(-4 * t) + 0.01, rel=1e-12)
        assert sig(ctl, 'rho_theta_k') == pytest.approx(
            0.09 * math.exp(-4 * t) + 0.01, rel=1e-12)
        if t == 0.05:
            # The inner loops restarted at 0.05 s, v_q widened around e_v_q = 40 rad/s.
            assert ctl.rearms == 1
            assert ctl.report.loops['v_q'].rho_0_used == pytest.approx(40.0 / 0.9, rel=1e-12)
            assert sig(ctl, 'rho_v_q') == pytest.approx(40.0 / 0.9, rel=1e-12)
    # The frozen state keeps breaking the shrinking inner funnels (v_theta re-arms at 0.06
    # s and later); the output funnels stay on their curve through every re-arm.
    assert ctl.rearms > 1 and ctl.violations['q'] == 0 and ctl.violations['theta_k'] == 0
    # An output violation (0.5 rad off): q is re-armed widened, theta_k kept.
    rearms = ctl.rearms
    ctl.update((1.5,) + X_IN[1:], R_IN, 0.6)
    assert sig(ctl, 'violated_q') == 1.0 and ctl.rearms == rearms + 1 and ctl.t0 == 0.6
    assert ctl.report.loops['q'].how == 'widened'
    assert ctl.report.loops['theta_k'].how == 'kept'
    assert sig(ctl, 'rho_theta_k') == pytest.approx(0.09 * math.exp(-4 * 0.6) + 0.01,
                                                    rel=1e-12)


def test_rearm_that_is_impossible_falls_back_to_continue():
    params = with_loop(PPCParams.paper(on_violation='rearm'), 'q', M=0.0)
    ctl = PPC(params)
    ctl.activate((1.05,) + X_IN[1:], R_IN, 0.0)      # e_q = +0.05: band (0, 1)
    u = ctl.update(X_IN, R_IN, 0.01)                  # e_q = 0: on the edge (a violation)
    assert sig(ctl, 'violated_q') == 1.0 and ctl.rearms == 0 and ctl.t0 == 0.0
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(ctl.signals))
    # Batch: system 0 sits on the edge (cannot re-arm), system 1 is inside.
    vec = PPC(params, n=2)
    vec.activate(np.tile((1.05,) + X_IN[1:], (2, 1)), R_IN, 0.0)
    U = vec.update(np.array([X_IN, (1.05,) + X_IN[1:]]), R_IN, T_V)
    assert vec.signals[:, PPC_SIGNAL_INDEX['violated_q']].tolist() == [1.0, 0.0]
    assert not vec.signals[1, [PPC_SIGNAL_INDEX[f'violated_{k}'] for k in LOOPS]].any()
    assert vec.rearms.tolist() == [0, 0] and np.all(np.isfinite(U))


def test_event_log_is_bounded():
    ctl = PPC(PPCParams.paper())
    ctl.activate(X_IN, R_IN, 0.0)
    for k in range(400):
        _violate(ctl, 0.01 * (k + 1))
    assert ctl.violations['q'] == 400
    assert len(ctl.violation_events) == ctl.violation_events.maxlen == 1000
    assert sig(ctl, 'violations_total') > 1000


@pytest.mark.parametrize('bad', [
    dict(state=(math.nan,) + X0[1:]), dict(reference=(1.0, math.inf)), dict(t=math.nan)])
def test_non_finite_input_raises(bad):
    args = dict(state=X0, reference=paper_reference(0.0), t=0.0)
    for n in (1, 3):
        ctl = PPC(PPCParams.paper(), n=n)
        good = {k: (np.tile(v, (n, 1)) if n > 1 and k != 't' else v) for k, v in args.items()}
        with pytest.raises(ValueError, match='non-finite'):
            ctl.activate(**{**good, **({k: np.tile(v, (n, 1)) if n > 1 and k != 't' else v
                                        for k, v in bad.items()})})
        ctl.activate(**good)
        with pytest.raises(ValueError, match='non-finite'):
            ctl.update(**{**good, **({k: np.tile(v, (n, 1)) if n > 1 and k != 't' else v
                                      for k, v in bad.items()})})
        ctl.deactivate()
        with pytest.raises(RuntimeError):
            ctl.update(**good)


# --- vectorized path == scalar path -------------------------------------------------------------
@pytest.mark.parametrize('mode', ['continue', 'zero_output', 'rearm', 'recover'])
def test_vectorized_equals_looped_scalar(mode):
    rng = np.random.default_rng(7)
    n = 5
    # Per-system parameters: gains and funnels differ between the systems.
    loops = {}
    for loop, lp in PPCParams.paper().loops.items():
        loops[loop] = LoopParams(lp.rho_0 * rng.uniform(1.0, 1.5, n), lp.rho_inf, lp.l,
                                 lp.M, lp.a * rng.uniform(0.8, 1.2, n),
                                 lp.kappa * rng.uniform(0.8, 1.2, n))
    batch = PPCParams(loops, on_violation=mode)
    singles = [PPCParams({k: LoopParams(*(float(np.broadcast_to(getattr(lp, f), n)[i])
                                          for f in ('rho_0', 'rho_inf', 'l', 'M', 'a',
                                                    'kappa')))
                          for k, lp in loops.items()}, on_violation=mode) for i in range(n)]
    vec = PPC(batch, n=n)
    scal = [PPC(p) for p in singles]
    # System 0 starts at the paper's x(0) (widened), the others near X_IN.
    X = np.array(X_IN) + rng.normal(0.0, [0.02, 0.1, 0.05, 0.5, 0.02, 0.5], (n, 6))
    X[0] = X0
    R = np.array(R_IN) + rng.normal(0.0, 0.01, (n, 2))
    vec.activate(X, R, 0.0)
    for c, x, r in zip(scal, X, R):
        c.activate(x, r, 0.0)
    for step in range(40):
        t = 1e-5 * step
        X = X + rng.normal(0.0, [1e-4, 1e-3, 1e-4, 1e-2, 1e-4, 1e-2], (n, 6))
        if step in (12, 26):
            X[step % n, 0] += 1.0            # forced link jump: a violation in one system
        U = vec.update(X, R, t)
        assert U.shape == (n, 2) and vec.signals.shape == (n, len(PPC_SIGNAL_LABELS))
        for i, c in enumerate(scal):
            u = c.update(X[i], R[i], t)
            assert np.allclose(U[i], u, rtol=1e-12, atol=1e-12), (step, i)
            assert np.allclose(vec.signals[i], c.signals, rtol=1e-12, atol=1e-12), (step, i)
    for i, c in enumerate(scal):
        assert {k: int(v[i]) for k, v in vec.violations.items()} == c.violations
        assert vec.t0[i] == c.t0 and vec.rearms[i] == c.rearms
        assert bool(vec.latched[i]) == c.latched
    assert sum(map(sum, vec.violations.values())) > 0
    exercised = {'continue': True, 'zero_output': vec.latched.any() and not vec.latched.all(),
                 'rearm': 0 < vec.rearms.sum() and vec.rearms.min() == 0,
                 'recover': 0 < vec.rearms.sum() and vec.rearms.min() == 0}
    assert exercised[mode]                 # the mode acted on some systems, not on all
    events = [e for e in vec.violation_events if e.system == 0]
    assert [(e.loop, e.tau) for e in events] == [
        (e.loop, e.tau) for e in scal[0].violation_events]
    assert np.allclose([e.ratio for e in events],
                       [e.ratio for e in scal[0].violation_events], rtol=1e-12)


def test_vectorized_refusal_names_the_systems():
    X = np.tile(X_IN, (4, 1))
    X[2, 0] = 1.5
    with pytest.raises(FunnelInitError, match=r'loop q: .*\(systems \[2\]\)'):
        PPC(PPCParams.paper(funnel_init='strict'), n=4).activate(X, R_IN, 0.0)
    report = PPC(PPCParams.paper(), n=4).activate(X, R_IN, 0.0)
    assert report.widened[0] == 'q'
    assert report.loops['q'].widened.tolist() == [False, False, True, False]
    assert report.loops['q'].rho_0_used.tolist() == [0.1, 0.1, 0.5 / 0.9, 0.1]


def test_vectorized_with_n_1_and_shapes():
    ctl = PPC(PPCParams.paper(), n=1, vectorized=True)
    ctl.activate(np.array([X0]), paper_reference(0.0), 0.0)
    u = ctl.update(np.array([X0]), paper_reference(0.0), 0.0)
    scalar = PPC(PPCParams.paper())
    scalar.activate(X0, paper_reference(0.0), 0.0)
    assert u.shape == (1, 2) and np.allclose(u[0], scalar.update(X0, paper_reference(0.0), 0.0),
                                             rtol=1e-12)
    with pytest.raises(ValueError, match='shape'):
        ctl.update(np.array(X0), paper_reference(0.0), 0.0)
    with pytest.raises(ValueError):
        PPC(PPCParams.paper(), n=3, vectorized=False)


# --- model-free by construction ---------------------------------------------------------------
ROS_FREE = ('law', 'equations', 'activation', 'ppc_params', 'schema', 'supervisor', 'filters',
            'reference', 'profiles', 'envelope')


def test_law_imports_neither_ros_nor_the_plant():
    for name in (f'{m}.py' for m in ROS_FREE):
        tree = ast.parse((ROOT / 'vsj_ppc_ros' / 'vsj_ppc_ros' / name).read_text())
        for node in ast.walk(tree):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ''] if isinstance(node, ast.ImportFrom) else [])
            for mod in mods:
                assert not mod.startswith(('rclpy', 'vsj_sim_ros')), (name, mod)
    code = (f'import sys; import {", ".join("vsj_ppc_ros." + m for m in ROS_FREE)}; '
            'print(sorted(m for m in sys.modules if m.startswith(("rclpy", "vsj_sim_ros"))))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == '[]'


def test_signals_carry_the_reference_of_the_step():
    from vsj_msgs_py.contract import PPC_SIGNAL_INDEX as I
    for n in (1, 3):
        ctl = PPC(PPCParams.paper(), n=n)
        x = np.tile([1.0, 0.0, 1.0248, 0.0, 2.15, 0.0], (n, 1)) if n > 1 else \
            np.array([1.0, 0.0, 1.0248, 0.0, 2.15, 0.0])
        ctl.activate(x, (1.0, 2.15), 0.0)
        ctl.update(x, (1.01, 2.16), 1e-3)
        sig = np.atleast_2d(ctl.signals)
        assert np.all(sig[:, I['q_d']] == 1.01) and np.all(sig[:, I['theta_k_d']] == 2.16)
        np.testing.assert_allclose(sig[:, I['e_q']], 1.0 - 1.01)


def test_snapshot_is_the_signal_layout_by_name_for_one_and_n_systems():
    from vsj_ppc_ros.law import Snapshot
    assert Snapshot._fields == PPC_SIGNAL_LABELS
    ctl = PPC(PPCParams.paper())
    assert ctl.snapshot is None
    ctl.activate(X_IN, R_IN, 0.0)
    u = ctl.update(X_IN, R_IN, 0.01)
    snap = ctl.snapshot
    assert tuple(snap) == tuple(ctl.signals) and (snap.u_m, snap.u_k) == tuple(u)
    assert snap.t == 0.01 and (snap.q_d, snap.theta_k_d) == R_IN
    vec = PPC(PPCParams.paper(), n=3)
    X = np.tile(X_IN, (3, 1))
    X[1, 0] += 0.5                                    # system 1 violates the q funnel
    vec.activate(np.tile(X_IN, (3, 1)), R_IN, 0.0)
    U = vec.update(X, R_IN, 0.01)
    snap = vec.snapshot
    np.testing.assert_array_equal(np.column_stack(snap), vec.signals)
    np.testing.assert_array_equal(snap.u_m, U[:, 0])
    assert snap.violated_q.tolist() == [0.0, 1.0, 0.0]


# --- the integral extension (theta_r_integral > 0; not the paper) -------------------------------
def _states(n, seed=0):
    """n states near X_IN along a made-up path (inside every funnel for the first ms)."""
    rng = np.random.default_rng(seed)
    return [np.array(X_IN) + rng.normal(0.0, [2e-4, 5e-3, 2e-3, 5e-3, 2e-4, 5e-3])
            for _ in range(n)]


def test_integral_extension_adds_the_running_sum_of_the_v_q_signal_to_eq_17():
    """Update j adds k_I s_vq(t_j) (t_j - t_{j-1}) to theta_i after its command, so step n
    uses theta_r = s_vq(t_n) + k_I sum_{0<j<n} s_vq(t_j) (t_j - t_{j-1}); the v_q loop's
    signal s_vq does not depend on theta_i, so the paper law on the same states gives it."""
    k_i = 7.0
    paper = PPC(PPCParams.paper())
    ext = PPC(PPCParams.paper(theta_r_integral=k_i))
    times = [0.0, 1e-4, 3e-4, 4e-4, 7e-4]
    for ctl in (paper, ext):
        ctl.activate(X_IN, R_IN, 0.0)
    integral = 0.0
    for j, (x, t) in enumerate(zip(_states(len(times)), times)):
        paper.update(x, R_IN, t)
        ext.update(x, R_IN, t)
        s_vq = sig(paper, 'theta_r')
        assert sig(ext, 'theta_r') == pytest.approx(s_vq + integral, rel=0, abs=1e-15)
        assert sig(ext, 'v_q') == sig(paper, 'v_q')           # loops before theta_r: unchanged
        if j > 0:
            integral += k_i * s_vq * (t - times[j - 1])
        assert ext.theta_i == pytest.approx(integral, rel=0, abs=1e-15)
    assert integral != 0.0


def test_integral_extension_off_is_the_paper_law_bit_for_bit():
    a, b = PPC(PPCParams.paper()), PPC(PPCParams.paper(theta_r_integral=0.0))
    for ctl in (a, b):
        ctl.activate(X_IN, R_IN, 0.0)
    for i, x in enumerate(_states(5, seed=1)):
        assert np.array_equal(a.update(x, R_IN, 1e-4 * i), b.update(x, R_IN, 1e-4 * i))
        assert np.array_equal(a.signals, b.signals)
    assert b.theta_i == 0.0


def test_integral_extension_is_bounded_reset_by_activation_and_kept_by_rearm():
    ctl = PPC(PPCParams.paper(theta_r_integral=1e4, theta_r_integral_limit=0.05,
                              on_violation='rearm'))
    ctl.activate(X_IN, R_IN, 0.0)
    x = np.array(X_IN)
    x[1] = 0.5                                    # e_vq = 0.5 rad/s: s_vq < 0
    for t in (1e-4, 2e-4, 3e-4):
        ctl.update(x, R_IN, t)
    assert ctl.theta_i == -0.05                  # clamped at the limit
    # A re-arm (q far outside its funnel) keeps theta_i and includes it in the theta
    # loop's error; q's loop re-armed around e_q = 0.5 keeps s_vq < 0, so it stays clamped.
    rearms = ctl.rearms
    ctl.update((1.5,) + tuple(x[1:]), R_IN, 4e-4)
    assert ctl.rearms == rearms + 1 and ctl.theta_i == -0.05
    # Re-armed at the theta loop's neutral point (M = 0: e/rho = 1/2) of the error that
    # includes theta_i: rho_theta(t0) = 2 (theta - s_vq - theta_i).
    assert sig(ctl, 'e_theta') == pytest.approx(x[2] - sig(ctl, 'theta_r'), abs=1e-15)
    assert sig(ctl, 'ratio_theta') == pytest.approx(0.5, rel=1e-12)
    ctl.activate(X_IN, R_IN, 1.0)
    assert ctl.theta_i == 0.0


def test_integral_extension_vectorized_equals_scalar_with_per_system_gains():
    gains = np.array([0.0, 5.0, 50.0])
    vec = PPC(PPCParams.paper(theta_r_integral=gains), n=3)
    one = [PPC(PPCParams.paper(theta_r_integral=float(g))) for g in gains]
    vec.activate(np.tile(X_IN, (3, 1)), R_IN, 0.0)
    for c in one:
        c.activate(X_IN, R_IN, 0.0)
    for i, x in enumerate(_states(6, seed=2)):
        u = vec.update(np.tile(x, (3, 1)), R_IN, 2e-4 * i)
        for j, c in enumerate(one):
            assert np.allclose(u[j], c.update(x, R_IN, 2e-4 * i), rtol=1e-13, atol=1e-12)
    assert np.allclose(vec.theta_i, [c.theta_i for c in one], rtol=1e-13, atol=1e-15)
    assert vec.theta_i[0] == 0.0 and vec.theta_i[2] != 0.0


@pytest.mark.parametrize('name, value', [('theta_r_integral', -1.0),
                                         ('theta_r_integral_limit', 0.0)])
def test_integral_extension_parameters_are_validated(name, value):
    with pytest.raises(ValueError, match=rf'{name} = .* allowed'):
        PPCParams.paper(**{name: value})


def test_after_skipped_periods_the_law_acts_on_the_elapsed_time():
    """A host stall: states at 1 kHz, then none for 10 ms. The next update uses the
    elapsed time everywhere the law has time in it: the funnels are rho(t - t0) of eq (2),
    the low-pass weighs the new velocity by 1 - exp(-2 pi f_c h) with h = 10 ms, and the
    integral adds k_I s_vq h -- not one period's worth of any of them."""
    f_c, k_i, h = 20.0, 7.0, 10e-3                  # [Hz], [1/s], [s]
    ppc = PPCParams.paper(velocity_filter='lowpass', velocity_filter_hz=f_c,
                          theta_r_integral=k_i)
    ctl, paper = PPC(ppc), PPC(PPCParams.paper())
    for c in (ctl, paper):
        c.activate(X_IN, R_IN, 0.0)
    paper.update(X_IN, R_IN, 0.0)
    rho_t0 = {loop: getattr(paper.snapshot, f'rho_{loop}') for loop in PPC_LOOPS}
    x = list(X_IN)
    ctl.update(x, R_IN, 1e-3)
    v_before, theta_i_before = X_IN[3], ctl.theta_i
    x[3] = 0.6                                       # the motor velocity moved in the stall
    t = 1e-3 + h
    ctl.update(x, R_IN, t)
    # eq (2) at the elapsed time, from each loop's rho(t0): that of the paper law activated
    # on the same state (theta_i(t0) = 0 and the filter's first sample change nothing at t0)
    for loop in PPC_LOOPS:
        lp = ppc.loops[loop]
        expected = (rho_t0[loop] - lp.rho_inf) * math.exp(-lp.l * t) + lp.rho_inf
        assert getattr(ctl.snapshot, f'rho_{loop}') == pytest.approx(expected, rel=1e-12)
    alpha = 1.0 - math.exp(-2.0 * math.pi * f_c * h)
    v_seen = v_before + alpha * (0.6 - v_before)
    assert ctl.snapshot.e_v_theta == pytest.approx(v_seen - ctl.snapshot.v_theta, rel=1e-12)
    assert alpha > 0.7 > 1.0 - math.exp(-2.0 * math.pi * f_c * 1e-3)   # not one period's
    paper.update(x[:3] + [v_seen] + x[4:], R_IN, t)
    s_vq = sig(paper, 'theta_r')                     # the paper law's theta_r is s_vq
    assert ctl.theta_i == pytest.approx(theta_i_before + k_i * s_vq * h, rel=1e-12, abs=1e-15)
