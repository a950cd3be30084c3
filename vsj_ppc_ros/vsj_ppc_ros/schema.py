"""The controller's parameters, declared once: name, default, unit, range, description.

This is the one home of every `vsj_ppc` parameter (the idea of ros2_controllers'
generate_parameter_library): the law (`law.LoopParams`, `law.PPCParams`) validates with
these specs, the node declares its ROS parameters and descriptors from them, and the
studies read and write configuration files through them. ROS-free.

Per loop i of the cascade (PPC_LOOPS, Fig. 4) the fields `<loop>.<field>`:
rho_0, rho_inf [unit of e_i], l [1/s] of the performance function (2); M [-] of (1);
a [-] of the transformation (5); kappa [-] of (15)-(20); widen_margin [-] of activation
(law module docstring). Defaults: Table II and the gains of Section IV.

`joints` (read-only, default 1): with N >= 2 the node is the decentralized controller of N
joints (docs/ppc.md "N joints"): the loop fields are declared per joint as
`joint_<i>.<loop>.<field>` (`ppc_specs(n)`, generated from LOOP_SPECS), the policies and
the node's parameters are shared, unprefixed.
"""
import dataclasses

from vsj_msgs_py.contract import (DELTA_DEFAULT, K_E_DEFAULT, N_DEFAULT, PPC_LOOPS,
                                  THETA_K_MAX, THETA_K_MIN, VOLTAGE_LIMIT, VOLTAGE_LIMIT_MAX)
from vsj_msgs_py.spec import AUTOSTART_SPEC, ParamSpec
from vsj_ppc_ros.envelope import BOUND_SPECS as ENVELOPE_BOUND_SPECS, ENVELOPE_SPECS
from vsj_ppc_ros.filters import VELOCITY_FILTERS

LOOP_FIELDS = ('rho_0', 'rho_inf', 'l', 'M', 'a', 'kappa', 'widen_margin')
GAIN_FIELDS = LOOP_FIELDS[:6]    # Table II and the gains of Section IV
FUNNEL_INIT_MODES = ('neutral', 'widen', 'strict')
# How the output loops (q, theta_k) start under funnel_init 'neutral' (law module docstring).
OUTPUT_FUNNEL_MODES = ('configured', 'neutral')
ON_VIOLATION_MODES = ('continue', 'zero_output', 'rearm', 'recover')
# theta_i of the integral extension at activation (law module docstring, Integral extension).
THETA_R_INTEGRAL_INITS = ('zero', 'bumpless')
# How an activation far from the reference starts (Supervisor.entry_blend, entry_stage).
ACTIVATION_ENTRIES = ('off', 'blend', 'staged')
WIDEN_MARGIN = 0.1          # |e(t0)/rho(0)| = 1 - widen_margin after widening (law docstring)
VIOLATION_MARGIN = 1e-3     # clamp of x inside its band, fraction of the band width

# Table II (rho_0, rho_inf, l, M) and the gains (a, kappa) of Section IV.
PAPER_LOOPS = {
    'q': (0.1, 0.01, 4.0, 1.0, 0.018, 19.85),
    'v_q': (10.0, 6.0, 2.0, 1.0, 0.6, 0.2),
    'theta': (2.0, 1.7, 16.26, 0.0, 13.5, 1.1),
    'v_theta': (9.0, 7.0, 13.4, 1.0, 12.0, 16.88),
    'theta_k': (0.1, 0.01, 4.0, 1.0, 0.078, 16.72),
    'v_k': (14.0, 12.0, 5.92, 1.0, 3.0, 8.66),
}
LOOP_UNITS = {'q': 'rad', 'v_q': 'rad/s', 'theta': 'rad', 'v_theta': 'rad/s',
              'theta_k': 'rad', 'v_k': 'rad/s'}

# field -> (unit, None = the unit of the loop's error), lo, lo_open, hi, hi_open, description
_FIELDS = {
    'rho_0': (None, 0.0, True, float('inf'), False, 'performance function rho(0), eq (2)'),
    'rho_inf': (None, 0.0, True, float('inf'), False, 'performance function rho(inf), eq (2)'),
    'l': ('1/s', 0.0, True, float('inf'), False, 'performance function decay rate, eq (2)'),
    'M': ('-', 0.0, False, 1.0, False, 'overshoot bound of the funnel, eq (1)'),
    'a': ('-', 0.0, True, float('inf'), False, 'scale of the transformation T, eq (5)'),
    'kappa': ('-', 0.0, True, float('inf'), False, 'gain of the loop, eqs (15)-(20)'),
    'widen_margin': ('-', 0.0, True, 1.0, True,
                     'a funnel widened at activation starts at |e/rho| = 1 - margin'),
}


