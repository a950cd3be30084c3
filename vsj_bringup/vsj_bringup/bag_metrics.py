"""Metrics of a run from the arrays of its bag: the content of metrics.json.

`compute_metrics` gives the keys of docs/contract.md first, in its order (`CONTRACT_KEYS`, SI
units), then extra keys: per-loop violations and maxima, the first violation,
`max_ratio_e_q_table_ii` / `max_ratio_e_theta_k_table_ii` (|e| over Table II's rho(t) =
0.09 exp(-4 t) + 0.01 rad, whatever funnels the controller chose), `saturation` (per
voltage: steps where the demand exceeded the applied value, and the last such t), the
desired stiffness sigma(theta_kd) range and the stiffness at the first controlled state.
Errors, ratios and voltages are on the signals' `t`; only wall_time_s comes from the bag's
receive times. Metrics that need signals are null without them, with a note.

See Also
--------
vsj_bringup.bag_arrays : the arrays (`load_bag`).
vsj_bringup.claims : the metrics beside the paper's Section IV claims.
"""
import numpy as np

from vsj_bringup.bag_arrays import activation_segments, median_step, signal_columns
from vsj_msgs_py import contract
from vsj_studies.report import json_safe

# Metrics keys fixed by docs/contract.md, in its order (extra keys follow them in metrics.json).
CONTRACT_KEYS = (
    'duration_s', 'control_rate_hz', 'steps', 'wall_time_s', 'real_time_factor',
    'funnel_violations', 'max_abs_e_q', 'max_abs_e_theta_k', 'max_abs_e_q_after_2s',
    'max_abs_e_theta_k_after_2s', 'max_ratio_e_q', 'max_ratio_e_theta_k', 'max_abs_u_m',
    'max_abs_u_k', 'max_abs_u_m_after_0_1s', 'max_abs_u_k_after_0_1s',
    'stiffness_min_nm_per_rad', 'stiffness_max_nm_per_rad')
ERROR_SETTLE_S = 2.0          # the *_after_2s window [s since activation]
VOLTAGE_SETTLE_S = 0.1        # the *_after_0_1s window [s since activation]
# Table II rows of the outputs (rho_0, rho_inf [rad], l [1/s]): the paper's prescribed
# performance, eq (2), written here from the paper (not read from the controller).
TABLE_II_OUTPUTS = {'q': (0.1, 0.01, 4.0), 'theta_k': (0.1, 0.01, 4.0)}


def _max_abs(values):
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.max(np.abs(values))) if len(values) else None


def _min(values):
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.min(values)) if len(values) else None


def _violations(sig, notes):
    """Per-loop violation counts and first violation (loop, t) or None."""
    flags = {}
    if all(f'violated_{loop}' in sig for loop in contract.PPC_LOOPS):
        for loop in contract.PPC_LOOPS:
            flags[loop] = sig[f'violated_{loop}'] > 0.5
    elif all(f'ratio_{loop}' in sig for loop in contract.PPC_LOOPS):
        notes.append('no violated_* labels: a violation is counted where |e/rho| >= 1 (the '
                     'funnel band for M = 1; narrower bands M < 1 are not checked)')
        for loop in contract.PPC_LOOPS:
            flags[loop] = np.abs(sig[f'ratio_{loop}']) >= 1.0
    else:
        notes.append('signals without violation flags or ratios: violations not counted')
        return None, None
    per_loop = {loop: int(np.sum(f)) for loop, f in flags.items()}
    first = None
    for loop, f in flags.items():
        if f.any():
            i = int(np.argmax(f))
            if first is None or i < first[0]:
                first = (i, loop)
    first_violation = (None if first is None else
                       {'loop': first[1], 't': float(sig['t'][first[0]])})
    return per_loop, first_violation


