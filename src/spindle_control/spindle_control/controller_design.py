"""``ControllerDesign``: the controller core's parts and what is done to them between samples.

``SpindleController`` (controller.py) is this plus the sample path and its modes.  Here: the parts (stream
supervisor, reference schedule, sweep recorder, control law, output limiter), the plant model and its LQG
design (section 7.3: ``set_model``, ``set_gains``), the speed-dependent design (learning harmonics,
inter-sample kernel: ``prepare_speed``), run-time changes of ``LIVE_PARAMETERS`` (validated and prepared off
the loop, installed between samples), the vibration feedforward (eq. 7.23-7.25) and the run-out reference
(queued, switched at a revolution boundary, placed within the reach).  Nothing here runs per sample; the one
mode change made here is IDLE -> TRACKING when gains are first installed.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from .control_law import ControlLaw
from .controller_config import LIVE_PARAMETERS, ControllerConfig, ControllerConfigError, finite_number
from .controller_io import Mode
from .inter_sample import InterSampleModel
from .live_change import LiveChange
from .lqg import LqgDesignError, LqgGains, design_lqg
from .output_limit import OutputLimiter
from .plant_model import StateSpaceModel
from .reference import ReachPlacement, RunoutReference
from .reference_schedule import ReferenceSchedule
from .supervision import StreamSupervisor
from .sweep_recorder import SweepRecorder

__all__ = ["ControllerDesign", "PreparedModel"]


@dataclass(frozen=True)
class PreparedModel:
    """A model's design made off the loop (``ControllerDesign.prepare_model``)."""

    model: StateSpaceModel
    inter_sample: InterSampleModel | None
    law: ControlLaw
    config: ControllerConfig
    rpm: float


