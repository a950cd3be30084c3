"""Managed (lifecycle) nodes that come up active on their own, as the package set's nodes do.

`ManagedNode` is an rclpy LifecycleNode (the standard services ~/change_state, ~/get_state,
~/get_available_states, ~/get_available_transitions, ~/get_transition_graph and the
~/transition_event topic). A node builds everything in its constructor, as before, and then
calls `autostart(enabled)`: with the `autostart` parameter (vsj_msgs_py.spec.AUTOSTART_SPEC)
true (the default) it configures
and activates itself, so that every command of the README keeps working; false leaves it
unconfigured for a manager to drive. Subclasses say what each transition means through
`on_managed_activate` / `on_managed_deactivate` / `on_managed_cleanup`; `managed_active`
tells whether the node is in the active state. A node that passes its `param_specs` gets them
declared as `self._params` (vsj_msgs_py.params.ParamSet) and `self._throttle` for its
per-step warnings.
"""
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.lifecycle.node import LifecycleNodeMixin

from vsj_msgs_py.params import ParamSet
from vsj_msgs_py.throttle import Throttle

WARN_PERIOD_S = 1.0         # per-step warnings: at most one per this period and kind [s]


class ManagedNode(LifecycleNode):
    """LifecycleNode with autostart and plain hooks (see the module docstring)."""

    def __init__(self, node_name, *, param_specs=None, cross_check=None, **kwargs):
        """`param_specs` (optional): the node's ParamSpecs, declared as `self._params`, with
        `cross_check(values) -> str | None` for constraints between them; an accepted
        runtime change calls `self._on_params_changed(changed)`. `self._throttle` then
        limits the node's per-step warnings (`WARN_PERIOD_S`). `param_specs` may also be a
        callable `param_specs(node) -> list`, called once the node exists, for a set that
        depends on a start-up value (vsj_msgs_py.params.start_value)."""
        super().__init__(node_name, **kwargs)
        self.managed_active = False
        try:
            if callable(param_specs):
                param_specs = param_specs(self)
            if param_specs is not None:
                self._throttle = Throttle(WARN_PERIOD_S)
                self._params = ParamSet(self, param_specs, cross_check, self._on_params_changed)
        except ValueError:
            ManagedNode.destroy_node(self)  # a refused start leaves no node in the graph
            raise

    def _LifecycleNodeMixin__change_state(self, transition_id):
        # A transition that does not exist from the current state (e.g. activate while
        # unconfigured) makes rclpy's state machine raise inside the service callback; it is
        # a bad request, refused (success false) and reported, not an executor exception.
        try:
            return LifecycleNodeMixin._LifecycleNodeMixin__change_state(self, transition_id)
        except _rclpy.RCLError as exc:
            self.get_logger().warning(
                f'lifecycle transition {transition_id} refused in state '
                f'{self._state_machine.current_state[1]}: {exc}')
            return TransitionCallbackReturn.FAILURE

    def destroy_node(self):
        # The lifecycle state machine holds the rcl node: release it first, or the node (and
        # its /rosout publisher, registered by node name) outlives destroy_node, and the
        # next node of that name in the process logs to nowhere.
        state_machine = getattr(self, '_state_machine', None)
        if state_machine is not None:
            state_machine.destroy_when_not_in_use()
        super().destroy_node()

    def autostart(self, enabled):
        if enabled:
            self.trigger_configure()
            self.trigger_activate()

    # Hooks for the subclasses (return None to succeed, or a refusal message).
    def on_managed_configure(self):
        return None

    def on_managed_activate(self):
        return None

    def on_managed_deactivate(self):
        return None

    def on_managed_cleanup(self):
        return None

    def _result(self, transition, message):
        if message is None:
            return TransitionCallbackReturn.SUCCESS
        self.get_logger().error(f'{transition} refused: {message}')
        return TransitionCallbackReturn.FAILURE

    def on_configure(self, state):
        return self._result('configure', self.on_managed_configure())

    def on_activate(self, state):
        result = self._result('activate', self.on_managed_activate())
        if result == TransitionCallbackReturn.SUCCESS:
            self.managed_active = True
            self.get_logger().info('lifecycle: active')
        return result

    def on_deactivate(self, state):
        self.managed_active = False
        result = self._result('deactivate', self.on_managed_deactivate())
        self.get_logger().info('lifecycle: inactive')
        return result

    def on_cleanup(self, state):
        self.managed_active = False
        return self._result('cleanup', self.on_managed_cleanup())

    def on_shutdown(self, state):
        self.managed_active = False
        return TransitionCallbackReturn.SUCCESS
