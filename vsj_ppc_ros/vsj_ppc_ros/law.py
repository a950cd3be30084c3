"""Prescribed performance control law of Psomopoulou, Doulgeri, Rovithakis, Tsagarakis.

ROS-free and model-free: the law sees only the state x = (q, dq, theta, dtheta, theta_k,
dtheta_k) [rad, rad/s], the reference (q_d, theta_kd) [rad] and the time [s]. It imports
nothing from the plant model.

Equations (the paper's numbers; checked line by line in docs/findings.md):

    rho_i(t)  = (rho_i0 - rho_i,inf) exp(-l_i t) + rho_i,inf                       (2)
    x_i       = e_i / rho_i,   eps_i = T_i(x_i)                                   (3), (13)
    T_i(x)    = a_i ln((M_i + x)/(1 - x))  on (-M_i, 1)   if e_i(t0) >= 0          (5)
              = a_i ln((1 + x)/(M_i - x))  on (-1, M_i)   if e_i(t0) <  0
    varthetaT_i = (1/rho_i) dT_i/dx > 0                                            (14)
    s_i       = -kappa_i (varthetaT_i + 1/varthetaT_i) eps_i                    (15)-(20)

Both branches of (5) are T(x) = a ln((x - lo)/(hi - x)) on the band (lo, hi) = (-M, 1) or
(-1, M); hence dT/dx = a (hi - lo) / ((x - lo)(hi - x)) and
T^-1(eps) = lo + (hi - lo) / (1 + exp(-eps/a)).

Cascade (Fig. 4), loop k regulating state component k, in the order of PPC_LOOPS:

    e_q      = q        - q_d       -> v_q       (18)
    e_vq     = dq       - v_q       -> theta_r   (17)
    e_theta  = theta    - theta_r   -> v_theta   (16)
    e_vtheta = dtheta   - v_theta   -> u_m       (15)
    e_thetak = theta_k  - theta_kd  -> v_thetak  (20)
    e_vk     = dtheta_k - v_thetak  -> u_k       (19)

(the paper's definition list writes e_vk = theta_k - v_thetak; eq (32) shows it is the
velocity dtheta_k). Voltages are saturated at +-voltage_limit [V].

Activation at t0 (`PPC.activate`): the sign of each e_i(t0) selects T_i (branch +1 for
e_i(t0) >= 0, band (lo, hi) = (-M_i, 1); branch -1, band (-1, M_i)). Loop by loop in cascade
order (the output of loop i feeds the error of loop i + 1) rho_i(t0) is chosen by
`funnel_init`:

    'neutral' (default): start each loop at the neutral point of its band, where T_i = 0.
        T(x) = a ln((x - lo)/(hi - x)) = 0  at  x_n = (lo + hi)/2 = branch (1 - M_i)/2,
        so rho_i(t0) = e_i(t0) / x_n = 2 |e_i(t0)| / (1 - M_i), which gives eps_i(t0) = 0
        and a zero control signal of that loop at t0. It is taken where it is attainable:
        M_i < 1, e_i(t0) != 0 and rho_i(t0) > rho_i,inf (a performance function (2) must
        decrease towards rho_i,inf). e_i(t0)/rho_i(t0) = x_n lies strictly inside the band.
        Where it is not attainable (M_i = 1: only e_i = 0 is neutral, whatever rho;
        2 |e_i(t0)| / (1 - M_i) <= rho_i,inf; e_i(t0) = 0 with 0 < M_i < 1) the loop is
        started as by 'widen'. The output loops (q, theta_k) are not re-centred: their
        funnel is the user's specification, so they keep the configured rho_i0 (widened
        only if e_i(t0) is outside), unless funnel_init_outputs = 'neutral' allows it (the
        report then warns that an output rho_0 was replaced). At the paper's x(0) the theta
        loop (M = 0, e = 1.0248 rad)
        gets rho_theta(t0) = 2.0496 instead of 2, so v_theta(t0) = 0, e_vtheta(t0) = 0 and
        no loop is widened (docs/findings.md#neutral-point-of-a-band).
    'widen': keep the configured rho_i0 where e_i(t0) lies strictly inside its funnel (1);
        otherwise raise it to rho_i0 = |e_i(t0)| / (1 - widen_margin_i), so that
        e_i(t0)/rho_i0 = +-(1 - widen_margin_i).
    'strict': keep the configured rho_i0 and refuse the activation (FunnelInitError naming
        the loop and the numbers) if some e_i(t0) is outside.

rho_i(t0) applies to this activation only. M_i = 0 with e_i(t0) = 0 has no finite T_i
(Section II) and is always refused.

widen_margin_i (per loop, default schema.WIDEN_MARGIN = 0.1): a widened loop starts at
x_i(t0) = +-(1 - widen_margin_i). The choice of the default, and why 'neutral' is preferred
where it is attainable: docs/ppc.md, Activation.

Re-arming (on_violation='rearm', and the node's re-arm after stale or discontinuous states)
uses the same rule: 'neutral' re-arms neutral, 'widen' and 'strict' re-arm widened.

Runtime violations (e_i/rho_i outside the open band of (1)): T_i is evaluated on x_i
clamped into [lo + m W, hi - m W], W = hi - lo = 1 + M, m = violation_margin (default
1e-3). The clamp is applied at every step, so eps and varthetaT are bounded whatever the
state:

    |eps_i| <= a_i ln((1 - m)/m),   varthetaT_i <= a_i / (rho_i W m (1 - m)).

Inside the band but within m W of its edge the clamp saturates eps without a violation
flag. A step whose unclamped ratio is outside the band is flagged (`violated_<loop>` = 1),
counted and logged, and `on_violation` applies:

    'continue'     keep controlling with the clamped value;
    'zero_output'  output 0 V from that step on, latched until the next `activate`
                   (signals and violation counts keep being computed);
    'rearm'        re-activate from the current state at that step (t0 = t, funnels
                   chosen as at activation; 'strict' re-arms widened) and output what the
                   re-armed law gives; the signals of that step are the re-armed ones
                   with the violated flags of the violation. If re-activation is
                   impossible (M_i = 0 with e_i = 0 exactly) that step falls back to
                   'continue'.
    'recover'      as 'rearm', but an output funnel (q, theta_k) whose own loop was not
                   violated is kept as it was (rho(t) and its decay unchanged: the output
                   bound stays the specified one) and only the others are re-armed, the
                   loops after it chosen from its signal; a violated output loop is
                   re-armed as by 'rearm'. The report names the kept loops ('kept').

Integral extension (NOT the paper; theta_r_integral = k_I > 0 [1/s], default 0 = off).
Eq (17) has no reference term (docs/findings.md#steady-output-error): the motor angle that
holds the link where q_d asks must come out of e_vq, hence out of e_q, so the chain
q -> u_m needs a large gain (docs/ppc.md gives its size), which amplifies measurement noise
and quantization.
The extension adds an integral of the v_q loop's own signal s_vq (the right side of (17)):

    theta_r = s_vq + theta_i,   d theta_i/dt = k_I s_vq,   |theta_i| <= theta_r_integral_limit

(rectangle rule: each update adds k_I s_vq (t - t_prev) after computing its command;
kept through a re-arm and included in the theta loop's error there; held while
'zero_output' latches 0 V). The bias theta_r needs then comes from theta_i, and s_vq, e_vq
and e_q can be small with small loop gains. It is model-free (it integrates a signal of the
law). The paper's guarantees are not claimed for it: it is verified by simulation
(docs/ppc.md).

theta_i(t0) at activation (`PPC.activate`: also every activation of the node, its
re-activation after ~/deactivate and its re-arm after a stale state) is set by
theta_r_integral_init:

    'zero' (default): theta_i(t0) = 0, so theta_r(t0) = s_vq(t0).
    'bumpless': theta_i(t0) = clip(theta(t0) - s_vq(t0) - x_n rho_theta,0,
                                   +-theta_r_integral_limit)   [rad],
        x_n = branch (1 - M_theta)/2,  branch = +1 if theta(t0) - s_vq(t0) >= 0, else -1,
        s_vq(t0) the right side of (17) in this activation's cascade (loops q and v_q, with
        their funnels as funnel_init chooses them: it does not depend on theta_i),
        rho_theta,0 the configured rho_0 of the theta loop. The funnels are then chosen by
        funnel_init with this theta_i. Unless the clip acts, e_theta(t0) = x_n rho_theta,0:
        the theta loop starts at the neutral point of its configured funnel (under
        'neutral' rho_theta(t0) = rho_theta,0; for M_theta = 1, x_n = 0 and theta_r(t0) =
        theta(t0)), eps_theta(t0) = 0 and v_theta(t0) = 0, whatever the pose. Clipped or
        not, the error theta - s_vq - theta_i has the sign `branch`.

Why 'bumpless': M_theta = 0 in Table II, so e_theta/rho_theta must stay in (0, 1), theta_r
below theta by less than rho_theta. With theta_i(t0) = 0 a joint at rest at its setpoint q0
starts from theta_r(t0) = s_vq(t0) = 0 (e_q = e_vq = 0), so e_theta(t0) = theta(t0) ~ q0 +
g_l sin(q0)/sigma(theta_k) (the spring deflection that holds the link). Where
2 theta(t0) <= rho_theta,inf the neutral point is out of reach and the configured funnel puts
e/rho below 1/2 (eps_theta(t0) < 0: a large v_theta(t0) > 0 that can saturate the motor);
above, the theta loop starts neutral at rho_theta(t0) = 2 theta(t0) and its error has to
follow the shrinking funnel while theta_i grows from 0 towards theta, a transient that grows
with the pose (docs/ppc.md, Integral extension). 'bumpless' starts every pose at the same
point of the same theta funnel. A re-arm keeps theta_i (it is not re-initialized). Without
the integral (theta_r_integral = 0, or k_I = 0 in a system of a batch)
theta_r_integral_init has no effect.

Violation counts (`violations`, `violations_total`) and the event log run over the life of
the PPC object: neither activation nor re-arming resets them.

The equations are written once on components and evaluated with scalar (`math`) or array
(`numpy`) operations, as in vsj_sim_ros.model: `PPC(params)` runs a float fast path for
one joint, `PPC(params, n=N)` the vectorized path for N joints; both run the same code.
"""
import math
from collections import deque
from typing import NamedTuple

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS, PPC_OUTPUT_LOOPS as OUTPUT_LOOPS, STATE_DIM
from vsj_ppc_ros.activation import (ActivationReport, FunnelInitError, LoopInit,
                                    initial_funnels)
