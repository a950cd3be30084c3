"""The equations of the law, written once on components: eqs (2), (5), (13)-(20).

Evaluated with scalar (`math`) or array (`numpy`) operations: `ScalarLawOps` is the float
fast path for one joint, `ArrayLawOps` the vectorized path for N joints; both run the same
code. The cascade is documented in vsj_ppc_ros.law; `pack_signals` orders one step's values
as the /vsj/ppc/signals layout of vsj_msgs_py.contract.PPC_SIGNAL_LABELS.
"""
import operator
from collections import namedtuple

import numpy as np

from vsj_msgs_py.contract import PPC_LOOP_QUANTITIES, PPC_LOOPS, PPC_SIGNAL_LABELS
from vsj_msgs_py.numeric import ArrayOps, ScalarOps

# Index of the reference component that is the setpoint of loop k; the other loops track
# the output of loop k - 1.
_REFERENCE_OF_LOOP = {0: 0, 4: 1}
CHAINS = ((0, 1, 2, 3), (4, 5))    # link chain -> u_m, stiffness chain -> u_k
# The signal loop k outputs (Fig. 4), named as in PPC_SIGNAL_LABELS; the voltages are the
# unsaturated demands (eqs 15, 19).
CASCADE_SIGNALS = ('v_q', 'theta_r', 'v_theta', 'u_m_demand', 'v_theta_k', 'u_k_demand')
# Where theta_r (eq 17) and the voltage demands (eqs 15, 19) stand among the loop signals.
SIGNAL_THETA_R, SIGNAL_U_M, SIGNAL_U_K = (CASCADE_SIGNALS.index(name) for name in
                                          ('theta_r', 'u_m_demand', 'u_k_demand'))


class ScalarLawOps(ScalarOps):
    @staticmethod
    def outside(v, lo, hi):
        return v <= lo or v >= hi


class ArrayLawOps(ArrayOps):
    @staticmethod
    def outside(v, lo, hi):
        return (v <= lo) | (v >= hi)


def _rho(tau, d, rho_inf, l, ops):
    """Performance function (2) with d = rho_0 - rho_inf, at tau = t - t0 >= 0 [s]."""
    return d * ops.exp(-l * tau) + rho_inf


def _transform(x, a, lo, hi, ops):
    """T(x) = a ln((x - lo)/(hi - x)), eq (5) for both signs of e(t0)."""
    return a * ops.log((x - lo) / (hi - x))


def _transform_dx(x, aw, lo, hi):
    """dT/dx = a (hi - lo) / ((x - lo)(hi - x)), with aw = a (hi - lo)."""
    return aw / ((x - lo) * (hi - x))


def _loop(e, tau, c, ops):
    """One loop: (2), (13), (14) and its control signal (15)-(20).

    c = (d, rho_inf, l, a, kappa, lo, hi, lo_guard, hi_guard, aw) of this activation.
    Returns (signal, rho, ratio, eps, violated): ratio = e/rho unclamped, eps evaluated on
    the ratio clamped into [lo_guard, hi_guard] (finite for any finite e).
    """
    d, rho_inf, l, a, kappa, lo, hi, lo_guard, hi_guard, aw = c
    rho = _rho(tau, d, rho_inf, l, ops)
    ratio = e / rho
    x = ops.clip(ratio, lo_guard, hi_guard)
    eps = _transform(x, a, lo, hi, ops)                          # (13)
    vt = _transform_dx(x, aw, lo, hi) / rho                      # (14)
    signal = -kappa * (vt + 1.0 / vt) * eps                      # (15)-(20)
    return signal, rho, ratio, eps, ops.outside(ratio, lo, hi)


def cascade(x, r, tau, consts, ops, init=None, theta_i=None):
    """The six loops in cascade order (Fig. 4) for state x (6 components), reference r (2).

    Loop k regulates x[k]; its setpoint is r[_REFERENCE_OF_LOOP[k]] or the signal of loop
    k - 1. `init(k, e_k)`, if given, returns the constants of loop k from its error (used
    at activation); otherwise consts[k] is used. `theta_i` [rad], if given, is added to
    theta_r (the integral extension, law module docstring; None: eq (17) as published).
    Returns ([e, rho, ratio, eps] * 6 as one list, the 6 loop signals (CASCADE_SIGNALS),
    6 violated flags).
    """
    quantities = []
    signals = []
    violated = []
    signal = None
    for k in range(6):
        ref = _REFERENCE_OF_LOOP.get(k)
        e = x[k] - (signal if ref is None else r[ref])
        c = consts[k] if init is None else init(k, e)
        signal, rho, ratio, eps, bad = _loop(e, tau, c, ops)
        if k == SIGNAL_THETA_R and theta_i is not None:
            signal = signal + theta_i
        quantities += (e, rho, ratio, eps)
        signals.append(signal)
        violated.append(bad)
    return quantities, signals, violated


