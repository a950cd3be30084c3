"""Test environment: localhost-only discovery and an isolated ROS domain per pytest run.

Set before anything imports rclpy, so every Context created by the tests (and every node
process they spawn, which inherits the environment) stays on loopback and off the domains
other runs use.
"""
import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
if 'VSJ_TEST_DOMAIN_ID' in os.environ:
    os.environ['ROS_DOMAIN_ID'] = os.environ['VSJ_TEST_DOMAIN_ID']
else:
    # 1..101 is the safe range on Linux; spread concurrent runs by pid over 1..89 and leave
    # 90..101 to hand-started loops and benchmarks (docs/testing.md), whose real-time nodes
    # would otherwise talk to a test's nodes when the pid lands on their domain.
    os.environ['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 89)
