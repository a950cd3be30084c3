"""Fault injection across processes: a controller or a simulator process dies (SIGKILL) and
is restarted; invalid start-up parameters through the console scripts (--params-file);
runtime set_parameters over the ROS services of running nodes.

The nodes run as `.venv/bin/vsj-sim`, `vsj-ppc`, `vsj-reference` (the EventsExecutor, their
default); this process watches the wire (faultutil.Monitor) and serves the reference to
every controller that appears (faultutil.ReferencePublisher).
"""
import concurrent.futures
import math
import subprocess
import time

import numpy as np
import pytest
import rclpy
import yaml
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from claims import paper_10khz_ratio
from faultutil import (CONFIG, IDX, PAPER_10KHZ, TUNED_1KHZ, Monitor, ReferencePublisher,
                       max_abs_ratio, realtime_config, spin_serving, watchdog_delay)
from rosutil import ros_executor, spin_future
from vsj_bringup.harness import paper_trajectory_msg
from vsj_bringup.procs import bin_path, stop
from vsj_msgs_py import contract
from vsj_msgs_py.env import close_executor, make_executor
from vsj_ppc_ros.reference_node import PROFILES
from vsj_sim_ros.model import PAPER_INITIAL_STATE

RT_RATE, RT_VLIM, RT_PPC, RT_TUNED = realtime_config()
X0 = PAPER_INITIAL_STATE


def _start(tmp_path, name, args):
    log = open(tmp_path / f'{name}.log', 'w')
    return subprocess.Popen([bin_path(args[0])] + args[1:], stdout=log,
                            stderr=subprocess.STDOUT)


def _why(tmp_path, watcher, name, lines=12):
    """What a controller process `name` that did not run left: the latest controller
    diagnostics this process holds, the references sent, and the end of its log."""
    diag = watcher.monitor.diag_of('PPC')
    keys = ('active', 'have_state', 'have_reference', 'states', 'stale_states', 'entry_stages',
            'activation_entries', 'references')
    log = (tmp_path / f'{name}.log').read_text(errors='replace').splitlines()[-lines:]
    return (f'{name}: diagnostics {({k: diag[k] for k in keys if k in diag})}, references '
            f'sent {watcher.reference.sent}; its log ends:\n' + '\n'.join(log))


def _sim_cmd(mode, rate, vlim, extra=()):
    return ['vsj-sim', '--ros-args', '--params-file', f'{CONFIG}/compact_vsa.yaml',
            '-p', f'mode:={mode}', '-p', f'rate_hz:={rate}', '-p', f'voltage_limit:={vlim}',
            '-p', 'diagnostics_period:=0.1', *extra]


def _ppc_cmd(params_file, vlim, sim_time, extra=()):
    return ['vsj-ppc', '--ros-args', '--params-file', params_file,
            '-p', f'voltage_limit:={vlim}', '-p', f'use_sim_time:={str(sim_time).lower()}',
            '-p', 'diagnostics_period:=0.1', *extra]


class Watcher:
    """This process's side: a monitor and a reference publisher in one executor."""

    def __init__(self, reference_s=30.0):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = make_executor('events', self.context)
        self.monitor = Monitor(self.context)
        self.reference = ReferencePublisher(self.context, paper_trajectory_msg(reference_s))
        for node in (self.monitor, self.reference):
            self.executor.add_node(node)

    def spin_until(self, condition, timeout_s):
        return spin_serving(self.executor, self.reference, condition, timeout_s)

    def spin_until_quiet(self, count, quiet_s, timeout_s):
        """Spin until `count()` has not changed for `quiet_s` [s] (True) or `timeout_s` [s]
        has passed (False)."""
        deadline = time.monotonic() + timeout_s
        last, since = count(), time.monotonic()

        def quiet():
            nonlocal last, since
            now, n = time.monotonic(), count()
            if n != last:
                last, since = n, now
            return now - since >= quiet_s

        return self.spin_until(quiet, max(0.0, deadline - time.monotonic()))

    def close(self):
        close_executor(self.executor, self.context)


@pytest.fixture
def watcher():
    w = Watcher()
    try:
        yield w
    finally:
        w.close()


def _rows_of_runs(rows):
    """Split signals rows into the runs of successive activations (t restarts at 0)."""
    starts = list(np.flatnonzero(rows[:, IDX['t']] == 0.0)) + [len(rows)]
    return [rows[a:b] for a, b in zip(starts[:-1], starts[1:])]


def _ppc_params_file(tmp_path, params):
    """A params file: the tuned one if given, else the paper's with overrides."""
    doc = yaml.safe_load(open(f'{CONFIG}/ppc_paper.yaml'))
    for key, value in params.items():
        node = doc['vsj_ppc']['ros__parameters']
        *path, last = key.split('.')
        for k in path:
            node = node.setdefault(k, {})
        node[last] = value
    out = tmp_path / 'ppc.yaml'
    yaml.safe_dump(doc, open(out, 'w'))
    return str(out)


