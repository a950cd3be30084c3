"""The reference envelope (vsj_ppc_ros.envelope), ROS-free: the bounds judged exactly on the
cubic Hermite interpolant the controller follows, against cases derived by hand."""
import math

import numpy as np
import pytest

from envelope_cases import EXPECTED, only_one_bound_violated, points as _pts
from vsj_ppc_ros.envelope import (BOUNDS, ENVELOPE_POLICIES, ENVELOPE_SPECS, PREFIX, Envelope,
                                  Violation)
from vsj_ppc_ros.profiles import paper_reference
from vsj_ppc_ros.reference import Trajectory, sample_points


def _only(violations):
    assert len(violations) == 1, [v.text() for v in violations]
    return violations[0]


# --- one cubic Hermite segment by hand -----------------------------------------------------------
def test_a_rest_to_rest_segment_has_its_extremes_where_the_cubic_has_them():
    """q: 1.0 -> 1.2 rad over h = 1 s, zero slopes at both ends: p(tau) = 1 + 0.6 tau^2 -
    0.4 tau^3, p' = 1.2 tau - 1.2 tau^2 (largest 0.3 rad/s at tau = 0.5 s), p'' = 1.2 - 2.4
    tau (+1.2 rad/s^2 at the start, -1.2 at the end)."""
    pts = _pts([0.0, 1.0], [1.0, 1.2], [0.0, 0.0])
    assert Envelope(dq_max=0.3, ddq_max=1.2).check_points(*pts) == []       # on the bounds
    v = _only(Envelope(dq_max=0.3 * (1 - 1e-6)).check_points(*pts))
    assert (v.bound, v.t) == ('dq_max', 0.5) and v.value == pytest.approx(0.3, rel=1e-14)
    v = _only(Envelope(ddq_max=1.2 * (1 - 1e-6)).check_points(*pts))
    assert (v.bound, v.t) == ('ddq_max', 0.0) and v.value == pytest.approx(1.2, rel=1e-14)


def test_a_segment_ending_at_rest_has_its_largest_acceleration_at_the_end():
    """q: 1.0 -> 1.2 rad over 1 s, slopes 0.3 then 0 rad/s (chord 0.2 rad/s): p = 1 + 0.3
    tau - 0.1 tau^3, p' = 0.3 - 0.3 tau^2 (largest 0.3 at the start), p'' = -0.6 tau:
    0 at the start, 0.6 rad/s^2 in magnitude at the end (t = 1 s)."""
    pts = _pts([0.0, 1.0], [1.0, 1.2], [0.3, 0.0])
    assert Envelope(dq_max=0.3, ddq_max=0.6).check_points(*pts) == []
    v = _only(Envelope(ddq_max=0.599).check_points(*pts))
    assert (v.bound, v.t) == ('ddq_max', 1.0) and v.value == pytest.approx(0.6, rel=1e-14)
    v = _only(Envelope(dq_max=0.299).check_points(*pts))
    assert (v.bound, v.t) == ('dq_max', 0.0) and v.value == pytest.approx(0.3, rel=1e-14)


def test_positions_between_points_are_judged_at_the_cubics_extremes():
    """q: 1 -> 1 rad over 1 s with slopes 1 rad/s at both ends: p = 1 + tau - 3 tau^2 + 2
    tau^3, p' = 1 - 6 tau + 6 tau^2 = 0 at tau = (3 -+ sqrt 3)/6, where p = 1 +- sqrt(3)/18:
    both points are inside q_range, the interior maximum and minimum are not."""
    pts = _pts([0.0, 1.0], [1.0, 1.0], [1.0, 1.0])
    wide = dict(dq_max=10.0, ddq_max=10.0)
    peak, t_peak = 1.0 + math.sqrt(3.0) / 18.0, (3.0 - math.sqrt(3.0)) / 6.0
    dip, t_dip = 1.0 - math.sqrt(3.0) / 18.0, (3.0 + math.sqrt(3.0)) / 6.0
    assert Envelope(q_range=(dip - 1e-6, peak + 1e-6), **wide).check_points(*pts) == []
    v = _only(Envelope(q_range=(0.5, peak - 1e-6), **wide).check_points(*pts))
    assert v.bound == 'q_range' and v.t == pytest.approx(t_peak, abs=1e-12)
    assert v.value == pytest.approx(peak, abs=1e-12)
    v = _only(Envelope(q_range=(dip + 1e-6, 1.5), **wide).check_points(*pts))
    assert v.bound == 'q_range' and v.t == pytest.approx(t_dip, abs=1e-12)
    assert v.value == pytest.approx(dip, abs=1e-12)


def test_a_straight_segment_has_no_interior_extremes():
    """A linear q (slopes equal to the chord, c = 0): the roots' linear case."""
    pts = _pts([0.0, 0.5, 1.0], [1.0, 1.1, 1.2], [0.2, 0.2, 0.2])
    assert Envelope(q_range=(1.0, 1.2), dq_max=0.2, ddq_max=1e-9).check_points(*pts) == []


