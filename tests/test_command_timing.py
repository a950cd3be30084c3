"""Command timing in the plant: a command acts from the instant it arrives (model.period_step),
checked against scipy's solve_ivp of eqs (6)-(10) with the input switched at the arrival."""
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from scipy.integrate import solve_ivp
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from rosutil import ros_executor, spin_until
from vsj_msgs_py import contract, qos
from vsj_msgs_py.views import stamp_ns
from vsj_sim_ros import model
from vsj_sim_ros.sim_node import VsjSimNode
from vsj_sim_ros.timing import ArrivalDelays, PeriodIntegrator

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


def _rk4(x, u, h):
    return model.rk4_step(x, u, h, model.TABLE_I, 2)


def _rk4_scalar(x, u, h):
    return model.rk4_step_scalar(x, u[0], u[1], h, model.TABLE_I, 2)


def test_integrate_arrivals_rows_are_its_scalar_path_and_explicit_pieces():
    # The one primitive of "a command acts from its arrival" (period_step, the simulator's
    # PeriodIntegrator and the batch's DelayLine call it): three commands reaching
    # different rows at sorted offsets; each row is its scalar path given its own commands.
    X = np.tile(X0, (3, 1)) + np.array([[0.0] * 6, [0.01] * 6, [-0.02] * 6])
    U0 = np.array([[1.0, 0.0], [2.0, -1.0], [0.0, 3.0]])
    cmds = [(np.array([1e-4, 0.0, 3e-4]), np.array([[5.0, 1.0]] * 3), np.array([1, 0, 1], bool)),
            (np.array([4e-4, 2e-4, 3e-4]), np.array([[-4.0, 2.0]] * 3), np.array([1, 1, 1], bool)),
            (np.array([0.0, 9e-4, 0.0]), np.array([[7.0, -7.0]] * 3), np.array([0, 1, 0], bool))]
    x, u = model.integrate_arrivals(X, U0, cmds, DT, _rk4)
    for i in range(3):
        mine = [(float(a[i]), tuple(c[i]), True) for a, c, hit in cmds if hit[i]]
        xi, ui = model.integrate_arrivals_scalar(tuple(X[i]), tuple(U0[i]), mine, DT,
                                                 _rk4_scalar)
        np.testing.assert_allclose(x[i], xi, rtol=0, atol=1e-15)
        assert tuple(u[i]) == ui
    # Row 0 explicitly: 1 V piece to 0.1 ms, 5 V to 0.4 ms, -4 V to the end.
    x0 = model.rk4_step_scalar(tuple(X[0]), 1.0, 0.0, 1e-4, model.TABLE_I, 2)
    x0 = model.rk4_step_scalar(x0, 5.0, 1.0, 4e-4 - 1e-4, model.TABLE_I, 2)
    x0 = model.rk4_step_scalar(x0, -4.0, 2.0, DT - 4e-4, model.TABLE_I, 2)
    np.testing.assert_allclose(x[0], x0, rtol=0, atol=1e-15)


def test_integrate_arrivals_edge_cases():
    u0, u1, u2 = (1.0, 0.0), (5.0, 1.0), (-4.0, 2.0)
    # A command whose offset is below the previous one's switches at the previous one.
    late = model.integrate_arrivals_scalar(X0, u0, [(6e-4, u1, True), (2e-4, u2, True)], DT,
                                           _rk4_scalar)
    at = model.integrate_arrivals_scalar(X0, u0, [(6e-4, u1, True), (6e-4, u2, True)], DT,
                                         _rk4_scalar)
    assert late == at and late[1] == u2
    # No command: one RK4 step over the period with the voltage in force.
    assert model.integrate_arrivals_scalar(X0, u0, [], DT, _rk4_scalar) == (
        _rk4_scalar(X0, u0, DT), u0)
    # A NaN offset is integrated and raises, as a NaN arrival always did; the exception
    # carries the voltage in force.
    with pytest.raises(model.NonFiniteStateError) as err:
        model.integrate_arrivals_scalar(X0, u0, [(2e-4, u1, True), (float('nan'), u2, True)],
                                        DT, _rk4_scalar)
    assert err.value.u == u1


# --- the real-time simulator's command timing (vsj_sim_ros.timing), made-up instants --------