# --- 2. the controller dies and a new one starts -------------------------------------------------
def test_controller_killed_lockstep_simulator_holds_new_controller_activates_and_rearms(
        tmp_path, watcher):
    """Lockstep, the paper's gains at 10 kHz with 24 V. SIGKILL of vsj-ppc mid-run: the
    simulator holds its state (no command, no step: nothing is integrated with a stale
    voltage) and republishes it; a new vsj-ppc (on_violation=rearm) activates from that
    state with funnels re-initialized around the current errors (theta at its neutral
    point), no command beyond the voltage limit.

    The new controller restarts the reference (start on receipt: q_d, theta_kd jump back to
    their t = 0 values, e_q ~ 0.03 rad, e_thk ~ 0.016 rad), which the 24 V link motor cannot
    follow within the v_theta funnel: it breaks ~4 ms after activation, whatever the held
    state within 0.3-0.4 s (measured offline, law + model). With on_violation=continue the
    outputs are then lost (|e_q| ~ 0.7 rad after 1 s; with a 1000 V supply it holds); with
    rearm (here) that one violation re-arms the law, nothing violates afterwards and the
    outputs meet the Table II spec from ~0.6 s on (|e_q| <= 0.0058 rad after 1 s)."""
    rate, vlim, _, _ = PAPER_10KHZ
    ppc_file = _ppc_params_file(tmp_path, {})
    mon = watcher.monitor
    procs = [_start(tmp_path, 'sim', _sim_cmd('lockstep', rate, vlim))]
    try:
        # This process sees the simulator (its waiting state) before the controller starts:
        # discovered later, the states of the run would be missing here.
        assert watcher.spin_until(lambda: mon.states, 60.0), 'simulator not discovered'
        procs.append(_start(tmp_path, 'ppc1', _ppc_cmd(ppc_file, vlim, True)))
        assert watcher.spin_until(lambda: mon.signals and mon.signals[-1][IDX['t']] >= 0.3,
                                  120.0), _why(tmp_path, watcher, 'ppc1')
        procs[1].kill()
        procs[1].wait()
        n_sig, n_rep = len(mon.signals), mon.republishes
        # The states the simulator stepped before the kill may still be queued for this
        # process (10 kHz of states, commands and signals; on a loaded host > 0.3 s after
        # the last one came). Its first republish, half a second without a command, comes
        # after all of them (one writer, in order).
        assert watcher.spin_until(lambda: mon.republishes > n_rep, 30.0), \
            'no republished state 30 s after the controller was killed'
        k_kill = len(mon.states)
        stamp_kill = mon.states[-1][0]
        # Safe: 1.2 s without a controller, no step taken (republished state only).
        watcher.spin_until(lambda: False, 1.2)
        assert len(mon.states) == k_kill and mon.states[-1][0] == stamp_kill
        assert watcher.spin_until(lambda: mon.diag_of('simulator').get('republished', '0')
                                  != '0', 5.0)
        x_wait = mon.states[-1][1]
        procs.append(_start(tmp_path, 'ppc2', _ppc_cmd(ppc_file, vlim, True,
                                                       ['-p', 'on_violation:=rearm'])))
        assert watcher.spin_until(lambda: len(mon.signals) > n_sig + 1.5 * rate, 120.0), \
            _why(tmp_path, watcher, 'ppc2')
        rows = mon.signal_array()
        u = np.array([c[1:] for c in mon.commands])
    finally:
        stop(procs)
    runs = _rows_of_runs(rows)
    assert len(runs) == 3                    # first controller, second, its one re-arm
    first, second, rearmed = runs
    both = rows[len(first):]                 # the second controller, one row per step
    tau = np.arange(len(both)) / rate        # time since its activation
    late = both[tau >= 1.0]
    print(f'\ncontroller restart (lockstep): held at stamp {stamp_kill:.4f} s for 1.2 s wall; '
          f'new run from e_q = {second[0, IDX["e_q"]]:.4f} rad, {len(second)} steps to its '
          f'violation, then re-armed; max |e/rho| of the re-armed run {max_abs_ratio(rearmed)}, '
          f'max |e_q| after 1 s {np.max(np.abs(late[:, IDX["e_q"]])):.5f} rad, u(0) '
          f'{second[0, IDX["u_m_demand"]]:.2f} V demand, max |u| {np.max(np.abs(u)):.1f} V')
    assert first[-1, IDX['violations_total']] == 0
    # Activated at the waiting state, every e_i/rho_i strictly inside its funnel; theta at
    # its band's neutral point (M = 0: e/rho = 1/2, eps = 0, so v_theta(0) = 0).
    row0 = second[0]
    assert row0[IDX['e_q']] + row0[IDX['q_d']] == pytest.approx(x_wait[0], abs=1e-12)
    assert all(abs(row0[IDX[f'ratio_{lp}']]) < 1.0 for lp in contract.PPC_LOOPS)
    assert row0[IDX['ratio_theta']] == pytest.approx(0.5, abs=1e-12)
    assert row0[IDX['v_theta']] == pytest.approx(0.0, abs=1e-9)
    # u_m(0) by hand from the row's e_vtheta = dtheta(held) (eqs 5, 14, 15; M = 1, a = 12,
    # kappa = 16.88): eps = a ln((1 + x)/(1 - x)), vT = 2 a / (rho (1 - x^2)).
    x, rho = row0[IDX['ratio_v_theta']], row0[IDX['rho_v_theta']]
    eps, vt = 12.0 * math.log((1 + x) / (1 - x)), 2 * 12.0 / (rho * (1 - x * x))
    assert row0[IDX['e_v_theta']] == pytest.approx(x_wait[3], abs=1e-9)
    assert row0[IDX['u_m_demand']] == pytest.approx(-16.88 * (vt + 1 / vt) * eps, rel=1e-9)
    # One violation (v_theta, ~4 ms after activation), one re-arm, none afterwards (the row
    # of the violating step is the re-armed law's, with the violation's flags).
    assert rearmed[0, IDX['violated_v_theta']] == 1.0 and rearmed[0, IDX['t']] == 0.0
    assert 0.003 <= len(second) / rate <= 0.006
    assert second[-1, IDX['violations_total']] == 0
    assert rearmed[0, IDX['violations_total']] == 1 == rearmed[-1, IDX['violations_total']]
    assert max_abs_ratio(rearmed)['q'] < 1.0 and max_abs_ratio(rearmed)['theta_k'] < 1.0
    assert np.max(np.abs(late[:, IDX['e_q']])) == pytest.approx(0.0058, abs=0.0003)
    assert np.max(np.abs(late[:, IDX['e_theta_k']])) <= 0.001
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= vlim
    # The new run continues from the held stamp: no state was integrated in between.
    assert stamp_kill == pytest.approx(round(stamp_kill * rate) / rate, abs=1e-9)


