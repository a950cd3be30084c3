"""CompAct-VSA reduced model, eqs (6)-(12) and Table I of the paper. Pure numpy, no ROS.

State x = (q, dq, theta, dtheta, theta_k, dtheta_k) [rad, rad/s], input u = (u_m, u_k) [V].

    M q''         + C q'         + g_l sin q = tau_E + tau_ext                   (6)
    J_theta th''  + B_theta th'  + tau_E     = tau_m,  tau_m = k_theta u_m        (7)
    J_k thk''     + B_k thk'     + tau_R     = tau_k,  tau_k = k_k u_k            (8)
    tau_E = K_E thk^2 / (Delta - n thk)^2 (theta - q)                           (9)
    tau_R = K_R thk (theta - q)^2 / (Delta - n thk)^3                           (10)

`tau_ext` is an optional external link torque [Nm] (disturbance studies), zero in the paper.

Hardware limits modelled here (they are not part of eqs 6-10):
  * input saturation |u| <= voltage_limit [V] (24 V supply of the CompAct-VSA motors);
  * a hard stop on theta_k at [theta_k_min, theta_k_max], standing for the construction
    and firmware limits (11)-(12): 0 < theta_k_min < theta_k_max < Delta/n. The stop is
    inelastic: after every integration substep theta_k is clamped into the range and a
    velocity pointing further into the stop is zeroed. Inside RK4 stages the elastic
    torques are evaluated at theta_k clamped into the range, so Delta - n theta_k >= 
    Delta - n theta_k_max > 0 always: never a division by zero or a negative lever.
    Inside the range the dynamics are exactly (6)-(10).

Every function works on one joint (x of shape (6,)) and on N joints (x of shape (N, 6));
parameters may be floats or arrays of shape (N,) (N different plants). The equations are
written once, on state components, and evaluated with either scalar (`math`) or array
(`numpy`) operations: `rk4_step_scalar` is the allocation-free fast path for one joint in
a 1 kHz node, `rk4_step` the vectorized path for batches; both run the same code.

A command acts from the instant it arrives (hardware timing): `integrate_arrivals` (and
`integrate_arrivals_scalar`) integrates one period piecewise between the arrivals inside it,
for `period_step`, the real-time simulator (vsj_sim_ros.timing) and the batch's command
delays (vsj_studies.delays) alike.
"""
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from vsj_msgs_py.contract import (DELTA_DEFAULT, K_E_DEFAULT, N_DEFAULT, STATE_DIM,
                                  THETA_K_MAX, THETA_K_MIN, VOLTAGE_LIMIT, VOLTAGE_LIMIT_MAX,
                                  stiffness)
from vsj_msgs_py.numeric import ArrayOps, ScalarOps, fmt_value


class NonFiniteStateError(FloatingPointError):
    """Raised when an integration step produces a NaN or inf state (never integrated on)."""


