"""rosbag2 support through the pure-Python `rosbags` library, pinned to ROS 2 Jazzy."""
from rosbags.typesys import Stores, get_typestore

STORE = Stores.ROS2_JAZZY
BAG_VERSION = 9          # rosbag2 metadata version written by Jazzy

_TYPESTORE = None


def typestore():
    """The rosbags typestore for Jazzy (created once)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(STORE)
    return _TYPESTORE
