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
(``machine_graph``), and tracking / imbalance / tracking-imbalance through the driver node lock-step
(``realtime.run_realtime``, the real-time runs' scenario on the lock-step clock); cutting-imbalance there
gives each cut's diagnosis (defect_classifier on the camera's profile) beside the cutterhead's true
vibration (the plant's ground truth).  ``--processes --realtime`` runs tracking, imbalance,
tracking-imbalance or cutting with the plant on the wall clock (``realtime``), optionally beside ``--load N``
busy processes.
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

import json
import sys

from planer_tools.cli import python_only_stdout, quiet_on_closed_pipe

from spindle_control.knowledge_base import KnowledgeBaseError

from .machine_args import UsageError, early_problem, late_problem, parser
from .machine_output import clean, family_lines, plot, summary
from .machine_runs import identification, run_one, speeds

__all__ = ["main"]


def _run_family(args, progress: bool) -> int:
    from .family_runs import run_family
    try:
        doc = run_family(args.scenario, args.plant_seed_list, speeds(args), args.seed, args.jobs, progress,
                         hold=args.hold, probe_oversampling=args.probe_oversampling,
                         zoh_inter_sample=args.zoh_inter_sample, blind_nyquist_fraction=args.blind_nyquist_fraction)
    except KeyboardInterrupt:
        print("planer-machine: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, RuntimeError, ImportError, LookupError) as err:
        print(f"planer-machine: {type(err).__name__}: {err}".replace("\n", " "), file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(clean(doc), indent=1, sort_keys=False))
        return 0
    for line in family_lines(args, doc):
        print(line)
    return 0


def main(argv=None) -> int:
    quiet_on_closed_pipe()
    python_only_stdout()       # the JSON on stdout, the DDS libraries' own lines on stderr
    try:
        args = parser().parse_args(argv)
    except UsageError as err:
        print(f"planer-machine: {err}", file=sys.stderr)
        return 2
    except SystemExit as err:            # --help
        return int(err.code or 0)
    if (problem := early_problem(args)) is not None:
        print(f"planer-machine: {problem}", file=sys.stderr)
        return 2
    graph = (args.graph or args.processes) and not args.realtime
    if args.heads is not None:
        from .heads import main_heads
        return main_heads(args, graph)
    if (problem := late_problem(args, graph)) is not None:
        print(f"planer-machine: {problem}", file=sys.stderr)
        return 2
    progress = not args.quiet
    if (args.probe_oversampling != 10 or args.zoh_inter_sample or args.blind_nyquist_fraction is not None) \
            and args.plant_seeds is None:
        print("planer-machine: --probe-oversampling / --zoh-inter-sample / --blind-nyquist-fraction: with --preset "
              "family --plant-seeds only "
              "(e.g. --plant-seeds 7)", file=sys.stderr)
        return 2
    if args.plant_seeds is not None:
        return _run_family(args, progress)
    try:
        if args.realtime:
            model, ident = None, {"source": "Identify action of lqg_controller, in real time (section 6.5 sweep)"}
        elif graph:
            model, ident = None, {"source": "Identify action of lqg_controller (section 6.5 sweep)"}
        else:
            model, ident = identification(args, progress)
        runs = []
        for rpm in speeds(args):
            out = run_one(args, rpm, model, progress, keep=bool(args.png))
            if args.preset == "family":
                from plant_sim.family import draw_family_plant
                out["plant_seed"] = args.plant_seed
                out["plant"] = draw_family_plant(args.plant_seed).to_dict()
            if args.png:
                plot(args, out, args.png)
            runs.append(out)
            if not args.json:
                print(summary(args, out))
        if args.json:
            doc = dict(runs[0]) if len(runs) == 1 else {"scenario": args.scenario, "runs": runs}
            doc["scenario"] = args.scenario
            doc.setdefault("identification", ident)
            print(json.dumps(clean(doc), indent=1, sort_keys=False))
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
