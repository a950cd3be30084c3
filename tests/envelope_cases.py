"""Reference points for the envelope's tests (tests/test_envelope.py, the node's guard in
tests/test_ppc_node.py): each of `only_one_bound_violated` violates one default bound of
vsj_ppc_ros.envelope and no other."""
import numpy as np

THETA_K = 2.2           # [rad] a theta_kd inside the default range, held constant


def points(times, q, dq, tk=None, dtk=None):
    """(times (K,) [s], positions (K, 2) [rad], velocities (K, 2) [rad/s]) from per-output
    values; theta_kd defaults to THETA_K at rest."""
    times = np.asarray(times, dtype=float)
    tk = np.full_like(times, THETA_K) if tk is None else np.asarray(tk, dtype=float)
    dtk = np.zeros_like(times) if dtk is None else np.asarray(dtk, dtype=float)
    return times, np.column_stack([q, tk]), np.column_stack([dq, dtk])


def only_one_bound_violated():
    """{bound: (times, positions, velocities)} that violate that default bound alone, first
    at t = 0 (ramps and parabolas sampled with their exact slopes: the Hermite interpolant
    is the ramp or the parabola itself)."""
    ramp = np.array([0.0, 0.05, 0.1])       # [s]
    short = np.array([0.0, 0.04, 0.08])     # [s]
    still = np.zeros(3)
    return {
        'q_range': points([0.0], [1.6], [0.0]),                         # a setpoint
        'dq_max': points(ramp, 0.5 + 0.6 * ramp, 0.6 + still),          # 0.6 rad/s, no accel.
        'ddq_max': points(ramp, 1.0 + ramp ** 2, 2.0 * ramp),           # 2 rad/s^2, <= 0.2 rad/s
        'theta_k_range': points([0.0], [1.0], [0.0], [2.35], [0.0]),
        'dtheta_k_max': points(ramp, 1.0 + still, still, 2.15 + 0.9 * ramp, 0.9 + still),
        'ddtheta_k_max': points(short, 1.0 + still, still, 2.15 + 4.0 * short ** 2,
                                8.0 * short),                           # 8 rad/s^2, <= 0.64 rad/s
    }


# bound -> (the value at t = 0, how Violation.text states it)
EXPECTED = {'q_range': (1.6, 'q_d = 1.6 rad'), 'dq_max': (0.6, '|dq_d/dt| = 0.6 rad/s'),
            'ddq_max': (2.0, '|d2q_d/dt2| = 2 rad/s^2'),
            'theta_k_range': (2.35, 'theta_kd = 2.35 rad'),
            'dtheta_k_max': (0.9, '|dtheta_kd/dt| = 0.9 rad/s'),
            'ddtheta_k_max': (8.0, '|d2theta_kd/dt2| = 8 rad/s^2')}
