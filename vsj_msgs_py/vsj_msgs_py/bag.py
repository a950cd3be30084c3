"""rosbag2 support through the pure-Python `rosbags` library, pinned to ROS 2 Jazzy.

`typestore()` is the Jazzy typestore the recorder writes and the readers decode with.
`read_reference(path, which)` is the reference a bag recorded on /vsj/reference: the first or
the last message, read from its serialized bytes by the controller's own reader
(`trajectory_cdr.trajectory_arrays_from_cdr`), so what it returns is what the controller
took.
"""
from pathlib import Path

from rosbags.typesys import Stores, get_typestore

from vsj_msgs_py import contract

STORE = Stores.ROS2_JAZZY
BAG_VERSION = 9          # rosbag2 metadata version written by Jazzy
STORAGE_SUFFIXES = ('.mcap', '.db3')

_TYPESTORE = None


class BagError(ValueError):
    """A bag that cannot be read, or holds no usable message (the text says why)."""


def typestore():
    """The rosbags typestore for Jazzy (created once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(STORE)
    return _TYPESTORE


def bag_directory(path):
    """The rosbag2 directory of `path`: the directory itself, or the one holding a storage
    file (.mcap, .db3) with its metadata.yaml. Raises BagError otherwise."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path} does not exist')
    directory = path.parent if path.is_file() and path.suffix in STORAGE_SUFFIXES else path
    if not directory.is_dir():
        raise BagError(f'{path}: not a bag (a directory with metadata.yaml, or its '
                       f'{"/".join(STORAGE_SUFFIXES)} file)')
    if not (directory / 'metadata.yaml').exists():
        raise BagError(f'{directory} has no metadata.yaml (recorder killed?): run '
                       f'`vsj-record --recover {directory}` first')
    return directory


def read_reference(path, which='last', topic=contract.TOPIC_REFERENCE):
    """One reference message of a bag, as the controller reads it.

    Parameters
    ----------
    path : str or os.PathLike
        A bag directory, or its .mcap / .db3 file (`bag_directory`).
    which : 'last' or 'first'
        The last message on `topic` (the reference the controller followed at the end of
        the recording: a later reference replaces an earlier one) or the first.
    topic : str
        Default /vsj/reference (trajectory_msgs/JointTrajectory).

    Returns
    -------
    dict
        receive_ns (the bag's timestamp of the message), stamp_ns, joint_names, times (K,)
        [s], positions (K, J), velocities (K, J) or None -- as
        `trajectory_cdr.trajectory_arrays_from_cdr` --, messages (how many the topic has),
        index (which of them this is), path.

    Raises
    ------
    BagError
        No bag there, no message on the topic, or a malformed message (its reason).
    """
    from rosbags.highlevel import AnyReader

    from vsj_msgs_py.trajectory_cdr import trajectory_arrays_from_cdr
    from vsj_msgs_py.views import MessageError

    if which not in ('first', 'last'):
        raise ValueError(f'which = {which!r}: first or last')
    directory = bag_directory(path)
    msgtype = contract.TOPIC_TYPES[contract.TOPIC_REFERENCE]
    chosen, count = None, 0
    try:
        with AnyReader([directory], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if c.topic == topic and c.msgtype == msgtype]
            count = sum(c.msgcount for c in conns)
            for k, (_, timestamp, raw) in enumerate(reader.messages(conns) if conns else ()):
                chosen = (timestamp, bytes(raw), k)
                if which == 'first':
                    break
    except Exception as exc:        # rosbags raises several types for unreadable bags
        raise BagError(f'cannot read bag {directory}: {exc}') from None
    if chosen is None:
        raise BagError(f'{directory}: no {msgtype} message on {topic}')
    timestamp, raw, index = chosen
    try:
        stamp, names, times, positions, velocities = trajectory_arrays_from_cdr(raw)
    except MessageError as exc:
        raise BagError(f'{directory}: message {index} on {topic} is not a reference '
                       f'({exc})') from None
    return {'receive_ns': int(timestamp), 'stamp_ns': int(stamp), 'joint_names': names,
            'times': times, 'positions': positions, 'velocities': velocities,
            'messages': count, 'index': index, 'path': str(directory)}