NS = 1_000_000                          # 1 ms period [ns]
S0 = 5_000_000_000                      # [ns] start of the period on the monotonic clock
P = model.TABLE_I


def test_arrival_mode_is_the_piecewise_period_step():
    pi = PeriodIntegrator('arrival', NS)
    pi.command(S0 - 100, tuple(U_OLD))                 # arrived before: held from s_k
    x1, u1 = pi.period(X0, S0 - NS, P)                 # the period before consumes it
    pi.command(S0 + 350_000, tuple(U_NEW))             # 0.35 ms into the period
    x2, u2 = pi.period(x1, S0, P, substeps=1)
    np.testing.assert_array_equal(x2, model.period_step_scalar(x1, U_OLD, U_NEW, 0.35e-3,
                                                               DT))
    assert u2 == (-20.0, 4.0) and pi.held == (-20.0, 4.0)
    # Two commands in one period: three pieces.
    pi.command(S0 + NS + 100_000, (1.0, 1.0))
    pi.command(S0 + NS + 600_000, (2.0, 2.0))
    x3, _ = pi.period(x2, S0 + NS, P)
    x = model.rk4_step_scalar(x2, -20.0, 4.0, 1e-4, P)
    x = model.rk4_step_scalar(x, 1.0, 1.0, 5e-4, P)
    x = model.rk4_step_scalar(x, 2.0, 2.0, 4e-4, P)
    np.testing.assert_allclose(x3, x, rtol=0, atol=1e-15)


def test_a_late_command_acts_in_the_period_it_arrives_in():
    pi = PeriodIntegrator('arrival', NS)
    pi.command(S0 + NS + 200_000, tuple(U_NEW))        # answers state k, arrives in k + 1
    xa, ua = pi.period(X0, S0, P)
    assert np.array_equal(xa, model.rk4_step_scalar(X0, 0.0, 0.0, DT, P)) and ua == (0.0, 0.0)
    xb, _ = pi.period(xa, S0 + NS, P)
    np.testing.assert_array_equal(xb, model.period_step_scalar(xa, (0.0, 0.0), U_NEW, 0.2e-3,
                                                               DT))


def test_next_period_delays_by_exactly_one_period_and_retroactive_applies_at_once():
    nxt = PeriodIntegrator('next_period', NS)
    nxt.command(S0 + 300_000, tuple(U_NEW))
    x1, u1 = nxt.period(X0, S0, P)
    assert np.array_equal(x1, model.rk4_step_scalar(X0, 0.0, 0.0, DT, P)) and u1 == (0.0, 0.0)
    x2, u2 = nxt.period(x1, S0 + NS, P)
    assert np.array_equal(x2, model.rk4_step_scalar(x1, -20.0, 4.0, DT, P)) and u2 == (-20.0, 4.0)
    retro = PeriodIntegrator('retroactive', NS)
    retro.command(S0 + 300_000, tuple(U_NEW))
    x1, _ = retro.period(X0, S0, P)
    assert np.array_equal(x1, model.rk4_step_scalar(X0, -20.0, 4.0, DT, P))


def test_watchdog_zero_and_saturation_and_bad_mode():
    pi = PeriodIntegrator('arrival', NS)
    pi.command(S0 + 100, (100.0, -100.0))
    x, u = pi.period(X0, S0, P, zero=True)
    assert np.array_equal(x, model.rk4_step_scalar(X0, 0.0, 0.0, DT, P)) and u == (0.0, 0.0)
    _, u = pi.period(x, S0 + NS, P)                     # kept: acts from the period start
    assert u == (24.0, -24.0)
    with pytest.raises(ValueError, match='command_timing'):
        PeriodIntegrator('soon', NS)