from vsj_ppc_ros.equations import (SIGNAL_THETA_R, SIGNAL_U_K, SIGNAL_U_M, ArrayLawOps,
                                   ScalarLawOps, Snapshot, band, cascade, pack_signals,
                                   performance, performance_rate, transform, transform_dx,
                                   transform_inv)
from vsj_ppc_ros.filters import VelocityFilter
from vsj_ppc_ros.ppc_params import LoopParams, PPCParams
from vsj_ppc_ros.schema import (FUNNEL_INIT_MODES, LOOP_FIELDS, ON_VIOLATION_MODES,
                                PAPER_LOOPS, VIOLATION_MARGIN, WIDEN_MARGIN)

__all__ = ['PPC', 'PPCParams', 'LoopParams', 'Snapshot', 'ActivationReport', 'LoopInit',
           'FunnelInitError', 'ViolationEvent', 'LOOPS', 'LOOP_FIELDS', 'PAPER_LOOPS',
           'FUNNEL_INIT_MODES', 'ON_VIOLATION_MODES', 'WIDEN_MARGIN', 'VIOLATION_MARGIN',
           'band', 'transform', 'transform_dx', 'transform_inv', 'performance',
           'performance_rate']

LOOPS = PPC_LOOPS
EVENT_LOG_SIZE = 1000       # violation events kept (oldest dropped)


