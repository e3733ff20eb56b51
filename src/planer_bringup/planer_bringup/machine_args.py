"""The ``planer-machine`` command line: its scenarios, flags and which flag combinations it refuses.

A refused combination is one line of text (``early_problem``, ``late_problem``); ``machine_cli`` prints it and
exits 2.  The checks run in two steps because ``--heads`` runs go to ``heads.main_heads`` between them, with
their own checks.  argparse's own errors are one line too (``UsageError``), not its usage block.
"""
from __future__ import annotations

import argparse
import math

from planer_tools.cli import png_path_problem
from plant_sim.machine import HOLDS

from spindle_control.controller_config import ControllerConfig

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
GRAPH_SCENARIOS = ("tracking", "imbalance", "tracking-imbalance", "cutting", "cutting-imbalance", "secondary-loop")
LOCKSTEP_SCENARIOS = GRAPH_SCENARIOS[:3]    # through the graph as realtime.run_realtime(mode="lockstep")
HOLD_SCENARIOS = ("tracking", "imbalance", "tracking-imbalance")
REALTIME_SCENARIOS = ("tracking", "imbalance", "tracking-imbalance", "cutting")   # realtime.REALTIME_SCENARIOS
FAMILY_SCENARIOS = ("tracking", "imbalance", "tracking-imbalance")                # family_runs.BARS
DEFAULT_HORIZON_SAMPLES = ControllerConfig.horizon_samples     # lqg_controller's horizon_samples default


class UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):          # one line, exit 2 (no usage block, no traceback)
        raise UsageError(message)


def parser() -> argparse.ArgumentParser:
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
    p.add_argument("--probe-oversampling", type=int, choices=(1, 10), default=10, metavar="N",
                   help="--preset family: probe readings per period the driver gives the controller (10: at 10 kHz, "
                        "default; 1: once per period, no sub-period readings: the between-sample behaviour then "
                        "comes from the identified model, docs/controller/inter-sample.md)")
    p.add_argument("--blind-nyquist-fraction", type=float, default=None, metavar="F",
                   help="--preset family: without an inter-sample model the controller learns harmonics up to F x "
                        "the Nyquist frequency only (at least 2; 0.2 in docs/controller/inter-sample.md; default: "
                        "the full band)")
    p.add_argument("--zoh-inter-sample", action="store_true",
                   help="with --probe-oversampling 1: the identified model's ZOH equivalent between the samples "
                        "(default: none, the targets are met at the samples)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--graph", action="store_true",
                      help="through the ROS graph, every node in this process (lock-step; tracking, imbalance, "
                           "tracking-imbalance, cutting, cutting-imbalance, secondary-loop)")
    mode.add_argument("--processes", action="store_true",
                      help="the same through the ROS graph, one process per node (as ros2 run)")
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


def early_problem(args) -> str | None:
    """Why the flags are refused whatever the run (None = fine); sets the default preset first."""
    if args.preset is None:
        args.preset = "appendix-b" if args.scenario == "chapter7" else "rig"
    if args.rpm is not None and not (math.isfinite(args.rpm) and 600.0 <= args.rpm <= 6000.0):
        return f"--rpm {args.rpm:g}: expected 600..6000 rpm (sections 6.2, 6.5.3)"
    if args.scenario == "chapter7" and args.rpm is not None and args.rpm != 600.0:
        return "chapter7 runs at Table 7.1's 600 rpm; drop --rpm"
    if args.scenario == "two-knife" and args.rpm is not None and args.rpm not in (1200.0, 2400.0):
        return (f"two-knife --rpm {args.rpm:g}: Table 8.6 runs at 1200 (200 mm/s) or 2400 rpm "
                "(240 mm/s)")
    if args.all_speeds and args.rpm is not None:
        return "--all-speeds and --rpm exclude each other"
    if args.seed < 0:
        return f"--seed {args.seed}: expected an integer >= 0"
    if not (math.isfinite(args.cutterhead_mass_g) and args.cutterhead_mass_g >= 0):
        return "--cutterhead-mass-g: expected a mass >= 0 g"
    if args.png and args.all_speeds:
        return "--png draws one run; use --rpm instead of --all-speeds"
    if args.png and (problem := png_path_problem("--png", args.png)):
        return problem
    return _realtime_problem(args)


def late_problem(args, graph: bool) -> str | None:
    """Why the flags are refused for a run that is not ``--heads`` (None = fine); ``graph``: through the ROS
    graph (``--graph``/``--processes`` without ``--realtime``)."""
    if args.static_missing and not (graph and args.scenario == "secondary-loop"):
        return "--static-missing is for secondary-loop --graph/--processes"
    if args.feed_mm_s is not None and not (graph and args.scenario == "secondary-loop"):
        return "--feed-mm-s is for secondary-loop --graph/--processes"
    if args.light_distance_mm is not None and not (graph and args.scenario == "secondary-loop"):
        return "--light-distance-mm is for secondary-loop --graph/--processes"
    if args.light_distance_mm is not None and not (100 <= args.light_distance_mm <= 1e5):
        return f"--light-distance-mm {args.light_distance_mm:g}: expected 100..100000 mm"
    if args.flats and args.light_distance_mm is None:
        return "--flats is for --light-distance-mm (collimated lights need none)"
    if args.feed_mm_s is not None and not (math.isfinite(args.feed_mm_s) and 10 <= args.feed_mm_s <= 3300):
        return f"--feed-mm-s {args.feed_mm_s:g}: expected 10..3300 mm/s"
    if args.hold != "zoh" and (args.scenario not in HOLD_SCENARIOS or graph or args.realtime or args.kb):
        return (f"--hold {args.hold} is for {', '.join(HOLD_SCENARIOS)} in-process (no --graph, "
                "--processes, --realtime or --kb)")
    if graph and args.scenario not in GRAPH_SCENARIOS:
        return (f"--graph/--processes run {', '.join(GRAPH_SCENARIOS)}; {args.scenario} runs "
                "in-process only")
    if graph and (args.kb or args.preset != "rig"):
        return ("--graph/--processes identify through the controller's Identify action on the rig "
                "preset; drop --kb/--preset")
    return _family_problem(args, graph)
