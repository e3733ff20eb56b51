"""lqg_controller's parameters: declared (type, range, description) and read into a ``ControllerConfig``.

The node's shell declares them all at start (``declare_parameters``); configure reads them
(``config_fields``), so a value set while unconfigured is taken at the next configure.  The controller's own
defaults (``ControllerConfig()``) are the parameters' defaults; ``control_rate_hz`` is the inverse of
``control_period_s``, ``kr`` 0 and ``lag_advance_s`` < 0 mean "from the model" (``None`` in the config), and
``knife_positions_counts`` gives the knife count (one encoder count per knife).
"""
from planer_tools.ros_params import declare

from .controller_config import ControllerConfig
from .reference import TABLE_8_7_COUNTS

__all__ = ["declare_parameters", "config_fields", "DEFAULT_REFERENCE_PUBLISHERS"]

DEFAULT_REFERENCE_PUBLISHERS = ("runout_reference", "runout_corrector")
CONFIG_PARAMETERS = ("alpha", "beta", "rho", "gamma", "feedforward", "learning", "learning_gain",
                     "slew_limit_v_per_s", "voltage_limit_v", "watchdog_periods", "rearm_after_samples",
                     "horizon_samples")


def declare_parameters(node) -> tuple:
    """Declare every parameter of the controller node (type and range checked by rclpy from now on).

    Parameters
    ----------
    node : rclpy.node.Node
        The controller node.

    Returns
    -------
    (bool, list of str)
        ``autostart`` and ``reference_publishers`` (both read-only, read once here).
    """
    autostart = declare(node, "autostart", True, "configure and activate at start (false: start "
                        "unconfigured, answering 0 V until configured and activated)", read_only=True)
    d = lambda *a, **k: declare(node, *a, **k)  # noqa: E731
    defaults = ControllerConfig()
    d("alpha", defaults.alpha, "LQR state weight, Q = alpha I (section 7.3.3)")
    d("beta", defaults.beta, "LQR input weight, R = beta I")
    d("rho", defaults.rho, "process-noise scaling, V = rho F F^T")
    d("gamma", defaults.gamma, "measurement-noise scaling, Z = gamma C C^T")
    d("feedforward", defaults.feedforward, "thesis imbalance feedforward (eq. 7.23-7.25)")
    d("learning", defaults.learning, "harmonic learning of periodic errors")
    d("learning_gain", defaults.learning_gain, "learning gain per revolution, 0..2 (live)",
      float_range=(0.0, 2.0))
    d("slew_limit_v_per_s", defaults.slew_limit_v_per_s, "actuator slew limit [V/s], 1e3..1e7 (live)",
      float_range=(1e3, 1e7))
    d("voltage_limit_v", defaults.voltage_limit_v, "voltage clamp [V], at most 150 (live)",
      float_range=(0.0, 150.0))
    d("watchdog_periods", defaults.watchdog_periods, "no sample for this many periods -> 0 V")
    d("rearm_after_samples", defaults.rearm_after_samples,
      "good consecutive samples after which a stream fault re-arms (0 = stay latched)", int_range=(0, 10_000_000))
    d("knife_positions_counts", list(TABLE_8_7_COUNTS), "encoder count at which each knife is lowest "
      "(the cutterhead's knives: the machine's parameter file shares it with every node)")
    d("control_rate_hz", 1.0 / defaults.control_period_s, "control rate [Hz], 100..20000",
      float_range=(100.0, 20000.0))
    d("horizon_samples", defaults.horizon_samples,
      "command horizon: voltages predicted ahead with each command, so a late command "
      "costs almost nothing (0 = none: the driver holds, then 0 V)", int_range=(0, 1000), read_only=True)
    d("kr", 0.0, "reference feedforward gain K_r (0 = 1 / static gain of the model)")
    d("lag_advance_s", -1.0, "reference advance [s] (negative = the model's measured lag), at most 0.02",
      float_range=(-1.0, 0.02))
    d("knowledge_base_path", "", "YAML knowledge base of gains ('' = none)")
    d("cutterhead_mass_g", 190.0, "cutterhead mass [g], the knowledge-base key", float_range=(0.0, 20000.0))
    d("rpm", 3000.0, "spindle speed [rpm] used to look up the knowledge base at start",
      float_range=(600.0, 6000.0))
    allowed = d(
        "reference_publishers", list(DEFAULT_REFERENCE_PUBLISHERS),
        "node names (or fully qualified names) whose references are taken; "
        "a reference must name its publisher and the name must be on the graph", read_only=True)
    d("watchdog_clock", "plant",
      "'plant': follow the sample publisher's 'mode' parameter (lockstep: no wall-clock "
      "watchdog, the plant waits and times out itself; anything else or unknown: 'wall'); "
      "'wall': no sample for watchdog_periods -> 0 V and fault (real time); 'none': off")
    return autostart, list(allowed)


def config_fields(param) -> dict:
    """The ``ControllerConfig`` fields from the parameters' current values.

    Parameters
    ----------
    param : callable
        ``param(name)`` -> the parameter's value.

    Returns
    -------
    dict
        Keyword arguments of ``ControllerConfig`` (validated when it is built).

    Raises
    ------
    ValueError
        ``knife_positions_counts`` without 1..64 entries.
    """
    cfg = {name: param(name) for name in CONFIG_PARAMETERS}
    cfg["control_period_s"] = 1.0 / param("control_rate_hz")
    knives = list(param("knife_positions_counts"))
    if not 1 <= len(knives) <= 64:
        raise ValueError(f"parameter knife_positions_counts = {knives}: expected 1..64 encoder counts, "
                         "one per knife")
    cfg["knife_count"] = len(knives)
    if param("kr") != 0.0:
        cfg["kr"] = param("kr")
    if param("lag_advance_s") >= 0.0:
        cfg["lag_advance_s"] = param("lag_advance_s")
    return cfg
