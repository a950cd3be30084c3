"""The two-joint arm in the batch (issue 24, phase 3): B arms = 2 B joint rows of the law.

The reference loop here is written by hand from the pieces the batch is made of: the
vectorized law `PPC(params, n=2)` (one row per joint, each seeing its own state and
reference) and the arm's plant `arm.arm_rk4_step` on the 12-number state, at the simulator's
stamps. The batch runs the same code through `BatchLoop` / `ClosedLoop`, so they agree bit
for bit (asserted with assert_array_equal).
"""
import dataclasses
import os
import warnings

import numpy as np
import pytest

from vsj_ppc_ros.law import PPC, PPCParams
from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import arm, model
from vsj_sim_ros.arm import ARM_INITIAL_STATE, ArmParams
from vsj_sim_ros.sensors import SensorModel
from vsj_studies import batch
from vsj_studies.controllers import arm_ppc, stack_ppc
from vsj_studies.loop import BatchLoop, whole_systems
from vsj_studies.plants import plant_step

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')
RATE = 1000.0
TRACE = ('q', 'theta_k', 'u_m', 'u_k', 'q_d', 'ratio_q', 'ratio_v_theta')


def config(name, **changes):
    return dataclasses.replace(PPCParams.from_yaml(os.path.join(CONFIG, name)), **changes)


def arm_reference(t):
    """(2, 2) rows (q_d, theta_k_d): joint 1 the paper's, joint 2 its q_d - 0.5 rad."""
    q_d, theta_k_d = paper_reference(t)
    return np.array([[q_d, theta_k_d], [q_d - 0.5, theta_k_d]])


def hand_loop(ppc, plant=ArmParams(), duration=1.0, x0=ARM_INITIAL_STATE, delay=None,
              encoder=None):
    """One arm by hand: {signal: (steps, 2)} per joint row and the final 12-state."""
    law = PPC(ppc, n=2, vectorized=True)
    dt = 1.0 / RATE
    sensor = None if encoder is None else SensorModel(encoder, (0.0,) * 6, 'model', dt)
    x = np.array(x0, dtype=float)

    def measured(x):
        X = x.reshape(2, 6)
        return X if sensor is None else sensor.measure(X, None)

    law.activate(measured(x), arm_reference(0.0), 0.0)
    steps = int(round(duration * RATE))
    rec = {name: np.empty((steps, 2)) for name in TRACE}
    u_prev = np.zeros(4)
    for k in range(steps):
        t = model.step_stamp_s(k, RATE)
        U = law.update(measured(x), arm_reference(t), t)
        snap = law.snapshot
        X = x.reshape(2, 6)
        rec['q'][k], rec['theta_k'][k] = X[:, 0], X[:, 4]
        for name in TRACE[2:]:
            rec[name][k] = getattr(snap, name)
        u = U.reshape(-1)
        if delay is None:
            x = arm.arm_rk4_step(x, u, dt, plant)
        else:            # the old command up to the arrival t_k + d, this one after it
            offset = (k * dt + delay) - k * dt
            x = arm.arm_rk4_step(x, u_prev, offset, plant)
            x = arm.arm_rk4_step(x, u, dt - offset, plant)
            u_prev = u
    return rec, x


def assert_rows(res, rec, x_end, cols=(0, 1)):
    for name in TRACE:
        np.testing.assert_array_equal(res.trace[name][:, list(cols)], rec[name], err_msg=name)
    np.testing.assert_array_equal(res.x_final[list(cols)].reshape(-1), x_end)


ENVELOPE = config('ppc_1khz_envelope.yaml', on_violation='continue')


def test_one_arm_equals_the_hand_loop_bit_for_bit():
    res = batch.simulate(ENVELOPE, ArmParams(), rate_hz=RATE, duration=1.0, trace=TRACE)
    rec, x_end = hand_loop(ENVELOPE)
    assert (res.n, res.arms, res.joints) == (2, 1, 2)
    assert res.trace_t.shape == (1000,)
    assert_rows(res, rec, x_end)
    # the default x(0) and reference of an arm batch
    np.testing.assert_array_equal(rec['q'][0], [1.0, 0.5])
    np.testing.assert_array_equal(rec['q_d'][0], [1.0, 0.5])


