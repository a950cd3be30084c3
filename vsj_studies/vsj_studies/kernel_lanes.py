"""The compiled closed loop with LANES runs stepped side by side, for the compiler to
vectorize every equation across them (AVX-512: 8 runs per instruction).

The equations and their operation order are those of `kernel_core` (and so of the law and
the model, eqs (2), (5), (6)-(10), (13)-(20)); exp, log and sin are `kernel_math`'s
branch-free versions (within 1 ulp of libm). Each lane runs its own run at its own step;
a lane whose run ended (stop, divergence, last step) takes the next run, so the lanes stay
full whatever the stops. Rare events (a violation and its policy, a stop, an activation)
are handled lane by lane with `kernel_core`'s scalar functions.

Covered here: plants, gains, limits and x(0) per run, the three reference kinds, the
activation rules, the violation policies and re-arms, the integral extension, early and
ratio stops, the per-run maxima and divergence. Runs with sensors, velocity filters, late
commands, command delays, envelopes or traces run in `kernel_core.run_runs`.
"""
import math

import numpy as np
from numba import njit

from vsj_studies import kernel_core as kc
from vsj_studies.kernel_core import rk4_sum
from vsj_studies.kernel_math import sin1, vexp, vlog

LANES = 16


@njit(cache=True, inline='always', error_model='numpy')
def _clip(v, lo, hi):
    """min(max(v, lo), hi) as a select (the compiler vectorizes it; min and max do not)."""
    w = lo if v < lo else v
    return hi if w > hi else w


@njit(cache=True, inline='always', error_model='numpy')
def _max(a, b):
    """max(a, b) as a select."""
    return a if a >= b else b


@njit(cache=True, inline='always', error_model='numpy')
def _smooth(s):
    s = _clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@njit(cache=True, inline='always', error_model='numpy')
def _ref_q(kind, rp, table, common, k, t):
    """q_d(t_k) as kernel_core.reference_at, with sin1."""
    if kind == 0:
        return common[k, 0]
    if kind == 2:
        return table[k, 0]
    q = rp[0] + rp[1] * sin1(rp[2] * t + rp[3])
    if rp[10] != 0.0 or rp[9] != rp[0]:
        q = q + (rp[9] - rp[0]) * (1.0 - _smooth(t / _max(rp[10], 1e-9)))
    return q


@njit(cache=True, inline='always', error_model='numpy')
def _ref_tk(kind, rp, table, common, k, t, p0):
    """theta_k_d(t_k) as kernel_core.reference_at, with sin1."""
    if kind == 0:
        return common[k, 1]
    if kind == 2:
        return table[k, 1]
    tk = rp[4] + rp[8] * common[k, 0]
    if rp[5] != 0.0:
        tk = tk + rp[5] * sin1(rp[6] * t + rp[7])
    if rp[12] > 0.0:
        g0 = rp[4] + rp[8] * p0 + rp[5] * sin1(rp[7])
        tk = tk + (rp[11] - g0) * (1.0 - _smooth(t / _max(rp[12], 1e-9)))
    return tk


# kernel_core._acc for lane b (P (16, L)), one value per function (a tuple returned from an
# inlined function keeps the compiler from vectorizing the loop over the lanes).
@njit(cache=True, inline='always', error_model='numpy')
def _tau_E(q, th, tk, P, b):
    """tau_E of eq (9) at theta_k clamped into the hard stops [Nm]."""
    tkc = _clip(tk, P[14, b], P[15, b])
    d = P[8, b] - P[9, b] * tkc
    return P[6, b] * tkc * tkc / (d * d) * (th - q)


@njit(cache=True, inline='always', error_model='numpy')
def _tau_R(q, th, tk, P, b):
    """tau_R of eq (10) at theta_k clamped into the hard stops [Nm]."""
    tkc = _clip(tk, P[14, b], P[15, b])
    d = P[8, b] - P[9, b] * tkc
    phi = th - q
    return P[7, b] * tkc * phi * phi / (d * d * d)