# --- a sine sampled with its exact velocities --------------------------------------------------
A, W, C = 0.1, math.pi, 1.0       # q_d = C + A sin(W t): max |dq| = A W, max |ddq| = A W^2


@pytest.mark.parametrize('col', [0, 1], ids=['q', 'theta_k'])
def test_a_sampled_sine_is_detected_just_above_its_bounds_and_passes_just_below(col):
    """q_d (or theta_kd) = c + A sin(w t), A = 0.1 rad, w = pi rad/s, every 1 ms for 4 s with
    the exact velocities A w cos(w t): |dq/dt| <= A w = 0.314 rad/s (at t = 0, a point),
    |d2q/dt2| <= A w^2 = 0.987 rad/s^2 (at t = 0.5 s; the interpolant's end accelerations
    are exact to O(h^2) = 1e-6 here)."""
    t = np.arange(4001) * 1e-3
    y, dy = C + A * np.sin(W * t), A * W * np.cos(W * t)
    c = 2.2 if col else C
    y = y - C + c
    pts = _pts(t, y, dy) if col == 0 else _pts(t, np.full_like(t, 1.0), 0 * t, y, dy)
    rng, vmax, amax = (('q_range', 'dq_max', 'ddq_max'), ('theta_k_range', 'dtheta_k_max',
                                                          'ddtheta_k_max'))[col]
    span = (c - A - 1e-3, c + A + 1e-3)
    base = {rng: span}
    assert Envelope(**base, **{vmax: A * W * 1.001, amax: A * W * W * 1.001}).check_points(
        *pts) == []
    v = _only(Envelope(**base, **{vmax: A * W * 0.999, amax: A * W * W * 1.001})
              .check_points(*pts))
    assert (v.bound, v.t) == (vmax, 0.0) and v.value == pytest.approx(A * W, rel=1e-12)
    v = _only(Envelope(**base, **{vmax: A * W * 1.001, amax: A * W * W * 0.999})
              .check_points(*pts))
    # |sin(w t)| > 0.999 first at w t = pi/2 - acos(0.999): t = 0.4858 s.
    assert v.bound == amax and v.value == pytest.approx(A * W * W * 0.999, rel=5e-4)
    assert v.t == pytest.approx(0.5 - math.acos(0.999) / W, abs=2e-3)
    v = _only(Envelope(**{rng: (c - A + 1e-3, c + A + 1e-3)},
                       **{vmax: 1.0, amax: 2.0}).check_points(*pts))
    # sin(w t) < -0.99 first at w t = 3 pi/2 - acos(0.99): t = 1.455 s.
    assert v.bound == rng and v.t == pytest.approx(1.5 - math.acos(0.99) / W, abs=2e-3)


# --- each bound alone ----------------------------------------------------------------------------
@pytest.mark.parametrize('bound', BOUNDS)
def test_each_bound_violated_alone_is_the_one_named(bound):
    v = _only(Envelope().check_points(*only_one_bound_violated()[bound]))
    value, text = EXPECTED[bound]
    assert v.bound == bound and v.t == 0.0 and v.value == pytest.approx(value, rel=1e-9)
    line = v.text()
    assert '\n' not in line and text in line and 'at t = 0.0000 s' in line
    assert f'{PREFIX}{bound} = ' in line


def test_the_text_names_the_bound_the_value_and_the_time():
    v = Violation('dq_max', 0.61234567, 0.5, 1.25, 'rad/s')
    assert v.text() == ('reference outside the envelope: |dq_d/dt| = 0.612346 rad/s at t = '
                        '1.2500 s > reference_envelope.dq_max = 0.5 rad/s')
    v = Violation('theta_k_range', 2.35, (2.1, 2.3), 0.0, 'rad')
    assert v.text() == ('reference outside the envelope: theta_kd = 2.35 rad at t = 0.0000 s '
                        'outside reference_envelope.theta_k_range = [2.1, 2.3] rad')


def test_violations_come_sorted_by_time_one_per_bound():
    t = np.array([0.0, 1.0, 2.0, 3.0])
    pts = _pts(t, [1.0, 1.0, 1.0, 1.6], [0.0, 0.0, 0.0, 0.0])     # leaves q_range at t = 3
    found = Envelope().check_points(*pts)
    assert [v.bound for v in found] == ['ddq_max', 'dq_max', 'q_range']
    assert [v.t for v in found] == sorted(v.t for v in found)
    assert found[0].t == 2.0 and found[0].value == pytest.approx(6 * 0.6)   # (6 delta)/h


def test_a_setpoints_velocity_is_not_judged():
    """One point is held: the interpolant is constant, whatever velocity the point carries."""
    assert Envelope().check_points(*_pts([0.0], [1.0], [5.0], [2.2], [5.0])) == []