# Table I, with g = 9.81 m/s^2 and link friction C = 0 (Section IV). Each entry:
# name -> (default, unit, description, lower bound, upper bound, lower bound inclusive).
# The joint geometry (K_E, Delta, n of the stiffness map, eq 9), the supply and the hard
# stops are facts the controller needs as well: their values are those of vsj_msgs_py.contract.
_POSITIVE = (0.0, math.inf, False)      # > 0
_NONNEGATIVE = (0.0, math.inf, True)    # >= 0
PARAM_SPECS = {
    'M': (0.162, 'kg m^2', 'link inertia', *_POSITIVE),
    'J_theta': (0.0575, 'kg m^2', 'link motor inertia', *_POSITIVE),
    'J_k': (0.0062, 'kg m^2', 'stiffness motor inertia', *_POSITIVE),
    'B_theta': (7.7781, 'Nm s/rad', 'link motor damping (incl. back emf)', *_NONNEGATIVE),
    'B_k': (0.5262, 'Nm s/rad', 'stiffness motor damping (incl. back emf)',
            *_NONNEGATIVE),
    'm': (2.0, 'kg', 'link mass', *_NONNEGATIVE),
    'l_c': (0.3, 'm', 'distance to the link centre of mass', *_NONNEGATIVE),
    'K_E': (K_E_DEFAULT, 'Nm^2/rad^2', 'elastic torque constant (eq 9)', *_POSITIVE),
    'K_R': (2.4e-6, 'Nm^3/rad^2', 'resistant torque constant (eq 10)', *_NONNEGATIVE),
    'Delta': (DELTA_DEFAULT, 'm', 'geometry constant Delta (eqs 9, 10, 12)', *_POSITIVE),
    'n': (N_DEFAULT, '-', 'geometry constant n (eqs 9, 10, 12)', *_POSITIVE),
    'k_theta': (1.4139, 'Nm/V', 'link motor constant, tau_m = k_theta u_m',
                *_POSITIVE),
    'k_k': (0.6014, 'Nm/V', 'stiffness motor constant, tau_k = k_k u_k', *_POSITIVE),
    'C': (0.0, 'Nm s/rad', 'link friction coefficient (0 in the paper)', *_NONNEGATIVE),
    'g': (9.81, 'm/s^2', 'gravity acceleration', *_NONNEGATIVE),
    'voltage_limit': (VOLTAGE_LIMIT, 'V', 'motor supply: |u_m|, |u_k| saturate here', 0.0,
                      VOLTAGE_LIMIT_MAX, False),
    'theta_k_min': (THETA_K_MIN, 'rad',
                    'stiffness motor lower hard stop (keeps (11): sigma > 0)', 0.0, math.inf,
                    False),
    'theta_k_max': (THETA_K_MAX, 'rad',
                    'stiffness motor upper hard stop (keeps (12): < Delta/n)', 0.0, math.inf,
                    False),
}


@dataclass(frozen=True)
class VSAParams:
    """Plant parameters (Table I) and hardware limits. Fields are floats or (N,) arrays."""

    M: float = PARAM_SPECS['M'][0]
    J_theta: float = PARAM_SPECS['J_theta'][0]
    J_k: float = PARAM_SPECS['J_k'][0]
    B_theta: float = PARAM_SPECS['B_theta'][0]
    B_k: float = PARAM_SPECS['B_k'][0]
    m: float = PARAM_SPECS['m'][0]
    l_c: float = PARAM_SPECS['l_c'][0]
    K_E: float = PARAM_SPECS['K_E'][0]
    K_R: float = PARAM_SPECS['K_R'][0]
    Delta: float = PARAM_SPECS['Delta'][0]
    n: float = PARAM_SPECS['n'][0]
    k_theta: float = PARAM_SPECS['k_theta'][0]
    k_k: float = PARAM_SPECS['k_k'][0]
    C: float = PARAM_SPECS['C'][0]
    g: float = PARAM_SPECS['g'][0]
    voltage_limit: float = PARAM_SPECS['voltage_limit'][0]
    theta_k_min: float = PARAM_SPECS['theta_k_min'][0]
    theta_k_max: float = PARAM_SPECS['theta_k_max'][0]
    g_l: float = dataclasses.field(init=False, repr=False)   # m g l_c [Nm]

    def __post_init__(self):
        object.__setattr__(self, 'g_l', self.m * self.g * self.l_c)

    def replace(self, **changes):
        """A copy with some fields changed (validated)."""
        new = dataclasses.replace(self, **changes)
        new.validate()
        return new

    def as_dict(self):
        return {name: getattr(self, name) for name in PARAM_SPECS}

    def validate(self, prefix=''):
        """Raise ValueError naming the parameter, its value and the allowed range.

        `prefix` is prepended to plant parameter names in messages (the node's `plant.`).
        """
        def label(name):
            return name if name == 'voltage_limit' else prefix + name

        for name, (_, unit, _, lo, hi, lo_incl) in PARAM_SPECS.items():
            check_param_range(label(name), getattr(self, name), lo, hi, lo_incl, unit)
        bound = np.asarray(self.Delta) / np.asarray(self.n)
        if np.any(np.asarray(self.theta_k_max) >= bound):
            raise ValueError(
                f'parameter {label("theta_k_max")} = {self.theta_k_max!r} rad refused: eq (12)'
                f' needs theta_k_max < {label("Delta")}/{label("n")} = {fmt_value(bound)} rad')
        if np.any(np.asarray(self.theta_k_min) >= np.asarray(self.theta_k_max)):
            raise ValueError(
                f'parameter {label("theta_k_min")} = {self.theta_k_min!r} rad refused: it must'
                f' be below {label("theta_k_max")} = {self.theta_k_max!r} rad')
        return self


