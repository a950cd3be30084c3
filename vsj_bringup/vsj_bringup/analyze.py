"""`vsj-analyze BAG --out DIR [--csv]`: metrics.json and figures from a bag of the contract topics.

    vsj-analyze runs/paper/bag --out runs/paper [--csv] [--wall-time S]

Works on any rosbag2 bag (MCAP or sqlite3, from vsj-record, vsj-demo or `ros2 bag record`)
holding the contract topics, whether the nodes ran in one process or several. Writes
DIR/metrics.json (the CONTRACT.md keys, SI units, plus extra keys), DIR/figures/*.png and with
--csv DIR/states.csv, DIR/signals.csv, DIR/commands.csv.

Time bases: errors, ratios and voltages use the signals' `t` (time since activation, the
controller's clock); states use the /vsj/joint_states header stamps (simulation time); only
wall_time_s comes from the bag's receive times (when they are on the system clock). The
signals are read by the labels they carry (`layout.dim[0].label`), so older or newer label
sets work. A bag without signals (simulator only) gives null for the metrics that need
them, with a note, and only the figures that can be drawn.

Extra keys (after the contract's): per-loop violations and maxima, the first violation,
`max_ratio_e_q_table_ii` / `max_ratio_e_theta_k_table_ii` (|e| over Table II's rho(t) =
0.09 exp(-4 t) + 0.01 rad, whatever funnels the controller chose), `saturation` (per voltage:
steps where the demand exceeded the applied value, and the last such t), the desired
stiffness sigma(theta_kd) range and the stiffness at the first controlled state.

`--paper-claims` (and `vsj-demo` on the paper's reference) also prints the run beside the
claims of the paper's Section IV for Fig. 5-7 (`paper_claims`, `format_paper_claims`): one
column measured, one the paper's, one whether it holds.

Functions for other tools: `load_bag(path)`, `compute_metrics(data, wall_time_s=None)`,
`make_figures(data, out_dir)`, `write_csv(data, out_dir)`, `analyze(bag, out_dir, ...)`,
`paper_claims(metrics)`, `format_paper_claims(rows)`.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml
from matplotlib.figure import Figure
from rosbags.highlevel import AnyReader

from vsj_msgs_py import bag, contract
from vsj_msgs_py.views import (MessageError, command_from_msg, joint_state_to_arrays,
                               signals_from_msg, stamp_ns)
from vsj_studies.report import json_safe

# Metrics keys fixed by CONTRACT.md, in its order (extra keys follow them in metrics.json).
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
PAPER_SUPPLY_V = 24.0         # "the maximum motor power supply voltage ... is 24V" (Sec. IV)
PAPER_STEADY_STATE_RAD = 0.01     # "a steady state of no more than 0.01 rad" (Sec. IV)
PAPER_DESIRED_STIFFNESS = (170.0, 582.0)   # [Nm/rad] "between the values of 170 and 582"
PAPER_INITIAL_STIFFNESS = 200.0   # [Nm/rad] "The initial value of theta_k corresponds to ..."
STIFFNESS_RTOL = 0.01         # a stiffness figure of the paper holds within 1 %
_LOOP_UNITS = {'q': 'rad', 'v_q': 'rad/s', 'theta': 'rad', 'v_theta': 'rad/s',
               'theta_k': 'rad', 'v_k': 'rad/s'}
_TOPICS = (contract.TOPIC_JOINT_STATES, contract.TOPIC_STIFFNESS, contract.TOPIC_PPC_SIGNALS,
           contract.TOPIC_VOLTAGE_COMMAND)


class AnalyzeError(RuntimeError):
    """The bag cannot be read (message says why and what to do)."""


# --- reading ------------------------------------------------------------------------------------
def _receive_clock(path):
    """'system' | 'ros' | 'unknown': what the bag's timestamps are (vsj-record custom_data)."""
    meta = path / 'metadata.yaml'
    if not meta.exists():
        return 'unknown'
    info = (yaml.safe_load(meta.read_text()) or {}).get('rosbag2_bagfile_information', {})
    return (info.get('custom_data') or {}).get('vsj_record.receive_clock', 'unknown')


