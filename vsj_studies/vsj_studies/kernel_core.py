"""The compiled closed loop: the PPC law and the CompAct-VSA model of one run, in nopython
code (numba, float64, fixed-step RK4), stepped over every sample of the run.

The equations are those of `vsj_ppc_ros.equations` / `vsj_ppc_ros.activation` (the law)
and `vsj_sim_ros.model` (the plant), written here on floats in the same operation order, so
a run agrees with the numpy batch (`loop.BatchLoop`) to rounding of the transcendental
functions (libm here, numpy's vector loops there):

    rho_i(tau) = (rho_i0 - rho_i,inf) exp(-l_i tau) + rho_i,inf                     (2)
    eps_i      = a_i ln((x_i - lo)/(hi - x_i)),  x_i = e_i/rho_i clamped           (5), (13)
    varthetaT_i = a_i (hi - lo) / ((x_i - lo)(hi - x_i)) / rho_i                   (14)
    s_i        = -kappa_i (varthetaT_i + 1/varthetaT_i) eps_i                    (15)-(20)
    M q'' + C q' + g_l sin q = tau_E,  J_theta theta'' + B_theta theta' + tau_E = k_theta u_m,
    J_k theta_k'' + B_k theta_k' + tau_R = k_k u_k                                (6)-(8)
    tau_E = K_E theta_k^2 (theta - q) / (Delta - n theta_k)^2                        (9)
    tau_R = K_R theta_k (theta - q)^2 / (Delta - n theta_k)^3                        (10)

with the activation rule (funnel_init), the violation policies, the integral extension (its
theta_i(t0) by theta_r_integral_init: `bumpless_theta_i`, also used by `kernel_lanes`) and
the velocity filters of `vsj_ppc_ros.law` / `vsj_ppc_ros.filters`, the sensor model of
`vsj_sim_ros.sensors`, late commands (`spec.LateCommands`) and the command delay line of
`vsj_studies.delays`. Random numbers and delay sequences are drawn outside (per run,
`vsj_studies.streams`) and passed in; `vsj_studies.kernel` prepares the inputs and builds
the `BatchResult`.

Codes of the integer options (`OPT` indices into the int64 options vector):
funnel_init 0 neutral, 1 widen, 2 strict; on_violation 0 continue, 1 zero_output, 2 rearm,
3 recover;
integral_init (theta_r_integral_init) 0 zero, 1 bumpless;
velocity filter 0 none, 1 lowpass, 2 differentiator; velocity source 0 model, 1 difference;
reference 0 the paper's (profiles.paper_reference), 1 a References family, 2 sampled.
"""
import math

import numpy as np
from numba import njit

from vsj_msgs_py.contract import PPC_SIGNAL_LABELS, STATE_LABELS
from vsj_ppc_ros.profiles import (PAPER_Q_AMPLITUDE, PAPER_Q_OFFSET, PAPER_SIGMA,
                                  PAPER_THETA_K_BASE, PAPER_THETA_K_SLOPE, PAPER_THETA_K_STEP)

# Layout of the int64 options vector.
OPT = {name: i for i, name in enumerate((
    'funnel_init', 'on_violation', 'integral', 'filter', 'sensor', 'noisy', 'quantized',
    'velocity_source', 'reference', 'late', 'delay', 'hold', 'window', 'early_stop',
    'k_conv', 'k_volt', 'substeps', 'steps', 'trace_every', 'n_signals', 'integral_init'))}
(_O_INIT, _O_POLICY, _O_INTEGRAL, _O_STEPS, _O_SUBSTEPS, _O_KCONV, _O_KVOLT,
 _O_INTEGRAL_INIT) = (
    OPT[k] for k in ('funnel_init', 'on_violation', 'integral', 'steps', 'substeps', 'k_conv',
                     'k_volt', 'integral_init'))
# Layout of the float64 options vector.
FOPT = {name: i for i, name in enumerate((
    'dt', 'stop_ratio', 'filter_hz', 'p', 'p_burst', 'burst_steps', 'p_in_burst'))}
