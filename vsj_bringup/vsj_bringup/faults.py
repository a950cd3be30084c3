"""Fault injection nodes for tests and experiments: a lossy relay and a disturbance pulse.

`LossyRelay` sits between the simulator and the controller. Remap both so that they no
longer meet on the contract topics, e.g. (in-process, rclpy `cli_args`):

    sim = VsjSimNode(context=ctx, cli_args=['--ros-args', '-r',
                     '/vsj/voltage_command:=/vsj/relay/voltage_command'])
    ppc = VsjPpcNode(context=ctx, cli_args=['--ros-args', '-r',
                     '/vsj/joint_states:=/vsj/relay/joint_states'])
    relay = LossyRelay(context=ctx, drop_probability=0.1, seed=1,
                       state_out='/vsj/relay/joint_states',
                       command_in=contract.TOPIC_VOLTAGE_COMMAND,
                       command_out='/vsj/relay/voltage_command')

States go state_in -> state_out, commands command_in -> command_out; each message is
dropped with probability `drop_probability`, decided by a seeded generator per direction
(runs with the same seed and the same message order drop the same messages). A repeated
state stamp (the lockstep simulator's republish) is never dropped, so a late joiner still
gets the waiting state.

`mode`:
  drop  a dropped message is simply not forwarded: what a lossy link does to a real-time
        loop (the simulator holds the latest command, the controller skips a state);
  hold  the real-time semantics of a loss emulated in lockstep, deterministically: a dropped
        command is replaced by the last command that got through, and a dropped state is
        answered on the controller's behalf with that held command, so the lockstep
        simulator steps with the zero-order-held voltage exactly as a real-time simulator
        would (in plain lockstep a lost command would stall the loop: the simulator
        republishes the same stamp and the controller, by contract, answers each stamp
        once). Before the first command has gone through, a dropped state is not answered
        (the controller is not active yet; the simulator's republish brings the state again).

`block_commands` / `block_states` (attributes, set at any time) drop every message of that
direction without substitution: a controller that stops answering, a sensor that goes
quiet. `override_command` (attribute, None or (u_m, u_k)) replaces every command by that
one: with (0, 0) in lockstep it applies what a real-time simulator's watchdog applies to
stale commands, at a chosen step. Counts are in `stats`.

`DisturbancePulse` publishes an external link torque on /vsj/disturbance_torque: `torque_nm`
from `start_s` for `duration_s` of state time (relative to the first state it receives),
then 0 Nm. It acts on the first state stamp at or after each edge, so in lockstep the pulse
is placed to within one control step (the simulator applies a torque from the step after it
arrives).
"""
import dataclasses
import random
import sys
import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from vsj_msgs_py import contract, qos
from vsj_msgs_py.env import spin_node
from vsj_msgs_py.params import ParamSet, ParamSpec
from vsj_msgs_py.views import command_msg, stamp_ns

RELAY_MODES = ('drop', 'hold')

RELAY_PARAM_SPECS = [
    ParamSpec('drop_probability', 0.1, 'probability of dropping each state and each command',
              lo=0.0, hi=1.0),
    ParamSpec('seed', 0, 'seed of the drop decisions', lo=0, hi=2**31 - 1, read_only=True),
    ParamSpec('mode', 'drop', 'drop: not forwarded; hold: replaced by the held command '
              '(lockstep emulation of real-time loss)', choices=RELAY_MODES, read_only=True),
    ParamSpec('state_in', contract.TOPIC_JOINT_STATES, 'states from the simulator',
              read_only=True),
    ParamSpec('state_out', '/vsj/relay/joint_states', 'states to the controller',
              read_only=True),
    ParamSpec('command_in', '/vsj/relay/voltage_command', 'commands from the controller',
              read_only=True),
    ParamSpec('command_out', contract.TOPIC_VOLTAGE_COMMAND, 'commands to the simulator',
              read_only=True),
]


LONG_GAP_S = 0.1      # [s] gaps between the controller's commands the relay keeps


