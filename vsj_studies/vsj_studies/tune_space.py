"""The search space of `vsj-tune`: per loop the quantities searched, their boxes scaled to the
control rate, the map between a point z in [0, 1]^D and PPCParams, and a loop-shaping start.
See the module docstring of vsj_studies.tune.
"""
import math

import numpy as np

from vsj_msgs_py.contract import PPC_LOOPS, VOLTAGE_LIMIT
from vsj_msgs_py.contract import PPC_OUTPUT_LOOPS as OUTPUT_LOOPS
from vsj_msgs_py.contract import stiffness as _stiffness
from vsj_ppc_ros.law import PAPER_LOOPS, LoopParams, PPCParams
from vsj_ppc_ros.schema import GAIN_FIELDS
from vsj_sim_ros import model
from vsj_sim_ros.model import PAPER_INITIAL_STATE


# Policies of the law a candidate inherits from the start file (the tuner's --velocity-filter,
# --filter-hz, --theta-r-integral override them); the integral's theta_r_integral_init too.
SENSING_POLICIES = ('velocity_filter', 'velocity_filter_hz', 'theta_r_integral',
                    'theta_r_integral_limit', 'theta_r_integral_init')
# The integral extension's k_I [1/s] when searched (Space(search_integral=True)); it belongs
# to the link chain (the dimension is listed under v_q, whose signal it integrates).
INTEGRAL_BOUNDS = ('v_q', 'k_I', 0.1, 300.0)
INTERMEDIATE = ('v_q', 'theta', 'v_theta', 'v_k')
# (loop, quantity, lo, hi): quantities kappa, a, rho_inf, ratio = rho_0/rho_inf, l, M.
def space_bounds(rate_hz, plant=None):
    """Search box per (loop, quantity), scaled to the control rate.

    Each loop is searched through its small-signal gain K and the slope g of its
    transformation at the centre of its funnel, at rho_inf (a bijection with kappa, a):
    near the centre the loop outputs -K e with K = kappa (1 + g^2), g = dT/de =
    4 a / ((1 + M) rho_inf) (2a/rho for M = 1, 4a/rho for M = 0). The boxes encode what a
    discrete loop at this rate can do at all:
      * motor velocity loops (v_theta, v_k): first order J w' = -B w + k u under
        zero-order hold has the pole p = alpha - (k K / B)(1 - alpha), alpha = exp(-B dt/J),
        stable for K < K_stab = B (1 + alpha) / (k (1 - alpha)) (nominal plant): the box
        stops there (the search may still find designs that live off saturation);
      * position loops (theta, theta_k): K <= 2 rate [1/s];
      * q: K <= 2 rate; v_q: K <= 3 rad/(rad/s).
    Funnel sizes: rho_inf and rho_0/rho_inf, decay l, of the intermediate loops.
    """
    p = model.TABLE_I if plant is None else plant
    dt = 1.0 / rate_hz

    def k_stab(J, B, k):
        alpha = math.exp(-B * dt / J)
        return B * (1.0 + alpha) / (k * (1.0 - alpha))

    kv = k_stab(p.J_theta, p.B_theta, p.k_theta)
    kk = k_stab(p.J_k, p.B_k, p.k_k)
    return (
        ('q', 'K', 2.0, 2.0 * rate_hz), ('q', 'g', 0.05, 50.0),
        ('theta_k', 'K', 1.0, 2.0 * rate_hz), ('theta_k', 'g', 0.05, 50.0),
        ('v_q', 'K', 0.003, 3.0), ('v_q', 'g', 0.05, 50.0), ('v_q', 'rho_inf', 0.5, 40.0),
        ('v_q', 'ratio', 1.02, 4.0), ('v_q', 'l', 0.5, 40.0),
        ('theta', 'K', 1.0, 2.0 * rate_hz), ('theta', 'g', 0.05, 50.0),
        ('theta', 'rho_inf', 0.5, 5.0), ('theta', 'ratio', 1.02, 3.0), ('theta', 'l', 0.5, 40.0),
        ('v_theta', 'K', kv / 100.0, kv), ('v_theta', 'g', 0.05, 50.0),
        ('v_theta', 'rho_inf', 1.0, 40.0), ('v_theta', 'ratio', 1.02, 4.0),
        ('v_theta', 'l', 0.5, 40.0),
        ('v_k', 'K', kk / 100.0, kk), ('v_k', 'g', 0.05, 50.0), ('v_k', 'rho_inf', 1.0, 40.0),
        ('v_k', 'ratio', 1.02, 4.0), ('v_k', 'l', 0.5, 40.0),
    )


