"""Command delays in the batch: per-period sequences, replayed or drawn from a model
calibrated on recorded real-time runs. ROS-free.

Semantics (the real-time simulator's `command_timing: arrival`, vsj_sim_ros.timing): the
command computed from the state sampled at t_k = k T arrives at A_k = t_k + d_k and acts
from then until the next one arrives; d_k may exceed a period (a late step keeps the
voltage in force until the new one arrives) or be inf (the command never arrives: a state
the controller skipped). Commands arrive in the order they were sent (one reliable
publisher: A_k is raised to the latest earlier arrival). Within a period the voltage is
switched at each arrival inside it (`DelayLine.period`, by `model.integrate_arrivals`, the
simulator's primitive), each piece integrated by RK4, so that d_k = d for all k is exactly
`model.period_step` for d <= T.

Sources of d_k (BatchSpec.command_delay):
  * a float or (N,) array: a constant delay per run [s];
  * an (N, steps) array: the sequence of each run [s] (a replay, `recorded_delays`);
  * a `DelayModel`: each run draws its own sequence from its own stream (streams.DELAY).

`DelayModel.from_recordings` is a block bootstrap of recorded answer delays (vsj_bringup
rt_run: `answer_delays` of real two-process or composed runs): a run's sequence is
concatenated from blocks of `block_s` taken at random places of random recordings, which
keeps the distribution, the bursts of late commands and the stalls as they were recorded.
"""
import numpy as np

from vsj_sim_ros import model

MAX_LAG_PERIODS = 2000       # a command later than this many periods counts as lost


class DelayModel:
    """Block bootstrap of recorded per-period delay sequences.

    Parameters
    ----------
    sequences : list of 1-D arrays
        Recorded delays [s] per period (inf: never arrived), each from one run.
    rate_hz : float
        The control rate they were recorded at (a draw is for this rate only).
    block_s : float
        Length of a block [s].
    """

    def __init__(self, sequences, rate_hz, block_s=2.0):
        self.sequences = [np.asarray(s, dtype=float) for s in sequences if len(s)]
        if not self.sequences:
            raise ValueError('DelayModel needs at least one non-empty recorded sequence')
        self.rate_hz = float(rate_hz)
        self.block = max(1, int(round(block_s * rate_hz)))
        self._pool = np.concatenate(self.sequences)

    @classmethod
    def from_recordings(cls, paths, block_s=2.0):
        """A model from .npz recordings written by `vsj_bringup.rt_run.save_arrays` (their
        `answer_delay` arrays, from the step after activation)."""
        seqs, rates = [], set()
        for path in paths:
            with np.load(path) as z:
                seqs.append(z['answer_delay'])
                rates.add(float(z['rate_hz']))
        if len(rates) != 1:
            raise ValueError(f'recordings at different rates {sorted(rates)} Hz')
        return cls(seqs, rates.pop(), block_s)

    def draw(self, rng, steps):
        """A sequence of `steps` delays [s] for one run from the generator `rng`."""
        out = np.empty(steps)
        pos = 0
        while pos < steps:
            seq = self.sequences[int(rng.integers(len(self.sequences)))]
            n = min(self.block, steps - pos, len(seq))
            start = int(rng.integers(0, len(seq) - n + 1))
            out[pos:pos + n] = seq[start:start + n]
            pos += n
        return out

    def stats(self):
        """Distribution of the pooled delays: percentiles [us], lost and late shares."""
        d = self._pool
        fin = d[np.isfinite(d)]
        T = 1.0 / self.rate_hz
        p = np.percentile(fin, [50, 90, 99, 99.9]) * 1e6 if len(fin) else [np.nan] * 4
        late = fin >= T
        # Bursts: runs of consecutive periods whose command came a period or more late.
        runs = np.diff(np.flatnonzero(np.diff(np.concatenate(([0], late.astype(int), [0])))))
        bursts = runs[::2] if len(runs) else np.zeros(0)
        return {'periods': int(len(d)), 'p50_us': float(p[0]), 'p90_us': float(p[1]),
                'p99_us': float(p[2]), 'p99.9_us': float(p[3]),
                'max_us': float(fin.max() * 1e6) if len(fin) else None,
                'lost_fraction': float(np.mean(~np.isfinite(d))),
                'late_fraction': float(late.mean()) if len(fin) else None,
                'late_bursts': int(len(bursts)),
                'longest_late_burst_periods': int(bursts.max()) if len(bursts) else 0}


