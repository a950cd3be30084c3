"""The host's floor: a plain sleeping loop beside a real-time run, in its own process.

    from vsj_bringup import host_probe
    figures = host_probe.probe(20.0)                   # 20 s at 1 kHz, alone
    with host_probe.HostProbe(rt_priority=50) as hp:   # beside a run: start before it
        hp.begin()                                     # the run's window opens ...
        hp.end()                                       # ... and closes; stop after it
    figures = hp.summary()

    vsj-host-probe --seconds S [--rate-hz 1000] [--rt-priority P] [--out FILE.json]

The probe is a Python loop in a child process (`python -m vsj_bringup.host_probe`), so it
competes for the CPUs as the loop's processes do. It sleeps to absolute ticks t0 + k T
(`time.sleep` of what remains to the tick; CPython sleeps with clock_nanosleep on
CLOCK_MONOTONIC) and records each tick's lateness, how long after its instant it woke [s].
No tick is skipped: after a stall of D the ticks it covered run at once, late by D, D - T,
..., as the simulator's timer catches up the periods it missed. With `rt_priority` the
child runs under SCHED_FIFO at that priority (`vsj_msgs_py.env.set_realtime_priority`, the
nodes' `--rt-priority`), otherwise under the normal scheduler; its loop runs after
`gc.freeze()`, as the nodes' loops do. It does nothing but sleep and record (a few % of a
core at 1 kHz), so what delays it is the host: the other processes, the hypervisor,
interrupts.

Figures (`summary`; `late_figures` is the part `vsj_bringup.rt_run` applies to the loop's
answer delays, so both sides count lateness the same way): the fraction of ticks more than
1 ms and more than 2.5 ms late, lateness p50 / p99 / p99.9 / max [ms], stalls (runs of
consecutive ticks more than 1 ms late: how many, the longest as ticks x T [ms]), and over
the window the CPU steal of /proc/stat (the share of all CPUs' time the hypervisor gave to
something else) and the 1-minute load average at both ends.

Over the window the parent also samples /proc/stat every `CPU_SAMPLE_S` (a thread;
`HostProbe.intervals`): the steal of each second beside the probe's late ticks in it, so a
loop's lateness can be set against what the hypervisor took in the same second
(`late_by_steal`). The sleeping probe needs a few µs per tick and is seldom the one stopped
when the hypervisor takes a CPU; a loop that needs a third of a core per process is.

ROS-free: numpy and `vsj_msgs_py.env` (which loads rclpy only inside its node helpers).
"""
import argparse
import gc
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

from vsj_bringup.procs import stop as stop_processes

LATE_S = 1e-3                # [s] a tick (a period) later than this is late
CPU_SAMPLE_S = 1.0           # [s] interval of the window's /proc/stat samples
STEAL_CLASSES = (0.01, 0.05)  # [fraction of all CPUs' time stolen] class edges, late_by_steal
VERY_LATE_S = 2.5e-3         # [s] the second threshold reported
PERCENTILES = (50, 99, 99.9)
READY = b'ready\n'           # the child's line once its scheduling is set, before tick 0
_CHUNK = 65536               # ticks per preallocated block of the child's record


# --- figures ---------------------------------------------------------------------------------
def stall_lengths(late):
    """Lengths [ticks] of the runs of consecutive True in the boolean array `late`."""
    edges = np.diff(np.concatenate([[0], np.asarray(late, dtype=np.int8), [0]]))
    return np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)


def late_figures(lateness_s, period_s):
    """Lateness counts of a sequence of periods: `lateness_s` [s] per period after its
    ideal instant (inf: the period never got its event, which counts as late).

    Returns a dict: `periods`; `late_fraction` (> LATE_S), `very_late_fraction`
    (> VERY_LATE_S); `stalls` (runs of consecutive periods > LATE_S late) and
    `longest_stall_ms` (the longest run's periods x `period_s` [ms]; 0 without a stall).
    """
    d = np.asarray(lateness_s, dtype=float)
    n = len(d)
    runs = stall_lengths(d > LATE_S)
    return {'periods': int(n),
            'late_fraction': float(np.mean(d > LATE_S)) if n else float('nan'),
            'very_late_fraction': float(np.mean(d > VERY_LATE_S)) if n else float('nan'),
            'stalls': int(len(runs)),
            'longest_stall_ms': float(runs.max() * period_s * 1e3) if len(runs) else 0.0}


