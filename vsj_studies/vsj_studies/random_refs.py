"""Random smooth references over a reference envelope (vsj_ppc_ros.envelope), seeded.

Each member's outputs c = q_d, theta_kd are its start value plus a scaled deviation:

    c(t) = c0 + s_c d_c(t),   d_c(t) = w_c(t) sum_i a_i (sin(w_i t + phi_i) - sin phi_i)
                                       + sum_j h_j S((t - t_j) / T_j)

S = profiles.smoothstep5 (a C2 step), w_c(t) = S(t / T_in) a fade-in of the sinusoids
(T_in = 0: none, the reference starts moving as the paper's does). d_c(0) = 0, so every
member starts at its (c0_q, c0_k), where the joint is at rest (`initial_states`). The shapes
cover oscillating (1-3 sinusoids, 0.3-8 rad/s), step-like (1-3 smoothsteps of 0.2-3 s),
mixed and constant channels; slow and fast; small and, for a third of the members, at the
edge of the envelope (`fill` 0.9-0.98 of the bound that binds first). Half the members start
at the paper's x(0) outputs (1, 2.15) rad, the others anywhere in the envelope's ranges, a
quarter of those near the top of q_range (where the gravity stiffness m g l cos q vanishes).

The scale s_c is the largest that keeps c, dc/dt and d2c/dt2 inside the envelope (maxima on
a 1-ms grid, derivatives in closed form), times `fill`: every member is inside the envelope
by construction (tests check it with Envelope.check_points, exactly on the Hermite
interpolant of its 1-kHz samples).

Seeds: member i of seed k is drawn from its own stream (k, i), so it does not depend on how
many members are drawn. Gains are trained on TRAINING_SEED and verified on
VERIFICATION_SEED (disjoint streams).
"""
import threading
from dataclasses import dataclass, fields, replace

import numpy as np

from vsj_ppc_ros.envelope import Envelope
from vsj_ppc_ros.profiles import smoothstep5, smoothstep5_derivatives
from vsj_ppc_ros.reference import write_csv
from vsj_sim_ros import model

TRAINING_SEED = 1
VERIFICATION_SEED = 1001
PAPER_START = (1.0, 2.15)          # [rad] q, theta_k of the paper's x(0)
N_SIN = 3                          # sinusoids per channel (unused ones have a = 0)
N_STEP = 3                         # smoothsteps per channel (unused ones have h = 0)
SHAPES = ('oscillating', 'step-like', 'mixed', 'constant')
_GRID_S = 2e-3                     # grid of the scale's maxima [s]
_CHUNK = 16                       # members per chunk of the grid evaluation


