"""Command timing in the plant: a command acts from the instant it arrives (model.period_step),
checked against scipy's solve_ivp of eqs (6)-(10) with the input switched at the arrival."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vsj_sim_ros import model

X0 = model.PAPER_INITIAL_STATE
DT = 1e-3                    # [s]
U_OLD = np.array([3.0, -1.0])
U_NEW = np.array([-20.0, 4.0])


def reference(x, u_old, u_new, arrival, dt):
    """solve_ivp (DOP853, tight tolerances) over [0, arrival) then [arrival, dt)."""
    x = np.array(x, dtype=float)
    for (t0, t1), u in (((0.0, arrival), u_old), ((arrival, dt), u_new)):
        if t1 > t0:
            sol = solve_ivp(lambda t, y: model.dynamics(t, y, u), (t0, t1), x,
                            method='DOP853', rtol=1e-12, atol=1e-13)
            x = sol.y[:, -1]
    return x


@pytest.mark.parametrize('arrival', [0.0, 0.2e-3, 0.35e-3, 0.65e-3, 1e-3])
def test_piecewise_period_matches_solve_ivp(arrival):
    # 8 RK4 substeps per piece: fourth-order error <= 3e-10 rad/s here (docs/sim.md table).
    x = model.period_step(X0, U_OLD, U_NEW, arrival, DT, substeps=8)
    np.testing.assert_allclose(x, reference(X0, U_OLD, U_NEW, arrival, DT), rtol=0,
                               atol=5e-10)
    xs = model.period_step_scalar(X0, U_OLD, U_NEW, arrival, DT, substeps=8)
    np.testing.assert_allclose(xs, x, rtol=0, atol=1e-15)


def test_ends_of_the_period_are_the_old_semantics_exactly():
    new = model.rk4_step(X0, U_NEW, DT)
    old = model.rk4_step(X0, U_OLD, DT)
    assert np.array_equal(model.period_step(X0, U_OLD, U_NEW, 0.0, DT), new)   # retroactive
    assert np.array_equal(model.period_step(X0, U_OLD, U_NEW, -1.0, DT), new)
    assert np.array_equal(model.period_step(X0, U_OLD, U_NEW, DT, DT), old)    # next period
    assert np.array_equal(model.period_step(X0, U_OLD, U_NEW, 5.0, DT), old)


def test_vectorized_arrivals_equal_one_by_one():
    arrivals = np.array([0.0, 1e-4, 5e-4, 1e-3])
    X = np.tile(X0, (4, 1))
    out = model.period_step(X, np.tile(U_OLD, (4, 1)), np.tile(U_NEW, (4, 1)), arrivals, DT)
    for i, a in enumerate(arrivals):
        np.testing.assert_allclose(out[i], model.period_step(X0, U_OLD, U_NEW, a, DT),
                                   rtol=0, atol=1e-15)
    # The motor speed after the period, against arrival a: the voltage step acts for dt - a
    # on J w' = -B w + k u (eq 7 without the elastic torque's change, second order here):
    # d(dtheta) = (k du / B) (1 - exp(-B (dt - a) / J)).
    p = model.TABLE_I
    dth = out[:, 3] - out[-1, 3]
    expect = p.k_theta * (U_NEW[0] - U_OLD[0]) / p.B_theta * (
        1.0 - np.exp(-p.B_theta * (DT - arrivals) / p.J_theta))
    np.testing.assert_allclose(dth, expect, rtol=0.01, atol=1e-12)
