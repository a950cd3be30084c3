"""Managed nodes: vsj-ppc and vsj-sim come up active on their own (autostart) and follow
lifecycle_msgs/srv/ChangeState from another node and from another process."""
import subprocess

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.node import Node
from rclpy.parameter import Parameter

from rosutil import ros_executor, spin_future, spin_until
from vsj_bringup.harness import closed_loop
from vsj_bringup.procs import bin_path, stop
from vsj_msgs_py.env import close_executor, make_executor
from vsj_ppc_ros.ppc_node import VsjPpcNode
from vsj_sim_ros.sim_node import VsjSimNode


class Manager(Node):
    """Calls the standard lifecycle services of a node, as a lifecycle manager does."""

    def __init__(self, context):
        super().__init__('test_lifecycle_manager', context=context)
        self._lc_clients = {}

    def _client(self, node, kind, srv):
        key = (node, kind)
        if key not in self._lc_clients:
            self._lc_clients[key] = self.create_client(srv, f'/{node}/{kind}')
        return self._lc_clients[key]

    def call(self, executor, node, kind, srv, request):
        cli = self._client(node, kind, srv)
        assert spin_until(executor, cli.service_is_ready, 10.0), f'{node}/{kind}'
        # A service is 'ready' once the request reader matched; the reply path may match a
        # little later across processes (the first reply can be lost): ask again.
        for _ in range(5):
            fut = cli.call_async(request)
            if spin_future(executor, fut, 2.0):
                return fut.result()
            cli.remove_pending_request(fut)
        raise AssertionError(f'{node}/{kind}: no reply')

    def change(self, executor, node, transition_id):
        return self.call(executor, node, 'change_state', ChangeState, ChangeState.Request(
            transition=Transition(id=transition_id))).success

    def state(self, executor, node):
        return self.call(executor, node, 'get_state', GetState,
                         GetState.Request()).current_state.label


def test_autostart_false_waits_unconfigured_and_autostart_true_is_active():
    with ros_executor() as (executor, context):
        idle = VsjPpcNode(node_name='ppc_idle', context=context,
                          parameter_overrides=[Parameter('autostart', value=False)])
        sim = VsjSimNode(node_name='sim_auto', context=context,
                         parameter_overrides=[Parameter('mode', value='lockstep')])
        manager = Manager(context)
        for n in (idle, sim, manager):
            executor.add_node(n)
        assert manager.state(executor, 'ppc_idle') == 'unconfigured' and not idle.managed_active
        assert manager.state(executor, 'sim_auto') == 'active' and sim.managed_active
        assert manager.change(executor, 'ppc_idle', Transition.TRANSITION_CONFIGURE)
        assert manager.state(executor, 'ppc_idle') == 'inactive'
        assert manager.change(executor, 'ppc_idle', Transition.TRANSITION_ACTIVATE)
        assert manager.state(executor, 'ppc_idle') == 'active' and idle.managed_active


def test_deactivate_gives_zero_volts_then_activate_re_arms_and_sim_holds_while_inactive():
    with closed_loop(sim={'rate_hz': 10000.0}, ppc={}) as loop:
        executor = loop.executor
        manager = Manager(loop.context)
        loop.add_node(manager)
        run = loop.run(seconds=0.05)
        assert run.u[-1, 0] != 0.0
        assert manager.change(executor, 'vsj_ppc', Transition.TRANSITION_DEACTIVATE)
        assert manager.state(executor, 'vsj_ppc') == 'inactive'
        n0 = len(loop.run(seconds=0.002).u)             # commands already in flight
        new = loop.run(seconds=0.01).u[n0:]
        assert len(new) >= 90 and (new == 0.0).all()      # 0 V at every state while inactive
        assert manager.change(executor, 'vsj_ppc', Transition.TRANSITION_ACTIVATE)
        n0 = len(loop.run(seconds=0.002).u)
        new = loop.run(seconds=0.01).u[n0:]
        assert loop.ppc.controller.active and loop.ppc.stats['activations'] == 2
        assert (new[:, 0] != 0.0).all()                   # re-armed from the current state
        # The simulator inactive: commands are not applied, the joint is held (lockstep).
        assert manager.change(executor, 'vsj_sim', Transition.TRANSITION_DEACTIVATE)
        k = loop.sim.step_index
        loop.spin_until(lambda: loop.sim.stats['commands_while_inactive'] > 0, 2.0)
        assert loop.sim.step_index == k
        assert manager.change(executor, 'vsj_sim', Transition.TRANSITION_ACTIVATE)


def test_change_state_from_another_process(tmp_path):
    log = open(tmp_path / 'ppc.log', 'w')
    proc = subprocess.Popen([bin_path('vsj-ppc')], stdout=log, stderr=subprocess.STDOUT)
    context = rclpy.Context()
    executor = None
    try:
        rclpy.init(context=context)
        executor = make_executor('single', context)
        manager = Manager(context)
        executor.add_node(manager)
        assert manager.state(executor, 'vsj_ppc') == 'active'
        assert manager.change(executor, 'vsj_ppc', Transition.TRANSITION_DEACTIVATE)
        assert manager.state(executor, 'vsj_ppc') == 'inactive'
        assert manager.change(executor, 'vsj_ppc', Transition.TRANSITION_CLEANUP)
        assert manager.state(executor, 'vsj_ppc') == 'unconfigured'
        assert not manager.change(executor, 'vsj_ppc', Transition.TRANSITION_ACTIVATE)
    finally:
        stop([proc])
        if executor is not None:
            close_executor(executor, context)
        rclpy.try_shutdown(context=context)
    text = (tmp_path / 'ppc.log').read_text()
    assert 'lifecycle: inactive' in text and 'transition 3 refused in state unconfigured' in text