@dataclass(frozen=True)
class EnvelopeReferences:
    """N references (module docstring); arrays with the member first, channel (q, theta_k)
    second. Callable like scenarios.References: t [s] -> (q_d, theta_kd) (N,) [rad]."""

    start: np.ndarray          # (N, 2) c0 [rad]
    scale: np.ndarray          # (N, 2) s_c [-]
    sin_a: np.ndarray          # (N, 2, N_SIN) [rad, before scaling]
    sin_w: np.ndarray          # (N, 2, N_SIN) [rad/s]
    sin_phi: np.ndarray        # (N, 2, N_SIN) [rad]
    fade_s: np.ndarray         # (N, 2) T_in [s], 0 = none
    step_h: np.ndarray         # (N, 2, N_STEP) [rad, before scaling]
    step_t: np.ndarray         # (N, 2, N_STEP) [s]
    step_T: np.ndarray         # (N, 2, N_STEP) [s]
    shape: np.ndarray          # (N, 2) index into SHAPES
    fill: np.ndarray           # (N,) share of the binding bound used
    seed: int = VERIFICATION_SEED
    duration: float = 10.0     # [s]

    @property
    def n(self):
        return len(self.start)

    def subset(self, idx):
        idx = np.asarray(idx).reshape(-1)
        return replace(self, **{f: getattr(self, f)[idx] for f in _ARRAYS})

    def tile(self, reps):
        """Each member repeated `reps` times consecutively (member i -> runs i*reps..)."""
        return self.subset(np.repeat(np.arange(self.n), reps))

    def repeat(self, reps):
        """The whole set repeated `reps` times (member i -> runs i, i + n, ...)."""
        return self.subset(np.tile(np.arange(self.n), reps))

    @classmethod
    def concat(cls, refs):
        """The members of several sets, in order (seed and duration of the first)."""
        return replace(refs[0], **{f: np.concatenate([getattr(r, f) for r in refs])
                                   for f in _ARRAYS})

    def _keys(self):
        """One bytes key per member: its defining numbers (equal keys, equal references)."""
        rows = np.concatenate([getattr(self, f).reshape(self.n, -1).astype(float)
                               for f in _ARRAYS], axis=1)
        return [r.tobytes() for r in rows]

    def _deviation(self, t, order):
        """d_c and its derivatives up to `order` at times t (M,): (order + 1, M, N, 2)."""
        t = np.asarray(t, dtype=float).reshape(-1)[:, None, None, None]     # (M, 1, 1, 1)
        arg = self.sin_w * t + self.sin_phi                                  # (M, N, 2, K)
        a, w = self.sin_a, self.sin_w
        sn = np.sin(arg)
        osc = [(a * (sn - np.sin(self.sin_phi))).sum(-1)]
        if order >= 1:
            osc.append((a * w * np.cos(arg)).sum(-1))
        if order >= 2:
            osc.append((-a * w * w * sn).sum(-1))
        T_in = self.fade_s
        on = T_in > 0.0
        T_on = np.where(on, T_in, 1.0)
        u = t[..., 0] / T_on                                                 # (M, N, 2)
        S = [np.where(on, smoothstep5(u), 1.0)]
        if order >= 1:
            S1, S2 = smoothstep5_derivatives(u)
            S += [np.where(on, S1 / T_on, 0.0), np.where(on, S2 / T_on ** 2, 0.0)]
        d = [S[0] * osc[0]]
        if order >= 1:
            d.append(S[1] * osc[0] + S[0] * osc[1])
        if order >= 2:
            d.append(S[2] * osc[0] + 2.0 * S[1] * osc[1] + S[0] * osc[2])
        v = (t - self.step_t) / self.step_T
        steps = [(self.step_h * smoothstep5(v)).sum(-1)]
        if order >= 1:
            P1, P2 = smoothstep5_derivatives(v)
            steps += [(self.step_h * P1 / self.step_T).sum(-1),
                      (self.step_h * P2 / self.step_T ** 2).sum(-1)]
        return np.stack([d[k] + steps[k] for k in range(order + 1)])

    def derivatives(self, t, order=2):
        """(c, dc/dt, d2c/dt2)[:order + 1] at times t (M,): (order + 1, M, N, 2) [rad, rad/s,
        rad/s^2]."""
        d = self._deviation(t, order) * self.scale
        d[0] += self.start
        return d

    def table(self, t):
        """(q_d, theta_kd) at the times t (M,) for every member: (N, M, 2) [rad] (the
        kernel's sampled-reference input, one call instead of one per step). A member met
        before at the same times is copied from a cache (a tuner runs each of its references
        once per candidate)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        tkey = (len(t), t[0], t[-1]) if len(t) else (0,)
        keys = [(tkey, k) for k in self._keys()]
        out = np.empty((self.n, len(t), 2))
        with _TABLES_LOCK:
            todo = []
            for i, k in enumerate(keys):
                if k in _TABLES:
                    out[i] = _TABLES[k]
                else:
                    todo.append(i)
        for lo in range(0, len(todo), _CHUNK):
            idx = np.array(todo[lo:lo + _CHUNK])
            out[idx] = self.subset(idx).derivatives(t, order=0)[0].transpose(1, 0, 2)
            with _TABLES_LOCK:
                for i in idx:
                    _remember(keys[i], out[i])
        return out

    def __call__(self, t):
        c = self.derivatives([float(t)], order=0)[0, 0]
        return c[:, 0], c[:, 1]

    def points(self, i, rate_hz=1000.0, duration=None):
        """Member i sampled at rate_hz over [0, duration]: times (K,), positions (K, 2),
        velocities (K, 2) (exact derivatives), as a trajectory file or message holds them."""
        duration = self.duration if duration is None else duration
        t = np.arange(int(round(duration * rate_hz)) + 1) / rate_hz
        d = self.subset([i]).derivatives(t, order=1)
        return t, d[0, :, 0, :], d[1, :, 0, :]

    def write_csv(self, i, path, rate_hz=1000.0):
        """Member i as a reference CSV (vsj_ppc_ros.reference.write_csv: vsj-verify,
        vsj-reference)."""
        write_csv(path, *self.points(i, rate_hz))

    def initial_states(self, plant=model.TABLE_I):
        """x(0) (N, 6): at rest at the gravity equilibrium (model.gravity_equilibrium) of
        `plant` (fields float or (N,)) at each member's start outputs: a joint holding its
        first reference point."""
        x, _ = model.gravity_equilibrium(self.start[:, 0], self.start[:, 1], plant)
        return x

    def describe(self, i):
        shape = '/'.join(SHAPES[k] for k in self.shape[i])
        return (f'seed {self.seed} member {i}: {shape}, start ({self.start[i, 0]:.3f}, '
                f'{self.start[i, 1]:.3f}) rad, fill {self.fill[i]:.2f}')


# The per-member arrays (member first); the other fields are common to the set.
_ARRAYS = tuple(f.name for f in fields(EnvelopeReferences) if f.type is np.ndarray)
_TABLES = {}                       # (times, member key) -> (M, 2) table, oldest first
_TABLES_LOCK = threading.Lock()    # the kernel's shards sample in threads
_TABLE_VALUES = 5e7                # values kept in _TABLES (400 MB of float64)


def _remember(key, row):
    """Keep a member's table, dropping the oldest beyond _TABLE_VALUES."""
    _TABLES[key] = row.copy()
    while len(_TABLES) * row.size > _TABLE_VALUES and len(_TABLES) > 1:
        del _TABLES[next(iter(_TABLES))]


