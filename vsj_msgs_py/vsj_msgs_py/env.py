"""Process environment defaults: localhost-only discovery unless the user chose otherwise."""
import os


def use_localhost_discovery():
    """Default ROS_AUTOMATIC_DISCOVERY_RANGE to LOCALHOST (call before rclpy.init)."""
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