Snapshot = namedtuple('Snapshot', PPC_SIGNAL_LABELS)
Snapshot.__doc__ = """One step of the law, field by field in the order of
vsj_msgs_py.contract.PPC_SIGNAL_LABELS (the /vsj/ppc/signals layout): t [s], per loop
e_i, rho_i, ratio_i = e_i/rho_i, eps_i, the intermediate signals v_q, theta_r, v_theta,
v_theta_k, the applied u_m, u_k [V], the demands, the violated flags, the running count
and the reference (q_d, theta_k_d) [rad]."""


# What `pack_signals` receives, by label, and its permutation into PPC_SIGNAL_LABELS (an
# ImportError here if the contract names a value the law does not compute, or drops one).
_PACK_SOURCES = (('t',)
                 + tuple(f'{quantity}_{loop}' for loop in PPC_LOOPS
                         for quantity in PPC_LOOP_QUANTITIES)
                 + CASCADE_SIGNALS + ('u_m', 'u_k')
                 + tuple(f'violated_{loop}' for loop in PPC_LOOPS)
                 + ('violations_total', 'q_d', 'theta_k_d'))
if sorted(_PACK_SOURCES) != sorted(PPC_SIGNAL_LABELS):
    raise ImportError('vsj_ppc_ros.equations: the law computes '
                      f'{sorted(set(_PACK_SOURCES) - set(PPC_SIGNAL_LABELS))} beyond, and '
                      f'misses {sorted(set(PPC_SIGNAL_LABELS) - set(_PACK_SOURCES))} of, '
                      'the contract signal labels')
_TO_CONTRACT_ORDER = operator.itemgetter(*(_PACK_SOURCES.index(label)
                                           for label in PPC_SIGNAL_LABELS))


def pack_signals(tau, quantities, signals, u_m, u_k, violated, total, q_d, theta_kd):
    """One step's values as a list in the order of PPC_SIGNAL_LABELS.

    tau [s]; quantities: [e, rho, ratio, eps] per loop (`cascade`); signals: the loop
    outputs (CASCADE_SIGNALS); u_m, u_k: the applied voltages [V]; violated: 6 flags;
    total: the running violation count; q_d, theta_kd: the reference [rad].
    """
    return list(_TO_CONTRACT_ORDER([tau, *quantities, *signals, u_m, u_k, *violated, total,
                                    q_d, theta_kd]))


# --- public helpers on the formulas (floats or arrays) ------------------------------------------
def band(M, branch):
    """Band (lo, hi) of x = e/rho in (1), (4): (-M, 1) if branch > 0 (e(t0) >= 0), else (-1, M)."""
    M = np.asarray(M, dtype=float)
    pos = np.asarray(branch) > 0
    return np.where(pos, -M, -1.0), np.where(pos, 1.0, M)


def transform(x, a, M, branch):
    """T(x) of eq (5); branch = +1 for e(t0) >= 0, -1 for e(t0) < 0."""
    lo, hi = band(M, branch)
    return _transform(np.asarray(x, dtype=float), a, lo, hi, ArrayLawOps)


def transform_dx(x, a, M, branch):
    """dT/dx of eq (5) (varthetaT of (14) is this divided by rho)."""
    lo, hi = band(M, branch)
    return _transform_dx(np.asarray(x, dtype=float), a * (hi - lo), lo, hi)


def transform_inv(eps, a, M, branch):
    """T^-1(eps) = lo + (hi - lo) / (1 + exp(-eps/a)), eq (21); overflow-free logistic."""
    lo, hi = band(M, branch)
    z = np.asarray(eps, dtype=float) / a
    ez = np.exp(-np.abs(z))
    sigmoid = np.where(z >= 0.0, 1.0 / (1.0 + ez), ez / (1.0 + ez))
    return lo + (hi - lo) * sigmoid


def performance(tau, rho_0, rho_inf, l):
    """rho(tau) of eq (2) [unit of e]."""
    return _rho(np.asarray(tau, dtype=float), rho_0 - rho_inf, rho_inf, l, ArrayLawOps)


def performance_rate(tau, rho_0, rho_inf, l):
    """d rho / d tau = -l (rho_0 - rho_inf) exp(-l tau) [unit of e / s] (used in eq 44)."""
    return -l * (rho_0 - rho_inf) * np.exp(-l * np.asarray(tau, dtype=float))


