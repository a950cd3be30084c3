"""Desired trajectories (q_d, theta_kd) for the controller: ROS-free, model-free.

A `Trajectory` is what a trajectory_msgs/JointTrajectory on /vsj/reference means under the
contract (joint_trajectory_controller semantics): points with times from a start time,
positions and optional velocities for the two outputs (q, theta_k) [rad].

Interpolation: piecewise cubic Hermite between points, C1 (continuous value and slope).
Velocities given in the message are used as the slopes (exact for a sampled smooth
trajectory up to O(h^4)); where they are absent the slopes are the monotone PCHIP slopes
(Fritsch-Carlson) of the points, which never overshoot between points -- a reference that
overshoots would ask the funnel to follow a wiggle the user never asked for. Cubic Hermite
rather than a global spline: a point only influences its two neighbouring segments, so a
long sampled trajectory costs O(1) per sample with a moving cursor. Before the first point
the first point is held; after the last point the last is held (zero slope), as a setpoint.
A single point (time_from_start 0 or not) is a setpoint.

Files: `load_csv` reads a reference from a CSV file (header `t,q_d,theta_kd`, optionally
`dq_d,dtheta_kd`; s, rad, rad/s) into a Trajectory that starts on receipt, as a received
message does; `write_csv` writes one (every number with 17 significant digits, so a file
written and read back gives the same points). `outputs_from_joints` orders the joints of a
JointTrajectory's arrays into (q, theta_k) columns, converting a stiffness joint [Nm/rad]
to the stiffness motor angle [rad] by the exact inverse of eq (9).
"""
import bisect
import csv

import numpy as np

from vsj_msgs_py import contract
from vsj_ppc_ros.profiles import SMOOTHSTEP5_MAX_SLOPE, smoothstep5


class TrajectoryError(ValueError):
    """A trajectory that cannot be followed. `reason` is a short code for counting."""

    def __init__(self, reason, detail):
        super().__init__(f'{reason}: {detail}')
        self.reason = reason
        self.detail = detail


