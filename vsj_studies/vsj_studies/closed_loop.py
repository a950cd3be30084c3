"""The PPC law and the CompAct-VSA model in one closed loop, without ROS.

    loop = ClosedLoop(PPC(params), paper_reference, rate_hz=1000.0)
    loop.activate(x0)                       # law.activate at t_0 = 0 from x(0) and r(0)
    for k in range(steps):
        u, x_next = loop.step(x, k)
        x = x_next

is the lockstep protocol of docs/contract.md, as the simulator and controller nodes run it:

    t_k     = model.step_stamp_s(k, rate)                   (the simulator's stamps)
    u_k     = law.update(x_k, r(t_k), t_k)                  (saturated by the law) [V]
    x_{k+1} = model.rk4_step(x_k, u_k, 1/rate, plant, substeps)   (zero-order hold)

One joint (`PPC(params)`): the scalar paths of the law and of the model (floats; x a
6-sequence). N joints (`PPC(params, n=N)` or vectorized=True): the vectorized paths, x
(N, 6), the reference (q_d, theta_k_d) as floats or (N,) arrays. Arms (plant an
arm.ArmParams, the vectorized paths only): the rows of x are joints, row N b + j joint j + 1
of arm b; each joint's law sees its own row, and the plant steps the rows of each arm
together (`plants.plant_step`, arm.arm_rk4_step). `command` and `advance`
are the two halves of `step`, for loops that measure with noise, apply a late command or
hold a command over several periods.
"""
import numpy as np

from vsj_ppc_ros.profiles import paper_reference
from vsj_sim_ros import model
from vsj_studies.plants import joints_of, plant_step


class ClosedLoop:
    """One law closing the loop around one plant (or N of each).

    Parameters
    ----------
    law : vsj_ppc_ros.law.PPC
        One joint (scalar paths) or N (vectorized paths).
    reference : callable
        t [s] -> (q_d, theta_k_d) [rad], floats or (N,) arrays.
    rate_hz : float
        Sample and control rate [Hz].
    plant : VSAParams or ArmParams
        Plant parameters, fields floats or (N,); an ArmParams of B arms (values floats or
        (B,)) for N = 2 B joint rows (with a vectorized law).
    substeps : int
        RK4 substeps per sample period.

    Attributes
    ----------
    r : tuple or ndarray
        The reference of the last activation or command, as the law took it.
    """

    def __init__(self, law, reference=paper_reference, rate_hz=1000.0, plant=model.TABLE_I,
                 substeps=1):
        self.law = law
        self.reference = reference
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / self.rate_hz              # [s]
        self.plant = plant
        self.substeps = int(substeps)
        self.r = None

    def stamp(self, k):
        """t_k [s], the simulator's stamp of step k (model.step_stamp_s)."""
        return model.step_stamp_s(k, self.rate_hz)

    def reference_at(self, t):
        """r(t) as the law takes it: (q_d, theta_k_d) floats, or an (N, 2) array."""
        q_d, theta_k_d = self.reference(t)
        if not self.law.vectorized:
            return q_d, theta_k_d
        r = np.empty((self.law.n, 2))
        r[:, 0] = q_d
        r[:, 1] = theta_k_d
        return r

    def activate(self, x, t=0.0, r=None):
        """Activate the law at t [s] from state x and r(t) (or the given reference value r).

        Returns
        -------
        ActivationReport
            The law's report of the activation.
        """
        self.r = self.reference_at(t) if r is None else r
        return self.law.activate(x, self.r, t)

    def command(self, x, t):
        """The law's voltages u = law.update(x, r(t), t) [V] at time t [s].

        x is what the law sees: the true state, or a measured one (noise).
        """
        self.r = self.reference_at(t)
        return self.law.update(x, self.r, t)

    def advance(self, x, u, periods=1, u_before=None, arrival=0.0):
        """The plant state after `periods` sample periods with u [V] held (zero-order hold).

        With `u_before`, u arrives `arrival` [s] into the first period (hardware timing):
        u_before acts up to then (model.period_step), u after it.

        Parameters
        ----------
        x : sequence of 6 floats, or (N, 6) array
            State [rad, rad/s].
        u : (2,) or (N, 2)
            Voltages (u_m, u_k) [V] (the plant saturates them at its supply).
        periods : int
            Sample periods to integrate (0: x unchanged).

        Raises
        ------
        model.NonFiniteStateError
            When the state leaves the finite numbers.
        """
        if u_before is not None and periods:
            if joints_of(self.plant) > 1:
                raise ValueError('ClosedLoop.advance(u_before=...) is not supported for the '
                                 'arm (ArmParams): use BatchSpec.command_delay')
            step = model.period_step if self.law.vectorized else model.period_step_scalar
            x = step(x, u_before, u, arrival, self.dt, self.plant, self.substeps)
            periods -= 1
        if self.law.vectorized:
            for _ in range(periods):
                x = plant_step(x, u, self.dt, self.plant, self.substeps)
            return x
        u_m, u_k = float(u[0]), float(u[1])
        for _ in range(periods):
            x = model.rk4_step_scalar(x, u_m, u_k, self.dt, self.plant, self.substeps)
        return x

    def step(self, x, k, measured=None):
        """Step k of the lockstep loop from x_k.

        Returns
        -------
        u_k, x_next
            The law's voltages [V] at t_k (from `measured` if given, else x_k) and the state
            one period later.
        """
        u = self.command(x if measured is None else measured, self.stamp(k))
        return u, self.advance(x, u)