def test_a_sample_inside_the_period_is_its_first_part_and_consumes_nothing():
    """sampling: wake: the state h into the period, by hand (RK4 pieces) and by solve_ivp,
    and the period integrated afterwards is the one integrated without the sample."""
    pi = PeriodIntegrator('arrival', NS)
    pi.command(S0 - 100, tuple(U_OLD))
    x1, _ = pi.period(X0, S0 - NS, P)                  # U_OLD held from s_k
    pi.command(S0 + 350_000, tuple(U_NEW))             # 0.35 ms into the period
    xs, us = pi.sample(x1, S0, 200_000, P)             # before the arrival: U_OLD only
    assert np.array_equal(xs, model.rk4_step_scalar(x1, *U_OLD, 2e-4, P))
    assert us == tuple(U_OLD)
    xs, us = pi.sample(x1, S0, 600_000, P)             # after it: two pieces
    x = model.rk4_step_scalar(model.rk4_step_scalar(x1, *U_OLD, 3.5e-4, P), *U_NEW, 2.5e-4, P)
    np.testing.assert_allclose(xs, x, rtol=0, atol=1e-15)
    assert us == tuple(U_NEW)
    x8, _ = pi.sample(x1, S0, 600_000, P, substeps=8)
    np.testing.assert_allclose(x8, reference(x1, U_OLD, U_NEW, 0.35e-3, 0.6e-3), rtol=0,
                               atol=5e-10)
    assert pi.sample(x1, S0, 0, P)[0] is x1
    x2, _ = pi.period(x1, S0, P)                       # the command is still queued
    np.testing.assert_array_equal(x2, model.period_step_scalar(x1, U_OLD, U_NEW, 0.35e-3, DT))
    # Other semantics: what the period would hold there; the watchdog's 0 V.
    nxt = PeriodIntegrator('next_period', NS)
    nxt.command(S0 + 100_000, tuple(U_NEW))
    assert np.array_equal(nxt.sample(X0, S0, 500_000, P)[0],
                          model.rk4_step_scalar(X0, 0.0, 0.0, 5e-4, P))
    retro = PeriodIntegrator('retroactive', NS)
    retro.command(S0 + 700_000, tuple(U_NEW))
    assert np.array_equal(retro.sample(X0, S0, 500_000, P)[0],
                          model.rk4_step_scalar(X0, *U_NEW, 5e-4, P))
    xz, uz = pi.sample(x2, S0 + NS, 400_000, P, zero=True)
    assert np.array_equal(xz, model.rk4_step_scalar(x2, 0.0, 0.0, 4e-4, P)) and uz == (0.0, 0.0)


def test_arrival_delay_statistics():
    d = ArrivalDelays(size=3)
    for v in (1e-4, 2e-4, 3e-4, 1.5e-3):
        d.add(v)
    assert list(d.recent) == [2e-4, 3e-4, 1.5e-3] and d.n == 4
    st = ArrivalDelays.stats(d.all[:d.n], 1e-3)
    assert st['max_us'] == pytest.approx(1500.0) and st['over_one_period_fraction'] == 0.25
    assert st['p50_us'] == pytest.approx(250.0)


# --- the node: every command's arrival delay is measured and published ----------------------
class Answerer(Node):
    """Answers every new state with a constant command; collects the timing topic."""

    def __init__(self, context):
        super().__init__('test_answerer', context=context)
        self.timing, self.diag, self.stamps = [], [], []
        self.pub = self.create_publisher(Float64MultiArray, contract.TOPIC_VOLTAGE_COMMAND,
                                         qos.COMMAND_QOS)
        self.create_subscription(JointState, contract.TOPIC_JOINT_STATES, self.on_state,
                                 qos.STATE_QOS)
        self.create_subscription(Float64MultiArray, contract.TOPIC_COMMAND_TIMING,
                                 lambda m: self.timing.append(list(m.data)),
                                 qos.COMMAND_TIMING_QOS)
        self.create_subscription(DiagnosticArray, contract.TOPIC_DIAGNOSTICS,
                                 self.diag.append, 10)

    def on_state(self, msg):
        self.stamps.append(stamp_ns(msg))
        self.pub.publish(Float64MultiArray(data=[2.0, 0.5]))