def test_controller_killed_realtime_watchdog_keeps_the_plant_safe_and_a_new_one_takes_over(
        tmp_path, watcher):
    """Real time 1 kHz. SIGKILL of vsj-ppc: within command_timeout the simulator applies 0 V
    (watchdog; it keeps stepping and publishing, finite), the link falls under gravity; a new
    vsj-ppc activates from the current state (bumpless: funnels re-initialized), the
    watchdog is released by its first command, no voltage beyond the limit."""
    timeout = 0.05
    ppc_file = TUNED_1KHZ if RT_TUNED else _ppc_params_file(tmp_path, {})
    mon = watcher.monitor
    procs = [_start(tmp_path, 'sim', _sim_cmd('realtime', RT_RATE, RT_VLIM,
                                              ['-p', f'command_timeout:={timeout}'])),
             _start(tmp_path, 'ppc1', _ppc_cmd(ppc_file, RT_VLIM, False,
                                               ['-p', 'on_violation:=rearm']))]
    try:
        # The monitor discovers the simulator on its own: wait for its states too.
        assert watcher.spin_until(lambda: len(mon.signals) >= RT_RATE and
                                  len(mon.states) >= 0.5 * RT_RATE, 60.0), \
            _why(tmp_path, watcher, 'ppc1')
        t_kill, t_kill_ros = time.monotonic(), time.time()   # the stamps' clock (ROS time)
        procs[1].kill()
        procs[1].wait()
        assert watcher.spin_until(lambda: mon.diag_of('simulator').get('watchdog_tripped')
                                  == 'True', 5.0)
        assert watcher.spin_until(lambda: any(s[2][1:] == (0.0, 0.0) for s in
                                              mon.states[-100:]), 5.0)
        _, t_zero, delay, t_before = watchdog_delay(mon.states, t_kill)
        # 0 V after command_timeout of silence, not before: `delay` runs from the first state
        # carrying the last command (it can only overestimate: a saturated controller sends
        # identical commands); and not late: the last command left before the kill, so no
        # state stamped later than the timeout (and a margin) still carries it. Bounded on
        # the last state before 0 V, not on the first 0 V one: a simulator that stalls catches
        # up (0 V applied from the timeout on, by wall time) and publishes only the last state
        # of the catch-up, stamped at the stall's end.
        # The host's own floor in the same run: the longest gap between consecutive state
        # stamps the monitor holds from the kill to that last state (a simulator descheduled
        # for G publishes nothing for G, and a monitor that lagged past its queue lost states
        # too). A watchdog that misses its timeout while states flow still fails: G ~ 1 ms.
        window = [s[0] for s in mon.states if t_kill_ros - 0.01 <= s[0] <= t_before]
        stall = float(np.max(np.diff(window))) if len(window) > 1 else t_before - t_kill_ros
        assert delay >= timeout - 0.01, delay
        assert t_before - t_kill_ros <= timeout + 0.05 + stall, (
            t_before - t_kill_ros, t_zero - t_kill_ros, stall)
        delay = t_zero - t_kill_ros
        n_sig = len(mon.signals)
        i_dead = len(mon.states)
        watcher.spin_until(lambda: False, 0.5)
        # The simulator keeps stepping on its own (real time), at 0 V, finite.
        dead = mon.states[i_dead:]
        assert len(dead) > 0.2 * RT_RATE * 0.5
        assert all(s[2][1:] == (0.0, 0.0) and all(map(math.isfinite, s[1])) for s in dead)
        q_fall = max(s[1][0] for s in dead) - min(s[1][0] for s in dead)
        procs.append(_start(tmp_path, 'ppc2', _ppc_cmd(ppc_file, RT_VLIM, False,
                                                       ['-p', 'on_violation:=rearm'])))
        assert watcher.spin_until(lambda: len(mon.signals) > n_sig + 500, 60.0), \
            _why(tmp_path, watcher, 'ppc2')
        assert watcher.spin_until(lambda: mon.diag_of('simulator').get('watchdog_tripped')
                                  == 'False', 5.0)
        watcher.spin_until(lambda: False, 2.0)
        rows = mon.signal_array()
        u = np.array([c[1:] for c in mon.commands])
        states_q = {s[1][0] for s in mon.states}
    finally:
        stop(procs)
    if RT_TUNED:
        assert q_fall > 0.01, q_fall                               # gravity, at 0 V
    second = rows[n_sig:]
    assert second[0, IDX['t']] == 0.0
    row0 = second[0]
    q0 = row0[IDX['e_q']] + row0[IDX['q_d']]                       # a state it received
    assert min(abs(q - q0) for q in states_q) < 1e-12
    assert all(abs(row0[IDX[f'ratio_{lp}']]) < 1.0 for lp in contract.PPC_LOOPS)
    if abs(row0[IDX['e_q']]) > 0.1:          # fallen beyond rho_q(0): that funnel widened
        assert abs(row0[IDX['ratio_q']]) == pytest.approx(0.9)
    assert np.all(np.isfinite(rows)) and np.all(np.isfinite(u))
    assert np.max(np.abs(u)) <= RT_VLIM
    print(f'controller restart (real time): fall {q_fall:.3f} rad, zero-volt delay '
          f'{delay * 1e3:.0f} ms, new run max |e_q| over its last 0.5 s '
          f'{np.max(np.abs(second[-500:, IDX["e_q"]])):.4f} rad, violations '
          f'{second[-1, IDX["violations_total"]]:.0f}')