def compute_metrics(data, wall_time_s=None):
    """metrics.json content: the keys of docs/contract.md (SI units) first, then extra keys.

    wall_time_s [s]: the run's wall time when the caller measured it; otherwise the span
    of the bag's receive times over the control steps (states without signals), null when
    those are simulation time. Metrics that need signals are null without them (see
    `notes`). Non-finite values become null.
    """
    notes = list(data['notes'])
    sig = signal_columns(data)
    has_signals = len(data['signals']) > 0 and 't' in sig
    m = dict.fromkeys(CONTRACT_KEYS)
    if has_signals:
        t, recv = sig['t'], data['signal_recv']
        dt = median_step(t)
        steps = len(t)
        m['time_base'] = 'signals'
    else:
        notes.append('no /vsj/ppc/signals: controller metrics are null; duration, steps and '
                     'rate are those of the simulator states')
        order = np.argsort(data['state_t'], kind='stable')
        t, recv = data['state_t'][order], data['state_recv'][order]
        dt = median_step(t)
        steps = max(len(t) - 1, 0)
        m['time_base'] = 'states'
    m['steps'] = int(steps)
    if dt is not None:
        m['control_rate_hz'] = 1.0 / dt
        m['duration_s'] = steps * dt
    if wall_time_s is not None:
        m['wall_time_s'] = float(wall_time_s)
    elif data['receive_clock'] == 'ros':
        notes.append('bag timestamps are simulation time (recorded with use_sim_time): '
                     'wall_time_s unknown')
    elif len(recv) > 1:
        m['wall_time_s'] = float(recv[-1] - recv[0])
    if m['wall_time_s'] and m['duration_s'] is not None:
        m['real_time_factor'] = m['duration_s'] / m['wall_time_s']

    stiff = data['stiffness']
    if has_signals:
        per_loop, first = _violations(sig, notes)
        if per_loop is not None:
            m['funnel_violations'] = sum(per_loop.values())
        late_e, late_u = t >= ERROR_SETTLE_S, t >= VOLTAGE_SETTLE_S
        for out in ('q', 'theta_k'):
            e = sig.get(f'e_{out}')
            if e is None:
                continue
            m[f'max_abs_e_{out}'] = _max_abs(e)
            m[f'max_abs_e_{out}_after_2s'] = _max_abs(e[late_e])
            ratio = sig.get(f'ratio_{out}')
            if ratio is None and f'rho_{out}' in sig:
                ratio = e / sig[f'rho_{out}']
            m[f'max_ratio_e_{out}'] = _max_abs(ratio) if ratio is not None else None
        for out, (rho_0, rho_inf, rate) in TABLE_II_OUTPUTS.items():
            if f'e_{out}' in sig:
                rho = (rho_0 - rho_inf) * np.exp(-rate * t) + rho_inf
                m[f'max_ratio_e_{out}_table_ii'] = _max_abs(sig[f'e_{out}'] / rho)
        saturation = {}
        for u in ('u_m', 'u_k'):
            if u in sig:
                m[f'max_abs_{u}'] = _max_abs(sig[u])
                m[f'max_abs_{u}_after_0_1s'] = _max_abs(sig[u][late_u])
            if u in sig and f'{u}_demand' in sig:
                clipped = np.abs(sig[f'{u}_demand']) > np.abs(sig[u])
                saturation[u] = {'steps': int(np.sum(clipped)),
                                 'last_t': float(t[clipped][-1]) if clipped.any() else None}
        m['saturation'] = saturation or None
        if 'theta_k_d' in sig:
            desired = contract.stiffness(sig['theta_k_d'])
            m['desired_stiffness_min_nm_per_rad'] = _min(desired)
            m['desired_stiffness_max_nm_per_rad'] = _max_abs(desired)
        m['violations_per_loop'] = per_loop
        m['first_violation'] = first
        m['max_ratio_per_loop'] = {loop: _max_abs(sig[f'ratio_{loop}'])
                                   for loop in contract.PPC_LOOPS if f'ratio_{loop}' in sig}
        m['activations'] = len(activation_segments(t))
        matched = data['signal_state'][data['signal_state'] >= 0]
        m['signals_matched_to_states'] = int(len(matched))
        if len(matched):
            stiff = stiff[matched]                 # over the controlled run only
            if np.isfinite(stiff[0]):
                m['stiffness_initial_nm_per_rad'] = float(stiff[0])
    stiff = stiff[np.isfinite(stiff)]
    if len(stiff):
        m['stiffness_min_nm_per_rad'] = float(np.min(stiff))
        m['stiffness_max_nm_per_rad'] = float(np.max(stiff))
    m['messages'] = dict(data['topic_counts'])
    m['notes'] = notes
    return json_safe(m)


