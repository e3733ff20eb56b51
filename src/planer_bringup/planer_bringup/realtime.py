"""Quality measured in real time, across processes, optionally on a loaded machine.

``planer-machine SCENARIO --processes --realtime [--horizon H] [--load N]``: ``spindle_plant`` runs on the
wall clock (``mode:=realtime``) and ``lqg_controller`` in its own process, each started as ``ros2 run``
starts them (``graph_runner``), beside ``N`` CPU-bound processes.  A command that misses its period is
replaced by the driver: the controller's horizon prediction for that sample, else the held voltage, else
0 V; the figures show what the missed deadlines cost against the lock-step scenario, the reference.

Choices that matter
- The figures come from the plant's ground truth at its integration rate (10 kHz, rig), which the plant
  writes as an .npz when it stops (``truth_log_path``), cut into windows by ``sample_index``.  The runner
  (a third process on the cores) only counts the samples and keeps the newest index.
- Same plant set-up, windows and evaluators as the lock-step scenarios (``scenarios.run_tracking``,
  ``run_imbalance``, ``run_tracking_imbalance``): settle >= 1.5 s and ``SETTLE_REVS`` revolutions, measure
  20 revolutions; ``imbalance`` compares the controller against the uncontrolled spindle only (the thesis'
  feedback-only and feedforward variants are lock-step only).
- The uncontrolled baselines (imbalance, cutting) are the controller before identification (0 V); with a
  knowledge base (``kb_path``: gains loaded, no Identify) the controller is started after the baseline.
- ``cutting``: plant, runout_reference and lqg_controller only; the camera nodes are left out (a camera
  process rendering frames cannot keep up in real time on two cores); width SD and R_max from the plant's
  exact ground truth (``/surface/ground_truth_quality``).  As the lock-step ``cutting``: ``runout_reference``
  is given the dial gauge's readings of the static run-outs (``cutting.static_measurement``, the same seeded
  ``DialGauge()`` draw; ``static_measurement`` in the JSON), and ``compensated`` is cut with them; afterwards
  the plant's exact run-outs are entered (a ``runout_reference`` parameter change, as ``machine_graph``),
  settled and cut again: ``compensated_exact_runouts_oracle``, an oracle no measurement gives.
- The controller's watchdog is left at its default (``watchdog_clock: plant``: on for a real-time plant);
  a sweep it aborts (one stall of the stream) is retried, up to ``IDENTIFY_ATTEMPTS``, the reasons kept.
- ``stalls`` x ``stall_controller_ms``: lqg_controller SIGSTOPped that long, spread over the measure window.
"""
from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import signal
import subprocess
import sys
import tempfile
import time


from planer_tools.machine_facts import TABLE_8_7_KNIFE_COUNTS
from spindle_control.controller_config import ControllerConfig

from .graph_runner import GraphError, NodeSpec, _Graph, rt_prefix
from .realtime_evaluation import (REALTIME_SCENARIOS, _status, deadline_block, evaluate,
                                  plant_counters)
from plant_sim.truth_log import load_truth

DEFAULT_HORIZON = ControllerConfig.horizon_samples   # lqg_controller's horizon_samples default

__all__ = ["REALTIME_SCENARIOS", "cpu_load", "run_realtime", "load_truth", "save_gains"]

PRESETS = ("rig", "appendix-b")
PERIOD_S = 1e-3                   # control period of the plant's default 1 kHz
TRUTH_LOG_S = 120.0               # the plant's ground-truth ring buffer: longer than any run here [s]
LOCKSTEP_TIMEOUT_S = 2.0          # lock-step runs (``mode``): as graph_specs, a controller process may be slow
UNCONTROLLED_SETTLE_S = 0.3       # as run_imbalance: run-up before its 20-revolution predetermination
PREDETERMINATION_REVS = 20        # ... whose revolutions pass before the uncontrolled record
LOAD_MAX_S = 1800.0               # a load process exits by itself after this long, whatever happens [s]
IDENTIFY_ATTEMPTS = 3             # a real-time sweep is aborted by one stall of the stream (watchdog): retried
KB_MASS_G = 190.0                 # lqg_controller's default cutterhead_mass_g: the knowledge-base key