def load_bag(path):
    """Read the contract topics of a bag into arrays.

    Returns a dict:
      state_t (K,) [s] distinct /vsj/joint_states header stamps (first receipt of each,
        in receive order; lockstep republications dropped), state_recv (K,) [s] receive
        times, x (K, 6) [rad, rad/s] (q, dq, theta, dtheta, theta_k, dtheta_k), effort (K, 3)
        [Nm] (tau_E, tau_m, tau_k), stiffness (K,) [Nm/rad] (/vsj/stiffness paired with
        the states, NaN for states before its first message; when it does not pair, eq (9)
        on theta_k with Table I geometry);
      signal_labels (L,), signals (S, L) /vsj/ppc/signals rows (labels as carried; a label
        absent from a row is NaN), signal_recv (S,) [s], signal_state (S,) index of the
        state each row answered (-1: not in the bag);
      command (C, 2) [V] (u_m, u_k), command_recv (C,) [s];
      receive_clock 'system' | 'ros' | 'unknown', topic_counts {topic: messages},
      rejected {topic: malformed messages}, notes [str], path.
    """
    path = Path(path)
    if not path.exists():
        raise AnalyzeError(f'{path} does not exist')
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        raise AnalyzeError(f'{path} has no metadata.yaml (recorder killed?): run '
                           f'`vsj-record --recover {path}` first')
    notes, rejected = [], {}
    raw_states, stiff, sig_rows, commands = [], [], [], []
    try:
        with AnyReader([path], default_typestore=bag.typestore()) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
            conns = [c for c in reader.connections if c.topic in _TOPICS
                     and c.msgtype == contract.TOPIC_TYPES[c.topic]]
            # messages(()) would mean every topic
            for conn, timestamp, raw in (reader.messages(conns) if conns else ()):
                msg = reader.deserialize(raw, conn.msgtype)
                recv = timestamp * 1e-9
                try:
                    if conn.topic == contract.TOPIC_JOINT_STATES:
                        x, effort = joint_state_to_arrays(msg)
                        raw_states.append((stamp_ns(msg), recv, x, effort))
                    elif conn.topic == contract.TOPIC_STIFFNESS:
                        stiff.append((recv, msg.data))
                    elif conn.topic == contract.TOPIC_PPC_SIGNALS:
                        sig_rows.append((recv, signals_from_msg(msg)))
                    else:
                        commands.append((recv, command_from_msg(msg)))
                except MessageError:
                    rejected[conn.topic] = rejected.get(conn.topic, 0) + 1
    except AnalyzeError:
        raise
    except Exception as exc:        # rosbags raises several types for unreadable bags
        raise AnalyzeError(f'cannot read bag {path}: {exc}') from None
    if rejected:
        notes.append(f'malformed messages skipped: {rejected}')
    data = {'path': str(path), 'receive_clock': _receive_clock(path), 'topic_counts': counts,
            'rejected': rejected, 'notes': notes}
    data.update(_states(raw_states, stiff, notes))
    data.update(_signals(sig_rows))
    data['command'] = np.array([c for _, c in commands], dtype=float).reshape(-1, 2)
    data['command_recv'] = np.array([r for r, _ in commands], dtype=float)
    data['signal_state'] = _align(data)
    return data


def _paired_stiffness(raw_states, stiff):
    """The /vsj/stiffness value [Nm/rad] of each raw state (NaN where none), or None.

    The simulator publishes each state and then its stiffness, so the two lists pair one to
    one from their start, or from their end when the recorder subscribed to them at
    different moments (a node stopped between the two publications shortens one tail).
    Check: the pairs were received together -- the median receive-time difference is well
    below the spacing of the states (a pairing one step off has it near one spacing;
    single pairs can be ~1 ms apart across processes).
    """
    m = min(len(raw_states), len(stiff))
    if m < 2:
        return None
    r_state = np.array([s[1] for s in raw_states])
    r_stiff = np.array([r for r, _ in stiff])
    for a, b in ((0, 0), (len(raw_states) - m, len(stiff) - m)):
        spacing = np.median(np.diff(r_state[a:a + m]))
        if abs(np.median(r_stiff[b:b + m] - r_state[a:a + m])) <= 0.25 * spacing:
            out = np.full(len(raw_states), np.nan)
            out[a:a + m] = [v for _, v in stiff[b:b + m]]
            return out
    return None