@njit(cache=True, inline='always', error_model='numpy')
def _ddq(q, dq, tau_E, P, b):
    return (tau_E + 0.0 - P[12, b] * dq - P[5, b] * sin1(q)) / P[0, b]        # (6)


@njit(cache=True, inline='always', error_model='numpy')
def _ddth(dth, tau_m, tau_E, P, b):
    return (tau_m - P[3, b] * dth - tau_E) / P[1, b]                         # (7)


@njit(cache=True, inline='always', error_model='numpy')
def _ddtk(dtk, tau_k, tau_R, P, b):
    return (tau_k - P[4, b] * dtk - tau_R) / P[2, b]                         # (8)


@njit(cache=True, error_model='numpy')
def _family_lanes(REF, T, kk, common, p0, R0, R1):
    """kernel_core.reference_at of a References member per lane (REF (13, L)), with sin1."""
    for b in range(T.shape[0]):
        t = T[b]
        q_off = REF[0, b]
        q = q_off + REF[1, b] * sin1(REF[2, b] * t + REF[3, b])
        ramp = REF[10, b] != 0.0 or REF[9, b] != q_off
        w = 1.0 - _smooth(t / _max(REF[10, b], 1e-9))
        R0[b] = q + (REF[9, b] - q_off) * w if ramp else q
        tk = REF[4, b] + REF[8, b] * common[kk[b], 0]
        tk_amp = REF[5, b]
        tk = tk + tk_amp * sin1(REF[6, b] * t + REF[7, b]) if tk_amp != 0.0 else tk
        g0 = REF[4, b] + REF[8, b] * p0 + tk_amp * sin1(REF[7, b])
        w = 1.0 - _smooth(t / _max(REF[12, b], 1e-9))
        R1[b] = tk + (REF[11, b] - g0) * w if REF[12, b] > 0.0 else tk


@njit(cache=True, error_model='numpy')
def _rk4_lanes(X, um, uk, P, dt, substeps, ok, Y):
    """kernel_core.rk4 on every lane (X (6, L), P (16, L)); ok[b] False where the result is
    not finite (that lane's X is then left as it was). Y (6, L): scratch."""
    L = X.shape[1]
    h = dt / substeps
    h2 = 0.5 * h
    h6 = h / 6.0
    for j in range(6):
        for b in range(L):
            Y[j, b] = X[j, b]
    for _ in range(substeps):
        for b in range(L):
            lim = P[13, b]
            tau_m = P[10, b] * _clip(um[b], -lim, lim)
            tau_k = P[11, b] * _clip(uk[b], -lim, lim)
            q = Y[0, b]
            dq = Y[1, b]
            th = Y[2, b]
            dth = Y[3, b]
            tk = Y[4, b]
            dtk = Y[5, b]
            tE = _tau_E(q, th, tk, P, b)
            tR = _tau_R(q, th, tk, P, b)
            a1q = _ddq(q, dq, tE, P, b)
            a1t = _ddth(dth, tau_m, tE, P, b)
            a1k = _ddtk(dtk, tau_k, tR, P, b)
            q2 = q + h2 * dq
            dq2 = dq + h2 * a1q
            t2 = th + h2 * dth
            dt2 = dth + h2 * a1t
            k2 = tk + h2 * dtk
            dk2 = dtk + h2 * a1k
            tE = _tau_E(q2, t2, k2, P, b)
            tR = _tau_R(q2, t2, k2, P, b)
            a2q = _ddq(q2, dq2, tE, P, b)
            a2t = _ddth(dt2, tau_m, tE, P, b)
            a2k = _ddtk(dk2, tau_k, tR, P, b)
            q3 = q + h2 * dq2
            dq3 = dq + h2 * a2q
            t3 = th + h2 * dt2
            dt3 = dth + h2 * a2t
            k3 = tk + h2 * dk2
            dk3 = dtk + h2 * a2k
            tE = _tau_E(q3, t3, k3, P, b)
            tR = _tau_R(q3, t3, k3, P, b)
            a3q = _ddq(q3, dq3, tE, P, b)
            a3t = _ddth(dt3, tau_m, tE, P, b)
            a3k = _ddtk(dk3, tau_k, tR, P, b)
            q4 = q + h * dq3
            dq4 = dq + h * a3q
            t4 = th + h * dt3
            dt4 = dth + h * a3t
            k4 = tk + h * dk3
            dk4 = dtk + h * a3k
            tE = _tau_E(q4, t4, k4, P, b)
            tR = _tau_R(q4, t4, k4, P, b)
            a4q = _ddq(q4, dq4, tE, P, b)
            a4t = _ddth(dt4, tau_m, tE, P, b)
            a4k = _ddtk(dk4, tau_k, tR, P, b)
            q = rk4_sum(q, h6, dq, dq2, dq3, dq4)
            dq = rk4_sum(dq, h6, a1q, a2q, a3q, a4q)
            th = rk4_sum(th, h6, dth, dt2, dt3, dt4)
            dth = rk4_sum(dth, h6, a1t, a2t, a3t, a4t)
            tk = rk4_sum(tk, h6, dtk, dk2, dk3, dk4)
            dtk = rk4_sum(dtk, h6, a1k, a2k, a3k, a4k)
            lo = P[14, b]
            hi = P[15, b]
            dtk = 0.0 if (tk >= hi and dtk > 0.0) or (tk <= lo and dtk < 0.0) else dtk
            Y[0, b] = q
            Y[1, b] = dq
            Y[2, b] = th
            Y[3, b] = dth
            Y[4, b] = _clip(tk, lo, hi)
            Y[5, b] = dtk
    for b in range(L):
        fin = True
        for j in range(6):
            fin = fin and (Y[j, b] - Y[j, b] == 0.0)        # finite
        ok[b] = fin
    for b in range(L):
        if ok[b]:
            for j in range(6):
                X[j, b] = Y[j, b]