_BUSY = "import time\nend = time.monotonic() + {max_s!r}\nwhile time.monotonic() < end:\n    pass\n"


# ----------------------------------------------------------------------------------- CPU load
@contextlib.contextmanager
def cpu_load(n: int, max_s: float = LOAD_MAX_S):
    """``n`` CPU-bound processes (busy loops) for the duration of the block; yields their pids.

    Each exits by itself after ``max_s`` even if this process is killed; on leaving the block they are
    terminated and waited for.
    """
    if n < 0:
        raise ValueError(f"load = {n}: expected >= 0 processes")
    procs = []
    try:
        for _ in range(n):
            procs.append(subprocess.Popen([sys.executable, "-c", _BUSY.format(max_s=float(max_s))],
                                          stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL, start_new_session=True))
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


# ----------------------------------------------------------------------------------- the truth log


# ----------------------------------------------------------------------------------- the node set
def _reference(scenario: str, rpm: float):
    from spindle_control.reference import RunoutReference, table_8_1_reference
    if scenario == "imbalance":          # run_imbalance: no reference (zero run-outs)
        return RunoutReference((0.0, 0.0, 0.0, 0.0), TABLE_8_7_KNIFE_COUNTS, 0, "trapezoidal", 0.5, 0.0, 0.0)
    return table_8_1_reference(rpm)


def _controller_gains(preset: str) -> dict:
    from .scenarios import preset_controller_config
    cfg = preset_controller_config(preset)
    return {k: float(getattr(cfg, k)) for k in ("alpha", "beta", "rho", "gamma")}


def node_specs(scenario: str, rpm: float, seed: int, horizon: int, preset: str, truth_path: str,
               kb_path: str | None, mode: str = "realtime") -> tuple[list, object]:
    """(plant, [runout_reference,] lqg_controller) NodeSpecs and the reference tracked (None for cutting);
    ``mode``: the plant's clock ('lockstep': simulated time, a late answer waited for ``LOCKSTEP_TIMEOUT_S``)."""
    truth = {"mode": mode, "truth_log_path": truth_path, "truth_log_s": TRUTH_LOG_S,
             **({"lockstep_timeout_s": LOCKSTEP_TIMEOUT_S} if mode == "lockstep" else {})}
    ctl_extra = {"horizon_samples": int(horizon)}
    if kb_path:
        ctl_extra.update(knowledge_base_path=kb_path, cutterhead_mass_g=KB_MASS_G)
    if scenario == "cutting":
        from .cutting import TABLE_8_7_CUTTERHEAD, _feed_for_pitch, static_measurement
        from .graph_specs import graph_nodes
        head = TABLE_8_7_CUTTERHEAD
        keep = {"spindle_plant", "runout_reference", "lqg_controller"}
        measured = static_measurement(head, seed)["measured_runout_um"]     # the dial gauge's, not the plant's
        specs = [s for s in graph_nodes(rpm, _feed_for_pitch(rpm, head.knives), measured, seed)
                 if s.executable in keep]
        out = []
        for s in specs:
            p = {k: v for k, v in s.parameters.items() if not k.startswith("lockstep_")}
            if s.executable == "spindle_plant":
                p.update(truth)
            elif s.executable == "lqg_controller":
                p.pop("watchdog_clock", None)            # default 'plant': the wall-clock watchdog is on
                p.update(ctl_extra)
            out.append(dataclasses.replace(s, parameters=p))
        return out, None
    from .scenarios import IMBALANCE_735
    ref = _reference(scenario, rpm)
    radii = [60.0 + 1e-3 * e for e in ref.runout_um] if scenario != "imbalance" else [60.0] * 4
    plant = {"preset": preset, "rpm": float(rpm), "seed": int(seed), "knife_radii_mm": radii,
             "knife_positions_counts": list(ref.knife_position_counts), "surface_revs": 0, **truth}
    if scenario in ("imbalance", "tracking-imbalance"):
        m = IMBALANCE_735()[0]
        plant.update(imbalance_mass_g=float(m.mass_g), imbalance_radius_mm=float(m.radius_mm),
                     imbalance_angle_rad=float(m.angle_rad))
    specs = [NodeSpec("plant_sim", "spindle_plant", "plant_sim.spindle_plant_node:SpindlePlantNode", plant)]
    if scenario != "imbalance":
        specs.append(NodeSpec("spindle_control", "runout_reference",
                              "spindle_control.runout_reference_node:RunoutReferenceNode", {
                                  "runouts_um": [float(v) for v in ref.runout_um],
                                  "knife_positions_counts": list(ref.knife_position_counts),
                                  "reference_knife": int(ref.reference_knife), "pulse_shape": ref.pulse_shape,
                                  "pulse_width_fraction": float(ref.pulse_width_fraction),
                                  "rise_time_s": float(ref.rise_time_s), "fall_time_s": float(ref.fall_time_s)}))
    specs.append(NodeSpec("spindle_control", "lqg_controller", "spindle_control.lqg_controller_node:LqgControllerNode",
                          {"rpm": float(rpm), "knife_positions_counts": list(ref.knife_position_counts),
                           **_controller_gains(preset), **ctl_extra}))
    return specs, (ref if scenario != "imbalance" else None)


