"""The public pytest helper, used as a user would: their own reference node against our loop."""
import numpy as np
import pytest
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from vsj_msgs_py import contract, qos
from vsj_msgs_py.views import trajectory_msg


class MyReference(Node):
    """A user's node: a slow sine on the link, constant stiffness motor angle."""

    def __init__(self, **kwargs):
        super().__init__('my_reference', **kwargs)
        self.pub = self.create_publisher(JointTrajectory, contract.TOPIC_REFERENCE,
                                         qos.REFERENCE_QOS)
        t = np.arange(0.0, 2.0, 0.01)
        self.msg = trajectory_msg(t, 1.0 + 0.05 * np.sin(2 * t), np.full_like(t, 2.2),
                                  0.1 * np.cos(2 * t), np.zeros_like(t))
        self.create_timer(0.01, self.send_once)
        self.sent = False

    def send_once(self):
        if not self.sent and self.pub.get_subscription_count():
            self.pub.publish(self.msg)
            self.sent = True


def test_my_reference_keeps_the_funnels(vsj_loop):
    # The paper's gains at 10 kHz with the default 24 V supply.
    with vsj_loop(sim={'rate_hz': 10000.0}, ppc={}, reference=None) as loop:
        loop.add_node(MyReference(context=loop.context))
        run = loop.run(seconds=0.5)
    s = run.signals
    print(f'\nmy reference: max |e/rho| q {np.abs(s["ratio_q"]).max():.4f}, theta_k '
          f'{np.abs(s["ratio_theta_k"]).max():.4f}, max |u| {np.abs(run.u).max(axis=0)} V')
    assert s['violations_total'][-1] == 0
    assert np.abs(s['ratio_q']).max() < 1.0 and np.abs(s['ratio_theta_k']).max() < 1.0
    assert np.abs(run.u).max() <= 24.0
    # theta_k starts 2.2 - 2.15 = 0.05 rad off the user's setpoint: half of rho_thk(0) = 0.1.
    assert s['ratio_theta_k'][0] == pytest.approx(-0.5, abs=1e-9)
    # The recorded reference is the user's sine (cubic Hermite of the 10 ms samples).
    np.testing.assert_allclose(run.reference[:, 0], 1.0 + 0.05 * np.sin(2 * s['t']), atol=1e-7)
    assert run.x.shape == (5001, 6) and run.u.shape == (5000, 2)


def test_a_domain_with_another_process_node_is_seen_busy_and_skipped():
    """free_domain_id refuses a domain on which another participant has a node: the probe's
    own Context sees this test's node (another participant) on the run's domain."""
    import os

    import rclpy

    from vsj_msgs_py.env import free_domain_id, nodes_on_domain

    domain = int(os.environ['ROS_DOMAIN_ID'])
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node('someone_elses_node', context=context)
        found = nodes_on_domain(domain, 2.0)
        assert ('/', 'someone_elses_node') in found
        chosen, busy = free_domain_id(domain, domain, wait_s=2.0)   # the only candidate
        assert chosen == domain and ('/', 'someone_elses_node') in busy[domain]
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