def check_initial_state(x0, params, prefix=''):
    """Raise ValueError unless theta_k(0) = x0[4] [rad] lies within the hard stops of `params`.

    `prefix` is prepended to the limits' names in the message (the node's `plant.`).
    """
    tk0 = x0[4]
    if not params.theta_k_min <= tk0 <= params.theta_k_max:
        raise ValueError(f'parameter initial_state = {x0!r} refused: theta_k(0) = {tk0} rad '
                         f'must lie in [{prefix}theta_k_min, {prefix}theta_k_max] = '
                         f'[{params.theta_k_min}, {params.theta_k_max}] rad')


def check_param_range(name, value, lo, hi, lo_inclusive=True, unit=''):
    """Raise ValueError unless lo <= value <= hi (lo < value if not lo_inclusive), finite."""
    arr = np.asarray(value, dtype=float)
    lo_ok = arr >= lo if lo_inclusive else arr > lo
    if not (np.all(np.isfinite(arr)) and np.all(lo_ok) and np.all(arr <= hi)):
        left = '[' if lo_inclusive else '('
        right = ']' if math.isfinite(hi) else ')'
        unit_txt = f' {unit}' if unit else ''
        raise ValueError(
            f'parameter {name} = {value!r}{unit_txt} refused: allowed '
            f'{left}{lo:g}, {hi:g}{right}{unit_txt}')


TABLE_I = VSAParams()
PAPER_INITIAL_STATE = (1.0, 0.0, 1.0248, 0.0, 2.15, 0.0)   # x(0) of Section IV [rad, rad/s]


# --- the lockstep clock (docs/contract.md) ----------------------------------------------------
def step_stamp_ns(k, rate_hz):
    """Stamp of step k [ns] from the simulation's origin: round(k 1e9 / rate), an integer.

    The simulator stamps the state of step k with it, and the batch runs its law at the
    same times, so both see the same t_k to the nanosecond.
    """
    return round(k * 1e9 / rate_hz)


def step_stamp_s(k, rate_hz):
    """`step_stamp_ns` in seconds [s] (what the controller reads from the stamp)."""
    return step_stamp_ns(k, rate_hz) * 1e-9


# --- operations on scalars and on arrays: the equations below are written once ----------
class _ScalarOps(ScalarOps):
    @staticmethod
    def stop_velocity(dtk, at_lower, at_upper):
        if at_upper and dtk > 0.0:
            return 0.0
        if at_lower and dtk < 0.0:
            return 0.0
        return dtk

    # One joint: a command always reaches it, `hit` is True.
    @staticmethod
    def select(hit, new, old):
        return new if hit else old

    select_rows = select
    all = staticmethod(bool)
    maximum = staticmethod(max)


class _ArrayOps(ArrayOps):
    @staticmethod
    def stop_velocity(dtk, at_lower, at_upper):
        return np.where((at_upper & (dtk > 0.0)) | (at_lower & (dtk < 0.0)), 0.0, dtk)

    select = staticmethod(np.where)             # per row (N,)
    all = staticmethod(np.all)
    maximum = staticmethod(np.maximum)

    @staticmethod
    def select_rows(hit, new, old):             # per row of (N, 2) voltages
        return np.where(np.asarray(hit)[..., None], new, old)


