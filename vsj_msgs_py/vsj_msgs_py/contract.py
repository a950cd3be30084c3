"""The wire contract of docs/contract.md as constants and pure functions.

Nothing here imports ROS: the names, orders and the stiffness map are shared by the
nodes, the bag tools and the ROS-free numpy code alike.
"""

import numpy as np

# --- topics (defaults in the namespace /vsj; every node lets them be remapped) ----------
TOPIC_JOINT_STATES = '/vsj/joint_states'      # sensor_msgs/JointState, sim -> all
TOPIC_STIFFNESS = '/vsj/stiffness'            # std_msgs/Float64 [Nm/rad], sim -> all
TOPIC_VOLTAGE_COMMAND = '/vsj/voltage_command'  # std_msgs/Float64MultiArray [V], ctrl -> sim
TOPIC_REFERENCE = '/vsj/reference'            # trajectory_msgs/JointTrajectory, any -> ctrl
TOPIC_PPC_SIGNALS = '/vsj/ppc/signals'        # std_msgs/Float64MultiArray, ctrl -> all
TOPIC_DIAGNOSTICS = '/diagnostics'            # diagnostic_msgs/DiagnosticArray
TOPIC_CLOCK = '/clock'                        # rosgraph_msgs/Clock, sim (lockstep only)
# Extensions (extensions in docs/contract.md): external link torque for disturbance studies, and the
# real-time simulator's timing of every command: data = [stamp of the latest state [s],
# arrival delay after its sampling instant [s], latency after its publication [s]].
TOPIC_DISTURBANCE = '/vsj/disturbance_torque'  # std_msgs/Float64 [Nm], any -> sim
TOPIC_COMMAND_TIMING = '/vsj/sim/command_timing'  # std_msgs/Float64MultiArray, sim -> all

# Message type of every contract topic, as the ROS type name (also the rosbags name).
TOPIC_TYPES = {
    TOPIC_JOINT_STATES: 'sensor_msgs/msg/JointState',
    TOPIC_STIFFNESS: 'std_msgs/msg/Float64',
    TOPIC_VOLTAGE_COMMAND: 'std_msgs/msg/Float64MultiArray',
    TOPIC_REFERENCE: 'trajectory_msgs/msg/JointTrajectory',
    TOPIC_PPC_SIGNALS: 'std_msgs/msg/Float64MultiArray',
    TOPIC_DIAGNOSTICS: 'diagnostic_msgs/msg/DiagnosticArray',
    TOPIC_CLOCK: 'rosgraph_msgs/msg/Clock',
    TOPIC_DISTURBANCE: 'std_msgs/msg/Float64',
    TOPIC_COMMAND_TIMING: 'std_msgs/msg/Float64MultiArray',
}

# --- joints --------------------------------------------------------------------------
JOINT_LINK = 'vsj_link'                        # q [rad], effort tau_E [Nm] (eq 9)
JOINT_MOTOR = 'vsj_motor'                      # theta [rad], effort tau_m = k_theta u_m [Nm]
JOINT_STIFFNESS_MOTOR = 'vsj_stiffness_motor'  # theta_k [rad], effort tau_k = k_k u_k [Nm]
JOINT_NAMES = (JOINT_LINK, JOINT_MOTOR, JOINT_STIFFNESS_MOTOR)  # order on the wire
# Virtual joint: "stiffness in Nm/rad" wherever a reference is given.
JOINT_STIFFNESS = 'vsj_stiffness'

# State vector x = (q, dq, theta, dtheta, theta_k, dtheta_k) [rad, rad/s]; this is the
# order of the paper, of `initial_state` and of every numpy array in the package set.
STATE_LABELS = ('q', 'dq', 'theta', 'dtheta', 'theta_k', 'dtheta_k')
STATE_DIM = 6

COMMAND_DIM = 2               # voltage command data = [u_m, u_k] [V]
COMMAND_LABELS = ('u_m', 'u_k')