def _centre_slope(a, M, rho):
    return 4.0 * a / ((1.0 + M) * rho)


class Space:
    """Maps a vector z in [0, 1]^D (log-uniform per quantity, linear for M) to PPCParams.

    Quantities per loop (see `space_bounds`): K (small-signal gain), g (centre slope of T at
    rho_inf), rho_inf, ratio = rho_0/rho_inf, l, and optionally M; kappa = K / (1 + g^2),
    a = g (1 + M) rho_inf / 4. Values outside the box (e.g. the paper's gains, whose inner
    loops are unstable at 1 kHz) are clipped by `encode`.

    widen_margin: {loop: widen_margin [-]} carried unchanged into every candidate (not
    searched; loops not named keep the law's default). policies: PPCParams policies carried
    into every candidate (e.g. velocity_filter, theta_r_integral); the others are the law's
    defaults (funnel_init, ...). search_integral: k_I of the integral extension
    (theta_r_integral) is searched too (INTEGRAL_BOUNDS, log-uniform), from
    policies['theta_r_integral'].
    """

    def __init__(self, search_m=(), base=None, rate_hz=1000.0, widen_margin=None,
                 policies=None, search_integral=False):
        self.base = {k: list(v) for k, v in (base or PAPER_LOOPS).items()}
        self.widen_margin = dict(widen_margin or {})
        self.policies = dict(policies or {})
        self.rate_hz = float(rate_hz)
        self.dims = list(space_bounds(rate_hz))
        if search_integral:
            self.dims.append(INTEGRAL_BOUNDS)
        for loop in search_m:
            if loop in OUTPUT_LOOPS:
                raise ValueError(f'M of the output loop {loop} is the specification')
            self.dims.append((loop, 'M', 0.0, 1.0))

    @property
    def n(self):
        return len(self.dims)

    def decode(self, z):
        """z (D,) or (D, P) -> {loop: {field: value or (P,)}}."""
        z = np.asarray(z, dtype=float)
        out = {loop: dict(zip(('rho_0', 'rho_inf', 'l', 'M', 'a', 'kappa'), self.base[loop]))
               for loop in PPC_LOOPS}
        ratio, gain, slope = {}, {}, {}
        for (loop, q, lo, hi), zi in zip(self.dims, z):
            if q == 'M':
                v = lo + (hi - lo) * zi
            else:
                v = np.exp(np.log(lo) + (np.log(hi) - np.log(lo)) * zi)
            {'ratio': ratio, 'K': gain, 'g': slope}.get(q, out[loop])[
                q if q not in ('ratio', 'K', 'g') else loop] = v     # k_I: out['v_q']['k_I']
        for loop, r in ratio.items():
            out[loop]['rho_0'] = out[loop]['rho_inf'] * r
        for loop in gain:
            g = slope[loop]
            out[loop]['kappa'] = gain[loop] / (1.0 + g * g)
            out[loop]['a'] = g * (1.0 + out[loop]['M']) * out[loop]['rho_inf'] / 4.0
        return out

    def encode(self, loops):
        """{loop: (rho_0, rho_inf, l, M, a, kappa)} -> z (D,) clipped into [0, 1]."""
        z = []
        for loop, q, lo, hi in self.dims:
            rho_0, rho_inf, l, M, a, kappa = loops[loop]
            g = _centre_slope(a, M, rho_inf)
            v = {'K': kappa * (1.0 + g * g), 'g': g, 'rho_inf': rho_inf,
                 'ratio': rho_0 / rho_inf, 'l': l, 'M': M,
                 'k_I': max(float(self.policies.get('theta_r_integral', 0.0)), lo)}[q]
            if q == 'M':
                z.append((v - lo) / (hi - lo))
            else:
                z.append((np.log(v) - np.log(lo)) / (np.log(hi) - np.log(lo)))
        return np.clip(np.array(z), 0.0, 1.0)

    def params(self, z, voltage_limit=VOLTAGE_LIMIT):
        d = self.decode(z)
        loops = {loop: LoopParams(**{f: d[loop][f] for f in ('rho_0', 'rho_inf', 'l', 'M',
                                                             'a', 'kappa')},
                                  **({'widen_margin': self.widen_margin[loop]}
                                     if loop in self.widen_margin else {}))
                 for loop in PPC_LOOPS}
        policies = dict(self.policies)
        if 'k_I' in d['v_q']:
            policies['theta_r_integral'] = d['v_q']['k_I']
        return PPCParams(loops, voltage_limit=voltage_limit, **policies)