def _torques(q, theta, theta_k, p, ops):
    """Elastic and resistant torques (tau_E, tau_R) [Nm], eqs (9)-(10), at clamped theta_k."""
    tkc = ops.clip(theta_k, p.theta_k_min, p.theta_k_max)
    d = p.Delta - p.n * tkc                      # > 0 by the clamp and eq (12)
    phi = theta - q                              # spring deflection [rad]
    tau_E = stiffness(tkc, p.K_E, p.Delta, p.n) * phi      # eq (9)
    tau_R = p.K_R * tkc * phi * phi / (d * d * d)          # eq (10)
    return tau_E, tau_R


def _accelerations(q, dq, th, dth, tk, dtk, tau_m, tau_k, tau_ext, p, ops, link=None):
    """(q'', theta'', theta_k'') [rad/s^2] from eqs (6)-(8); `link` replaces eq (6)."""
    tau_E, tau_R = _torques(q, th, tk, p, ops)
    if link is None:
        ddq = (tau_E + tau_ext - p.C * dq - p.g_l * ops.sin(q)) / p.M   # eq (6)
    else:
        ddq = link(q, dq, tau_E, tau_ext)
    ddth = (tau_m - p.B_theta * dth - tau_E) / p.J_theta                # eq (7)
    ddtk = (tau_k - p.B_k * dtk - tau_R) / p.J_k                        # eq (8)
    return ddq, ddth, ddtk


def _rk4_substeps(q, dq, th, dth, tk, dtk, tau_m, tau_k, tau_ext, h, substeps, p, ops,
                  link=None):
    """Classic RK4 with step h, `substeps` times, inputs held (zero-order hold)."""
    h2 = 0.5 * h
    h6 = h / 6.0
    args = (tau_m, tau_k, tau_ext, p, ops, link)
    for _ in range(substeps):
        a1q, a1t, a1k = _accelerations(q, dq, th, dth, tk, dtk, *args)
        q2, dq2 = q + h2 * dq, dq + h2 * a1q
        t2, dt2 = th + h2 * dth, dth + h2 * a1t
        k2, dk2 = tk + h2 * dtk, dtk + h2 * a1k
        a2q, a2t, a2k = _accelerations(q2, dq2, t2, dt2, k2, dk2, *args)
        q3, dq3 = q + h2 * dq2, dq + h2 * a2q
        t3, dt3 = th + h2 * dt2, dth + h2 * a2t
        k3, dk3 = tk + h2 * dk2, dtk + h2 * a2k
        a3q, a3t, a3k = _accelerations(q3, dq3, t3, dt3, k3, dk3, *args)
        q4, dq4 = q + h * dq3, dq + h * a3q
        t4, dt4 = th + h * dt3, dth + h * a3t
        k4, dk4 = tk + h * dk3, dtk + h * a3k
        a4q, a4t, a4k = _accelerations(q4, dq4, t4, dt4, k4, dk4, *args)
        q = q + h6 * (dq + 2.0 * dq2 + 2.0 * dq3 + dq4)
        dq = dq + h6 * (a1q + 2.0 * a2q + 2.0 * a3q + a4q)
        th = th + h6 * (dth + 2.0 * dt2 + 2.0 * dt3 + dt4)
        dth = dth + h6 * (a1t + 2.0 * a2t + 2.0 * a3t + a4t)
        tk = tk + h6 * (dtk + 2.0 * dk2 + 2.0 * dk3 + dk4)
        dtk = dtk + h6 * (a1k + 2.0 * a2k + 2.0 * a3k + a4k)
        # Hard stop on theta_k (limits 11-12): clamp, and stop motion into the stop.
        at_lower = tk <= p.theta_k_min
        at_upper = tk >= p.theta_k_max
        tk = ops.clip(tk, p.theta_k_min, p.theta_k_max)
        dtk = ops.stop_velocity(dtk, at_lower, at_upper)
    return q, dq, th, dth, tk, dtk


# --- public API ----------------------------------------------------------------------------
def saturate(u, limit):
    """Input saturation: clip voltages u (..., 2) to [-limit, limit] [V]; limit float or (N,)."""
    lim = np.asarray(limit, dtype=float)[..., None]     # broadcast over (u_m, u_k)
    return np.clip(u, -lim, lim)


