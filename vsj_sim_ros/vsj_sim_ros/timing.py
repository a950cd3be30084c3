"""When a voltage command acts on the plant in real time (`command_timing`). ROS-free.

Period k of a real-time simulator is the wall-clock window [s_k, s_k + dt) with
s_k = origin + k dt (the nominal sampling instant of the state stamped k dt); the state of
step k is published at the tick that starts it. A command arrives at some instant a inside
a later window. Three semantics, one parameter:

  arrival      as on hardware: the command acts from the instant it arrives. A period is
               integrated piecewise (model.integrate_arrivals): the voltage held at s_k up
               to each arrival inside the period, the new one after it.
  next_period  a synchronous drive: a command that arrives during period k acts from
               s_{k+1}, a fixed one-period delay that gains can be designed for.
  retroactive  the latest command at the tick that integrates period k acts over the whole
               period, from s_k (the command is treated as if it had been there at the
               sample: exact only for a controller with zero latency).

When a state is sampled (`sampling`, the other parameter):

  grid         the state of step k is x(s_k), stamped s_k: a hardware-timed bus that
               samples on the grid, read by a driver whenever it wakes (its wake-up
               lateness counts into every command's delay after the sample).
  wake         the state published at a tick is x(w), w the instant the tick woke, stamped
               w: a driver that reads its sensors when it wakes, as ros2_control's read()
               at the start of an update. The plant's trajectory is the same as on the
               grid (the periods are integrated on the grid, with every command from its
               arrival); only where it is sampled differs (`PeriodIntegrator.sample`).

`PeriodIntegrator` does this for one joint or an arm of N (`plant_step`) on plain numbers
(ns on the step grid: period k starts at k dt), so that it is tested with made-up times; the
node feeds it each command's arrival as k dt + its delay after the sampling instant of
state k, the latest published. `ArrivalDelays` and `LoopTiming` are the statistics of
/diagnostics and `timing_log`.
"""
import time
from collections import deque

import numpy as np

from vsj_sim_ros import arm, model

COMMAND_TIMINGS = ('arrival', 'next_period', 'retroactive')
SAMPLINGS = ('grid', 'wake')


def plant_step(x, u, h, plant, substeps=1, tau_ext=0.0):
    """h [s] of the simulator's plant with the voltages u held; returns a tuple of floats.

    One joint (plant a model.VSAParams): x 6 floats, u = (u_m, u_k), `model.rk4_step_scalar`.
    An arm (plant an arm.ArmParams): x 6N floats, u 2N, tau_ext float or N,
    `arm.arm_rk4_step`. Raises as those do.
    """
    if isinstance(plant, arm.ArmParams):
        return tuple(arm.arm_rk4_step(x, u, h, plant, substeps, tau_ext).tolist())
    return model.rk4_step_scalar(x, u[0], u[1], h, plant, substeps, tau_ext)


def saturated(u, plant):
    """The voltages u (2 for one joint, 2N for an arm) as applied: each clipped to its
    motor's +-voltage_limit [V], a tuple of floats."""
    if isinstance(plant, arm.ArmParams):
        limits = (m.voltage_limit for m in plant.motors for _ in range(2))
        return tuple(min(max(v, -lim), lim) for v, lim in zip(u, limits))
    lim = plant.voltage_limit
    return (min(max(u[0], -lim), lim), min(max(u[1], -lim), lim))


def _offsets(commands, s_ns, h):
    """(offset [s] into the interval [s_ns, s_ns + h), u, True) of commands (arrival_ns, u)
    for model.integrate_arrivals_scalar: an arrival before the interval acts from its start."""
    return [(min(max((a_ns - s_ns) * 1e-9, 0.0), h), u, True) for a_ns, u in commands]


class PeriodIntegrator:
    """Integrates real-time periods of one joint (or an arm) under a `command_timing` semantics.

    mode: one of COMMAND_TIMINGS; dt_ns: the period [ns]; command_dim: voltages per command
    (2, or 2N for an arm). `command(arrival_ns, u)` queues a valid command;
    `period(x, s_ns, plant, substeps, tau_ext, zero)` integrates the period [s_ns, s_ns + dt)
    of `plant` (`plant_step`) and returns (x_next, u_applied), u_applied the voltage in force
    at its end (saturated). zero=True (watchdog tripped) applies 0 V over the whole period and
    keeps the commands for later periods.
    """

    def __init__(self, mode, dt_ns, command_dim=2):
        if mode not in COMMAND_TIMINGS:
            raise ValueError(f'command_timing = {mode!r}: one of {" | ".join(COMMAND_TIMINGS)}')
        self.mode = mode
        self.dt_ns = int(dt_ns)
        self._zero = (0.0,) * command_dim
        self.held = self._zero        # voltage in force at the start of the next period [V]
        self.latest = self._zero      # the latest command received [V]
        self._queue = deque()         # (arrival_ns, u) not yet applied

    def reset(self):
        self.held = self.latest = self._zero
        self._queue.clear()

    def command(self, arrival_ns, u):
        self.latest = u
        self._queue.append((int(arrival_ns), u))

    def _due(self, end_ns):
        """Commands that arrived before end_ns, in arrival order (removed from the queue)."""
        out = []
        while self._queue and self._queue[0][0] < end_ns:
            out.append(self._queue.popleft())
        return out

    def period(self, x, s_ns, plant, substeps=1, tau_ext=0.0, zero=False):
        dt = self.dt_ns * 1e-9

        def step(x, u, h):
            return plant_step(x, u, h, plant, substeps, tau_ext)

        if zero:
            return step(x, self._zero, dt), self._zero
        if self.mode == 'retroactive':
            self._queue.clear()
            self.held = self.latest
            u = self.latest
            x = step(x, u, dt)
        elif self.mode == 'next_period':
            u = self.held
            x = step(x, u, dt)
            due = self._due(s_ns + self.dt_ns)
            if due:
                self.held = due[-1][1]
        else:                                     # arrival
            arrivals = _offsets(self._due(s_ns + self.dt_ns), s_ns, dt)
            x, u = model.integrate_arrivals_scalar(x, self.held, arrivals, dt, step)
            self.held = u
        return x, saturated(u, plant)

    def sample(self, x, s_ns, h_ns, plant, substeps=1, tau_ext=0.0, zero=False):
        """The state h_ns [ns] into the period [s_ns, s_ns + dt) from x at s_ns, and the
        voltage in force there (saturated), as `period` would integrate them; the period
        itself is not consumed (its commands stay queued for `period`). h_ns is clipped
        into [0, dt]: 0 returns x."""
        h_ns = min(max(int(h_ns), 0), self.dt_ns)
        h = h_ns * 1e-9

        def step(x, u, h):
            return plant_step(x, u, h, plant, substeps, tau_ext)

        if zero or self.mode != 'arrival' or h_ns == 0:
            u = (self._zero if zero else self.latest if self.mode == 'retroactive'
                 else self.held)
            return (step(x, u, h) if h_ns else x), saturated(u, plant)
        end_ns = s_ns + h_ns
        arrivals = _offsets([c for c in self._queue if c[0] < end_ns], s_ns, h)
        x, u = model.integrate_arrivals_scalar(x, self.held, arrivals, h, step)
        return x, saturated(u, plant)


