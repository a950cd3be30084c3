"""What the joint's driver measures and publishes: encoders, noise, velocities. ROS-free.

Per sample k of period dt, from the true state x = (q, dq, theta, dtheta, theta_k, dtheta_k):

    positions  p_i = res_i round((x_i + n_i) / res_i)   for q, theta, theta_k
               (a mid-tread encoder of resolution res_i [rad], e.g. 2 pi / 2^14; res_i = 0:
               continuous), n_i ~ N(0, sensor_noise_std_i) [rad];
    velocities 'model':      dx_i + n_i, the model's velocities plus their noise (the paper's
                             full-state measurement);
               'difference': (p_i[k] - p_i[k-1]) / dt, the backward difference of the
                             published positions, as a driver computes it (0 at the first
                             sample); it lags the true velocity by dt / 2 on average.

`SensorModel` works on one joint (6 floats) or N joints ((N, 6) arrays, one random stream
per joint when given a list of generators, or the caller's draws) with the same code; the
simulator node and the batch studies (vsj_studies, `BatchSpec.encoder_resolution`,
`velocity_source`, `noise_std`) both use it.
"""
import numpy as np

VELOCITY_SOURCES = ('model', 'difference')
POSITIONS = (0, 2, 4)        # indices of q, theta, theta_k in the state
VELOCITIES = (1, 3, 5)


class SensorModel:
    """Encoder quantization, Gaussian noise and the velocity source of the driver.

    encoder_resolution: (3,) [rad] for q, theta, theta_k (0 = continuous), or (N, 3);
    noise_std: (6,) [rad, rad/s] (velocity entries unused with 'difference'), or (N, 6);
    velocity_source: 'model' | 'difference'; dt [s]: the sample period; rng: a numpy
    Generator, or a list of N Generators (one stream per joint).
    """

    def __init__(self, encoder_resolution=(0.0, 0.0, 0.0), noise_std=(0.0,) * 6,
                 velocity_source='model', dt=1e-3, rng=None):
        if velocity_source not in VELOCITY_SOURCES:
            raise ValueError(f'velocity_source = {velocity_source!r}: one of '
                             f'{" | ".join(VELOCITY_SOURCES)}')
        self.resolution = np.asarray(encoder_resolution, dtype=float)
        self.noise_std = np.asarray(noise_std, dtype=float)
        if np.any(self.resolution < 0.0) or np.any(self.noise_std < 0.0):
            raise ValueError('encoder_resolution and noise_std must be >= 0')
        self.velocity_source = velocity_source
        self.dt = float(dt)
        self.rng = np.random.default_rng(0) if rng is None else rng
        self._quantized = bool(np.any(self.resolution > 0.0))
        self._noisy = bool(np.any(self.noise_std > 0.0))
        self._previous = None            # last published positions (for 'difference')

    @property
    def ideal(self):
        """True when the measurement is the state itself."""
        return not (self._quantized or self._noisy) and self.velocity_source == 'model'

    def reset(self):
        self._previous = None

    def keep(self, rows):
        """N joints: keep the difference memory of `rows` only (the others stopped)."""
        if self._previous is not None:
            self._previous = self._previous[rows]
        if isinstance(self.rng, (list, tuple)):
            self.rng = [self.rng[i] for i in rows]

    def _noise(self, shape):
        if isinstance(self.rng, (list, tuple)):
            return np.stack([g.standard_normal(shape[-1]) for g in self.rng])
        return self.rng.standard_normal(shape)

    def measure(self, x, normal=None, h=None):
        """The published measurement of state x ((6,) or (N, 6)); advances the difference
        memory, so call it once per sample. `normal`: standard normal draws of x's shape to
        use for the noise (the batch's per-run streams) instead of the model's own rng;
        `h` [s]: the time since the previous sample when it is not dt (samples taken when a
        driver wakes)."""
        x = np.asarray(x, dtype=float)
        if self.ideal:
            return x.copy()
        if self._noisy:
            y = x + self.noise_std * (self._noise(x.shape) if normal is None else normal)
        else:
            y = x.copy()
        if self._quantized:
            res = np.broadcast_to(self.resolution, x.shape[:-1] + (3,))
            pos = y[..., POSITIONS]
            safe = np.where(res > 0.0, res, 1.0)
            y[..., POSITIONS] = np.where(res > 0.0, np.round(pos / safe) * safe, pos)
        if self.velocity_source == 'difference':
            pos = y[..., POSITIONS]
            prev = pos if self._previous is None else self._previous
            y[..., VELOCITIES] = (pos - prev) / (self.dt if h is None or h <= 0.0 else h)
            self._previous = pos.copy()
        return y
