"""Cheap log throttling for per-step code paths.

rclpy's `logger.warning(..., throttle_duration_sec=...)` inspects the caller's frame
(inspect.getframeinfo, file system lookups) on every call, throttled or not: about 300 us
per call here, more than a whole control step. `Throttle` decides first, on the monotonic
clock, so a suppressed message costs well under a microsecond.
"""
import time


class Throttle:
    """`throttle(key)` is True at most once per `period_s` per key."""

    def __init__(self, period_s=1.0):
        self.period_ns = int(period_s * 1e9)
        self._last = {}

    def __call__(self, key):
        now = time.monotonic_ns()
        last = self._last.get(key)
        if last is not None and now - last < self.period_ns:
            return False
        self._last[key] = now
        return True
