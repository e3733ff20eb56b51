"""``planer-machine``: run a chapter 7/8 scenario on the simulated machine, in-process and lock-step.

    planer-machine SCENARIO [--rpm N] [--preset rig|appendix-b|family] [--seed N] [--json] [--png FILE]
                            [--hold zoh|linear] [--plant-seed N | --plant-seeds SEEDS [--jobs N]]
                            [--all-speeds] [--kb FILE] [--cutterhead-mass-g G] [--quiet] [--graph | --processes]
                            [--realtime [--horizon H] [--load N] [--rt-priority P]]

Scenarios: tracking (Table 8.1/8.2), imbalance (Table 8.3), tracking-imbalance (Table 8.5),
chapter7 (section 7.5.1 on the Appendix B model); cutting scenarios (``cutting`` module):
cutting (Table 8.7 cutterhead, Table 8.8, 2 mm pitch; --rpm 1000 or 4000, default 1000),
cutting-imbalance (section 8.4: 4060 g mm at knife 4, 1500 rpm, 200 mm/s), two-knife (Table 8.6,
--rpm 1200 or 2400, default 2400) and secondary-loop (section 7.6: the reference corrected from
the camera's measurement, pass by pass).  ``--graph`` runs cutting / cutting-imbalance / secondary-loop
through the ROS graph (every node, this process), ``--processes`` the same graph one process per node
(``machine_graph``); cutting-imbalance there gives each cut's diagnosis (defect_classifier on the camera's
profile) beside the cutterhead's true vibration (the plant's ground truth).  ``--processes --realtime``
runs tracking, imbalance, tracking-imbalance or cutting with the plant on the wall clock (``realtime``),
optionally beside ``--load N`` busy processes.
``--preset family`` draws a spindle from the plant family (``plant_sim.family``; tracking, imbalance,
tracking-imbalance): ``--plant-seed N`` runs one, ``--plant-seeds 1-20`` runs each and summarises
(``family_runs``).  Tracking results give the thesis-structure LQG (no learning, no feedforward) beside
this controller, whose harmonic learning is the project's addition to the thesis.
The controller first identifies the plant
(section 6.5 sweep, N4SID + PEM) unless ``--kb`` holds a model for this cutterhead; with ``--kb``
a new identification is stored there.  Progress goes to stderr (``planer_tools.progress``): on a terminal
one line per phase, updated in place; otherwise one summary line per phase; none with ``--quiet``.
Bad flags: one line on stderr, exit 2.  A failure while running: one line on stderr, exit 1.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

from planer_tools import thesis_reference
from planer_tools.cli import png_path_problem, python_only_stdout, quiet_on_closed_pipe
from plant_sim.machine import HOLDS

from spindle_control.controller_config import ControllerConfig
from spindle_control.knowledge_base import KnowledgeBaseError

__all__ = ["main"]

THESIS = {  # the comparison column of the JSON, rpm -> figure
    "tracking": thesis_reference.column("table_8_2_tracking_error_pct", "avg"),                # average error %
    "imbalance": thesis_reference.column("table_8_3_vibration", "reduction_pct"),              # reduction %
    "tracking-imbalance": thesis_reference.column("table_8_5_tracking_with_imbalance", "efficiency"),  # %
}
DEFAULT_RPM = {"tracking": 3000.0, "imbalance": 3000.0, "tracking-imbalance": 1000.0, "chapter7": 600.0,
               "cutting": 1000.0, "cutting-imbalance": 1500.0, "two-knife": 2400.0, "secondary-loop": 1000.0}
SPEEDS = {"tracking": (2000.0, 3000.0, 4000.0, 5000.0), "imbalance": (1000.0, 2000.0, 3000.0, 4000.0),
          "tracking-imbalance": (1000.0, 2000.0, 3000.0, 4000.0), "chapter7": (600.0,),
          "cutting": (1000.0, 4000.0), "cutting-imbalance": (1500.0,), "two-knife": (1200.0, 2400.0),
          "secondary-loop": (1000.0,)}
SCENARIO_CHOICES = ("tracking", "imbalance", "tracking-imbalance", "chapter7", "cutting", "cutting-imbalance",
                    "two-knife", "secondary-loop")
SCENARIO_HELP = """scenarios (default speed in brackets; --all-speeds runs the thesis' speeds):
  tracking            Table 8.1 run-out pulses, no added imbalance: tracking error at pulse midpoints (Table 8.2) [3000]
  imbalance           735 g mm added imbalance, zero reference: vibration reduction (Table 8.3) [3000]
  tracking-imbalance  both at once: efficiency (Table 8.5) [1000]
  chapter7            the Appendix B model at 600 rpm: integral action and vibration rejection (section 7.5)
  cutting             Table 8.7 cutterhead cut uncompensated and compensated, ground truth and camera (Table 8.8) [1000]
  cutting-imbalance   cutting with an added imbalance [1500]
  two-knife           Table 8.6: two knives, 70 um TIR, 1200 or 2400 rpm [2400]
  secondary-loop      vision-corrected run-outs, pass by pass (section 7.6) [1000]
"""
CUTTING = ("cutting", "cutting-imbalance", "two-knife", "secondary-loop")
GRAPH_SCENARIOS = ("cutting", "cutting-imbalance", "secondary-loop")
HOLD_SCENARIOS = ("tracking", "imbalance", "tracking-imbalance")
REALTIME_SCENARIOS = ("tracking", "imbalance", "tracking-imbalance", "cutting")   # realtime.REALTIME_SCENARIOS
FAMILY_SCENARIOS = ("tracking", "imbalance", "tracking-imbalance")                # family_runs.BARS
DEFAULT_HORIZON_SAMPLES = ControllerConfig.horizon_samples     # lqg_controller's horizon_samples default


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, exit 2 (no usage block, no traceback)
        raise _UsageError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="planer-machine", description="Run a thesis scenario on the simulated planing machine.",
                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=SCENARIO_HELP)
    p.add_argument("scenario", choices=SCENARIO_CHOICES, help="see the list below")
    p.add_argument("--rpm", type=float, default=None, help="spindle speed [rpm], 600..6000")
    p.add_argument("--preset", choices=("rig", "appendix-b", "family"), default=None,
                   help="plant preset (default rig; chapter7 defaults to appendix-b); family: a spindle drawn "
                        "from the plant family (plant_sim.family) by --plant-seed or --plant-seeds")
    fam = p.add_mutually_exclusive_group()
    fam.add_argument("--plant-seed", type=int, default=None, metavar="N",
                     help="with --preset family: the family plant to run (an integer >= 0)")
    fam.add_argument("--plant-seeds", default=None, metavar="SEEDS",
                     help="with --preset family: run every plant of SEEDS ('1-20', '1,4,7-9') and summarise "
                          "(worst, median) beside the thesis-structure LQG")
    p.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="with --plant-seeds: plants run in N worker processes (default 1)")
    p.add_argument("--seed", type=int, default=0, help="simulation seed (deterministic; default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--png", default=None, metavar="FILE",
                   help="plot reference, position and voltage vs angle (cutting scenarios: the surface before/"
                        "after compensation; secondary-loop: residual run-out per pass)")
    p.add_argument("--all-speeds", action="store_true",
                   help="run the thesis' speeds for this scenario (preset family: 2000, 3000, 4000, 5000 rpm)")
    p.add_argument("--kb", default=None, metavar="FILE",
                   help="knowledge-base YAML (section 7.6): reuse/store the model")
    p.add_argument("--cutterhead-mass-g", type=float, default=293.0, help="knowledge-base key (default 293 g)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--static-missing", action="store_true",
                   help="secondary-loop with --graph/--processes: no static run-out measurement (the loop "
                        "starts from 0 um)")
    p.add_argument("--feed-mm-s", type=float, default=None, metavar="V",
                   help="secondary-loop with --graph/--processes: the feed [mm/s] (default: a 2 mm pitch); the pitch "
                        "follows, above about 1 m/s the camera is config/camera_fast.yaml (128 rows, strobe)")
    p.add_argument("--light-distance-mm", type=float, default=None, metavar="D",
                   help="secondary-loop with --graph/--processes: the camera's lights are point lights D mm from the "
                        "field centre (LEDs, cos fall-off) instead of collimated (vision_ps.near_light)")
    p.add_argument("--flats", action="store_true",
                   help="with --light-distance-mm: flats of a white target taken with the simulated camera first and "
                        "given to dps_pipeline (flat1/flat2); without, dps_pipeline warns on /diagnostics")
    p.add_argument("--hold", choices=HOLDS, default="zoh",
                   help="tracking, imbalance, tracking-imbalance in-process: the driver's set-point hold over a period "
                        "(zoh: held, as hardware without interpolation; linear: ramped to the new set-point, one "
                        "period late, as a motion controller interpolates; default zoh)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--graph", action="store_true",
                      help="cutting / cutting-imbalance / secondary-loop through the ROS graph, every node in this "
                           "process")
    mode.add_argument("--processes", action="store_true",
                      help="cutting / cutting-imbalance / secondary-loop through the ROS graph, one process per node "
                           "(as ros2 run)")
    p.add_argument("--heads", default=None, metavar="A,B",
                   help="cutting with --processes/--graph: several heads on one domain, each its plant, reference and "
                        "controller under /A, /B, ... (identified, then tracking; planer_bringup.heads)")
    p.add_argument("--realtime", action="store_true",
                   help="with --processes: tracking, imbalance, tracking-imbalance or cutting with the plant on the "
                        "wall clock (mode realtime) and the controller in its own process; figures from the plant's "
                        "ground truth, plus the deadline counters (fresh/predicted/held/zero periods, watchdog trips)")
    p.add_argument("--horizon", type=int, default=None, metavar="H",
                   help=f"with --realtime: the controller's command horizon [samples] the driver applies when a "
                        f"command is late (0 = none: hold, then 0 V; default {DEFAULT_HORIZON_SAMPLES})")
    p.add_argument("--load", type=int, default=None, metavar="N",
                   help="with --realtime: N CPU-bound busy processes beside the graph for the run (default 0)")
    p.add_argument("--rt-priority", type=int, default=None, metavar="P",
                   help="with --realtime: start the plant and the controller as `chrt -r P` (SCHED_RR, 1..99) as "
                        "a machine runs its real-time loop; the load keeps the default policy (default: none)")
    return p


def _clean(obj):
    """JSON-safe copy without the private record fields; NaN -> null."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if hasattr(obj, "item"):
        return _clean(obj.item())
    return obj


def _identification(args, progress):
    from . import scenarios
    from spindle_control.knowledge_base import KnowledgeBase, KnowledgeBaseEntry
    if args.scenario == "chapter7" and args.preset == "appendix-b":
        return scenarios.appendix_b_model(), {"source": "Appendix B matrices (as the thesis' simulation)"}
    kb = None
    if args.kb:
        kb = KnowledgeBase.load(args.kb)
        entry = kb.lookup(args.cutterhead_mass_g, 600.0)
        if entry is not None and entry.note == f"preset={args.preset}":
            from spindle_control.identification import IdentificationResult
            res = IdentificationResult(entry.model, entry.model.order, {}, {}, 0,
                                       [f"loaded from {args.kb}"], {}, entry.inter_sample)
            return res, {"source": f"knowledge base {args.kb}", "order": entry.model.order,
                         "fit_pct": entry.fit_pct}
    res = scenarios.identify_on_machine(args.preset, args.seed, progress=progress, plant_seed=_plant_seed(args),
                                        hold=args.hold)
    info = {"source": "sweep identification (section 6.5)", **res.to_dict()}
    if kb is not None:
        cfg = scenarios.preset_controller_config(args.preset)
        kb.store(KnowledgeBaseEntry(args.cutterhead_mass_g, 600.0, res.model, cfg.alpha, cfg.beta, cfg.rho,
                                    cfg.gamma, cfg.kr, res.inter_sample, res.order, res.model.fit_pct,
                                    note=f"preset={args.preset}"))
        kb.save(args.kb)
    return res, info


def _plant_seed(args) -> int:
    return args.plant_seed if args.plant_seed is not None else 0


def _thesis_structure(args, rpm, model, progress) -> dict:
    """The same tracking run with the thesis' structure: its LQG alone (no learning, no feedforward)."""
    from dataclasses import replace
    from . import scenarios
    cfg = replace(scenarios.preset_controller_config(args.preset, thesis=True), learning=False, feedforward=False)
    run = scenarios.run_tracking if args.scenario == "tracking" else scenarios.run_tracking_imbalance
    out = run(rpm, args.preset, args.seed, model, cfg, progress=progress, plant_seed=_plant_seed(args),
              label=f"{args.scenario} {rpm:g} rpm, thesis-structure LQG", hold=args.hold)
    return {"controller": "thesis-structure LQG (no learning, no feedforward)",
            "average_error_pct": out["average_error_pct"], "efficiency_pct": out["efficiency_pct"],
            "pulses": [{"knife": p["knife"], "reference_um": p["reference_um"], "error_pct": p["error_pct"]}
                       for p in out["pulses"]],
            "config": {k: getattr(cfg, k) for k in ("alpha", "beta", "rho", "gamma")}}


def _run_one(args, rpm, model, progress, keep):
    from . import scenarios
    ps = _plant_seed(args)
    if args.realtime:
        from .realtime import run_realtime
        horizon = DEFAULT_HORIZON_SAMPLES if args.horizon is None else args.horizon
        return run_realtime(args.scenario, rpm, args.seed, horizon, args.load or 0, progress, args.preset, args.kb,
                            rt_priority=args.rt_priority or 0)
    if args.graph or args.processes:
        from . import machine_graph
        run = {"cutting": machine_graph.run_graph_cutting,
               "cutting-imbalance": machine_graph.run_graph_cutting_imbalance,
               "secondary-loop": machine_graph.run_graph_secondary_loop}[args.scenario]
        extra = {"static_missing": True} if args.static_missing else {}
        if args.feed_mm_s is not None:
            extra["feed_mm_s"] = args.feed_mm_s
        if args.light_distance_mm is not None:
            extra.update(light_distance_mm=args.light_distance_mm, flats=args.flats)
        out = run(rpm, args.seed, processes=args.processes, progress=progress, **extra)
        out["identification"] = out.pop("identify")
        return out
    if args.scenario == "tracking":
        out = scenarios.run_tracking(rpm, args.preset, args.seed, model, progress=progress, keep_record=keep,
                                     plant_seed=ps, hold=args.hold)
        thesis = THESIS["tracking"].get(int(rpm))
        out["thesis"] = {"table": "8.2", "average_error_pct": thesis}
        out["thesis_structure"] = _thesis_structure(args, rpm, model, progress)
    elif args.scenario == "imbalance":
        out = scenarios.run_imbalance(rpm, args.preset, args.seed, model, progress=progress, keep_record=keep,
                                      plant_seed=ps, hold=args.hold)
        out["thesis"] = {"table": "8.3", "reduction_pct": THESIS["imbalance"].get(int(rpm))}
    elif args.scenario == "tracking-imbalance":
        out = scenarios.run_tracking_imbalance(rpm, args.preset, args.seed, model, progress=progress,
                                               keep_record=keep, plant_seed=ps, hold=args.hold)
        out["thesis"] = {"table": "8.5", "efficiency_pct": THESIS["tracking-imbalance"].get(int(rpm))}
        out["thesis_structure"] = _thesis_structure(args, rpm, model, progress)
    elif args.scenario in CUTTING:
        from . import cutting
        run = {"cutting": cutting.run_cutting, "cutting-imbalance": cutting.run_cutting_imbalance,
               "two-knife": cutting.run_two_knife, "secondary-loop": cutting.run_secondary_loop}[args.scenario]
        out = run(rpm, args.preset, args.seed, model, progress=progress)
    else:
        out = scenarios.run_chapter7(args.preset, args.seed, model, progress=progress, keep_record=keep)
    return out


def _cut_summary(out) -> str:
    def one(name):
        o = out[name]
        m = o["measured"]
        vib = ""
        if "true_vibration_um" in o:
            d = o.get("diagnosis")
            said = (f"{d['class']}, {d['oscillations_per_rev']:.2f}/rev, {d['amplitude_um']:.2f} um, confidence "
                    f"{d['confidence']:.2f}" if isinstance(d, dict) else "none")
            vib = f", true vibration {o['true_vibration_um']:.3f} um, diagnosis {said}"
        return (f"{name} SD {o['width_sd_mm']:.4f} mm (camera {m['width_sd_mm']:.4f}), Rmax {o['rmax_um']:.2f} um "
                f"(camera {m['rmax_um']:.2f}), knives {o['visible_knives']} (camera {m['visible_knives']})" + vib)
    return "; ".join(one(k) for k in ("uncompensated", "compensated"))


def _realtime_summary(args, out) -> str:
    s = args.scenario
    if s in ("tracking", "tracking-imbalance"):
        figure = f"average error {out['average_error_pct']:.2f} %, efficiency {out['efficiency_pct']:.2f} %"
    elif s == "imbalance":
        figure = (f"uncontrolled {out['uncontrolled_amplitude_um']:.3f} um, controlled "
                  f"{out['controlled_amplitude_um']:.3f} um ({out['reduction_pct']:.1f} %)")
    else:
        figure = (f"width SD uncompensated {out['uncompensated']['width_sd_mm']:.4f} mm, compensated "
                  f"{out['compensated']['width_sd_mm']:.4f} mm")
    d = out["deadline"]
    parts = ", ".join(f"{k} {d[k]}" for k in ("fresh", "predicted", "held", "zero", "late", "skipped") if k in d)
    return (f"{s} {out['rpm']:g} rpm real time ({out['preset']}, horizon {out['horizon_samples']}, load "
            f"{out['load_processes']}): {figure}; {d.get('samples', 0)} samples ({parts}), watchdog trips "
            f"{d['watchdog_trips']} (driver {d['driver_watchdog_trips']}, controller "
            f"{d['controller_watchdog_trips']}), re-arms {d['rearms']}")


def _preset_label(out) -> str:
    ps = out.get("plant_seed")
    return f"{out['preset']} plant {ps}" if out.get("preset") == "family" and ps is not None else out["preset"]


def _summary(args, out) -> str:
    s = args.scenario
    if args.realtime:
        return _realtime_summary(args, out)
    if s == "secondary-loop":
        steps = ", ".join(f"pass {p['pass']}: {p['residual_runout_um']:.3f} um / {p['width_sd_mm']:.4f} mm"
                          for p in out["passes"])
        return (f"secondary-loop {out['rpm']:g} rpm: residual run-out / width SD (eq. 8.2) {steps}; "
                f"{'converged' if out['converged'] else 'not converged'}; exact run-outs "
                f"{out['exact_reference']['width_sd_mm']:.4f} mm")
    if s == "two-knife":
        def marks(o):
            w = ", ".join(f"knife {k} {v:.2f} mm" for k, v in o["mean_width_mm_per_knife"].items())
            return (f"{w}, narrowest {o['min_width_mm']:.2f} mm, "
                    f"two-knife finish {'yes' if o['two_knife_finish'] else 'no'}")
        c = out["compensated"]
        return (f"two-knife {out['rpm']:g} rpm, {out['feed_mm_s']:.1f} mm/s: " + _cut_summary(out)
                + f"; reference offset {out['reference_offset_um']:.1f} um, "
                f"residual TIR {out['residual_tir_um']:.1f} um "
                f"(ground truth {c['true_residual_tir_um']:.1f} um, uncompensated "
                f"{out['uncompensated']['true_residual_tir_um']:.1f} um), "
                f"saturations {c['controller']['saturation_count']}"
                f"; marks uncompensated {marks(out['uncompensated'])} "
                f"(camera {marks(out['uncompensated']['measured'])})"
                f"; compensated {marks(c)} (camera {marks(c['measured'])})")
    if s in CUTTING:
        return f"{s} {out['rpm']:g} rpm, {out['feed_mm_s']:.1f} mm/s: " + _cut_summary(out)
    if s in ("tracking", "tracking-imbalance"):
        pulses = ", ".join(f"knife {p['knife']} {p['reference_um']:g} um: {p['error_pct']:.2f} %"
                           for p in out["pulses"])
        ts = out.get("thesis_structure")
        beside = (f"; thesis-structure LQG (no learning, no feedforward) {ts['average_error_pct']:.2f} %"
                  if ts else "")
        return (f"{s} {out['rpm']:g} rpm ({_preset_label(out)}): average error {out['average_error_pct']:.2f} %, "
                f"efficiency {out['efficiency_pct']:.2f} % [{pulses}]; absolute (with probe drift) "
                f"{out['average_error_absolute_pct']:.2f} %" + beside)
    if s == "imbalance":
        return (f"imbalance {out['rpm']:g} rpm ({_preset_label(out)}): uncontrolled "
                f"{out['uncontrolled_amplitude_um']:.3f} um, thesis-structure LQG (feedback only) "
                f"{out['feedback_only_amplitude_um']:.3f} um "
                f"({out['feedback_only_reduction_pct']:.1f} %), "
                f"thesis feedforward {out['hybrid_feedforward_amplitude_um']:.3f} um "
                f"({out['hybrid_feedforward_reduction_pct']:.1f} %), this controller (LQG + harmonic learning) "
                f"{out['controlled_amplitude_um']:.3f} um "
                f"({out['reduction_pct']:.1f} %)")
    v = out["vibration"]
    return (f"chapter7 ({out['preset']}): steady-state error without K_i "
            f"{out['without_integral']['steady_state_error_pct']:.2f} %, with K_i "
            f"{out['with_integral']['steady_state_error_pct']:.2f} %; 3 um vibration -> feedback "
            f"{v['feedback_only_front_bearing_um']:.2f} um, + feedforward {v['feedforward_front_bearing_um']:.2f} um, "
            f"learning {v['learning_front_bearing_um']:.3f} um")


def _plot_cutting(args, out, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if args.scenario == "secondary-loop":
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
        k = [p["pass"] for p in out["passes"]]
        ax1.plot(k, [p["residual_runout_um"] for p in out["passes"]], "bo-", label="max |true run-out - reference|")
        ax1.axhline(1.0, color="r", ls="--", lw=0.8, label="bar 1 um")
        ax1.axhline(0.5, color="g", ls=":", lw=0.8, label="goal 0.5 um")
        ax1.set_yscale("log")
        ax1.set_ylabel("residual run-out [um]")
        ax1.set_title(f"secondary loop, {out['rpm']:g} rpm: static run-outs measured with +-{out['static_error_um']:g}"
                      f" um error")
        ax2.plot(k, [p["width_sd_mm"] for p in out["passes"]], "ko-", label="width SD, ground truth (eq. 8.2)")
        ax2.plot(k, [p["measured_width_sd_mm"] for p in out["passes"]], "cs--", label="width SD, camera")
        ax2.axhline(out["exact_reference"]["width_sd_mm"], color="m", ls="--", lw=0.8,
                    label="exact run-outs (ground truth)")
        ax2.set_yscale("log")
        ax2.set_ylabel("width SD [mm]")
        ax2.set_xlabel("pass")
        for ax in (ax1, ax2):
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
    else:
        fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharey=True)
        for ax, name in zip(axes, ("uncompensated", "compensated")):
            o = out[name]
            xt, ht = o["_profile"]
            xm, hm = o["measured"]["_profile"]
            ax.plot(xt - xt[0], ht, "k-", lw=1, label="ground truth (ECAT over the simulated machine)")
            if len(xm):
                ax.plot(xm - xt[0], hm, "c--", lw=1, label="camera (dynamic photometric stereo)")
            ax.set_title(f"{name}: width SD {o['width_sd_mm']:.3f} mm (camera {o['measured']['width_sd_mm']:.3f}), "
                         f"Rmax {o['rmax_um']:.1f} um, knives {o['visible_knives']}", fontsize=10)
            ax.set_ylabel("height [um]")
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        axes[1].set_xlabel(f"workpiece x over {out['sample_revolutions']} revolutions [mm]")
        fig.suptitle(f"{args.scenario}, {out['rpm']:g} rpm, {out['feed_mm_s']:.1f} mm/s "
                     f"({out['pitch_mm']:g} mm pitch)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def tracking_title(scenario: str, out: dict) -> str:
    """The tracking figure's title: the JSON's average_error_pct (Table 8.2's criterion, at the pulse
    midpoints from the reference knife's level) and average_error_absolute_pct, which the curves show."""
    return (f"{scenario}, {out['rpm']:g} rpm, {out['preset']}: average error {out['average_error_pct']:.2f} % "
            "(Table 8.2: pulse midpoints, from the reference knife's level)\n"
            f"absolute error {out['average_error_absolute_pct']:.2f} % (from the reference's zero, as drawn: "
            "includes the probe drift)")


def _plot(args, out, path):
    if args.scenario in CUTTING:
        return _plot_cutting(args, out, path)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from spindle_control.reference import CUTTERHEAD_RATIO, ReferenceProfile

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(13, 7), sharex=True)

    def last_revs(rec, n=2):
        rv = rec["revolution"]
        sel = rv >= rv[-1] - n
        sel &= rv < rv[-1]
        return sel

    def unwrap_deg(rec, sel):
        rv = rec["revolution"][sel]
        return np.degrees(rec["angle_rad"][sel] + 2 * np.pi * (rv - rv[0]))

    s = args.scenario
    if s in ("tracking", "tracking-imbalance"):
        rec, ref = out["_record"], out["_reference"]
        sel = last_revs(rec)
        x = unwrap_deg(rec, sel)
        prof = ReferenceProfile(ref, out["rpm"])
        ax1.plot(x, prof.evaluate_um(rec["angle_rad"][sel]) * CUTTERHEAD_RATIO, "k--", label="reference (cutterhead)")
        ax1.plot(x, rec["cutterhead_um"][sel], "b-", lw=1, label="spindle position at the cutterhead (ground truth)")
        ax2.plot(x, rec["voltage_v"][sel], "r-", lw=1, label="actuator voltage (V_D - V_B) / 2")
        ax1.set_title(tracking_title(s, out), fontsize=10)
    elif s == "imbalance":
        recs = out["_records"]
        for name, style in (("uncontrolled", "k-"), ("feedback_only", "c-"), ("hybrid_feedforward", "g-"),
                            ("controlled", "b-")):
            rec = recs[name]
            sel = last_revs(rec)
            ax1.plot(unwrap_deg(rec, sel), rec["cutterhead_um"][sel], style, lw=1, label=name.replace("_", " "))
            if name != "uncontrolled":
                ax2.plot(unwrap_deg(rec, sel), rec["voltage_v"][sel], style, lw=1, label=name.replace("_", " "))
        x = unwrap_deg(recs["controlled"], last_revs(recs["controlled"]))
        ax1.plot(x, 0 * x, "k--", lw=0.8, label="reference (0 um)")
        ax1.set_title(f"imbalance {out['imbalance_g_mm']:.0f} g mm, {out['rpm']:g} rpm: reduction "
                      f"{out['reduction_pct']:.1f} % (DC offsets = eddy-current probe drift, section 8.4)")
    else:
        from .scenarios import TABLE_7_1_REFERENCE
        recs = out["_records"]
        prof = ReferenceProfile(TABLE_7_1_REFERENCE, 600.0)
        for name, style in (("without_integral", "g-"), ("with_integral", "b-")):
            rec = recs[name]
            sel = last_revs(rec)
            x = unwrap_deg(rec, sel)
            ax1.plot(x, rec["cutterhead_um"][sel], style, lw=1, label=name.replace("_", " "))
            ax2.plot(x, rec["voltage_v"][sel], style, lw=1, label=name.replace("_", " "))
        ax1.plot(x, prof.evaluate_um(recs["with_integral"]["angle_rad"][sel]) * CUTTERHEAD_RATIO, "k--",
                 label="reference (Table 7.1, halved)")
        ax1.set_title("chapter 7 (Table 7.1, 600 rpm): with and without integral action")
    ax1.set_ylabel("displacement at the cutterhead [um]")
    ax2.set_ylabel("voltage [V]")
    ax2.set_xlabel("encoder angle from the index [deg] (two revolutions)")
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)   # off the curves
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _realtime_problem(args) -> str | None:
    """Why the --realtime/--horizon/--load combination is refused (None = fine)."""
    if not args.realtime:
        for flag, value in (("--horizon", args.horizon), ("--load", args.load), ("--rt-priority", args.rt_priority)):
            if value is not None:
                return f"{flag} is for --realtime runs"
        return None
    if not args.processes:
        return "--realtime needs --processes (plant and controller each in its own process)"
    if args.scenario not in REALTIME_SCENARIOS:
        return f"--realtime runs {', '.join(REALTIME_SCENARIOS)}; not {args.scenario}"
    if args.horizon is not None and args.horizon < 0:
        return f"--horizon {args.horizon}: expected an integer >= 0 samples"
    if args.load is not None and args.load < 0:
        return f"--load {args.load}: expected an integer >= 0 processes"
    if args.rt_priority is not None and not 1 <= args.rt_priority <= 99:
        return f"--rt-priority {args.rt_priority}: expected 1..99 (SCHED_RR)"
    if args.scenario == "cutting" and args.preset != "rig":
        return "--realtime cutting runs the rig preset (Table 8.7 cutterhead); drop --preset"
    if args.png:
        return "--png draws lock-step runs; drop it with --realtime"
    return None