def _states(raw_states, stiff, notes):
    """Distinct states (first receipt of each stamp) and their stiffness."""
    seen, keep = set(), []
    for k, (stamp, *_rest) in enumerate(raw_states):
        if stamp not in seen:
            seen.add(stamp)
            keep.append(k)
    x = np.array([raw_states[k][2] for k in keep], dtype=float).reshape(-1, 6)
    paired = _paired_stiffness(raw_states, stiff)
    if paired is not None:
        sigma = paired[keep]
    else:
        sigma = contract.stiffness(x[:, 4])
        if len(x):
            notes.append(f'/vsj/stiffness ({len(stiff)} messages) does not pair with '
                         f'/vsj/joint_states ({len(raw_states)}): stiffness from eq (9) with '
                         'Table I geometry')
    return {'state_t': np.array([raw_states[k][0] for k in keep], dtype=float) * 1e-9,
            'state_recv': np.array([raw_states[k][1] for k in keep], dtype=float),
            'x': x, 'effort': np.array([raw_states[k][3] for k in keep],
                                       dtype=float).reshape(-1, 3),
            'stiffness': sigma}


def _signals(rows):
    """Signals rows by label (union of the label sets met, in order of appearance)."""
    groups = {}                          # label tuple -> row indices
    for i, (_, row) in enumerate(rows):
        groups.setdefault(tuple(row), []).append(i)
    labels = []
    for key in groups:
        labels += [lab for lab in key if lab not in labels]
    index = {lab: j for j, lab in enumerate(labels)}
    values = np.full((len(rows), len(labels)), np.nan)
    for key, members in groups.items():
        values[np.ix_(members, [index[lab] for lab in key])] = [
            list(rows[i][1].values()) for i in members]
    return {'signal_labels': tuple(labels), 'signals': values,
            'signal_recv': np.array([r for r, _ in rows], dtype=float)}


def signal_columns(data):
    """{label: column (S,)} of the signals."""
    return {lab: data['signals'][:, j] for j, lab in enumerate(data['signal_labels'])}


def activation_segments(t):
    """Slices of signal rows with a continuous `t` (a new activation restarts t)."""
    cuts = [0, *(np.flatnonzero(np.diff(t) < 0) + 1).tolist(), len(t)]
    return [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:]) if b > a]


# Per state component: (error, setpoint) labels whose sum is that component of the state the
# controller answered (e_i = x_i - setpoint_i); a row carries its own state this way.
_STATE_FROM_SIGNALS = {0: ('e_q', 'q_d'), 1: ('e_v_q', 'v_q'), 2: ('e_theta', 'theta_r'),
                       3: ('e_v_theta', 'v_theta'), 4: ('e_theta_k', 'theta_k_d'),
                       5: ('e_v_k', 'v_theta_k')}


def _align(data):
    """Index of the state each signals row answered (-1 when that state is not in the bag).

    A row's state has stamp t0 + t, with t0 the activation stamp. Candidates for t0: for
    each row, the stamp of the state received last before it minus its t -- t0 when the
    controller answered before the next state arrived, a few steps off otherwise (another
    process may log the next state first). The candidate whose states agree with the state
    the rows carry (error + setpoint, `_STATE_FROM_SIGNALS`) wins; without those labels,
    the most frequent candidate.
    """
    n = len(data['signal_recv'])
    out = np.full(n, -1, dtype=int)
    if not n or not len(data['state_t']) or 't' not in data['signal_labels']:
        return out
    sig = signal_columns(data)
    t = sig['t']
    carried = {i: sig[e] + sig[sp] for i, (e, sp) in _STATE_FROM_SIGNALS.items()
               if e in sig and sp in sig}
    order = np.argsort(data['state_recv'], kind='stable')
    latest = np.searchsorted(data['state_recv'][order], data['signal_recv'], side='right') - 1
    stamps_by_recv = data['state_t'][order]
    by_stamp = np.argsort(data['state_t'], kind='stable')
    stamps_sorted = data['state_t'][by_stamp]
    dt = _median_step(stamps_sorted) or 1.0

    def match(t0, seg):
        want = t0 + t[seg]
        j = np.minimum(np.searchsorted(stamps_sorted, want - 0.5 * dt), len(stamps_sorted) - 1)
        return np.where(np.abs(stamps_sorted[j] - want) <= 0.5 * dt, by_stamp[j], -1)

    def mismatch(idx, seg):
        """(disagreement [state units], -fraction of rows matched): smaller is better."""
        ok = idx >= 0
        if not ok.any():
            return (np.inf, 0.0)
        return (sum(np.median(np.abs(data['x'][idx[ok], i] - col[seg][ok]))
                    for i, col in carried.items()), -ok.mean())

    for seg in activation_segments(t):
        ok = latest[seg] >= 0
        if not ok.any():
            continue
        c = stamps_by_recv[latest[seg][ok]] - t[seg][ok]
        steps = np.round((c - c.min()) / dt).astype(int)
        votes = np.bincount(steps)
        candidates = [np.median(c[steps == k]) for k in np.argsort(-votes) if votes[k]]
        if carried:
            out[seg] = min((match(t0, seg) for t0 in candidates[:5]),
                           key=lambda idx: mismatch(idx, seg))
        else:
            out[seg] = match(candidates[0], seg)
    return out


