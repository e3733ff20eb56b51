"""Several cutterheads on one ROS domain: each head its own spindle_plant, runout_reference and lqg_controller
under its namespace (``/top``, ``/bottom``), each closing its own loop.

A four-sided planer or moulder has four to eight heads.  The topic contract's names are relative
(``planer_tools.contract``), so ``-r __ns:=/top`` moves a head's topics, action and services; the driver's
one-commander lock and the controller's reference checks look at the graph in their own namespace, so a
node of one head is neither obeyed nor seen by another.  ``run_heads`` is ``planer-machine cutting --processes
--heads top,bottom``: every head identified through its own Identify action (at the same time), then
``track_s`` simulated seconds of tracking its dial-gauge run-outs (Table 8.7 cutterhead, 2 mm pitch),
judged per head from its own topics (which commander its driver obeys, which commands its command topic
carried, the controller's status).
"""
from __future__ import annotations

import re
import time

from . import machine_config
from .graph_runner import GraphError, NodeSpec, _Graph

__all__ = ["head_nodes", "parse_heads", "run_heads"]

TRACK_S = 3.0            # simulated seconds of tracking judged per head after its identification
MAX_SPEED = 1.0          # the lock-step plants at most real time: the heads share the cores
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*\Z")


def parse_heads(text: str) -> list:
    """``top,bottom`` -> ``["top", "bottom"]``: ROS name tokens, unique (ValueError naming the bad one)."""
    heads = [h.strip() for h in str(text).split(",")]
    for h in heads:
        if not _NAME.match(h):
            raise ValueError(f"--heads {text!r}: head {h!r} is not a ROS name (a letter, then letters, digits "
                             "or _), e.g. top,bottom")
    if len(set(heads)) != len(heads):
        raise ValueError(f"--heads {text!r}: each head once")
    return heads


def head_nodes(namespace: str, rpm: float, seed: int, processes: bool) -> list:
    """One head's plant, reference and controller under ``namespace``, with the machine's parameter file."""
    from .cutting import TABLE_8_7_CUTTERHEAD, _feed_for_pitch, static_measurement
    from .graph_specs import MANAGED
    head = TABLE_8_7_CUTTERHEAD
    files = (machine_config.config_file(machine_config.TABLE_8_7_MACHINE),)
    runouts = [float(v) for v in static_measurement(head, seed)["measured_runout_um"]]

    def node(package, executable, factory, parameters):
        return NodeSpec(package, executable, factory, parameters, files, managed=executable in MANAGED,
                        namespace=namespace)
    return [
        node("plant_sim", "spindle_plant", "plant_sim.spindle_plant_node:SpindlePlantNode", {
            "rpm": float(rpm), "feed_speed_mm_s": float(_feed_for_pitch(rpm, head.knives)), "seed": int(seed),
            "surface_revs": 0, "lockstep_timeout_s": 2.0, "lockstep_max_speed": MAX_SPEED if processes else 0.0}),
        node("spindle_control", "runout_reference", "spindle_control.runout_reference_node:RunoutReferenceNode",
             {"runouts_um": runouts}),
        node("spindle_control", "lqg_controller", "spindle_control.lqg_controller_node:LqgControllerNode",
             {"rpm": float(rpm)}),
    ]


class _HeadTap:
    """What one head's own topics say: the commanders its samples name, the senders on its command topic."""

    def __init__(self, node):
        from planer_msgs.msg import ActuatorCommand, SpindleSample
        from planer_tools import contract
        self.sample_commanders, self.command_senders, self.tracking = set(), set(), False
        node.create_subscription(SpindleSample, contract.SPINDLE_SAMPLE, self._on_sample, contract.CONTROL_STREAM)
        node.create_subscription(ActuatorCommand, contract.ACTUATOR_COMMAND, self._on_command,
                                 contract.CONTROL_STREAM)

    def _on_sample(self, msg):
        if self.tracking:
            self.sample_commanders.add(msg.commander)

    def _on_command(self, msg):
        self.command_senders.add(msg.commander)


def _spin_all(graphs, done, what: str, timeout_s: float):
    """Spin every head's executor in turn until ``done()``; GraphError at the timeout or a child's exit."""
    start = time.monotonic()
    while not done():
        for g in graphs:
            g._check_children(what)
            g.executor.spin_once(timeout_sec=0.005)
        if time.monotonic() - start > timeout_s:
            raise GraphError(f"{what}: not done after {timeout_s:.0f} s")