def test_per_joint_gains_equal_the_hand_loop_with_per_row_arrays():
    joints = [config('ppc_1khz_exact.yaml'), config('ppc_1khz_robust.yaml')]
    ppc = arm_ppc(joints)
    assert np.shape(ppc.loops['v_theta'].kappa) == (2,)
    res = batch.simulate(ppc, ArmParams(), rate_hz=RATE, duration=0.3, trace=TRACE)
    rec, x_end = hand_loop(stack_ppc(joints), duration=0.3)
    assert_rows(res, rec, x_end)
    # two arms: the joints' values tiled in joint-row order, both arms the same run
    two = arm_ppc(joints, arms=2)
    k1, k2 = (p.loops['v_theta'].kappa for p in joints)
    np.testing.assert_array_equal(two.loops['v_theta'].kappa, [k1, k2, k1, k2])
    res2 = batch.simulate(two, ArmParams(), rate_hz=RATE, duration=0.3, trace=TRACE)
    assert res2.arms == 2
    assert_rows(res2, rec, x_end, cols=(2, 3))
    with pytest.raises(ValueError, match='velocity_filter differs'):
        arm_ppc([joints[0], ENVELOPE])


def test_a_batch_of_arms_equals_each_arm_alone():
    payloads = np.array([0.0, 0.4, 1.5])
    spec = dict(rate_hz=RATE, duration=0.5, trace=TRACE)
    res = batch.simulate(ENVELOPE, ArmParams(payload_mass=payloads), **spec)
    assert (res.n, res.arms) == (6, 3)
    for b, p in enumerate(payloads):
        one = batch.simulate(ENVELOPE, ArmParams(payload_mass=float(p)), **spec)
        rows = [2 * b, 2 * b + 1]
        for name in TRACE:
            np.testing.assert_array_equal(res.trace[name][:, rows], one.trace[name])
        np.testing.assert_array_equal(res.x_final[rows], one.x_final)
        for loop in one.max_ratio:
            np.testing.assert_array_equal(res.max_ratio[loop][rows], one.max_ratio[loop])
            np.testing.assert_array_equal(res.first_violation[loop][rows],
                                          one.first_violation[loop])
        assert res.arm_summary(b)['first_broken_joint'] == one.arm_first(0)[0]
    # shards split arms: the same bits for any split
    split = batch.simulate(ENVELOPE, ArmParams(payload_mass=payloads), shards=2, **spec)
    np.testing.assert_array_equal(split.x_final, res.x_final)
    np.testing.assert_array_equal(split.trace['u_m'], res.trace['u_m'])


def early_stop_each_arm_alone(monkeypatch, ppc, plant, alone, spec):
    """The batch of plant's arms with early stop: compaction drops whole arms only, and each
    arm b equals the batch of alone(b) (its ArmParams) bit for bit. Returns the result."""
    compactions = []
    original = BatchLoop._compact

    def counting(self, loop, X):
        compactions.append(int(self.dead.sum()))
        return original(self, loop, X)

    monkeypatch.setattr(BatchLoop, '_compact', counting)
    res = batch.simulate(ppc, plant, early_stop=True, **spec)
    assert compactions and all(c % 2 == 0 for c in compactions)
    for b in range(res.arms):
        rows = [2 * b, 2 * b + 1]
        np.testing.assert_array_equal(res.stopped_at[rows[0]], res.stopped_at[rows[1]])
        one = batch.simulate(ppc, alone(b), early_stop=True, **spec)
        np.testing.assert_array_equal(res.stopped_at[rows], one.stopped_at)
        np.testing.assert_array_equal(res.x_final[rows], one.x_final)
        for loop in one.max_ratio:
            np.testing.assert_array_equal(res.max_ratio[loop][rows], one.max_ratio[loop])
    return res


def test_early_stop_stops_the_whole_arm_and_compaction_keeps_whole_arms(monkeypatch):
    # ppc_1khz_robust (no filter, no integral: the batch compacts) breaks every arm early:
    # arm 1 (payload 0.5) at joint 1 first, arm 0 (payload 0) at joint 2's q funnel last.
    payloads = np.array([0.0, 0.5, 2.0])
    res = early_stop_each_arm_alone(
        monkeypatch, config('ppc_1khz_robust.yaml'), ArmParams(payload_mass=payloads),
        lambda b: ArmParams(payload_mass=float(payloads[b])), dict(rate_hz=RATE, duration=0.2))
    assert not np.any(np.isnan(res.stopped_at))
    summary = res.arm_summary(0)
    assert not summary['held'] and not res.arm_ok.any()
    assert (summary['first_broken_joint'], summary['first_broken_loop']) == (2, 'q')
    assert summary['first_broken_t_s'] == summary['stopped_at_s'] == res.stopped_at[0]
    # joint 1 of arm 0 stopped with its arm, unbroken
    assert res.first(0)[0] is None and res.summary(0)['held']
    assert res.arm_first(1)[0] == 1