# --- references the node takes ---------------------------------------------------------------
def test_the_paper_reference_sampled_at_1ms_is_inside_the_defaults():
    """Section IV: q_d = 1 + 0.1745 sin t (|dq| <= 0.1745 rad/s, |ddq| <= 0.1745 rad/s^2) and
    theta_kd = 2.3 + 0.15 P(t) in [2.15, 2.3] rad, each logistic step of slope 20 1/s
    peaking at 0.15 * 20 / 4 = 0.75 rad/s and 0.15 * 400 / (6 sqrt 3) = 5.77 rad/s^2."""
    t = np.arange(10001) * 1e-3
    pos, vel = sample_points(paper_reference, t)
    assert Envelope().check_points(t, pos, vel) == []
    assert Envelope().check_trajectory(Trajectory(0.0, t, pos, vel)) == []
    # ... and the check sees the steps: just below their peak rates they are named.
    steep = 0.15 * 20.0 / 4.0
    curved = 0.15 * 400.0 / (6.0 * math.sqrt(3.0))
    assert _only(Envelope(dtheta_k_max=0.99 * steep).check_points(t, pos, vel)).bound == \
        'dtheta_k_max'
    assert Envelope(dtheta_k_max=1.01 * steep).check_points(t, pos, vel) == []
    assert _only(Envelope(ddtheta_k_max=0.99 * curved).check_points(t, pos, vel)).bound == \
        'ddtheta_k_max'
    assert Envelope(ddtheta_k_max=1.01 * curved).check_points(t, pos, vel) == []
    assert _only(Envelope(dq_max=0.1745 * 0.999).check_points(t, pos, vel)).t == 0.0


def test_pchip_waypoints_are_judged_on_their_monotone_slopes():
    """Waypoints q = 1.0, 1.2, 1.2 rad at 0, 1, 2 s without velocities: PCHIP slopes 0.3
    (one-sided three-point end: (3 * 0.2 - 0) / 2), 0 (a flat neighbour), 0 rad/s. So the
    first segment is the hand case above (|dq| <= 0.3 at t = 0, |ddq| = 0.6 at t = 1 s),
    the second is flat, and PCHIP never overshoots the waypoints."""
    traj = Trajectory(0.0, [0.0, 1.0, 2.0], [[1.0, 2.2], [1.2, 2.2], [1.2, 2.2]])
    np.testing.assert_allclose(traj.velocities[:, 0], [0.3, 0.0, 0.0], atol=1e-15)
    assert Envelope(q_range=(1.0, 1.2)).check_trajectory(traj) == []
    v = _only(Envelope(ddq_max=0.59).check_trajectory(traj))
    assert (v.bound, v.t) == ('ddq_max', 1.0) and v.value == pytest.approx(0.6, rel=1e-12)
    v = _only(Envelope(dq_max=0.29).check_trajectory(traj))
    assert (v.bound, v.t) == ('dq_max', 0.0) and v.value == pytest.approx(0.3, rel=1e-12)


# --- parameters ---------------------------------------------------------------------------------
def test_specs_are_the_envelopes_defaults_and_round_trip():
    names = [s.name for s in ENVELOPE_SPECS]
    assert names == [PREFIX + b for b in BOUNDS] + ['reference_envelope_policy']
    spec = {s.name: s for s in ENVELOPE_SPECS}
    assert spec['reference_envelope_policy'].choices == ENVELOPE_POLICIES
    assert spec['reference_envelope_policy'].default == 'refuse'
    env = Envelope()
    assert env.params() == {n: s.default for n, s in spec.items() if n in env.params()}
    assert all(type(v) is float for v in env.params().values() if not isinstance(v, list))
    assert all(type(x) is float for v in env.params().values() if isinstance(v, list)
               for x in v)
    assert Envelope.from_params(env.params()) == env == Envelope.from_params({})
    wider = env.scaled(dq_max=2.0, q_range=(0.3, 1.6))
    assert (wider.dq_max, wider.q_range, wider.ddq_max) == (2 * env.dq_max, (0.3, 1.6),
                                                             env.ddq_max)
    assert Envelope.from_params(wider.params()) == wider


@pytest.mark.parametrize('kw, text', [
    (dict(dq_max=0.0), 'reference_envelope.dq_max = 0.0 refused: allowed (0, inf) rad/s'),
    (dict(ddtheta_k_max=-1.0), 'reference_envelope.ddtheta_k_max = -1.0 refused'),
    (dict(ddq_max=math.nan), 'reference_envelope.ddq_max = nan refused'),
    (dict(dtheta_k_max=True), 'reference_envelope.dtheta_k_max = True refused'),
    (dict(q_range=(1.5, 0.4)), 'reference_envelope.q_range = [1.5, 0.4] refused: need min < max'),
    (dict(q_range=1.0), 'reference_envelope.q_range = 1.0 refused: allowed 2 values'),
    (dict(q_range=(0.4, 1.5, 2.0)), 'reference_envelope.q_range = [0.4, 1.5, 2.0] refused'),
    (dict(theta_k_range=(2.0, 2.5)), 'reference_envelope.theta_k_range = [2.0, 2.5] refused: '
     'allowed 2 values, each in [0.3, 2.4] rad'),
])
def test_bad_bounds_are_refused_naming_the_parameter_and_the_allowed_range(kw, text):
    with pytest.raises(ValueError) as err:
        Envelope(**kw)
    assert text in str(err.value)