def bandwidth_start(rate_hz, plant=None):
    """A starting point from discrete-time loop shaping at the nominal plant (the search
    refines it; the controller itself never sees the model).

    Near e = 0 a loop's output is -K e with K = kappa (1 + g^2), g = dT/de = 2a/rho (M = 1)
    or 4a/rho (M = 0, at the band centre). The motor velocity loops are first order,
    J w' = -B w + k u, so under zero-order hold at dt the closed-loop pole is
    p = alpha - (k K / B)(1 - alpha), alpha = exp(-B dt / J): K is chosen for p = 0.2
    (fast, not oscillating). The position loops (theta, theta_k) get a sixth of that
    bandwidth, -ln(0.2)/dt / 6. The theta funnel is centred on the motor angle that holds
    the link at q = 1 (rho_theta,inf = 2 theta*, so that theta_r ~ 0 there; theta has
    M = 0). The v_theta funnel is widened to +-15 rad/s (the motor cannot exceed ~4.4 rad/s
    at 24 V, and a funnel narrower than the commands it must follow is violated by
    saturation, not by the law). The link loops keep the paper's q gains and a weaker v_q.
    """
    p = model.TABLE_I if plant is None else plant
    dt = 1.0 / rate_hz
    pole = 0.2

    def vel_gain(J, B, k):
        alpha = math.exp(-B * dt / J)
        return max(B * (alpha - pole) / (k * (1.0 - alpha)), 0.3)

    omega = -math.log(pole) / dt / 6.0
    k1 = vel_gain(p.J_theta, p.B_theta, p.k_theta)
    kk = vel_gain(p.J_k, p.B_k, p.k_k)
    q0, theta_k0 = PAPER_INITIAL_STATE[0], PAPER_INITIAL_STATE[4]          # x(0) [rad]
    theta_star = q0 + p.g_l * math.sin(q0) / _stiffness(theta_k0, p.K_E, p.Delta, p.n)
    paper = {k: dict(zip(GAIN_FIELDS, v)) for k, v in PAPER_LOOPS.items()}   # Table II

    def start(loop, **changed):
        """The paper's (rho_0, rho_inf, l, M, a, kappa) of `loop` with some changed."""
        return tuple({**paper[loop], **changed}[f] for f in GAIN_FIELDS)

    rho_vt, a_vt = 15.0, paper['v_theta']['a']
    rho_vk, a_vk = 12.0, paper['v_k']['a']
    rho_th, a_th = 2.0 * theta_star, paper['theta']['a']
    a_tk, rho_tk = 0.02, paper['theta_k']['rho_inf']
    return {
        'q': start('q'),
        'v_q': start('v_q', kappa=0.1),
        'theta': start('theta', rho_0=1.12 * rho_th, rho_inf=rho_th,
                       kappa=omega / (1.0 + (4 * a_th / rho_th) ** 2)),
        'v_theta': start('v_theta', rho_0=20.0, rho_inf=rho_vt,
                         kappa=k1 / (1.0 + (2 * a_vt / rho_vt) ** 2)),
        'theta_k': start('theta_k', a=a_tk, kappa=omega / (1.0 + (2 * a_tk / rho_tk) ** 2)),
        'v_k': start('v_k', rho_inf=rho_vk, kappa=kk / (1.0 + (2 * a_vk / rho_vk) ** 2)),
    }