def test_a_diverging_arm_is_frozen_whole_and_the_others_step():
    from vsj_studies import loop
    plant = ArmParams(payload_mass=np.array([0.0, 1.0, 2.0]))
    X = np.tile(np.reshape(ARM_INITIAL_STATE, (2, 6)), (3, 1))
    X[3, 1] = np.inf                                  # arm 1, joint 2
    U = np.full((6, 2), 3.0)
    out, bad = loop._step_isolating(X, U, 1e-3, plant, 1)
    np.testing.assert_array_equal(bad, [False, False, True, True, False, False])
    np.testing.assert_array_equal(out[2:4], X[2:4])
    for b in (0, 2):
        rows = slice(2 * b, 2 * b + 2)
        np.testing.assert_array_equal(out[rows], plant_step(
            X[rows], U[rows], 1e-3, batch.subset_plant(plant, [2 * b, 2 * b + 1])))
    np.testing.assert_array_equal(whole_systems(np.array([False, True, False, False]), 2),
                                  [True, True, False, False])


def test_command_delay_per_arm_equals_the_hand_loop():
    ppc = config('ppc_1khz_exact.yaml')
    res = batch.simulate(ppc, ArmParams(), rate_hz=RATE, duration=0.2, trace=TRACE,
                         command_delay=3e-4)
    rec, x_end = hand_loop(ppc, duration=0.2, delay=3e-4)
    assert_rows(res, rec, x_end)


def test_encoders_per_joint_row_equal_the_hand_loop():
    ppc = config('ppc_1khz_exact.yaml')
    res_enc = (2 * np.pi / 2 ** 16,) * 3
    res = batch.simulate(ppc, ArmParams(), rate_hz=RATE, duration=0.2, trace=TRACE,
                         encoder_resolution=res_enc)
    rec, x_end = hand_loop(ppc, duration=0.2, encoder=res_enc)
    assert_rows(res, rec, x_end)


def test_noise_streams_are_per_joint_row_and_independent_of_shards():
    spec = dict(rate_hz=RATE, duration=0.1, noise_std=(1e-6,) * 6, trace=('u_m',))
    plant = ArmParams(payload_mass=np.array([0.0, 0.3, 0.6]))
    one = batch.simulate(ENVELOPE, plant, **spec)
    split = batch.simulate(ENVELOPE, plant, shards=3, **spec)
    np.testing.assert_array_equal(one.trace['u_m'], split.trace['u_m'])
    np.testing.assert_array_equal(one.max_true_ratio, split.max_true_ratio)


def test_kernel_engine_warns_and_runs_numpy_for_the_arm():
    spec = dict(rate_hz=RATE, duration=0.05, trace=('u_m',))
    with pytest.warns(batch.KernelFallbackWarning, match='no arm'):
        res = batch.simulate(ENVELOPE, ArmParams(), engine='kernel', **spec)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        ref = batch.simulate(ENVELOPE, ArmParams(), engine='numpy',
                             x0=np.reshape(ARM_INITIAL_STATE, (1, 12)), **spec)
    np.testing.assert_array_equal(res.trace['u_m'], ref.trace['u_m'])


def test_arm_reference_rows_and_subsets():
    from vsj_studies.scenarios import ArmReference, References, paper_joint2_reference
    ref = ArmReference((References(q_off=np.array([1.0, 0.9])), paper_joint2_reference))
    assert (ref.arms, ref.n) == (2, 4)
    q, tk = ref(0.3)
    q1, tk1 = paper_reference(0.3)
    np.testing.assert_allclose(q, [q1, q1 - 0.5, q1 - 0.1, q1 - 0.5], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(tk[1::2], [tk1, tk1])
    one = ref.subset([2, 3])
    assert one.n == 2
    np.testing.assert_array_equal(one(0.3)[0], q[2:])
    common = batch.PAPER_ARM_REFERENCE.for_arms(3)
    assert common.n == 6 and common.subset([0, 1, 4, 5]).n == 4
    assert ArmReference((lambda t: (np.zeros(2), np.zeros(2)),) * 2).subset([0, 1]) is None


def test_unsupported_inputs_are_refused_by_name():
    with pytest.raises(ValueError, match='one per joint row'):
        batch.simulate(ENVELOPE, ArmParams(), duration=0.01,
                       voltage_limit=np.array([24.0, 12.0, 6.0]))
    with pytest.raises(ValueError, match='x0 of shape'):
        batch.simulate(ENVELOPE, ArmParams(), duration=0.01, x0=model.PAPER_INITIAL_STATE[:5])
    with pytest.raises(ValueError, match='reference'):
        batch.simulate(ENVELOPE, ArmParams(), batch.References.paper(), duration=0.01)
    with pytest.raises(ValueError, match='2 joints'):
        batch.simulate(ENVELOPE, ArmParams(m=(2.0,), l=(0.4,), lc=(0.2,), I=(0.027,),
                                           C=(0.0,)), duration=0.01)
    with pytest.raises(ValueError, match='whole arms'):
        batch.subset_plant(ArmParams(payload_mass=np.array([0.0, 1.0])), [1, 2])
