"""Real-time runs of the loop as a user starts it, measured from a third process.

    from vsj_bringup import rt_run
    res = rt_run.run(60.0, layout='two-process', ppc_params='config/ppc_1khz.yaml')

Layouts: `two-process` (vsj-sim and vsj-ppc, each its own process), `composed`
(vsj-loop: both nodes in one process on one executor, state and command handed over by a
call) and `composed-topics` (vsj-loop --handover topics: the same process, state and command
over their topics). The simulator runs at `rate_hz` in
real time with `hold_until_command` and the chosen `command_timing`; the paper reference
is published from this process (sampled every 10 ms, long enough for the run). With
`long_reference_at`, the same reference is published again at that time as a 10 s stretch
sampled at 1 kHz (10,001 points) followed by the rest of the run: identical values, so the
loop is not disturbed, only the cost of taking a long reference mid-run is measured.

This process only queues raw messages while the loop runs (`raw=True` subscriptions, a few
microseconds each); they are decoded after the run. Measured (`run` returns a dict):
  * the simulator's timing log: periods on time, state-to-command latency, arrival delays;
  * per command (/vsj/sim/command_timing): arrival delay after the sampling instant of the
    latest state, latency after its publication, voltages;
  * per controller step (/vsj/ppc/signals): violations of every loop, time to the first;
    the delay after its sampling instant with which each answered state's command arrived
    (`answer_delays`: the input of `vsj_studies` delay sequences);
  * the controller's diagnostics (references, CPU time its loop thread spent on them);
  * with `host_probe` (default), the host's floor in the same window: a plain sleeping
    probe at `rate_hz` in its own process under the loop's scheduling class
    (`vsj_bringup.host_probe`), started before the nodes and stopped after them, counted
    from activation to the end of the run. Its ticks and the loop's periods are counted
    alike (`host_probe.late_figures`): a period is late when the command of its state
    arrived more than 1 ms after the state's ideal sampling instant k T, or never (a state
    the controller skipped, or a period the simulator caught up without publishing a
    state); a tick when it woke more than 1 ms after its instant k T. At 1 kHz that is the
    complement of "periods on time" with those periods counted late.
    `ratio_to_probe`: the loop's late fraction, its answer-delay p99 and its stalls (count,
    longest) over the probe's late fraction, lateness p99 and stalls; `late_target_met`:
    the loop's late fraction <= LATE_RATIO_TARGET x the probe's. `late_by_steal`
    (`loop_by_steal`): both late fractions over the seconds grouped by the CPU steal the
    probe's /proc/stat samples saw in them (`host_probe.STEAL_CLASSES`); the per-second
    series are in the arrays (`cpu_wall_s`, `cpu_steal_fraction`, ...).

With `observer`, a user's observer of the joint states runs beside the loop in its own
process, under the normal scheduler, started before the nodes and stopped with them
(`OBSERVERS`): `subscriber` a plain rclpy subscriber of /vsj/joint_states (reliable,
depth 10: the rclpy default) that counts what it takes; `record` vsj-record of every
contract topic into a bag in a temporary directory; `live` vsj-live (Foxglove WebSocket on
127.0.0.1, any free port). Runs with and without one, interleaved, show what watching the
loop costs it (`vsj-bench --observers`).
"""
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from vsj_bringup.host_probe import (LATE_S, HostProbe, late_by_steal, late_figures,
                                    late_per_interval, ratio)
from vsj_bringup.procs import bin_path, stop
from vsj_msgs_py import contract

LAYOUTS = ('two-process', 'composed', 'composed-topics')
CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))), 'config')
REFERENCE_DT = 0.01          # [s] spacing of the run's reference points
LONG_DT = 0.001              # [s] spacing of the mid-run reference's first 10 s
LONG_SPAN = 10.0             # [s]
LATE_RATIO_TARGET = 1.5      # the loop's late fraction at most this times the host probe's
OBSERVERS = ('none', 'subscriber', 'record', 'live')

# The plain subscriber: what a user's first script on the state topic looks like. It
# prints how many states it took when interrupted. SIGINT only sets a flag: rclpy's own
# handler raises KeyboardInterrupt wherever the main thread is, and inside take_message
# (C++ calling back into Python) that surfaces as "RuntimeError: Unable to convert call
# argument '0' to Python object", exit code 1 (6 of 100 stops against 0 of 100 with the flag,
# scripts/sigint_race.py: a 5-kHz topic, both cores busy). vsj_msgs_py.env does the same.
PLAIN_SUBSCRIBER = '''
import json, signal, sys
import rclpy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
stop = []
signal.signal(signal.SIGINT, lambda signum, frame: stop.append(signum))
rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
node = rclpy.create_node('vsj_plain_observer')
count = [0]
node.create_subscription(JointState, sys.argv[1], lambda m: count.__setitem__(0, count[0] + 1), 10)
while rclpy.ok() and not stop:
    rclpy.spin_once(node, timeout_sec=0.1)
print(json.dumps({'states': count[0]}), flush=True)
'''