def run_heads(heads, rpm: float = 1000.0, seed: int = 0, processes: bool = True, progress: bool = False,
              track_s: float = TRACK_S, sweep_duration_s: float = 0.0) -> dict:
    """Every head identified (``sweep_duration_s``: the Identify goal's, 0 = its 6 s default), then tracking for
    ``track_s`` s; per head: identification, status, commanders."""
    graphs, taps = [], []
    t0 = time.monotonic()
    try:
        for i, name in enumerate(heads):
            ns = f"/{name}"
            g = _Graph(head_nodes(ns, rpm, seed + i, processes), processes, progress, namespace=ns)
            graphs.append(g)
            taps.append(_HeadTap(g.obs_node))
        results = [g.send_identify(sweep_duration_s=float(sweep_duration_s)) for g in graphs]
        _spin_all(graphs, lambda: all(r.done() for r in results), "identifying every head", 600)
        start = [g.observer.samples for g in graphs]
        for tap in taps:
            tap.tracking = True
        n = int(track_s * 1000)
        _spin_all(graphs, lambda: all(g.observer.samples >= s + n for g, s in zip(graphs, start)),
                  f"{track_s:g} s of tracking on every head", 600)
        _spin_all(graphs, lambda: all(g.observer.status is not None for g in graphs), "every head's status", 30)
        out = {"rpm": rpm, "graph": "processes" if processes else "in-process", "heads": {}}
        for name, g, tap, res in zip(heads, graphs, taps, results):
            r, st = res.result().result, g.observer.status
            out["heads"][name] = {
                "namespace": f"/{name}", "nodes": [f"/{name}/{s.executable}" for s in g.specs],
                "identification": {"success": bool(r.success), "message": r.message, "fit_pct": float(r.fit_pct),
                                   "order": int(r.model_order)},
                "mode": int(st.mode), "tracking": st.mode == st.MODE_TRACKING,
                "rms_tracking_error_um": float(st.rms_tracking_error_um),
                "reference_revision": int(st.reference_revision), "driver_commander": st.driver_commander,
                "rival_commanders": list(st.rival_commanders),
                "sample_commanders": sorted(tap.sample_commanders), "command_senders": sorted(tap.command_senders),
                "samples": g.observer.samples}
        out["wall_s"] = time.monotonic() - t0
        return out
    finally:
        for g in graphs:
            g.close()


def summary(out: dict) -> str:
    lines = [f"{len(out['heads'])} heads at {out['rpm']:g} rpm on one domain ({out['graph']}):"]
    for name, h in out["heads"].items():
        lines.append(f"  /{name}: {h['identification']['message']}; {'tracking' if h['tracking'] else 'NOT tracking'}"
                     f", rms error {h['rms_tracking_error_um']:.2f} um, driver obeys {h['driver_commander']}, "
                     f"rivals {', '.join(h['rival_commanders']) or 'none'}")
    return "\n".join(lines)


def main_heads(args, graph: bool) -> int:
    """``planer-machine ... --heads A,B``: checked here (one line, exit 2), run, summary or JSON (exit 1 if a head
    did not identify and track)."""
    import json
    import sys
    problem = None
    if args.scenario != "cutting" or not graph:
        problem = "--heads runs cutting through the graph: planer-machine cutting --processes (or --graph) --heads ..."
    elif (args.rpm is not None and args.rpm != 1000.0) or args.all_speeds or args.png:
        problem = "--heads runs at 1000 rpm (no --rpm, --all-speeds or --png)"
    try:
        heads = parse_heads(args.heads) if problem is None else []
    except ValueError as err:
        problem = str(err)
    if problem:
        print(f"planer-machine: {problem}", file=sys.stderr)
        return 2
    try:
        out = run_heads(heads, 1000.0, args.seed, processes=args.processes, progress=not args.quiet)
    except (GraphError, RuntimeError, OSError, ValueError) as err:
        print(f"planer-machine: {type(err).__name__}: {err}".replace("\n", " "), file=sys.stderr)
        return 1
    print(json.dumps(out, indent=1) if args.json else summary(out))
    ok = all(h["identification"]["success"] and h["tracking"] for h in out["heads"].values())
    return 0 if ok else 1
