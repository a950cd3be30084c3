"""The controller's own supervisor and law (`vsj_ppc_ros.supervisor.Supervisor`, `law.PPC`,
built from a parameters file as the node builds them) closing the loop on the simulator's
model (`vsj_sim_ros.model.rk4_step_scalar`), without ROS and without a clock: one state per
period, the command applied `delay` periods after its state, seeded noise on the measured
state, an optional link torque [Nm] per period. What the node decides per state is what
this loop decides, so entries, re-arms and re-entries are studied here at model speed
(scripts/staged_entry.py, scripts/pushed_reentry.py; tests/test_activation_entry.py).
"""
import numpy as np

from vsj_msgs_py.spec import load_params_file
from vsj_ppc_ros import law, schema
from vsj_ppc_ros.supervisor import ENTRY, LAW, Supervisor, entry_options
from vsj_sim_ros import model

NOISE_SCALE = np.array([1.0, 10.0, 1.0, 10.0, 1.0, 10.0])   # rad, rad/s per unit of `noise`


class SupervisedLoop:
    """Supervisor + law of `config` (node name vsj_ppc; `overrides` replace the supervisor's
    values, such as activation_entry) on the model from x0 [rad, rad/s], following
    `reference` (a Trajectory or Blended).

    rate_hz [Hz]; delay: periods between a state and the period its command acts in (0:
    lockstep, 1: a command that arrives within the next period); noise: std [rad] of the
    Gaussian noise on the measured positions (10x in rad/s on the velocities), drawn from
    `seed`; torque(t) -> link torque [Nm] over the period from t [s], or None.
    `step()` runs one period and returns the supervisor's Step; `x` is the true state.
    """

    def __init__(self, config, x0, reference, rate_hz=1000.0, delay=0, noise=1e-9, seed=0,
                 torque=None, **overrides):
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

    def step(self):
        y = np.asarray(self.x) + self._noise * self._rng.standard_normal(6)
        st = self.sup.on_state(self.k * self.dt_ns, y, 0, sim_time=False)
        self._pending.append(st.u if st.action in (LAW, ENTRY) else (0.0, 0.0))
        u = self._pending.pop(0)
        tau = 0.0 if self._torque is None else float(self._torque(self.k * self.dt))
        self.x = model.rk4_step_scalar(self.x, u[0], u[1], self.dt, tau_ext=tau)
        self.k += 1
        return st
