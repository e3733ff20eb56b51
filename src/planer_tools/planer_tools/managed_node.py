"""The lifecycle callbacks the managed nodes share (spindle_plant, lqg_controller, dps_camera).

A node mixes ``ManagedCallbacks`` in before ``rclpy.lifecycle.LifecycleNode`` and provides three hooks:
``_configure()`` (read the parameters, build the core; raises ValueError on a bad value),
``_release_configuration()`` (back to unconfigured) and ``_arm()`` (what activate does beyond arming);
``_disarm(why)`` may be extended (call ``super()._disarm(why)``); the constructor ends with
``_autostart()``.  Deactivate, shutdown and error disarm;
cleanup, shutdown and error release the configuration.  A configure refusal while ``self._starting``
(``autostart`` in the constructor) is kept in ``self._configure_error`` and not logged, so that the
constructor can raise it as one line and exit 2; later it is logged and the transition fails.
"""
from __future__ import annotations

from rclpy.lifecycle import State, TransitionCallbackReturn

SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


class ManagedCallbacks:
    _armed = False
    _starting = False
    _configure_error = None

    def _autostart(self, error_type=ValueError) -> None:
        """With ``autostart``: configure and activate now; a refused configure destroys the node and raises
        its ValueError (or ``error_type`` naming the node), so the node's main prints one line, exit 2."""
        self._configure_error = None
        self._starting = self.autostart          # a configure refusal is raised here, not logged
        if self.autostart:
            if self.trigger_configure() is not SUCCESS:
                error = self._configure_error or error_type(f"{self.get_name()}: configure failed")
                self.destroy_node()
                raise error
            self.trigger_activate()
        self._starting = False

    def _arm(self) -> None:
        """Activate's own work (the node's override), before the node is armed."""

    def _disarm(self, why: str) -> None:
        self._armed = False

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        self._configure_error = None
        try:
            self._configure()
        except ValueError as exc:       # a bad parameter value (with autostart: one line and exit 2)
            self._configure_error = exc
            self._release_configuration()
            if not self._starting:
                self.get_logger().error(f"configure refused: {' '.join(str(exc).split())}")
            return FAILURE
        return SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        self._arm()
        self._armed = True
        return SUCCESS

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self._disarm("inactive (lifecycle deactivate)")
        return SUCCESS

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        self._release_configuration()
        return SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self._disarm("shut down (lifecycle)")
        self._release_configuration()
        return SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        self._disarm("in error (lifecycle)")
        self._release_configuration()
        return SUCCESS