# --- 3. the simulator dies and a new one starts ---------------------------------------------------
def test_simulator_killed_lockstep_restart_stamp_back_zero_volts_then_rearm(tmp_path, watcher):
    """Lockstep 10 kHz, 24 V. A new vsj-sim starts at time 0: the controller answers its first
    state with 0 V (the new run's first step carries zero torques), reports the stamp going
    backwards, re-arms from the next state and keeps the funnels."""
    rate, vlim, _, _ = PAPER_10KHZ
    ppc_file = _ppc_params_file(tmp_path, {})
    mon = watcher.monitor
    procs = [_start(tmp_path, 'sim1', _sim_cmd('lockstep', rate, vlim)),
             _start(tmp_path, 'ppc', _ppc_cmd(ppc_file, vlim, True))]
    try:
        assert watcher.spin_until(lambda: mon.signals and mon.signals[-1][IDX['t']] >= 0.3,
                                  120.0)
        procs[0].kill()
        procs[0].wait()
        # The old run's last states and commands still in flight reach this process after
        # the kill (on a loaded host after any fixed wait): count only once they stopped.
        assert watcher.spin_until_quiet(lambda: len(mon.states) + len(mon.commands), 0.3,
                                        30.0), 'the old run never went quiet'
        n_states, n_cmd = len(mon.states), len(mon.commands)
        procs.append(_start(tmp_path, 'sim2', _sim_cmd('lockstep', rate, vlim)))
        assert watcher.spin_until(lambda: len(mon.states) > n_states + 10 and
                                  mon.states[-1][0] >= 1.0, 120.0), 'no restart'
        assert watcher.spin_until(lambda: mon.diag_of('PPC').get('stamp_backwards') == '1' and
                                  mon.diag_of('PPC').get('activations') == '2', 10.0)
        diag = dict(mon.diag_of('PPC'))
        rows = mon.signal_array()
        new = mon.states[n_states:]
        cmds = [c[1:] for c in mon.commands[n_cmd:]]
    finally:
        stop(procs)
    print(f'\nsimulator restart (lockstep): {diag["stamp_backwards"]} stamp back, '
          f'{diag["activations"]} activations; re-armed run max |e/rho| '
          f'{max_abs_ratio(_rows_of_runs(rows)[-1])}')
    # (This process may discover the new simulator late -- 0.3 s of its time under load --
    # so its first states are checked through the controller's commands and counters; the
    # in-process test sees them directly.)
    assert new and diag['stamp_backwards'] == '1'
    # The new run's first answer is 0 V. Before it only a late answer to a state of the old
    # run (lockstep: one in flight) that a starved controller took after the quiet window.
    z = next((i for i, c in enumerate(cmds) if c == (0.0, 0.0)), None)
    assert z is not None and z <= 2, (z, cmds[:5])
    k = next(i for i, c in enumerate(cmds) if i > z and c != (0.0, 0.0))   # re-armed here
    assert k - z <= 20 and all(c != (0.0, 0.0) for c in cmds[k:]), (z, k)
    assert diag['_level'] >= 1
    runs = _rows_of_runs(rows)
    assert len(runs) == 2
    assert all(r[-1, IDX['violations_total']] == 0 for r in runs)
    assert max_abs_ratio(runs[1])['q'] < 1.0 and max_abs_ratio(runs[1])['theta_k'] < 1.0
    # Re-armed within 20 steps of the new run's x(0): the paper's scenario again, with its
    # figures (the independent implementation, tests/claims.py: 0.65 and 0.06).
    assert max_abs_ratio(runs[1])['q'] == paper_10khz_ratio('q')
    assert max_abs_ratio(runs[1])['theta_k'] == paper_10khz_ratio('theta_k')