@njit(cache=True, error_model='numpy')
def _cascade_lanes(X, R0, R1, tau, C, integral, theta_i, Q, S, V, ea, eb, ei):
    """kernel_core.cascade on every lane: C (6, 10, L), Q (6, 4, L), S (6, L), V (6, L)
    (1.0 where violated); ea, eb, ei: scratch (L,) float, float and its int64 view."""
    L = X.shape[1]
    for k in range(6):
        for b in range(L):
            ea[b] = -C[k, 2, b] * tau[b]
        vexp(ea, eb, ei, L)
        for b in range(L):
            if k == 0:
                e = X[0, b] - R0[b]
            elif k == 4:
                e = X[4, b] - R1[b]
            else:
                e = X[k, b] - S[k - 1, b]
            rho = C[k, 0, b] * ea[b] + C[k, 1, b]
            ratio = e / rho
            lo, hi = C[k, 5, b], C[k, 6, b]
            x = _clip(ratio, C[k, 7, b], C[k, 8, b])
            Q[k, 0, b] = e
            Q[k, 1, b] = rho
            Q[k, 2, b] = ratio
            Q[k, 3, b] = x
            eb[b] = (x - lo) / (hi - x)
            V[k, b] = 1.0 if (ratio <= lo) or (ratio >= hi) else 0.0
        vlog(eb, ei, ea, L)
        for b in range(L):
            lo, hi = C[k, 5, b], C[k, 6, b]
            x = Q[k, 3, b]
            rho = Q[k, 1, b]
            eps = C[k, 3, b] * eb[b]                                     # (13)
            vt = C[k, 9, b] / ((x - lo) * (hi - x)) / rho                # (14)
            s = -C[k, 4, b] * (vt + 1.0 / vt) * eps                      # (15)-(20)
            if k == 1 and integral:
                s = s + theta_i[b]
            Q[k, 3, b] = eps
            S[k, b] = s