def lateness_percentiles_ms(lateness_s):
    """p50 / p99 / p99.9 / max [ms] of the finite values of `lateness_s` [s] (NaN: none)."""
    d = np.asarray(lateness_s, dtype=float)
    d = d[np.isfinite(d)]
    if not len(d):
        return {**{f'p{p}': float('nan') for p in PERCENTILES}, 'max': float('nan')}
    out = {f'p{p}': float(np.percentile(d, p) * 1e3) for p in PERCENTILES}
    out['max'] = float(d.max() * 1e3)
    return out


def summary(lateness_s, period_s):
    """`late_figures` and `lateness_ms` (`lateness_percentiles_ms`) of the ticks."""
    return {**late_figures(lateness_s, period_s),
            'lateness_ms': lateness_percentiles_ms(lateness_s)}


def late_per_interval(times_s, late, edges_s):
    """Events per interval and the fraction of them late: `times_s` (K,) when each event
    happened, `late` (K,) whether it was late, `edges_s` (M + 1,) the intervals' bounds on
    the same clock (interval i = [edges_s[i], edges_s[i+1])). Returns (n, fraction), each
    (M,): events in each interval and their fraction late (NaN: none)."""
    edges = np.asarray(edges_s, dtype=float)
    size = max(len(edges) - 1, 0)
    which = np.searchsorted(edges, np.asarray(times_s, dtype=float), side='right') - 1
    inside = (which >= 0) & (which < size)
    n = np.bincount(which[inside], minlength=size)
    k = np.bincount(which[inside], weights=np.asarray(late, dtype=bool)[inside],
                    minlength=size)
    return n, np.where(n > 0, k / np.maximum(n, 1), np.nan)


def late_by_steal(steal, loop_late, probe_late, counts, edges=STEAL_CLASSES):
    """The loop's and the probe's late fractions grouped by what the hypervisor took.

    Per interval i (`HostProbe.intervals`): `steal[i]` (fraction of all CPUs' time stolen),
    `loop_late[i]` and `probe_late[i]` (late fractions of the loop's periods and of the
    probe's ticks in it; NaN: none), `counts[i]` (the loop's periods in it: the weight).
    Returns one dict per class of steal (< edges[0], [edges[0], edges[1]), ..., >=
    edges[-1]): `steal` (its bounds as text), `seconds` (its intervals), the weighted
    `loop_late_fraction` and `probe_late_fraction` (None: no interval with one)."""
    steal, counts = np.asarray(steal, dtype=float), np.asarray(counts, dtype=float)
    loop_late = np.asarray(loop_late, dtype=float)
    probe_late = np.asarray(probe_late, dtype=float)
    bounds = [0.0, *edges, np.inf]
    out = []
    for lo, hi in zip(bounds[:-1], bounds[1:]):
        inside = (steal >= lo) & (steal < hi)
        label = (f'< {100 * hi:g} %' if lo == 0 else f'>= {100 * lo:g} %' if hi == np.inf
                 else f'{100 * lo:g}-{100 * hi:g} %')
        row = {'steal': label, 'seconds': int(inside.sum())}
        for key, v in (('loop_late_fraction', loop_late), ('probe_late_fraction', probe_late)):
            ok = inside & np.isfinite(v) & (counts > 0)
            row[key] = float(np.average(v[ok], weights=counts[ok])) if ok.any() else None
        out.append(row)
    return out


def ratio(a, b):
    """a / b; None when either is None or NaN, or b is 0 (the probe saw nothing to
    compare with)."""
    if a is None or b is None or not np.isfinite(a) or not np.isfinite(b) or b == 0:
        return None
    return float(a / b)


def window_ticks(t0_ns, period_ns, n_ticks, begin_s=None, end_s=None):
    """Indices [first, last) of the ticks t0 + k T (CLOCK_MONOTONIC [ns]) that lie in
    [begin_s, end_s] (time.monotonic() [s]; None: open)."""
    first = 0 if begin_s is None else int(np.ceil((begin_s * 1e9 - t0_ns) / period_ns))
    last = n_ticks if end_s is None else int(np.floor((end_s * 1e9 - t0_ns) / period_ns)) + 1
    first, last = min(max(first, 0), n_ticks), min(max(last, 0), n_ticks)
    return first, max(first, last)


