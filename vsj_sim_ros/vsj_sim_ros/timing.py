"""When a voltage command acts on the plant in real time (`command_timing`). ROS-free.

Period k of a real-time simulator is the wall-clock window [s_k, s_k + dt) with
s_k = origin + k dt (the nominal sampling instant of the state stamped k dt); the state of
step k is published at the tick that starts it. A command arrives at some instant a inside
a later window. Three semantics, one parameter:

  arrival      as on hardware: the command acts from the instant it arrives. A period is
               integrated piecewise (model.period_step): the voltage held at s_k up to each
               arrival inside the period, the new one after it.
  next_period  a synchronous drive: a command that arrives during period k acts from
               s_{k+1}, a fixed one-period delay that gains can be designed for.
  retroactive  the latest command at the tick that integrates period k acts over the whole
               period, from s_k (the command is treated as if it had been there at the
               sample: exact only for a controller with zero latency).

`PeriodIntegrator` does this for one joint on plain numbers (ns on the monotonic clock), so
that it is tested with made-up times; the node feeds it the commands' arrival instants.
"""
from collections import deque

import numpy as np

from vsj_sim_ros import model

COMMAND_TIMINGS = ('arrival', 'next_period', 'retroactive')


class PeriodIntegrator:
    """Integrates real-time periods of one joint under a `command_timing` semantics.

    mode: one of COMMAND_TIMINGS; dt_ns: the period [ns]. `command(arrival_ns, u)` queues a
    valid command; `period(x, s_ns, plant, substeps, tau_ext, zero)` integrates the period
    [s_ns, s_ns + dt) and returns (x_next, u_applied), u_applied the voltage in force at its
    end (saturated). zero=True (watchdog tripped) applies 0 V over the whole period and keeps
    the commands for later periods.
    """

    def __init__(self, mode, dt_ns):
        if mode not in COMMAND_TIMINGS:
            raise ValueError(f'command_timing = {mode!r}: one of {" | ".join(COMMAND_TIMINGS)}')
        self.mode = mode
        self.dt_ns = int(dt_ns)
        self.held = (0.0, 0.0)        # voltage in force at the start of the next period [V]
        self.latest = (0.0, 0.0)      # the latest command received [V]
        self._queue = deque()         # (arrival_ns, u) not yet applied

    def reset(self):
        self.held = self.latest = (0.0, 0.0)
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
        if zero:
            return (model.rk4_step_scalar(x, 0.0, 0.0, dt, plant, substeps, tau_ext),
                    (0.0, 0.0))
        if self.mode == 'retroactive':
            self._queue.clear()
            self.held = self.latest
            u = self.latest
            x = model.rk4_step_scalar(x, u[0], u[1], dt, plant, substeps, tau_ext)
        elif self.mode == 'next_period':
            u = self.held
            x = model.rk4_step_scalar(x, u[0], u[1], dt, plant, substeps, tau_ext)
            due = self._due(s_ns + self.dt_ns)
            if due:
                self.held = due[-1][1]
        else:                                     # arrival
            u = self.held
            done = 0.0                            # [s] integrated of this period
            for arrival_ns, u_new in self._due(s_ns + self.dt_ns):
                offset = min(max((arrival_ns - s_ns) * 1e-9, 0.0), dt)
                if offset > done:
                    x = model.rk4_step_scalar(x, u[0], u[1], offset - done, plant, substeps,
                                              tau_ext)
                    done = offset
                u = u_new
            if done < dt:
                x = model.rk4_step_scalar(x, u[0], u[1], dt - done, plant, substeps, tau_ext)
            self.held = u
        lim = plant.voltage_limit
        return x, (min(max(u[0], -lim), lim), min(max(u[1], -lim), lim))


class ArrivalDelays:
    """Arrival delays of commands [s] relative to the nominal sampling instant of the state
    they answer (the latest published): a ring of the last `size` for /diagnostics, and all
    of them (up to `keep`) for the timing log."""

    def __init__(self, size=1000, keep=1 << 20):
        self.recent = deque(maxlen=size)
        self.all = np.zeros(keep)
        self.n = 0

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