class DelayLine:
    """The commands in flight of m runs and the piecewise integration of their periods.

    Parameters
    ----------
    delays : (m, steps) array
        d_k of each run [s] (inf: lost).
    dt : float
        The period T [s].
    u0 : (m, 2) array
        Voltage in force before the first command arrives [V].
    hold_until_first : bool
        The simulator's `hold_until_command`: a run's state does not move (a brake holds it)
        until the period in which its first command arrives.
    """

    def __init__(self, delays, dt, u0, hold_until_first=False):
        d = np.asarray(delays, dtype=float)
        self.dt = float(dt)
        steps = d.shape[1]
        t = np.arange(steps) * self.dt
        arrival = t[None, :] + d                       # [s] since t_0
        arrival[d * (1.0 / self.dt) > MAX_LAG_PERIODS] = np.inf
        # In sending order: an arrival is never before an earlier one.
        fin = np.where(np.isfinite(arrival), arrival, -np.inf)
        arrival = np.where(np.isfinite(arrival), np.maximum.accumulate(fin, axis=1), np.inf)
        self.arrival = arrival
        lag = np.floor(np.where(np.isfinite(arrival), arrival - t[None, :], 0.0) / self.dt)
        self.window = int(min(MAX_LAG_PERIODS, lag.max(initial=0.0))) + 2
        m = d.shape[0]
        self.u_ring = np.zeros((self.window, m, 2))
        self.a_ring = np.full((self.window, m), np.inf)
        self.u = np.array(u0, dtype=float).reshape(m, 2)
        self.hold = bool(hold_until_first)
        self.released = np.zeros(m, dtype=bool)

    def keep(self, rows):
        self.released = self.released[rows]
        self.arrival = self.arrival[rows]
        self.u_ring = self.u_ring[:, rows]
        self.a_ring = self.a_ring[:, rows]
        self.u = self.u[rows]

    def period(self, k, x, U, step):
        """Integrate period k of every run: U (m, 2) is the command computed from the state
        of t_k; step(x, u, h) integrates h [s] (per-row array) with u held. Returns x."""
        w = k % self.window
        self.u_ring[w] = U
        self.a_ring[w] = self.arrival[:, k]
        start, end = k * self.dt, (k + 1) * self.dt
        inside = (self.a_ring >= start) & (self.a_ring < end)          # (window, m)
        if self.hold and not self.released.all():
            braked = ~self.released & ~inside.any(axis=0)
            self.released |= inside.any(axis=0)
            if braked.any():
                x_held = np.array(x, dtype=float)
                return np.where(braked[:, None], x_held,
                                self._integrate(k, x, inside, start, step))
        return self._integrate(k, x, inside, start, step)

    def _arrivals(self, k, inside, start):
        """(offset [s] into period k, command, rows it arrives at) of the commands arriving
        in period k, oldest first: the slots from k - window + 1 to k."""
        for lag in range(self.window - 1, -1, -1):
            slot = (k - lag) % self.window
            hit = inside[slot]
            if hit.any():
                yield self.a_ring[slot] - start, self.u_ring[slot], hit

    def _integrate(self, k, x, inside, start, step):
        arrivals = self._arrivals(k, inside, start) if inside.any() else ()
        try:
            x, self.u = model.integrate_arrivals(x, self.u, arrivals, self.dt, step)
        except model.NonFiniteStateError as exc:
            self.u = exc.u          # the commands that arrived before it stay in force
            raise
        return x


def constant_delays(delay, m, steps):
    """(m, steps) of a constant delay per run (float or (m,)) [s]."""
    return np.broadcast_to(np.asarray(delay, dtype=float).reshape(-1, 1), (m, steps)).copy()
