"""trajectory_msgs/JointTrajectory from its serialized bytes, vectorized (no message objects).

Why: rclpy builds one Python object per point and per array when it deserializes a
JointTrajectory (87 ms for 11,001 points on a 2-core Xeon VM), on the thread that takes the
message. A subscription with `raw=True` hands over the CDR bytes instead, and this module
reads the arrays out of them with numpy in about a millisecond, on any thread: the loop's
executor never waits for a long reference (see vsj_ppc_ros.intake).

The layout is plain CDR (XCDR1, the encapsulation of ROS 2's rmw implementations), little or
big endian by the encapsulation header; alignment is relative to the byte after that
header; a sequence of float64 is a uint32 count followed, when the count is not 0, by the
elements aligned to 8 bytes. A point's start is 4-aligned, so its layout is one of two (start
at 0 or 4 mod 8); the points of a trajectory whose points all have the same array lengths
alternate between at most those two layouts, which this module reads with strided numpy
gathers, checking every point's counts. Other messages (lengths differing between points)
are read point by point, yielding the GIL every `YIELD_EVERY` points.

`trajectory_arrays_from_cdr(buf)` returns what `views.trajectory_from_msg(msg)` returns and
raises the same `MessageError`s; tests check both against rclpy's deserialization.
"""
import struct
import time

import numpy as np

from vsj_msgs_py.views import MessageError, check_trajectory_arrays

YIELD_EVERY = 256          # points read between GIL releases on the point-by-point path

_ENCAPSULATIONS = {0x0000: '>', 0x0001: '<', 0x0002: '>', 0x0003: '<'}   # CDR, PL_CDR BE/LE


class _Reader:
    """Sequential CDR reader over a memoryview; offsets relative to the payload start."""

    def __init__(self, buf, order):
        self.buf = buf
        self.base = 4                      # alignment origin: after the encapsulation header
        self.pos = 0
        self.order = order
        self.end = len(buf) - self.base

    def _need(self, n):
        if self.pos + n > self.end:
            raise MessageError('truncated', f'serialized trajectory ends at byte {self.end}, '
                               f'needed {self.pos + n}')

    def align(self, n):
        self.pos += (-self.pos) % n

    def _primitive(self, code):
        """One aligned CDR primitive of struct format `code` ('I': uint32, 'i': int32)."""
        size = struct.calcsize('<' + code)
        self.align(size)
        self._need(size)
        v = struct.unpack_from(self.order + code, self.buf, self.base + self.pos)[0]
        self.pos += size
        return v

    def u32(self):
        return self._primitive('I')

    def i32(self):
        return self._primitive('i')

    def string(self):
        n = self.u32()
        self._need(n)
        raw = bytes(self.buf[self.base + self.pos:self.base + self.pos + n])
        self.pos += n
        if n == 0:
            return ''
        return raw[:-1].decode('utf-8', errors='replace')    # without the terminating NUL

    def doubles(self):
        n = self.u32()
        if n == 0:
            return ()
        self.align(8)
        self._need(8 * n)
        v = struct.unpack_from(f'{self.order}{n}d', self.buf, self.base + self.pos)
        self.pos += 8 * n
        return v


def _point_layout(start, lengths):
    """Offsets (relative to the payload) in one point that starts at `start` (4-aligned).

    lengths: counts of positions, velocities, accelerations, effort. Returns (count offsets
    (4,), first-double offsets (4,) (-1 for empty), time offset, size).
    """
    pos = start
    counts, data = [], []
    for n in lengths:
        pos += (-pos) % 4
        counts.append(pos)
        pos += 4
        if n:
            pos += (-pos) % 8
            data.append(pos)
            pos += 8 * n
        else:
            data.append(-1)
    pos += (-pos) % 4
    t_off = pos
    pos += 8
    return counts, data, t_off, pos - start