class ArrivalDelays:
    """Arrival delays of commands [s] relative to the nominal sampling instant of the state
    they answer (the latest published): a ring of the last `size` for /diagnostics, and all
    of them (up to `keep`) for the timing log."""

    def __init__(self, size=1000, keep=1 << 20):
        self.recent = deque(maxlen=size)
        self.all = np.zeros(keep)
        self.n = 0
        # numpy's percentile costs ~18 ms on its first call in a process (lazy set-up):
        # paid here, not in the first diagnostics of a running loop.
        self.stats((0.0, 1.0), 1.0)

    def add(self, delay_s):
        self.recent.append(delay_s)
        if self.n < len(self.all):
            self.all[self.n] = delay_s
            self.n += 1

    @staticmethod
    def stats(values, dt_s):
        """p50, p99, max [us] and the fraction that arrived a period or more late."""
        if len(values) == 0:
            return {}
        a = np.asarray(values, dtype=float)
        p50, p99 = np.percentile(a, [50, 99]) * 1e6
        return {'p50_us': float(p50), 'p99_us': float(p99), 'max_us': float(a.max() * 1e6),
                'over_one_period_fraction': float(np.mean(a >= dt_s))}


class LoopTiming:
    """Real-time loop timing on the monotonic clock, in preallocated arrays (no per-step
    allocation): tick periods, and per published state the delay until the first command
    after it (state-to-command latency as the simulator sees it)."""

    SIZE = 1 << 20                     # ~17 min at 1 kHz; later samples are not recorded

    def __init__(self):
        self.periods_ns = np.zeros(self.SIZE, dtype=np.int64)
        self.latency_ns = np.zeros(self.SIZE, dtype=np.int64)
        self.n_ticks = self.n_lat = self.n_states = 0
        # States published once commands flow (after the first command, n_lat > 0), and those
        # of them that got no command before the next state went out (the next tick held the
        # old one).
        self.n_controlled = self.n_missed = 0
        self._last_tick = self._pub = None
        self._answered = True

    def tick(self):
        now = time.monotonic_ns()
        if self._last_tick is not None and self.n_ticks < self.SIZE:
            self.periods_ns[self.n_ticks] = now - self._last_tick
            self.n_ticks += 1
        self._last_tick = now

    def published(self):
        if self.n_lat:
            self.n_controlled += 1
            if not self._answered:
                self.n_missed += 1
        self._pub = time.monotonic_ns()
        self.n_states += 1
        self._answered = False

    def command(self):
        if self._answered or self._pub is None:
            return
        self._answered = True
        if self.n_lat < self.SIZE:
            self.latency_ns[self.n_lat] = time.monotonic_ns() - self._pub
            self.n_lat += 1

    def summary(self, dt_s):
        def pct(a):
            if len(a) == 0:
                return {}
            p50, p99 = np.percentile(a, [50, 99])
            return {'p50_us': p50 / 1e3, 'p99_us': p99 / 1e3, 'max_us': a.max() / 1e3}
        periods = self.periods_ns[:self.n_ticks]
        lat = self.latency_ns[:self.n_lat]
        return {
            'ticks': int(self.n_ticks), 'states': int(self.n_states),
            'achieved_rate_hz': float(1e9 / periods.mean()) if len(periods) else None,
            'period': pct(periods), 'jitter': pct(np.abs(periods - dt_s * 1e9)),
            'latency': pct(lat),
            # In time: a command arrived before the next state went out (the next tick applies
            # it), counted over the states published after the first command (before that
            # the controller was starting: discovery, reference, activation).
            'states_before_first_command': int(self.n_states - self.n_controlled),
            'commands_in_time_fraction': (1.0 - self.n_missed / self.n_controlled
                                          if self.n_controlled else 0.0),
            'latency_under_period_fraction': float(np.mean(lat < dt_s * 1e9)) if len(lat)
            else 0.0,
        }