def _channel(rng, shape, fade_mode):
    """Unscaled components of one channel: sinusoids (a, w, phi), fade, steps (h, t, T)."""
    a = np.zeros(N_SIN)
    w = np.ones(N_SIN)
    phi = np.zeros(N_SIN)
    h = np.zeros(N_STEP)
    ts = np.full(N_STEP, -1.0)
    T = np.ones(N_STEP)
    n_sin = {'oscillating': rng.integers(1, 4), 'mixed': rng.integers(1, 3)}.get(shape, 0)
    n_step = {'step-like': rng.integers(1, 4), 'mixed': rng.integers(1, 3)}.get(shape, 0)
    a[:n_sin] = rng.uniform(0.2, 1.0, n_sin) * rng.choice([-1.0, 1.0], n_sin)
    w[:n_sin] = np.exp(rng.uniform(np.log(0.3), np.log(8.0), n_sin))         # [rad/s]
    phi[:n_sin] = rng.uniform(0.0, 2.0 * np.pi, n_sin)
    fade = rng.uniform(0.3, 2.0) if rng.random() < 0.5 else 0.0              # [s]
    fade = {'mixed': fade, 'never': 0.0}.get(fade_mode, fade or rng.uniform(0.3, 2.0))
    h[:n_step] = rng.uniform(-1.0, 1.0, n_step)
    T[:n_step] = np.exp(rng.uniform(np.log(0.2), np.log(3.0), n_step))      # [s]
    ts[:n_step] = rng.uniform(0.2, 8.0, n_step)                             # [s]
    return a, w, phi, fade, h, ts, T