def _uniform_points(r, n_points, lengths):
    """Every point read at once, when all have `lengths`; None if they do not."""
    start0 = r.pos
    # Layout relative to a point's start, for a start at 0 and at 4 mod 8.
    rel = {}
    for a in (0, 4):
        counts, data, t_off, size = _point_layout(a, lengths)
        rel[a] = (np.array(counts) - a, np.array(data) - a, t_off - a, size)
    # The alignment of point j+1 is that of point j plus its size: constant, alternating,
    # or the first point alone then constant.
    a0 = start0 % 8
    a1 = (a0 + rel[a0][3]) % 8
    align = np.full(n_points, a1, dtype=np.int64)
    align[0] = a0
    if a1 != a0 and rel[a1][3] % 8:
        align[2::2] = a0
    sizes = np.where(align == 0, rel[0][3], rel[4][3])
    starts = start0 + np.concatenate(([0], np.cumsum(sizes[:-1])))   # [bytes] from payload
    end = int(starts[-1] + sizes[-1])
    if end > r.end:
        return None
    is0 = (align == 0)[:, None]
    counts = starts[:, None] + np.where(is0, rel[0][0], rel[4][0])        # (K, 4)
    data = starts[:, None] + np.where(is0, rel[0][1], rel[4][1])
    t_off = starts + np.where(align == 0, rel[0][2], rel[4][2])
    u32 = np.frombuffer(r.buf, dtype=np.dtype(r.order + 'u4'), offset=r.base,
                        count=r.end // 4)
    f8 = np.frombuffer(r.buf, dtype=np.dtype(r.order + 'f8'), offset=r.base,
                       count=r.end // 8)
    if not np.array_equal(u32[counts // 4], np.broadcast_to(lengths, counts.shape)):
        return None
    arrays = [None if n == 0 else f8[data[:, i, None] // 8 + np.arange(n)[None, :]]
              for i, n in enumerate(lengths)]
    sec = u32[t_off // 4].view(np.dtype(r.order + 'i4'))
    times = sec.astype(float) + u32[t_off // 4 + 1].astype(float) * 1e-9
    r.pos = end
    return times, arrays


def _points_one_by_one(r, n_points):
    times = np.empty(n_points)
    pos, vel = [], []
    for k in range(n_points):
        if k and k % YIELD_EVERY == 0:
            time.sleep(0)                # let the loop's thread take the GIL
        seqs = [r.doubles() for _ in range(4)]
        sec = r.i32()
        nsec = r.u32()
        times[k] = sec + nsec * 1e-9
        pos.append(seqs[0])
        vel.append(seqs[1])
    return times, pos, vel


def trajectory_arrays_from_cdr(buf, joints=1):
    """Serialized JointTrajectory -> (stamp_ns, joint_names, times, positions, velocities).

    Parameters
    ----------
    buf : bytes-like
        The message as a `raw=True` subscription delivers it (encapsulation header first;
        bytes after the message are ignored).
    joints : int
        The joints the reference is for (views.check_trajectory_arrays).

    Returns
    -------
    As `vsj_msgs_py.views.trajectory_from_msg`: stamp [ns], names, times (K,) [s],
    positions (K, J), velocities (K, J) or None.

    Raises
    ------
    MessageError
        'truncated' / 'encoding' for bytes that are not a JointTrajectory, and the contract
        checks of `trajectory_from_msg`.
    """
    mv = memoryview(buf).cast('B')
    if len(mv) < 4:
        raise MessageError('truncated', f'{len(mv)} bytes: not a serialized message')
    kind = (mv[0] << 8) | mv[1]
    order = _ENCAPSULATIONS.get(kind)
    if order is None:
        raise MessageError('encoding', f'encapsulation 0x{kind:04x}: not CDR')
    r = _Reader(mv, order)
    sec = r.i32()
    nsec = r.u32()
    r.string()                                          # header.frame_id
    names = [r.string() for _ in range(r.u32())]
    check_trajectory_arrays(names, [0.0], np.zeros(0), None, joints)    # joints first
    n_points = r.u32()
    if n_points == 0:
        check_trajectory_arrays(names, np.zeros(0), np.zeros((0, len(names))), None,
                                joints)
    # Read the first point's counts without moving the reader, then try the strided path.
    probe = _Reader(mv, order)
    probe.pos = r.pos
    lengths = []
    for _ in range(4):
        n = probe.u32()
        lengths.append(n)
        if n:
            probe.align(8)
            probe._need(8 * n)
            probe.pos += 8 * n
    fast = _uniform_points(r, n_points, lengths)
    if fast is not None:
        times, arrays = fast
        positions = arrays[0] if arrays[0] is not None else np.zeros((n_points, 0))
        velocities = arrays[1]
        n = len(names)
        if lengths[0] != n or lengths[1] not in (0, n):
            raise MessageError('length_mismatch', f'point 0: {lengths[0]} positions, '
                               f'{lengths[1]} velocities for {n} joints')
    else:
        times, pos, vel = _points_one_by_one(r, n_points)
        n = len(names)
        for k, (p, v) in enumerate(zip(pos, vel)):
            if len(p) != n or len(v) not in (0, n):
                raise MessageError('length_mismatch', f'point {k}: {len(p)} positions, '
                                   f'{len(v)} velocities for {n} joints')
        positions = np.array(pos, dtype=float).reshape(n_points, n)
        with_vel = all(len(v) == n for v in vel)
        velocities = np.array(vel, dtype=float).reshape(n_points, n) if with_vel else None
    check_trajectory_arrays(names, times, positions, velocities, joints)
    return sec * 1_000_000_000 + nsec, names, times, positions, velocities