def _kb_identification(kb_path: str, rpm: float) -> dict:
    from spindle_control.knowledge_base import KnowledgeBase
    entry = KnowledgeBase.load(kb_path).lookup(KB_MASS_G, rpm)
    if entry is None:
        raise ValueError(f"knowledge base {kb_path} has no entry for a {KB_MASS_G:g} g cutterhead")
    return {"fit_pct": float(entry.fit_pct), "order": int(entry.model.order),
            "message": f"gains loaded from knowledge base {kb_path} (no Identify)"}


# ----------------------------------------------------------------------------------- running


def save_gains(ident, path: str, rpm: float) -> str:
    """Store an identification with the default gains where lqg_controller loads them (knowledge_base_path)."""
    from spindle_control.controller import ControllerConfig
    from spindle_control.knowledge_base import KnowledgeBase, KnowledgeBaseEntry
    cfg = ControllerConfig()
    kb = KnowledgeBase()
    kb.store(KnowledgeBaseEntry(cutterhead_mass_g=KB_MASS_G, rpm=rpm, model=ident.model, alpha=cfg.alpha,
                                beta=cfg.beta, rho=cfg.rho, gamma=cfg.gamma, kr=cfg.kr,
                                inter_sample=ident.inter_sample, model_order=ident.order,
                                fit_pct=ident.fit_pct_by_order[ident.order]))
    kb.save(path)
    return path


def _periods_per_rev(rpm: float) -> float:
    return 60.0 / rpm / PERIOD_S


def _wait_index(g: _Graph, index: int, what: str, timeout_s: float = 120.0):
    g.spin_until(lambda: g.observer.last_index >= index, what, timeout_s)


def _wait_tracking(g: _Graph, need_reference: bool, what: str):
    """Until the controller tracks and the driver applies its commands (a controller that has just joined
    the graph says it tracks before the plant has discovered it and obeys it)."""
    from planer_msgs.msg import SpindleSample
    obs = g.observer
    obeyed = (SpindleSample.APPLIED_FRESH, SpindleSample.APPLIED_PREDICTED, SpindleSample.APPLIED_HELD)

    def ok():
        st = obs.status
        return (st is not None and st.mode == st.MODE_TRACKING and st.model_revision >= 1
                and (st.reference_revision >= 1 or not need_reference) and obs.applied_source in obeyed)
    g.spin_until(ok, what, 300)


def _plant_report(g: _Graph, what: str) -> dict:
    """The plant's next /diagnostics counters (1 Hz)."""
    n = g.observer.plant_reports
    g.spin_until(lambda: g.observer.plant_reports > n, what, 30)
    return plant_counters(g.observer.plant)


def _gt_block_after(g: _Graph, x_mm: float, what: str):
    from .graph_evaluation import _blocks_after
    obs = g.observer
    g.spin_until(lambda: len(_blocks_after(obs.gt_quality, x_mm)) > 0, what, 300)
    return _blocks_after(obs.gt_quality, x_mm)[0]


