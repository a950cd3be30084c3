"""Pure reference profiles (no ROS, no model): q_d(t), theta_kd(t) [rad].

Each profile is written once on an operation set (`math` for a float t, `numpy` for an
array of times), like the plant in vsj_sim_ros.model: a float t costs a few microseconds,
an array of t is evaluated in one vectorized pass.
"""
import math

import numpy as np

# Section IV of the paper.
PAPER_Q_OFFSET = 1.0            # [rad]
PAPER_Q_AMPLITUDE = 0.1745      # [rad] (10 deg)
PAPER_THETA_K_BASE = 2.3        # [rad]
PAPER_THETA_K_STEP = 0.15       # [rad], height of each smoothed step
PAPER_THETA_K_SLOPE = 20.0      # [1/s], steepness of each logistic step
PAPER_SIGMA = (-0.3, 0.4, 0.906, 3.526, 4.032, 6.652, 7.158)   # step times sigma_i [s]


def _paper(t, sin, tanh):
    """q_d = 1 + 0.1745 sin t;  theta_kd = 2.3 + sum_i (-1)^i 0.15 / (1 + exp(-20 (t - sigma_i))).

    The logistic is evaluated as (1 + tanh(z/2))/2, which is the same function but cannot
    overflow for any t (exp(-z) would for t far before sigma_i).
    """
    q_d = PAPER_Q_OFFSET + PAPER_Q_AMPLITUDE * sin(t)
    theta_kd = PAPER_THETA_K_BASE
    half_slope = 0.5 * PAPER_THETA_K_SLOPE
    sign = -1.0                                           # (-1)^i, i = 1..7
    for sigma in PAPER_SIGMA:
        theta_kd = theta_kd + sign * PAPER_THETA_K_STEP * 0.5 * (
            1.0 + tanh(half_slope * (t - sigma)))
        sign = -sign
    return q_d, theta_kd


def paper_reference(t):
    """Reference of the paper's Section IV at time t [s]: (q_d, theta_kd) [rad].

    A float (or int) t returns two floats (math fast path); an array t returns two arrays
    of its shape.
    """
    if isinstance(t, (float, int)):
        return _paper(float(t), math.sin, math.tanh)
    t = np.asarray(t, dtype=float)
    return _paper(t, np.sin, np.tanh)


# --- generic profiles (vectorized over t; used by vsj-reference and the studies) -----------
def constant(t, value):
    """value for every t."""
    return np.full_like(np.asarray(t, dtype=float), float(value))


def sine(t, offset, amplitude, frequency_hz, phase=0.0):
    """offset + amplitude sin(2 pi f t + phase)."""
    t = np.asarray(t, dtype=float)
    return offset + amplitude * np.sin(2.0 * np.pi * frequency_hz * t + phase)


def smoothed_step(t, offset, amplitude, step_time, step_duration):
    """offset -> offset + amplitude, by a quintic smoothstep (C2) over [step_time,
    step_time + step_duration]."""
    s = np.clip((np.asarray(t, dtype=float) - step_time) / step_duration, 0.0, 1.0)
    return offset + amplitude * s ** 3 * (10.0 + s * (-15.0 + 6.0 * s))