def observer_command(kind, workdir):
    """The command line of observer `kind` (one of OBSERVERS but 'none'), writing what it
    writes under `workdir`."""
    if kind == 'subscriber':
        return [sys.executable, '-c', PLAIN_SUBSCRIBER, contract.TOPIC_JOINT_STATES]
    if kind == 'record':
        return [bin_path('vsj-record'), '-o', os.path.join(workdir, 'bag')]
    if kind == 'live':
        return [bin_path('vsj-live'), '--host', '127.0.0.1', '--port', '0']
    raise ValueError(f'observer {kind!r}: one of {", ".join(OBSERVERS)}')


def _observer_result(kind, proc, workdir):
    """What a stopped observer reports: its exit code, the states the plain subscriber
    took, the size of the recorder's bag [bytes] and its messages per topic."""
    out = {'kind': kind, 'returncode': proc.returncode}
    with open(os.path.join(workdir, 'stdout'), encoding='utf-8', errors='replace') as fh:
        text = fh.read()
    if kind == 'subscriber':
        try:
            out['states'] = json.loads(text.strip().splitlines()[-1])['states']
        except (IndexError, ValueError, KeyError):
            out['states'] = None
    if kind == 'record':
        from rosbags.rosbag2 import Reader
        bag = os.path.join(workdir, 'bag')
        out['bag_bytes'] = sum(os.path.getsize(os.path.join(d, f))
                               for d, _, files in os.walk(bag) for f in files)
        try:
            with Reader(bag) as reader:
                out['bag_messages'] = {c.topic: c.msgcount for c in reader.connections}
        except Exception as exc:            # noqa: BLE001 - reported, the run still counts
            out['bag_error'] = str(exc)
    return out


def _commands(layout, ppc_params, rate_hz, command_timing, log, executor, rt_priority,
              extra_sim=()):
    rt = ['--rt-priority', str(rt_priority)] if rt_priority else []
    sim_args = ['-p', 'mode:=realtime', '-p', f'rate_hz:={float(rate_hz)}', '-p',
                'hold_until_command:=true', '-p', f'command_timing:={command_timing}', '-p',
                f'timing_log:={log}', *extra_sim]
    if layout == 'two-process':
        return [[bin_path('vsj-sim'), '--executor', executor, *rt, '--ros-args', *sim_args],
                [bin_path('vsj-ppc'), '--executor', executor, *rt, '--ros-args',
                 '--params-file', ppc_params]]
    if layout in ('composed', 'composed-topics'):
        handover = 'direct' if layout == 'composed' else 'topics'
        return [[bin_path('vsj-loop'), '--executor', executor, *rt, '--ppc-params', ppc_params,
                 '--handover', handover, '--ros-args', *sim_args]]
    raise ValueError(f'layout {layout!r}: one of {LAYOUTS}')


def controller_subscribed(node, controller='vsj_ppc'):
    """Whether the node named `controller` subscribes to the reference topic (as `node`
    sees the graph): its subscription, not any subscriber's, decides when a volatile
    reference can be published."""
    return any(info.node_name == controller
               for info in node.get_subscriptions_info_by_topic(contract.TOPIC_REFERENCE))


def _reference_msg(tau_from, tau_to, stamp_ns=0, dense_s=0.0):
    """The paper reference on [tau_from, tau_to] [s] of controller time (times from start
    = tau), every LONG_DT over the first dense_s, then every REFERENCE_DT."""
    from vsj_msgs_py.views import trajectory_msg
    from vsj_ppc_ros.profiles import paper_reference
    from vsj_ppc_ros.reference import sample_points

    dense = np.arange(tau_from, min(tau_from + dense_s, tau_to), LONG_DT) if dense_s else []
    start = dense[-1] + LONG_DT if len(dense) else tau_from
    t = np.concatenate([dense, np.arange(start, tau_to + REFERENCE_DT, REFERENCE_DT)])
    pos, vel = sample_points(paper_reference, t)
    return trajectory_msg(t, pos[:, 0], pos[:, 1], vel[:, 0], vel[:, 1], stamp_ns_=stamp_ns)


def node_reference(until_s):
    """The run's first reference as the controller holds it: the message `run` publishes,
    serialized and read back by the controller's own reader (a C1 Hermite Trajectory,
    start 0) -- what an offline replay must follow to reproduce the run."""
    from rclpy.serialization import serialize_message

    from vsj_msgs_py.trajectory_cdr import trajectory_arrays_from_cdr
    from vsj_ppc_ros.reference import Trajectory, outputs_from_joints

    _, names, times, pos, vel = trajectory_arrays_from_cdr(
        serialize_message(_reference_msg(0.0, until_s)))
    return Trajectory(0.0, times, *outputs_from_joints(names, pos, vel))


