"""Velocity filters in front of the law (vsj_ppc_ros.filters): off by default and then the
paper's law bit for bit; the low-pass and the differentiator against hand-derived responses."""
import math

import numpy as np
import pytest

from vsj_ppc_ros.filters import VelocityFilter, filter_delay_s
from vsj_ppc_ros.law import PPC, PPCParams

X_IN = (1.0, 0.0, 1.0, 0.1, 2.15, 0.1)
R_IN = (1.0, 2.15)
H = 1e-3


def test_lowpass_step_response_is_first_order():
    f = VelocityFilter('lowpass', 50.0)
    f((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0)
    alpha = 1.0 - math.exp(-2 * math.pi * 50.0 * H)
    for k in range(1, 21):
        y = f((0.3, 1.0, 0.0, 2.0, 0.0, -1.0), k * H)
        expected = 1.0 - (1.0 - alpha) ** k             # unit step through v += alpha (w - v)
        assert y[1] == pytest.approx(expected, rel=1e-12)
        assert y[3] == pytest.approx(2 * expected, rel=1e-12) and y[0] == 0.3
    # After many time constants it is the input; the delay of a ramp is 1 / (2 pi f_c).
    assert filter_delay_s('lowpass', 50.0, H) == pytest.approx(1 / (2 * math.pi * 50.0))


def test_differentiator_tracks_a_ramp_with_its_documented_lag():
    f = VelocityFilter('differentiator', 100.0)
    slope = 0.5                                        # [rad/s]
    for k in range(400):
        t = k * H
        y = f((slope * t, 99.0, 0.0, 99.0, 2.0, 99.0), t)   # measured velocities ignored
    assert y[1] == pytest.approx(slope, rel=1e-9) and y[5] == pytest.approx(0.0, abs=1e-12)
    assert filter_delay_s('differentiator', 100.0, H) == pytest.approx(
        1 / (2 * math.pi * 100.0) + H / 2)


def test_off_by_default_is_the_paper_law_and_a_filter_changes_what_the_law_sees():
    assert PPCParams.paper().velocity_filter == 'none'
    a, b = PPC(PPCParams.paper()), PPC(PPCParams.paper(velocity_filter='lowpass',
                                                       velocity_filter_hz=20.0))
    for c in (a, b):
        c.activate(X_IN, R_IN, 0.0)
    x = list(X_IN)
    for k in range(1, 5):
        x[3] = 0.1 + 0.5 * k                          # a motor velocity step each sample
        ua, ub = a.update(x, R_IN, k * H), b.update(x, R_IN, k * H)
    assert a.snapshot.e_v_theta == pytest.approx(x[3] - a.snapshot.v_theta, rel=1e-12)
    assert b.snapshot.e_v_theta < a.snapshot.e_v_theta          # it sees a lagged velocity
    assert a.snapshot.u_m_demand != b.snapshot.u_m_demand and ua.shape == ub.shape == (2,)
    # The vectorized path filters per system the same way.
    v = PPC(PPCParams.paper(velocity_filter='lowpass', velocity_filter_hz=20.0), n=2)
    v.activate(np.tile(X_IN, (2, 1)), R_IN, 0.0)
    x = np.tile(X_IN, (2, 1))
    for k in range(1, 5):
        x[:, 3] = 0.1 + 0.5 * k
        U = v.update(x, R_IN, k * H)
    np.testing.assert_allclose(U[0], ub, rtol=1e-12)
    np.testing.assert_allclose(v.signals[1], b.signals, rtol=1e-12)


def test_bad_filter_settings_are_refused():
    with pytest.raises(ValueError, match='velocity_filter'):
        PPCParams.paper(velocity_filter='kalman')
    with pytest.raises(ValueError, match='velocity_filter_hz'):
        PPCParams.paper(velocity_filter_hz=0.0)
