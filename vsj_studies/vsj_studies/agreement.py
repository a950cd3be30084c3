"""The kernel engine against the numpy engine on the same runs: states and verdicts.

    a = batch.simulate(..., engine='numpy', trace=AGREEMENT_TRACE)
    b = batch.simulate(..., engine='kernel', trace=AGREEMENT_TRACE)
    c = [batch.simulate(..., x0=nudged(x0, n, j), engine='kernel', trace=AGREEMENT_TRACE)
         for j in range(len(NUDGES))]
    report = compare(a, b, c)
    report['max_state_diff'], report['verdict_differs'], report['chaotic']

States are compared at every step up to the first violation of the run (the steps before
its `violations_total` leaves 0 in either engine): there the two are the same equations
on the same numbers, so they differ by rounding of the transcendental functions only. After
a violation a run may be chaotic (a re-arm, or a funnel edge crossed by an ulp), so only its
verdict is compared: held or not, the loop of the first violation and its time.

Some runs amplify rounding before any violation (a loop near its stability edge, a hard
stop engaged a step earlier or later): a 2-ulp change of x(0) (`nudged`: theta(0) up, q(0)
down; the kernel run again) moves their states by more than STATE_TOL. Such a run is
`sensitive`; its states must agree to SENSITIVITY_FACTOR times that move (its own rounding
sensitivity) instead of STATE_TOL. A run whose verdict the nudge changes breaks at a time set
by rounding (`chaotic_break`); its verdict is not compared. Both are counted and listed.
"""
import math

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS, STATE_LABELS

AGREEMENT_TRACE = STATE_LABELS + ('violations_total',)
POSITIONS = ('q', 'theta', 'theta_k')
NUDGE_ULPS = 2      # a nudged state moves by this many units in the last place
STATE_TOL = 1e-9    # [rad, rad/s]
# A sensitive run (its states move by more than STATE_TOL after a 2-ulp change of x(0))
# agrees when the engines differ by at most this many times that move.
SENSITIVITY_FACTOR = 10.0


NUDGES = ((2, np.inf), (0, -np.inf))   # (state index, direction) of each nudge


def nudged(x0, n, which=0):
    """x(0) of n runs with one state moved by NUDGE_ULPS ulps (a rounding-sized change):
    nudge 0 raises theta(0), nudge 1 lowers q(0) (NUDGES)."""
    j, direction = NUDGES[which]
    x = np.array(np.broadcast_to(np.asarray(x0, dtype=float), (n, 6)))
    for _ in range(NUDGE_ULPS):
        x[:, j] = np.nextafter(x[:, j], direction)
    return x


def _state_diff(a, b, names=STATE_LABELS):
    """Per run the largest |a - b| of the states `names` up to the first violation of
    either."""
    clean = (a.trace['violations_total'] == 0.0) & (b.trace['violations_total'] == 0.0)
    worst = np.zeros(a.n)
    for name in names:
        d = np.abs(a.trace[name] - b.trace[name])
        d[~clean | ~np.isfinite(d)] = 0.0
        worst = np.maximum(worst, d.max(axis=0, initial=0.0))
    return worst


def _same_verdict(a, b, i, tau_tol):
    va, vb = verdict(a, i), verdict(b, i)
    same = va[0] == vb[0] and va[1] == vb[1] and va[3] == vb[3]
    if same and va[1] is not None:
        same = abs(va[2] - vb[2]) <= tau_tol
    return same and bool(a.diverged[i]) == bool(b.diverged[i])


def verdict(res, i):
    """(held, first loop, first violation [s], stopped) of run i; the first violation is
    the time of the first step whose violations_total leaves 0 when traced, else the run's
    first recorded violation time (both since the run's start)."""
    loop, tau = res.first(i)
    total = res.trace.get('violations_total') if res.trace else None
    if total is not None and loop is not None:
        hit = np.flatnonzero(total[:, i] > 0.0)
        tau = float(res.trace_t[hit[0]]) if len(hit) else tau
    return bool(res.ok[i]), loop, tau, not math.isnan(res.stopped_at[i])


def compare(a, b, c=None, tau_tol=None, tol=STATE_TOL):
    """Agreement of two BatchResults of the same runs (traced with AGREEMENT_TRACE).

    Parameters
    ----------
    a, b : BatchResult
        The numpy and the kernel engine.
    c : BatchResult or list of them, optional
        The kernel from `nudged` x(0) (each nudge of NUDGES; None: no run is sensitive or
        chaotic).
    tau_tol : float, optional
        Largest difference of first-violation times counted as the same [s] (default: half
        a period).
    tol : float
        State tolerance [rad, rad/s].

    Returns
    -------
    dict
        n, held (runs held in a), sensitive and chaotic_break (run indices, module
        docstring), max_state_diff [rad, rad/s] over every state of the runs not sensitive
        up to their first violation, max_state_diff_sensitive (of the sensitive ones),
        max_position_diff [rad] (all runs), state_differs (runs beyond their bound),
        verdict_differs (the runs not chaotic_break whose verdict differs), counts_differ
        (runs whose violation counts differ).
    """
    tau_tol = 0.5 / a.rate_hz if tau_tol is None else tau_tol
    nudges = [] if c is None else (list(c) if isinstance(c, (list, tuple)) else [c])
    move = np.zeros(a.n)
    breaks = np.zeros(a.n, dtype=bool)
    for d in nudges:
        move = np.maximum(move, _state_diff(b, d))
        breaks |= np.array([not _same_verdict(b, d, i, tau_tol) for i in range(a.n)],
                           dtype=bool)
    sensitive = move > tol
    diff = _state_diff(a, b)
    pos = _state_diff(a, b, POSITIONS)
    bound = np.maximum(tol, SENSITIVITY_FACTOR * move)
    return {'n': a.n, 'held': int(np.sum(a.ok)),
            'sensitive': np.flatnonzero(sensitive).tolist(),
            'chaotic_break': np.flatnonzero(breaks).tolist(),
            'max_state_diff': float(diff[~sensitive].max(initial=0.0)),
            'max_state_diff_sensitive': float(diff[sensitive].max(initial=0.0)),
            'max_position_diff': float(pos.max(initial=0.0)),
            'state_differs': np.flatnonzero(diff > bound).tolist(),
            'verdict_differs': [i for i in range(a.n) if not breaks[i]
                                and not _same_verdict(a, b, i, tau_tol)],
            'counts_differ': [i for i in range(a.n)
                              if any(a.violations[k][i] != b.violations[k][i]
                                     for k in PPC_LOOPS)]}