def cpu_times(text=None):
    """The aggregate `cpu` line of /proc/stat (or of `text`): user, nice, system, idle,
    iowait, irq, softirq, steal [clock ticks]; None where there is no such file."""
    if text is None:
        try:
            with open('/proc/stat', encoding='ascii') as fh:
                text = fh.read()
        except OSError:
            return None
    for line in text.splitlines():
        parts = line.split()
        if parts and parts[0] == 'cpu':
            return tuple(int(v) for v in (parts[1:9] + ['0'] * 8)[:8])
    return None


def cpu_shares(before, after):
    """The share of all CPUs' time between two `cpu_times` that was stolen by the
    hypervisor: {'steal_fraction'}; None if either is missing or no time passed.

    The kernel adds steal from the hypervisor's clock; its user / system / idle counts are
    samples at the scheduler tick, which loops waking at 1 kHz largely escape, so they are
    not used (docs/performance.md, "The host's floor")."""
    if before is None or after is None:
        return None
    delta = np.subtract(after, before)
    total = int(delta.sum())
    if total <= 0:
        return None
    return {'steal_fraction': float(delta[7] / total)}


# --- the child's loop ------------------------------------------------------------------------
def tick(period_ns, n_ticks=None, stopped=()):
    """Sleep to the ticks t0 + k T (t0 one period from now) until `n_ticks` are done (None:
    no limit) or `stopped` is non-empty (a list a signal handler appends to). Returns
    (t0_ns, lateness_ns (K,) int64): per tick, when it woke after its instant."""
    blocks = [np.empty(_CHUNK, np.int64)]
    i = k = 0
    t0 = time.monotonic_ns() + period_ns
    target = t0
    while not stopped and (n_ticks is None or k < n_ticks):
        now = time.monotonic_ns()
        if now < target:
            time.sleep((target - now) * 1e-9)
            now = time.monotonic_ns()
        if i == _CHUNK:
            blocks.append(np.empty(_CHUNK, np.int64))
            i = 0
        blocks[-1][i] = now - target
        i += 1
        k += 1
        target += period_ns
    blocks[-1] = blocks[-1][:i]
    return t0, np.concatenate(blocks)


def _child(out, rate_hz, rt_priority, seconds):
    """The probe's process: scheduling as asked, the loop, then its record to `out` (.npz)."""
    from vsj_msgs_py.env import set_realtime_priority

    stopped = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stopped.append(signum))
    applied = bool(rt_priority) and set_realtime_priority(rt_priority, 'vsj-host-probe')
    period_ns = int(round(1e9 / rate_hz))
    gc.freeze()
    sys.stdout.buffer.write(READY)
    sys.stdout.buffer.flush()
    n_ticks = None if seconds is None else int(round(seconds * rate_hz))
    t0, lateness = tick(period_ns, n_ticks, stopped)
    np.savez(out, t0_ns=t0, period_ns=period_ns, lateness_ns=lateness, rt_applied=applied)
    return 0


