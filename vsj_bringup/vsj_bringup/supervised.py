"""The controller's own supervisor and law (`vsj_ppc_ros.supervisor.Supervisor`, `law.PPC`,
built from a parameters file as the node builds them) closing the loop on the simulator's
model (`vsj_sim_ros.model.rk4_step_scalar`), without ROS and without a clock: one state per
period, the command applied `delay` periods after its state, seeded noise on the measured
state, an optional link torque [Nm] per period. What the node decides per state is what
this loop decides, so entries, re-arms and re-entries are studied here at model speed
(scripts/staged_entry.py, scripts/pushed_reentry.py; tests/test_activation_entry.py).
"""
import numpy as np

from vsj_msgs_py.contract import PPC_OUTPUT_LOOPS
from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros import law, schema
from vsj_ppc_ros.supervisor import ENTRY, LAW, SILENT, Supervisor, entry_options
from vsj_sim_ros import model

NOISE_SCALE = np.array([1.0, 10.0, 1.0, 10.0, 1.0, 10.0])   # rad, rad/s per unit of `noise`


def inside_funnels(config, e, t):
    """Per step, whether both output errors e (S, 2) [rad] (q, theta_k) at times t (S,) [s]
    since the activation are within the Table II funnels of `config` (eq 2 from t = 0)."""
    loops = law.PPCParams.from_yaml(config).loops
    inside = np.ones(len(t), dtype=bool)
    for j, name in enumerate(PPC_OUTPUT_LOOPS):
        lp = loops[name]
        rho = (lp.rho_0 - lp.rho_inf) * np.exp(-lp.l * np.asarray(t)) + lp.rho_inf
        inside &= np.abs(e[:, j]) <= rho
    return inside


class SupervisedLoop:
    """Supervisor + law of `config` (node name vsj_ppc; `overrides` replace the supervisor's
    values, such as activation_entry) on the model from x0 [rad, rad/s], following
    `reference` (a Trajectory or Blended).

    rate_hz [Hz]; delay: periods between a state and the period its command acts in (0:
    lockstep, 1: a command that arrives within the next period), or `delays`, a recorded
    sequence instead: per step k [s] after its state's instant (inf: the state is not
    answered, as a node that never saw it; the law does not run on it), the command acting
    from its arrival (in sending order) as the simulator's `command_timing: arrival`, and the
    state held until the first command arrives (`hold_until_command`); noise: std [rad] of the
    Gaussian noise on the measured positions (10x in rad/s on the velocities), drawn from
    `seed`; torque(t) -> link torque [Nm] over the period from t [s], or None.
    `step()` runs one period and returns the supervisor's Step (None for a recorded state
    not answered); `x` is then the true state at the period's end.
    """

    def __init__(self, config, x0, reference, rate_hz=1000.0, delay=0, noise=1e-9, seed=0,
                 torque=None, delays=None, **overrides):
        values = {**{name: spec.default for name, spec in schema.SPECS.items()},
                  **load_params_file(config, 'vsj_ppc'), **overrides}
        self.sup = Supervisor(law.PPC(law.PPCParams.from_yaml(config)),
                              values['state_timeout'], True, *entry_options(values))
        self.sup.set_reference(reference)
        self.dt_ns = int(round(1e9 / rate_hz))
        self.dt = self.dt_ns * 1e-9                          # [s]
        self.x = tuple(float(v) for v in x0)
        self.k = 0
        self._rng = np.random.default_rng(seed)
        self._noise = NOISE_SCALE * float(noise)
        self._pending = [(0.0, 0.0)] * int(delay)
        self._torque = torque
        self._delays = None if delays is None else np.asarray(delays, dtype=float)
        self._arrivals = []                  # (arrival [s], u) in sending order
        self._u = (0.0, 0.0)                 # [V] in force
        self._released = False               # the first command arrived (hold_until_command)

    def step(self):
        y = np.asarray(self.x) + self._noise * self._rng.standard_normal(6)
        tau = 0.0 if self._torque is None else float(self._torque(self.k * self.dt))
        if self._delays is None:
            st = self.sup.on_state(self.k * self.dt_ns, y, 0, sim_time=False)
            self._pending.append(st.u if st.action in (LAW, ENTRY) else (0.0, 0.0))
            u = self._pending.pop(0)
            self.x = model.rk4_step_scalar(self.x, u[0], u[1], self.dt, tau_ext=tau)
        else:
            st = self._step_recorded(y, tau)
        self.k += 1
        return st

    def _step_recorded(self, y, tau):
        t = self.k * self.dt
        d = float(self._delays[self.k]) if self.k < len(self._delays) else 0.0
        st = None
        if np.isfinite(d):
            st = self.sup.on_state(self.k * self.dt_ns, y, 0, sim_time=False)
            u = st.u if st.action in (LAW, ENTRY) else (0.0, 0.0)
            if st.action != SILENT:
                last = self._arrivals[-1][0] if self._arrivals else -np.inf
                self._arrivals.append((max(t + d, last), u))
        due = []
        while self._arrivals and self._arrivals[0][0] < t + self.dt:
            a, u = self._arrivals.pop(0)
            due.append((min(max(a - t, 0.0), self.dt), u, True))
        if not self._released:
            if not due:
                return st                    # held: the brake of hold_until_command
            self._released = True
            due = [(0.0, due[-1][1], True)]  # released at the period of the first command

        def rk4(x, u, h):
            return model.rk4_step_scalar(x, u[0], u[1], h, tau_ext=tau)

        self.x, self._u = model.integrate_arrivals_scalar(self.x, self._u, due, self.dt, rk4)
        return st
