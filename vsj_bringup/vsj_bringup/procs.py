"""Child processes of the tools and tests: start console scripts, stop them cleanly."""
import os
import signal
import subprocess
import sys


def bin_path(name):
    """A console script of this environment (next to the running interpreter)."""
    return os.path.join(os.path.dirname(sys.executable), name)


def stop(procs, timeout_s=20.0):
    """SIGINT each running process (nodes shut down cleanly), wait, SIGKILL a stuck one."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:          # a stuck process must not hang the run
            p.kill()
            p.wait()