# --- the parent's handle ---------------------------------------------------------------------
class HostProbe:
    """The probe's child process, seen from the process that measures beside it.

    `start()` launches it and returns once it is about to tick (before its first tick);
    `begin()` and `end()` mark the window (time.monotonic() and /proc/stat) the summary is
    over; `stop()` stops it (SIGINT) and reads its record. A context manager: start on
    entry, stop on exit. `seconds`: the child stops on its own after that many ticks' time
    (`wait()` for it); None: it ticks until stopped.
    """

    def __init__(self, rate_hz=1000.0, rt_priority=0, seconds=None):
        self.rate_hz = float(rate_hz)
        self.rt_priority = int(rt_priority)
        self.seconds = seconds
        self.proc = None
        self.record = None
        self._marks = {}
        self._samples = []          # (time.monotonic(), time.time(), cpu_times()) of the window
        self._sampler = None
        self._out = None
        self._err = None

    def start(self, timeout_s=30.0):
        """Launch the child; wait (up to timeout_s [s]) until it reports ready."""
        fd, self._out = tempfile.mkstemp(suffix='.npz', prefix='vsj_host_probe_')
        os.close(fd)
        self._err = tempfile.TemporaryFile()
        cmd = [sys.executable, '-m', 'vsj_bringup.host_probe', '--tick-out', self._out,
               '--rate-hz', repr(self.rate_hz), '--rt-priority', str(self.rt_priority)]
        if self.seconds is not None:
            cmd += ['--seconds', repr(float(self.seconds))]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=self._err)
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        if not ready or self.proc.stdout.readline() != READY:
            self.proc.kill()
            code = self.proc.wait()
            self.proc = None
            os.unlink(self._out)
            why = (f'not ready within {timeout_s:g} s' if not ready else f'exit code {code}')
            raise RuntimeError(f'host probe did not start ({why}): {self._stderr()}')
        return self

    def begin(self):
        """Open the window: ticks from now on count; /proc/stat is sampled every
        CPU_SAMPLE_S until `end`."""
        self._marks['begin'] = (time.monotonic(), cpu_times(), os.getloadavg()[0])
        self._samples = [(self._marks['begin'][0], time.time(), self._marks['begin'][1])]
        done = threading.Event()

        def sample():
            while not done.wait(CPU_SAMPLE_S):
                self._samples.append((time.monotonic(), time.time(), cpu_times()))
        thread = threading.Thread(target=sample, name='host-probe-cpu', daemon=True)
        thread.start()
        self._sampler = (done, thread)

    def end(self):
        """Close the window: ticks after now do not count."""
        self._marks['end'] = (time.monotonic(), cpu_times(), os.getloadavg()[0])
        if self._sampler is not None:
            done, thread = self._sampler
            done.set()
            thread.join(2.0)
            self._sampler = None
            self._samples.append((self._marks['end'][0], time.time(), self._marks['end'][1]))

    def intervals(self):
        """The window's /proc/stat intervals (CPU_SAMPLE_S each, the last one shorter), once
        stopped: `monotonic_s` and `wall_s` (M + 1,), their edges on time.monotonic() and
        time.time() [s]; `steal_fraction` (M,), of all CPUs' time in each; and
        `probe_late_fraction` (M,), of the probe's ticks in each (NaN: none). None without
        two samples, /proc/stat or the record."""
        rows = self._samples
        if len(rows) < 2 or any(r[2] is None for r in rows) or self.record is None:
            return None
        mono = np.array([r[0] for r in rows])
        delta = np.diff(np.array([r[2] for r in rows], dtype=np.int64), axis=0)
        total = delta.sum(axis=1)
        steal = np.where(total > 0, delta[:, 7] / np.maximum(total, 1), np.nan)
        rec = self.record
        ticks = np.arange(len(rec['lateness_ns']))
        t_tick = (int(rec['t0_ns']) + ticks * int(rec['period_ns'])) * 1e-9
        _, late = late_per_interval(t_tick, rec['lateness_ns'] * 1e-9 > LATE_S, mono)
        return {'monotonic_s': mono, 'wall_s': np.array([r[1] for r in rows]),
                'steal_fraction': steal, 'probe_late_fraction': late}

    def wait(self, timeout_s=None):
        """Wait for a child started with `seconds` to finish on its own."""
        self.proc.wait(timeout=timeout_s)

    def stop(self, timeout_s=20.0):
        """Stop the child (SIGINT: it writes its record and exits) and read the record."""
        if self.proc is None:
            return self
        stop_processes([self.proc], timeout_s)
        self.proc.stdout.close()
        try:
            with np.load(self._out) as z:
                self.record = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise RuntimeError(f'host probe left no record ({exc}): {self._stderr()}') from exc
        finally:
            os.unlink(self._out)
            self._err.close()
            self.proc = None
        return self

    def _stderr(self):
        self._err.seek(0)
        return self._err.read().decode('utf-8', 'replace')[-2000:]

    def summary(self, crop=True):
        """The figures (module docstring) of the ticks inside the window (crop False, or
        begin / end not marked: every tick of the record), with rate_hz, rt_priority (asked,
        and whether applied), `seconds` (the ticks counted x T [s]), `window_s` (end - begin
        [s]; None unless both are marked), and over the marks `cpu` (`cpu_shares`) and
        `loadavg_1min`."""
        r = self.record
        period_ns, n = int(r['period_ns']), len(r['lateness_ns'])
        begin, end = self._marks.get('begin'), self._marks.get('end')
        first, last = 0, n
        if crop:
            first, last = window_ticks(int(r['t0_ns']), period_ns, n,
                                       begin[0] if begin else None, end[0] if end else None)
        return {'rate_hz': self.rate_hz, 'rt_priority': self.rt_priority,
                'rt_priority_applied': bool(r['rt_applied']),
                'seconds': (last - first) * period_ns * 1e-9,
                'window_s': end[0] - begin[0] if begin and end else None,
                **summary(r['lateness_ns'][first:last] * 1e-9, period_ns * 1e-9),
                'cpu': cpu_shares(begin[1], end[1]) if begin and end else None,
                'loadavg_1min': [m[2] for m in (begin, end) if m]}

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()