_F_DT = FOPT['dt']
# Signals recorded per step (envelope, trace): the law's snapshot (PPC_SIGNAL_LABELS), then
# the true state, then the true output errors.
SIGNALS = PPC_SIGNAL_LABELS + STATE_LABELS + ('e_q_true', 'e_theta_k_true')
N_SIGNALS = len(SIGNALS)
_SIG_STATE = len(PPC_SIGNAL_LABELS)
# Plant parameter layout (columns of the plant matrix).
PLANT_FIELDS = ('M', 'J_theta', 'J_k', 'B_theta', 'B_k', 'g_l', 'K_E', 'K_R', 'Delta', 'n',
                'k_theta', 'k_k', 'C', 'voltage_limit', 'theta_k_min', 'theta_k_max')
# References family layout (columns of the reference matrix; scenarios.References.FIELDS).
REF_FIELDS = ('q_off', 'q_amp', 'q_freq', 'q_phase', 'tk_off', 'tk_amp', 'tk_freq',
              'tk_phase', 'tk_step', 'q_start', 'q_ramp', 'tk_start', 'tk_ramp')
# Results per run (columns of the float output matrix).
OUT = {name: i for i, name in enumerate((
    'viol0', 'viol1', 'viol2', 'viol3', 'viol4', 'viol5',
    'first0', 'first1', 'first2', 'first3', 'first4', 'first5',
    'ratio0', 'ratio1', 'ratio2', 'ratio3', 'ratio4', 'ratio5',
    'e_after0', 'e_after1', 'u0', 'u1', 'u_after0', 'u_after1', 'stop', 'div',
    'x0', 'x1', 'x2', 'x3', 'x4', 'x5', 'true0', 'true1', 'status'))}
N_OUT = len(OUT)
OUT_STOP, OUT_DIV, OUT_X, OUT_U, OUT_UA, OUT_EA, OUT_TRUE, OUT_STATUS = (
    OUT['stop'], OUT['div'], OUT['x0'], OUT['u0'], OUT['u_after0'], OUT['e_after0'],
    OUT['true0'], OUT['status'])

PAPER_SIGMA_S = np.array(PAPER_SIGMA)           # [s] the paper reference's step times
PAPER_HALF_SLOPE = 0.5 * PAPER_THETA_K_SLOPE
_TWO_PI = 2.0 * math.pi


@njit(cache=True, inline='always')
def _clip(v, lo, hi):
    """min(max(v, lo), hi), as numeric.ArrayOps.clip."""
    return min(max(v, lo), hi)


@njit(cache=True)
def paper_steps(t, base, height, sigma, half_slope):
    """profiles.paper_steps: base + height sum_i (-1)^i (1 + tanh(10 (t - sigma_i)))/2."""
    value = base
    sign = -1.0
    for s in sigma:
        value = value + sign * height * 0.5 * (1.0 + math.tanh(half_slope * (t - s)))
        sign = -sign
    return value


@njit(cache=True)
def _smoothstep5(s):
    s = _clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@njit(cache=True)
def common_reference(kind, stamps, sigma, half_slope):
    """Per step what every run's reference shares: (q_d, theta_k_d) of the paper's (kind 0),
    or P(t_k) of profiles.paper_steps in column 0 (kind 1)."""
    steps = stamps.shape[0]
    out = np.zeros((steps, 2))
    for k in range(steps):
        t = stamps[k]
        if kind == 0:
            out[k, 0] = PAPER_Q_OFFSET + PAPER_Q_AMPLITUDE * math.sin(t)
            out[k, 1] = paper_steps(t, PAPER_THETA_K_BASE, PAPER_THETA_K_STEP, sigma, half_slope)
        elif kind == 1:
            out[k, 0] = paper_steps(t, 0.0, 1.0, sigma, half_slope)
    return out


@njit(cache=True)
def reference_at(kind, rp, table, common, k, t, p0, out):
    """r(t_k) into out[0:2]: the paper's (kind 0), the References member rp (1, as
    scenarios.References.__call__), or sampled (2: table[k])."""
    if kind == 0:
        out[0] = common[k, 0]
        out[1] = common[k, 1]
        return
    if kind == 2:
        out[0] = table[k, 0]
        out[1] = table[k, 1]
        return
    q_off, q_amp, q_freq, q_phase = rp[0], rp[1], rp[2], rp[3]
    tk_off, tk_amp, tk_freq, tk_phase, tk_step = rp[4], rp[5], rp[6], rp[7], rp[8]
    q_start, q_ramp, tk_start, tk_ramp = rp[9], rp[10], rp[11], rp[12]
    q = q_off + q_amp * math.sin(q_freq * t + q_phase)
    if q_ramp != 0.0 or q_start != q_off:
        s = t / max(q_ramp, 1e-9)
        q = q + (q_start - q_off) * (1.0 - _smoothstep5(s))
    tk = tk_off + tk_step * common[k, 0]
    if tk_amp != 0.0:
        tk = tk + tk_amp * math.sin(tk_freq * t + tk_phase)
    if tk_ramp > 0.0:
        s = t / max(tk_ramp, 1e-9)
        g0 = tk_off + tk_step * p0 + tk_amp * math.sin(tk_phase)
        tk = tk + (tk_start - g0) * (1.0 - _smoothstep5(s))
    out[0] = q
    out[1] = tk