def test_simulator_killed_realtime_restart_stamp_jump_zero_volts_then_rearm(tmp_path, watcher):
    """Real time. A new vsj-sim's stamps start at the new wall time (a forward jump of
    the downtime, ~0.6-3 s here): the controller answers 0 V, reports the jump, re-arms from the
    next state. (On a loaded machine a stalled controller process may also see a stale state
    or a short jump of its own, each also answered by 0 V and a re-arm: counted relative.)"""
    ppc_file = TUNED_1KHZ if RT_TUNED else _ppc_params_file(tmp_path, {})
    mon = watcher.monitor
    procs = [_start(tmp_path, 'sim1', _sim_cmd('realtime', RT_RATE, RT_VLIM)),
             _start(tmp_path, 'ppc', _ppc_cmd(ppc_file, RT_VLIM, False))]

    def jumps():
        return int(mon.diag_of('PPC').get('stamp_jumps', 0))

    try:
        assert watcher.spin_until(lambda: len(mon.signals) >= 0.5 * RT_RATE and
                                  'activations' in mon.diag_of('PPC'), 60.0)
        activations0 = int(mon.diag_of('PPC')['activations'])
        jumps0 = jumps()
        n_sig = len(mon.signals)
        procs[0].kill()
        procs[0].wait()
        procs.append(_start(tmp_path, 'sim2', _sim_cmd('realtime', RT_RATE, RT_VLIM)))
        # The restart's jump is the downtime (0.29-3 s measured: more than state_timeout);
        # counted by the controller's diagnostics (the warning itself may be throttled).
        assert watcher.spin_until(lambda: jumps() > jumps0 and
                                  int(mon.diag_of('PPC').get('activations', 0)) > activations0
                                  and len(mon.signals) > n_sig + 100, 60.0)
        watcher.spin_until(lambda: False, 0.5)
        diag = dict(mon.diag_of('PPC'))
        rows = mon.signal_array()
    finally:
        stop(procs)
    warned = mon.warnings('vsj_ppc', 'jumped forward by')
    print(f'\nsimulator restart (real time): {warned[-1].msg[:60] if warned else "-"}...; '
          f'stamp jumps {jumps0} -> {diag["stamp_jumps"]}, activations {activations0} -> '
          f'{diag["activations"]}, stale states {diag["stale_states"]}')
    assert int(diag['stamp_jumps']) >= 1 and diag['stamp_backwards'] == '0'
    assert diag['_level'] >= 1
    assert _rows_of_runs(rows[n_sig:])[0][0, IDX['t']] == 0.0 and np.all(np.isfinite(rows))