def format_table(metrics):
    """The contract metrics as an aligned two-column text table."""
    width = max(len(k) for k in CONTRACT_KEYS)
    lines = []
    for key in CONTRACT_KEYS:
        value = metrics.get(key)
        text = 'null' if value is None else (f'{value:.6g}' if isinstance(value, float)
                                             else str(value))
        lines.append(f'  {key:<{width}}  {text}')
    return '\n'.join(lines)


# Of the contract keys, what the arm's value is over its joints (the rest: joint 1's, the
# run's time base being one for all joints).
_OVER_JOINTS = {'funnel_violations': sum, 'stiffness_min_nm_per_rad': min}
_SHARED_KEYS = ('duration_s', 'control_rate_hz', 'steps', 'wall_time_s', 'real_time_factor')


def combine_joints(per_joint):
    """metrics.json of n joints from the `compute_metrics` of each: the keys of
    docs/contract.md over the joints first (funnel_violations summed, the maxima the largest
    of the joints, stiffness_min the smallest; the time base joint 1's), then `joints`: each
    joint's metrics (`joint` 1..n, without `messages`), `messages` and the notes of all
    (prefixed `joint i:`). A key null for some joint is null."""
    m = {}
    for key in CONTRACT_KEYS:
        values = [jm.get(key) for jm in per_joint]
        if key in _SHARED_KEYS:
            m[key] = values[0]
        elif any(v is None for v in values):
            m[key] = None
        else:
            m[key] = _OVER_JOINTS.get(key, max)(values)
    m['joint_count'] = len(per_joint)
    m['joints'] = [{'joint': i, **{k: v for k, v in jm.items() if k != 'messages'}}
                   for i, jm in enumerate(per_joint, 1)]
    m['messages'] = per_joint[0].get('messages', {})
    m['notes'] = [f'joint {i}: {note}' for i, jm in enumerate(per_joint, 1)
                  for note in jm.get('notes', ())]
    return m


def format_joints_table(metrics):
    """The per-joint metrics of `combine_joints` (funnels held, the worst |e/rho| of each
    loop, the output errors and voltages) as an aligned text table, one column per joint."""
    joints = metrics['joints']
    rows = [('funnels held', ['yes' if jm.get('funnel_violations') == 0 else 'NO'
                              for jm in joints]),
            ('funnel_violations', [jm.get('funnel_violations') for jm in joints])]
    rows += [(f'max_ratio_{loop}', [(jm.get('max_ratio_per_loop') or {}).get(loop)
                                    for jm in joints]) for loop in contract.PPC_LOOPS]
    rows += [(key, [jm.get(key) for jm in joints]) for key in CONTRACT_KEYS[6:]]
    width = max(len(k) for k, _ in rows)

    def text(value):
        return 'null' if value is None else (f'{value:.6g}' if isinstance(value, float)
                                             else str(value))
    lines = [f'  {"":<{width}}  ' + '  '.join(f'{"joint " + str(jm["joint"]):>12}'
                                               for jm in joints)]
    lines += [f'  {key:<{width}}  ' + '  '.join(f'{text(v):>12}' for v in values)
              for key, values in rows]
    return '\n'.join(lines)