def random_references(n, seed=VERIFICATION_SEED, envelope=None, duration=10.0,
                      start_mode='mixed', fade_mode='mixed', paper_start=PAPER_START):
    """n members over `envelope` (default Envelope()), seeded (module docstring).

    start_mode: 'mixed' (the module docstring's) or 'paper' (every member at `paper_start`);
    fade_mode: 'mixed', 'always' (every channel fades its sinusoids in) or 'never'. The draws of
    a member are the same whatever these say (only their use differs). paper_start: the
    (q, theta_k) [rad] the module docstring's "paper's pose" stands for (default PAPER_START;
    another joint's tuned pose, e.g. the arm's joint 2), strictly inside the envelope's ranges.
    """
    env = Envelope() if envelope is None else envelope
    for value, (lo, hi), what in zip(paper_start, (env.q_range, env.theta_k_range),
                                     ('q', 'theta_k')):
        if not lo < value < hi:
            raise ValueError(f'random_references: paper_start {what} = {value} rad is not '
                             f'inside the envelope range ({lo}, {hi}) rad')
    n = int(n)
    shp = (n, 2)
    start = np.empty(shp)
    fill = np.empty(n)
    shape = np.empty(shp, dtype=np.int64)
    fade = np.empty(shp)
    sa, sw, sp = (np.empty(shp + (N_SIN,)) for _ in range(3))
    sh, st, sT = (np.empty(shp + (N_STEP,)) for _ in range(3))
    ranges = (env.q_range, env.theta_k_range)
    for i in range(n):
        rng = np.random.default_rng([int(seed), i])
        for c in range(2):
            kind = rng.choice(len(SHAPES), p=[0.3, 0.3, 0.3, 0.1])
            shape[i, c] = kind
            comps = _channel(rng, SHAPES[kind], fade_mode)
            sa[i, c], sw[i, c], sp[i, c], fade[i, c], sh[i, c], st[i, c], sT[i, c] = comps
        at_paper = rng.random() < 0.5
        for c, (lo, hi) in enumerate(ranges):
            margin = 0.05 * (hi - lo)
            top = c == 0 and rng.random() < 0.25
            start[i, c] = rng.uniform(hi - 4 * margin if top else lo + margin, hi - margin)
        if at_paper or start_mode == 'paper':
            start[i] = paper_start
        fill[i] = rng.uniform(0.9, 0.98) if rng.random() < 1.0 / 3.0 else rng.uniform(0.2, 0.9)
    refs = EnvelopeReferences(start, np.ones(shp), sa, sw, sp, fade, sh, st, sT, shape, fill,
                              int(seed), float(duration))
    scale = np.zeros(shp)
    t = np.arange(int(round(duration / _GRID_S)) + 1) * _GRID_S
    bounds = ((env.dq_max, env.ddq_max), (env.dtheta_k_max, env.ddtheta_k_max))
    for lo_i in range(0, n, _CHUNK):
        idx = np.arange(lo_i, min(n, lo_i + _CHUNK))
        d = refs.subset(idx)._deviation(t, 2)                          # (3, M, n_c, 2)
        for c in range(2):
            lo, hi = ranges[c]
            c0 = start[idx, c]
            dmax, dmin = d[0, :, :, c].max(0), d[0, :, :, c].min(0)
            with np.errstate(divide='ignore'):
                ratios = np.stack([
                    np.where(dmax > 0, (hi - c0) / dmax, np.inf),
                    np.where(dmin < 0, (c0 - lo) / -dmin, np.inf),
                    bounds[c][0] / np.abs(d[1, :, :, c]).max(0),
                    bounds[c][1] / np.abs(d[2, :, :, c]).max(0)])
            s = ratios.min(0)
            scale[idx, c] = np.where(np.isfinite(s), s * fill[idx], 0.0)
    return EnvelopeReferences(start, scale, sa, sw, sp, fade, sh, st, sT, shape, fill,
                              int(seed), float(duration))
