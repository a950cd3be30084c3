"""A planar two-joint arm of CompAct-VSA joints in the vertical plane. Pure numpy, no ROS.

Each joint has the motor and stiffness-motor dynamics of the one-joint model, eqs (7), (8)
with the elastic and resistant torques (9), (10) and the hard stop on theta_k (limits
(11)-(12)); the rigid links replace eq (6) by the standard two-link dynamics (reduced
model: the motor kinetics are decoupled from the links):

    M(q) q'' + c(q, q') + g(q) + C q' = tau_E(theta - q, theta_k) + tau_ext

    M_11 = I_1 + I_2 + m_1 l_c1^2 + m_2 (l_1^2 + l_c2^2 + 2 l_1 l_c2 cos q_2)
    M_12 = I_2 + m_2 (l_c2^2 + l_1 l_c2 cos q_2),    M_22 = I_2 + m_2 l_c2^2
    c    = m_2 l_1 l_c2 sin q_2 (-2 q_1' q_2' - q_2'^2,  q_1'^2)
    g    = ((m_1 l_c1 + m_2 l_1) g sin q_1 + m_2 l_c2 g sin(q_1 + q_2),  m_2 l_c2 g sin(q_1 + q_2))

q = (q_1, q_2) [rad], q_1 from the downward vertical, q_2 relative to link 1; I_i [kg m^2]
about link i's centre of mass, l_ci [m] from joint i to it, C = diag(C_1, C_2) [Nm s/rad].

State of N joints: x = (x_1, ..., x_N), x_i = (q_i, q_i', theta_i, theta_i', theta_k,i,
theta_k,i') [rad, rad/s], 6N numbers; input u = (u_m1, u_k1, ..., u_mN, u_kN) [V], 2N.
x of shape (6N,) or (B, 6N) for B arms at once, u (2N,) or (B, 2N); each arm may have its
own links and motors (ArmParams fields (B,), one value per arm).

The joints' eqs (7)-(10), the hard stop, the voltage saturation and the RK4 integrator are
those of `vsj_sim_ros.model` (its `rk4_step` and `dynamics` with the links' accelerations
in place of eq (6)); this module adds the links. N = 2 is the arm; N = 1 is the one-joint
model itself (a single link: M = I_1 + m_1 l_c1^2 and g_l = m_1 g l_c1 in eq (6)); N >= 3
is not implemented.
"""
import dataclasses
import functools
import math
from dataclasses import dataclass

import numpy as np

from vsj_msgs_py.contract import STATE_DIM, COMMAND_DIM, stiffness
from vsj_msgs_py.numeric import fmt_value
from vsj_msgs_py.spec import load_params_file
from vsj_sim_ros import model
from vsj_sim_ros.model import PARAM_SPECS, TABLE_I, VSAParams, check_param_range

MAX_JOINTS = 2
# The fields of a joint's model.VSAParams that an arm of N >= 2 joints does not use: eq (6)'s
# link (its links are the arm's `links.*` and `gravity`).
VSA_LINK_FIELDS = ('M', 'm', 'l_c', 'C', 'g')

# Per-link parameters (one value per link) of the simulator node's `links.*`, and the arm's
# scalars. Each entry: node parameter name -> (ArmParams field, default, unit, description,
# lower bound, lower bound inclusive); no upper bound (l_c is bounded by l separately).
LINK_SPECS = {
    'links.m': ('m', (2.0, 1.0), 'kg', 'link mass', 0.0, False),
    'links.l': ('l', (0.4, 0.3), 'm', 'link length (joint to next joint, or to the tip)',
                0.0, False),
    'links.lc': ('lc', (0.2, 0.15), 'm', 'joint to the link centre of mass', 0.0, True),
    'links.I': ('I', (0.027, 0.0075), 'kg m^2', 'link inertia about its centre of mass',
                0.0, True),
    'links.C': ('C', (0.0, 0.0), 'Nm s/rad', 'link friction coefficient', 0.0, True),
}
ARM_SCALAR_SPECS = {
    'gravity': ('gravity', 9.81, 'm/s^2', 'gravity acceleration', 0.0, True),
    'payload_mass': ('payload_mass', 0.0, 'kg', 'point mass at the tip of the last link',
                     0.0, True),
}