def node_reference_sampler(until_s):
    """`node_reference(until_s)` as a batch reference: t (S,) [s] -> (q_d, theta_kd, ...)
    arrays, each point sampled as the node samples it."""
    traj = node_reference(until_s)

    def reference(t):
        t = np.atleast_1d(t)
        return tuple(np.array(v) for v in zip(*(traj.sample(ti) for ti in t)))

    return reference


class _Collector:
    """Raw subscriptions and the reference publisher, spun on a thread of this process."""

    def __init__(self, context, want_states):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from trajectory_msgs.msg import JointTrajectory

        from vsj_msgs_py import qos

        self.node = Node('vsj_rt_run', context=context)
        self.raw = {'timing': [], 'signals': [], 'states': [], 'diag': []}
        subs = [('timing', Float64MultiArray, contract.TOPIC_COMMAND_TIMING),
                ('signals', Float64MultiArray, contract.TOPIC_PPC_SIGNALS),
                ('diag', DiagnosticArray, contract.TOPIC_DIAGNOSTICS)]
        if want_states:
            subs.append(('states', JointState, contract.TOPIC_JOINT_STATES))
        for key, typ, topic in subs:
            sink = self.raw[key]
            self.node.create_subscription(typ, topic, lambda raw, s=sink: s.append(raw),
                                          qos.TOPIC_QOS[topic], raw=True)
        self.pub_ref = self.node.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                                  qos.REFERENCE_QOS)


def _decode(raw, typ):
    from rclpy.serialization import deserialize_message
    return [deserialize_message(r, typ) for r in raw]


def _ppc_diag(diag_msgs):
    """Latest key/values of the controller's diagnostics status."""
    values = {}
    for m in diag_msgs:
        for st in m.status:
            if st.hardware_id == 'vsj_ppc':
                values = {kv.key: kv.value for kv in st.values}
    return values


def _first_t0(diag_msgs):
    """The stamp [s] of the controller's first activation (its diagnostics' first_t0_ns;
    None: not reported yet): the origin of the run's steps and of its start-on-receipt
    reference (a re-arm moves the law's t0_s, not this)."""
    for m in reversed(diag_msgs):
        v = _ppc_diag([m]).get('first_t0_ns')
        if v not in (None, 'None'):
            return int(v) * 1e-9
    return None


def _activation_t0(col):
    """The first activation's stamp [s] the controller's diagnostics report so far (None:
    none yet)."""
    from diagnostic_msgs.msg import DiagnosticArray

    return _first_t0(_decode(list(col.raw['diag']), DiagnosticArray))


def _signals_arrays(msgs):
    if not msgs:
        return np.zeros((0, len(contract.PPC_SIGNAL_LABELS))), list(contract.PPC_SIGNAL_LABELS)
    labels = [d.label for d in msgs[0].layout.dim] or list(contract.PPC_SIGNAL_LABELS)
    labels = labels if len(labels) == len(msgs[0].data) else list(contract.PPC_SIGNAL_LABELS)
    return np.array([m.data for m in msgs if len(m.data) == len(labels)]), labels


