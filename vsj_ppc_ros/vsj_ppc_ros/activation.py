"""Activation of the law: the initial funnels rho_i(t0), the integral part theta_i(t0) of
theta_r, and the report of what was chosen.

The rules (funnel_init 'neutral' | 'widen' | 'strict'; theta_r_integral_init 'zero' |
'bumpless') and their equations are in the module docstring of vsj_ppc_ros.law.
"""
from dataclasses import dataclass

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS as LOOPS
from vsj_msgs_py.contract import PPC_OUTPUT_LOOPS as OUTPUT_LOOPS
from vsj_msgs_py.numeric import fmt_value
from vsj_ppc_ros.equations import CHAINS, SIGNAL_THETA_R, ArrayLawOps, band, cascade


THETA = LOOPS.index('theta')


class FunnelInitError(ValueError):
    """Activation refused; the message names the loop(s) and the numbers, `.loops` lists them."""

    def __init__(self, message, loops=()):
        super().__init__(message)
        self.loops = tuple(loops)


@dataclass(frozen=True)
class LoopInit:
    """Initial funnel of one loop (floats for one joint, (N,) arrays for N systems)."""

    e0: object          # e_i(t0) [rad or rad/s]
    branch: object      # +1: e_i(t0) >= 0, band (-M, 1); -1: e_i(t0) < 0, band (-1, M)
    rho_0: object       # configured rho_i(0)
    rho_0_used: object  # rho_i(0) of this activation (> rho_0 where widened)
    ratio0: object      # e_i(t0) / rho_0 with the configured rho_0
    widened: object     # bool: rho_0 raised to |e_i(t0)| / (1 - widen_margin)
    how: object = 'configured'   # 'neutral' | 'widened' | 'configured' | 'kept' (a re-arm
    #                              of on_violation 'recover' kept the funnel; str or (N,))
    M: object = None             # overshoot bound of the loop, for the report's reasons
    rho_inf: object = None

    @property
    def neutral(self):
        """bool (or (N,) bool): rho_i(t0) placed e_i(t0) at the band's neutral point."""
        how = np.asarray(self.how)
        return bool(how == 'neutral') if how.ndim == 0 else how == 'neutral'


OUTPUT_REPLACED = ('WARNING: this output funnel is the specification, and its rho_0 was '
                   'replaced (funnel_init_outputs: neutral)')


def _reason(li, mode, name=None):
    """Why loop `li` (one system) started where it did: the rule of the module docstring."""
    if li.how == 'neutral':
        return (f'neutral: rho_0 {li.rho_0:.6g} -> {li.rho_0_used:.6g} = 2|e|/(1 - M), '
                f'e/rho = {li.e0 / li.rho_0_used:.6g}, eps = 0'
                + (f'; {OUTPUT_REPLACED}' if name in OUTPUT_LOOPS else ''))
    if li.how == 'kept':
        return (f'kept: the funnel as it was (rho = {li.rho_0_used:.6g} now, e/rho = '
                f'{li.e0 / li.rho_0_used:.6g}; on_violation recover)')
    if li.how == 'widened':
        what = (f'widened: rho_0 {li.rho_0:.6g} -> {li.rho_0_used:.6g} = |e|/(1 - widen_margin)'
                f' (e/rho_0 = {li.ratio0:.6g} is outside the band)')
    else:
        what = f'configured rho_0 {li.rho_0:.6g}, e/rho_0 = {li.ratio0:.6g}'
    if mode != 'neutral' or li.M is None:
        return what
    if li.M == 1.0:
        why = 'neutral point is e = 0 (M = 1)' if li.e0 != 0.0 else 'at the neutral point'
    elif name in OUTPUT_LOOPS:
        why = ('an output funnel is the specification: kept as configured '
               '(funnel_init_outputs: configured)')
    elif li.e0 == 0.0:
        why = 'e = 0 is not neutral for M < 1 and no rho moves it'
    else:
        why = (f'neutral rho = 2|e|/(1 - M) = {2 * abs(li.e0) / (1 - li.M):.6g} <= rho_inf '
               f'= {li.rho_inf:.6g}')
    return f'{what}; {why}'