def run_realtime(scenario: str, rpm: float, seed: int = 0, horizon: int = DEFAULT_HORIZON, load: int = 0,
                 progress: bool = False, preset: str = "rig", kb_path: str | None = None, settle_s: float = 1.5,
                 measure_revs: int = 20, stalls: int = 0, stall_controller_ms: float = 0.0,
                 rt_priority: int = 0, mode: str = "realtime", processes: bool = True) -> dict:
    """One scenario in real time, plant and controller in their own processes, ``load`` busy processes beside.

    The same scenario on the other graph back-ends: ``mode`` 'lockstep' (simulated time) and ``processes``
    False (every node in this process, one executor).

    ``rt_priority`` P > 0: the plant and the controller started as ``chrt -r P`` (SCHED_RR), as a machine's
    real-time loop is run; the load processes keep the default policy.

    ``horizon``: lqg_controller's ``horizon_samples`` (0 = none); ``kb_path``: None = identify in real
    time through Identify, a path = lqg_controller loads its gains from that knowledge base.  ``stalls``
    times ``stall_controller_ms`` each: the controller process stopped in the measure window (not cutting).
    """
    if scenario not in REALTIME_SCENARIOS:
        raise ValueError(f"scenario {scenario!r}: real time runs {', '.join(REALTIME_SCENARIOS)}")
    if preset not in PRESETS or (scenario == "cutting" and preset != "rig"):
        raise ValueError(f"preset {preset!r}: expected {' or '.join(PRESETS)} (cutting: rig)")
    if not (isinstance(horizon, int) and horizon >= 0):
        raise ValueError(f"horizon = {horizon!r}: expected an integer >= 0 samples")
    if not (math.isfinite(rpm) and 600.0 <= rpm <= 6000.0):
        raise ValueError(f"rpm = {rpm}: expected 600..6000")
    if not (isinstance(stalls, int) and stalls >= 0 and math.isfinite(stall_controller_ms)
            and stall_controller_ms >= 0.0 and (stalls == 0) == (stall_controller_ms == 0.0)):
        raise ValueError(f"stalls = {stalls!r} of {stall_controller_ms!r} ms: expected both > 0 or both 0")
    if stalls and scenario == "cutting":
        raise ValueError("stalls: cutting has no measure window")
    if mode not in ("realtime", "lockstep") or (scenario == "cutting" and (mode, processes) != ("realtime", True)):
        raise ValueError(f"mode {mode!r}, processes {processes!r}: expected 'realtime' or 'lockstep' (cutting: "
                         "real time, processes)")
    ident = _kb_identification(kb_path, rpm) if kb_path else None
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="planer-realtime-") as tmp:
        truth_path = os.path.join(tmp, "truth.npz")
        specs, ref = node_specs(scenario, rpm, seed, horizon, preset, truth_path, kb_path, mode)
        if rt_priority:
            rt_prefix(rt_priority)                        # refused here, before any process starts
            specs = [dataclasses.replace(s, rt_priority=rt_priority)
                     if s.executable in ("spindle_plant", "lqg_controller") else s for s in specs]
        baseline = scenario in ("imbalance", "cutting")
        deferred = [s for s in specs if s.executable == "lqg_controller"] if (baseline and kb_path) else []
        with cpu_load(load):
            g = _Graph([s for s in specs if s not in deferred], processes=processes, progress=progress,
                       light=True, log_dir=tmp)
            try:
                obs = g.observer
                g.say(f"{scenario} {rpm:g} rpm {'in real time' if mode == 'realtime' else 'lock-step'}, "
                      f"{'one process per node' if processes else 'one process'}, horizon {horizon} samples, "
                      f"{load} load processes")
                g.spin_until(lambda: obs.samples > 0, "waiting for the plant's samples", 120)
                windows, phases, run = {}, {}, {}
                if scenario == "cutting":
                    run = _run_cutting(g, rpm, seed, deferred, ident)
                    ident = run.pop("identification")
                else:
                    if scenario == "imbalance":
                        first = obs.last_index + int(math.ceil(
                            UNCONTROLLED_SETTLE_S / PERIOD_S + PREDETERMINATION_REVS * _periods_per_rev(rpm)))
                        n = int(math.ceil(measure_revs * _periods_per_rev(rpm))) + 2
                        g.say("  uncontrolled (controller not identified: 0 V)")
                        _wait_index(g, first + n, "uncontrolled window")
                        windows["uncontrolled"] = (first, n)
                        for s in deferred:
                            g.add(s)
                    if ident is None:
                        ident = _identify(g)
                    _wait_tracking(g, scenario != "imbalance", "waiting for the model and reference in use")
                    settle_first = obs.last_index
                    phases["settle_start_counters"] = _plant_report(g, "plant report at settling")
                    phases["settle_start_status"] = _status(obs.status)
                    settle = int(math.ceil(max(settle_s / PERIOD_S, _settle_revs() * _periods_per_rev(rpm))))
                    n = int(math.ceil(measure_revs * _periods_per_rev(rpm))) + 2
                    g.say("  settling and measuring")
                    if stalls:
                        _wait_index(g, settle_first + settle, "settling")
                        phases["measure_start_counters"] = _plant_report(g, "plant report at measuring")
                        stopped = _stall_controller(g, stalls, stall_controller_ms, settle_first + settle + n)
                    _wait_index(g, settle_first + settle + n, "settling and measuring")
                    windows["controlled" if scenario == "imbalance" else "measure"] = (settle_first + settle, n)
                    phases["measure_end_counters"] = _plant_report(g, "plant report after measuring")
                status = _status(obs.status)           # before the stop: the controller's counters of the run
                if processes:
                    code = g.stop("spindle_plant")
                    if code != 0:
                        raise GraphError(f"spindle_plant exited with {code} on SIGINT: "
                                         f"{g.stderr_tail('spindle_plant')}")
                else:                                  # cleaned up, the plant writes its truth log
                    for verb in ("deactivate", "cleanup"):
                        g.transition("spindle_plant", verb)
                if not os.path.exists(truth_path):
                    raise GraphError(f"spindle_plant wrote no truth log at {truth_path} (a plant without the "
                                     "truth_log_path parameter?): " + (g.stderr_tail("spindle_plant") or "no log"))
            finally:
                g.close()
        out = evaluate(scenario, truth_path, windows, ref)
    plant = out.pop("_plant_counters")
    doc = {"scenario": scenario, "rpm": float(rpm), "preset": preset, "seed": int(seed), "realtime": mode == "realtime",
           "processes": processes, "horizon_samples": int(horizon), "load_processes": int(load),
           "rt_priority": int(rt_priority),
           "nodes": [s.executable for s in specs]}
    doc.update(run)
    doc.update(out)
    doc["deadline"] = deadline_block(plant, status)
    a, b = phases.get("settle_start_counters"), phases.get("measure_end_counters")
    if a and b:
        doc["deadline_settle_and_measure"] = {k: b[k] - a[k] for k in a if k in b}
        s0 = phases["settle_start_status"]          # and the controller's, from its status
        doc["deadline_settle_and_measure"].update(
            {f"controller_{k}": status[k] - s0[k] for k in ("watchdog_trips", "rearms") if k in s0 and k in status})
    if stalls:
        a = phases["measure_start_counters"]
        doc["stalls"] = {"count": stalls, "ms": float(stall_controller_ms), "stopped_ms": stopped,
                         "measure_counters": {k: b[k] - a[k] for k in a if k in b}}
        doc["stalls"]["predicted"] = doc["stalls"]["measure_counters"].get("predicted")
    doc["controller"] = status
    doc["identification"] = ident
    if ref is not None:
        doc["reference"] = {"runout_um": list(ref.runout_um), "knife_position_counts": list(ref.knife_position_counts)}
    doc["wall_s"] = time.monotonic() - started
    return doc