def answer_delays(signals, labels, timing, t0_s, dt_s, window_s=1.0):
    """Per controller step, the delay [s] after its state's sampling instant with which its
    command reached the simulator (inf: not found).

    signals: (S, L) rows of /vsj/ppc/signals in order (t = tau since activation or re-arm,
    u_m, u_k); timing: (C, 5) rows of /vsj/sim/command_timing in arrival order; t0_s: the
    first activation's stamp [s]. Both streams are in the controller's order (one publisher
    each, reliable), so they are matched in order: step i takes the next unmatched timing row
    that carries its voltages (exact floats: the command is the step's output; rows of
    commands without a step, such as 0 V ones, are skipped; voltages that repeat, as at the
    rails, only between the steps of voltages that do not). The arrival is the row's latest
    state stamp + its delay; a match more than `window_s` after the step's state (or a
    period before it) is not an answer (inf).

    Steps are indexed on the grid since the first activation. tau restarts at each re-arm and
    the signals do not carry the re-arm's stamp, so a re-armed segment is anchored by its
    arrivals: its first state is placed at the latest grid instant that its own arrivals and
    the segments after it allow (every state published before its answer arrived, each
    segment after the one before it). A re-armed segment's delays are thus a lower bound,
    exact when one of its steps, or of a segment soon after it, was answered within its own
    period (the rule in a loop that keeps up; a broken loop with re-arms every few steps
    reads somewhat better than it was). A simulator with
    `sampling: wake` stamps each state when its tick woke, late by [0, dt) after the grid
    instant: a segment's steps are its `grid_steps`, and a delay is the arrival - the
    step's stamp (in a re-armed segment, whose wake-up phase is unknown, on its grid).

    Returns (k (S,) step index since the first activation, delay (S,) [s]).
    """
    from bisect import bisect_left

    i_m, i_k = labels.index('u_m'), labels.index('u_k')
    tau = signals[:, labels.index('t')]
    n = len(signals)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(tau) <= 0) + 1, [n]]).astype(int)
    # On the step grid (stamps are ~1e9 s: as floats they resolve only 0.2 us): the arrival
    # is k_latest dt + its delay after state k_latest.
    k_latest = np.round((timing[:, 0] - t0_s) / dt_s).astype(np.int64)
    arrival = timing[:, 0] + timing[:, 1] - t0_s            # [s] since the first activation
    rows, steps = {}, {}
    for jj, pair in enumerate(zip(timing[:, 3].tolist(), timing[:, 4].tolist())):
        rows.setdefault(pair, []).append(jj)
    pairs = list(zip(signals[:, i_m].tolist(), signals[:, i_k].tolist()))
    for i, pair in enumerate(pairs):
        steps.setdefault(pair, []).append(i)
    # Anchors: voltages that occur once in each stream (in order); a repeated pair (the
    # rails, a held output) is matched only between the anchors around its step, so a
    # missing row cannot make it take a much later one.
    anchor = np.full(n, -1, dtype=np.int64)
    last = -1
    for pair, idx in steps.items():
        if len(idx) == 1 and len(rows.get(pair, ())) == 1:
            anchor[idx[0]] = rows[pair][0]
    for i in np.flatnonzero(anchor >= 0):
        if anchor[i] <= last:
            anchor[i] = -1
        else:
            last = anchor[i]
    next_row = np.full(n + 1, len(timing), dtype=np.int64)
    for i in range(n - 1, -1, -1):
        next_row[i] = anchor[i] if anchor[i] >= 0 else next_row[i + 1]
    match = np.full(n, -1, dtype=np.int64)
    j = 0
    for i, pair in enumerate(pairs):
        if anchor[i] >= 0:
            match[i] = j = anchor[i]
            j += 1
            continue
        same = rows.get(pair, ())
        p = bisect_left(same, j)
        if p < len(same) and same[p] < next_row[i + 1]:
            match[i] = j = same[p]
            j += 1
    segs = list(zip(starts[:-1].tolist(), starts[1:].tolist()))
    k_ins = [grid_steps(tau[a:b], dt_s) for a, b in segs]
    # Upper bound of each segment's first grid step: every state precedes its answer.
    upper = []
    for (a, b), (k_in, _) in zip(segs, k_ins):
        got = match[a:b] >= 0
        upper.append(int(np.min(k_latest[match[a:b][got]] - k_in[got])) if got.any()
                     else None)
    # The latest placement the bounds allow, each segment before the next (backward), then
    # after the one before it where the bounds contradict that (forward); the first
    # segment starts at the activation.
    base = [0] * len(segs)
    nxt = None
    for s in range(len(segs) - 1, 0, -1):
        cands = [c for c in (upper[s], nxt) if c is not None]
        base[s] = min(cands) if cands else None
        nxt = None if base[s] is None else base[s] - int(k_ins[s - 1][0][-1]) - 1
    k = np.zeros(n, dtype=np.int64)
    delay = np.full(n, np.inf)
    for s, ((a, b), (k_in, on_grid)) in enumerate(zip(segs, k_ins)):
        if s:
            after = int(k[a - 1]) + 1
            base[s] = after if base[s] is None else max(base[s], after)
        k[a:b] = base[s] + k_in
        m = match[a:b]
        got = m >= 0
        stamp = tau[a:b] if s == 0 and not on_grid else k[a:b] * dt_s
        d = np.full(b - a, np.inf)
        d[got] = (((k_latest[m[got]] - k[a:b][got]) * dt_s + timing[m[got], 1]) if on_grid
                  else arrival[m[got]] - stamp[got])
        d[(d < -dt_s) | (d > window_s)] = np.inf
        delay[a:b] = d
    return k, delay


def _answer(signals, labels, timing, t0_s, dt_s):
    """`answer_delays`, or None for a run without steps, commands or an activation."""
    if len(signals) and len(timing) and np.isfinite(t0_s):
        return answer_delays(signals, labels, timing, t0_s, dt_s)
    return None