@njit(cache=True, nogil=True, error_model='numpy')
def run_lanes(opt, fopt, stamps, x0s, lps, mvs, lims, kis, ilims, plants, refs, tables,
              stop_mask, out):
    """kernel_core.run_runs for the runs without sensors, filters, late commands, delays or
    records (those options must be off in opt); same inputs and outputs."""
    (steps, dt, substeps, mode, policy, rearm_mode, integral, bumpless, k_conv,
     k_volt) = kc.options(opt, fopt)
    rkind = opt[8]
    early = opt[13] != 0
    stop_ratio = fopt[1]
    use_ratio_stop = not math.isnan(stop_ratio)
    p0 = kc.paper_steps(0.0, 0.0, 1.0, kc.PAPER_SIGMA_S, kc.PAPER_HALF_SLOPE)
    common = kc.common_reference(rkind, stamps, kc.PAPER_SIGMA_S, kc.PAPER_HALF_SLOPE)
    m = x0s.shape[0]
    L = LANES
    run = np.full(L, -1)
    kk = np.zeros(L, dtype=np.int64)
    X = np.zeros((6, L))
    C = np.zeros((6, 10, L))
    Q = np.zeros((6, 4, L))
    S = np.zeros((6, L))
    V = np.zeros((6, L))
    R0 = np.zeros(L)
    R1 = np.zeros(L)
    T = np.zeros(L)
    tau = np.zeros(L)
    t0 = np.zeros(L)
    t_prev = np.zeros(L)
    theta_i = np.zeros(L)
    latched = np.zeros(L, dtype=np.bool_)
    counts = np.zeros((6, L))
    first = np.full((6, L), np.nan)
    rmax = np.zeros((6, L))
    e_after = np.zeros((2, L))
    umax = np.zeros((2, L))
    uafter = np.zeros((2, L))
    um = np.zeros(L)
    uk = np.zeros(L)
    ok = np.ones(L, dtype=np.bool_)
    P = np.zeros((plants.shape[1], L))
    REF = np.zeros((refs.shape[1], L))
    LIM = np.zeros(L)
    KI = np.zeros(L)
    ILIM = np.zeros(L)
    TI = np.zeros(L, dtype=np.int64)
    Y = np.zeros((6, L))
    ebuf = np.zeros(L)                  # exp arguments, then log exponents
    lbuf = np.zeros(L)                  # log arguments ...
    lbits = lbuf.view(np.int64)         # ... as int64
    c1 = np.empty((6, 10))
    c0 = np.empty((6, 10))
    q1 = np.empty((6, 4))
    s1 = np.empty(6)
    v1 = np.zeros(6, dtype=np.bool_)
    x1 = np.empty(6)
    r1 = np.empty(2)
    nxt = 0
    active = 0
    lane = (REF, LIM, KI, ILIM, TI, lims, kis, ilims)      # per-lane copies, their sources
    for b in range(L):
        nxt, started = _start(b, nxt, m, run, kk, X, C, t0, t_prev, theta_i, latched, counts,
                              first, rmax, e_after, umax, uafter, P, x0s, plants, lps, mvs,
                              lane, refs, tables, common, stamps, rkind, mode, integral,
                              bumpless, p0, out, c1, q1, x1, r1)
        active += started
    while active > 0:
        for b in range(L):
            T[b] = stamps[kk[b]]
            tau[b] = _max(T[b] - t0[b], 0.0)
        if rkind == 0:
            for b in range(L):
                R0[b] = common[kk[b], 0]
                R1[b] = common[kk[b], 1]
        elif rkind == 1:
            _family_lanes(REF, T, kk, common, p0, R0, R1)
        else:
            for b in range(L):
                ti = TI[b] if tables.shape[0] > 1 else 0
                R0[b] = tables[ti, kk[b], 0]
                R1[b] = tables[ti, kk[b], 1]
        _cascade_lanes(X, R0, R1, tau, C, integral, theta_i, Q, S, V, ebuf, lbuf, lbits)
        for b in range(L):
            if run[b] < 0:
                continue
            if V[0, b] + V[1, b] + V[2, b] + V[3, b] + V[4, b] + V[5, b] == 0.0:
                continue
            i = run[b]
            for j in range(6):
                counts[j, b] += V[j, b]
            if policy == 1:
                latched[b] = True
            elif policy >= 2:
                for j in range(6):
                    x1[j] = X[j, b]
                    v1[j] = V[j, b] != 0.0
                    for jj in range(10):
                        c0[j, jj] = C[j, jj, b]
                r1[0], r1[1] = R0[b], R1[b]
                zero_bad, _ = kc.rearm_funnels(x1, r1, rearm_mode, lps[i], mvs[i], integral,
                                               theta_i[b], c0, tau[b], v1, policy == 3, c1, q1)
                if not zero_bad:
                    t0[b] = T[b]
                    tau[b] = 0.0
                    kc.cascade(x1, r1, 0.0, c1, integral, theta_i[b], q1, s1, v1)
                    for j in range(6):
                        for jj in range(10):
                            C[j, jj, b] = c1[j, jj]
                        for jj in range(4):
                            Q[j, jj, b] = q1[j, jj]
                        S[j, b] = s1[j]
        if integral:
            for b in range(L):
                s_vq = S[1, b] - theta_i[b]
                h_i = T[b] - t_prev[b]
                t_prev[b] = T[b]
                st = 0.0 if latched[b] or not h_i > 0.0 else KI[b] * s_vq * h_i
                theta_i[b] = _clip(theta_i[b] + st, -ILIM[b], ILIM[b])
        for b in range(L):
            lim = LIM[b]
            um[b] = 0.0 if latched[b] else _clip(S[3, b], -lim, lim)
            uk[b] = 0.0 if latched[b] else _clip(S[5, b], -lim, lim)
        for j in range(6):
            for b in range(L):
                rmax[j, b] = _max(rmax[j, b], abs(Q[j, 2, b]))
        for b in range(L):
            dm = abs(S[3, b])
            dkk = abs(S[5, b])
            umax[0, b] = _max(umax[0, b], dm)
            umax[1, b] = _max(umax[1, b], dkk)
            late = kk[b] >= k_volt
            uafter[0, b] = _max(uafter[0, b], dm) if late else uafter[0, b]
            uafter[1, b] = _max(uafter[1, b], dkk) if late else uafter[1, b]
            conv = kk[b] >= k_conv
            e_after[0, b] = _max(e_after[0, b], abs(Q[0, 0, b])) if conv else e_after[0, b]
            e_after[1, b] = _max(e_after[1, b], abs(Q[4, 0, b])) if conv else e_after[1, b]
        for b in range(L):
            if run[b] < 0:
                continue
            stop = False
            if V[0, b] + V[1, b] + V[2, b] + V[3, b] + V[4, b] + V[5, b] > 0.0:
                for j in range(6):
                    if V[j, b] > 0.0:
                        if math.isnan(first[j, b]):
                            first[j, b] = T[b]     # the run's time (a re-arm restarts tau)
                        if early and stop_mask[j]:
                            stop = True
            if use_ratio_stop and (abs(Q[0, 2, b]) > stop_ratio
                                   or abs(Q[4, 2, b]) > stop_ratio):
                stop = True
            if stop:
                _finish(b, run[b], kk[b], True, False, T[b], X, counts, first, rmax, e_after,
                        umax, uafter, k_conv, k_volt, out)
                active -= 1
                run[b] = -1
        _rk4_lanes(X, um, uk, P, dt, substeps, ok, Y)
        for b in range(L):
            if run[b] < 0:
                continue
            done = False
            if not ok[b]:
                _finish(b, run[b], kk[b], True, True, T[b], X, counts, first, rmax, e_after,
                        umax, uafter, k_conv, k_volt, out)
                done = True
            elif kk[b] == steps - 1:
                _finish(b, run[b], kk[b], False, False, T[b], X, counts, first, rmax,
                        e_after, umax, uafter, k_conv, k_volt, out)
                done = True
            else:
                kk[b] += 1
            if done:
                active -= 1
                run[b] = -1
        for b in range(L):
            if run[b] < 0 and nxt < m:
                nxt, started = _start(b, nxt, m, run, kk, X, C, t0, t_prev, theta_i, latched,
                                      counts, first, rmax, e_after, umax, uafter, P, x0s,
                                      plants, lps, mvs, lane, refs, tables, common, stamps,
                                      rkind, mode, integral, bumpless, p0, out, c1, q1, x1, r1)
                active += started