def _speeds(args) -> tuple:
    if not args.all_speeds:
        return (args.rpm or DEFAULT_RPM[args.scenario],)
    if args.preset == "family":
        from .family_runs import FAMILY_SPEEDS
        return FAMILY_SPEEDS
    return SPEEDS[args.scenario]


def _family_problem(args, graph: bool):
    family = args.preset == "family"
    if not family and (args.plant_seed is not None or args.plant_seeds is not None):
        return "--plant-seed/--plant-seeds draw a family plant: add --preset family"
    if not family:
        return None if args.jobs == 1 else "--jobs runs family plants in parallel: it needs --plant-seeds"
    if args.scenario not in FAMILY_SCENARIOS:
        return f"--preset family runs {', '.join(FAMILY_SCENARIOS)}; not {args.scenario}"
    if graph or args.realtime or args.kb:
        return "--preset family runs in-process and lock-step; drop --graph/--processes/--realtime/--kb"
    if args.plant_seed is None and args.plant_seeds is None:
        return "--preset family needs --plant-seed N or --plant-seeds SEEDS (e.g. 1-20)"
    if args.plant_seed is not None and args.plant_seed < 0:
        return f"--plant-seed {args.plant_seed}: expected an integer >= 0"
    if args.jobs < 1 or args.jobs > 64:
        return f"--jobs {args.jobs}: expected 1..64 worker processes"
    if args.plant_seeds is not None:
        from .family_runs import FamilyError, parse_plant_seeds
        try:
            args.plant_seed_list = parse_plant_seeds(args.plant_seeds)
        except FamilyError as err:
            return str(err)
        if args.png:
            return "--png draws one run; use --plant-seed instead of --plant-seeds"
    return None