def grid_steps(t_s, dt_s):
    """Step indices on the period dt_s [s] of samples at times t_s [s] since the first
    (t_s[0] = 0), and whether they are on the grid.

    On the grid (sampling: grid), round(t / dt). Samples taken when a tick woke (sampling:
    wake) are late by [0, dt) after their grid instants and never early: the grid's phase
    is the one that makes their mean lateness smallest (to 1 us, over a histogram of the
    phases t mod dt), and a sample's step is the number of grid instants since the first
    sample's.
    """
    t = np.asarray(t_s, dtype=float)
    steps = t / dt_s
    if len(t) == 0 or np.all(np.abs(steps - np.round(steps)) < 1e-6):
        return np.round(steps).astype(np.int64), True
    bins = max(int(round(dt_s / 1e-6)), 1)
    width = dt_s / bins
    counts = np.bincount(np.minimum((np.mod(t, dt_s) / width).astype(np.int64), bins - 1),
                         minlength=bins)
    lateness = np.arange(bins)
    mean_late = [np.dot(np.roll(counts, -shift), lateness) for shift in range(bins)]
    phase = (int(np.argmin(mean_late)) - 1) * width        # one bin early: none is before it
    k = np.floor((t - phase) / dt_s)
    return (k - np.floor((t[0] - phase) / dt_s)).astype(np.int64), False


def _step_time(signals, labels, dt_s, k=None):
    """The time [s] since the first activation of each controller step: k dt_s with k the
    steps' grid index (`answer_delays`' k, which places re-armed segments by their
    arrivals), or, with k None, `run_time` (through re-arms, the 0 V periods between them
    not counted: optimistic for a loop that re-arms often)."""
    from vsj_studies.delay_study import run_time

    if k is not None:
        return np.asarray(k, dtype=float) * dt_s
    return run_time(signals[:, labels.index('t')])[0]


def _first_violations(signals, labels, t):
    """Per loop, the time [s] (`_step_time`) of its first violation (None: held)."""
    out = {}
    for loop in contract.PPC_LOOPS:
        hit = np.flatnonzero(signals[:, labels.index(f'violated_{loop}')] > 0.5)
        out[loop] = float(t[hit[0]]) if len(hit) else None
    return out