class LossyRelay(Node):
    """Seeded lossy link for states and commands (see the module docstring).

    Keyword arguments named like the parameters (drop_probability, seed, mode, state_in,
    state_out, command_in, command_out) set their defaults; `--ros-args -p` overrides them.
    """

    def __init__(self, node_name='vsj_lossy_relay', drop_probability=None, seed=None,
                 mode=None, state_in=None, state_out=None, command_in=None, command_out=None,
                 **kwargs):
        super().__init__(node_name, **kwargs)
        given = {'drop_probability': drop_probability, 'seed': seed, 'mode': mode,
                 'state_in': state_in, 'state_out': state_out, 'command_in': command_in,
                 'command_out': command_out}
        specs = [dataclasses.replace(s, default=type(s.default)(given[s.name]))
                 if given[s.name] is not None else s for s in RELAY_PARAM_SPECS]
        self._params = ParamSet(self, specs)
        p = self._params
        self._hold = p['mode'] == 'hold'
        self._rng_state = random.Random(f'{p["seed"]}/states')
        self._rng_command = random.Random(f'{p["seed"]}/commands')
        self.block_commands = False
        self.block_states = False
        self.override_command = None
        # (t_start, t_end [s], (u_m, u_k) [V]): commands answering states stamped in
        # [t_start, t_end) are replaced, so a lockstep fault starts at an exact step.
        self.override_between = None
        self._held = None                  # last command forwarded (hold mode) [V]
        self._last_stamp = None
        self._last_forwarded = False
        self.stats = {'states_in': 0, 'states_forwarded': 0, 'states_dropped': 0,
                      'states_repeated': 0, 'commands_in': 0, 'commands_forwarded': 0,
                      'commands_dropped': 0, 'held_commands_sent': 0, 'blocked_states': 0,
                      'blocked_commands': 0, 'overridden_commands': 0}
        self._pub_state = self.create_publisher(JointState, p['state_out'], qos.STATE_QOS)
        self._pub_cmd = self.create_publisher(Float64MultiArray, p['command_out'],
                                              qos.COMMAND_QOS)
        self.create_subscription(JointState, p['state_in'], self._on_state, qos.STATE_QOS)
        self.create_subscription(Float64MultiArray, p['command_in'], self._on_command,
                                 qos.COMMAND_QOS)
        self._held_msg = Float64MultiArray()
        # Wall-clock gaps [s] longer than LONG_GAP_S between two commands from the controller
        # (before any drop): a stall upstream of the relay (the controller or the host), which
        # a loss of p per command repeats only with probability p^(gap / period).
        self.long_command_gaps_s = []
        self._last_command_in = None

    @property
    def drop_probability(self):
        return self._params['drop_probability']

    def _send_held(self):
        self._pub_cmd.publish(command_msg(self._held[0], self._held[1], self._held_msg))
        self.stats['held_commands_sent'] += 1

    def _on_state(self, msg):
        self.stats['states_in'] += 1
        if self.block_states:
            self.stats['blocked_states'] += 1
            return
        stamp = stamp_ns(msg)
        if stamp == self._last_stamp:          # lockstep republish: never dropped
            self.stats['states_repeated'] += 1
            self._pub_state.publish(msg)
            return
        self._last_stamp = stamp
        if self._rng_state.random() < self.drop_probability:
            self.stats['states_dropped'] += 1
            if self._hold and self._held is not None:
                self._send_held()
            return
        self.stats['states_forwarded'] += 1
        self._pub_state.publish(msg)

    def _on_command(self, msg):
        self.stats['commands_in'] += 1
        now = time.monotonic()
        if self._last_command_in is not None and now - self._last_command_in > LONG_GAP_S:
            self.long_command_gaps_s.append(now - self._last_command_in)
        self._last_command_in = now
        if self.block_commands:
            self.stats['blocked_commands'] += 1
            return
        override = self.override_command
        if self.override_between is not None and self._last_stamp is not None:
            t0, t1, u = self.override_between
            if t0 <= self._last_stamp * 1e-9 < t1:
                override = u
        if override is not None:
            self.stats['overridden_commands'] += 1
            self._pub_cmd.publish(command_msg(*override, self._held_msg))
            return
        if self._rng_command.random() < self.drop_probability:
            self.stats['commands_dropped'] += 1
            if self._hold:
                if self._held is None:
                    self._held = (0.0, 0.0)    # a real-time simulator starts at 0 V
                self._send_held()
            return
        self.stats['commands_forwarded'] += 1
        if self._hold and len(msg.data) == contract.COMMAND_DIM:
            self._held = (msg.data[0], msg.data[1])
        self._pub_cmd.publish(msg)


class DisturbancePulse(Node):
    """Publishes `torque_nm` on the link from `start_s` for `duration_s` of state time
    (relative to the first state received), then 0 Nm; see the module docstring.

    `on_stamp_s` / `off_stamp_s`: state stamps [s] at which the two edges were published.
    """

    def __init__(self, torque_nm, start_s, duration_s, node_name='vsj_disturbance_pulse',
                 state_topic=contract.TOPIC_JOINT_STATES,
                 torque_topic=contract.TOPIC_DISTURBANCE, **kwargs):
        super().__init__(node_name, **kwargs)
        self.torque_nm = float(torque_nm)
        self.start_s = float(start_s)
        self.duration_s = float(duration_s)
        self.origin_s = None
        self.on_stamp_s = self.off_stamp_s = None
        self._pub = self.create_publisher(Float64, torque_topic, qos.DISTURBANCE_QOS)
        # Deep queue: the edges depend on seeing the stamps, not only the newest one.
        self.create_subscription(JointState, state_topic, self._on_state, 10)

    @property
    def done(self):
        return self.off_stamp_s is not None

    def _on_state(self, msg):
        t = stamp_ns(msg) * 1e-9
        if self.origin_s is None:
            self.origin_s = t
        tau = t - self.origin_s
        if self.on_stamp_s is None and tau >= self.start_s:
            self._pub.publish(Float64(data=self.torque_nm))
            self.on_stamp_s = t
        elif (self.on_stamp_s is not None and self.off_stamp_s is None
              and tau >= self.start_s + self.duration_s):
            self._pub.publish(Float64(data=0.0))
            self.off_stamp_s = t


def main(args=None):
    """`python -m vsj_bringup.faults --ros-args -p drop_probability:=0.1 ...`: the relay."""
    return spin_node(LossyRelay, args, 'vsj-lossy-relay')


if __name__ == '__main__':
    sys.exit(main())