# --- the law (vsj_ppc_ros.equations, vsj_ppc_ros.activation) -------------------------------
@njit(cache=True, inline='always')
def _loop(e, tau, c, k, q):
    """Loop k: (2), (13), (14), (15)-(20) with consts c[k] = (d, rho_inf, l, a, kappa, lo,
    hi, lo_guard, hi_guard, aw); q[k] <- (e, rho, ratio, eps). Returns (signal, violated)."""
    rho = c[k, 0] * math.exp(-c[k, 2] * tau) + c[k, 1]
    ratio = e / rho
    lo, hi = c[k, 5], c[k, 6]
    x = _clip(ratio, c[k, 7], c[k, 8])
    eps = c[k, 3] * math.log((x - lo) / (hi - x))                     # (13)
    vt = c[k, 9] / ((x - lo) * (hi - x)) / rho                        # (14)
    signal = -c[k, 4] * (vt + 1.0 / vt) * eps                         # (15)-(20)
    q[k, 0] = e
    q[k, 1] = rho
    q[k, 2] = ratio
    q[k, 3] = eps
    return signal, (ratio <= lo) or (ratio >= hi)


@njit(cache=True, inline='always')
def _error(x, r, k, signal):
    """e_k: loop k regulates x[k] to q_d (k = 0), theta_k_d (k = 4) or the signal of k - 1."""
    if k == 0:
        return x[0] - r[0]
    if k == 4:
        return x[4] - r[1]
    return x[k] - signal


@njit(cache=True, inline='always')
def _signal(e, tau, c, k, q, integral, theta_i):
    """(signal, violated) of loop k; theta_r (k = 1) plus theta_i with the integral."""
    signal, bad = _loop(e, tau, c, k, q)
    if k == 1 and integral:
        signal = signal + theta_i
    return signal, bad


@njit(cache=True)
def cascade(x, r, tau, c, integral, theta_i, q, sig, viol):
    """The six loops in cascade order (Fig. 4); returns True when some loop is violated."""
    signal = 0.0
    any_v = False
    for k in range(6):
        signal, bad = _signal(_error(x, r, k, signal), tau, c, k, q, integral, theta_i)
        sig[k] = signal
        viol[k] = bad
        any_v = any_v or bad
    return any_v


@njit(cache=True, inline='always')
def _init_loop(k, e0, mode, lp, mv, c):
    """The funnel of loop k at an activation with error e0 into c[k] (lp, mode, mv as in
    initial_funnels). Returns (zero_bad, outside): M = 0 with e0 = 0; e0 outside the
    configured funnel."""
    rho_0, rho_inf, l, M, a, kappa, wm = (lp[k, 0], lp[k, 1], lp[k, 2], lp[k, 3],
                                          lp[k, 4], lp[k, 5], lp[k, 6])
    if e0 >= 0.0:
        lo, hi = -M, 1.0
    else:
        lo, hi = -1.0, M
    ratio0 = e0 / rho_0
    zero_bad = (M == 0.0) and (e0 == 0.0)
    outside = (not ((ratio0 > lo) and (ratio0 < hi))) and not zero_bad
    grow = outside and mode != 2
    rho0u = abs(e0) / (1.0 - wm) if grow else rho_0
    if mode == 0 and M < 1.0 and e0 != 0.0:
        rho_n = 2.0 * abs(e0) / (1.0 - M)           # e0 / x_n, x_n = branch (1 - M)/2
        if rho_n > rho_inf:
            rho0u = rho_n
    guard = mv * (hi - lo)
    c[k, 0] = rho0u - rho_inf
    c[k, 1] = rho_inf
    c[k, 2] = l
    c[k, 3] = a
    c[k, 4] = kappa
    c[k, 5] = lo
    c[k, 6] = hi
    c[k, 7] = lo + guard
    c[k, 8] = hi - guard
    c[k, 9] = a * (hi - lo)
    return zero_bad, outside


