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


def _steps(t, base, height, tanh):
    """base + height sum_{i=1..7} (-1)^i / (1 + exp(-20 (t - sigma_i))), term by term.

    The logistic is evaluated as (1 + tanh(z/2))/2, which is the same function but cannot
    overflow for any t (exp(-z) would for t far before sigma_i).
    """
    value = base
    half_slope = 0.5 * PAPER_THETA_K_SLOPE
    sign = -1.0                                           # (-1)^i, i = 1..7
    for sigma in PAPER_SIGMA:
        value = value + sign * height * 0.5 * (1.0 + tanh(half_slope * (t - sigma)))
        sign = -sign
    return value


def paper_steps(t):
    """The paper's smoothed step pattern P(t) = sum_i (-1)^i / (1 + exp(-20 (t - sigma_i))).

    Values in [-1, 0] (sigma_i of Section IV, `PAPER_SIGMA`); theta_kd of the paper is
    2.3 + 0.15 P(t) [rad]. A float t returns a float (math), an array t an array.
    """
    if isinstance(t, (float, int)):
        return _steps(float(t), 0.0, 1.0, math.tanh)
    return _steps(np.asarray(t, dtype=float), 0.0, 1.0, np.tanh)


def _paper(t, sin, tanh):
    """q_d = 1 + 0.1745 sin t;  theta_kd = 2.3 + 0.15 P(t) (`paper_steps`)."""
    q_d = PAPER_Q_OFFSET + PAPER_Q_AMPLITUDE * sin(t)
    return q_d, _steps(t, PAPER_THETA_K_BASE, PAPER_THETA_K_STEP, tanh)


def paper_reference(t):
    """Reference of the paper's Section IV at time t [s]: (q_d, theta_kd) [rad].

    A float (or int) t returns two floats (math fast path); an array t returns two arrays
    of its shape.
    """
    if isinstance(t, (float, int)):
        return _paper(float(t), math.sin, math.tanh)
    t = np.asarray(t, dtype=float)
    return _paper(t, np.sin, np.tanh)


# --- the two-joint arm (issue 24; vsj_sim_ros.arm, config/arm_2dof.yaml) -----------------
# Joint 2 follows the paper's q_d shifted down by this [rad], so that q_d,2(0) = 0.5 rad, the
# arm's initial q_2 (arm.ARM_INITIAL_STATE); joint 1 follows the paper's reference.
ARM_JOINT2_Q_SHIFT = 0.5        # [rad]


def paper_joint2_reference(t):
    """Joint 2 of the arm's reference: the paper's q_d - 0.5 rad (ARM_JOINT2_Q_SHIFT), the
    paper's theta_kd [rad]; floats for a float t, arrays for an array t."""
    q_d, theta_k_d = paper_reference(t)
    return q_d - ARM_JOINT2_Q_SHIFT, theta_k_d


# The arm's default reference, one profile t -> (q_d, theta_kd) per joint, joint 1 first
# (vsj-reference -p profile:=arm; vsj_studies.scenarios.PAPER_ARM_REFERENCE).
ARM_PROFILES = (paper_reference, paper_joint2_reference)


# --- generic profiles (vectorized over t; used by vsj-reference and the studies) -----------
def constant(t, value):
    """value for every t."""
    return np.full_like(np.asarray(t, dtype=float), float(value))


def sine(t, offset, amplitude, frequency_hz, phase=0.0):
    """offset + amplitude sin(2 pi f t + phase)."""
    t = np.asarray(t, dtype=float)
    return offset + amplitude * np.sin(2.0 * np.pi * frequency_hz * t + phase)


def smoothstep5(s):
    """Quintic smoothstep 0 -> 1 on s in [0, 1] (C2: zero slope and curvature at both ends).

    S(s) = 10 s^3 - 15 s^4 + 6 s^5 on [0, 1], 0 before, 1 after; its largest slope is
    `SMOOTHSTEP5_MAX_SLOPE` = 15/8 (at s = 1/2). A float s returns a float (no numpy), an
    array s an array.
    """
    if isinstance(s, (float, int)):
        s = 0.0 if s <= 0.0 else (1.0 if s >= 1.0 else s)
    else:
        s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


SMOOTHSTEP5_MAX_SLOPE = 15.0 / 8.0
SMOOTHSTEP5_MAX_CURVATURE = 10.0 / math.sqrt(3.0)   # largest |S''|, at s = (3 - sqrt 3) / 6


def smoothstep5_derivatives(s):
    """(S'(s), S''(s)) of `smoothstep5` for an array s: 30 s^2 (1 - s)^2 and
    60 s (1 - s) (1 - 2 s) on [0, 1], 0 outside."""
    s = np.asarray(s, dtype=float)
    inside = (s > 0.0) & (s < 1.0)
    u = np.where(inside, s, 0.0)
    return (np.where(inside, 30.0 * u * u * (1.0 - u) ** 2, 0.0),
            np.where(inside, 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u), 0.0))


def smoothed_step(t, offset, amplitude, step_time, step_duration):
    """offset -> offset + amplitude, by `smoothstep5` (C2) over [step_time,
    step_time + step_duration]."""
    t = np.asarray(t, dtype=float)
    return offset + amplitude * smoothstep5((t - step_time) / step_duration)
