"""Test environment: localhost-only discovery and an isolated ROS domain per pytest run.

Set before any test creates a Context, so every Context created by the tests (and every node
process they spawn, which inherits the environment) stays on loopback and off the domains
other runs use. The domain is drawn at random from 1..89 and probed for other processes'
nodes first (`vsj_msgs_py.env.free_domain_id`): two runs on one host with the same pid (two
identical containers) would otherwise share a domain and see each other's states. 90..101 are
left to loops and benchmarks started by hand (docs/testing.md). `VSJ_TEST_DOMAIN_ID`
overrides. At the end the run looks again and reports any node it did not start.
"""
import os

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

from vsj_msgs_py.env import free_domain_id, nodes_on_domain  # noqa: E402

if 'VSJ_TEST_DOMAIN_ID' in os.environ:
    os.environ['ROS_DOMAIN_ID'] = os.environ['VSJ_TEST_DOMAIN_ID']
    _BUSY = {}
else:
    _domain, _BUSY = free_domain_id(1, 89)
    os.environ['ROS_DOMAIN_ID'] = str(_domain)


def pytest_report_header(config):
    line = f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}'
    if 'VSJ_TEST_DOMAIN_ID' in os.environ:
        return line + ' (VSJ_TEST_DOMAIN_ID)'
    busy = '; '.join(f'{d}: {len(n)} nodes' for d, n in _BUSY.items())
    return line + ' (random, probed free' + (f'; busy, skipped: {busy}' if busy else '') + ')'


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    # Every node a passing test started is gone by now: what the domain still has is another
    # run's (which shared the domain) or one a test leaked (a failure before its cleanup).
    others = nodes_on_domain(int(os.environ['ROS_DOMAIN_ID']), 1.0)
    if others:
        terminalreporter.section('ROS domain shared')
        terminalreporter.write_line(
            f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]} still has nodes at the end: '
            f'{", ".join(ns.rstrip("/") + "/" + n for ns, n in others)}: another run on this '
            'domain (results that count states or stamps may have seen its messages), or '
            'nodes a failed test left behind.')