@njit(cache=True)
def initial_funnels(x, r, mode, lp, mv, integral, theta_i, c, q):
    """Funnels of an activation at x, r (activation.initial_funnels for one run) into c.

    lp (6, 7): per loop (rho_0, rho_inf, l, M, a, kappa, widen_margin); mode 0 neutral,
    1 widen, 2 strict. Returns (zero_bad, refused): some loop has M = 0 with e(t0) = 0; the
    activation is refused (zero_bad, or strict with e(t0) outside its funnel).
    """
    return rearm_funnels(x, r, mode, lp, mv, integral, theta_i, c, 0.0,
                         np.zeros(6, dtype=np.bool_), False, c, q)


@njit(cache=True)
def rearm_funnels(x, r, mode, lp, mv, integral, theta_i, c_old, tau, viol, recover, c, q):
    """initial_funnels; with `recover` (on_violation 'recover', law.PPC._kept_outputs) the
    output loops (q, theta_k) not violated (viol[k] False) keep their funnel c_old[k] at
    tau [s] after its t0 (rho - rho_inf scaled by exp(-l tau)), and the loops after them
    are chosen from their signal. Same returns."""
    signal = 0.0
    zero_bad_any = False
    refused = False
    for k in range(6):
        e0 = _error(x, r, k, signal)
        if recover and (k == 0 or k == 4) and not viol[k]:
            for jj in range(10):
                c[k, jj] = c_old[k, jj]
            c[k, 0] = c_old[k, 0] * math.exp(-c_old[k, 2] * tau)
            zero_bad, outside = False, False
        else:
            zero_bad, outside = _init_loop(k, e0, mode, lp, mv, c)
        signal, _ = _signal(e0, 0.0, c, k, q, integral, theta_i)
        zero_bad_any = zero_bad_any or zero_bad
        refused = refused or zero_bad or (outside and mode == 2)
    return zero_bad_any, refused


@njit(cache=True)
def bumpless_theta_i(x, r, mode, lp, mv, ilim, c, q):
    """theta_i(t0) of theta_r_integral_init 'bumpless' (activation.bumpless_theta_i) at an
    activation at x, r: s_vq(t0) from the q and v_q loops with their funnels as
    initial_funnels chooses them (into c, q rows 0 and 1), then
    clip(theta - s_vq - x_n rho_theta_0, +-ilim), x_n = branch (1 - M_theta)/2 with
    branch = +1 if theta - s_vq >= 0, else -1 (lp, mode, mv as in initial_funnels)."""
    signal = 0.0
    for k in range(2):
        e0 = _error(x, r, k, signal)
        _init_loop(k, e0, mode, lp, mv, c)
        signal, _ = _loop(e0, 0.0, c, k, q)
    d = x[2] - signal
    x_n = (1.0 if d >= 0.0 else -1.0) * (1.0 - lp[2, 3]) / 2.0
    return _clip(d - x_n * lp[2, 0], -ilim, ilim)


# --- the plant (vsj_sim_ros.model) -------------------------------------------------------------
@njit(cache=True, inline='always', error_model='numpy')
def rk4_sum(y, h6, d1, d2, d3, d4):
    """y + h/6 (d1 + 2 d2 + 2 d3 + d4): the RK4 update of one state component."""
    return y + h6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)



@njit(cache=True, inline='always')
def _acc(q, dq, th, dth, tk, dtk, tau_m, tau_k, p):
    """(q'', theta'', theta_k'') of eqs (6)-(8), torques (9)-(10) at clamped theta_k."""
    tkc = _clip(tk, p[14], p[15])
    d = p[8] - p[9] * tkc                      # > 0 by the clamp and eq (12)
    phi = th - q                               # spring deflection [rad]
    tau_E = p[6] * tkc * tkc / (d * d) * phi                          # (9)
    tau_R = p[7] * tkc * phi * phi / (d * d * d)                      # (10)
    ddq = (tau_E + 0.0 - p[12] * dq - p[5] * math.sin(q)) / p[0]     # (6)
    ddth = (tau_m - p[3] * dth - tau_E) / p[1]                        # (7)
    ddtk = (tau_k - p[4] * dtk - tau_R) / p[2]                        # (8)
    return ddq, ddth, ddtk


