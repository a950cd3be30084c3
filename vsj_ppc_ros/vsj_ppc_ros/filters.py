"""Model-free velocity estimation for measured states (off by default). ROS-free.

The paper's law assumes the full state is measured (Section III). A real driver measures
positions with encoders and differentiates them; these filters are what a practitioner puts
between the measurement and the law. Each works on one joint (6 floats) or N joints ((N, 6)
arrays), on the sample times it is given (fake time), and keeps positions untouched.

    'none'            the measurement as it is (the paper);
    'lowpass'         first-order low-pass of the measured velocities:
                          v_k = v_{k-1} + alpha (w_k - v_{k-1}),  alpha = 1 - exp(-2 pi f_c h)
                      (h = t_k - t_{k-1}); its delay for slow signals is 1 / (2 pi f_c);
    'differentiator'  a filtered ("dirty") differentiator of the measured positions,
                      ignoring the measured velocities:
                          v_k = v_{k-1} + alpha ((p_k - p_{k-1}) / h - v_{k-1});
                      delay h / 2 + 1 / (2 pi f_c).

At the first sample after `reset` the estimate is the measured velocity.
"""
import math

import numpy as np

VELOCITY_FILTERS = ('none', 'lowpass', 'differentiator')
POSITIONS = (0, 2, 4)
VELOCITIES = (1, 3, 5)


def filter_delay_s(kind, cutoff_hz, dt):
    """Low-frequency delay [s] of a filter at sample period dt [s] (module docstring)."""
    if kind == 'none':
        return 0.0
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return tau + (0.5 * dt if kind == 'differentiator' else 0.0)


class VelocityFilter:
    """kind: one of VELOCITY_FILTERS; cutoff_hz [Hz] (> 0 unless kind is 'none')."""

    def __init__(self, kind='none', cutoff_hz=100.0):
        if kind not in VELOCITY_FILTERS:
            raise ValueError(f'velocity_filter = {kind!r}: one of {" | ".join(VELOCITY_FILTERS)}')
        if kind != 'none' and not cutoff_hz > 0.0:
            raise ValueError(f'velocity_filter_hz = {cutoff_hz!r}: must be > 0')
        self.kind = kind
        self.cutoff_hz = float(cutoff_hz)
        self.reset()

    def reset(self):
        self._t = None
        self._v = None          # velocity estimate
        self._p = None          # previous positions

    def __call__(self, x, t):
        """Filtered state for the measurement x ((6,) or (N, 6)) at sample time t [s]."""
        if self.kind == 'none':
            return x
        x = np.array(x, dtype=float)
        w = x[..., VELOCITIES]
        p = x[..., POSITIONS]
        if self._t is None or not t > self._t:
            v = w if self._v is None or self._t is None else self._v
        else:
            h = t - self._t
            alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * h)
            raw = w if self.kind == 'lowpass' else (p - self._p) / h
            v = self._v + alpha * (raw - self._v)
        self._t, self._v, self._p = t, v, p
        x[..., VELOCITIES] = v
        return x