# --- metrics ------------------------------------------------------------------------------------
def _max_abs(values):
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.max(np.abs(values))) if len(values) else None


def _min(values):
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.min(values)) if len(values) else None


def _median_step(t):
    d = np.diff(np.asarray(t, dtype=float))
    d = d[d > 0]
    return float(np.median(d)) if len(d) else None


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
    """metrics.json content: the CONTRACT.md keys (SI units) first, then extra keys.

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
        dt = _median_step(t)
        steps = len(t)
        m['time_base'] = 'signals'
    else:
        notes.append('no /vsj/ppc/signals: controller metrics are null; duration, steps and '
                     'rate are those of the simulator states')
        order = np.argsort(data['state_t'], kind='stable')
        t, recv = data['state_t'][order], data['state_recv'][order]
        dt = _median_step(t)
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


# --- figures ------------------------------------------------------------------------------------
def _plot_axes(data):
    """Shared time axis [s since the first activation] of signal rows and states.

    Rows: t, shifted per later activation so that the axis stays continuous. States: stamp
    minus the first activation stamp, restricted to the controlled span when there are
    signals; otherwise stamp minus the first stamp.
    """
    sig = signal_columns(data)
    order = np.argsort(data['state_t'], kind='stable')
    idx = data['signal_state']
    if len(data['signals']) and 't' in sig and (idx >= 0).any():
        first = int(np.argmax(idx >= 0))
        t0 = data['state_t'][idx[first]] - sig['t'][first]
        rows_t = np.where(idx >= 0, data['state_t'][np.maximum(idx, 0)] - t0, np.nan)
        states_t = data['state_t'][order] - t0
        span = (states_t >= np.nanmin(rows_t)) & (states_t <= np.nanmax(rows_t))
        return rows_t, order[span], states_t[span]
    rows_t = sig['t'] if 't' in sig else np.zeros(0)
    states_t = data['state_t'][order] - (data['state_t'][order][0] if len(order) else 0.0)
    return rows_t, order, states_t


def _desired(sig, x_rows):
    """(q_d, theta_kd) per signals row [rad]: the labels q_d / theta_k_d when the controller
    sends them, else state minus error at the matched state; (None, None) without either."""
    if {'q_d', 'theta_k_d'} <= set(sig):
        return sig['q_d'], sig['theta_k_d']
    if x_rows is not None and {'e_q', 'e_theta_k'} <= set(sig):
        return x_rows[:, 0] - sig['e_q'], x_rows[:, 4] - sig['e_theta_k']
    return None, None


def _figure(rows, height=3.0):
    fig = Figure(figsize=(8.0, height * rows), layout='constrained')
    return fig, fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]


def _save(fig, out_dir, name, paths):
    path = Path(out_dir) / name
    fig.savefig(path, dpi=120)
    paths.append(str(path))


def make_figures(data, out_dir):
    """PNG figures into out_dir; returns their paths. Needs states and/or signals.

    fig5_angles (q, theta, theta_k with q_d, theta_kd), fig6_output_errors (e_q, e_theta_k
    with +-rho dashed), fig7_voltages (u_m, u_k), normalized_errors (the six e_i/rho_i with
    the band +-1 dashed), stiffness (actual vs desired, Nm/rad). Figures whose data is not
    in the bag are skipped.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sig = signal_columns(data)
    rows_t, states, states_t = _plot_axes(data)
    idx = data['signal_state']
    x = data['x']
    matched = idx >= 0
    paths = []
    x_rows = np.where(matched[:, None], x[np.maximum(idx, 0)], np.nan) if len(x) else None
    has = set(sig) if len(data['signals']) else set()
    time_label = 'time since activation [s]' if 't' in has else 'simulation time [s]'

    if len(states):
        fig, (ax_q, ax_k) = _figure(2)
        ax_q.plot(states_t, x[states, 0], label='q (link)')
        ax_q.plot(states_t, x[states, 2], label=r'$\theta$ (motor)')
        ax_k.plot(states_t, x[states, 4], label=r'$\theta_k$ (stiffness motor)')
        q_d, theta_kd = _desired(sig, x_rows)
        if q_d is not None:
            ax_q.plot(rows_t, q_d, '--', label='$q_d$')
            ax_k.plot(rows_t, theta_kd, '--', label=r'$\theta_{kd}$')
        ax_q.set_ylabel('angle [rad]')
        ax_k.set_ylabel('angle [rad]')
        ax_k.set_xlabel(time_label)
        ax_q.set_title('Link and motor angles (Fig. 5)')
        for ax in (ax_q, ax_k):
            ax.legend(loc='best')
            ax.grid(True, alpha=0.3)
        _save(fig, out_dir, 'fig5_angles.png', paths)

        fig, (ax,) = _figure(1, 3.5)
        ax.plot(states_t, data['stiffness'][states], label=r'actual $\sigma(\theta_k)$')
        if theta_kd is not None:
            ax.plot(rows_t, contract.stiffness(theta_kd), '--',
                    label=r'desired $\sigma(\theta_{kd})$ (eq 9)')
        ax.set_ylabel('stiffness [Nm/rad]')
        ax.set_xlabel(time_label)
        ax.set_title('Joint stiffness')
        ax.legend(loc='best')
        ax.grid(True, alpha=0.3)
        _save(fig, out_dir, 'stiffness.png', paths)

    if 't' not in has:
        return paths
    t = rows_t
    if {'e_q', 'rho_q', 'e_theta_k', 'rho_theta_k'} <= has:
        fig, axes = _figure(2)
        for ax, out, sym in zip(axes, ('q', 'theta_k'), ('q', r'\theta_k')):
            ax.plot(t, sig[f'e_{out}'], label=f'$e_{{{sym}}}$')
            rho = sig[f'rho_{out}']
            ax.plot(t, rho, 'k--', lw=1, label=rf'$\pm\rho_{{{sym}}}$')
            ax.plot(t, -rho, 'k--', lw=1)
            ax.set_ylabel(f'$e_{{{sym}}}$ [rad]')
            ax.legend(loc='best')
            ax.grid(True, alpha=0.3)
        axes[0].set_title('Output errors and performance bounds (Fig. 6)')
        axes[-1].set_xlabel(time_label)
        _save(fig, out_dir, 'fig6_output_errors.png', paths)
    if {'u_m', 'u_k'} <= has:
        fig, axes = _figure(2)
        for ax, u, sym in zip(axes, ('u_m', 'u_k'), ('u_m', 'u_k')):
            ax.plot(t, sig[u], label=f'${sym}$')
            ax.set_ylabel(f'${sym}$ [V]')
            ax.grid(True, alpha=0.3)
        axes[0].set_title('Input voltages (Fig. 7)')
        axes[-1].set_xlabel(time_label)
        _save(fig, out_dir, 'fig7_voltages.png', paths)
    loops = [loop for loop in contract.PPC_LOOPS if f'ratio_{loop}' in has]
    if loops:
        fig, axes = _figure(len(loops), 1.6)
        for ax, loop in zip(axes, loops):
            ax.plot(t, sig[f'ratio_{loop}'])
            for bound in (-1.0, 1.0):
                ax.axhline(bound, color='k', ls='--', lw=1)
            ax.set_ylabel(f'$e/\\rho$ {loop}\n[-]')
            ax.grid(True, alpha=0.3)
        axes[0].set_title(r'Normalized errors $e_i/\rho_i$ (dashed: $\pm 1$)')
        axes[-1].set_xlabel(time_label)
        _save(fig, out_dir, 'normalized_errors.png', paths)
    return paths