def _settle_revs() -> int:
    from .scenarios import SETTLE_REVS
    return SETTLE_REVS


def _stall_controller(g: _Graph, count: int, ms: float, end_index: int) -> list:
    """SIGSTOP lqg_controller for ``ms``, SIGCONT, ``count`` times evenly spread before sample ``end_index``.

    Returns each stop's wall length [ms].
    """
    child, start = g.child("lqg_controller"), g.observer.last_index
    step = (end_index - start) / count
    if step * PERIOD_S * 1e3 < 2.0 * ms:
        raise GraphError(f"stalls: {end_index - start} periods left of the measure window cannot hold {count} "
                         f"stalls of {ms:g} ms (a longer measure_revs)")
    stopped = []
    for i in range(count):
        _wait_index(g, int(start + (i + 0.5) * step), f"stall {i + 1} of {count}")
        t0 = time.monotonic()
        child.send_signal(signal.SIGSTOP)
        try:
            time.sleep(ms / 1e3)
        finally:
            child.send_signal(signal.SIGCONT)
        stopped.append(round((time.monotonic() - t0) * 1e3, 2))
    return stopped


def _identify(g: _Graph) -> dict:
    """Identify through the action, up to IDENTIFY_ATTEMPTS times; the aborted attempts' reasons are kept."""
    failures = []
    while True:
        g.say("  identifying in real time (Identify)" + (f", attempt {len(failures) + 1}" if failures else ""))
        try:
            return dict(g.identify(), attempts=len(failures) + 1, failed_attempts=failures)
        except GraphError as err:
            if not str(err).startswith("identification failed") or len(failures) + 1 >= IDENTIFY_ATTEMPTS:
                raise GraphError(f"{err} (attempt {len(failures) + 1} of {IDENTIFY_ATTEMPTS}"
                                 + (f"; earlier: {'; '.join(failures)})" if failures else ")")) from None
            failures.append(str(err))
            obs = g.observer            # a controller in fault refuses Identify: wait for its re-arm
            g.spin_until(lambda: obs.status is not None and obs.status.mode != obs.status.MODE_FAULT,
                         "waiting for the controller to re-arm before identifying again", 60)