# --- 5. invalid parameters at start, through the console scripts ----------------------------------
PPC_FILE = f'{CONFIG}/ppc_paper.yaml'
SIM_FILE = f'{CONFIG}/compact_vsa.yaml'
# (script, base params file, node, parameter, bad value, text the refusal must contain)
START_CASES = [
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'q.kappa', -1.0, 'allowed (0, inf)'),        # gains < 0
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'v_theta.a', -12.0, 'allowed (0, inf)'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'theta_k.l', -4.0, 'allowed (0, inf)'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'q.kappa', math.nan, 'allowed (0, inf)'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'q.rho_inf', 0.2, '0 < q.rho_inf < q.rho_0'),  # > rho_0
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'v_k.rho_inf', 14.0, '0 < v_k.rho_inf < v_k.rho_0'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'v_q.M', 1.5, 'allowed [0, 1]'),              # M
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'theta.M', -0.1, 'allowed [0, 1]'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'reference_theta_k_limits', [0.3, 2.6],
     '0.015/0.006 = 2.5 rad'),                                                     # > Delta/n
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'stiffness_map.n', 0.007, '0.015/0.007 = 2.14286 rad'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'funnel_init', 'loose',
     'one of neutral | widen | strict'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'on_violation', 'explode',
     'one of continue | zero_output | rearm'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'voltage_limit', -24.0, 'allowed (0, 1000]'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'state_timeout', 0.0, 'allowed (0, 10]'),
    ('vsj-ppc', PPC_FILE, 'vsj_ppc', 'q.kappa', 'high', 'allowed (0, inf)'),       # a string
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'mode', 'fast', 'one of realtime | lockstep'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'plant.theta_k_max', 2.6, 'plant.Delta/plant.n = 2.5'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'initial_state', [1.0, 0.0, 1.0248, 0.0, 2.55, 0.0],
     '[0.3, 2.4] rad'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'plant.K_E', -1.62e-4, 'allowed (0, inf)'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'plant.B_theta', -7.7781, 'allowed'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'rate_hz', -1000.0, 'allowed (0, 100000] Hz'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'voltage_limit', 0.0, 'allowed (0, 1000] V'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'command_timeout', -0.05, 'allowed (0, 10] s'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'substeps', 0, 'allowed [1, 1000]'),
    ('vsj-sim', SIM_FILE, 'vsj_sim', 'sensor_noise_std', [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
     'allowed 6 values'),
    ('vsj-reference', None, 'vsj_reference', 'profile', 'zigzag',
     'one of ' + ' | '.join(PROFILES)),
    ('vsj-reference', None, 'vsj_reference', 'theta_k_limits', [0.3, 2.6], '(0, 2.5) rad'),
    ('vsj-reference', None, 'vsj_reference', 'theta_k.offset', 2.6,
     'the actuator allows [0.3, 2.4] rad'),
]


def _value_texts(value):
    if isinstance(value, float):
        return {repr(value), f'{value:g}'}
    return {str(value)}


def _run_start_case(tmp_path, i, case):
    script, base, node, name, value, text = case
    doc = yaml.safe_load(open(base)) if base else {node: {'ros__parameters': {}}}
    params = doc[node]['ros__parameters']
    if name == 'theta_k.offset':
        params['profile'] = 'constant'
    *path, last = name.split('.')
    for k in path:
        params = params.setdefault(k, {})
    params[last] = value
    path = tmp_path / f'bad_{i}.yaml'
    yaml.safe_dump(doc, open(path, 'w'))
    proc = subprocess.run([bin_path(script), '--ros-args', '--params-file', str(path)],
                          capture_output=True, text=True, timeout=120)
    return case, proc.returncode, proc.stderr


def test_invalid_start_parameters_in_a_params_file_are_refused_naming_parameter_value_range(
        tmp_path):
    """Every invalid YAML value at start: the console script exits with code 2 and one line
    naming the parameter, the value and the allowed range (processes run 4 at a time)."""
    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda a: _run_start_case(tmp_path, *a),
                                enumerate(START_CASES)))
    problems = []
    for (script, _, _, name, value, text), rc, err in results:
        line = err.strip().splitlines()[-1] if err.strip() else ''
        # (vsj-reference names its profile parameters together as theta_k.*)
        ok = (rc == 2 and line.startswith(f'{script}: ')
              and (name in line or (name.startswith('theta_k.') and 'theta_k.*' in line))
              and any(v in line for v in _value_texts(value)) and text in line)
        if not ok:
            problems.append(f'{script} {name}={value!r}: rc={rc} {line!r}')
    assert not problems, '\n'.join(problems)


