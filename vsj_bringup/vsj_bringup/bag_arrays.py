"""Reading a bag of the contract topics into arrays.

`load_bag` reads /vsj/joint_states, /vsj/stiffness, /vsj/ppc/signals and
/vsj/voltage_command of a rosbag2 bag (MCAP or sqlite3, from vsj-record, vsj-demo or
`ros2 bag record`, the nodes in one process or several) into numpy arrays, and matches each
signals row to the state it answered. The signals are read by the labels they carry
(`layout.dim[0].label`), so older or newer label sets work; a bag without signals
(simulator only) gives empty signal arrays. A bag of n joints (the arm: /vsj/stiffness_i,
/vsj/ppc/signals_i) is read one joint at a time (`load_bag(path, joint=i)`), each joint's
arrays in the form of a one-joint bag's.

Time bases: the signals' `t` is time since activation (the controller's clock); the states'
`state_t` are the /vsj/joint_states header stamps (simulation time); the `*_recv` arrays are
the bag's receive times (on the system clock when `receive_clock` is 'system').

See Also
--------
vsj_bringup.bag_metrics : metrics.json content from these arrays.
vsj_bringup.bag_figures : figures from these arrays.
vsj_bringup.analyze : the `vsj-analyze` command.
"""
import numpy as np
import yaml
from rosbags.highlevel import AnyReader

from vsj_msgs_py import bag, contract
from vsj_msgs_py.views import (MessageError, command_from_msg, joint_state_to_arrays,
                               signals_from_msg, stamp_ns)



def joint_count(topics):
    """The number of joints n of a bag's topic names: the largest i with a per-joint topic
    (contract.joint_topic: /vsj/stiffness_i, /vsj/ppc/signals_i) of joint i, 1 without any."""
    n = 1
    for topic in topics:
        for base in contract.PER_JOINT_TOPICS:
            tail = topic[len(base) + 1:] if topic.startswith(base + '_') else ''
            if tail.isdigit() and int(tail) >= 1:
                n = max(n, int(tail))
    return n


class AnalyzeError(RuntimeError):
    """The bag cannot be read (message says why and what to do)."""


def _receive_clock(path):
    """'system' | 'ros' | 'unknown': what the bag's timestamps are (vsj-record custom_data)."""
    meta = path / 'metadata.yaml'
    if not meta.exists():
        return 'unknown'
    info = (yaml.safe_load(meta.read_text()) or {}).get('rosbag2_bagfile_information', {})
    return (info.get('custom_data') or {}).get('vsj_record.receive_clock', 'unknown')


def load_bag(path, joint=1):
    """Read the contract topics of a bag (its directory, or its .mcap / .db3 file:
    `vsj_msgs_py.bag.bag_directory`) into arrays: those of joint `joint` (1..n) of a bag of
    n joints (n: `joint_count` of its topics), each in the form of one joint's bag -- its
    states from /vsj/joint_states (vsj_link_i, ...), its /vsj/stiffness_i and
    /vsj/ppc/signals_i, its two voltages of /vsj/voltage_command -- so that the one-joint
    metrics and figures apply to it unchanged.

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
      rejected {topic: malformed messages}, notes [str], path, joint, joints (n).
    """
    try:
        path = bag.bag_directory(path)
    except bag.BagError as exc:
        raise AnalyzeError(str(exc)) from None
    notes, rejected = [], {}
    raw_states, stiff, sig_rows, commands = [], [], [], []
    try:
        with AnyReader([path], default_typestore=bag.typestore()) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
            n = joint_count(counts)
            if not 1 <= joint <= n:
                raise AnalyzeError(f'joint {joint} of a bag of {n} joint(s): choose 1..{n}')
            stiffness_topic = contract.joint_topic(contract.TOPIC_STIFFNESS, joint, n)
            signals_topic = contract.joint_topic(contract.TOPIC_PPC_SIGNALS, joint, n)
            topics = {contract.TOPIC_JOINT_STATES: contract.TOPIC_JOINT_STATES,
                      stiffness_topic: contract.TOPIC_STIFFNESS,
                      signals_topic: contract.TOPIC_PPC_SIGNALS,
                      contract.TOPIC_VOLTAGE_COMMAND: contract.TOPIC_VOLTAGE_COMMAND}
            xs, es, us = (slice(k * (joint - 1), k * joint) for k in (6, 3, 2))
            conns = [c for c in reader.connections if c.topic in topics
                     and c.msgtype == contract.TOPIC_TYPES[topics[c.topic]]]
            # messages(()) would mean every topic
            for conn, timestamp, raw in (reader.messages(conns) if conns else ()):
                msg = reader.deserialize(raw, conn.msgtype)
                recv = timestamp * 1e-9
                try:
                    if conn.topic == contract.TOPIC_JOINT_STATES:
                        x, effort = joint_state_to_arrays(msg, n)
                        raw_states.append((stamp_ns(msg), recv, x[xs], effort[es]))
                    elif conn.topic == stiffness_topic:
                        stiff.append((recv, msg.data))
                    elif conn.topic == signals_topic:
                        sig_rows.append((recv, signals_from_msg(msg)))
                    else:
                        commands.append((recv, command_from_msg(msg, n)[us]))
                except MessageError:
                    rejected[conn.topic] = rejected.get(conn.topic, 0) + 1
    except AnalyzeError:
        raise
    except Exception as exc:        # rosbags raises several types for unreadable bags
        raise AnalyzeError(f'cannot read bag {path}: {exc}') from None
    if rejected:
        notes.append(f'malformed messages skipped: {rejected}')
    data = {'path': str(path), 'receive_clock': _receive_clock(path), 'topic_counts': counts,
            'rejected': rejected, 'notes': notes, 'joint': joint, 'joints': n}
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
    dt = median_step(stamps_sorted) or 1.0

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


def median_step(t):
    """Median of the positive steps of `t` [s], None without any."""
    d = np.diff(np.asarray(t, dtype=float))
    d = d[d > 0]
    return float(np.median(d)) if len(d) else None
