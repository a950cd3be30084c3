"""pytest plugin (entry point `pytest11: vsj_loop`): test your nodes against our closed loop.

Loaded automatically once vsj_bringup is installed. It keeps discovery on loopback
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set) and, unless ROS_DOMAIN_ID is set, puts
the run on its own domain (1..100, drawn at random and probed for other processes' nodes:
`vsj_msgs_py.env.free_domain_id`) so parallel runs, even in identical containers, do not see
each other.

Fixture `vsj_loop`: the `vsj_bringup.harness.closed_loop` context manager factory.

    def test_my_reference_keeps_the_funnels(vsj_loop):
        with vsj_loop(sim={'rate_hz': 10000.0, 'voltage_limit': 1000.0},
                      ppc={'voltage_limit': 1000.0}, reference=None) as loop:
            loop.add_node(MyReferenceNode(context=loop.context))
            run = loop.run(seconds=2.0)
        assert run.signals['violations_total'][-1] == 0
        assert abs(run.signals['ratio_q']).max() < 1.0
"""
import os

import pytest


def pytest_configure(config):
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    if 'ROS_DOMAIN_ID' not in os.environ:
        from vsj_msgs_py.env import free_domain_id
        os.environ['ROS_DOMAIN_ID'] = str(free_domain_id(1, 100)[0])


@pytest.fixture
def vsj_loop():
    """Factory of in-process closed loops: `with vsj_loop(sim=..., ppc=..., reference=...)`."""
    from vsj_bringup.harness import closed_loop
    return closed_loop
