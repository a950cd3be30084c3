"""vsj_bringup.supervised: the controller's supervisor and law on the model, without ROS.

Its recorded-delays mode against its own lockstep mode and against the simulator's rules
(a command acts from its arrival, the state is held until the first one arrives).
"""
import math
import os

import numpy as np
import pytest

from vsj_bringup.supervised import SupervisedLoop, inside_funnels
from vsj_ppc_ros.reference import Trajectory
from vsj_sim_ros import model

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                      'ppc_1khz_envelope.yaml')
SETPOINT = (1.0, 2.15)


def _loop(**kw):
    x0 = model.gravity_equilibrium(*SETPOINT)[0]
    return SupervisedLoop(CONFIG, x0, Trajectory(math.nan, [0.0], [SETPOINT]), **kw)


def test_recorded_zero_delays_are_the_lockstep_loop_bit_for_bit():
    a, b = _loop(delay=0, seed=3), _loop(delays=np.zeros(300), seed=3)
    for _ in range(300):
        a.step()
        b.step()
        assert a.x == b.x


def test_unanswered_states_hold_the_joint_until_the_first_command_arrives():
    """Two states not answered (inf), then answers 0.4 ms after their state: the state is
    held for two periods (the law does not run on them), then released in the period of the
    first arrival, from its start (the brake of hold_until_command)."""
    delays = np.r_[np.inf, np.inf, np.full(10, 0.4e-3)]
    lp = _loop(delays=delays, noise=0.0)
    x0 = lp.x
    lp.step()
    lp.step()
    assert lp.x == x0 and not lp.sup.ever_active
    st = lp.step()
    assert st.action == 'law' and lp.x != x0
    u = st.u
    assert lp.x == model.rk4_step_scalar(x0, u[0], u[1], lp.dt)


def test_a_late_command_acts_from_its_arrival_inside_a_later_period():
    """An answer 1.5 periods after its state: the period after it switches from the voltage
    in force to it at 0.5 dt (model.period_step_scalar)."""
    lp = _loop(delays=np.r_[0.0, 1.5e-3, np.full(10, np.inf)], noise=0.0)
    lp.step()                                   # k = 0: answered at once, released
    u0 = lp._u
    x1 = lp.x
    st1 = lp.step()                             # k = 1: its answer arrives at 2.5 dt
    assert lp.x == model.rk4_step_scalar(x1, u0[0], u0[1], lp.dt)
    x2 = lp.x
    lp.step()                                   # k = 2: not answered; the period of arrival
    want = model.period_step_scalar(x2, u0, st1.u, 0.5 * lp.dt, lp.dt)
    assert lp.x == pytest.approx(want, abs=1e-15)


def test_inside_funnels_is_eq_2_of_the_output_loops():
    t = np.array([0.0, 1.0])
    rho1 = 0.09 * math.exp(-4.0) + 0.01                     # Table II q and theta_k funnels
    e = np.array([[0.099, -0.099], [rho1 * 1.001, 0.0]])
    assert inside_funnels(CONFIG, e, t).tolist() == [True, False]
    e[1, 0] = rho1 * 0.999
    assert inside_funnels(CONFIG, e, t).tolist() == [True, True]