def run(seconds, layout='two-process', ppc_params=None, rate_hz=1000.0,
        command_timing='arrival', long_reference_at=None, executor='events', rt_priority=0,
        want_states=False, settle_s=3.0, host_probe=True, observer='none', sampling='grid'):
    """One real-time run; see the module docstring. Returns a dict (JSON-able) and, under
    the key 'arrays', the per-step arrays (not JSON-able; pop it before dumping).
    `host_probe`: measure the host's floor beside the run (`HostProbe` at `rate_hz` and
    `rt_priority`); `observer`: one of OBSERVERS beside the loop (its result under the key
    'observer'); `sampling`: the simulator's (grid or wake, vsj_sim_ros.timing)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    ppc_params = ppc_params or os.path.join(CONFIG_DIR, 'ppc_1khz.yaml')
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    log = tempfile.NamedTemporaryFile(suffix='.json', delete=False).name
    errlog = tempfile.TemporaryFile()
    if observer not in OBSERVERS:
        raise ValueError(f'observer {observer!r}: one of {", ".join(OBSERVERS)}')
    workdir = tempfile.TemporaryDirectory(prefix='vsj_rt_run_')
    probe = HostProbe(rate_hz, rt_priority).start() if host_probe else None
    procs, watcher = [], None
    try:
        if observer != 'none':
            with open(os.path.join(workdir.name, 'stdout'), 'wb') as out:
                watcher = subprocess.Popen(observer_command(observer, workdir.name),
                                           stdout=out, stderr=errlog)
            procs.append(watcher)
        procs += [subprocess.Popen(c, stdout=subprocess.DEVNULL, stderr=errlog) for c in
                  _commands(layout, ppc_params, rate_hz, command_timing, log, executor,
                            rt_priority, ('-p', f'sampling:={sampling}'))]
    except BaseException:
        stop(procs)
        workdir.cleanup()
        if probe is not None:
            probe.stop()
        raise
    context = rclpy.Context()
    rclpy.init(context=context)
    col = _Collector(context, want_states)
    ex = EventsExecutor(context=context)     # ~4x the Python executor's throughput
    ex.add_node(col.node)
    stop_spin = threading.Event()

    def spin():
        while not stop_spin.is_set():
            ex.spin_once(timeout_sec=0.05)
    th = threading.Thread(target=spin, daemon=True)
    th.start()
    dt = 1.0 / rate_hz
    res = {'layout': layout, 'seconds': seconds, 'rate_hz': rate_hz,
           'command_timing': command_timing, 'ppc_config': os.path.basename(ppc_params),
           'executor': executor, 'rt_priority': rt_priority, 'observer': {'kind': observer},
           'sampling': sampling}
    try:
        # Wait for the controller to subscribe (an observer may subscribe first; the
        # reference is volatile), publish the run's reference.
        deadline = time.monotonic() + 30.0
        while not controller_subscribed(col.node) and time.monotonic() < deadline:
            time.sleep(0.05)
        col.pub_ref.publish(_reference_msg(0.0, seconds + settle_s + 5.0))
        res['reference_until_s'] = seconds + settle_s + 5.0
        t_start = time.monotonic()
        while not col.raw['signals'] and time.monotonic() - t_start < 30.0:
            time.sleep(0.01)
        res['activated'] = bool(col.raw['signals'])
        t_act = time.monotonic()
        if probe is not None:
            probe.begin()
        if long_reference_at is not None:
            time.sleep(max(0.0, long_reference_at - (time.monotonic() - t_act)))
            t0_text = _ppc_diag(_decode(col.raw['diag'][-3:], DiagnosticArray)).get(
                'first_t0_ns')
            t0_ns = int(t0_text) if t0_text not in (None, 'None') else 0
            tau = time.monotonic() - t_act
            msg = _reference_msg(tau, seconds + settle_s + 5.0, stamp_ns=t0_ns,
                                 dense_s=LONG_SPAN)
            res['long_reference'] = {'at_s': tau, 'points': len(msg.points)}
            col.pub_ref.publish(msg)
        time.sleep(max(0.0, seconds - (time.monotonic() - t_act)))
        # The answer delays need the controller's t0, from its diagnostics (one per
        # diagnostics_period on its steady clock): a controller that could not keep up may
        # not have sent one since it activated. Wait a little for it rather than drop them.
        deadline = time.monotonic() + 5.0
        while res['activated'] and not _activation_t0(col) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        if probe is not None:
            probe.end()
        stop(procs)
        stop_spin.set()
        th.join(2.0)
        probe_error = None
        if probe is not None:
            try:
                probe.stop()
            except RuntimeError as exc:        # the run's own figures still count
                probe_error = str(exc)
    try:
        with open(log, encoding='utf-8') as fh:
            res['sim_timing'] = json.load(fh)
    except (OSError, ValueError) as exc:
        res['sim_timing'] = {'error': str(exc)}
    finally:
        if os.path.exists(log):
            os.unlink(log)
    if watcher is not None:
        res['observer'] = _observer_result(observer, watcher, workdir.name)
    workdir.cleanup()
    errlog.seek(0)
    res['stderr_tail'] = errlog.read().decode('utf-8', 'replace')[-2000:]
    timing = np.array([m.data for m in _decode(col.raw['timing'], Float64MultiArray)
                       if len(m.data) == 5]).reshape(-1, 5)
    signals, labels = _signals_arrays(_decode(col.raw['signals'], Float64MultiArray))
    diag_msgs = _decode(col.raw['diag'], DiagnosticArray)
    diag = _ppc_diag(diag_msgs)
    first = _first_t0(diag_msgs)
    if first is not None:
        diag['t0_s'] = first
    ex.shutdown()
    col.node.destroy_node()
    rclpy.try_shutdown(context=context)
    res['ppc'] = {k: diag.get(k) for k in ('references', 'reference_loop_cpu_max_us',
                                             'reference_parse_max_ms', 'violations_total',
                                             'stale_states', 'activations', 't0_s', 't0_ns',
                                             'violations_on_late_states',
                                             'violations_after_skipped_periods',
                                             'reentries', 'entry_stages')}
    t0_text = diag.get('t0_s')          # 'None' (text) until the controller activated
    t0_s = float(t0_text) if t0_text not in (None, 'None') else float('nan')
    answer = _answer(signals, labels, timing, t0_s, dt)
    res.update(summary(signals, labels, timing, t0_s, dt, answer,
                       spec=output_spec_of(ppc_params)))
    arrays = {'timing': timing, 'signals': signals, 'labels': np.array(labels)}
    if probe is not None:
        res.update(beside_probe(res, probe.summary()) if probe_error is None else
                   {'host_probe': {'error': probe_error}})
        iv = probe.intervals() if probe_error is None else None
        if iv is not None:
            arrays.update({f'cpu_{k}': v for k, v in iv.items()})
            if answer is not None:
                res['late_by_steal'] = loop_by_steal(answer, t0_s, dt, iv)
    if answer is not None:
        arrays['answer_step'], arrays['answer_delay_s'] = answer
    if want_states:
        from vsj_msgs_py.views import joint_state_to_arrays, stamp_ns
        st = _decode(col.raw['states'], JointState)
        arrays['state_stamp'] = np.array([stamp_ns(m) * 1e-9 for m in st])
        arrays['x'] = np.array([joint_state_to_arrays(m)[0] for m in st]).reshape(-1, 6)
        arrays['effort'] = np.array([joint_state_to_arrays(m)[1] for m in st]).reshape(-1, 3)
    arrays['t0_s'] = t0_s
    arrays['reference_until_s'] = res.get('reference_until_s', float('nan'))
    res['arrays'] = arrays
    return res


def output_spec_of(ppc_params):
    """{output loop: (rho_0, rho_inf [rad], l [1/s])} of a controller params file: the
    specified output funnels (eq 2 from the first activation) a run is judged against."""
    from vsj_ppc_ros.law import PPCParams

    loops = PPCParams.from_yaml(ppc_params).loops
    return {k: (float(loops[k].rho_0), float(loops[k].rho_inf), float(loops[k].l))
            for k in contract.PPC_OUTPUT_LOOPS}


def within_spec(signals, labels, dt_s, spec, k=None):
    """How the output errors of a run's controller steps kept to the specified funnels
    `spec` (`output_spec_of`), on the time since the first activation (`_step_time` of k).
    Returns the share of steps with every |e_i| <= rho_i(t), and the excursions (runs of
    steps outside): count, longest and total [s] (steps x dt_s). The errors are the
    controller's (measured outputs)."""
    if not len(signals):
        return {}
    return _within_spec(signals, labels, dt_s, spec, _step_time(signals, labels, dt_s, k))