def _per_link(value):
    """A per-link value as a float, or an array of floats (B,) for B arms."""
    return float(value) if np.ndim(value) == 0 else np.asarray(value, dtype=float)


@dataclass(frozen=True)
class ArmParams:
    """Parameters of an arm of N = 1 or 2 CompAct-VSA joints, validated on construction.

    Parameters
    ----------
    m, l, lc, I, C : tuple or list of N values
        Per link: mass [kg] (> 0), length [m] (> 0), joint to centre of mass [m]
        (0 <= lc <= l), inertia about the centre of mass [kg m^2] (>= 0), link friction
        [Nm s/rad] (>= 0). A value may be an array (B,) for B arms simulated together.
    gravity : float
        Gravity acceleration [m/s^2] (>= 0).
    payload_mass : float
        A point mass [kg] (>= 0, may be (B,)) at the tip of the last link, at distance l_N
        from joint N. It is folded into the last link by the parallel-axis theorem:
        m_N' = m_N + p, l_cN' = l_cN + p (l_N - l_cN) / m_N' (the combined centre of mass),
        I_N' = I_N + m_N (l_cN - l_cN')^2 + p (l_N - l_cN')^2 (about that centre), so
        that m_N' l_cN' = m_N l_cN + p l_N and I_N' + m_N' l_cN'^2 = I_N + m_N l_cN^2
        + p l_N^2. With p = 0 the link is unchanged bit for bit.
    motors : tuple of N model.VSAParams, optional
        Joint i's motor, stiffness motor, stiffness geometry, supply and hard stops
        (Table I each by default). A field is a float, or an array (B,) for B arms
        simulated together (one value per arm). Their link fields (M, m, l_c, C, g and
        g_l) are NOT used: the links are the arm's.

    Attributes
    ----------
    Derived on construction:
    m_eff, lc_eff, I_eff : tuples, the links with the payload folded in (primed above).
    joint_params : model.VSAParams whose fields are (N,) arrays, one entry per joint: the
        motors as `model.rk4_step` takes them (used for N = 2); (B, N) arrays, arm b's
        joints in row b, as soon as one motor field is per arm (B,).
    single : model.VSAParams of the one-joint model equal to an arm of N = 1 (the motor's
        fields, M = I_1' + m_1' l_c1'**2, m = m_1', l_c = l_c1', C = C_1, g = gravity).
    inertia_1, inertia_2, coupling, gravity_1, gravity_2 : the constants of M(q) and g(q)
        (N = 2, link 2 with the payload): I_1 + m_1 l_c1^2 + m_2 l_1^2, I_2 + m_2 l_c2^2,
        m_2 l_1 l_c2 [kg m^2], (m_1 l_c1 + m_2 l_1) g, m_2 l_c2 g [Nm]; None for N = 1.
    """

    m: tuple = LINK_SPECS['links.m'][1]
    l: tuple = LINK_SPECS['links.l'][1]
    lc: tuple = LINK_SPECS['links.lc'][1]
    I: tuple = LINK_SPECS['links.I'][1]
    C: tuple = LINK_SPECS['links.C'][1]
    gravity: float = ARM_SCALAR_SPECS['gravity'][1]
    payload_mass: float = ARM_SCALAR_SPECS['payload_mass'][1]
    motors: tuple = None
    m_eff: tuple = dataclasses.field(init=False, repr=False, compare=False)
    lc_eff: tuple = dataclasses.field(init=False, repr=False, compare=False)
    I_eff: tuple = dataclasses.field(init=False, repr=False, compare=False)
    joint_params: VSAParams = dataclasses.field(init=False, repr=False, compare=False)
    single: VSAParams = dataclasses.field(init=False, repr=False, compare=False)
    inertia_1: float = dataclasses.field(init=False, repr=False, compare=False)
    inertia_2: float = dataclasses.field(init=False, repr=False, compare=False)
    coupling: float = dataclasses.field(init=False, repr=False, compare=False)
    gravity_1: float = dataclasses.field(init=False, repr=False, compare=False)
    gravity_2: float = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        n_links = self._validate_links(put)
        motors = (TABLE_I,) * n_links if self.motors is None else tuple(self.motors)
        put('motors', motors)
        self._validate_motors(n_links)
        m, l, lc, inertia = (list(getattr(self, f)) for f in ('m', 'l', 'lc', 'I'))
        p = self.payload_mass
        m_tip = m[-1] + p
        lc_tip = lc[-1] + p * (l[-1] - lc[-1]) / m_tip
        inertia[-1] = (inertia[-1] + m[-1] * (lc[-1] - lc_tip) ** 2
                       + p * (l[-1] - lc_tip) ** 2)
        m[-1], lc[-1] = m_tip, lc_tip
        put('m_eff', tuple(m))
        put('lc_eff', tuple(lc))
        put('I_eff', tuple(inertia))
        put('joint_params', _joint_params(motors))
        put('single', motors[0].replace(M=inertia[0] + m[0] * lc[0] ** 2, m=m[0],
                                        l_c=lc[0], C=self.C[0], g=self.gravity)
            if n_links == 1 else None)
        g = self.gravity
        if n_links == 2:
            put('inertia_1', inertia[0] + m[0] * lc[0] ** 2 + m[1] * l[0] ** 2)
            put('inertia_2', inertia[1] + m[1] * lc[1] ** 2)
            put('coupling', m[1] * l[0] * lc[1])
            put('gravity_1', (m[0] * lc[0] + m[1] * l[0]) * g)
            put('gravity_2', m[1] * lc[1] * g)
        else:
            for name in ('inertia_1', 'inertia_2', 'coupling', 'gravity_1', 'gravity_2'):
                put(name, None)

    def _validate_links(self, put):
        """Check the per-link lists and scalars; returns N. Messages name the parameter."""
        n_links = len(self.m) if isinstance(self.m, (list, tuple)) else 0
        if n_links > MAX_JOINTS:
            raise NotImplementedError(
                f'parameter links.m = {self.m!r} has {n_links} links: the arm model is '
                f'implemented for 1 or {MAX_JOINTS} joints only (the general serial chain '
                f'is not)')
        if n_links == 0:
            raise ValueError(f'parameter links.m = {self.m!r} refused: one value per link '
                             f'needed (1 or {MAX_JOINTS} links)')
        for key, (field, _, unit, _, lo, lo_incl) in LINK_SPECS.items():
            values = getattr(self, field)
            if not isinstance(values, (list, tuple)) or len(values) != n_links:
                raise ValueError(f'parameter {key} = {values!r} refused: one value per link '
                                 f'needed, {n_links} (as links.m has)')
            values = tuple(_per_link(v) for v in values)
            put(field, values)
            for i, v in enumerate(values):
                check_param_range(f'{key}[{i}]', v, lo, math.inf, lo_incl, unit)
        for key, (field, _, unit, _, lo, lo_incl) in ARM_SCALAR_SPECS.items():
            value = _per_link(getattr(self, field))
            put(field, value)
            check_param_range(key, value, lo, math.inf, lo_incl, unit)
        for i in range(n_links):
            if np.any(np.asarray(self.lc[i]) > np.asarray(self.l[i])):
                raise ValueError(
                    f'parameter links.lc[{i}] = {self.lc[i]!r} m refused: the centre of mass '
                    f'lies on the link, allowed [0, links.l[{i}] = {fmt_value(self.l[i])}] m')
            if np.any(self.I[i] + self.m[i] * self.lc[i] ** 2 <= 0.0):
                raise ValueError(
                    f'parameter links.I[{i}] = {self.I[i]!r} kg m^2 refused: with '
                    f'links.lc[{i}] = {self.lc[i]!r} m link {i + 1} has no inertia about its '
                    f'joint (I + m lc^2 must be > 0)')
        return n_links

    def _validate_motors(self, n_links):
        if len(self.motors) != n_links:
            raise ValueError(f'motors: {len(self.motors)} VSAParams given, one per joint '
                             f'needed ({n_links})')
        for i, motor in enumerate(self.motors):
            if not isinstance(motor, VSAParams):
                raise ValueError(f'motors[{i}] = {motor!r} refused: a model.VSAParams needed')
            for name in PARAM_SPECS:
                if np.ndim(getattr(motor, name)) > 1:
                    raise ValueError(f'parameter motors[{i}].{name} refused: a float or one '
                                     'value per arm (B,) needed')
            motor.validate(prefix=f'motors[{i}].')
        arms = {np.size(getattr(motor, name)) for motor in self.motors for name in PARAM_SPECS
                if np.ndim(getattr(motor, name))}
        if len(arms) > 1:
            raise ValueError(f'motors: per-arm fields of {sorted(arms)} values refused: one '
                             'value per arm, the same B arms for every field')

    @property
    def n_joints(self):
        """N, the number of joints (= links)."""
        return len(self.m)

    def replace(self, **changes):
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_mapping(cls, values, motors=None):
        """ArmParams from the simulator node's parameter values (dotted names).

        Reads `joints`, `links.m`, `links.l`, `links.lc`, `links.I`, `links.C`, `gravity`
        and `payload_mass` (a missing one takes its default; other names are ignored).
        `joints`, if given, must equal the length of every `links.*` list.
        """
        kwargs = {spec[0]: values[key] for key, spec in {**LINK_SPECS,
                                                         **ARM_SCALAR_SPECS}.items()
                  if key in values}
        joints = values.get('joints')
        if joints is not None:
            for key, spec in LINK_SPECS.items():
                links = kwargs.get(spec[0], spec[1])
                if not isinstance(links, (list, tuple)) or len(links) != joints:
                    raise ValueError(f'parameter {key} = {links!r} refused: one value per '
                                     f'link needed, joints = {joints}')
        return cls(motors=motors, **kwargs)

    @classmethod
    def from_yaml(cls, path, node_name='vsj_sim', motors=None):
        """ArmParams from a ROS 2 params file (vsj_msgs_py.spec.load_params_file)."""
        return cls.from_mapping(load_params_file(path, node_name), motors)