def loop_spec(loop, field):
    """ParamSpec of `<loop>.<field>` with the paper's default."""
    unit, lo, lo_open, hi, hi_open, doc = _FIELDS[field]
    default = WIDEN_MARGIN if field == 'widen_margin' else \
        PAPER_LOOPS[loop][LOOP_FIELDS.index(field)]
    return ParamSpec(f'{loop}.{field}', float(default), f'loop {loop}: {doc}',
                     LOOP_UNITS[loop] if unit is None else unit, lo=lo, hi=hi,
                     lo_open=lo_open, hi_open=hi_open)


LOOP_SPECS = tuple(loop_spec(loop, field) for loop in PPC_LOOPS for field in LOOP_FIELDS)

POLICY_SPECS = (
    ParamSpec('funnel_init', 'neutral', 'initial funnels at activation: rho_i(t0) at the '
              "band's neutral point where attainable (else widened), widen rho_i(0) only if "
              'e_i(t0) is outside, or refuse', choices=FUNNEL_INIT_MODES),
    ParamSpec('funnel_init_outputs', 'configured', "output loops (q, theta_k) under "
              "funnel_init 'neutral': keep the configured output funnel (the specification; "
              "widened only if e(t0) is outside), or re-centre it too (rho_0 replaced by "
              "2|e(t0)|/(1 - M) where M < 1, reported as a warning)",
              choices=OUTPUT_FUNNEL_MODES),
    ParamSpec('on_violation', 'continue', 'runtime funnel violation: keep going (clamped), '
              'latch 0 V, re-arm from the current state, or re-arm keeping the output '
              'funnels that hold (recover)', choices=ON_VIOLATION_MODES),
    ParamSpec('voltage_limit', VOLTAGE_LIMIT, 'output saturation', 'V', lo=0.0,
              hi=VOLTAGE_LIMIT_MAX, lo_open=True),
    ParamSpec('violation_margin', VIOLATION_MARGIN, 'clamp of e/rho inside its band, '
              'fraction of the band width', lo=0.0, hi=0.5, lo_open=True, hi_open=True),
    ParamSpec('velocity_filter', 'none', 'velocities the law uses: as measured (the paper), '
              'first-order low-pass of them, or a filtered differentiator of the measured '
              'positions (vsj_ppc_ros.filters; delay 1/(2 pi f_c), + dt/2 for the '
              'differentiator)', choices=VELOCITY_FILTERS),
    ParamSpec('velocity_filter_hz', 100.0, 'cut-off f_c of velocity_filter', 'Hz', lo=0.0,
              hi=1e5, lo_open=True),
    ParamSpec('theta_r_integral', 0.0, 'EXTENSION, not the paper: integral action on the '
              'motor reference, theta_r = s_vq + k_I int s_vq dt (s_vq: the v_q loop signal '
              'of eq 17); 0 = the paper law', '1/s', lo=0.0, hi=1e4),
    ParamSpec('theta_r_integral_limit', 3.0, 'bound of the integral part of theta_r '
              '(anti-windup; used when theta_r_integral > 0)', 'rad', lo=0.0, hi=100.0,
              lo_open=True),
    ParamSpec('theta_r_integral_init', 'zero', 'integral part theta_i of theta_r at '
              'activation (used when theta_r_integral > 0; a re-arm keeps theta_i): 0, or '
              'bumpless = clip(theta - s_vq - x_n rho_theta_0) so that the theta loop starts '
              'at the neutral point x_n = branch (1 - M)/2 of its configured funnel',
              choices=THETA_R_INTEGRAL_INITS),
)

# The stiffness map eq (9) for references in Nm/rad (vsj-ppc and vsj-reference).
STIFFNESS_MAP_SPECS = (
    ParamSpec('stiffness_map.K_E', K_E_DEFAULT, 'K_E of eq (9) for references in Nm/rad',
              'Nm^2/rad^2', lo=0.0, lo_open=True),
    ParamSpec('stiffness_map.Delta', DELTA_DEFAULT, 'Delta of eq (9) for references in '
              'Nm/rad', 'm', lo=0.0, lo_open=True),
    ParamSpec('stiffness_map.n', N_DEFAULT, 'n of eq (9) for references in Nm/rad', '-',
              lo=0.0, lo_open=True),
)
MAX_JOINTS = 2              # the arm of vsj_sim_ros.arm
JOINTS_SPEC = ParamSpec('joints', 1, 'number of joints: 1 = one joint (<loop>.<field>), '
                        'N >= 2 = decentralized PPC of N joints (joint_<i>.<loop>.<field> '
                        'per joint, the policies shared)', lo=1, hi=MAX_JOINTS,
                        read_only=True)
