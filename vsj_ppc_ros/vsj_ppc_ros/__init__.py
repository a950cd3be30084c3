"""Prescribed performance controller: the ROS-free law (`law`) and the ROS 2 node."""