def inside_spec(signals, labels, dt_s, spec, k=None):
    """Per step, whether every output error is within its specified funnel (`within_spec`'s
    steps, as a (n,) bool array)."""
    return _inside(signals, labels, spec, _step_time(signals, labels, dt_s, k))


def _inside(signals, labels, spec, t):
    """Per step at the times t [s] since the first activation: every |e_i| <= rho_i(t)."""
    from vsj_ppc_ros.equations import performance

    inside = np.ones(len(t), dtype=bool)
    for loop, (rho_0, rho_inf, lam) in spec.items():
        inside &= (np.abs(signals[:, labels.index(f'e_{loop}')])
                   <= performance(t, rho_0, rho_inf, lam))
    return inside


def _runs(mask):
    """(first, end) step indices of the runs of True in the bool array `mask` (end: one past
    the run's last step)."""
    edges = np.diff(np.concatenate(([0], np.asarray(mask).astype(int), [0])))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def _within_spec(signals, labels, dt_s, spec, t):
    """`within_spec` of steps at the times t [s] since the first activation."""
    return spec_figures(_inside(signals, labels, spec, t), dt_s)


def spec_figures(inside, dt_s):
    """`within_spec`'s figures from its per-step mask `inside` (`inside_spec`), steps dt_s
    [s] apart."""
    first, end = _runs(~inside)
    lengths = end - first
    return {'outputs_within_spec_fraction': float(inside.mean()),
            'output_excursions': int(len(lengths)),
            'longest_output_excursion_s': float(lengths.max() * dt_s) if len(lengths) else 0.0,
            'outputs_outside_spec_s': float(lengths.sum() * dt_s)}


def summary(signals, labels, timing, t0_s, dt_s, answer=None, spec=None):
    """Item-6 figures of one run from its arrays; answer: `answer_delays`' result if already
    computed (else computed here); spec: the output funnels to judge it by (`within_spec`)."""
    out = {'steps': int(len(signals))}
    if answer is None:
        answer = _answer(signals, labels, timing, t0_s, dt_s)
    t = (_step_time(signals, labels, dt_s, answer[0] if answer is not None else None)
         if len(signals) else None)
    if spec is not None and t is not None:
        out.update(_within_spec(signals, labels, dt_s, spec, t))
    if len(timing):
        d = timing[:, 1]
        lat = timing[:, 2]
        out['arrival_delay_us'] = {f'p{p}': float(np.percentile(d, p) * 1e6)
                                   for p in (50, 90, 99, 99.9)}
        out['arrival_delay_us']['max'] = float(d.max() * 1e6)
        out['arrival_delay_hist'] = _hist(d * 1e6)
        out['latency_us'] = {'p50': float(np.percentile(lat, 50) * 1e6),
                             'p99': float(np.percentile(lat, 99) * 1e6),
                             'max': float(lat.max() * 1e6)}
    if len(signals):
        minutes = max(len(signals) * dt_s / 60.0, 1e-9)
        viol_steps = {loop: int(np.sum(signals[:, labels.index(f'violated_{loop}')] > 0.5))
                      for loop in contract.PPC_LOOPS}
        out['violation_steps'] = viol_steps
        out['violations_per_minute'] = sum(viol_steps.values()) / minutes
        out['first_violation_s'] = _first_violations(signals, labels, t)
        held = [v for k, v in out['first_violation_s'].items() if v is not None]
        out['time_to_first_violation_s'] = min(held) if held else None
        out['outputs_held'] = all(out['first_violation_s'][k] is None
                                  for k in ('q', 'theta_k'))
        if answer is not None:
            k, d = answer
            fin = np.isfinite(d)
            out['answered_fraction'] = float(fin.mean())
            out['on_time_fraction'] = float(np.mean(d < dt_s))
            out['loop_late'] = late_figures(period_delays(k, d), dt_s)
            if fin.any():
                out['answer_delay_us'] = {f'p{p}': float(np.percentile(d[fin], p) * 1e6)
                                          for p in (50, 99, 99.9)}
                out['answer_delay_us']['max'] = float(d[fin].max() * 1e6)
    return out