@njit(cache=True)
def rk4(x, u_m, u_k, dt, substeps, p):
    """model.rk4_step for one joint, in place on x: saturate, hold, RK4 `substeps` times, the
    theta_k hard stop after each. Returns False when the result is not finite (x is then
    left as it was)."""
    lim = p[13]
    tau_m = p[10] * _clip(u_m, -lim, lim)
    tau_k = p[11] * _clip(u_k, -lim, lim)
    h = dt / substeps
    h2 = 0.5 * h
    h6 = h / 6.0
    q, dq, th, dth, tk, dtk = x[0], x[1], x[2], x[3], x[4], x[5]
    for _ in range(substeps):
        a1q, a1t, a1k = _acc(q, dq, th, dth, tk, dtk, tau_m, tau_k, p)
        q2, dq2 = q + h2 * dq, dq + h2 * a1q
        t2, dt2 = th + h2 * dth, dth + h2 * a1t
        k2, dk2 = tk + h2 * dtk, dtk + h2 * a1k
        a2q, a2t, a2k = _acc(q2, dq2, t2, dt2, k2, dk2, tau_m, tau_k, p)
        q3, dq3 = q + h2 * dq2, dq + h2 * a2q
        t3, dt3 = th + h2 * dt2, dth + h2 * a2t
        k3, dk3 = tk + h2 * dk2, dtk + h2 * a2k
        a3q, a3t, a3k = _acc(q3, dq3, t3, dt3, k3, dk3, tau_m, tau_k, p)
        q4, dq4 = q + h * dq3, dq + h * a3q
        t4, dt4 = th + h * dt3, dth + h * a3t
        k4, dk4 = tk + h * dk3, dtk + h * a3k
        a4q, a4t, a4k = _acc(q4, dq4, t4, dt4, k4, dk4, tau_m, tau_k, p)
        q = rk4_sum(q, h6, dq, dq2, dq3, dq4)
        dq = rk4_sum(dq, h6, a1q, a2q, a3q, a4q)
        th = rk4_sum(th, h6, dth, dt2, dt3, dt4)
        dth = rk4_sum(dth, h6, a1t, a2t, a3t, a4t)
        tk = rk4_sum(tk, h6, dtk, dk2, dk3, dk4)
        dtk = rk4_sum(dtk, h6, a1k, a2k, a3k, a4k)
        at_lower = tk <= p[14]
        at_upper = tk >= p[15]
        tk = _clip(tk, p[14], p[15])
        if (at_upper and dtk > 0.0) or (at_lower and dtk < 0.0):
            dtk = 0.0
    if not (math.isfinite(q) and math.isfinite(dq) and math.isfinite(th)
            and math.isfinite(dth) and math.isfinite(tk) and math.isfinite(dtk)):
        return False
    x[0], x[1], x[2], x[3], x[4], x[5] = q, dq, th, dth, tk, dtk
    return True


# --- one run -------------------------------------------------------------------------------
@njit(cache=True)
def _signals(buf, tau, q, sig, u_m, u_k, viol, total, r, x):
    """The step's values in the layout of SIGNALS (equations.pack_signals, then x and x - r)."""
    buf[0] = tau
    for k in range(6):
        for j in range(4):
            buf[1 + 4 * k + j] = q[k, j]
    buf[25], buf[26], buf[27], buf[28] = sig[0], sig[1], sig[2], sig[4]
    buf[29], buf[30], buf[31], buf[32] = u_m, u_k, sig[3], sig[5]
    for k in range(6):
        buf[33 + k] = 1.0 if viol[k] else 0.0
    buf[39], buf[40], buf[41] = total, r[0], r[1]
    for j in range(6):
        buf[42 + j] = x[j]
    buf[48] = x[0] - r[0]
    buf[49] = x[4] - r[1]


@njit(cache=True)
def options(opt, fopt):
    """(steps, dt [s], substeps, funnel_init, on_violation, re-arm funnel rule, integral,
    bumpless, k_conv, k_volt) of the option vectors (a re-arm never refuses: strict re-arms
    widened; bumpless: theta_r_integral_init 'bumpless' with the integral on)."""
    mode = opt[_O_INIT]
    integral = opt[_O_INTEGRAL] != 0
    return (opt[_O_STEPS], fopt[_F_DT], opt[_O_SUBSTEPS], mode, opt[_O_POLICY],
            1 if mode == 2 else mode, integral, integral and opt[_O_INTEGRAL_INIT] == 1,
            opt[_O_KCONV], opt[_O_KVOLT])


