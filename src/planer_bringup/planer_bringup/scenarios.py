"""Scenarios of chapter 7/8 run in-process: the simulated machine and ``SpindleController`` in lock-step.

The machine is the graph's: ``plant_sim.simulator_interface.SimulatorInterface`` (a 1 kHz control period,
the rig integrated at 10 kHz, probes read at every integration sub-step) driven by ``DriverCore`` in
lock-step, the controller called directly in place of DDS (``lockstep.LockStep``).  The set-point hold is the
machine's (held, or ramped with ``hold='linear'``: ``plant_sim.machine.HOLDS``).  ``appendix-b`` is a 1 kHz
discrete model, stepped once per period.

Measurement: from the machine's ground truth at its integration sub-steps (``plant_sim.truth_log``), so the
error is taken where the knife actually is lowest, not at the nearest 1 kHz sample; ``evaluation`` (eq. 8.2
per pulse, vibration amplitudes).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from planer_tools.progress import phase
from spindle_control.controller import ControllerConfig, SpindleController
from spindle_control.disturbance import estimate_vibration
from spindle_control.identification import IdentificationResult, StateSpaceModel, SweepConfig
from spindle_control.reference import CUTTERHEAD_RATIO, RunoutReference, table_8_1_reference
from planer_tools.machine_facts import ENCODER_COUNTS_PER_REV, SENSOR_ANGLE_RAD, TABLE_8_7_KNIFE_COUNTS, TWO_PI

from .evaluation import _phasor, _plateau_errors, pulse_errors, vibration_amplitudes
from .lockstep import LockStep

__all__ = ["Harness", "identify_on_machine", "run_tracking", "run_imbalance", "run_tracking_imbalance",
           "run_chapter7", "SCENARIOS", "preset_controller_config", "appendix_b_model",
           "TABLE_7_1_REFERENCE", "IMBALANCE_735"]

SCENARIOS = ("tracking", "imbalance", "tracking-imbalance", "chapter7")
IMBALANCE_ANGLE_RAD = 1.354      # section 7.4: the only imbalance angle the thesis gives


def _plant():
    from plant_sim.imbalance import ImbalanceMass
    from plant_sim.machine import SimulatedSpindle, SpindleConfig
    return SimulatedSpindle, SpindleConfig, ImbalanceMass


def IMBALANCE_735():
    """21 g at 35 mm = 735 g mm (section 8.1, Table 8.3)."""
    return [_plant()[2](21.0, 35.0, IMBALANCE_ANGLE_RAD)]


def appendix_b_model() -> StateSpaceModel:
    from plant_sim.spindle_dynamics import APPENDIX_B_A, APPENDIX_B_B, APPENDIX_B_C, APPENDIX_B_F
    return StateSpaceModel(APPENDIX_B_A, APPENDIX_B_B, APPENDIX_B_C, APPENDIX_B_F, 1e-3, math.nan, "Appendix B")


def preset_controller_config(preset: str, thesis: bool = False, **overrides) -> ControllerConfig:
    """Default tuning per model family (what the knowledge base would hold, section 7.6).

    ``thesis=True``: the thesis' structure (LQG + optional eq. 7.25 feedforward, no learning) tuned
    for its best feedback (alpha = 1e4: the LQR gain saturates there on the identified rig model).
    Otherwise this controller: the learning does the periodic work, so the LQG is tuned soft
    (alpha = 0.01, rho = 100): less sensor noise fed into the spindle.  Appendix B: alpha = 1e3
    (a stiffer loop damps the model's own 354 Hz mode after the rectangular steps of Table 7.1).
    """
    if preset == "appendix-b":
        base = ControllerConfig(alpha=1.0e3, beta=1.0, rho=1.0e7, gamma=1.0)
    elif thesis:
        base = ControllerConfig(alpha=1.0e4, beta=1.0, rho=1.0e4, gamma=1.0)
    else:
        base = ControllerConfig()
    if thesis:
        base = replace(base, learning=False)
    return replace(base, **overrides) if overrides else base


class Harness:
    """The machine (``SimulatorInterface``) and a controller through the driver core in lock-step
    (``lockstep.LockStep``); records the machine's ground truth at its integration sub-steps."""

    def __init__(self, preset: str = "rig", rpm: float = 3000.0, seed: int = 0,
                 controller: SpindleController | None = None, knife_counts=TABLE_8_7_KNIFE_COUNTS,
                 knife_radii_mm=None, progress: bool = False, plant_overrides: dict | None = None,
                 plant_seed: int = 0, hold: str = "zoh", oversample: int | None = None):
        """``oversample``: probe readings per period in each sample (None: one per integration sub-step, as
        spindle_plant's default; 1: none, the driver that reads its probes once per period)."""
        SimulatedSpindle, SpindleConfig, _ = _plant()
        from plant_sim.simulator_interface import SimulatorInterface
        kw = dict(preset=preset, rpm=rpm, knife_count=len(knife_counts), knife_angles_counts=tuple(knife_counts),
                  knife_radii_mm=tuple(knife_radii_mm) if knife_radii_mm is not None else (60.0,) * len(knife_counts))
        if preset == "family":
            kw["plant_seed"] = plant_seed
        if hold != "zoh":
            kw["hold"] = hold
        kw.update(plant_overrides or {})
        self.machine = SimulatedSpindle(SpindleConfig(**kw), seed=seed)
        n = self.machine.truth_substeps if oversample is None else int(oversample)
        self.hardware = SimulatorInterface(self.machine, probe_oversampling=n)
        self.loop = LockStep(self.hardware)
        self.controller = controller
        self.progress = progress

    @property
    def _reading(self):
        return self.loop.reading

    def set_controller(self, controller: SpindleController | None) -> None:
        self.controller = controller

    def run(self, periods: int, record: bool = False, label: str = ""):
        """Advance ``periods`` control periods; with ``record`` returns their ground truth
        (``plant_sim.truth_log.TruthLog.records``)."""
        hw = self.hardware
        log = hw.keep_truth(periods * hw.period_s) if record else None
        on_period = None
        with phase(label, periods, enabled=self.progress and bool(label)) as bar:
            if bar.live:                       # a terminal: the bar moves every 0.5 % of the phase
                every = max(1, periods // 200)

                def on_period(k, _r):
                    if (k + 1) % every == 0:
                        bar.set(k + 1)
            self.loop.run(periods, self.controller, on_period)
            bar.set(periods)
        if record:
            hw.keep_truth(None)
            return log.records()
        return None

    def run_seconds(self, seconds: float, record: bool = False, label: str = ""):
        return self.run(int(round(seconds / 1e-3)), record, label)

    def periods_per_rev(self) -> float:
        return 60.0 / self.machine.last_reading.rpm / 1e-3


def identify_on_machine(preset: str = "rig", seed: int = 0, rpm: float = 600.0, config: ControllerConfig | None = None,
                        progress: bool = False, plant_seed: int = 0, hold: str = "zoh",
                        oversample: int | None = None, zoh_inter_sample: bool = False):
    """Section 6.5 on the simulated machine: sweep at ``rpm`` (600 = slowest; the thesis' spindle stood
    still), N4SID + PEM, order choice, and the inter-sample model from the probes read at 10 kHz (rig,
    family; ``oversample`` 1: read once per period, the model's own ZOH equivalent instead); ``hold``:
    the driver's set-point hold (``plant_sim.machine.HOLDS``), learned from the data like the rest.
    ``zoh_inter_sample``: without sub-period readings, the model's ZOH equivalent between the samples
    (``SweepConfig.zoh_inter_sample``).  Returns the IdentificationResult."""
    ctl = SpindleController(config or preset_controller_config(preset))
    h = Harness(preset, rpm, seed, ctl, oversample=oversample, progress=progress, plant_seed=plant_seed, hold=hold)
    sweep = SweepConfig(zoh_inter_sample=zoh_inter_sample)
    ctl.start_identification(sweep)
    h.run(sweep.samples + 5, label="identification")
    return ctl.finish_identification()


def _split(model):
    """(StateSpaceModel, InterSampleModel | None) from a model or an IdentificationResult."""
    if isinstance(model, IdentificationResult):
        return model.model, model.inter_sample
    return model, None


# --------------------------------------------------------------------------------- evaluation


# --------------------------------------------------------------------------------- scenarios
SETTLE_REVS = 50      # the learning's time constant is 1 / learning_gain revolutions


def _settle_and_measure(h: Harness, settle_s: float, measure_revs: int, label: str):
    """Settle for at least ``settle_s`` and ``SETTLE_REVS`` revolutions, then record ``measure_revs``."""
    h.run(int(math.ceil(max(settle_s / 1e-3, SETTLE_REVS * h.periods_per_rev()))), label=f"{label} settle")
    periods = int(math.ceil(measure_revs * h.periods_per_rev())) + 2
    return h.run(periods, record=True, label=f"{label} measure")


def run_tracking(rpm: float = 3000.0, preset: str = "rig", seed: int = 0, model: StateSpaceModel | None = None,
                 config: ControllerConfig | None = None, imbalance=None, reference: RunoutReference | None = None,
                 settle_s: float = 1.5, measure_revs: int = 20, progress: bool = False, keep_record: bool = False,
                 plant_seed: int = 0, label: str | None = None, hold: str = "zoh", oversample: int | None = None):
    """Table 8.1 pulse trains (6, 8, 5, 0 um at knives 60/560/1060/1560 counts) tracked at ``rpm``
    (``oversample``: probe readings per period, as ``Harness``)."""
    ref = reference if reference is not None else table_8_1_reference(rpm)
    cfg = config if config is not None else preset_controller_config(preset)
    if model is None:
        model = identify_on_machine(preset, seed, progress=progress, plant_seed=plant_seed, hold=hold,
                                    oversample=oversample)
    model, grey = _split(model)
    radii = tuple(60.0 + e * 1e-3 for e in ref.runout_um)
    ctl = SpindleController(cfg, model, grey)
    h = Harness(preset, rpm, seed, ctl, ref.knife_position_counts, radii, progress=progress, plant_seed=plant_seed,
                hold=hold, oversample=oversample)
    if imbalance:
        h.machine.set_added_imbalance(imbalance)
    h.run(5)
    ctl.set_reference(ref)
    rec = _settle_and_measure(h, settle_s, measure_revs, label or f"tracking {rpm:g} rpm")
    out = pulse_errors(rec, ref)
    st = ctl.status()
    out.update({"rpm": rpm, "preset": preset, "seed": seed, "model_order": model.order,
                "model_fit_pct": model.fit_pct, "harmonics": st.harmonics,
                "saturation_count": st.saturation_count, "peak_voltage_v": float(np.max(np.abs(rec["voltage_v"]))),
                "status_rms_tracking_error_um": st.rms_tracking_error_um,
                "reference": {"runout_um": list(ref.runout_um),
                              "knife_position_counts": list(ref.knife_position_counts),
                              "pulse_shape": ref.pulse_shape, "pulse_width_fraction": ref.pulse_width_fraction,
                              "rise_time_s": ref.rise_time_s, "fall_time_s": ref.fall_time_s}})
    if keep_record:
        out["_record"] = rec
        out["_reference"] = ref
    return out


def run_imbalance(rpm: float = 3000.0, preset: str = "rig", seed: int = 0, model: StateSpaceModel | None = None,
                  config: ControllerConfig | None = None, imbalance=None, settle_s: float = 1.5,
                  measure_revs: int = 20, progress: bool = False, keep_record: bool = False,
                  thesis_config: ControllerConfig | None = None, plant_seed: int = 0, hold: str = "zoh",
                  oversample: int | None = None):
    """Table 8.3: 735 g mm, zero reference: uncontrolled vs feedback only vs hybrid (thesis) vs ours
    (``oversample`` as ``run_tracking``)."""
    cfg = config if config is not None else preset_controller_config(preset)
    tcfg = thesis_config if thesis_config is not None else preset_controller_config(preset, thesis=True)
    if model is None:
        model = identify_on_machine(preset, seed, progress=progress, plant_seed=plant_seed, hold=hold,
                                    oversample=oversample)
    model, grey = _split(model)
    masses = imbalance if imbalance is not None else IMBALANCE_735()
    out = {"rpm": rpm, "preset": preset, "seed": seed, "imbalance_g_mm": sum(m.moment_g_mm for m in masses),
           "model_order": model.order, "model_fit_pct": model.fit_pct}
    # 1) uncontrolled, also the thesis' predetermination of X and theta_a (section 7.4, probes + encoder)
    h = Harness(preset, rpm, seed, None, oversample=oversample, progress=progress, plant_seed=plant_seed, hold=hold)
    h.machine.set_added_imbalance(masses)
    h.run_seconds(0.3)
    n = int(math.ceil(20 * h.periods_per_rev()))
    probe, ang = np.empty(n), np.empty(n)
    for k in range(n):
        h.run(1)
        r = h._reading
        probe[k] = math.sin(SENSOR_ANGLE_RAD) * r.eddy_a_um + math.cos(SENSOR_ANGLE_RAD) * r.eddy_b_um   # eq. 6.1
        ang[k] = (r.encoder_count + 0.5) * TWO_PI / ENCODER_COUNTS_PER_REV if r.index_seen else math.nan
    x_um, theta_a, _ = estimate_vibration(ang, probe)
    rec_unc = h.run(int(math.ceil(measure_revs * h.periods_per_rev())) + 2, record=True, label="uncontrolled")
    unc = vibration_amplitudes(rec_unc)
    out.update({"uncontrolled_amplitude_um": unc["amplitude_um"], "uncontrolled_first_harmonic_um":
                unc["first_harmonic_um"], "uncontrolled_raw_amplitude_um": unc["raw_amplitude_um"],
                "predetermined_vibration_um": x_um, "predetermined_angle_rad": theta_a})
    variants = {
        "feedback_only": replace(tcfg, learning=False, feedforward=False),      # Figure 7.16
        "hybrid_feedforward": replace(tcfg, learning=False, feedforward=True),  # Figure 7.17, eq. 7.23-7.25
        "controlled": cfg,                                                     # this controller
    }
    records = {"uncontrolled": rec_unc}
    for name, vcfg in variants.items():
        ctl = SpindleController(vcfg, model, grey)
        if vcfg.feedforward:
            ctl.set_vibration_feedforward(x_um, theta_a)
        h.set_controller(ctl)
        rec = _settle_and_measure(h, settle_s, measure_revs, f"{name} {rpm:g} rpm")
        amp = vibration_amplitudes(rec)
        records[name] = rec
        reduction = 100.0 * (1.0 - amp["amplitude_um"] / unc["amplitude_um"])
        if name == "controlled":
            st = ctl.status()
            out.update({"controlled_amplitude_um": amp["amplitude_um"], "reduction_pct": reduction,
                        "status_vibration_amplitude_um": st.vibration_amplitude_um,
                        "status_imbalance_amplitude_um": st.imbalance_amplitude_um,
                        "status_imbalance_angle_rad": st.imbalance_angle_rad})
        else:
            out.update({f"{name}_amplitude_um": amp["amplitude_um"], f"{name}_reduction_pct": reduction})
        out[f"{name}_first_harmonic_um"] = amp["first_harmonic_um"]
        out[f"{name}_raw_amplitude_um"] = amp["raw_amplitude_um"]
        out[f"{name}_saturation_count"] = ctl.status().saturation_count
        h.set_controller(None)
        h.run_seconds(0.2)                 # back to the uncontrolled steady state
    out["learning"] = cfg.learning
    out["feedforward"] = cfg.feedforward
    out["config"] = {k: getattr(cfg, k) for k in ("alpha", "beta", "rho", "gamma", "learning_gain")}
    out["thesis_structure_config"] = {k: getattr(tcfg, k) for k in ("alpha", "beta", "rho", "gamma")}
    if keep_record:
        out["_records"] = records
    return out


def run_tracking_imbalance(rpm: float = 1000.0, preset: str = "rig", seed: int = 0, model=None, config=None,
                           settle_s: float = 1.5, measure_revs: int = 20, progress: bool = False,
                           keep_record: bool = False, plant_seed: int = 0, label: str | None = None,
                           hold: str = "zoh", oversample: int | None = None):
    """Table 8.5: the Table 8.1 pulse train with the 735 g mm imbalance attached."""
    out = run_tracking(rpm, preset, seed, model, config, IMBALANCE_735(), None, settle_s, measure_revs, progress,
                       keep_record, plant_seed=plant_seed, label=label or f"tracking-imbalance {rpm:g} rpm",
                       hold=hold, oversample=oversample)
    out["imbalance_g_mm"] = 735.0
    return out


# Table 7.1: 600 rpm, radii 60 / 60.015 / 60.004 / 60.009 mm at 0/90/180/270 deg, width half the period,
# rectangular pulses (chapter 7).  The run-outs (0, 15, 4, 9 um) are halved here: 15 um at the cutterhead
# is 11.9 um at the front bearing, and the Appendix B model reaches only 0.0751 um/V x 150 V = 11.3 um, so
# the thesis' simulation cannot have respected the actuator range (it needs ~158 V; 200 V without the
# 1.26 ratio).  Halved, every pulse is inside the reach and the shape is the same.
TABLE_7_1_RUNOUTS_UM = (0.0, 15.0, 4.0, 9.0)
TABLE_7_1_REFERENCE = RunoutReference(tuple(0.5 * e for e in TABLE_7_1_RUNOUTS_UM), (0, 500, 1000, 1500), 0,
                                      "rectangular", 0.5, 0.0, 0.0)


def run_chapter7(preset: str = "appendix-b", seed: int = 0, model: StateSpaceModel | None = None,
                 config: ControllerConfig | None = None, progress: bool = False, keep_record: bool = False):
    """Section 7.5.1 findings on the identified model (Table 7.1, 600 rpm).

    * Figure 7.8 vs 7.9: the Table 7.1 reference with K_i = 0 and with integral action (thesis
      structure: no learning, no feedforward); steady-state error = mean error over the last
      40 % of each pulse top, in % of the run-out.
    * Figures 7.10/7.11: an unknown vibration of 3 um (front bearing) at the spindle frequency,
      feedback only, then with the thesis feedforward, then with our harmonic learning.
    """
    rpm = 600.0
    cfg = config if config is not None else preset_controller_config(preset)
    if model is None:
        model = appendix_b_model() if preset == "appendix-b" else identify_on_machine(preset, seed).model
    out = {"preset": preset, "rpm": rpm, "model": model.source, "seed": seed}
    ref = TABLE_7_1_REFERENCE
    records = {}
    from plant_sim.sensors import SensorConfig
    quiet = {"residual": None, "sensors": SensorConfig(drift_um_per_sqrt_s=0.0)}   # "no external disturbance"
    for name, vcfg in (("without_integral", replace(cfg, learning=False, integral_action=False)),
                       ("with_integral", replace(cfg, learning=False, integral_action=True))):
        ctl = SpindleController(vcfg, model)
        h = Harness(preset, rpm, seed, ctl, ref.knife_position_counts, progress=progress, plant_overrides=quiet)
        h.run(5)
        ctl.set_reference(ref)
        h.run_seconds(3.0)
        rec = h.run(int(math.ceil(5 * h.periods_per_rev())), record=True, label=name)
        records[name] = rec
        out[name] = _plateau_errors(rec, ref, rpm)
    # vibration: a mass chosen so that its own once-per-revolution vibration is 3 um at the front bearing
    _, _, ImbalanceMass = _plant()
    phasors = []
    for masses in ([], [ImbalanceMass(100.0, 35.0, IMBALANCE_ANGLE_RAD)]):
        h = Harness(preset, rpm, seed, None)
        h.machine.set_added_imbalance(masses)
        h.run_seconds(0.5)
        phasors.append(_phasor(h.run(int(math.ceil(10 * h.periods_per_rev())), record=True)))
    per_100_g = abs(phasors[1] - phasors[0])
    mass_g = 100.0 * 3.0 / per_100_g
    masses = [ImbalanceMass(mass_g, 35.0, IMBALANCE_ANGLE_RAD)]
    vib = run_imbalance(rpm, preset, seed, model, replace(cfg, learning=True, feedforward=False), masses,
                        settle_s=1.5, measure_revs=10, keep_record=keep_record)
    fb = vib["feedback_only_amplitude_um"] / CUTTERHEAD_RATIO
    out["vibration"] = {
        "added_imbalance_g_mm": mass_g * 35.0,
        "uncontrolled_front_bearing_um": vib["uncontrolled_amplitude_um"] / CUTTERHEAD_RATIO,
        "feedback_only_front_bearing_um": fb,
        "feedback_only_reduction_pct": vib["feedback_only_reduction_pct"],
        "feedforward_front_bearing_um": vib["hybrid_feedforward_amplitude_um"] / CUTTERHEAD_RATIO,
        "feedforward_reduction_pct": vib["hybrid_feedforward_reduction_pct"],
        "learning_front_bearing_um": vib["controlled_amplitude_um"] / CUTTERHEAD_RATIO,
        "learning_reduction_pct": vib["reduction_pct"],
        "thesis": "3 um reduced to about 1 um (66.7 %) by feedback; feedforward better (section 7.5.1)"}
    if keep_record:
        out["_records"] = records
        out["_vibration_records"] = vib.get("_records")
    return out


