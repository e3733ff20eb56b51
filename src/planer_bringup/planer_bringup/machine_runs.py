"""What ``planer-machine`` runs: the identification first, then one scenario at one speed.

In-process runs identify the plant once (section 6.5 sweep, or the ``--kb`` model stored for this cutterhead
and preset) and share the model across speeds; ``--graph``/``--processes``/``--realtime`` runs identify through
the controller's Identify action instead.  Tracking runs add the thesis-structure LQG (no learning, no
feedforward) beside this controller, and every in-process result carries the thesis' figure at that speed.
The runners are imported when called: each pulls in the plant and controller (or the ROS graph).
"""
from __future__ import annotations

from planer_tools import thesis_reference

from .machine_args import CUTTING, DEFAULT_HORIZON_SAMPLES, DEFAULT_RPM, LOCKSTEP_SCENARIOS, SPEEDS

THESIS = {  # the comparison column of the JSON, rpm -> figure
    "tracking": thesis_reference.column("table_8_2_tracking_error_pct", "avg"),                # average error %
    "imbalance": thesis_reference.column("table_8_3_vibration", "reduction_pct"),              # reduction %
    "tracking-imbalance": thesis_reference.column("table_8_5_tracking_with_imbalance", "efficiency"),  # %
}


def identification(args, progress):
    """The model the runs share and the JSON's identification block: Appendix B's, the --kb one or a sweep's."""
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
    res = scenarios.identify_on_machine(args.preset, args.seed, progress=progress, plant_seed=plant_seed(args),
                                        hold=args.hold)
    info = {"source": "sweep identification (section 6.5)", **res.to_dict()}
    if kb is not None:
        cfg = scenarios.preset_controller_config(args.preset)
        kb.store(KnowledgeBaseEntry(args.cutterhead_mass_g, 600.0, res.model, cfg.alpha, cfg.beta, cfg.rho,
                                    cfg.gamma, cfg.kr, res.inter_sample, res.order, res.model.fit_pct,
                                    note=f"preset={args.preset}"))
        kb.save(args.kb)
    return res, info


def plant_seed(args) -> int:
    """The family plant drawn (--plant-seed); 0, unused, for the fixed presets."""
    return args.plant_seed if args.plant_seed is not None else 0


def _thesis_structure(args, rpm, model, progress) -> dict:
    """The same tracking run with the thesis' structure: its LQG alone (no learning, no feedforward)."""
    from dataclasses import replace
    from . import scenarios
    cfg = replace(scenarios.preset_controller_config(args.preset, thesis=True), learning=False, feedforward=False)
    run = scenarios.run_tracking if args.scenario == "tracking" else scenarios.run_tracking_imbalance
    out = run(rpm, args.preset, args.seed, model, cfg, progress=progress, plant_seed=plant_seed(args),
              label=f"{args.scenario} {rpm:g} rpm, thesis-structure LQG", hold=args.hold)
    return {"controller": "thesis-structure LQG (no learning, no feedforward)",
            "average_error_pct": out["average_error_pct"], "efficiency_pct": out["efficiency_pct"],
            "pulses": [{"knife": p["knife"], "reference_um": p["reference_um"], "error_pct": p["error_pct"]}
                       for p in out["pulses"]],
            "config": {k: getattr(cfg, k) for k in ("alpha", "beta", "rho", "gamma")}}


def run_one(args, rpm, model, progress, keep):
    from . import scenarios
    ps = plant_seed(args)
    if args.realtime or ((args.graph or args.processes) and args.scenario in LOCKSTEP_SCENARIOS):
        from .realtime import run_realtime          # one scenario description for the graph's back-ends
        horizon = DEFAULT_HORIZON_SAMPLES if args.horizon is None else args.horizon
        return run_realtime(args.scenario, rpm, args.seed, horizon, args.load or 0, progress, args.preset, args.kb,
                            rt_priority=args.rt_priority or 0, mode="realtime" if args.realtime else "lockstep",
                            processes=bool(args.processes))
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


def speeds(args) -> tuple:
    """The speeds [rpm] to run: --rpm or the scenario's default, or with --all-speeds the thesis' speeds."""
    if not args.all_speeds:
        return (args.rpm or DEFAULT_RPM[args.scenario],)
    if args.preset == "family":
        from .family_runs import FAMILY_SPEEDS
        return FAMILY_SPEEDS
    return SPEEDS[args.scenario]
