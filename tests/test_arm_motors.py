"""Per-arm motor parameters in the arm batch: each joint's model.VSAParams fields (B,), one
value per arm, as the link fields may be. A batch of arms with different motors equals each
arm alone bit for bit, through `arm.arm_rk4_step`, `subset_plant` and the batch's
compaction and early stop.
"""
import dataclasses
import os

import numpy as np
import pytest

from vsj_ppc_ros.law import PPCParams
from vsj_sim_ros import arm, model
from vsj_sim_ros.arm import ARM_INITIAL_STATE, ArmParams
from vsj_studies import batch
from vsj_studies.plants import row_voltage_limit, subset_plant, with_supply

from test_arm_batch import early_stop_each_arm_alone

CONFIG = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config')
RATE = 1000.0
TRACE = ('q', 'theta_k', 'u_m', 'u_k', 'ratio_q', 'ratio_v_theta')
SCALES = np.array([0.8, 1.0, 1.2])
TI = model.TABLE_I


def config(name, **changes):
    return dataclasses.replace(PPCParams.from_yaml(os.path.join(CONFIG, name)), **changes)


def motors(s):
    """Joint 1's J_theta, k_theta, K_E and joint 2's B_k scaled by s (float or (B,))."""
    return (TI.replace(J_theta=TI.J_theta * s, k_theta=TI.k_theta * s, K_E=TI.K_E * s),
            TI.replace(B_k=TI.B_k * s))


def per_arm(**changes):
    return ArmParams(motors=motors(SCALES), **changes)


def single(b, **changes):
    return ArmParams(motors=motors(float(SCALES[b])), **changes)


def test_joint_params_are_arms_by_joints_and_scalar_motors_unchanged():
    p = per_arm()
    assert np.shape(p.joint_params.J_theta) == (3, 2)
    np.testing.assert_array_equal(p.joint_params.J_theta[:, 0], TI.J_theta * SCALES)
    np.testing.assert_array_equal(p.joint_params.J_theta[:, 1], [TI.J_theta] * 3)
    np.testing.assert_array_equal(p.joint_params.B_k[:, 1], TI.B_k * SCALES)
    scalar = ArmParams().joint_params
    assert np.shape(scalar.J_theta) == (2,)
    np.testing.assert_array_equal(scalar.K_E, [TI.K_E, TI.K_E])
    with pytest.raises(ValueError, match='the same B arms'):
        ArmParams(motors=(TI.replace(J_k=TI.J_k * SCALES), TI.replace(B_k=np.ones(2))))
    with pytest.raises(ValueError, match=r'motors\[0\]\.J_theta'):
        ArmParams(motors=(TI.replace(J_theta=np.ones((2, 2))), TI))


def test_arm_rk4_step_with_per_arm_motors_equals_single_steps():
    p = per_arm(payload_mass=np.array([0.0, 0.3, 0.1]))
    rng = np.random.default_rng(5)
    x = np.tile(ARM_INITIAL_STATE, (3, 1)) + rng.normal(0.0, 0.05, (3, 12))
    u = rng.uniform(-30.0, 30.0, (3, 4))            # some saturate at 24 V
    out = arm.arm_rk4_step(x, u, 1e-3, p, substeps=2)
    dx = arm.arm_dynamics(0.0, x, u, p)
    energy = arm.arm_energy(x, p)
    for b in range(3):
        one = single(b, payload_mass=float(p.payload_mass[b]))
        np.testing.assert_array_equal(out[b], arm.arm_rk4_step(x[b], u[b], 1e-3, one, 2))
        np.testing.assert_array_equal(dx[b], arm.arm_dynamics(0.0, x[b], u[b], one))
        assert energy[b] == arm.arm_energy(x[b], one)
    x_eq, u_eq = arm.arm_gravity_equilibrium(arm.ARM_INITIAL_Q, 2.15, p)
    assert x_eq.shape == (3, 12)
    np.testing.assert_array_equal(x_eq[2], arm.arm_gravity_equilibrium(
        arm.ARM_INITIAL_Q, 2.15, single(2, payload_mass=0.1))[0])


def test_subset_plant_and_supply_take_whole_arms_of_motors():
    p = per_arm()
    sub = subset_plant(p, [4, 5, 0, 1])
    np.testing.assert_array_equal(sub.motors[0].J_theta, TI.J_theta * SCALES[[2, 0]])
    assert sub.motors[0].B_theta == TI.B_theta
    assert subset_plant(ArmParams(), [0, 1]).motors[1] is ArmParams().motors[1]
    np.testing.assert_array_equal(row_voltage_limit(p, 6), [24.0] * 6)
    rows = with_supply(p, np.array([24.0, 12.0, 20.0, 12.0, 24.0, 6.0]))
    np.testing.assert_array_equal(row_voltage_limit(rows, 6), [24, 12, 20, 12, 24, 6])
    with pytest.raises(ValueError, match='one per joint row'):
        with_supply(p, np.array([24.0, 12.0, 20.0]))


def test_a_batch_of_arms_with_their_own_motors_equals_each_arm_alone():
    ppc = config('ppc_1khz_envelope.yaml', on_violation='continue')
    spec = dict(rate_hz=RATE, duration=0.4, trace=TRACE)
    res = batch.simulate(ppc, per_arm(), **spec)
    assert (res.n, res.arms) == (6, 3)
    for b in range(3):
        one = batch.simulate(ppc, single(b), **spec)
        rows = [2 * b, 2 * b + 1]
        for name in TRACE:
            np.testing.assert_array_equal(res.trace[name][:, rows], one.trace[name],
                                          err_msg=name)
        np.testing.assert_array_equal(res.x_final[rows], one.x_final)
        for loop in one.max_ratio:
            np.testing.assert_array_equal(res.max_ratio[loop][rows], one.max_ratio[loop])
    assert not np.array_equal(res.x_final[0], res.x_final[4])     # the motors matter
    split = batch.simulate(ppc, per_arm(), shards=2, **spec)
    np.testing.assert_array_equal(split.x_final, res.x_final)


def test_early_stop_and_compaction_with_per_arm_motors(monkeypatch):
    # ppc_1khz_robust compacts; the arms stop at different times (arm 2 with 2 kg first).
    payloads = np.array([0.0, 0.5, 2.0])
    res = early_stop_each_arm_alone(
        monkeypatch, config('ppc_1khz_robust.yaml'), per_arm(payload_mass=payloads),
        lambda b: single(b, payload_mass=float(payloads[b])), dict(rate_hz=RATE, duration=0.2))
    stops = res.stopped_at[::2]
    assert len(set(stops[~np.isnan(stops)])) > 1        # one arm stops before the others