def command_holds(seq, dt_s):
    """The plant's command holds of a delay sequence `seq` [s] per period (`period_delays`;
    inf: never answered): (start, length) [s] of the times between consecutive command
    arrivals k dt_s + seq[k]."""
    seq = np.asarray(seq, dtype=float)
    fin = np.isfinite(seq)
    arrivals = np.sort(np.flatnonzero(fin) * dt_s + seq[fin])
    return arrivals[:-1], np.diff(arrivals)


def outside_after_long_holds(outside, seq, dt_s, bound_s, lookback_s=0.5):
    """The share of the steps `outside` (bool per period) that are in excursions (runs of
    steps outside) with a command hold (`command_holds` of `seq`) longer than `bound_s` [s]
    ending at most `lookback_s` [s] before the excursion's first step or later, and starting
    before it. NaN when no step is outside."""
    start, length = command_holds(seq, dt_s)
    hold_end = start + length
    first, last = _runs(outside)
    if not len(first):
        return float('nan')
    steps = 0
    for a, b in zip(first, last):
        ts = a * dt_s
        lo, hi = np.searchsorted(hold_end, ts - lookback_s), np.searchsorted(start, ts, 'right')
        if hi > lo and length[lo:hi].max() > bound_s:
            steps += b - a
    return steps / int(np.sum(outside))


def period_delays(k, delay_s):
    """Per period since activation (0..max k), the answer delay [s] of its state (`k`,
    `delay_s`: `answer_delays`); inf for a period without an answered state (skipped by the
    controller, or caught up by the simulator without a state)."""
    seq = np.full(int(k.max()) + 1 if len(k) else 0, np.inf)
    seq[k] = delay_s
    return seq


def loop_late_per_interval(seq, t0_s, dt_s, wall_s):
    """The loop's periods and late fraction per /proc/stat interval: `seq` the answer delay
    [s] per period (`period_delays`; period k at t0_s + k dt_s on the system clock), `wall_s`
    the intervals' bounds (`HostProbe.intervals`, interval i = [wall_s[i], wall_s[i+1])).
    Returns (n, late): (I,) periods in each interval and their fraction late as
    `late_figures` counts it (NaN: none)."""
    seq = np.asarray(seq, dtype=float)
    return late_per_interval(t0_s + np.arange(len(seq)) * dt_s, seq > LATE_S, wall_s)


def loop_by_steal(answer, t0_s, dt_s, intervals):
    """`host_probe.late_by_steal` of a run: its periods (`period_delays` of `answer`) in the
    probe's /proc/stat `intervals` (`loop_late_per_interval`)."""
    n, late = loop_late_per_interval(period_delays(*answer), t0_s, dt_s, intervals['wall_s'])
    return late_by_steal(intervals['steal_fraction'], late, intervals['probe_late_fraction'], n)


def beside_probe(res, probe):
    """The host probe's figures of the run's window and the loop's beside them: keys
    `host_probe` (`HostProbe.summary`), `ratio_to_probe` and `late_target_met` (None without
    the loop's figures) of the module docstring, from a run's summary `res`."""
    loop = res.get('loop_late') or {}
    answer_p99_ms = (res.get('answer_delay_us') or {}).get('p99', float('nan')) * 1e-3
    ratios = {'late_fraction': ratio(loop.get('late_fraction'), probe['late_fraction']),
              'answer_delay_p99': ratio(answer_p99_ms, probe['lateness_ms']['p99']),
              'stalls': ratio(loop.get('stalls'), probe['stalls']),
              'longest_stall': ratio(loop.get('longest_stall_ms'), probe['longest_stall_ms'])}
    met = (bool(loop['late_fraction'] <= LATE_RATIO_TARGET * probe['late_fraction'])
           if loop else None)
    return {'host_probe': probe, 'ratio_to_probe': ratios, 'late_target_met': met}


def _hist(values_us, edges_us=(0, 100, 200, 300, 400, 500, 600, 800, 1000, 2000, 5000,
                               10000, 1e12)):
    counts, _ = np.histogram(values_us, bins=np.asarray(edges_us, dtype=float))
    return {'edges_us': [float(e) for e in edges_us[:-1]] + ['inf'],
            'counts': counts.tolist()}


def save_arrays(res, path):
    """Write the run's arrays (res['arrays']) to an .npz for the studies, with
    `answer_delay` (per step since activation, inf where no command matched: the input of
    vsj_studies.delays.DelayModel) and `rate_hz`."""
    a = dict(res['arrays'])
    labels = [str(x) for x in a['labels']]
    dt = 1.0 / res['rate_hz']
    answer = (a.pop('answer_step'), a.pop('answer_delay_s')) if 'answer_step' in a else None
    if answer is None:
        answer = _answer(a['signals'], labels, a['timing'], a['t0_s'], dt)
    seq = period_delays(*answer) if answer is not None else np.zeros(0)
    np.savez_compressed(path, answer_delay=seq, rate_hz=res['rate_hz'], **a)
