"""The sensor model (vsj_sim_ros.sensors): encoders, noise, velocities by difference, checked
against hand-computed values, and the simulator node publishing exactly it."""
import math

import numpy as np
import pytest
from rclpy.parameter import Parameter

from rosutil import ros_executor, spin_future
from vsj_sim_ros import model
from vsj_sim_ros.driver import LockstepDriver
from vsj_sim_ros.sensors import SensorModel
from vsj_sim_ros.sim_node import VsjSimNode

RES14 = 2.0 * math.pi / 2 ** 14           # [rad] a 14-bit encoder
X = (1.0, 0.25, 1.0248, -3.0, 2.15, 0.5)


def test_encoder_quantizes_positions_to_whole_counts_and_keeps_model_velocities():
    s = SensorModel([RES14, RES14, 0.0])
    y = s.measure(X)
    # 1.0 rad = 2607.59 counts -> 2608; 1.0248 rad = 2672.26 counts -> 2672.
    assert y[0] == 2608 * RES14 and y[2] == 2672 * RES14
    assert abs(y[0] - 1.0) <= RES14 / 2 and abs(y[2] - 1.0248) <= RES14 / 2
    assert y[4] == 2.15 and (y[1], y[3], y[5]) == (0.25, -3.0, 0.5)


def test_velocity_by_backward_difference_of_the_published_positions():
    dt = 1e-3
    s = SensorModel([RES14] * 3, velocity_source='difference', dt=dt)
    y0 = s.measure(X)
    assert (y0[1], y0[3], y0[5]) == (0.0, 0.0, 0.0)         # no previous sample
    x1 = (1.0005, 0.5, 1.0248, -3.0, 2.1503, 0.3)
    y1 = s.measure(x1)
    # q: 2607.59 -> 2608.89 counts = 2608 -> 2609: one count in 1 ms = RES14 / dt.
    assert y1[0] == 2609 * RES14 and y1[1] == pytest.approx(RES14 / dt, rel=1e-12)
    assert y1[3] == 0.0                                     # theta did not change count
    # theta_k: 5606.37 -> 5607.15 counts = 5606 -> 5607.
    assert y1[5] == pytest.approx(RES14 / dt, rel=1e-12)
    cont = SensorModel(velocity_source='difference', dt=dt)
    cont.measure(X)
    assert cont.measure(x1)[1] == pytest.approx(0.5, rel=1e-9)    # 0.0005 rad / 1 ms


def test_noise_is_seeded_and_has_its_standard_deviation():
    std = [1e-3, 1e-2, 1e-3, 1e-2, 1e-3, 1e-2]
    a = SensorModel(noise_std=std, rng=np.random.default_rng(5))
    b = SensorModel(noise_std=std, rng=np.random.default_rng(5))
    ya = np.array([a.measure(X) for _ in range(4000)])
    yb = np.array([b.measure(X) for _ in range(4000)])
    assert np.array_equal(ya, yb)
    np.testing.assert_allclose(ya.std(axis=0), std, rtol=0.05)
    np.testing.assert_allclose(ya.mean(axis=0), X, atol=5e-4)


def test_n_joints_with_one_stream_each_equal_one_joint_at_a_time():
    std = [1e-4] * 6
    gens = [np.random.default_rng(s) for s in range(3)]
    batch = SensorModel([RES14] * 3, std, 'difference', 1e-3, gens)
    singles = [SensorModel([RES14] * 3, std, 'difference', 1e-3, np.random.default_rng(s))
               for s in range(3)]
    X3 = np.tile(X, (3, 1))
    for k in range(5):
        X3 = X3 + 1e-4 * k
        Y = batch.measure(X3)
        for i, s in enumerate(singles):
            np.testing.assert_array_equal(Y[i], s.measure(X3[i]))


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match='velocity_source'):
        SensorModel(velocity_source='estimate')
    with pytest.raises(ValueError, match='>= 0'):
        SensorModel([-1.0, 0.0, 0.0])


def test_lockstep_node_publishes_the_sensor_model_of_its_true_state():
    steps, rate = 200, 1000.0
    with ros_executor() as (executor, context):
        sim = VsjSimNode(context=context, parameter_overrides=[
            Parameter('mode', value='lockstep'), Parameter('rate_hz', value=rate),
            Parameter('encoder_resolution', value=[RES14] * 3),
            Parameter('velocity_source', value='difference')])
        truth = []

        def policy(t, y):
            truth.append(sim.state)
            return 3.0 * math.sin(20.0 * t), 1.0

        driver = LockstepDriver(steps, policy, context=context)
        executor.add_node(sim)
        executor.add_node(driver)
        assert spin_future(executor, driver.done, timeout_s=30.0)
        published = driver.x.copy()
    offline = SensorModel([RES14] * 3, velocity_source='difference', dt=1.0 / rate)
    expected = np.array([offline.measure(x) for x in truth])
    np.testing.assert_array_equal(published[:len(expected)], expected)
    counts = published[:, (0, 2, 4)] / RES14
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)
    assert np.any(published[:, 1] != 0.0)
    # The true state is the model's: RK4 of the policy's voltages.
    x = model.PAPER_INITIAL_STATE
    assert truth[0] == tuple(x)


def test_batch_runs_the_same_sensor_model_as_a_hand_built_loop():
    from vsj_ppc_ros.law import PPC, PPCParams
    from vsj_ppc_ros.profiles import paper_reference
    from vsj_studies import batch
    from vsj_studies.closed_loop import ClosedLoop

    rate, steps = 10000.0, 400
    res = batch.simulate(PPCParams.paper(), model.TABLE_I, 'paper', rate_hz=rate,
                         duration=steps / rate, encoder_resolution=[RES14] * 3,
                         velocity_source='difference', trace=('q', 'e_v_q', 'u_m'))
    loop = ClosedLoop(PPC(PPCParams.paper()), paper_reference, rate)
    sensor = SensorModel([RES14] * 3, velocity_source='difference', dt=1.0 / rate)
    x = model.PAPER_INITIAL_STATE
    y = tuple(sensor.measure(x))             # the law sees the measurement at k = 0 too
    loop.activate(y)
    for k in range(steps):
        if k:
            y = tuple(sensor.measure(x))
        u, x = loop.step(x, k, measured=y)
        assert res.trace['e_v_q'][k, 0] == pytest.approx(loop.law.snapshot.e_v_q, abs=1e-9)
        assert res.trace['u_m'][k, 0] == pytest.approx(u[0], abs=1e-9)
