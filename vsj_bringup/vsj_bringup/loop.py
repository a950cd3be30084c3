"""`vsj-loop`: the simulator and the controller composed in one process on one executor.

    vsj-loop --ppc-params config/ppc_1khz.yaml [--rt-priority 80] [--mlockall] [--cpus 1] \
        --ros-args -p mode:=realtime -p rate_hz:=1000.0 -p hold_until_command:=true

The ROS 2 composition pattern (ros2_control runs its controllers in the hardware loop's
process for the same reason): state and command never leave the process, so no second
process's scheduling sits between them. The `--ros-args` are the simulator's (parameters
given with `-p name:=value` apply to every node of the process that declares them, e.g.
`voltage_limit`; `-p vsj_sim:name:=value` targets one); `--ppc-params` is the controller's
params file (`vsj_ppc: ros__parameters:`). References, recording and analysis come from
other processes over the same topics as with two processes. `--rt-priority`, `--mlockall`
and `--cpus` apply SCHED_FIFO, locked memory and CPU affinity where the process is allowed
to, and say so when it is not.

In real time the two nodes hand state and command to each other by a call
(`--handover direct`, the default; `connect`), as a ros2_control hardware loop calls its
controllers: the command is computed and applied within the simulator's tick, with no
executor wake-up or middleware between them. The state and the command are still
published on their topics for recorders, observers and `vsj-bench`; commands published by
other nodes are not applied (the simulator's command subscription is dropped), nor does the
controller see states of another simulator. `--handover topics` keeps the topics between
them (two subscriptions, as with two processes). Lockstep always uses the topics.

The two-joint arm (docs/contract.md "N joints"): the simulator's params file sets
`joints: 2`, the controller's too, and the arm reference comes from `vsj-reference -p
profile:=arm` (or any node publishing it):

    vsj-loop --ppc-params config/ppc_arm_2dof.yaml \
        --ros-args --params-file config/arm_2dof.yaml -p joints:=2 -p mode:=lockstep

The values of `--ppc-params` reach the controller as the file types them (an integer stays
an integer, so `joints` is the controller's integer parameter; an integer literal given for
a double parameter is taken as a double by the node, as with `vsj-ppc --params-file`).
tests/test_live_arm.py runs this command in lockstep on the arm reference: both joints'
signals, no funnel violated.
"""
import sys

from vsj_msgs_py.env import node_arguments, spin_nodes
from vsj_msgs_py.spec import load_params_file


HANDOVERS = ('direct', 'topics')


def _options(parser):
    parser.add_argument('--ppc-params', default=None, metavar='FILE',
                        help='params file of the controller (vsj_ppc: ros__parameters:)')
    parser.add_argument('--handover', choices=HANDOVERS, default='direct',
                        help='real time: state and command handed between the nodes by a '
                             'call (direct, default) or over their topics')


def connect(sim, ppc):
    """The in-process hand-over: each state the simulator publishes goes to the controller
    by a call, and its command back the same way, within the simulator's tick
    (VsjSimNode.connect_controller, VsjPpcNode.connect_simulator). Both messages are still
    published for recorders and observers."""
    take_state = ppc.connect_simulator(lambda msg: take_command(msg))
    take_command = sim.connect_controller(take_state)


def main(args=None):
    """Console script `vsj-loop`."""
    from rclpy.parameter import Parameter

    from vsj_ppc_ros.ppc_node import VsjPpcNode
    from vsj_sim_ros.sim_node import VsjSimNode

    opts, argv = node_arguments('vsj-loop', args, _options)
    overrides = []
    if opts.ppc_params:
        try:
            values = load_params_file(opts.ppc_params, 'vsj_ppc')
        except (OSError, ValueError) as exc:
            print(f'vsj-loop: --ppc-params {opts.ppc_params}: {exc}', file=sys.stderr)
            return 2
        # As written: the node types each value by its declaration (an integer literal for a
        # double is coerced there; `joints` stays an integer).
        overrides = [Parameter(k, value=v) for k, v in values.items()]
    built = []

    def sim_node():
        built.append(VsjSimNode())
        return built[0]

    def ppc_node():
        ppc = VsjPpcNode(parameter_overrides=overrides)
        if opts.handover == 'direct' and not built[0].lockstep:
            connect(built[0], ppc)
            ppc.get_logger().info('in-process hand-over with the simulator (--handover direct)')
        return ppc

    return spin_nodes([sim_node, ppc_node], prog='vsj-loop', options=(opts, argv))


if __name__ == '__main__':
    sys.exit(main())