def dynamics(t, x, u, params=TABLE_I, tau_ext=0.0, link=None):
    """dx/dt = f(t, x, u, params) of eqs (6)-(10); x (..., 6) [rad, rad/s], u (..., 2) [V].

    Pure physics: the input is used as given (no saturation); theta_k is clamped into the
    hard-stop range only inside the torque expressions (identity inside the range).

    `link`, if given, replaces eq (6): q'' = link(q, dq, tau_E, tau_ext) [rad/s^2], called
    with the components of all joints at once (x (..., N, 6) gives them the shape (..., N)),
    so that joints whose links are coupled (vsj_sim_ros.arm) keep eqs (7)-(10) of this
    module, each with its own parameters (fields of shape (N,)).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    q, dq, th, dth, tk, dtk = (x[..., i] for i in range(STATE_DIM))
    tau_m = params.k_theta * u[..., 0]
    tau_k = params.k_k * u[..., 1]
    ddq, ddth, ddtk = _accelerations(q, dq, th, dth, tk, dtk, tau_m, tau_k, tau_ext, params,
                                     _ArrayOps, link)
    return np.stack(np.broadcast_arrays(dq, ddq, dth, ddth, dtk, ddtk), axis=-1)


def rk4_step(x, u, dt, params=TABLE_I, substeps=1, tau_ext=0.0, link=None):
    """One sample period dt [s]: saturate u, hold it (ZOH), RK4 with `substeps` substeps.

    x (6,) or (N, 6), u (2,) or (N, 2); returns the new state with the shape of x
    (broadcast against u and the parameters). Raises NonFiniteStateError if the result is
    not finite and ValueError for a non-finite input. `link` replaces eq (6) as in
    `dynamics` (the hard stop and the saturation stay per joint).
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if not np.all(np.isfinite(u)):
        raise ValueError(f'non-finite voltage input {u!r}')
    if not np.all(np.isfinite(x)):
        raise NonFiniteStateError('non-finite state given to rk4_step')
    u = saturate(u, params.voltage_limit)
    u_m, u_k = u[..., 0], u[..., 1]
    with np.errstate(over='ignore', invalid='ignore'):    # a blow-up raises below instead
        comps = _rk4_substeps(*(x[..., i] for i in range(STATE_DIM)),
                              params.k_theta * u_m, params.k_k * u_k, tau_ext,
                              dt / substeps, int(substeps), params, _ArrayOps, link)
    out = np.stack(np.broadcast_arrays(*comps), axis=-1)
    if not np.all(np.isfinite(out)):
        bad = np.argwhere(~np.all(np.isfinite(out.reshape(-1, STATE_DIM)), axis=-1)).ravel()
        raise NonFiniteStateError(f'integration produced a non-finite state (rows {bad[:10]})')
    return out


def rk4_step_scalar(x, u_m, u_k, dt, params=TABLE_I, substeps=1, tau_ext=0.0):
    """Scalar fast path of `rk4_step` for one joint: x is a 6-sequence of floats.

    Same equations and operation order as `rk4_step` (it runs the same code on floats);
    returns a tuple of 6 floats. Raises as `rk4_step` does.
    """
    if not (math.isfinite(u_m) and math.isfinite(u_k)):
        raise ValueError(f'non-finite voltage input ({u_m!r}, {u_k!r})')
    x = [float(v) for v in x]           # plain floats (np.float64 would warn, not raise)
    if not all(math.isfinite(v) for v in x):
        raise NonFiniteStateError(f'non-finite state given to rk4_step_scalar: {tuple(x)!r}')
    lim = params.voltage_limit
    u_m = _ScalarOps.clip(u_m, -lim, lim)
    u_k = _ScalarOps.clip(u_k, -lim, lim)
    try:
        out = _rk4_substeps(*x, params.k_theta * u_m, params.k_k * u_k, tau_ext,
                            dt / substeps, int(substeps), params, _ScalarOps)
    except (OverflowError, ValueError) as exc:          # math.sin(inf), float overflow
        raise NonFiniteStateError(f'integration blew up: {exc}') from None
    if not all(math.isfinite(v) for v in out):
        raise NonFiniteStateError(f'integration produced a non-finite state {out!r}')
    return out