def _joint_params(motors):
    """The joints' VSAParams as one, fields (N,) (all floats) or (B, N) (some per arm)."""
    fields = {name: [getattr(j, name) for j in motors] for name in PARAM_SPECS}
    if all(np.ndim(v) == 0 for values in fields.values() for v in values):
        return VSAParams(**{name: np.array(values) for name, values in fields.items()})
    arms = max(np.size(v) for values in fields.values() for v in values)
    return VSAParams(**{name: np.stack([np.broadcast_to(np.asarray(v, dtype=float), (arms,))
                                        for v in values], axis=-1)
                        for name, values in fields.items()})


ARM_DEFAULT = ArmParams()


# --- the links ----------------------------------------------------------------------------
def _link_terms(q, dq, p):
    """M(q) entries (M_11, M_12, M_22) [kg m^2] and c + g + C q' (h_1, h_2) [Nm], N = 2."""
    q1, q2 = q[..., 0], q[..., 1]
    dq1, dq2 = dq[..., 0], dq[..., 1]
    bc = p.coupling * np.cos(q2)
    bs = p.coupling * np.sin(q2)
    m22 = p.inertia_2
    m12 = m22 + bc
    m11 = p.inertia_1 + m12 + bc
    g2 = p.gravity_2 * np.sin(q1 + q2)
    g1 = p.gravity_1 * np.sin(q1) + g2
    h1 = bs * (-2.0 * dq1 * dq2 - dq2 * dq2) + g1 + p.C[0] * dq1
    h2 = bs * dq1 * dq1 + g2 + p.C[1] * dq2
    return m11, m12, m22, h1, h2