@pytest.mark.parametrize('timing', ['arrival', 'next_period', 'retroactive'])
def test_realtime_node_reports_each_commands_arrival_delay(timing):
    with ros_executor() as (executor, context):
        sim = VsjSimNode(context=context, parameter_overrides=[
            Parameter('mode', value='realtime'), Parameter('rate_hz', value=200.0),
            Parameter('command_timing', value=timing),
            Parameter('diagnostics_period', value=0.1)])
        ans = Answerer(context)
        executor.add_node(sim)
        executor.add_node(ans)
        assert spin_until(executor, lambda: len(ans.timing) >= 50, 10.0)

        def diag_values():
            for arr in reversed(ans.diag):
                for st in arr.status:
                    if st.hardware_id == 'compact_vsa_sim':
                        return {kv.key: kv.value for kv in st.values}
            return {}
        assert spin_until(executor, lambda: 'arrival_delay_p50_us' in diag_values(), 5.0)
        values = diag_values()
    assert values['command_timing'] == timing
    rows = np.array(ans.timing)
    # Each row names the header stamp of a published state: on the grid of the stamps the
    # answerer saw, 1/200 s apart (float s: ~1e-7 s); it may not have seen every state.
    periods = (rows[:, 0] - ans.stamps[0] * 1e-9) * 200.0
    assert np.all(np.abs(periods - np.round(periods)) < 1e-3)
    assert np.all(np.min(np.abs(rows[:, :1] - np.array(ans.stamps)[None, :] * 1e-9),
                         axis=1) < 0.05)
    delay, latency = rows[:, 1], rows[:, 2]
    # Within two periods: the delay also counts the timer's lateness after the nominal
    # instant, which a slow machine adds to the answer's latency (CI: 3.7 + 1.6 ms at 200 Hz).
    assert np.all(latency >= 0.0) and 0.0 < np.median(delay) < 2.0 / 200.0
    # delay - latency = publication - nominal sampling instant: the timer's jitter, which on
    # a loaded machine reaches a few periods, and a tick a little early (a fraction of one).
    assert np.all(np.abs(delay - latency) < 0.1)
    assert float(values['arrival_delay_max_us']) > 0.0


@pytest.mark.parametrize('sampling', ['grid', 'wake'])
def test_realtime_states_are_the_plants_trajectory_at_their_stamps(sampling):
    """Real time, 500 Hz, a constant answer (2.0, 0.5) V: once it is in force, every
    published state is the solution of eqs (6)-(10) under that voltage at its own stamp
    (solve_ivp from the first such state). On the grid the stamps are k dt; with `wake`
    they are the instants the ticks woke, off the grid, and the states are sampled there."""
    with ros_executor() as (executor, context):
        sim = VsjSimNode(context=context, parameter_overrides=[
            Parameter('mode', value='realtime'), Parameter('rate_hz', value=500.0),
            Parameter('substeps', value=4), Parameter('sampling', value=sampling)])
        ans = Answerer(context)
        states = []
        ans.create_subscription(JointState, contract.TOPIC_JOINT_STATES,
                                lambda m: states.append((stamp_ns(m), list(m.position),
                                                         list(m.velocity))), qos.STATE_QOS)
        executor.add_node(sim)
        executor.add_node(ans)
        assert spin_until(executor, lambda: len(ans.timing) >= 150, 20.0)
    # In force from the state after the second command's (the first one switched from 0 V).
    first = ans.timing[1][0]
    rows = [(t, np.array([p[0], v[0], p[1], v[1], p[2], v[2]]))
            for t, p, v in states if t * 1e-9 > first + 0.01]
    assert len(rows) >= 50
    t_ns = np.array([r[0] for r in rows], dtype=np.int64)
    x = np.array([r[1] for r in rows])
    assert np.all(np.diff(t_ns) > 0)
    t = (t_ns - t_ns[0]) * 1e-9                                        # [s] since the first
    phase = (t_ns - t_ns[0]) % 2_000_000                               # [ns] in the 2 ms grid
    if sampling == 'grid':
        assert np.all(phase == 0)
    else:
        assert np.ptp(phase) > 0
    sol = solve_ivp(lambda _, y: model.dynamics(0.0, y, (2.0, 0.5)), (0.0, t[-1]),
                    x[0], method='DOP853', rtol=1e-12, atol=1e-13, t_eval=t)
    np.testing.assert_allclose(sol.y.T, x, rtol=0, atol=1e-8)


def test_wake_sampling_is_refused_in_lockstep():
    with ros_executor() as (executor, context):
        with pytest.raises(ValueError, match="sampling = 'wake' with mode = 'lockstep'"):
            VsjSimNode(context=context, parameter_overrides=[
                Parameter('mode', value='lockstep'), Parameter('sampling', value='wake')])