@dataclass(frozen=True)
class ActivationReport:
    """What an activation did: t0 [s], per loop LoopInit, the funnel rule (`mode`) and for a
    batch re-arm the mask of the systems that took it (`applied`)."""

    t0: object
    loops: dict
    cause: str = 'activate'     # 'activate' or 'rearm'
    applied: object = True
    mode: str = 'neutral'
    theta_i: object = None      # theta_i(t0) [rad] with the integral extension, else None

    @property
    def widened(self):
        """Names of the loops whose rho(0) was raised (in at least one applied system)."""
        return tuple(name for name, li in self.loops.items()
                     if np.any(np.asarray(li.widened) & np.asarray(self.applied)))

    @property
    def neutral(self):
        """Names of the loops started at their neutral point (in at least one applied system)."""
        return tuple(name for name, li in self.loops.items()
                     if np.any(np.asarray(li.neutral) & np.asarray(self.applied)))

    @property
    def outputs_replaced(self):
        """Output loops whose configured funnel was replaced (funnel_init_outputs neutral)."""
        return tuple(name for name in self.neutral if name in OUTPUT_LOOPS)

    def __str__(self):
        lines = [f'PPC {self.cause} at t0 = {fmt_value(self.t0)} s (funnel_init {self.mode})']
        for name, li in self.loops.items():
            if np.ndim(li.e0) == 0:
                what = _reason(li, self.mode, name)
            else:
                counts = {h: int(np.sum(np.asarray(li.how) == h))
                          for h in ('neutral', 'widened', 'configured', 'kept')}
                what = ', '.join(f'{h} in {c}' for h, c in counts.items() if c) + (
                    f'; rho_0 used {fmt_value(li.rho_0_used)}')
                if counts['neutral'] and name in OUTPUT_LOOPS:
                    what += f'; {OUTPUT_REPLACED}'

            lines.append(f'  {name}: e(t0) = {fmt_value(li.e0)}, {what}')
        if self.theta_i is not None:
            lines.append(f'  theta_i(t0) = {fmt_value(self.theta_i)} rad (integral part of '
                         f'theta_r)')
        return '\n'.join(lines)


def bumpless_theta_i(theta, s_vq, M, rho_0, limit):
    """theta_i(t0) of theta_r_integral_init 'bumpless' (law module docstring, Integral
    extension): the theta loop starts at the neutral point of its configured funnel,

        theta_i(t0) = clip(theta(t0) - s_vq(t0) - x_n rho_0, +-limit),
        x_n = branch (1 - M)/2,  branch = +1 if theta(t0) - s_vq(t0) >= 0 else -1,

    theta [rad], s_vq [rad] the v_q loop's signal at t0 (eq 17's right side), M, rho_0 [rad]
    of the theta loop, limit [rad] = theta_r_integral_limit (floats or (N,) arrays). The
    resulting error theta - s_vq - theta_i has the sign `branch` whether or not the clip
    acts, so x_n is the neutral point of the band that error selects."""
    d = theta - s_vq
    x_n = np.where(d >= 0.0, 1.0, -1.0) * (1.0 - M) / 2.0
    return np.clip(d - x_n * rho_0, -limit, limit)