def probe(seconds, rate_hz=1000.0, rt_priority=0):
    """The probe alone for `seconds` [s] at `rate_hz` [Hz] (SCHED_FIFO at `rt_priority`,
    0: normal scheduler); returns `HostProbe.summary` over all its ticks (the CPU shares
    from its ready line to its exit)."""
    hp = HostProbe(rate_hz, rt_priority, seconds).start()
    hp.begin()
    try:
        hp.wait(timeout_s=seconds + 60.0)
    finally:
        hp.end()
        hp.stop()
    return hp.summary(crop=False)


def line(s):
    """One human line of a summary."""
    p = s['lateness_ms']
    cpu = s.get('cpu') or {}
    rt = (f"SCHED_FIFO {s['rt_priority']}" if s.get('rt_priority_applied') else
          'normal scheduler' + (f" (--rt-priority {s['rt_priority']} not applied)"
                                if s.get('rt_priority') else ''))
    return (f"host probe {s['rate_hz']:g} Hz {s['seconds']:.1f} s ({rt}): {s['periods']} "
            f"ticks, late > 1 ms {100 * s['late_fraction']:.3f} %, > 2.5 ms "
            f"{100 * s['very_late_fraction']:.3f} %, lateness p50/p99/p99.9/max "
            f"{p['p50']:.3f}/{p['p99']:.3f}/{p['p99.9']:.3f}/{p['max']:.3f} ms, stalls "
            f"{s['stalls']} (longest {s['longest_stall_ms']:g} ms), CPU steal "
            f"{100 * cpu.get('steal_fraction', float('nan')):.2f} %, load "
            f"{'/'.join(f'{v:.2f}' for v in s['loadavg_1min'])}")


def main(args=None):
    """Console script `vsj-host-probe`: the probe alone; a line on stderr, JSON to stdout
    or --out."""
    parser = argparse.ArgumentParser(
        prog='vsj-host-probe',
        description='The host\'s floor: a plain sleeping loop at absolute ticks in its own '
                    'process; how late its ticks wake.')
    parser.add_argument('--seconds', type=float, default=None,
                        help='how long [s] (default 10; with --tick-out: until SIGINT)')
    parser.add_argument('--rate-hz', type=float, default=1000.0, help='tick rate [Hz]')
    parser.add_argument('--rt-priority', type=int, default=0, metavar='1..99',
                        help='SCHED_FIFO at this priority, as the nodes\' --rt-priority; '
                        '0 = off (default)')
    parser.add_argument('--out', help='write the JSON here (default: stdout)')
    parser.add_argument('--tick-out', help=argparse.SUPPRESS)     # the child's record
    opts = parser.parse_args(args)
    if opts.tick_out:
        return _child(opts.tick_out, opts.rate_hz, opts.rt_priority, opts.seconds)
    res = probe(10.0 if opts.seconds is None else opts.seconds, opts.rate_hz,
                opts.rt_priority)
    print(line(res), file=sys.stderr)
    text = json.dumps(res, indent=2)
    if opts.out:
        with open(opts.out, 'w', encoding='utf-8') as fh:
            fh.write(text)
    else:
        print(text, flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