# --- N joints (the arm; docs/contract.md, "N joints") ---------------------------------------
# One joint (n = 1) is the contract above, names unchanged. For n >= 2 joint i = 1..n carries
# the suffix `_i` on every per-joint name; arrays are the one-joint layouts concatenated,
# joint 1 first: state (x_1, ..., x_n) with x_i = (q, dq, theta, dtheta, theta_k, dtheta_k),
# command [u_m_1, u_k_1, ..., u_m_n, u_k_n], JointState joints (link, motor, stiffness motor)
# per joint. Stiffness, disturbance torque and the controller's signals travel on one topic
# per joint.
PER_JOINT_TOPICS = (TOPIC_STIFFNESS, TOPIC_DISTURBANCE, TOPIC_PPC_SIGNALS)


def joint_suffix(i, n):
    """The suffix of joint i (1..n) of n joints: '' for n = 1, else '_i'."""
    if not 1 <= i <= n:
        raise ValueError(f'joint {i} of {n}: joints are numbered 1..{n}')
    return '' if n == 1 else f'_{i}'


def _per_joint(labels, n):
    return tuple(label + joint_suffix(i, n) for i in range(1, n + 1) for label in labels)


def joint_names(n=1):
    """Names on /vsj/joint_states for n joints, in wire order (JOINT_NAMES for n = 1;
    vsj_link_1, vsj_motor_1, vsj_stiffness_motor_1, vsj_link_2, ... otherwise)."""
    return _per_joint(JOINT_NAMES, n)


def reference_joint_names(n=1):
    """Joints a reference for n joints may name, per joint the link [rad], the stiffness
    motor [rad] and the virtual stiffness joint [Nm/rad] (vsj_link_i, vsj_stiffness_motor_i,
    vsj_stiffness_i; the unsuffixed names for n = 1)."""
    return _per_joint((JOINT_LINK, JOINT_STIFFNESS_MOTOR, JOINT_STIFFNESS), n)


def state_labels(n=1):
    """Labels of the 6n state entries (STATE_LABELS for n = 1; q_1, dq_1, ... otherwise)."""
    return _per_joint(STATE_LABELS, n)


def command_labels(n=1):
    """Labels of the 2n command entries (u_m, u_k for n = 1; u_m_1, u_k_1, ... otherwise)."""
    return _per_joint(COMMAND_LABELS, n)


def state_dim(n=1):
    """Length of the state of n joints (6n)."""
    return STATE_DIM * n


def command_dim(n=1):
    """Length of the voltage command of n joints (2n)."""
    return COMMAND_DIM * n


def joint_topic(topic, i, n=1):
    """The topic of joint i (1..n) for a per-joint topic (PER_JOINT_TOPICS): the topic itself
    for n = 1, else topic + '_i' (/vsj/stiffness_2)."""
    if topic not in PER_JOINT_TOPICS:
        raise ValueError(f'{topic} is not a per-joint topic ({", ".join(PER_JOINT_TOPICS)})')
    return topic + joint_suffix(i, n)

# --- actuator limits (the simulator saturates/stops at them, the controller respects them) --
VOLTAGE_LIMIT = 24.0          # [V] motor supply of the CompAct-VSA: |u_m|, |u_k| saturate here
VOLTAGE_LIMIT_MAX = 1000.0    # [V] the largest supply the simulator and the law accept
THETA_K_MIN = 0.3             # [rad] stiffness motor lower hard stop (keeps (11): sigma > 0)
THETA_K_MAX = 2.4             # [rad] stiffness motor upper hard stop (keeps (12): < Delta/n)

# --- /vsj/ppc/signals layout -----------------------------------------------------------
# Loops in cascade order of the contract (link chain first, then the stiffness chain).
PPC_LOOPS = ('q', 'v_q', 'theta', 'v_theta', 'theta_k', 'v_k')
PPC_OUTPUT_LOOPS = ('q', 'theta_k')      # the outputs' loops: their funnels are the specification
PPC_LOOP_QUANTITIES = ('e', 'rho', 'ratio', 'eps')   # e_i, rho_i, e_i/rho_i, eps_i
PPC_INTERMEDIATE = ('v_q', 'theta_r', 'v_theta', 'v_theta_k', 'u_m', 'u_k')