def _run_cutting(g: _Graph, rpm: float, seed: int, deferred: list, ident) -> dict:
    """Uncompensated (controller not identified: 0 V), compensated (dial-gauge run-outs) and the oracle (the
    plant's exact run-outs entered afterwards) ground-truth blocks, as machine_graph.run_graph_cutting."""
    from .cutting import EXACT_NOTE, ORACLE, TABLE_8_7_CUTTERHEAD, TABLE_8_8, _feed_for_pitch, static_measurement
    from .graph_evaluation import truth_summary
    from .machine_graph import _enter_exact_runouts, _settle_distance_mm, _wait_reference_active
    head = TABLE_8_7_CUTTERHEAD
    feed = _feed_for_pitch(rpm, head.knives)
    static = static_measurement(head, seed)        # what node_specs gave runout_reference
    obs = g.observer
    g.spin_until(lambda: obs.feed is not None and abs(obs.feed.speed_mm_s - feed) < 1e-6 * feed + 1e-9,
                 "feed table reaching speed", 120)
    g.say("  uncompensated (controller not identified: 0 V)")
    unc = _gt_block_after(g, obs.table_mm + 0.3 * feed, "uncompensated: cutting")
    for s in deferred:
        g.add(s)
    if ident is None:
        ident = _identify(g)
    _wait_tracking(g, True, "compensated: waiting for the reference to switch in")
    g.say("  compensated (dial-gauge run-outs): settling")
    comp = _gt_block_after(g, obs.table_mm + _settle_distance_mm(rpm, feed), "compensated: cutting")
    exact_rev = _enter_exact_runouts(g, head)          # no gauge gives them: the oracle
    _wait_reference_active(g, lambda r: r == exact_rev, "exact run-outs (oracle): waiting for the switch")
    g.say("  compensated (exact run-outs, oracle): settling")
    oracle = _gt_block_after(g, obs.table_mm + _settle_distance_mm(rpm, feed), "exact run-outs (oracle): cutting")
    return {"feed_mm_s": feed, "pitch_mm": feed / (head.knives * rpm / 60.0), "knives": head.knives,
            "true_runout_um": list(head.runout_um), "static_measurement": static,
            "reference_um": list(static["measured_runout_um"]),
            "camera": "left out in real time (ground truth only)",
            "uncompensated": truth_summary(unc, head.knives), "compensated": truth_summary(comp, head.knives),
            ORACLE: dict(truth_summary(oracle, head.knives), reference_um=list(head.runout_um),
                         reference_revision=exact_rev,
                         note=f"{EXACT_NOTE}; the gap to 'compensated' is what the secondary loop can still gain"),
            "thesis": {"table": "8.8", **TABLE_8_8.get(int(round(rpm)), {})}, "identification": ident}
