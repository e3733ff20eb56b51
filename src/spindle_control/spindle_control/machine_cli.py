"""``planer-machine``: run a chapter 7/8 scenario on the simulated machine, in-process and lock-step.

    planer-machine SCENARIO [--rpm N] [--preset rig|appendix-b] [--seed N] [--json] [--png FILE]
                            [--all-speeds] [--kb FILE] [--cutterhead-mass-g G] [--quiet]

Scenarios: tracking (Table 8.1/8.2), imbalance (Table 8.3), tracking-imbalance (Table 8.5),
chapter7 (section 7.5.1 on the Appendix B model).  The controller first identifies the plant
(section 6.5 sweep, N4SID + PEM) unless ``--kb`` holds a model for this cutterhead; with ``--kb``
a new identification is stored there.  Progress goes to stderr.  Bad flags: one line on stderr,
exit 2.  A failure while running: one line on stderr, exit 1.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

__all__ = ["main"]

THESIS = {
    "tracking": {2000: 1.4, 3000: 1.4, 4000: 3.2, 5000: 3.3},                 # Table 8.2 average error %
    "imbalance": {1000: 80.0, 2000: 72.0, 3000: 78.2, 4000: 60.0},            # Table 8.3 reduction %
    "tracking-imbalance": {1000: 99.5, 2000: 96.6, 3000: 93.8, 4000: 75.8},   # Table 8.5 efficiency %
}
DEFAULT_RPM = {"tracking": 3000.0, "imbalance": 3000.0, "tracking-imbalance": 1000.0, "chapter7": 600.0}
SPEEDS = {"tracking": (2000.0, 3000.0, 4000.0, 5000.0), "imbalance": (1000.0, 2000.0, 3000.0, 4000.0),
          "tracking-imbalance": (1000.0, 2000.0, 3000.0, 4000.0), "chapter7": (600.0,)}


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, exit 2 (no usage block, no traceback)
        raise _UsageError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="planer-machine", description="Run a thesis scenario on the simulated planing machine.")
    p.add_argument("scenario", choices=("tracking", "imbalance", "tracking-imbalance", "chapter7"))
    p.add_argument("--rpm", type=float, default=None, help="spindle speed [rpm], 600..6000")
    p.add_argument("--preset", choices=("rig", "appendix-b"), default=None,
                   help="plant preset (default rig; chapter7 defaults to appendix-b)")
    p.add_argument("--seed", type=int, default=0, help="simulation seed (deterministic)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--png", default=None, metavar="FILE", help="plot reference, position and voltage vs angle")
    p.add_argument("--all-speeds", action="store_true", help="run the thesis' speeds for this scenario")
    p.add_argument("--kb", default=None, metavar="FILE",
                   help="knowledge-base YAML (section 7.6): reuse/store the model")
    p.add_argument("--cutterhead-mass-g", type=float, default=293.0, help="knowledge-base key (default 293 g)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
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
    from .knowledge_base import KnowledgeBase, KnowledgeBaseEntry
    if args.scenario == "chapter7" and args.preset == "appendix-b":
        return scenarios.appendix_b_model(), {"source": "Appendix B matrices (as the thesis' simulation)"}
    kb = None
    if args.kb:
        kb = KnowledgeBase.load(args.kb)
        entry = kb.lookup(args.cutterhead_mass_g, 600.0)
        if entry is not None and entry.note == f"preset={args.preset}":
            from .identification import IdentificationResult
            res = IdentificationResult(entry.model, entry.model.order, {}, {}, 0,
                                       [f"loaded from {args.kb}"], {}, entry.inter_sample)
            return res, {"source": f"knowledge base {args.kb}", "order": entry.model.order,
                         "fit_pct": entry.fit_pct}
    res = scenarios.identify_on_machine(args.preset, args.seed, progress=progress)
    info = {"source": "sweep identification (section 6.5)", **res.to_dict()}
    if kb is not None:
        cfg = scenarios.preset_controller_config(args.preset)
        kb.store(KnowledgeBaseEntry(args.cutterhead_mass_g, 600.0, res.model, cfg.alpha, cfg.beta, cfg.rho,
                                    cfg.gamma, cfg.kr, res.inter_sample, res.order, res.model.fit_pct,
                                    note=f"preset={args.preset}"))
        kb.save(args.kb)
    return res, info


def _run_one(args, rpm, model, progress, keep):
    from . import scenarios
    if args.scenario == "tracking":
        out = scenarios.run_tracking(rpm, args.preset, args.seed, model, progress=progress, keep_record=keep)
        thesis = THESIS["tracking"].get(int(rpm))
        out["thesis"] = {"table": "8.2", "average_error_pct": thesis}
    elif args.scenario == "imbalance":
        out = scenarios.run_imbalance(rpm, args.preset, args.seed, model, progress=progress, keep_record=keep)
        out["thesis"] = {"table": "8.3", "reduction_pct": THESIS["imbalance"].get(int(rpm))}
    elif args.scenario == "tracking-imbalance":
        out = scenarios.run_tracking_imbalance(rpm, args.preset, args.seed, model, progress=progress,
                                               keep_record=keep)
        out["thesis"] = {"table": "8.5", "efficiency_pct": THESIS["tracking-imbalance"].get(int(rpm))}
    else:
        out = scenarios.run_chapter7(args.preset, args.seed, model, progress=progress, keep_record=keep)
    return out


def _summary(args, out) -> str:
    s = args.scenario
    if s in ("tracking", "tracking-imbalance"):
        pulses = ", ".join(f"knife {p['knife']} {p['reference_um']:g} um: {p['error_pct']:.2f} %"
                           for p in out["pulses"])
        return (f"{s} {out['rpm']:g} rpm ({out['preset']}): average error {out['average_error_pct']:.2f} %, "
                f"efficiency {out['efficiency_pct']:.2f} % [{pulses}]; absolute (with probe drift) "
                f"{out['average_error_absolute_pct']:.2f} %")
    if s == "imbalance":
        return (f"imbalance {out['rpm']:g} rpm ({out['preset']}): uncontrolled "
                f"{out['uncontrolled_amplitude_um']:.3f} um, feedback only {out['feedback_only_amplitude_um']:.3f} um "
                f"({out['feedback_only_reduction_pct']:.1f} %), "
                f"thesis feedforward {out['hybrid_feedforward_amplitude_um']:.3f} um "
                f"({out['hybrid_feedforward_reduction_pct']:.1f} %), controlled "
                f"{out['controlled_amplitude_um']:.3f} um "
                f"({out['reduction_pct']:.1f} %)")
    v = out["vibration"]
    return (f"chapter7 ({out['preset']}): steady-state error without K_i "
            f"{out['without_integral']['steady_state_error_pct']:.2f} %, with K_i "
            f"{out['with_integral']['steady_state_error_pct']:.2f} %; 3 um vibration -> feedback "
            f"{v['feedback_only_front_bearing_um']:.2f} um, + feedforward {v['feedforward_front_bearing_um']:.2f} um, "
            f"learning {v['learning_front_bearing_um']:.3f} um")


def _plot(args, out, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .reference import CUTTERHEAD_RATIO, ReferenceProfile

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)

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
        ax1.set_title(f"{s}, {out['rpm']:g} rpm, {out['preset']}: "
                      f"average error {out['average_error_pct']:.2f} % (eq. 8.2)")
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
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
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
    if args.png:
        import os
        parent = os.path.dirname(os.path.abspath(args.png))
        if not os.path.isdir(parent):
            print(f"planer-machine: --png {args.png}: directory {parent} does not exist", file=sys.stderr)
            return 2
    progress = not args.quiet
    try:
        model, ident = _identification(args, progress)
        speeds = SPEEDS[args.scenario] if args.all_speeds else (args.rpm or DEFAULT_RPM[args.scenario],)
        runs = []
        for rpm in speeds:
            out = _run_one(args, rpm, model, progress, keep=bool(args.png))
            if args.png:
                _plot(args, out, args.png)
            runs.append(out)
            if not args.json:
                print(_summary(args, out))
        if args.json:
            doc = dict(runs[0]) if len(runs) == 1 else {"scenario": args.scenario, "runs": runs}
            doc["scenario"] = args.scenario
            doc["identification"] = ident
            print(json.dumps(_clean(doc), indent=1, sort_keys=False))
    except KeyboardInterrupt:
        print("planer-machine: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, RuntimeError, ImportError) as err:
        print(f"planer-machine: {type(err).__name__}: {err}".replace("\n", " "), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