def pchip_slopes(t, y):
    """Monotone (Fritsch-Carlson) slopes of points (t (K,), y (K, D)); shape (K, D).

    The slopes of scipy.interpolate.PchipInterpolator at the knots (tests/test_reference.py
    checks equality); computed here because the node takes a reference on its loop's
    thread, and PchipInterpolator(t, y).derivative()(t) takes 2.2 ms for 11,001 points
    against 0.9 ms for this (2-core Xeon VM, numpy 2.4, scipy 1.17).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) < 2:
        return np.zeros_like(y)
    h = np.diff(t)[:, None]
    delta = np.diff(y, axis=0) / h
    m = np.zeros_like(y)
    if len(t) == 2:
        m[:] = delta[0]
        return m
    w1 = 2.0 * h[1:] + h[:-1]
    w2 = h[1:] + 2.0 * h[:-1]
    same_sign = delta[:-1] * delta[1:] > 0.0
    with np.errstate(divide='ignore', invalid='ignore'):
        harmonic = (w1 + w2) / (w1 / delta[:-1] + w2 / delta[1:])
    m[1:-1] = np.where(same_sign, harmonic, 0.0)
    # One-sided three-point ends, limited so as not to overshoot (as scipy's PCHIP).
    for end, (d0, d1, h0, h1) in ((0, (delta[0], delta[1], h[0], h[1])),
                                  (-1, (delta[-1], delta[-2], h[-1], h[-2]))):
        s = ((2.0 * h0 + h1) * d0 - h0 * d1) / (h0 + h1)
        s = np.where(np.sign(s) != np.sign(d0), 0.0, s)
        s = np.where((np.sign(d0) != np.sign(d1)) & (np.abs(s) > 3.0 * np.abs(d0)), 3.0 * d0, s)
        m[end] = s
    return m


CHUNK = 2048          # values per tolist()/del while a loop may wait for the GIL


def _floats(values):
    """values (K,) -> list of K Python floats, converted CHUNK at a time."""
    values = np.ascontiguousarray(values, dtype=float)
    out = []
    for i in range(0, len(values), CHUNK):
        out.extend(values[i:i + CHUNK].tolist())
    return out


class Trajectory:
    """(q_d, theta_kd) [rad] as a C1 function of time.

    times: (K,) strictly increasing [s] from `start_s` (the trajectory's start time on the
    controller's clock; NaN until known, to be set before sampling); positions: (K, 2);
    velocities: (K, 2) [rad/s] or None (PCHIP).
    """

    def __init__(self, start_s, times, positions, velocities=None):
        times = np.asarray(times, dtype=float).reshape(-1)
        positions = np.asarray(positions, dtype=float).reshape(len(times), 2)
        if len(times) == 0:
            raise TrajectoryError('empty', 'a trajectory needs at least one point')
        # start_s may be NaN: "start on receipt" before the controller knows its time.
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
            raise TrajectoryError('non_finite', 'non-finite time or position in trajectory')
        if len(times) > 1 and np.any(np.diff(times) <= 0.0):
            k = int(np.argmax(np.diff(times) <= 0.0))
            raise TrajectoryError('non_increasing_time',
                                  f'time_from_start must increase: point {k + 1} at '
                                  f'{times[k + 1]} s after point {k} at {times[k]} s')
        if velocities is None:
            velocities = pchip_slopes(times, positions)
        else:
            velocities = np.asarray(velocities, dtype=float).reshape(len(times), 2)
            if not np.all(np.isfinite(velocities)):
                raise TrajectoryError('non_finite', 'non-finite velocity in trajectory')
        self.start_s = float(start_s)
        self.times = times
        self.positions = positions
        self.velocities = velocities
        # Plain floats for the per-step path, one flat list per column, built in chunks:
        # the intake's worker builds them while the loop runs, and one tolist() of a
        # (K, 2) array holds the GIL for the whole array (24 ms for 60,800 points here,
        # one list object per row); a chunk holds it ~0.05 ms.
        self._t = _floats(times)
        self._q, self._k = _floats(positions[:, 0]), _floats(positions[:, 1])
        self._vq, self._vk = _floats(velocities[:, 0]), _floats(velocities[:, 1])
        self._cursor = 0

    def release(self):
        """Empty the per-step lists a chunk at a time (freeing 60,800 floats at once holds
        the GIL ~1 ms): for the thread that drops a long trajectory while a loop runs."""
        for lst in (self._t, self._q, self._k, self._vq, self._vk):
            while lst:
                del lst[-CHUNK:]

    @classmethod
    def setpoint(cls, start_s, q_d, theta_kd):
        return cls(start_s, [0.0], [[q_d, theta_kd]])

    @property
    def end_s(self):
        return self.start_s + self._t[-1]

    def sample(self, t_s):
        """(q_d, theta_kd) at controller time t_s [s]; O(1) amortized for increasing t."""
        tau = t_s - self.start_s
        ts = self._t
        if tau <= ts[0]:
            return self._q[0], self._k[0]
        if tau >= ts[-1]:
            return self._q[-1], self._k[-1]
        k = self._cursor
        if not ts[k] <= tau < ts[k + 1]:
            if k + 2 < len(ts) and ts[k + 1] <= tau < ts[k + 2]:
                k += 1                            # the usual case: the next segment
            else:
                k = bisect.bisect_right(ts, tau) - 1
            self._cursor = k
        h = ts[k + 1] - ts[k]
        s = (tau - ts[k]) / h
        s2 = s * s
        s3 = s2 * s
        h00 = 2.0 * s3 - 3.0 * s2 + 1.0           # cubic Hermite basis
        h10 = s3 - 2.0 * s2 + s
        h01 = -2.0 * s3 + 3.0 * s2
        h11 = s3 - s2
        q, tk, vq, vk = self._q, self._k, self._vq, self._vk
        return (h00 * q[k] + h10 * h * vq[k] + h01 * q[k + 1] + h11 * h * vq[k + 1],
                h00 * tk[k] + h10 * h * vk[k] + h01 * tk[k + 1] + h11 * h * vk[k + 1])

    def sample_array(self, t_s):
        """Vectorized `sample` over times t_s (M,) -> (M, 2)."""
        return np.array([self.sample(float(t)) for t in np.asarray(t_s).reshape(-1)])


def sample_points(profile, t):
    """Positions (K, 2) and velocities (K, 2) of a vectorized profile(t) -> (q_d, theta_kd)
    at the times t (K,) [s] >= 0.

    Velocities are central differences of the profile (one-sided at t = 0) with a step much
    smaller than any sampling, so the Hermite interpolant reproduces the profile to O(dt^4).
    """
    t = np.asarray(t, dtype=float)
    q, tk = profile(t)
    eps = 1e-6
    qp, tkp = profile(t + eps)
    qm, tkm = profile(np.maximum(t - eps, 0.0))
    span = (t + eps) - np.maximum(t - eps, 0.0)
    return (np.column_stack([q, tk]),
            np.column_stack([(qp - qm) / span, (tkp - tkm) / span]))


def sampled(profile, duration_s, dt_s, start_s=0.0):
    """Sample a vectorized profile(t) -> (q_d, theta_kd) every dt_s over [0, duration_s]
    into a Trajectory with velocities (`sample_points`)."""
    t = np.arange(int(round(duration_s / dt_s)) + 1) * dt_s
    return Trajectory(start_s, t, *sample_points(profile, t))


class Blended:
    """A trajectory entered smoothly from another desired value.

    r(t) = new(t) + offset (1 - smoothstep5((t - t_blend) / duration)): at t_blend it equals
    new(t_blend) + offset (the old desired value, so the output errors do not jump), after
    t_blend + duration it is exactly `new`. C2 in the blend, C1 overall.
    """

    def __init__(self, new, t_blend_s, offset, duration_s):
        self.new = new
        self.t_blend_s = float(t_blend_s)
        self.offset = (float(offset[0]), float(offset[1]))
        self.duration_s = float(duration_s)
        self.start_s = new.start_s

    @property
    def end_s(self):
        return max(self.new.end_s, self.t_blend_s + self.duration_s)

    def release(self):
        """Empty the blended-into trajectory's per-step lists (Trajectory.release)."""
        self.new.release()

    def sample(self, t_s):
        q, tk = self.new.sample(t_s)
        w = 1.0 - smoothstep5((t_s - self.t_blend_s) / self.duration_s)
        return q + self.offset[0] * w, tk + self.offset[1] * w


def blend_duration(offset, max_rate, minimum_s=0.05):
    """Blend time [s] so the blend's added slope stays below max_rate (2,) [rad/s]."""
    return max(minimum_s, *(SMOOTHSTEP5_MAX_SLOPE * abs(o) / r for o, r in zip(offset, max_rate)))


# --- files ----------------------------------------------------------------------------------
CSV_COLUMNS = ('t', 'q_d', 'theta_kd')               # [s], [rad], [rad]
CSV_VELOCITY_COLUMNS = ('dq_d', 'dtheta_kd')         # [rad/s], [rad/s], both or neither


def load_csv(path):
    """A reference from a CSV file, as a Trajectory that starts on receipt (start_s NaN).

    Parameters
    ----------
    path : str or os.PathLike
        Comma-separated, one header line naming the columns `t,q_d,theta_kd` [s, rad, rad]
        and optionally `dq_d,dtheta_kd` [rad/s] (both or neither; any order), then one row
        per point with t increasing. Lines that are empty or start with '#' are skipped.
        Without velocities the slopes are PCHIP's (`pchip_slopes`), as for a message.

    Returns
    -------
    Trajectory
        Times from the file's t (the first point is held before its time).

    Raises
    ------
    TrajectoryError
        Reason 'unreadable' (no such file, not text), 'csv_header' (a missing, unknown or
        repeated column, or dq_d without dtheta_kd), 'csv_row' (a row with another number
        of cells than the header), 'csv_cell' (a cell that is not a finite number),
        'non_increasing_time', 'empty'; the detail names the file, the line and, for a
        cell, the column.
    """
    name = str(path)
    try:
        with open(path, encoding='utf-8', newline='') as fh:
            lines = [(n, line) for n, line in enumerate(fh, 1)
                     if line.strip() and not line.lstrip().startswith('#')]
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError('unreadable', f'{name}: {getattr(exc, "strerror", None) or exc}'
                              ) from None
    if not lines:
        raise TrajectoryError('empty', f'{name}: no header line (need '
                              f'{",".join(CSV_COLUMNS)}[,{",".join(CSV_VELOCITY_COLUMNS)}])')
    try:
        rows = list(csv.reader([line for _, line in lines]))
    except csv.Error as exc:                       # e.g. a NUL byte: not a text table
        raise TrajectoryError('unreadable', f'{name}: not a CSV table ({exc})') from None
    line_of = [n for n, _ in lines]
    header = [c.strip() for c in rows[0]]
    columns = _csv_columns(name, line_of[0], header)
    if len(rows) == 1:
        raise TrajectoryError('empty', f'{name}: a header and no points')
    values = np.empty((len(rows) - 1, len(header)))
    for k, row in enumerate(rows[1:]):
        line = line_of[k + 1]
        if len(row) != len(header):
            raise TrajectoryError('csv_row', f'{name}:{line}: {len(row)} cells, the header '
                                  f'has {len(header)} ({",".join(header)})')
        for j, cell in enumerate(row):
            try:
                v = float(cell)
            except ValueError:
                v = float('nan')
            if not np.isfinite(v):
                raise TrajectoryError('csv_cell', f'{name}:{line}: column {j + 1} '
                                      f'({header[j]}): {cell.strip()!r} is not a finite '
                                      'number')
            values[k, j] = v
    t = values[:, columns['t']]
    dt = np.diff(t)
    if np.any(dt <= 0.0):
        k = int(np.argmax(dt <= 0.0))
        raise TrajectoryError('non_increasing_time', f'{name}:{line_of[k + 2]}: column '
                              f'{columns["t"] + 1} (t): t = {float(t[k + 1])!r} s after '
                              f'{float(t[k])!r} s on line {line_of[k + 1]}; t must increase')
    positions = values[:, [columns['q_d'], columns['theta_kd']]]
    velocities = (values[:, [columns['dq_d'], columns['dtheta_kd']]] if 'dq_d' in columns
                  else None)
    return Trajectory(float('nan'), t, positions, velocities)


def _csv_columns(name, line, header):
    """{column name: index} of a CSV header, or TrajectoryError('csv_header')."""
    allowed = CSV_COLUMNS + CSV_VELOCITY_COLUMNS
    need = f'{",".join(CSV_COLUMNS)}[,{",".join(CSV_VELOCITY_COLUMNS)}]'
    unknown = [c for c in header if c not in allowed]
    repeated = sorted({c for c in header if header.count(c) > 1})
    missing = [c for c in CSV_COLUMNS if c not in header]
    half = [c for c in CSV_VELOCITY_COLUMNS if c in header]
    problem = (f'unknown column {unknown[0]!r}' if unknown
               else f'column {repeated[0]!r} twice' if repeated
               else f'no column {missing[0]!r}' if missing
               else f'{half[0]} without {(set(CSV_VELOCITY_COLUMNS) - set(half)).pop()}'
               if len(half) == 1 else None)
    if problem:
        raise TrajectoryError('csv_header', f'{name}:{line}: header {",".join(header)!r}: '
                              f'{problem}; need {need}')
    return {c: j for j, c in enumerate(header)}


def write_csv(path, times, positions, velocities=None):
    """Write points as a CSV reference that `load_csv` reads back exactly.

    Parameters
    ----------
    path : str or os.PathLike
    times : (K,) array [s]
    positions : (K, 2) array [rad]
        q_d, theta_kd.
    velocities : (K, 2) array [rad/s], optional
        dq_d, dtheta_kd; None: the columns are left out (PCHIP slopes when read).
    """
    t = np.asarray(times, dtype=float).reshape(-1)
    cols = [t, *np.asarray(positions, dtype=float).reshape(len(t), 2).T]
    header = list(CSV_COLUMNS)
    if velocities is not None:
        cols += list(np.asarray(velocities, dtype=float).reshape(len(t), 2).T)
        header += CSV_VELOCITY_COLUMNS
    with open(path, 'w', encoding='utf-8', newline='') as fh:
        fh.write(','.join(header) + '\n')
        for row in zip(*(c.tolist() for c in cols)):
            fh.write(','.join(f'{v:.17g}' for v in row) + '\n')


def outputs_from_joints(names, positions, velocities=None, stiffness_map=None):
    """A JointTrajectory's arrays as (q, theta_k) columns: positions (K, 2) [rad] and
    velocities (K, 2) [rad/s] or None.

    Parameters
    ----------
    names : list of str
        The joints (vsj_link and one of vsj_stiffness_motor [rad], vsj_stiffness [Nm/rad]),
        as `views.check_trajectory_arrays` admits them.
    positions, velocities : (K, 2) arrays
        In the order of `names`; velocities may be None.
    stiffness_map : (K_E, Delta, n), optional
        Geometry of eq (9) for a vsj_stiffness joint (default: the contract's).

    Raises
    ------
    TrajectoryError
        'out_of_range' for a stiffness <= 0 Nm/rad.
    """
    i_link = list(names).index(contract.JOINT_LINK)
    i_k = 1 - i_link
    pos = np.asarray(positions, dtype=float)
    vel = None if velocities is None else np.asarray(velocities, dtype=float)
    q_d, tk_d = pos[:, i_link], pos[:, i_k]
    dq_d = None if vel is None else vel[:, i_link]
    dtk_d = None if vel is None else vel[:, i_k]
    if names[i_k] == contract.JOINT_STIFFNESS:      # Nm/rad -> rad, exact inverse of (9)
        geometry = stiffness_map or (contract.K_E_DEFAULT, contract.DELTA_DEFAULT,
                                     contract.N_DEFAULT)
        if tk_d.min() <= 0.0:
            raise TrajectoryError('out_of_range', f'stiffness {tk_d.min()} Nm/rad <= 0')
        sigma = tk_d
        tk_d = contract.theta_k_from_stiffness(sigma, *geometry)
        if dtk_d is not None:
            dtk_d = contract.theta_k_rate_from_stiffness(sigma, dtk_d, *geometry)
    return (np.column_stack([q_d, tk_d]),
            None if vel is None else np.column_stack([dq_d, dtk_d]))


def joint_outputs(names, positions, velocities=None, stiffness_map=None, n=1):
    """`outputs_from_joints` per joint of an n-joint reference (contract.reference_joint_names
    (n), as `views.check_trajectory_arrays(..., n)` admits them): [(positions (K, 2),
    velocities (K, 2) or None)] of joint 1..n, each joint's stiffness in rad or Nm/rad."""
    names = list(names)
    pos = np.asarray(positions, dtype=float)
    vel = None if velocities is None else np.asarray(velocities, dtype=float)
    out = []
    for i in range(1, n + 1):
        sfx = contract.joint_suffix(i, n)
        cols = [k for k, name in enumerate(names) if name.endswith(sfx)
                and name[:len(name) - len(sfx)] in (contract.JOINT_LINK,
                                                     contract.JOINT_STIFFNESS_MOTOR,
                                                     contract.JOINT_STIFFNESS)]
        own = [names[k][:len(names[k]) - len(sfx)] for k in cols]
        out.append(outputs_from_joints(own, pos[:, cols],
                                       None if vel is None else vel[:, cols], stiffness_map))
    return out


class JointsTrajectory:
    """The references of N joints (one `Trajectory` each, on the same times), followed
    together: `sample(t)` -> ((q_d, theta_kd) of joint 1, ..., of joint N) [rad], the law's
    (N, 2) reference. `start_s` is every joint's."""

    def __init__(self, joints):
        self.joints = tuple(joints)
        self.times = self.joints[0].times

    @property
    def start_s(self):
        return self.joints[0].start_s

    @start_s.setter
    def start_s(self, value):
        for traj in self.joints:
            traj.start_s = float(value)

    @property
    def end_s(self):
        return max(traj.end_s for traj in self.joints)

    def release(self):
        for traj in self.joints:
            traj.release()

    def sample(self, t_s):
        return tuple(traj.sample(t_s) for traj in self.joints)