def torques(x, params=TABLE_I):
    """(tau_E, tau_R) [Nm] at state x (..., 6), eqs (9)-(10)."""
    x = np.asarray(x, dtype=float)
    return _torques(x[..., 0], x[..., 2], x[..., 4], params, _ArrayOps)


def elastic_torque_scalar(q, theta, theta_k, params=TABLE_I):
    """tau_E [Nm] of eq (9) for floats (the value the simulator publishes as link effort)."""
    return _torques(q, theta, theta_k, params, _ScalarOps)[0]


def gravity_equilibrium(q, theta_k, params=TABLE_I):
    """Static equilibrium at link angle q [rad] and stiffness motor angle theta_k [rad].

    At rest, (6) gives tau_E = g_l sin q, so theta - q = g_l sin q / sigma(theta_k); (7) and
    (8) give the holding voltages u_m = tau_E / k_theta and u_k = tau_R / k_k.
    Returns (x_eq (..., 6), u_eq (..., 2)).
    """
    q = np.asarray(q, dtype=float)
    theta_k = np.asarray(theta_k, dtype=float)
    if np.any(theta_k < params.theta_k_min) or np.any(theta_k > params.theta_k_max):
        raise ValueError(f'theta_k = {theta_k!r} rad is outside the hard stops '
                         f'[{params.theta_k_min}, {params.theta_k_max}] rad')
    tau_E = params.g_l * np.sin(q)
    theta = q + tau_E / stiffness(theta_k, params.K_E, params.Delta, params.n)
    zeros = np.zeros_like(q + theta_k)
    x_eq = np.stack(np.broadcast_arrays(q, zeros, theta, zeros, theta_k, zeros), axis=-1)
    _, tau_R = _torques(q, theta, theta_k, params, _ArrayOps)
    u_eq = np.stack(np.broadcast_arrays(tau_E / params.k_theta, tau_R / params.k_k), axis=-1)
    return x_eq, u_eq


def energy(x, params=TABLE_I):
    """Mechanical energy [J]: kinetic + gravity g_l (1 - cos q) + elastic 1/2 sigma (theta-q)^2.

    The elastic term is an exact potential of (9)-(10) only when K_R = K_E Delta (then
    dU/dtheta_k = tau_R); Table I has K_R = 2.4e-6 vs K_E Delta = 2.43e-6. With K_R = K_E
    Delta, C = B = 0 and zero input the energy is conserved; with damping it decreases.
    """
    x = np.asarray(x, dtype=float)
    q, dq, th, dth, tk, dtk = (x[..., i] for i in range(STATE_DIM))
    kinetic = 0.5 * (params.M * dq ** 2 + params.J_theta * dth ** 2 + params.J_k * dtk ** 2)
    gravity = params.g_l * (1.0 - np.cos(q))
    elastic = 0.5 * stiffness(tk, params.K_E, params.Delta, params.n) * (th - q) ** 2
    return kinetic + gravity + elastic


def simulate(x0, u, duration, dt, params=TABLE_I, substeps=1, tau_ext=0.0):
    """Open-loop simulation with a constant or per-step input; returns (t (K+1,), x (K+1, ..., 6)).

    `u` is an array (..., 2) held over the whole run, or a callable u(t, x) -> (..., 2)
    evaluated at every sample (zero-order hold).
    """
    steps = int(round(duration / dt))
    x = np.asarray(x0, dtype=float)
    xs = np.empty((steps + 1,) + x.shape)
    xs[0] = x
    for k in range(steps):
        uk = u(k * dt, x) if callable(u) else u
        x = rk4_step(x, uk, dt, params, substeps, tau_ext)
        xs[k + 1] = x
    return np.arange(steps + 1) * dt, xs