# --- 5. bad set_parameters at runtime over the parameter services ---------------------------------
def test_runtime_set_parameters_over_the_service_refused_and_the_running_nodes_keep_theirs(
        tmp_path):
    procs = [_start(tmp_path, 'sim', _sim_cmd('lockstep', 1000, 24.0)),
             _start(tmp_path, 'ppc', _ppc_cmd(PPC_FILE, 24.0, True))]
    try:
        with ros_executor() as (executor, context):
            node = rclpy.create_node('fault_param_client', context=context)
            executor.add_node(node)
            cases = {'vsj_ppc': [('q.kappa', -1.0), ('q.rho_inf', 0.2), ('theta.M', 1.5),
                                 ('on_violation', 'explode'),
                                 ('reference_theta_k_limits', [0.3, 2.6])],
                     'vsj_sim': [('plant.M', -1.0), ('plant.theta_k_max', 2.6),
                                 ('voltage_limit', 0.0), ('mode', 'realtime')]}
            for target, bad in cases.items():
                client = AsyncParameterClient(node, target)
                assert client.wait_for_services(timeout_sec=30.0), target
                names = [n for n, _ in bad]
                fut = client.get_parameters(names)
                assert spin_future(executor, fut, 10.0)
                before = [v for v in fut.result().values]
                for name, value in bad:
                    fut = client.set_parameters([Parameter(name, value=value)])
                    assert spin_future(executor, fut, 10.0)
                    res = fut.result().results[0]
                    assert not res.successful, (target, name)
                    assert name in res.reason or 'read-only' in res.reason, res.reason
                fut = client.get_parameters(names)
                assert spin_future(executor, fut, 10.0)
                assert list(fut.result().values) == before        # configuration kept
            # A valid change is still accepted afterwards.
            client = AsyncParameterClient(node, 'vsj_ppc')
            fut = client.set_parameters([Parameter('q.kappa', value=10.0)])
            assert spin_future(executor, fut, 10.0)
            assert fut.result().results[0].successful
        assert all(p.poll() is None for p in procs)                # both still running
    finally:
        stop(procs)


# --- 4. start from anywhere, in real time ---------------------------------------------------------
ENVELOPE_SET = f'{CONFIG}/ppc_1khz_envelope.yaml'     # activation_entry: staged, recover


def _within_spec_after_entry(rows):
    """Output errors of the rows against the file's specified output funnels (rt_run)."""
    from vsj_bringup.rt_run import output_spec_of, within_spec
    return within_spec(rows, list(contract.PPC_SIGNAL_LABELS), 1.0 / RT_RATE,
                       output_spec_of(ENVELOPE_SET))


def _assert_entered_staged(u, rows, min_lead):
    """A staged entry in the commands u and the law's signal rows after it: the link motor
    at exactly 0 V for at least min_lead commands (the stage), every voltage finite within
    the limit, the law activated from the measured outputs (t = 0, e_q = 0, theta_kd(0) in
    the set's range [2.1, 2.3] rad). Returns (lead, within_spec of the law's first 3 s)."""
    lead = int(np.argmax(u[:, 0] != 0.0))
    assert lead >= min_lead, lead
    assert np.all(np.isfinite(u)) and np.max(np.abs(u)) <= RT_VLIM
    first = rows[0]
    assert first[IDX['t']] == 0.0 and 2.1 <= first[IDX['theta_k_d']] <= 2.3
    assert first[IDX['e_q']] == pytest.approx(0.0, abs=1e-9)
    return lead, _within_spec_after_entry(rows[:int(3 * RT_RATE)])