# Parameters of the node only (the law never sees them).
NODE_SPECS = (JOINTS_SPEC,) + STIFFNESS_MAP_SPECS + (
    ParamSpec('state_timeout', 0.1, 'a state older than this gets 0 V', 's', lo=0.0,
              hi=10.0, lo_open=True),
    ParamSpec('auto_activate', True, 'activate when a state and a reference are present'),
    AUTOSTART_SPEC,
    ParamSpec('diagnostics_period', 0.5, 'period of /diagnostics', 's', lo=0.1, hi=1.0),
    ParamSpec('reference_blend_rate', [0.5, 0.5], 'a new reference that would put an output '
              'error outside its funnel is entered by a C2 blend from the current desired '
              'value, at most this fast (q, theta_k)', 'rad/s', lo=0.0, lo_open=True,
              length=2),
    ParamSpec('reentry_blend_fraction', 1.0, 'with activation_entry staged, the blend of a '
              're-entry (the law re-armed an output funnel at an error outside '
              'reference_blend_margin) and of the re-arm after a stale or discontinuous '
              'state enters the reference at this fraction of the envelope\'s rate bounds '
              '(reference_envelope.dq_max, dtheta_k_max), not at reference_blend_rate: '
              'each of its seconds is outside the specification', lo=0.0, hi=1.0,
              lo_open=True),
    ParamSpec('reference_blend_margin', WIDEN_MARGIN, 'a new reference is taken at once only '
              'if it keeps each output error within |e/rho| < 1 - margin of its band, '
              'otherwise it is blended in', lo=0.0, hi=1.0, lo_open=True, hi_open=True),
    ParamSpec('activation_entry', 'off', 'blend: an activation (or the re-arm after a stale '
              'or discontinuous state) whose output errors would be outside '
              'reference_blend_margin of the configured output '
              'funnels enters the reference by a C2 blend from the measured outputs at most '
              'reference_blend_rate fast; staged: as blend, and an activation with theta_k '
              'outside reference_envelope.theta_k_range (a fallen joint) first brings '
              'theta_k into it (the stiffness chain alone, link motor at 0 V, within '
              'reference_envelope.dtheta_k_max and ddtheta_k_max), then blends, and '
              're-enters the reference so (stage included) when the law re-arms an output '
              'funnel (on_violation rearm or recover) at an error outside that margin; off: '
              'the funnels start at the errors as they are',
              choices=ACTIVATION_ENTRIES),
    ParamSpec('reference_theta_k_limits', [THETA_K_MIN, THETA_K_MAX], 'theta_k_d must lie '
              'in [min, max] (the actuator hard stops; limits 11-12)', 'rad', lo=0.0,
              length=2),
) + ENVELOPE_SPECS      # the references a config is for (vsj_ppc_ros.envelope)

PPC_SPECS = LOOP_SPECS + POLICY_SPECS + NODE_SPECS
SPECS = {spec.name: spec for spec in PPC_SPECS}
LAW_KEYS = tuple(spec.name for spec in LOOP_SPECS + POLICY_SPECS)
# Keys a `vsj_ppc` params file may hold that are not the law's (rclpy declares use_sim_time).
NODE_KEYS = tuple(spec.name for spec in NODE_SPECS) + ('use_sim_time',)


def joint_prefix(i, n):
    """The prefix of joint i's loop parameters among n joints: '' for n = 1, else
    'joint_<i>.'."""
    if not 1 <= i <= n:
        raise ValueError(f'joint {i} of {n}: joints are numbered 1..{n}')
    return '' if n == 1 else f'joint_{i}.'


def loop_specs(n=1):
    """The loop parameters of n joints: LOOP_SPECS for n = 1, else each of them per joint as
    `joint_<i>.<loop>.<field>` (same default, unit, range and description), joint 1 first."""
    if n == 1:
        return LOOP_SPECS
    return tuple(dataclasses.replace(spec, name=joint_prefix(i, n) + spec.name)
                 for i in range(1, n + 1) for spec in LOOP_SPECS)


def envelope_specs(n=1):
    """The envelope's bounds of n joints: `reference_envelope.<bound>` for n = 1, else per
    joint `joint_<i>.reference_envelope.<bound>` (same default, unit and range)."""
    if n == 1:
        return ENVELOPE_BOUND_SPECS
    return tuple(dataclasses.replace(spec, name=joint_prefix(i, n) + spec.name)
                 for i in range(1, n + 1) for spec in ENVELOPE_BOUND_SPECS)


def ppc_specs(n=1):
    """The node's parameters for n joints (PPC_SPECS for n = 1): `loop_specs(n)`, then the
    shared policies and node parameters, each joint's envelope (`envelope_specs(n)`)."""
    if n == 1:
        return PPC_SPECS
    shared = tuple(s for s in NODE_SPECS if s not in ENVELOPE_BOUND_SPECS)
    return loop_specs(n) + POLICY_SPECS + shared + envelope_specs(n)
