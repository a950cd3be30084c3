"""exp, log and sin over arrays in branch-free float64 arithmetic, so that the compiler
vectorizes them across the runs of `kernel_lanes` (libm's are calls, one value at a time).

The algorithms are fdlibm's (argument reduction by a power of two or a multiple of pi/2 in
two or three parts, then a polynomial): results within 1 ulp of the correctly rounded value
on the arguments the closed loop produces (exp of [-708, 709], log of positive normal
numbers, sin of |x| < 1e5), checked against libm in tests/test_kernel.py.

Each function works in place on the first `m` entries of float64 arrays; the int64 views
needed to read and build exponents are passed in (`scratch.view(np.int64)`).
"""
import math

import numpy as np
from numba import njit

_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_LOG2E = 1.44269504088896338700e+00
_SQRT2 = 1.41421356237309514547e+00
# log polynomial (fdlibm e_log.c)
_LG1, _LG2, _LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
_LG4, _LG5, _LG6 = 2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
# sin/cos kernels (fdlibm k_sin.c, k_cos.c) and the reduction by pi/2 (e_rem_pio2.c)
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1, _PIO2_1T = 1.57079632673412561417e+00, 6.07710050650619224932e-11
_PIO2_2, _PIO2_2T = 6.07710050630396597660e-11, 2.02226624879595063154e-21
_PIO2_3, _PIO2_3T = 2.02226624871116645580e-21, 8.47842766036889956997e-32
(_F2, _F3, _F4, _F5, _F6, _F7, _F8, _F9, _F10, _F11, _F12, _F13) = (
    1.0 / math.factorial(i) for i in range(2, 14))               # 1/i! of the exp polynomial


@njit(cache=True, error_model='numpy')
def vexp(x, s, si, m):
    """x[:m] <- exp(x[:m]) (arguments clamped into [-708, 709]); s: scratch, si: s viewed
    as int64. exp(v) = 2^k exp(r), v = k ln 2 + r, |r| <= ln 2 / 2, exp(r) by its Taylor
    polynomial of degree 13 (remainder < 1e-17 relative)."""
    for b in range(m):
        v = x[b]
        v = -708.0 if v < -708.0 else (709.0 if v > 709.0 else v)
        k = np.floor(v * _LOG2E + 0.5)
        r = (v - k * _LN2_HI) - k * _LN2_LO
        p = _F13
        p = p * r + _F12
        p = p * r + _F11
        p = p * r + _F10
        p = p * r + _F9
        p = p * r + _F8
        p = p * r + _F7
        p = p * r + _F6
        p = p * r + _F5
        p = p * r + _F4
        p = p * r + _F3
        p = p * r + _F2
        p = p * r + 1.0
        x[b] = p * r + 1.0
        si[b] = (np.int64(k) + 1023) << 52                 # the bits of 2^k
    for b in range(m):
        x[b] = x[b] * s[b]


@njit(cache=True, error_model='numpy')
def vlog(x, xi, e, m):
    """x[:m] <- log(x[:m]) for positive normal numbers; xi: x viewed as int64, e: scratch."""
    for b in range(m):
        bits = xi[b]
        e[b] = float((bits >> 52) - 1023)
        xi[b] = (bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000    # mantissa in [1, 2)
    for b in range(m):
        x[b] = _log_reduced(x[b], e[b])


@njit(cache=True, inline='always', error_model='numpy')
def _log_reduced(mant, e):
    """log(mant 2^e) for mant in [1, 2) (fdlibm e_log.c)."""
    if mant > _SQRT2:
        mant = 0.5 * mant
        e = e + 1.0
    f = mant - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    R = t2 + t1
    hfsq = 0.5 * f * f
    return e * _LN2_HI - ((hfsq - (s * (hfsq + R) + e * _LN2_LO)) - f)


@njit(cache=True, inline='always', error_model='numpy')
def _sin_kernel(x, y):
    z = x * x
    v = z * x
    r = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    return x - ((z * (0.5 * y - v * r) - y) - v * _S1)


@njit(cache=True, inline='always', error_model='numpy')
def _cos_kernel(x, y):
    z = x * x
    r = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - x * y))


@njit(cache=True, inline='always', error_model='numpy')
def sin1(x):
    """sin(x) for |x| < 1e5: x - n pi/2 in three parts (e_rem_pio2.c), then the kernels."""
    fn = np.floor(x * _INVPIO2 + 0.5)
    r = x - fn * _PIO2_1
    t = r
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    t = r
    w = fn * _PIO2_3
    r = t - w
    w = fn * _PIO2_3T - ((t - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    n = fn - 4.0 * np.floor(0.25 * fn)          # fn mod 4, in float arithmetic
    s = _sin_kernel(y0, y1)
    c = _cos_kernel(y0, y1)
    v = c if (n == 1.0 or n == 3.0) else s
    return -v if n >= 2.0 else v