# --- a command acts from its arrival (hardware timing) -----------------------------------
def _integrate_arrivals(x, u, arrivals, dt, step, ops):
    """The one implementation of `integrate_arrivals` (arrays) and its scalar fast path."""
    done = 0.0                                   # [s] of the period integrated, per row
    try:
        for offset, u_new, hit in arrivals:
            offset = ops.select(hit, offset, done)
            if not ops.all(offset <= done):      # (a NaN offset is integrated and raises)
                x = step(x, u, offset - done)
                done = ops.maximum(done, offset)
            u = ops.select_rows(hit, u_new, u)
        if not ops.all(done == dt):
            x = step(x, u, dt - done)
    except NonFiniteStateError as exc:
        exc.u = u                                # the voltage in force when it failed
        raise
    return x, u


def integrate_arrivals(x, u, arrivals, dt, step):
    """One sampling period [0, dt) [s] in which each command acts from its arrival.

    Hardware timing: the voltage in force is held up to the instant the next command
    arrives, that command from then on. Each row's period is integrated piecewise, u over
    [0, a_1), the first command over [a_1, a_2), ..., the last over [a_n, dt), each piece
    by `step`. A piece empty for every row is not integrated (rows with an empty piece in a
    non-empty one step by h = 0); a command with an offset below the previous one's
    switches at the previous one.

    Parameters
    ----------
    x : (6,) or (N, 6) array
        State at the start of the period [rad, rad/s].
    u : (2,) or (N, 2) array
        Voltage in force at the start of the period [V].
    arrivals : iterable of (offset, u_new, hit)
        The commands in arrival order: offset [s] into the period, in [0, dt], float or
        (N,); u_new (2,) or (N, 2) [V]; hit True, or an (N,) mask of the rows the command
        arrives at in this period (the other rows ignore its offset and u_new).
    dt : float
        The period [s].
    step : callable
        step(x, u, h) -> x integrates h [s] (float or (N,)) with u held, e.g. `rk4_step`.

    Returns
    -------
    x : the state at dt; u : the voltage in force at dt [V].

    Raises
    ------
    NonFiniteStateError
        From `step`; its attribute `u` is the voltage in force when it was raised.
    """
    return _integrate_arrivals(x, u, arrivals, dt, step, _ArrayOps)


def integrate_arrivals_scalar(x, u, arrivals, dt, step):
    """Scalar fast path of `integrate_arrivals` for one joint: x 6 floats, voltages as
    pairs, offsets floats and hit True; step(x, u, h), e.g. on `rk4_step_scalar`."""
    return _integrate_arrivals(x, u, arrivals, dt, step, _ScalarOps)


def period_step(x, u_old, u_new, arrival, dt, params=TABLE_I, substeps=1, tau_ext=0.0):
    """One sampling period [0, dt) [s] whose input switches from u_old to u_new at `arrival`.

    `integrate_arrivals` with one command: u_old (saturated, held) over [0, arrival), then
    u_new over [arrival, dt), each piece with `substeps` RK4 substeps. arrival [s] is
    clipped into [0, dt]; arrival 0 gives exactly rk4_step(x, u_new, dt), arrival dt exactly
    rk4_step(x, u_old, dt). x (6,) or (N, 6); u_old, u_new (2,) or (N, 2); arrival float or
    (N,).
    """
    arrival = np.clip(np.asarray(arrival, dtype=float), 0.0, dt)

    def step(x, u, h):
        return rk4_step(x, u, h, params, substeps, tau_ext)

    return integrate_arrivals(np.asarray(x, dtype=float), u_old, ((arrival, u_new, True),),
                              dt, step)[0]


def period_step_scalar(x, u_old, u_new, arrival, dt, params=TABLE_I, substeps=1,
                       tau_ext=0.0):
    """Scalar fast path of `period_step` for one joint (6 floats, voltages as pairs)."""
    def step(x, u, h):
        return rk4_step_scalar(x, u[0], u[1], h, params, substeps, tau_ext)

    return integrate_arrivals_scalar(x, u_old, ((_ScalarOps.clip(arrival, 0.0, dt), u_new,
                                                 True),), dt, step)[0]