class ViolationEvent(NamedTuple):
    """One funnel violation: loop name, tau = t - t0 [s], unclamped e/rho, system index."""

    loop: str
    tau: float
    ratio: float
    system: int


# --- the controller -----------------------------------------------------------------------------
class PPC:
    """The law for one joint (`PPC(params)`, float fast path) or N joints (`PPC(params, n=N)`).

    One joint: state (6,), reference (2,), update() -> (2,) [V]. N joints (n > 1, or
    vectorized=True for a batch of any size): state (N, 6), reference (N, 2) or (2,),
    update() -> (N, 2) [V], and per-system counts/t0 as (N,) arrays. LoopParams fields may
    then be (N,) arrays (N different controllers).

    Attributes: active, t0 [s] (None before activation), report (ActivationReport of the
    last activation or re-arm), violations {loop: count}, rearms, violation_events (deque
    of the last EVENT_LOG_SIZE ViolationEvent(loop, tau, ratio, system)), signals, latched.
    """

    def __init__(self, params, n=1, vectorized=None):
        params.validate()
        self.params = params
        self.n = int(n)
        if self.n < 1:
            raise ValueError(f'n = {n!r} systems: need n >= 1')
        self.vectorized = self.n > 1 if vectorized is None else bool(vectorized)
        if not self.vectorized and self.n != 1:
            raise ValueError('the scalar path controls one joint: use n=1 or vectorized=True')
        shape = (self.n,)
        # Per loop, every field as an (N,) array (the activation works on arrays).
        self._fields = []
        for name, lp in params.loops.items():
            row = {}
            for f in LOOP_FIELDS:
                arr = np.asarray(getattr(lp, f), dtype=float)
                if arr.shape not in ((), shape) and arr.size != 1:
                    raise ValueError(f'parameter {name}.{f} has shape {arr.shape}: need a '
                                     f'float or shape {shape}')
                row[f] = np.broadcast_to(arr.reshape(-1) if arr.size == 1 else arr,
                                         shape).copy()
            self._fields.append(row)
        lim = np.asarray(params.voltage_limit, dtype=float)
        if lim.size not in (1, self.n):
            raise ValueError(f'voltage_limit has shape {lim.shape}: need a float or {shape}')
        if self.vectorized:
            self._limit = np.broadcast_to(lim.reshape(-1), shape).copy()
            self.violations = {k: np.zeros(self.n, dtype=np.int64) for k in LOOPS}
            self.rearms = np.zeros(self.n, dtype=np.int64)
            self._latched = np.zeros(self.n, dtype=bool)
        else:
            self._limit = float(lim.reshape(-1)[0])
            self.violations = {k: 0 for k in LOOPS}
            self.rearms = 0
            self._latched = False
        self.violation_events = deque(maxlen=EVENT_LOG_SIZE)
        self.active = False
        self.t0 = None
        self.report = None
        self._consts = None
        # Measured velocities -> the law's (vsj_ppc_ros.filters; 'none' = the paper).
        self._filter = VelocityFilter(params.velocity_filter, float(params.velocity_filter_hz))
        # The integral extension (module docstring): off (None in the cascade) unless some
        # k_I > 0, so that the paper's law runs exactly as published.
        ki = np.asarray(params.theta_r_integral, dtype=float)
        if ki.size not in (1, self.n):
            raise ValueError(f'theta_r_integral has shape {ki.shape}: need a float or {shape}')
        self._integral = bool(np.any(ki > 0.0))
        self._ki = (np.broadcast_to(ki.reshape(-1), shape).copy() if self.vectorized
                    else float(ki.reshape(-1)[0]))
        lim = np.asarray(params.theta_r_integral_limit, dtype=float)
        self._i_limit = (np.broadcast_to(lim.reshape(-1), shape).copy() if self.vectorized
                         else float(lim.reshape(-1)[0]))             # [rad]
        self._theta_i = np.zeros(self.n) if self.vectorized else 0.0   # [rad]
        self._t_prev = None
        self._last = None       # values of the last update, packed into `signals` on demand
        self._signals = None

    # -- activation ------------------------------------------------------------------------
    def _initial_funnels(self, X, R, t, mode, theta_i=None, bumpless=None, keep=None):
        return initial_funnels(self._fields, X, R, t, mode, self.params.violation_margin,
                               self.vectorized, theta_i,
                               outputs_neutral=self.params.funnel_init_outputs == 'neutral',
                               bumpless=bumpless, keep=keep)

    def _kept_outputs(self, flags, t):
        """on_violation 'recover': {loop index: (mask, constants)} of the output funnels a
        re-arm at t keeps, each where its own loop was not violated: rho_i(t) unchanged and
        the same exponential on (eq 2 from rho_i(t) with l_i, rho_inf_i is the funnel it was
        on), its band and gains as they were."""
        tau = np.broadcast_to(np.maximum(t - np.asarray(self.t0, dtype=float), 0.0),
                              (self.n,))
        keep = {}
        for k in (LOOPS.index(name) for name in OUTPUT_LOOPS):
            c = [np.broadcast_to(np.asarray(v, dtype=float), (self.n,)) for v in
                 self._consts[k]]
            c[0] = c[0] * np.exp(-c[2] * tau)          # rho - rho_inf at t
            keep[k] = (~np.asarray(flags[k], dtype=bool).reshape(self.n), tuple(c))
        return keep

    def _out(self, v):
        """An (N,) array as the caller sees it: a float/bool for one joint."""
        return v if self.vectorized else v[0].item()

    def _arrays(self, state, reference):
        X = np.asarray(state, dtype=float)
        R = np.asarray(reference, dtype=float)
        n = self.n
        if self.vectorized:
            if X.shape != (n, STATE_DIM):
                raise ValueError(f'state has shape {X.shape}: need ({n}, {STATE_DIM})')
            if R.shape not in ((2,), (n, 2)):
                raise ValueError(f'reference has shape {R.shape}: need (2,) or ({n}, 2)')
        elif X.shape != (STATE_DIM,) or R.shape != (2,):
            raise ValueError(f'state {X.shape} / reference {R.shape}: need (6,) and (2,)')
        X = X.reshape(n, STATE_DIM)
        R = np.broadcast_to(R, (n, 2))
        return X, R

    @staticmethod
    def _check_finite(X, R, t):
        bad = ~(np.isfinite(X).all(axis=1) & np.isfinite(R).all(axis=1))
        if bad.any() or not math.isfinite(t):
            i = np.flatnonzero(bad)[:5]
            raise ValueError(f'non-finite input to the PPC law: t = {t!r}, systems {i.tolist()}'
                             f' state {X[i].tolist()} reference {R[i].tolist()}')

    def _install(self, consts):
        self._consts = consts if self.vectorized else [
            tuple(float(v[0]) for v in c) for c in consts]

    def activate(self, state, reference, t):
        """Activate (or re-activate) at time t [s] from the current state and reference.

        Selects T_i by the sign of e_i(t0), sets theta_i(t0) of the integral extension
        (theta_r_integral_init), checks/widens the funnels in cascade order (see the module
        docstring), resets the zero_output latch and returns an ActivationReport (also kept
        as `self.report`). Raises FunnelInitError when strict
        and some e_i(t0) is outside, or when M_i = 0 with e_i(t0) = 0; the controller then
        stays as it was.
        """
        t = float(t)
        X, R = self._arrays(state, reference)
        self._check_finite(X, R, t)
        if self._filter.kind != 'none':
            self._filter.reset()
            X = self._filter(X if self.vectorized else X[0], t).reshape(self.n, STATE_DIM)
        theta_i = bumpless = None
        if self._integral:
            theta_i = np.zeros(self.n)
            if self.params.theta_r_integral_init == 'bumpless':
                shape = (self.n,)
                bumpless = (np.broadcast_to(self._ki, shape) > 0.0,
                            np.broadcast_to(self._i_limit, shape))
        consts, report, _, failures = self._initial_funnels(X, R, t, self.params.funnel_init,
                                                            theta_i, bumpless)
        if failures:
            raise FunnelInitError('PPC activation refused: ' + '; '.join(m for _, m in failures),
                                  [name for name, _ in failures])
        self._install(consts)
        self.t0 = np.full(self.n, t) if self.vectorized else t
        if report.theta_i is None:
            self._theta_i = np.zeros(self.n) if self.vectorized else 0.0
        else:
            self._theta_i = (np.array(report.theta_i, dtype=float) if self.vectorized
                             else report.theta_i)
        self._t_prev = t
        self._latched = np.zeros(self.n, dtype=bool) if self.vectorized else False
        self.active = True
        self.report = report
        self._last = None
        self._signals = None
        return report

    @property
    def _rearm_mode(self):
        """Funnel rule of a re-arm: that of activation, but a re-arm never refuses."""
        return 'widen' if self.params.funnel_init == 'strict' else self.params.funnel_init

    def deactivate(self):
        """Stop: update() refuses until the next activate()."""
        self.active = False

    # -- the step ----------------------------------------------------------------------------
    def update(self, state, reference, t):
        """Voltages (u_m, u_k) [V], saturated at +-voltage_limit, for time t [s] (tau = t - t0).

        A t before t0 is evaluated at tau = 0. Raises ValueError for a non-finite input and
        RuntimeError when not active.
        """
        if not self.active:
            raise RuntimeError('PPC.update() before activate() (or after deactivate())')
        if self.vectorized:
            return self._update_array(state, reference, float(t))
        return self._update_scalar(state, reference, t)

    def _update_scalar(self, state, reference, t):
        x = state.tolist() if isinstance(state, np.ndarray) else list(state)
        r = reference.tolist() if isinstance(reference, np.ndarray) else list(reference)
        if len(x) != STATE_DIM or len(r) != 2:
            raise ValueError(f'state of length {len(x)} / reference of length {len(r)}: '
                             f'need 6 and 2')
        if not (all(map(math.isfinite, x)) and all(map(math.isfinite, r))
                and math.isfinite(t)):
            raise ValueError(f'non-finite input to the PPC law: state {x!r}, reference {r!r}, '
                             f't = {t!r}')
        if self._filter.kind != 'none':
            x = self._filter(x, t).tolist()
        tau = t - self.t0
        if tau < 0.0:
            tau = 0.0
        theta_i = self._theta_i if self._integral else None
        quantities, signals, violated = cascade(x, r, tau, self._consts, ScalarLawOps,
                                                 theta_i=theta_i)
        if True in violated:
            flags = np.array(violated, dtype=bool).reshape(6, 1)
            ratios = [(quantities[4 * k + 2],) for k in range(6)]
            if self._on_violation(flags, (tau,), ratios, np.array([x]), np.array([r]),
                                  float(t)):
                tau = 0.0
                quantities, signals, _ = cascade(x, r, tau, self._consts, ScalarLawOps,
                                                  theta_i=theta_i)
        if self._integral:
            self._integrate(signals[SIGNAL_THETA_R] - theta_i, t)
        lim = self._limit
        if self._latched:
            u_m = u_k = 0.0
        else:
            u_m = ScalarLawOps.clip(signals[SIGNAL_U_M], -lim, lim)
            u_k = ScalarLawOps.clip(signals[SIGNAL_U_K], -lim, lim)
        self._last = (tau, quantities, signals, u_m, u_k, [float(v) for v in violated],
                      float(sum(self.violations.values())), r[0], r[1])
        self._signals = None
        return np.array((u_m, u_k))

    def _update_array(self, state, reference, t):
        X, R = self._arrays(state, reference)
        self._check_finite(X, R, t)
        X = self._filter(X, t)
        tau = np.maximum(t - self.t0, 0.0)
        theta_i = self._theta_i if self._integral else None
        quantities, signals, violated = cascade(X.T, R.T, tau, self._consts, ArrayLawOps,
                                                 theta_i=theta_i)
        flags = np.array(violated)                                  # (6, N)
        if flags.any():
            ratios = [quantities[4 * k + 2] for k in range(6)]
            if self._on_violation(flags, tau, ratios, X, R, t):
                tau = np.maximum(t - self.t0, 0.0)
                quantities, signals, _ = cascade(X.T, R.T, tau, self._consts, ArrayLawOps,
                                                  theta_i=theta_i)
        if self._integral:
            self._integrate(signals[SIGNAL_THETA_R] - theta_i, t)
        lim = self._limit
        u_m = np.where(self._latched, 0.0, np.clip(signals[SIGNAL_U_M], -lim, lim))
        u_k = np.where(self._latched, 0.0, np.clip(signals[SIGNAL_U_K], -lim, lim))
        total = sum(self.violations.values()).astype(float)
        self._last = (tau, quantities, signals, u_m, u_k, list(flags.astype(float)), total,
                      R[:, 0], R[:, 1])
        self._signals = None
        return np.column_stack((u_m, u_k))

    def _integrate(self, s_vq, t):
        """theta_i <- clip(theta_i + k_I s_vq dt, +-limit), dt = t - (previous update's t):
        the integral extension's rectangle rule; held while 'zero_output' latches 0 V."""
        dt = t - self._t_prev
        self._t_prev = t
        if dt <= 0.0:
            return
        lim = self._i_limit
        if self.vectorized:
            step = np.where(self._latched, 0.0, self._ki * s_vq * dt)
            self._theta_i = np.clip(self._theta_i + step, -lim, lim)
        elif not self._latched:
            self._theta_i = min(max(self._theta_i + self._ki * s_vq * dt, -lim), lim)

    @property
    def theta_i(self):
        """Integral part of theta_r [rad] (0 unless theta_r_integral > 0): float or (N,)."""
        return self._theta_i

    def _on_violation(self, flags, tau, ratios, X, R, t):
        """The violation policy of both paths (module docstring): count, log, then latch
        ('zero_output') or re-arm ('rearm') the systems with a violated loop.

        flags (6, N) bool, tau (N,) [s], ratios: per loop the (N,) unclamped e/rho, X (N, 6),
        R (N, 2). Returns True when some system was re-armed (its cascade must be
        re-evaluated at tau = 0).
        """
        for k, name in enumerate(LOOPS):
            self.violations[name] += flags[k] if self.vectorized else int(flags[k, 0])
        ks, ids = np.nonzero(flags)
        for k, i in zip(ks[-EVENT_LOG_SIZE:].tolist(), ids[-EVENT_LOG_SIZE:].tolist()):
            self.violation_events.append(
                ViolationEvent(LOOPS[k], float(tau[i]), float(ratios[k][i]), i))
        hit = flags.any(axis=0)
        mode = self.params.on_violation
        if mode == 'zero_output':
            self._latched = self._latched | hit if self.vectorized else True
            return False
        if mode not in ('rearm', 'recover'):
            return False
        theta_i = (np.broadcast_to(self._theta_i, (X.shape[0],)).astype(float)
                   if self._integral else None)
        keep = self._kept_outputs(flags, t) if mode == 'recover' else None
        consts, report, zero_bad, _ = self._initial_funnels(X, R, t, self._rearm_mode, theta_i,
                                                            keep=keep)
        take = hit & ~zero_bad
        if not take.any():
            return False
        if self.vectorized:
            self._consts = [tuple(np.where(take, new, old) for new, old in zip(cn, co))
                            for cn, co in zip(consts, self._consts)]
            self.t0 = np.where(take, t, self.t0)
            self.rearms += take
            self.report = ActivationReport(report.t0, report.loops, 'rearm', take, report.mode,
                                           report.theta_i)
        else:
            self._install(consts)
            self.t0 = t
            self.rearms += 1
            self.report = ActivationReport(report.t0, report.loops, 'rearm', mode=report.mode,
                                           theta_i=report.theta_i)
        return True

    @property
    def signals(self):
        """Values of the last update in PPC_SIGNAL_LABELS order: (L,) or (N, L); None before."""
        if self._signals is None and self._last is not None:
            values = pack_signals(*self._last)
            self._signals = (np.column_stack(values) if self.vectorized
                             else np.array(values, dtype=float))
        return self._signals

    @property
    def snapshot(self):
        """The last update as a `Snapshot` (fields: the contract's signal labels), or None.

        Floats for one joint, (N,) arrays for N systems; nothing is copied or packed, so it
        is cheap to read every step (the batch records from it).
        """
        return None if self._last is None else Snapshot._make(pack_signals(*self._last))

    def signal_values(self):
        """`signals` of the last update as a list of floats (one joint: no numpy, for the
        node's per-step message), or a list of rows for N systems."""
        if not self.vectorized and self._last is not None:
            return pack_signals(*self._last)
        return self.signals.tolist()

    def outputs_outside(self, state, reference, margin):
        """Output loops whose error would leave its band if the reference were `reference`.

        With the funnel of the last update (rho_q, rho_theta_k) and the band (lo, hi) of the
        branch chosen at activation (eq 1), e = x - r is accepted where
        lo (1 - margin) < e/rho < hi (1 - margin). Returns [(loop, e/rho)] of the loops
        outside (one joint: floats).
        """
        snap = self.snapshot
        outside = []
        for loop, i_x, r in (('q', 0, reference[0]), ('theta_k', 4, reference[1])):
            rho = getattr(snap, f'rho_{loop}')
            lo, hi = (float(v) for v in band(self.params.loops[loop].M,
                                             self.report.loops[loop].branch))
            ratio = (float(state[i_x]) - float(r)) / float(rho)
            if not lo * (1.0 - margin) < ratio < hi * (1.0 - margin):
                outside.append((loop, ratio))
        return outside

    @property
    def latched(self):
        """True (per system) while on_violation='zero_output' holds the output at 0 V."""
        return self._latched
