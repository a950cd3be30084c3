"""What a batch of closed loops simulates: `BatchSpec` (how the runs are split over processes
is not part of it; see `batch.simulate`)."""
from dataclasses import dataclass

from vsj_msgs_py.contract import PPC_LOOPS
from vsj_sim_ros.model import PAPER_INITIAL_STATE


@dataclass(frozen=True)
class LateCommands:
    """A real-time loop whose answer sometimes misses the next tick.

    At each step a run's command is late with probability `p`, or `p_in_burst` while the run
    is in a burst; bursts start with probability `p_burst` per step and last `burst_steps`
    steps on average (geometric). A late command means the plant keeps the previous step's
    voltages for that step.
    """

    p: float
    p_burst: float = 0.0
    burst_steps: float = 1.0      # [steps], mean length of a burst
    p_in_burst: float = 0.0

    def __post_init__(self):
        for name in ('p', 'p_burst', 'burst_steps', 'p_in_burst'):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.burst_steps < 1.0:
            raise ValueError(f'burst_steps = {self.burst_steps!r}: need >= 1')


@dataclass(frozen=True)
class BatchSpec:
    """One batch of N closed loops: time base, start, limits, disturbances, stops, records.

    The runs themselves (law parameters, plants, references) are arguments of
    `batch.simulate`; how the runs are split over processes is not part of the spec. Array
    fields are given for all runs (a shared value, or one row per run).

    Parameters
    ----------
    rate_hz : float
        Control and sample rate [Hz]; zero-order hold of u over 1/rate_hz.
    duration : float
        Simulated time [s].
    x0 : array_like, (6,) or (N, 6)
        Initial state [rad, rad/s]; default the paper's x(0) (model.PAPER_INITIAL_STATE).
    voltage_limit : float or (N,) array, optional
        Supply [V] at which both the law and the plant saturate; None: as the parameters say.
    substeps : int
        RK4 substeps per sample period.
    noise_std : array_like, (6,) or (N, 6), optional
        Std of the Gaussian sensor noise seen by the law [rad, rad/s]; None: none.
    noise_seed : int
        Seed of the noise streams (`streams`: one per run).
    encoder_resolution : array_like (3,), optional
        Encoder resolution of q, theta, theta_k [rad] (vsj_sim_ros.sensors; 0 or None:
        continuous).
    velocity_source : str
        'model' (the state's velocities plus noise) or 'difference' (backward difference of
        the measured positions), as the simulator's parameter of that name.
    late_commands : LateCommands or (p, p_burst, burst_steps, p_in_burst), optional
        Late real-time commands; None: every command in time.
    late_seed : int
        Seed of the late-command streams (one per run).
    command_delay : float, (N,) array, (N, steps) array or delays.DelayModel, optional
        Hardware command timing [s] (vsj_studies.delays): the command computed from the
        state of t_k arrives at t_k + d_k and acts from then until the next one arrives (the
        voltage in force before, this one after; d_k may exceed a period, inf = never
        arrives; arrivals keep their sending order). A constant per run, a sequence per run
        (a replay of a recorded run), or a model each run draws its own sequence from (its
        stream `streams.DELAY` of `late_seed`). None: every command acts from t_k, the
        lockstep protocol.
    hold_until_command : bool
        With command_delay: a run's state is held (the simulator's `hold_until_command`
        brake) until the period its first command arrives in, as a real-time simulator
        started with that parameter does.
    early_stop : bool
        Stop a run at its first violation of a loop in `stop_loops`.
    stop_output_ratio : float, optional
        Also stop a run when |e|/rho of an output (q, theta_k) exceeds this.
    stop_loops : tuple of str
        Loops whose violation stops a run (default: all of PPC_LOOPS).
    t_converged : float
        Start [s] of the window of `BatchResult.max_abs_e_after`.
    t_voltage : float
        Start [s] of the window of the voltages' `*_after` maxima.
    envelope : tuple of str
        Signals whose min and max over the runs are kept at every step.
    trace : tuple of str
        Signals recorded every `trace_every` steps for the runs `trace_runs` (default all).
        Signal names: a contract signal label (PPC_SIGNAL_LABELS), a state label, or
        e_q_true / e_theta_k_true (on the true state).
    trace_runs : array_like of int, optional
    trace_every : int
    n : int, optional
        Number of runs (default: the largest size among the inputs).

    Notes
    -----
    Every run draws its noise and late commands from its own streams, so the draws of run i
    do not depend on N, on early stops or on how the runs are split.
    """

    rate_hz: float = 1000.0
    duration: float = 10.0                  # [s]
    x0: object = PAPER_INITIAL_STATE        # [rad, rad/s]
    voltage_limit: object = None            # [V]
    substeps: int = 1
    noise_std: object = None                # [rad, rad/s]
    noise_seed: int = 0
    encoder_resolution: object = None       # [rad]
    velocity_source: str = 'model'
    late_commands: object = None
    late_seed: int = 0
    command_delay: object = None            # [s]
    hold_until_command: bool = False
    early_stop: bool = False
    stop_output_ratio: float = None
    stop_loops: tuple = PPC_LOOPS
    t_converged: float = 2.0                # [s]
    t_voltage: float = 0.1                  # [s]
    envelope: tuple = ()
    trace: tuple = ()
    trace_runs: object = None
    trace_every: int = 1
    n: int = None

    def __post_init__(self):
        def put(name, value):
            object.__setattr__(self, name, value)

        put('rate_hz', float(self.rate_hz))
        put('duration', float(self.duration))
        put('substeps', int(self.substeps))
        put('t_converged', float(self.t_converged))
        put('t_voltage', float(self.t_voltage))
        put('trace_every', int(self.trace_every))
        put('envelope', tuple(self.envelope))
        put('trace', tuple(self.trace))
        put('stop_loops', tuple(self.stop_loops or PPC_LOOPS))
        unknown = [k for k in self.stop_loops if k not in PPC_LOOPS]
        if unknown:
            raise ValueError(f'stop_loops {unknown}: not loops of {PPC_LOOPS}')
        late = self.late_commands
        if late is not None and not isinstance(late, LateCommands):
            put('late_commands', LateCommands(*late))

    @property
    def steps(self):
        """Number of sample periods."""
        return int(round(self.duration * self.rate_hz))