@njit(cache=True, error_model='numpy')
def _start(b, nxt, m, run, kk, X, C, t0, t_prev, theta_i, latched, counts, first, rmax,
           e_after, umax, uafter, P, x0s, plants, lps, mvs, lane, refs, tables, common, stamps,
           rkind, mode, integral, bumpless, p0, out, c1, q1, x1, r1):
    """Put the next run that activates into lane b (law.PPC.activate at t_0); a refused
    activation is marked in out (status 1). Returns (next run, 1 if a run started)."""
    while nxt < m:
        i = nxt
        nxt += 1
        for j in range(6):
            x1[j] = x0s[i, j]
        t = stamps[0]
        tb = tables[i if tables.shape[0] > 1 else 0]
        r1[0] = _ref_q(rkind, refs[i], tb, common, 0, t)
        r1[1] = _ref_tk(rkind, refs[i], tb, common, 0, t, p0)
        REF, LIM, KI, ILIM, TI, lims, kis, ilims = lane
        ti0 = 0.0
        if bumpless and kis[i] > 0.0:
            ti0 = kc.bumpless_theta_i(x1, r1, mode, lps[i], mvs[i], ilims[i], c1, q1)
        _, refused = kc.initial_funnels(x1, r1, mode, lps[i], mvs[i], integral, ti0, c1, q1)
        if refused:
            out[i, kc.OUT_STATUS] = 1.0
            continue
        run[b] = i
        kk[b] = 0
        for j in range(6):
            X[j, b] = x1[j]
            for jj in range(10):
                C[j, jj, b] = c1[j, jj]
            counts[j, b] = 0.0
            first[j, b] = np.nan
            rmax[j, b] = 0.0
        for j in range(2):
            e_after[j, b] = 0.0
            umax[j, b] = 0.0
            uafter[j, b] = 0.0
        for j in range(plants.shape[1]):
            P[j, b] = plants[i, j]
        for j in range(refs.shape[1]):
            REF[j, b] = refs[i, j]
        LIM[b] = lims[i]
        KI[b] = kis[i]
        ILIM[b] = ilims[i]
        TI[b] = i
        t0[b] = t
        t_prev[b] = t
        theta_i[b] = ti0
        latched[b] = False
        return nxt, 1
    run[b] = -1
    return nxt, 0


@njit(cache=True, error_model='numpy')
def _finish(b, i, k_end, stopped, diverged, t, X, counts, first, rmax, e_after, umax,
            uafter, k_conv, k_volt, out):
    """Write lane b's run i into out (kernel_core.run_runs's layout)."""
    o = out[i]
    for j in range(6):
        o[j] = counts[j, b]
        o[6 + j] = first[j, b]
        o[12 + j] = rmax[j, b]
        o[kc.OUT_X + j] = X[j, b]
    o[kc.OUT_U] = umax[0, b]
    o[kc.OUT_U + 1] = umax[1, b]
    if k_end >= k_volt:
        o[kc.OUT_UA] = uafter[0, b]
        o[kc.OUT_UA + 1] = uafter[1, b]
    if k_end >= k_conv:
        o[kc.OUT_EA] = e_after[0, b]
        o[kc.OUT_EA + 1] = e_after[1, b]
    o[kc.OUT_DIV] = 1.0 if diverged else 0.0
    o[kc.OUT_STOP] = t if stopped else np.nan
    o[kc.OUT_STATUS] = 0.0