def _two_link_accelerations(p, q, dq, tau_E, tau_ext):
    """q'' (..., 2) [rad/s^2]: M(q) q'' = tau_E + tau_ext - c - g - C q' by the 2x2 inverse."""
    m11, m12, m22, h1, h2 = _link_terms(q, dq, p)
    tau = tau_E + tau_ext
    r1 = tau[..., 0] - h1
    r2 = tau[..., 1] - h2
    det = m11 * m22 - m12 * m12          # >= (I_1 + m_1 l_c1^2) M_22 > 0
    return np.stack(((m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det), axis=-1)


def arm_mass_matrix(q, params=ARM_DEFAULT):
    """M(q) (..., N, N) [kg m^2] of the links at q (..., N) [rad]."""
    q = np.asarray(q, dtype=float)
    if params.n_joints == 1:
        return np.asarray(params.single.M, dtype=float)[..., None, None] * np.ones(
            q.shape[:-1] + (1, 1))
    m11, m12, m22, _, _ = _link_terms(q, np.zeros_like(q), params)
    m11, m12, m22 = np.broadcast_arrays(m11, m12, m22)
    return np.stack([np.stack([m11, m12], axis=-1), np.stack([m12, m22], axis=-1)], axis=-2)


def arm_gravity_torque(q, params=ARM_DEFAULT):
    """g(q) (..., N) [Nm], the links' gravity torques at q (..., N) [rad]."""
    q = np.asarray(q, dtype=float)
    if params.n_joints == 1:
        return (params.single.g_l * np.sin(q[..., 0]))[..., None]
    _, _, _, g1, g2 = _link_terms(q, np.zeros_like(q), params)
    return np.stack(np.broadcast_arrays(g1, g2), axis=-1)


# --- state layout ---------------------------------------------------------------------------
def _per_joint(x, u, params):
    """x (..., 6N) -> (..., N, 6), u (..., 2N) -> (..., N, 2), shapes checked."""
    n = params.n_joints
    x = np.asarray(x, dtype=float)
    if x.shape[-1:] != (STATE_DIM * n,):
        raise ValueError(f'arm state of shape {x.shape} refused: (..., {STATE_DIM * n}) '
                         f'needed for {n} joints')
    x = x.reshape(x.shape[:-1] + (n, STATE_DIM))
    if u is not None:
        u = np.asarray(u, dtype=float)
        if u.shape[-1:] != (COMMAND_DIM * n,):
            raise ValueError(f'arm input of shape {u.shape} refused: (..., {COMMAND_DIM * n})'
                             f' voltages needed for {n} joints')
        u = u.reshape(u.shape[:-1] + (n, COMMAND_DIM))
    return x, u


def _flat(y):
    return y.reshape(y.shape[:-2] + (-1,))


def _single_tau_ext(tau_ext):
    tau_ext = np.asarray(tau_ext, dtype=float)
    return tau_ext[..., 0] if tau_ext.ndim else tau_ext


# --- public API ------------------------------------------------------------------------------
def arm_dynamics(t, x, u, params=ARM_DEFAULT, tau_ext=0.0):
    """dx/dt of the arm (python-control style f(t, x, u, params)).

    Pure physics, as `model.dynamics`: the input is used as given (no saturation), theta_k
    clamped into the hard stops only inside the torques (9)-(10).

    Parameters
    ----------
    t : float
        Time [s] (unused: the arm is time-invariant).
    x : (6N,) or (B, 6N) array
        State, per joint (q, q', theta, theta', theta_k, theta_k') [rad, rad/s].
    u : (2N,) or (B, 2N) array
        Voltages (u_m1, u_k1, ..., u_mN, u_kN) [V].
    params : ArmParams
    tau_ext : float or (..., N) array
        External torque on each link [Nm] (zero by default).

    Returns
    -------
    (..., 6N) array, dx/dt [rad/s, rad/s^2]. N = 1 is `model.dynamics` with `params.single`.
    """
    if params.n_joints == 1:
        _per_joint(x, u, params)
        return model.dynamics(t, x, u, params.single, _single_tau_ext(tau_ext))
    xj, uj = _per_joint(x, u, params)
    return _flat(model.dynamics(t, xj, uj, params.joint_params, tau_ext,
                                link=functools.partial(_two_link_accelerations, params)))


def arm_rk4_step(x, u, dt, params=ARM_DEFAULT, substeps=1, tau_ext=0.0):
    """One sample period dt [s] of the arm: `model.rk4_step` with the links' dynamics.

    Each joint's voltages saturate at its motor's voltage_limit (`model.saturate`) and are
    held over the period (zero-order hold); classic RK4 with `substeps` substeps; after
    every substep each joint's theta_k is clamped into its hard stops and a velocity into
    the stop zeroed, and inside the RK4 stages the torques (9)-(10) use theta_k clamped.

    Parameters
    ----------
    x : (6N,) or (B, 6N) array
        State [rad, rad/s] (layout of `arm_dynamics`).
    u : (2N,) or (B, 2N) array
        Voltages [V].
    dt : float
        Sample period [s].
    params : ArmParams
    substeps : int
        RK4 substeps per period.
    tau_ext : float or (..., N) array
        External torque on each link [Nm].

    Returns
    -------
    The new state, with the shape of x broadcast against u and the parameters. N = 1 is
    `model.rk4_step` with `params.single`, bit for bit.

    Raises
    ------
    ValueError
        A non-finite voltage, or x, u of the wrong length.
    model.NonFiniteStateError
        A non-finite state given or produced.
    """
    if params.n_joints == 1:
        _per_joint(x, u, params)
        return model.rk4_step(x, u, dt, params.single, substeps, _single_tau_ext(tau_ext))
    xj, uj = _per_joint(x, u, params)
    return _flat(model.rk4_step(xj, uj, dt, params.joint_params, substeps, tau_ext,
                                link=functools.partial(_two_link_accelerations, params)))


def arm_energy(x, params=ARM_DEFAULT):
    """Mechanical energy [J] of the arm at x (..., 6N).

    Link kinetic 1/2 q'^T M(q) q' + link potential (m_1 l_c1 + m_2 l_1) g (1 - cos q_1)
    + m_2 l_c2 g (1 - cos(q_1 + q_2)) (zero hanging down, its gradient is g(q)) + per joint
    1/2 J_theta theta'^2 + 1/2 J_k theta_k'^2 + 1/2 sigma(theta_k) (theta - q)^2, the motor
    and spring terms of `model.energy` (exact potential of (9)-(10) only when
    K_R = K_E Delta, see there). N = 1 is `model.energy` with `params.single`.
    """
    if params.n_joints == 1:
        return model.energy(_per_joint(x, None, params)[0][..., 0, :], params.single)
    xj, _ = _per_joint(x, None, params)
    q, dq = xj[..., 0], xj[..., 1]
    m11, m12, m22, _, _ = _link_terms(q, dq, params)
    dq1, dq2 = dq[..., 0], dq[..., 1]
    kinetic = 0.5 * (m11 * dq1 * dq1 + 2.0 * m12 * dq1 * dq2 + m22 * dq2 * dq2)
    potential = (params.gravity_1 * (1.0 - np.cos(q[..., 0]))
                 + params.gravity_2 * (1.0 - np.cos(q[..., 0] + q[..., 1])))
    # model.energy of each joint seen with its link at rest at q = 0 and the same spring
    # deflection theta - q: its motor kinetic and spring terms only.
    zero = np.zeros_like(q)
    motors = model.energy(np.stack([zero, zero, xj[..., 2] - q, xj[..., 3], xj[..., 4],
                                    xj[..., 5]], axis=-1), params.joint_params)
    return kinetic + potential + motors.sum(axis=-1)


def arm_forward_kinematics(q, params=ARM_DEFAULT):
    """Positions [m] of the end of each link (elbow, then tip), shape (..., N, 2).

    Joint 1 at the origin, x to the right, y up; q = 0 hangs straight down, so link i's end
    is at the previous end + l_i (sin(q_1 + ... + q_i), -cos(q_1 + ... + q_i)).
    """
    q = np.asarray(q, dtype=float)
    angle = np.cumsum(q, axis=-1)
    lengths = np.stack(np.broadcast_arrays(*params.l), axis=-1)
    steps = np.stack([lengths * np.sin(angle), -lengths * np.cos(angle)], axis=-1)
    return np.cumsum(steps, axis=-2)


def arm_gravity_equilibrium(q, theta_k, params=ARM_DEFAULT):
    """Static equilibrium of the arm at link angles q (..., N) [rad] and theta_k [rad].

    At rest the links need tau_E = g(q), so theta_i = q_i + g_i(q) / sigma_i(theta_k,i)
    (eq 9); (7) and (8) give the holding voltages u_m,i = tau_E,i / k_theta,i and
    u_k,i = tau_R,i / k_k,i. theta_k is a float or one per joint (..., N), inside the hard
    stops. Returns (x_eq (..., 6N), u_eq (..., 2N)), one row per arm for B arms (per-arm
    links or motors); N = 1 is `model.gravity_equilibrium`.
    """
    q = np.asarray(q, dtype=float)
    if params.n_joints == 1:
        x_eq, u_eq = model.gravity_equilibrium(q[..., 0], theta_k, params.single)
        return x_eq, u_eq
    jp = params.joint_params
    tau_E = arm_gravity_torque(q, params)
    # q (N,) against B arms ((B,) links or (B, N) motors): one row per arm
    q = np.broadcast_to(q, np.broadcast_shapes(q.shape, tau_E.shape, np.shape(jp.K_E)))
    tau_E = np.broadcast_to(tau_E, q.shape)
    theta_k = np.broadcast_to(np.asarray(theta_k, dtype=float), q.shape)
    if np.any(theta_k < jp.theta_k_min) or np.any(theta_k > jp.theta_k_max):
        raise ValueError(f'theta_k = {theta_k!r} rad is outside the hard stops '
                         f'[{jp.theta_k_min}, {jp.theta_k_max}] rad')
    theta = q + tau_E / stiffness(theta_k, jp.K_E, jp.Delta, jp.n)
    zeros = np.zeros_like(q)
    xj = np.stack([q, zeros, theta, zeros, theta_k, zeros], axis=-1)
    _, tau_R = model.torques(xj, jp)
    uj = np.stack([tau_E / jp.k_theta, tau_R / jp.k_k], axis=-1)
    return _flat(xj), _flat(uj)


def check_arm_initial_state(x0, params=ARM_DEFAULT, prefix=None):
    """Raise ValueError unless x0 has 6N values and every theta_k,i(0) is within its stops.

    The message names joint i's stops `motors[i-1].theta_k_min` etc., or `prefix` +
    `theta_k_min` when a prefix is given (the simulator node's `plant.`).
    """
    x = np.asarray(x0, dtype=float)
    if x.shape != (STATE_DIM * params.n_joints,):
        raise ValueError(f'parameter initial_state = {list(x0)!r} refused: '
                         f'{STATE_DIM * params.n_joints} values needed '
                         f'({params.n_joints} joints)')
    for i, motor in enumerate(params.motors):
        try:
            model.check_initial_state(x[STATE_DIM * i:STATE_DIM * (i + 1)].tolist(), motor,
                                      prefix=f'motors[{i}].' if prefix is None else prefix)
        except ValueError as exc:
            raise ValueError(f'joint {i + 1}: {exc}') from None


ARM_INITIAL_Q = (1.0, 0.5)          # [rad] the paper's q(0) = 1 rad for joint 1
ARM_INITIAL_THETA_K = 2.15          # [rad] the paper's theta_k(0), both joints
# x(0) of the arm: at rest in its gravity equilibrium at ARM_INITIAL_Q (12 numbers).
ARM_INITIAL_STATE = tuple(float(v) for v in arm_gravity_equilibrium(
    ARM_INITIAL_Q, ARM_INITIAL_THETA_K)[0])