def test_realtime_fallen_joint_is_entered_stiffness_first_then_held(tmp_path, watcher):
    """Real time 1 kHz, 24 V, the simulator without hold (0 V until a first command): the
    link falls for 2 s (and swings), the stiffness motor goes to its stop (theta_k = 0.3 rad,
    sigma ~ 0.08 Nm/rad: no link voltage can move the link), then vsj-ppc starts with the
    envelope set (activation_entry: staged). It enters stiffness first: the link motor at
    exactly 0 V while theta_k is brought into the set's range [2.1, 2.3] rad (4.34 s at the
    envelope's 0.8 rad/s), then the law is activated from the measured outputs (both errors
    0, theta_kd(0) in the range) and keeps the outputs within the specified funnels: 100 %
    of the law's first 3 s in 3 of 3 runs on the idle VM, as in lockstep and the batch
    (tests/test_activation_entry.py, scripts/staged_entry.py). The bound is >= 50 %: the
    unstaged entry gives 3-6 %, and a host that starves the two processes breaks the law's
    loops whatever the entry (40 % with a SCHED_FIFO benchmark taking a core beside it)."""
    mon = watcher.monitor
    procs = [_start(tmp_path, 'sim', _sim_cmd('realtime', RT_RATE, RT_VLIM))]
    try:
        assert watcher.spin_until(lambda: len(mon.states) >= 50, 60.0), 'no simulator'
        t_first = mon.states[0][0]
        assert watcher.spin_until(lambda: mon.states[-1][0] - t_first >= 2.0, 30.0)
        q_fallen, theta_k_fallen = mon.states[-1][1][0], mon.states[-1][1][4]
        procs.append(_start(tmp_path, 'ppc', _ppc_cmd(ENVELOPE_SET, RT_VLIM, False)))
        assert watcher.spin_until(lambda: len(mon.signals) >= 3 * RT_RATE, 120.0), \
            _why(tmp_path, watcher, 'ppc')
        diag = lambda key: int(mon.diag_of('PPC').get(key, 0))  # noqa: E731
        assert watcher.spin_until(lambda: diag('activation_entries') >= 1, 5.0)
        rows = mon.signal_array()
        u = np.array([c[1:] for c in mon.commands])
        stages = diag('entry_stages')
    finally:
        stop(procs)
    assert q_fallen < 1.0 - 0.3 and theta_k_fallen < 0.4, (q_fallen, theta_k_fallen)
    assert stages >= 1
    # The stage: the link motor at exactly 0 V for (about) its 4.34 s of commands.
    lead, spec = _assert_entered_staged(u, rows, 0.5 * 4.34 * RT_RATE)
    assert rows[0][IDX['e_theta_k']] == pytest.approx(0.0, abs=1e-9)
    assert np.all(np.isfinite(rows))
    print(f'fallen start (real time): q {q_fallen:.3f} rad, theta_k {theta_k_fallen:.3f} rad '
          f'after 2 s; stages {stages}, link motor at 0 V for {lead} commands; within spec '
          f'{100 * spec["outputs_within_spec_fraction"]:.2f} % of the first 3 s, excursions '
          f'{spec["output_excursions"]}, violations {rows[-1, IDX["violations_total"]]:.0f}')
    assert spec['outputs_within_spec_fraction'] >= 0.5


def test_realtime_controller_killed_joint_falls_restarted_controller_enters_staged_and_holds(
        tmp_path, watcher):
    """Real time 1 kHz, the envelope set. SIGKILL of vsj-ppc after 1.5 s of control: the
    watchdog applies 0 V (command_timeout 0.05 s), the joint falls for 2 s and the stiffness
    motor goes towards its stop; a new vsj-ppc enters staged (theta_k outside [2.1, 2.3]: the
    link motor at exactly 0 V while theta_k is brought in), then activates the law from the
    measured outputs and keeps them within spec: the same bound and reasons as the fallen
    start above (>= 50 % of its first 3 s; 3-6 % unstaged)."""
    mon = watcher.monitor
    procs = [_start(tmp_path, 'sim', _sim_cmd('realtime', RT_RATE, RT_VLIM,
                                              ['-p', 'command_timeout:=0.05',
                                               '-p', 'hold_until_command:=true'])),
             _start(tmp_path, 'ppc1', _ppc_cmd(ENVELOPE_SET, RT_VLIM, False))]
    try:
        assert watcher.spin_until(lambda: len(mon.signals) >= 1.5 * RT_RATE, 60.0), \
            _why(tmp_path, watcher, 'ppc1')
        procs[1].kill()
        procs[1].wait()
        assert watcher.spin_until(lambda: mon.diag_of('simulator').get('watchdog_tripped')
                                  == 'True', 5.0)
        n_sig, n_cmd = len(mon.signals), len(mon.commands)
        t_zero = mon.states[-1][0]
        assert watcher.spin_until(lambda: mon.states[-1][0] - t_zero >= 2.0, 30.0)
        theta_k_fallen = mon.states[-1][1][4]
        procs.append(_start(tmp_path, 'ppc2', _ppc_cmd(ENVELOPE_SET, RT_VLIM, False)))
        assert watcher.spin_until(lambda: len(mon.signals) >= n_sig + 3 * RT_RATE, 120.0), \
            _why(tmp_path, watcher, 'ppc2')
        diag = lambda key: int(mon.diag_of('PPC').get(key, 0))  # noqa: E731
        assert watcher.spin_until(lambda: diag('entry_stages') >= 1, 5.0)
        second = mon.signal_array()[n_sig:]
        u = np.array([c[1:] for c in mon.commands[n_cmd:]])
    finally:
        stop(procs)
    assert theta_k_fallen < 2.1, theta_k_fallen
    lead, spec = _assert_entered_staged(u, second, 0.3 * RT_RATE)
    print(f'restart after a fall (real time): theta_k {theta_k_fallen:.3f} rad after 2 s at '
          f'0 V, link motor at 0 V for {lead} commands; within spec '
          f'{100 * spec["outputs_within_spec_fraction"]:.2f} % of the first 3 s, excursions '
          f'{spec["output_excursions"]}, violations {second[-1, IDX["violations_total"]]:.0f}')
    assert spec['outputs_within_spec_fraction'] >= 0.5