def _run_family(args, progress: bool) -> int:
    from .family_runs import run_family
    try:
        doc = run_family(args.scenario, args.plant_seed_list, _speeds(args), args.seed, args.jobs, progress,
                         hold=args.hold)
    except KeyboardInterrupt:
        print("planer-machine: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, RuntimeError, ImportError, LookupError) as err:
        print(f"planer-machine: {type(err).__name__}: {err}".replace("\n", " "), file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(_clean(doc), indent=1, sort_keys=False))
        return 0
    summ = doc["summary"]
    unit = "%"
    for name, label in (("controller", "this controller (LQG + harmonic learning)"),
                        ("thesis_structure", "thesis-structure LQG (no learning, no feedforward)")):
        st = summ[name]
        per = ", ".join(f"{rpm} rpm worst {v['worst']:.2f} median {v['median']:.2f}"
                        for rpm, v in st["per_rpm"].items())
        print(f"{args.scenario} over family plants {args.plant_seeds} ({summ['figure']}), {label}: worst "
              f"{st['worst']:.2f} {unit} (plant {st['worst_plant_seed']}, {st['worst_rpm']:g} rpm), median "
              f"{st['median']:.2f} {unit}; {per}; bar {summ['bar']:g} {unit}: "
              f"{'met' if st['meets_bar'] else 'not met'}")
    return 0


def main(argv=None) -> int:
    quiet_on_closed_pipe()
    python_only_stdout()       # the JSON on stdout, the DDS libraries' own lines on stderr
    try:
        args = _parser().parse_args(argv)
    except _UsageError as err:
        print(f"planer-machine: {err}", file=sys.stderr)
        return 2
    except SystemExit as err:            # --help
        return int(err.code or 0)
    if args.preset is None:
        args.preset = "appendix-b" if args.scenario == "chapter7" else "rig"
    if args.rpm is not None and not (math.isfinite(args.rpm) and 600.0 <= args.rpm <= 6000.0):
        print(f"planer-machine: --rpm {args.rpm:g}: expected 600..6000 rpm (sections 6.2, 6.5.3)", file=sys.stderr)
        return 2
    if args.scenario == "chapter7" and args.rpm is not None and args.rpm != 600.0:
        print("planer-machine: chapter7 runs at Table 7.1's 600 rpm; drop --rpm", file=sys.stderr)
        return 2
    if args.scenario == "two-knife" and args.rpm is not None and args.rpm not in (1200.0, 2400.0):
        print(f"planer-machine: two-knife --rpm {args.rpm:g}: Table 8.6 runs at 1200 (200 mm/s) or 2400 rpm "
              "(240 mm/s)", file=sys.stderr)
        return 2
    if args.all_speeds and args.rpm is not None:
        print("planer-machine: --all-speeds and --rpm exclude each other", file=sys.stderr)
        return 2
    if args.seed < 0:
        print(f"planer-machine: --seed {args.seed}: expected an integer >= 0", file=sys.stderr)
        return 2
    if not (math.isfinite(args.cutterhead_mass_g) and args.cutterhead_mass_g >= 0):
        print("planer-machine: --cutterhead-mass-g: expected a mass >= 0 g", file=sys.stderr)
        return 2
    if args.png and args.all_speeds:
        print("planer-machine: --png draws one run; use --rpm instead of --all-speeds", file=sys.stderr)
        return 2
    if args.png and (problem := png_path_problem("--png", args.png)):
        print(f"planer-machine: {problem}", file=sys.stderr)
        return 2
    if (problem := _realtime_problem(args)) is not None:
        print(f"planer-machine: {problem}", file=sys.stderr)
        return 2
    graph = (args.graph or args.processes) and not args.realtime
    if args.heads is not None:
        from .heads import main_heads
        return main_heads(args, graph)
    if args.static_missing and not (graph and args.scenario == "secondary-loop"):
        print("planer-machine: --static-missing is for secondary-loop --graph/--processes", file=sys.stderr)
        return 2
    if args.feed_mm_s is not None and not (graph and args.scenario == "secondary-loop"):
        print("planer-machine: --feed-mm-s is for secondary-loop --graph/--processes", file=sys.stderr)
        return 2
    if args.light_distance_mm is not None and not (graph and args.scenario == "secondary-loop"):
        print("planer-machine: --light-distance-mm is for secondary-loop --graph/--processes", file=sys.stderr)
        return 2
    if args.light_distance_mm is not None and not (100 <= args.light_distance_mm <= 1e5):
        print(f"planer-machine: --light-distance-mm {args.light_distance_mm:g}: expected 100..100000 mm",
              file=sys.stderr)
        return 2
    if args.flats and args.light_distance_mm is None:
        print("planer-machine: --flats is for --light-distance-mm (collimated lights need none)", file=sys.stderr)
        return 2
    if args.feed_mm_s is not None and not (math.isfinite(args.feed_mm_s) and 10 <= args.feed_mm_s <= 3300):
        print(f"planer-machine: --feed-mm-s {args.feed_mm_s:g}: expected 10..3300 mm/s", file=sys.stderr)
        return 2
    if args.hold != "zoh" and (args.scenario not in HOLD_SCENARIOS or graph or args.realtime or args.kb):
        print(f"planer-machine: --hold {args.hold} is for {', '.join(HOLD_SCENARIOS)} in-process (no --graph, "
              "--processes, --realtime or --kb)", file=sys.stderr)
        return 2
    if graph and args.scenario not in GRAPH_SCENARIOS:
        print(f"planer-machine: --graph/--processes run {', '.join(GRAPH_SCENARIOS)}; {args.scenario} runs "
              "in-process only", file=sys.stderr)
        return 2
    if graph and (args.kb or args.preset != "rig"):
        print("planer-machine: --graph/--processes identify through the controller's Identify action on the rig "
              "preset; drop --kb/--preset", file=sys.stderr)
        return 2
    if (problem := _family_problem(args, graph)) is not None:
        print(f"planer-machine: {problem}", file=sys.stderr)
        return 2
    progress = not args.quiet
    if args.plant_seeds is not None:
        return _run_family(args, progress)
    try:
        if args.realtime:
            model, ident = None, {"source": "Identify action of lqg_controller, in real time (section 6.5 sweep)"}
        elif graph:
            model, ident = None, {"source": "Identify action of lqg_controller (section 6.5 sweep)"}
        else:
            model, ident = _identification(args, progress)
        speeds = _speeds(args)
        runs = []
        for rpm in speeds:
            out = _run_one(args, rpm, model, progress, keep=bool(args.png))
            if args.preset == "family":
                from plant_sim.family import draw_family_plant
                out["plant_seed"] = args.plant_seed
                out["plant"] = draw_family_plant(args.plant_seed).to_dict()
            if args.png:
                _plot(args, out, args.png)
            runs.append(out)
            if not args.json:
                print(_summary(args, out))
        if args.json:
            doc = dict(runs[0]) if len(runs) == 1 else {"scenario": args.scenario, "runs": runs}
            doc["scenario"] = args.scenario
            doc.setdefault("identification", ident)
            print(json.dumps(_clean(doc), indent=1, sort_keys=False))
    except KeyboardInterrupt:
        print("planer-machine: interrupted", file=sys.stderr)
        return 130
    except KnowledgeBaseError as err:          # bad input (--kb), not a failed run
        print(f"planer-machine: --kb {err}", file=sys.stderr)
        return 2
    except (ValueError, OSError, RuntimeError, ImportError, LookupError) as err:
        print(f"planer-machine: {type(err).__name__}: {err}".replace("\n", " "), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
