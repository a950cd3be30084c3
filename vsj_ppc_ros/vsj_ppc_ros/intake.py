"""References parsed off the loop's thread and handed over to it. ROS-free.

A long reference (a 10 s trajectory sampled at 1 kHz is 10,001 points) costs milliseconds to
read and to prepare for interpolation; on the thread of the executor that answers states it
would hold the next command back. `ReferenceIntake` is the hand-over of ros2_control's
realtime buffers for this: the subscription's callback only queues the serialized bytes
(`submit`, microseconds), a worker thread parses them (`parse`, e.g. the vectorized CDR
reader of vsj_msgs_py.trajectory_cdr, which holds the GIL for well under a period at a
time), and the loop's thread takes the finished results between two states (`take`), where
applying one is a few assignments.
"""
import collections
import queue
import sys
import threading
import time

LOOP_SWITCH_INTERVAL_S = 2e-4      # [s] the GIL switch interval of a process with a loop


def bound_gil_wait(interval_s=LOOP_SWITCH_INTERVAL_S):
    """Lower the interpreter's GIL switch interval to `interval_s` (never raise it)."""
    sys.setswitchinterval(min(sys.getswitchinterval(), interval_s))


class ReferenceIntake:
    """A worker thread that turns submitted bytes into results with `parse`.

    Parameters
    ----------
    parse : callable
        parse(raw) -> result, run on the worker thread; the exception it raises is handed
        over in place of a result.
    name : str
        Name of the worker thread.

    Notes
    -----
    Results come out in submission order. `take` and `submit` are called from the loop's
    thread only; the queues between the two threads are thread-safe without locks on the
    loop's path (queue.SimpleQueue, collections.deque).
    """

    def __init__(self, parse, name='reference_intake'):
        self._parse = parse
        self._inbox = queue.SimpleQueue()
        self._ready = collections.deque()
        self.submitted = 0
        self.taken = 0
        self.max_parse_s = 0.0            # [s] wall time of the slowest parse
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    @property
    def in_flight(self):
        """Submitted and not yet taken."""
        return self.submitted - self.taken

    @property
    def ready(self):
        return bool(self._ready)

    def submit(self, raw):
        """Queue `raw` for parsing (returns at once)."""
        self.submitted += 1
        self._inbox.put(raw)

    def defer(self, fn, *args):
        """Run fn(*args) on the worker, after what was submitted before (its result and
        exceptions are dropped). Passing an object here also hands its last reference over,
        so that it is freed there."""
        self._inbox.put((fn, args))

    def take(self):
        """The results finished so far, oldest first: a list of (result, exception)."""
        out = []
        while self._ready:
            out.append(self._ready.popleft())
        self.taken += len(out)
        return out

    def _work(self):
        while True:
            raw = self._inbox.get()
            if raw is None:
                return
            if isinstance(raw, tuple):
                fn, args = raw
                try:
                    fn(*args)
                except Exception:         # a deferred call must not stop the worker
                    pass
                del raw, fn, args         # freed here, not on the loop's thread
                continue
            t0 = time.perf_counter()
            try:
                item = (self._parse(raw), None)
            except Exception as exc:      # handed over: the node counts and reports it
                item = (None, exc)
            self.max_parse_s = max(self.max_parse_s, time.perf_counter() - t0)
            self._ready.append(item)

    def close(self, timeout=1.0):
        """Stop the worker (after the parse in progress, if any)."""
        self._inbox.put(None)
        self._thread.join(timeout)
