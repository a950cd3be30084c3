"""Wire contract of the VSJ PPC package set.

`contract` is pure Python (names, orders, the stiffness map); `qos`, `views` and `env`
need rclpy and the message packages; `bag` needs rosbags.
"""