def initial_funnels(fields, X, R, t, mode, violation_margin, vectorized, theta_i=None,
                    outputs_neutral=False, bumpless=None, keep=None):
    """Initial funnels for states X (N, 6), references R (N, 2) at time t, in cascade order.

    fields: per loop {field: (N,) array} of LoopParams; mode: 'neutral' | 'widen' | 'strict'
    (the rule of the law's module docstring); vectorized: report (N,) arrays, else floats;
    theta_i: (N,) integral part of theta_r (0 at a 'zero' activation, kept through a
    re-arm; None: eq 17 without the integral extension); outputs_neutral: 'neutral' may
    re-centre the output loops too (funnel_init_outputs); bumpless: None, or (mask (N,)
    bool, limit (N,) [rad]): where mask, theta_i is replaced by `bumpless_theta_i` of the
    v_q loop's signal s_vq(t0) (computed by this activation's cascade: it does not depend
    on theta_i), and the funnels are then chosen with it. The theta_i used is the report's
    `theta_i` ((N,) or a float; None without the integral). keep: None, or {loop index:
    (mask (N,) bool, consts of that loop)}: where mask, the loop keeps those constants (the
    funnel it had, at the re-arm's time: on_violation 'recover' keeps the output funnels
    that hold), and the cascade's later loops are chosen from its signal with them.
    Returns
    (consts per loop of (N,) arrays, report, zero_bad (N,) bool, failure messages). Nothing is raised here,
    so that a batch re-arm can skip the systems it cannot re-arm; a failure is the first
    loop of a chain that is refused (the loops after it in that chain are computed from a
    clamped signal, so they are not judged).
    """
    n = X.shape[0]
    m_v = violation_margin
    consts = [None] * 6
    inits = [None] * 6
    widen = mode != 'strict'

    def init(k, e0):
        p = fields[k]
        M = p['M']
        branch = np.where(e0 >= 0.0, 1.0, -1.0)
        lo, hi = band(M, branch)
        ratio0 = e0 / p['rho_0']
        zero_bad = (M == 0.0) & (e0 == 0.0)
        outside = ~((ratio0 > lo) & (ratio0 < hi)) & ~zero_bad
        grow = outside if widen else np.zeros(n, dtype=bool)
        rho_0 = np.where(grow, np.abs(e0) / (1.0 - p['widen_margin']), p['rho_0'])
        neutral = np.zeros(n, dtype=bool)
        if mode == 'neutral' and (outputs_neutral or LOOPS[k] not in OUTPUT_LOOPS):
            with np.errstate(divide='ignore', invalid='ignore'):
                rho_n = 2.0 * np.abs(e0) / (1.0 - M)        # e0 / x_n, x_n = branch (1-M)/2
            neutral = (M < 1.0) & (e0 != 0.0) & (rho_n > p['rho_inf'])
            rho_0 = np.where(neutral, rho_n, rho_0)
            grow = grow & ~neutral
        guard = m_v * (hi - lo)
        consts[k] = (rho_0 - p['rho_inf'], p['rho_inf'], p['l'], p['a'], p['kappa'],
                     lo, hi, lo + guard, hi - guard, p['a'] * (hi - lo))
        how = np.where(neutral, 'neutral', np.where(grow, 'widened', 'configured'))
        if keep is not None and k in keep:
            mask, kept = keep[k]
            consts[k] = tuple(np.where(mask, a, b) for a, b in zip(kept, consts[k]))
            lo, hi = consts[k][5], consts[k][6]
            branch = np.where(mask, np.where(kept[6] == 1.0, 1.0, -1.0), branch)
            rho_0 = np.where(mask, kept[0] + kept[1], rho_0)
            grow = grow & ~mask
            outside = outside & ~mask
            how = np.where(mask, 'kept', how)
        inits[k] = (e0, branch, p['rho_0'], rho_0, ratio0, grow, how, M, p['rho_inf'],
                    lo, hi, zero_bad, outside)
        return consts[k]

    if bumpless is not None:
        mask, limit = bumpless
        _, signals, _ = cascade(X.T, R.T, np.zeros(n), None, ArrayLawOps, init, np.zeros(n))
        p = fields[THETA]                       # loop k regulates state component k
        theta_i = np.where(mask, bumpless_theta_i(X[:, THETA], signals[SIGNAL_THETA_R],
                                                  p['M'], p['rho_0'], limit), 0.0)
    cascade(X.T, R.T, np.zeros(n), None, ArrayLawOps, init, theta_i)
    failures = []
    for chain in CHAINS:
        for k in chain:
            e0, _, rho_0, _, ratio0, _, _, _, _, lo, hi, zero_bad, outside = inits[k]
            refused = zero_bad | outside if not widen else zero_bad
            if not refused.any():
                continue
            idx = np.flatnonzero(refused)
            i = idx[0]
            where = f' (systems {idx[:5].tolist()})' if vectorized else ''
            if zero_bad[i]:
                failures.append((LOOPS[k], f'loop {LOOPS[k]}: M = 0 and e(t0) = 0{where}: '
                                 f'T of eq (5) is infinite there (Section II requires '
                                 f'M != 0 when e(0) = 0)'))
            else:
                failures.append((LOOPS[k], (
                    f'loop {LOOPS[k]}: e(t0) = {e0[i]:.6g} is not strictly inside its '
                    f'funnel{where}: e/rho_0 = {ratio0[i]:.6g} with rho_0 = '
                    f'{rho_0[i]:.6g}, allowed ({lo[i]:.6g}, {hi[i]:.6g}); use '
                    f"funnel_init='neutral' or 'widen', or a larger rho_0")))
            break
    report = ActivationReport(t0=t, loops={
        LOOPS[k]: LoopInit(*(v if vectorized else v[0].item() for v in inits[k][:9])) for k in range(6)},
        mode=mode, theta_i=(None if theta_i is None else
                            np.asarray(theta_i, dtype=float) if vectorized
                            else float(np.reshape(theta_i, -1)[0])))
    zero_bad_any = np.any([inits[k][11] for k in range(6)], axis=0)
    return consts, report, zero_bad_any, failures