@njit(cache=True, nogil=True)
def run_runs(opt, fopt, stamps, x0s, lps, mvs, lims, kis, ilims, plants, refs, tables,
             noise_std, normals, res, late_draws, arrivals, stop_mask, env_ids, env,
             tr_ids, tr_cols, tr, out):
    """Step runs 0..m-1 (rows of the per-run inputs) to the end or their stop; results into
    out (m, N_OUT) (layout OUT), envelope min/max into env (E, 2, steps) (nan-initialized,
    min/max over the runs given), trace into tr (T, rows, cols) at tr_cols[i] (-1: none).

    Per-run inputs: x0s (m, 6), lps (m, 6, 7), mvs, lims, kis, ilims (m,), plants (m, 16),
    refs (m, 13), tables (m or 1, steps, 2), noise_std (m, 6), normals (m, steps, 6),
    res (m, 3), late_draws (m, steps, 2), arrivals (m, steps). Unused inputs may be empty.
    """
    (steps, dt, substeps, mode, policy, rearm_mode, integral, bumpless, k_conv,
     k_volt) = options(opt, fopt)
    fkind = opt[3]
    sensor = opt[4] != 0
    noisy = opt[5] != 0
    quantized = opt[6] != 0
    vdiff = opt[7] != 0
    rkind = opt[8]
    late = opt[9] != 0
    delay = opt[10] != 0
    hold = opt[11] != 0
    window = opt[12]
    early = opt[13] != 0
    trace_every = opt[18]
    stop_ratio = fopt[1]
    use_ratio_stop = not math.isnan(stop_ratio)
    alpha_c = _TWO_PI * fopt[2]
    n_env = env_ids.shape[0]
    n_tr = tr_ids.shape[0]
    record = n_env > 0 or n_tr > 0
    p0 = paper_steps(0.0, 0.0, 1.0, PAPER_SIGMA_S, PAPER_HALF_SLOPE)
    common = common_reference(rkind, stamps, PAPER_SIGMA_S, PAPER_HALF_SLOPE)
    c = np.empty((6, 10))
    c_new = np.empty((6, 10))
    qq = np.empty((6, 4))
    q_new = np.empty((6, 4))
    viol_new = np.zeros(6, dtype=np.bool_)
    x_prev = np.empty(6)
    sig = np.empty(6)
    viol = np.zeros(6, dtype=np.bool_)
    x = np.empty(6)
    xm = np.empty(6)
    r = np.empty(2)
    fv = np.empty(3)          # filter: velocity estimate
    fp = np.empty(3)          # filter: previous positions
    prev = np.empty(3)        # sensor: previous published positions
    buf = np.empty(N_SIGNALS)
    u_ring = np.zeros((window + 1, 2))        # commands in flight; [window]: in force
    a_ring = np.full(window + 1, np.inf)      # their arrival times [s] since t_0
    m = x0s.shape[0]
    for i in range(m):
        o = out[i]
        lp = lps[i]
        mv = mvs[i]
        lim = lims[i]
        ki = kis[i]
        ilim = ilims[i]
        p = plants[i]
        rp = refs[i]
        table = tables[i if tables.shape[0] > 1 else 0]
        for j in range(6):
            x[j] = x0s[i, j]
        counts = np.zeros(6)
        first = np.full(6, np.nan)
        rmax = np.zeros(6)
        e_after = np.zeros(2)
        umax = np.zeros(2)
        uafter = np.zeros(2)
        true = np.zeros(2)
        theta_i = 0.0
        latched = False
        have_prev = False
        u_prev_m = 0.0
        u_prev_k = 0.0
        burst = False
        released = False
        if delay:
            u_ring[:, :] = 0.0
            a_ring[:] = np.inf
        stopped = False
        diverged = False
        k_end = steps - 1
        status = 0.0
        t0 = 0.0
        t_prev = 0.0
        f_t = 0.0
        for k in range(steps):
            t = stamps[k]
            # -- what the law sees (sensors.SensorModel.measure) -------------------------
            if sensor:
                for j in range(6):
                    xm[j] = x[j] + noise_std[i, j] * normals[i, k, j] if noisy else x[j]
                if quantized:
                    for pi in range(3):
                        rs = res[i, pi]
                        if rs > 0.0:
                            xm[2 * pi] = np.rint(xm[2 * pi] / rs) * rs
                if vdiff:
                    for pi in range(3):
                        pos = xm[2 * pi]
                        pv = prev[pi] if k > 0 else pos
                        xm[2 * pi + 1] = (pos - pv) / dt
                        prev[pi] = pos
            else:
                for j in range(6):
                    xm[j] = x[j]
            reference_at(rkind, rp, table, common, k, t, p0, r)
            # -- velocity filter (filters.VelocityFilter) -------------------------------
            if fkind != 0:
                if k == 0:
                    for pi in range(3):
                        fv[pi] = xm[2 * pi + 1]
                        fp[pi] = xm[2 * pi]
                    f_t = t
                elif t > f_t:
                    h = t - f_t
                    alpha = 1.0 - math.exp(-alpha_c * h)
                    for pi in range(3):
                        raw = xm[2 * pi + 1] if fkind == 1 else (xm[2 * pi] - fp[pi]) / h
                        fv[pi] = fv[pi] + alpha * (raw - fv[pi])
                        fp[pi] = xm[2 * pi]
                    f_t = t
                for pi in range(3):
                    xm[2 * pi + 1] = fv[pi]
            # -- activation at k = 0 (law.PPC.activate) --------------------------------
            if k == 0:
                if bumpless and ki > 0.0:
                    theta_i = bumpless_theta_i(xm, r, mode, lp, mv, ilim, c, qq)
                _, refused = initial_funnels(xm, r, mode, lp, mv, integral, theta_i, c, qq)
                if refused:
                    status = 1.0
                    break
                t0 = t
                t_prev = t
            # -- the law's update (law.PPC._update_array) ------------------------------
            tau = max(t - t0, 0.0)
            hit = cascade(xm, r, tau, c, integral, theta_i, qq, sig, viol)
            if hit:
                for j in range(6):
                    if viol[j]:
                        counts[j] += 1.0
                if policy == 1:
                    latched = True
                elif policy >= 2:      # re-arm from here (funnels as at activation; 3:
                    #                        recover, keeping the output funnels that hold)
                    zero_bad, _ = rearm_funnels(xm, r, rearm_mode, lp, mv, integral, theta_i,
                                                c, tau, viol, policy == 3, c_new, q_new)
                    if not zero_bad:
                        c[:, :] = c_new
                        t0 = t
                        tau = max(t - t0, 0.0)
                        cascade(xm, r, tau, c, integral, theta_i, qq, sig, viol_new)
            if integral:
                s_vq = sig[1] - theta_i
                h_i = t - t_prev
                t_prev = t
                if h_i > 0.0:
                    step = 0.0 if latched else ki * s_vq * h_i
                    theta_i = _clip(theta_i + step, -ilim, ilim)
            if latched:
                u_m = 0.0
                u_k = 0.0
            else:
                u_m = _clip(sig[3], -lim, lim)
                u_k = _clip(sig[5], -lim, lim)
            # -- the batch's records (loop.BatchLoop._observe) --------------------------
            for j in range(6):
                a = abs(qq[j, 2])
                if a > rmax[j]:
                    rmax[j] = a
            dm, dk = abs(sig[3]), abs(sig[5])
            umax[0] = max(umax[0], dm)
            umax[1] = max(umax[1], dk)
            if k >= k_volt:
                uafter[0] = max(uafter[0], dm)
                uafter[1] = max(uafter[1], dk)
            if noisy:
                true[0] = max(true[0], abs(x[0] - r[0]) / qq[0, 1])
                true[1] = max(true[1], abs(x[4] - r[1]) / qq[4, 1])
            if k >= k_conv:
                e_after[0] = max(e_after[0], abs(qq[0, 0]))
                e_after[1] = max(e_after[1], abs(qq[4, 0]))
            if record:
                total = counts[0] + counts[1] + counts[2] + counts[3] + counts[4] + counts[5]
                _signals(buf, tau, qq, sig, u_m, u_k, viol, total, r, x)
                for e_i in range(n_env):
                    v = buf[env_ids[e_i]]
                    if not (v >= env[e_i, 0, k]):
                        env[e_i, 0, k] = v
                    if not (v <= env[e_i, 1, k]):
                        env[e_i, 1, k] = v
                col = tr_cols[i]
                if col >= 0 and k % trace_every == 0:
                    for s_i in range(n_tr):
                        tr[s_i, k // trace_every, col] = buf[tr_ids[s_i]]
            stop = False
            if hit:
                for j in range(6):
                    if viol[j]:
                        if math.isnan(first[j]):
                            first[j] = t           # the run's time (a re-arm restarts tau)
                        if early and stop_mask[j]:
                            stop = True
            if use_ratio_stop and (abs(qq[0, 2]) > stop_ratio or abs(qq[4, 2]) > stop_ratio):
                stop = True
            if stop:
                stopped = True
                k_end = k
                o[OUT_STOP] = t
                break
            # -- late commands (BatchLoop._late) ---------------------------------------
            if late:
                d0 = late_draws[i, k, 0]
                d1 = late_draws[i, k, 1]
                if burst:
                    burst = d0 >= 1.0 / fopt[5]
                else:
                    burst = d0 < fopt[4]
                if have_prev:
                    if d1 < (fopt[6] if burst else fopt[3]):
                        u_m = u_prev_m
                        u_k = u_prev_k
                u_prev_m = u_m
                u_prev_k = u_k
                have_prev = True
            # -- the plant over the period (ZOH, or the delay line) ---------------------
            if not delay:
                ok = rk4(x, u_m, u_k, dt, substeps, p)
            else:
                x_prev[:] = x
                ok = _delay_period(k, x, u_m, u_k, dt, substeps, p, arrivals[i], u_ring,
                                   a_ring, window, hold, released)
                if ok and hold and not released:
                    released = _released(k, a_ring, window, dt)
                if not ok:
                    x[:] = x_prev                       # frozen at the state of t_k
            if not ok:
                stopped = True
                diverged = True
                k_end = k
                o[OUT_STOP] = t
                break
        if status != 0.0:
            o[OUT_STATUS] = status
            continue
        # -- the results of the run (BatchLoop._freeze) ----------------------------------
        for j in range(6):
            o[j] = counts[j]
            o[6 + j] = first[j]
            o[12 + j] = rmax[j]
            o[OUT_X + j] = x[j]
        o[OUT_U] = umax[0]
        o[OUT_U + 1] = umax[1]
        o[OUT_TRUE] = true[0]
        o[OUT_TRUE + 1] = true[1]
        if k_end >= k_volt:
            o[OUT_UA] = uafter[0]
            o[OUT_UA + 1] = uafter[1]
        if k_end >= k_conv:
            o[OUT_EA] = e_after[0]
            o[OUT_EA + 1] = e_after[1]
        o[OUT_DIV] = 1.0 if diverged else 0.0
        if not stopped:
            o[OUT_STOP] = np.nan
        o[OUT_STATUS] = 0.0



@njit(cache=True)
def _released(k, a_ring, window, dt):
    """True once some command has arrived in period k (delays.DelayLine, hold_until_first)."""
    start, end = k * dt, (k + 1) * dt
    for s in range(window):
        if a_ring[s] >= start and a_ring[s] < end:
            return True
    return False


@njit(cache=True)
def _delay_period(k, x, u_m, u_k, dt, substeps, p, arrival, u_ring, a_ring, window, hold,
                  released):
    """delays.DelayLine.period for one run: queue the command of t_k, switch the voltage at
    each arrival inside period k (oldest first), RK4 each piece. The voltage in force is
    kept in u_ring[window] (a slot past the ring). Returns False on a non-finite state."""
    w = k % window
    u_ring[w, 0] = u_m
    u_ring[w, 1] = u_k
    a_ring[w] = arrival[k]
    start, end = k * dt, (k + 1) * dt
    if hold and not released and not _released(k, a_ring, window, dt):
        return True                                     # braked: the state is held
    done = 0.0                                          # [s] into the period
    cur_m, cur_k = u_ring[window, 0], u_ring[window, 1]
    for lag in range(window - 1, -1, -1):
        slot = (k - lag) % window
        a = a_ring[slot]
        if a >= start and a < end:
            offset = a - start
            if offset > done:
                if not rk4(x, cur_m, cur_k, offset - done, substeps, p):
                    return False
            cur_m, cur_k = u_ring[slot, 0], u_ring[slot, 1]
            done = offset
    u_ring[window, 0] = cur_m
    u_ring[window, 1] = cur_k
    return rk4(x, cur_m, cur_k, dt - done, substeps, p)