# --- CSV ----------------------------------------------------------------------------------------
def write_csv(data, out_dir):
    """states.csv, signals.csv, commands.csv (SI units, header row) into out_dir; paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    order = np.argsort(data['state_t'], kind='stable')
    idx = data['signal_state']
    stamp = np.where(idx >= 0, data['state_t'][np.maximum(idx, 0)], np.nan) \
        if len(data['state_t']) else np.full(len(idx), np.nan)
    tables = {
        'states.csv': (['stamp_s', 'receive_s', *contract.STATE_LABELS, 'tau_E_nm', 'tau_m_nm',
                        'tau_k_nm', 'stiffness_nm_per_rad'],
                       np.column_stack([data['state_t'][order], data['state_recv'][order],
                                        data['x'][order], data['effort'][order],
                                        data['stiffness'][order]])),
        'signals.csv': (['receive_s', 'state_stamp_s', *data['signal_labels']],
                        np.column_stack([data['signal_recv'], stamp, data['signals']])),
        'commands.csv': (['receive_s', 'u_m_v', 'u_k_v'],
                         np.column_stack([data['command_recv'], data['command']])),
    }
    paths = []
    for name, (header, values) in tables.items():
        path = out_dir / name
        np.savetxt(path, values.reshape(-1, len(header)), delimiter=',', fmt='%.17g',
                   header=','.join(header), comments='')
        paths.append(str(path))
    return paths


# --- all of it ----------------------------------------------------------------------------------
def analyze(bag_path, out_dir, csv=False, wall_time_s=None):
    """load_bag -> DIR/metrics.json, DIR/figures/*.png (and CSVs); returns the metrics."""
    out_dir = Path(out_dir)
    data = load_bag(bag_path)
    metrics = compute_metrics(data, wall_time_s)
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics['figures'] = [Path(p).name for p in make_figures(data, out_dir / 'figures')]
    if csv:
        metrics['csv'] = [Path(p).name for p in write_csv(data, out_dir)]
    with open(out_dir / 'metrics.json', 'w', encoding='utf-8') as fh:
        json.dump(metrics, fh, indent=2)
        fh.write('\n')
    return metrics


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


def _num(value, digits=3):
    return 'null' if value is None else f'{value:.{digits}g}'


def paper_claims(metrics, supply_v=PAPER_SUPPLY_V):
    """The run beside the claims of the paper's Section IV (Figs. 5-7).

    Returns rows {'claim', 'measured', 'paper', 'holds'}; holds is True / False, or None
    where the run cannot tell (e.g. shorter than the 2 s of the steady-state window).
    Criteria: output ratios over Table II's rho(t) < 1 (Fig. 6); no violation of any of the
    six funnels (Theorem 1); max |e| after 2 s <= 0.01 rad; voltages strictly below the
    24 V supply (Fig. 7, "well beneath"), over the whole run and after 0.1 s; the stiffness
    figures within 1 % (STIFFNESS_RTOL) of the paper's.
    """
    m = metrics
    rows = []

    def add(claim, measured, paper, holds, note=''):
        rows.append({'claim': claim, 'measured': measured, 'paper': paper,
                     'holds': holds, 'note': note})

    def below(value, bound, strict=True):
        if value is None:
            return None
        return value < bound if strict else value <= bound

    first = m.get('first_violation')
    for out, sym, fig in (('q', 'e_q', 'Fig. 6'), ('theta_k', 'e_theta_k', 'Fig. 6')):
        ratio = m.get(f'max_ratio_e_{out}_table_ii')
        add(f'{sym} inside its Table II funnel ({fig}): max |{sym}|/rho', _num(ratio), '< 1',
            below(ratio, 1.0))
    v = m.get('funnel_violations')
    add('every funnel of the cascade (Theorem 1): violating steps', _num(v), '0',
        None if v is None else v == 0,
        '' if not first else f'first: {first["loop"]} at {first["t"]:.4g} s')
    for out, sym in (('q', 'e_q'), ('theta_k', 'e_theta_k')):
        value = m.get(f'max_abs_e_{out}_after_2s')
        add(f'steady state: max |{sym}| after 2 s [rad]', _num(value),
            f'<= {PAPER_STEADY_STATE_RAD:g}', below(value, PAPER_STEADY_STATE_RAD, False),
            '' if value is not None else 'run shorter than 2 s')
    sat = m.get('saturation') or {}
    for u in ('u_m', 'u_k'):
        value = m.get(f'max_abs_{u}')
        s_u = sat.get(u) or {}
        note = (f'at the supply limit: demand clipped on {s_u["steps"]} steps, the last at '
                f't = {s_u["last_t"]:.4g} s' if s_u.get('steps') else '')
        add(f'control effort (Fig. 7): max |{u}| [V]', _num(value),
            f'well beneath {supply_v:g}', below(value, supply_v), note)
    for u in ('u_m', 'u_k'):
        value = m.get(f'max_abs_{u}_after_0_1s')
        add(f'control effort (Fig. 7): max |{u}| after 0.1 s [V]', _num(value),
            f'well beneath {supply_v:g}', below(value, supply_v))
    lo, hi = m.get('desired_stiffness_min_nm_per_rad'), m.get('desired_stiffness_max_nm_per_rad')
    p_lo, p_hi = PAPER_DESIRED_STIFFNESS
    holds = None
    if lo is not None and hi is not None:
        holds = (abs(lo - p_lo) <= STIFFNESS_RTOL * p_lo
                 and abs(hi - p_hi) <= STIFFNESS_RTOL * p_hi)
    add('desired stiffness sigma(theta_kd), eq (9) [Nm/rad]',
        f'{_num(lo, 4)} .. {_num(hi, 4)}', f'{p_lo:g} .. {p_hi:g}', holds)
    first_sigma = m.get('stiffness_initial_nm_per_rad')
    add('stiffness at x(0), eq (9) [Nm/rad]', _num(first_sigma, 4),
        f'{PAPER_INITIAL_STIFFNESS:g}',
        None if first_sigma is None else
        abs(first_sigma - PAPER_INITIAL_STIFFNESS) <= STIFFNESS_RTOL * PAPER_INITIAL_STIFFNESS,
        '' if first_sigma is None else
        f'eq (9), Table I: sigma(2.15 rad) = {contract.stiffness(2.15):.1f}')
    return rows


def format_paper_claims(rows):
    """paper_claims rows as an aligned text table: claim | measured | paper | holds."""
    head = ('claim (paper, Section IV)', 'measured', 'paper', 'holds')
    text = {True: 'holds', False: 'does not hold', None: 'n/a'}
    table = [head] + [(r['claim'], r['measured'], r['paper'], text[r['holds']]
                       + (f' ({r["note"]})' if r['note'] else '')) for r in rows]
    widths = [max(len(row[i]) for row in table) for i in range(3)]
    return '\n'.join(f'  {a:<{widths[0]}}  {b:<{widths[1]}}  {c:<{widths[2]}}  {d}'
                     for a, b, c, d in table)


def main(args=None):
    """Entry point; `args` are the command-line arguments without the program name."""
    parser = argparse.ArgumentParser(prog='vsj-analyze', description='Metrics and figures '
                                     'from a bag of the VSJ contract topics.')
    parser.add_argument('bag', help='bag directory (or a single .mcap / .db3 file)')
    parser.add_argument('--out', required=True, help='output directory (created if needed)')
    parser.add_argument('--csv', action='store_true',
                        help='also export the time series as CSV')
    parser.add_argument('--wall-time', type=float, metavar='S',
                        help='wall time of the run [s], if measured outside the bag')
    parser.add_argument('--paper-claims', action='store_true',
                        help="also print the run beside the paper's Section IV claims")
    opts = parser.parse_args(args)
    try:
        metrics = analyze(opts.bag, opts.out, csv=opts.csv, wall_time_s=opts.wall_time)
    except AnalyzeError as exc:
        print(f'vsj-analyze: {exc}', file=sys.stderr)
        return 2
    print(f'vsj-analyze: {opts.out}/metrics.json, {len(metrics["figures"])} figures in '
          f'{opts.out}/figures/')
    print(format_table(metrics))
    if opts.paper_claims:
        print(format_paper_claims(paper_claims(metrics)))
    for note in metrics['notes']:
        print(f'  note: {note}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
