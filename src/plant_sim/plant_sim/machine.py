"""``SimulatedSpindle``: the simulated active spindle behind a hardware-interface-like API.

Composition per control period (``step``):
    piezo (validate/clamp, hysteresis, push-pull, dead time)  ->  plant dynamics (preset: ``rig``,
    ``appendix-b``, or ``family``: a rig-like machine drawn from ``plant_seed``, ``family.py``)
    + rotating imbalance forces / runout (eq. 6.3) + optional cutting impulses
    ->  eddy-current probes (eq. 6.1, drift, noise, 0.1 um)  +  encoder (2000 counts, index)
    +  feed table (section 6.4), all on one time base: sample n is at time n * control_period_s.

Lock-step use: ``last_reading`` is sample 0 right after construction; each ``step(V_B, V_D)``
applies the voltages over one control period and returns the next sample.  How the driver holds
a set-point over the period (``SpindleConfig.hold``, ``HOLDS``): ``zoh`` (default) holds it;
``linear`` ramps from the previous set-point to the new one at the 10 kHz integration step, reaching
it at the period's end (a causal first-order hold, one period of interpolation delay, as a motion
controller interpolates buffered set-points): the hold's images above the Nyquist frequency fall
as sinc^2 instead of sinc.  Physical presets only (Appendix B's model is identified with its hold).
Push-pull: the controller's single voltage u maps to V_D = +u, V_B = -u (see ``piezo.py``).
Ground-truth fields (front bearing / cutterhead displacement, true angle) are for simulation
and tests, not for the controller.  Same config + same seed => bit-identical readings (one
numpy SeedSequence per machine, spawned per component; no global RNG).

Probe readings within the period (``step(..., probes)``): the same chain at the end of every
integration sub-step, with the period's drift; the noise of all but the last comes from a stream of
its own, so the period-end readings are bit-identical with or without them.

API:  SimulatedSpindle(config: SpindleConfig = SpindleConfig(), seed: int = 0)
      .step(voltage_b_v, voltage_d_v[, truth][, probes]) -> SpindleReading  .last_reading  .truth_substeps
      .set_rpm(rpm)  .set_added_imbalance([ImbalanceMass])  .set_cutting(bool)
      .clear_sensor_offset()  .set_feed_speed(mm_s)  .feed_table  .plant  .piezo  .sensors  .family_plant
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from planer_tools.machine_facts import CUTTERHEAD_RATIO, ENCODER_COUNTS_PER_REV, TABLE_8_7_KNIFE_COUNTS, TWO_PI

from .family import FamilyPlant, draw_family_plant
from .feed_table import FeedTable, FeedTableConfig
from .imbalance import (CuttingForce, CuttingForceConfig, ImbalanceMass, ResidualImbalance,
                        omega_rad_s, rotating_force_phasor_n)
from .piezo import PiezoActuators, PiezoConfig
from .sensors import EddyCurrentSensors, SensorConfig, SpindleEncoder
from .appendix_b_dynamics import AppendixBDynamics
from .rig_dynamics import RigDynamics
from .spindle_dynamics import PlantConfigError, RigParameters

__all__ = ["SpindleConfig", "SpindleConfigError", "SimulatedSpindle", "SpindleReading", "PRESETS",
           "PHYSICAL_PRESETS", "HOLDS", "MIN_RPM", "MAX_RPM"]

PRESETS = ("rig", "appendix-b", "family")
PHYSICAL_PRESETS = ("rig", "family")   # RigDynamics, integrated exactly at >= 10 kHz
HOLDS = ("zoh", "linear")              # the driver's set-point hold over the control period
MIN_RPM, MAX_RPM = 600.0, 6000.0  # Table 6.2 starts at 600 rpm; 6000 rpm maximum (section 6.5.3)


class SpindleConfigError(PlantConfigError):
    """Invalid ``SpindleConfig`` (or run-time setting); message names where, what and the expected value."""


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check(cond, what, value, expected, where="SpindleConfig"):
    if not cond:
        raise SpindleConfigError(where, what, value, expected)


def _check_rpm(rpm, where="SpindleConfig"):
    _check(_num(rpm) and MIN_RPM <= rpm <= MAX_RPM, "rpm", rpm,
           f"{MIN_RPM:g} <= rpm <= {MAX_RPM:g} (sections 6.2, 6.5.3)", where)


@dataclass(frozen=True)
class SpindleConfig:
    """Everything that defines a simulated spindle; validated at construction.

    ``piezo=None`` selects the preset's actuator: ``rig`` = PiezoConfig() (11 % hysteresis, 1 ms
    dead time, 1424 Hz amplifier); ``appendix-b`` = no hysteresis and no dead time, because the
    identified model already contains the actuator dynamics and lag and is linear. ``rig=None``
    selects RigParameters() (``appendix-b`` uses only its stiffness). Preset ``family`` draws both
    from ``plant_seed`` (``family.draw_family_plant``) and refuses an explicit ``rig`` or ``piezo``;
    the encoder's power-up angle is the draw's too, while ``seed`` still drives the noise.
    Knives default to the four-knife 120 mm cutterhead of Table 8.7 (run-outs 0, -12, -2, +1 um
    at 60, 560, 1060, 1560 counts).
    """

    preset: str = "rig"
    rpm: float = 3000.0
    control_period_s: float = 1e-3
    integration_step_s: float = 1e-4
    knife_count: int = 4
    knife_radii_mm: tuple = (60.0, 59.988, 59.998, 60.001)
    knife_angles_counts: tuple = TABLE_8_7_KNIFE_COUNTS
    added_imbalance: tuple = ()
    residual: ResidualImbalance | None = field(default_factory=ResidualImbalance)
    cutting: CuttingForceConfig = field(default_factory=CuttingForceConfig)
    cutting_enabled: bool = False
    rig: RigParameters | None = None
    piezo: PiezoConfig | None = None
    sensors: SensorConfig = field(default_factory=SensorConfig)
    feed: FeedTableConfig = field(default_factory=FeedTableConfig)
    cutterhead_ratio: float = CUTTERHEAD_RATIO   # Table 6.1 mean DTI / sensor ratio
    innovation_std_um: float = 0.0       # appendix-b: e of eq. 6.4 (not given in the thesis)
    plant_seed: int = 0                  # family: which machine (family.draw_family_plant)
    hold: str = "zoh"                    # the driver's set-point hold (HOLDS, module docstring)

    def __post_init__(self):
        _check(self.preset in PRESETS, "preset", self.preset, f"one of {PRESETS}")
        _check(self.hold in HOLDS, "hold", self.hold, f"one of {HOLDS}")
        _check(self.hold == "zoh" or self.preset in PHYSICAL_PRESETS, "hold", self.hold,
               f"'zoh' with preset {self.preset!r} (its identified model includes its hold; 'linear' needs "
               f"one of {PHYSICAL_PRESETS})")
        ps = self.plant_seed
        _check(isinstance(ps, (int, np.integer)) and not isinstance(ps, bool) and ps >= 0, "plant_seed", ps,
               "an integer >= 0 (draws the machine of preset 'family')")
        if self.preset == "family":
            for name in ("rig", "piezo"):
                _check(getattr(self, name) is None, name, getattr(self, name),
                       f"None with preset 'family' (plant_seed = {ps} draws the {name}; use preset 'rig' "
                       f"to give one)")
        _check_rpm(self.rpm)
        t, h = self.control_period_s, self.integration_step_s
        if self.preset == "appendix-b":
            _check(_num(t) and abs(t - 1e-3) < 1e-12, "control_period_s", t,
                   "0.001 s for preset 'appendix-b' (identified at Ts = 1 ms, Appendix B)")
        else:
            _check(_num(t) and 1e-4 - 1e-12 <= t <= 1e-3 + 1e-12, "control_period_s", t,
                   "1e-4 <= value <= 1e-3 s (10 kHz .. 1 kHz control rate)")
            _check(_num(h) and 0 < h <= 1e-4 + 1e-15, "integration_step_s", h,
                   "0 < value <= 1e-4 s (internal integration at >= 10 kHz)")
            n = round(t / h)
            _check(abs(n * h - t) < 1e-9 * max(1.0, n), "control_period_s", t,
                   f"an integer multiple of integration_step_s = {h:g} s")
        kc = self.knife_count
        _check(isinstance(kc, int) and not isinstance(kc, bool) and 1 <= kc <= 64, "knife_count", kc,
               "an integer 1..64")
        for name in ("knife_radii_mm", "knife_angles_counts", "added_imbalance"):
            v = getattr(self, name)
            _check(isinstance(v, (tuple, list)), name, v, "a tuple")
            object.__setattr__(self, name, tuple(v))
        _check(len(self.knife_radii_mm) == kc, "knife_radii_mm", self.knife_radii_mm,
               f"{kc} radii (one per knife, knife_count = {kc})")
        _check(all(_num(r) and r > 0 for r in self.knife_radii_mm), "knife_radii_mm", self.knife_radii_mm,
               "finite radii > 0 mm")
        _check(len(self.knife_angles_counts) == kc, "knife_angles_counts", self.knife_angles_counts,
               f"{kc} angles (one per knife, knife_count = {kc})")
        cpr = self.sensors.encoder_counts_per_rev if isinstance(self.sensors, SensorConfig) else ENCODER_COUNTS_PER_REV
        _check(all(_num(a) and 0 <= a < cpr for a in self.knife_angles_counts), "knife_angles_counts",
               self.knife_angles_counts, f"encoder counts in 0..{cpr - 1} (Tables 8.6/8.7)")
        _check(all(isinstance(m, ImbalanceMass) for m in self.added_imbalance), "added_imbalance",
               self.added_imbalance, "a tuple of ImbalanceMass(mass_g, radius_mm, angle_rad)")
        _check(self.residual is None or isinstance(self.residual, ResidualImbalance), "residual", self.residual,
               "a ResidualImbalance or None")
        for name, typ in (("cutting", CuttingForceConfig), ("sensors", SensorConfig), ("feed", FeedTableConfig)):
            _check(isinstance(getattr(self, name), typ), name, getattr(self, name), f"a {typ.__name__}")
        _check(self.rig is None or isinstance(self.rig, RigParameters), "rig", self.rig,
               "a RigParameters or None (preset default)")
        _check(isinstance(self.cutting_enabled, bool), "cutting_enabled", self.cutting_enabled, "a bool")
        _check(self.piezo is None or isinstance(self.piezo, PiezoConfig), "piezo", self.piezo,
               "a PiezoConfig or None (preset default)")
        step = self.integration_step_s if self.preset in PHYSICAL_PRESETS else 1e-3
        d = self.piezo_config.input_delay_s
        _check(abs(round(d / step) * step - d) < 1e-9, "piezo.input_delay_s", d,
               f"a multiple of the model step {step:g} s"
               + (" (preset 'family' rounds its dead time to 0.1 ms)" if self.preset == "family" else ""))
        _check(_num(self.cutterhead_ratio) and self.cutterhead_ratio > 0, "cutterhead_ratio", self.cutterhead_ratio,
               "a finite ratio > 0 (Table 6.1: 1.26)")
        _check(_num(self.innovation_std_um) and self.innovation_std_um >= 0, "innovation_std_um",
               self.innovation_std_um, "a finite value >= 0 um")

    @property
    def family_plant(self) -> FamilyPlant | None:
        """The machine ``plant_seed`` draws (preset ``family``), else None."""
        return draw_family_plant(self.plant_seed) if self.preset == "family" else None

    @property
    def rig_parameters(self) -> RigParameters:
        """``rig``, the preset's default RigParameters(), or the family draw's."""
        if self.preset == "family":
            return self.family_plant.rig_parameters()
        return self.rig if self.rig is not None else RigParameters()

    @property
    def piezo_config(self) -> PiezoConfig:
        """``piezo``, the preset's default actuator, or the family draw's."""
        if self.preset == "family":
            return self.family_plant.piezo_config()
        if self.piezo is not None:
            return self.piezo
        return PiezoConfig() if self.preset == "rig" else PiezoConfig(hysteresis_pct=0.0, input_delay_s=0.0)


@dataclass(frozen=True, slots=True)
class SpindleReading:
    """One sample.  Controller-visible: encoder, eddy-current probes, rpm, feed encoder.

    ``angle_rad`` is NaN until ``index_seen``.  ``eddy_a_um``/``eddy_b_um`` are in the probe frame
    (apply eq. 6.1, ``sensors.sensor_to_actuator_um``).  Fields from ``cutterhead_vertical_um`` on
    are ground truth and diagnostics, not measurements.
    """

    sample_index: int
    time_s: float
    encoder_count: int
    revolution: int
    index_seen: bool
    angle_rad: float
    eddy_a_um: float
    eddy_b_um: float
    rpm: float
    feed_position_count: int
    cutterhead_vertical_um: float
    cutterhead_horizontal_um: float
    front_bearing_vertical_um: float
    front_bearing_horizontal_um: float
    true_angle_rad: float
    feed_position_mm: float
    feed_speed_mm_s: float
    applied_voltage_b_v: float
    applied_voltage_d_v: float
    clamped_count: int
    nonfinite_count: int


class SimulatedSpindle:
    """Simulated spindle; ``step(V_B, V_D)`` advances exactly one control period."""

    def __init__(self, config: SpindleConfig | None = None, seed: int = 0):
        cfg = config if config is not None else SpindleConfig()
        _check(isinstance(cfg, SpindleConfig), "config", cfg, "a SpindleConfig", "SimulatedSpindle")
        _check(isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0, "seed", seed,
               "an integer >= 0", "SimulatedSpindle")
        self._config = cfg
        s_enc, s_sens, s_plant = np.random.SeedSequence(int(seed)).spawn(3)
        t = cfg.control_period_s
        self._t = t
        self._family = cfg.family_plant
        pc = cfg.piezo_config
        if cfg.preset in PHYSICAL_PRESETS:
            self._piezo = PiezoActuators(pc, t, cfg.integration_step_s)
            self._dyn = RigDynamics(cfg.rig_parameters, t, cfg.integration_step_s, pc.amplifier_time_constant_s,
                                    self._piezo.input_switch_substep)
        else:
            self._piezo = PiezoActuators(pc, t, t)
            self._dyn = AppendixBDynamics(t, cfg.innovation_std_um, cfg.rig_parameters.stiffness_n_per_m * 1e-6,
                                          np.random.default_rng(s_plant))
        # sub-step ground truth and probes (``step(..., truth, probes)``): the integration sub-steps
        # (rig, family); None = period ends only (appendix-b)
        n_sub = self._dyn.force_substeps if isinstance(self._dyn, RigDynamics) else 0
        self._sub_um = np.zeros((n_sub, 2)) if n_sub else None
        self._linear = cfg.hold == "linear" and n_sub > 1      # one sub-step: the ramp is the hold itself
        self._sub_frac = np.arange(1, n_sub + 1) / n_sub if n_sub else None
        self._sub_th = np.zeros(n_sub)
        self._sub_cs = np.zeros((n_sub, 2))                  # cos, sin of the sub-step angles
        self._sub_hv = np.zeros((max(n_sub - 1, 0), 2))      # true (horizontal, vertical) of the sub-samples
        self._sensors = EddyCurrentSensors(cfg.sensors, t, np.random.default_rng(s_sens))
        power_on = float(np.random.default_rng(s_enc).uniform(0.0, TWO_PI))
        if self._family is not None:
            power_on = self._family.power_up_angle_rad
        self._encoder = SpindleEncoder(cfg.sensors.encoder_counts_per_rev, power_on)
        cpr = cfg.sensors.encoder_counts_per_rev
        self._cutting = CuttingForce(cfg.cutting, [TWO_PI * c / cpr for c in cfg.knife_angles_counts],
                                     cfg.knife_radii_mm, self._dyn.force_substeps, t)
        self._cutting_on = cfg.cutting_enabled
        self._feed = FeedTable(cfg.feed)
        self._residual = cfg.residual
        self._masses = cfg.added_imbalance
        rp = cfg.residual.runout_phasor_um if cfg.residual is not None else 0j
        self._run_re, self._run_im = rp.real, rp.imag
        # kinematic run-out (horizontal, vertical) = [cos, sin] @ this (as _reading)
        self._run_hv = np.array([[-rp.imag, rp.real], [-rp.real, -rp.imag]])
        self._ratio = cfg.cutterhead_ratio
        self._k = 0
        self._revs = 0
        self._frac = power_on
        self._rpm = float(cfg.rpm)
        self.set_rpm(cfg.rpm)
        # the spindle is already running at speed: start in the imbalance's periodic steady state
        self._dyn.settle_rotating(math.cos(power_on), math.sin(power_on))
        self._last = self._reading()

    # --- configuration at run time ---
    @property
    def config(self) -> SpindleConfig:
        return self._config

    @property
    def last_reading(self) -> SpindleReading:
        return self._last

    @property
    def truth_substeps(self) -> int:
        """Rows ``step(..., truth, probes)`` fills per period: the integration sub-steps (rig, family), or 1."""
        return self._sub_um.shape[0] if self._sub_um is not None else 1

    @property
    def family_plant(self) -> FamilyPlant | None:
        """The drawn machine of preset ``family`` (``FamilyPlant``), None for the other presets."""
        return self._family

    @property
    def plant(self):
        """The dynamics object (``RigDynamics`` or ``AppendixBDynamics``)."""
        return self._dyn

    @property
    def piezo(self) -> PiezoActuators:
        return self._piezo

    @property
    def sensors(self) -> EddyCurrentSensors:
        return self._sensors

    @property
    def feed_table(self) -> FeedTable:
        return self._feed

    def set_rpm(self, rpm: float) -> None:
        """Change the spindle speed (the speed-controlled motor holds it constant, section 6.4)."""
        _check_rpm(rpm, "SimulatedSpindle.set_rpm")
        self._rpm = float(rpm)
        self._omega = omega_rad_s(rpm)
        self._dtheta = self._omega * self._t
        self._dyn.set_speed(self._omega)
        self._update_force()

    def set_added_imbalance(self, masses) -> None:
        """Replace the added imbalance masses (e.g. 21 g at 35 mm, section 8.1)."""
        masses = tuple(masses)
        _check(all(isinstance(m, ImbalanceMass) for m in masses), "added_imbalance", masses,
               "ImbalanceMass items", "SimulatedSpindle.set_added_imbalance")
        self._masses = masses
        self._update_force()

    def set_cutting(self, enabled: bool) -> None:
        """Switch the knife-engagement force impulses on/off (workpiece under the cutterhead)."""
        self._cutting_on = bool(enabled)

    def clear_sensor_offset(self) -> None:
        self._sensors.clear_offset()

    def set_feed_speed(self, speed_mm_s: float) -> None:
        self._feed.set_speed(speed_mm_s)

    def _update_force(self) -> None:
        self._dyn.set_rotating_force(rotating_force_phasor_n(self._masses, self._omega, self._residual))

    # --- the control period ---
    def step(self, voltage_b_v: float, voltage_d_v: float, truth: np.ndarray | None = None,
             probes: np.ndarray | None = None) -> SpindleReading:
        """Apply V_B, V_D [V] for one control period; return the sample at its end.

        ``truth``: a (``truth_substeps``, 2) array to receive (true angle [rad, not wrapped, from
        this period's start angle], cutterhead vertical [um]) at the end of every sub-step; the
        last row is the reading's.
        ``probes``: a (``truth_substeps``, 2) array to receive the probe readings (a, b) [um] at the
        end of every sub-step, oldest first; the last row is the reading's (eddy_a_um, eddy_b_um).
        """
        n_rows = self.truth_substeps
        for name, arr in (("truth", truth), ("probes", probes)):
            if arr is not None and (getattr(arr, "shape", None) != (n_rows, 2) or arr.dtype.kind != "f"):
                raise SpindleConfigError("SimulatedSpindle.step", name, getattr(arr, "shape", type(arr).__name__),
                                         f"a float array of shape ({n_rows}, 2) (truth_substeps rows)")
        if self._linear:
            d1 = d2 = 0.0
            drives = self._piezo.command_ramp(voltage_b_v, voltage_d_v)
        else:
            d1, d2 = self._piezo.command(voltage_b_v, voltage_d_v)
        th0 = self._frac
        dyn = self._dyn
        sub = self._sub_um if (truth is not None or probes is not None) and self._sub_um is not None else None
        kw = {} if sub is None else {"substeps_um": sub}
        if self._linear:
            kw["drives_v"] = drives
        if self._cutting_on:
            fv, fh = self._cutting.forces(th0, self._omega)
            dyn.step(d1, d2, math.cos(th0), math.sin(th0), fv, fh, **kw)
        else:
            dyn.step(d1, d2, math.cos(th0), math.sin(th0), **kw)
        frac = th0 + self._dtheta
        if frac >= TWO_PI:
            n = int(frac // TWO_PI)
            self._revs += n
            frac -= n * TWO_PI
        self._frac = frac
        self._k += 1
        self._feed.advance(self._t)
        self._last = r = self._reading()
        if sub is not None:
            th, cs = self._sub_th, self._sub_cs
            np.multiply(self._sub_frac, self._dtheta, out=th)
            th += th0                                                    # sub-step angles
            np.cos(th, out=cs[:, 0])
            np.sin(th, out=cs[:, 1])
        if truth is not None:
            if sub is None:
                truth[-1, 0], truth[-1, 1] = th0 + self._dtheta, r.cutterhead_vertical_um
            else:
                c, s = cs[:, 0], cs[:, 1]
                rr, ri = self._run_re, self._run_im
                truth[:, 0] = th
                truth[:, 1] = self._ratio * (sub[:, 0] + rr * c - ri * s)   # as _reading: kinematic run-out
        if probes is not None:
            if n_rows > 1:     # as _reading: kinematic run-out at each sub-step's angle, then the probes
                hv, m = self._sub_hv, n_rows - 1
                np.matmul(cs[:m], self._run_hv, out=hv)
                hv += sub[:m, ::-1]
                self._sensors.measure_within(hv, probes[:m])
            probes[-1, 0] = r.eddy_a_um
            probes[-1, 1] = r.eddy_b_um
        return r

    def _reading(self) -> SpindleReading:
        frac = self._frac
        dyn = self._dyn
        c, s = math.cos(frac), math.sin(frac)
        rr, ri = self._run_re, self._run_im
        v = dyn.vertical_um + rr * c - ri * s          # kinematic runout, Re(R e^{i theta})
        h = dyn.horizontal_um - (ri * c + rr * s)      # -Im(R e^{i theta})
        a, b = self._sensors.measure(h + dyn.noise_horizontal_um, v + dyn.noise_vertical_um)
        enc = self._encoder
        enc.update(self._revs, frac)
        feed, pz, ratio = self._feed, self._piezo, self._ratio
        return SpindleReading(
            self._k, self._k * self._t, enc.count, enc.revolution, enc.index_seen, enc.angle_rad, a, b,
            self._rpm, feed.position_count, ratio * v, ratio * h, v, h, frac, feed.position_mm,
            feed.speed_mm_s, pz.applied_b_v, pz.applied_d_v, pz.clamped_count, pz.nonfinite_count)