def _signal_labels():
    labels = ['t']                                   # time since activation [s]
    for loop in PPC_LOOPS:
        labels += [f'{quantity}_{loop}' for quantity in PPC_LOOP_QUANTITIES]
    labels += list(PPC_INTERMEDIATE)
    return tuple(labels)


PPC_SIGNAL_LABELS_CONTRACT = _signal_labels()   # the labels docs/contract.md fixes, in order
# Extension, appended after the contract labels (consumers index by label, so appending is
# compatible): the unsaturated voltage demand [V], a 0/1 flag per loop set at a step where
# e_i/rho_i left its band (violation), the running count of violations (all loops), and the
# reference the step used (q_d, theta_k_d) [rad].
PPC_SIGNAL_LABELS_EXTRA = (('u_m_demand', 'u_k_demand')
                           + tuple(f'violated_{loop}' for loop in PPC_LOOPS)
                           + ('violations_total', 'q_d', 'theta_k_d'))
PPC_SIGNAL_LABELS = PPC_SIGNAL_LABELS_CONTRACT + PPC_SIGNAL_LABELS_EXTRA
PPC_SIGNAL_INDEX = {label: i for i, label in enumerate(PPC_SIGNAL_LABELS)}

# --- stiffness map (eq 9) ----------------------------------------------------------------
# Table I geometry; the map is part of the contract because references may be given in
# Nm/rad on the virtual joint `vsj_stiffness`.
K_E_DEFAULT = 1.62e-4     # [Nm^2/rad^2]
DELTA_DEFAULT = 0.015     # [m]
N_DEFAULT = 0.006         # [-]


def stiffness(theta_k, K_E=K_E_DEFAULT, Delta=DELTA_DEFAULT, n=N_DEFAULT):
    """Joint stiffness sigma(theta_k) = K_E theta_k^2 / (Delta - n theta_k)^2 [Nm/rad], eq (9).

    Defined for Delta - n theta_k > 0 (eq 12); the caller keeps theta_k in range.
    Plain arithmetic: works on Python floats (no numpy overhead) and on numpy arrays.
    """
    return K_E * theta_k * theta_k / ((Delta - n * theta_k) ** 2)


def theta_k_from_stiffness(sigma, K_E=K_E_DEFAULT, Delta=DELTA_DEFAULT, n=N_DEFAULT):
    """Exact inverse of eq (9) on the physical branch 0 < theta_k < Delta/n.

    sqrt(sigma / K_E) = theta_k / (Delta - n theta_k)  =>  theta_k = s Delta / (1 + s n).
    Raises ValueError for sigma <= 0 or non-finite sigma (no theta_k realises it).
    """
    sig = np.asarray(sigma, dtype=float)
    if not np.all(np.isfinite(sig)) or np.any(sig <= 0.0):
        raise ValueError(f'stiffness must be finite and > 0 Nm/rad, got {sigma!r}')
    s = np.sqrt(sig / K_E)
    theta_k = s * Delta / (1.0 + s * n)
    return float(theta_k) if np.ndim(sigma) == 0 else theta_k


def theta_k_rate_from_stiffness(sigma, sigma_rate, K_E=K_E_DEFAULT, Delta=DELTA_DEFAULT,
                                n=N_DEFAULT):
    """d theta_k/dt [rad/s] of a stiffness trajectory sigma(t) [Nm/rad], rate [Nm/(rad s)].

    The chain rule through the inverse of eq (9) (`theta_k_from_stiffness`): with
    s = sqrt(sigma / K_E), theta_k = s Delta / (1 + s n), so
    d theta_k/d sigma = Delta / ((1 + s n)^2 2 sqrt(sigma K_E)). sigma > 0 (the caller has
    checked it with `theta_k_from_stiffness`).
    """
    sig = np.asarray(sigma, dtype=float)
    s = np.sqrt(sig / K_E)
    rate = np.asarray(sigma_rate, dtype=float) * Delta / (
        (1.0 + s * n) ** 2 * 2.0 * np.sqrt(sig * K_E))
    return float(rate) if np.ndim(rate) == 0 else rate


def theta_k_upper_bound(Delta=DELTA_DEFAULT, n=N_DEFAULT):
    """Construction limit (12): theta_k < Delta / n [rad]."""
    return Delta / n