class ControllerDesign:
    """The parts of one controller and their design (module docstring); ``SpindleController`` runs them.

    Parameters
    ----------
    config : ControllerConfig or None
        Tuning and safety parameters (None: the defaults).

    Raises
    ------
    ControllerConfigError
        ``config`` is not a ``ControllerConfig``.
    """

    def __init__(self, config: ControllerConfig | None = None):
        cfg = config if config is not None else ControllerConfig()
        if not isinstance(cfg, ControllerConfig):
            raise ControllerConfigError("config", cfg, "a ControllerConfig")
        self._ts = cfg.control_period_s
        self.stream = StreamSupervisor(cfg)
        self.schedule = ReferenceSchedule(cfg)
        self.sweep = SweepRecorder(self._ts)
        self.law = ControlLaw(cfg)
        self.limiter = OutputLimiter(cfg)
        self.config = cfg
        self.model: StateSpaceModel | None = None
        self.inter_sample: InterSampleModel | None = None
        self.model_revision = 0
        self.gain_revision = 0
        self._mode = Mode.IDLE
        self._rpm = 0.0

    @property
    def config(self) -> ControllerConfig:
        return self._config

    @config.setter
    def config(self, cfg: ControllerConfig) -> None:
        self._config = cfg
        self.stream.config = self.schedule.config = self.law.config = cfg

    @property
    def mode(self) -> Mode:
        return self._mode

    @property
    def gains(self) -> LqgGains | None:
        return self.law.gains

    @property
    def lag_s(self) -> float:
        return self.law.lag_s

    # ------------------------------------------------------------------ design
    def set_model(self, model: StateSpaceModel, inter_sample: InterSampleModel | None = None,
                  **gain_overrides) -> None:
        """Install a plant model (identification or knowledge base) and re-design.

        ``inter_sample``: optional grey-box model of the response between samples (identification).
        """
        self._check_model(model)
        cfg = replace(self.config, **gain_overrides) if gain_overrides else self.config
        gains = self._design(model, cfg)       # raises before anything changes
        self.config = cfg
        self.model = model
        self.inter_sample = inter_sample if isinstance(inter_sample, InterSampleModel) else None
        self.model_revision += 1
        self._install(gains)

    def prepare_model(self, model: StateSpaceModel, inter_sample: InterSampleModel | None = None,
                      rpm: float | None = None) -> PreparedModel:
        """The design ``set_model`` does (LQG gains, a law with them and the speed design at ``rpm``), done
        on a new law without touching the running one: may run in another thread while samples are answered.

        Parameters
        ----------
        model : StateSpaceModel
            The identified model.
        inter_sample : InterSampleModel or None
            Its grey-box response between the samples, if any.
        rpm : float or None
            The speed to design for (None: the controller's current one).

        Returns
        -------
        PreparedModel
            For ``install_prepared`` (cheap: the reference target is rebuilt there).
        """
        self._check_model(model)
        cfg, rpm_f = self.config, float(self._rpm if rpm is None else rpm)
        grey = inter_sample if isinstance(inter_sample, InterSampleModel) else None
        gains = self._design(model, cfg)
        law = ControlLaw(cfg)
        law.install(gains, grey)
        if rpm_f > 0:
            law.set_speed(rpm_f)
        return PreparedModel(model, grey, law, cfg, rpm_f)

    def install_prepared(self, prep: PreparedModel) -> None:
        """Install a ``prepare_model`` design (call between samples); re-designed here as ``set_model`` does
        if the configuration changed since it was prepared."""
        if prep.config is not self.config:
            self.set_model(prep.model, prep.inter_sample)
            return
        old, law = self.law, prep.law
        law._ff_manual = old._ff_manual           # the predetermined vibration (eq. 7.23) stays
        self.law, self.model, self.inter_sample, self._rpm = law, prep.model, prep.inter_sample, prep.rpm
        self.model_revision += 1
        self.gain_revision += 1
        if law.speed is not None:
            self._rebuild_target()
        law.rebuild_ff()
        if self._mode is Mode.IDLE:
            self._mode = Mode.TRACKING

    def _check_model(self, model) -> None:
        if not isinstance(model, StateSpaceModel):
            raise LqgDesignError(f"set_model: expected a StateSpaceModel, got {type(model).__name__}")
        if abs(model.sample_period_s - self._ts) > 1e-12:
            raise LqgDesignError(f"model sampled at {model.sample_period_s} s, controller runs at {self._ts} s")

    def set_gains(self, **overrides) -> None:
        """Re-design with new tuning (alpha, beta, rho, gamma, kr, ...) on the current model."""
        if self.model is None:
            raise LqgDesignError("set_gains: no plant model yet (identify first)")
        cfg = replace(self.config, **overrides)
        gains = self._design(self.model, cfg)
        self.config = cfg
        self._install(gains)

    @staticmethod
    def _design(model: StateSpaceModel, cfg: ControllerConfig) -> LqgGains:
        return design_lqg(model, cfg.alpha, cfg.beta, cfg.rho, cfg.gamma, cfg.kr, cfg.integral_action,
                          cfg.current_estimator)

    def _install(self, gains: LqgGains) -> None:
        self.gain_revision += 1
        self.law.install(gains, self.inter_sample)
        if self._rpm > 0:
            self._speed_update(self._rpm)
        self.law.rebuild_ff()
        if self._mode is Mode.IDLE:
            self._mode = Mode.TRACKING

    def _speed_update(self, rpm: float) -> None:
        self.law.set_speed(rpm)
        self._rebuild_target()
        self.law.rebuild_ff()

    def _rebuild_target(self) -> None:
        self.law.set_target(self.schedule.rebuild(self.law.speed, self.law.harmonics, self.reach_um()))

    def prepare_speed(self, rpm: float) -> None:
        """Precompute the speed-dependent design (learning harmonics, stability check, inter-sample
        kernel; a few to ~50 ms) before the samples arrive, so that the first sample is cheap.
        Otherwise it happens in the first ``update`` and whenever the speed moves by more than
        ``rpm_tolerance_pct``."""
        if not (finite_number(rpm) and rpm > 0):
            raise ValueError(f"prepare_speed: rpm = {rpm!r}: expected a finite speed > 0")
        self._rpm = float(rpm)
        if self.gains is not None:
            self._speed_update(self._rpm)

    def prepare_live_change(self, **changes) -> LiveChange:
        """Validate a run-time change of ``LIVE_PARAMETERS`` without touching the running loop.

        Raises ``ControllerConfigError`` (field, value, expected) for an unknown name or a value out of
        range; the expensive part of a learning_gain change (the learning step's stability check,
        section 7.4) is done here, so ``apply_live_change`` is cheap.
        """
        cfg = self.check_live_change(**changes)
        speed = self.law.learning_design(cfg) if "learning_gain" in changes else None
        return LiveChange(dict(changes), cfg, speed, self.gain_revision)

    def check_live_change(self, **changes) -> ControllerConfig:
        """Validation only (cheap): the config the change would give, or ``ControllerConfigError``."""
        for name, value in changes.items():
            if name not in LIVE_PARAMETERS:
                raise ControllerConfigError(name, value, f"one of {LIVE_PARAMETERS} at run time "
                                                         "(the others are read at start: restart the controller)")
        return replace(self.config, **changes)            # __post_init__ validates

    def apply_live_change(self, change: LiveChange) -> None:
        """Install a prepared change (call between samples; takes effect at the next sample)."""
        if not isinstance(change, LiveChange):
            raise ControllerConfigError("change", change, "a LiveChange from prepare_live_change")
        self.config = replace(self.config, **change.changes)
        self.limiter.configure(self.config)
        law = self.law
        if "learning_gain" in change.changes and law.speed is not None:
            sp = change.speed
            if sp is None or sp.rpm != law.speed.rpm or change.gain_revision != self.gain_revision \
                    or law.learning is None:
                self._speed_update(self._rpm)            # speed or gains moved meanwhile: full re-design
            else:
                law.use_learning_design(sp)

    def set_vibration_feedforward(self, amplitude_um: float, angle_rad: float) -> None:
        """Predetermined vibration X [um, front bearing] and imbalance angle theta_a (eq. 7.23)."""
        if not (finite_number(amplitude_um) and amplitude_um >= 0 and finite_number(angle_rad)):
            raise ValueError(f"set_vibration_feedforward: amplitude {amplitude_um!r} um / angle {angle_rad!r} rad "
                             "must be finite, amplitude >= 0")
        self.law.set_feedforward(amplitude_um, angle_rad)

    def use_online_imbalance_for_feedforward(self) -> tuple:
        """Take X, theta_a from the online imbalance estimate (uncontrolled-equivalent vibration)."""
        x, a = self.imbalance_estimate()
        self.set_vibration_feedforward(x, a)
        return x, a

    # ------------------------------------------------------------------ reference
    def set_reference(self, reference: RunoutReference) -> None:
        """Validate and queue a run-out reference; it is switched in at the next revolution boundary.

        Raises ``ReferenceError`` (a ValueError) with ``.reason``; the last good reference stays.
        """
        self.schedule.submit(reference, self._rpm if self._rpm > 0 else None, self.reach_um())

    def refuse_reference(self, reason: str) -> None:
        """Count a reference refused before it reached ``set_reference`` (wrong publisher, unknown
        shape): it shows in ``status().rejected_references`` / ``fault_reason`` like any other."""
        self.schedule.refuse(reason)

    def clear_reference(self) -> None:
        """Zero reference (vibration control only) from the next revolution boundary."""
        self.schedule.clear()

    @property
    def reference(self) -> RunoutReference | None:
        """The reference in use (None before the index or without one)."""
        return self.schedule.reference

    @property
    def pending_reference(self) -> RunoutReference | None:
        """The reference waiting for the next revolution boundary."""
        return self.schedule.pending

    @property
    def placement(self) -> ReachPlacement | None:
        """Where the reference in use was placed within the reach (offset, clipping), None without one."""
        return self.schedule.placement

    def reach_um(self) -> float | None:
        """Front-bearing reach [um]: reach_fraction x voltage limit x the identified static gain; None
        before a model is known (a reference is then checked for everything but its reach)."""
        if self.model is None:
            return None
        return self.config.reach_fraction * self.limiter.limit_v * abs(self.model.dc_gain_um_per_v())

    def _forget_reference(self) -> None:
        """The absolute angle is no longer trusted: no run-out tracking until the index is re-acquired."""
        if self.schedule.forget():
            self._rebuild_target()
