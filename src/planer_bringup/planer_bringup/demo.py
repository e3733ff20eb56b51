"""make demo: the whole machine, end to end, with a report.

1. Surface simulator: the section 5.3 defect (four knives, 75 mm, 3000 rpm, 13 um once per
   revolution) at 1 mm pitch, where knives' marks vanish; `planer-diagnose` diagnoses it, and the
   packaged model is scored on the held-out set (confusion matrix per knife count).
2. `cutting` through the ROS graph (every node: plant, runout_reference, lqg_controller identified
   through Identify, dps_camera, dps_pipeline, defect_classifier): Table 8.7 cutterhead at 1000 rpm,
   uncompensated and compensated with the dial gauge's run-outs (Table 8.8), and beside them the oracle: the
   plant's exact run-outs, which no measurement gives (``compensated_exact_runouts_oracle``).
3. `secondary-loop` through the graph, with runout_corrector: static run-outs 3 um off, passes
   until converged, then the exact run-outs for comparison.
4. Vibration through the graph (``machine_graph.run_graph_vibration``): 735 g mm imbalance at 3000 rpm,
   zero_controller against lqg_controller with a zero run-out reference (imbalance vibration only):
   defect_classifier's diagnosis of the camera's profile (the dial gauge's run-outs removed from its marks) beside
   the cutterhead's true vibration (plant).
Writes out/demo.json, out/report.md and its PNG figures; prints a summary table.
"""
import json
import math
import os
import pathlib
import subprocess
import sys
import time
import traceback

from planer_bringup import demo_report
from planer_tools.cli import OneLineArgumentParser
from planer_tools.provenance import provenance

OUT = pathlib.Path(os.environ.get("PLANER_DEMO_OUT", "out")).resolve()   # make demo: out/ of the clone
LOG = OUT / "demo.log"  # the nodes' log lines (rcutils writes them to stderr)


def step(title):
    print(f"\n== {title}", flush=True)


def surface_defect():
    step("1/4 surface simulator: 13 um once-per-revolution vibration on four knives (section 5.3)")
    args = ["planer-surface", "--knives", "4", "--radii-mm", "75", "--feed-mm-s", "200", "--rpm", "3000",
            "--revs", "3", "--vib-um", "13", "--vib-per-rev", "1", "--json", "--png", str(OUT / "surface_defect.png"),
            "--csv", str(OUT / "surface_defect.csv")]
    res = json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout)
    slivers = sorted({m["knife"] for m in res["marks"]} - set(res["visible_knives"]))
    print(f"pitch {res['pitch_mm']:.3f} mm, knives leaving marks {res['visible_knives']} of 4 "
          f"(only slivers on their flanks: {slivers or 'none'}; "
          f"no trace: {sorted(set(range(1, 5)) - {m['knife'] for m in res['marks']}) or 'none'}); "
          f"{len(res['marks'])} marks and slivers")
    print(f"{'knife':>5} {'rev':>3} {'x_mm':>8} {'width_mm':>9} {'height_um':>9}")
    for m in res["marks"][:6]:
        print(f"{m['knife']:>5} {m['rev']:>3} {m['x_mm']:>8.3f} {m['width_mm']:>9.3f} {m['height_um']:>9.3f}")
    print(f"wrote {OUT / 'surface_defect.png'}")
    return {"visible_knives": res["visible_knives"], "pitch_mm": res["pitch_mm"], "marks": len(res["marks"])}


def vibration():
    step("4/4 vibration through the graph: Table 8.7 knives, 735 g mm imbalance, 3000 rpm, 200 mm/s")
    from planer_bringup.machine_graph import run_graph_vibration

    rpm, imbalance_g_mm = 3000.0, 735.0
    results, curves = {}, {}
    for controlled in (False, True):
        label = "controlled" if controlled else "uncontrolled"
        print(f" {label}: " + ("runout_reference (zero run-outs: imbalance only) + lqg_controller" if controlled
                               else "zero_controller")
              + " with the plant, camera, pipeline and classifier (given the dial gauge's readings), lock-step "
                "over DDS")
        r = run_graph_vibration(controlled, rpm, 200.0, imbalance_g_mm, progress=True)
        curves[label] = r.pop("_curve")
        results[label] = r
        print(f"  vibration {r['front_bearing_amplitude_um']:.3f} um (once per revolution, probes), "
              f"width SD {r['width_sd_mm']:.4f} mm, Rmax {r['rmax_um']:.3f} um, knives leaving marks "
              f"{r['visible_knives']} (ground truth); camera {r['measured']['width_sd_mm']:.4f} mm, "
              f"knives {r['measured']['visible_knives']}; diagnosis "
              f"{demo_report.diagnosis_text(_rounded(r['diagnosis']))} beside the true vibration "
              f"{r['true_vibration_um']:.3f} um at the cutterhead (plant), {r['x_real_time']:.2f}x real time")
    out = {"rpm": rpm, "imbalance_g_mm": imbalance_g_mm, **results}
    demo_report.vibration_figure(curves, _rounded(out), OUT / "vibration.png")
    print(f"wrote {OUT / 'vibration.png'}")
    return out


def _rounded(obj, digits=4):
    """The summary as JSON and report show it: floats rounded once, private ("_") fields kept for figures."""
    if isinstance(obj, dict):
        return {k: (v if str(k).startswith("_") else _rounded(v, digits)) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_rounded(v, digits) for v in obj]
    if isinstance(obj, float):
        return round(obj, digits) if math.isfinite(obj) else None
    return obj


def _public(obj):
    if isinstance(obj, dict):
        return {k: _public(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, list):
        return [_public(v) for v in obj]
    return obj


def diagnosis():
    step("1/4 (cont.) planer-diagnose on the section 5.3 defect")
    args = ["planer-diagnose", str(OUT / "surface_defect.csv"), "--knives", "4", "--rpm", "3000", "--feed-mm-s", "200",
            "--radius-mm", "75", "--json", "--png", str(OUT / "diagnosis.png")]
    d = json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout)
    v = d["vibration"]
    print(f"class {v['class']}, {v['per_rev']} per revolution, amplitude {v['amplitude_um']} um "
          f"(confidence {d['confidence']}), {d['knives_leaving_marks']} of 4 knives leave marks; "
          f"wrote {OUT / 'diagnosis.png'}")
    print(" the packaged model on the held-out set (2-8 knives, 10 % roughness; defect_analysis.heldout):")
    from defect_analysis import heldout
    held = heldout.evaluate(heldout.heldout_records(), progress=lambda s: print("  " + s, flush=True))
    print("\n".join("  " + line for line in held.table().splitlines()))
    return {"defect": "13 um once per revolution", "class": v["class"], "per_rev": v["per_rev"],
            "amplitude_um": v["amplitude_um"], "confidence": d["confidence"],
            "knives_leaving_marks": d["knives_leaving_marks"], "heldout": held.summary()}


def cutting():
    step("2/4 cutting through the ROS graph: Table 8.7 cutterhead, 1000 rpm, 133 mm/s (Table 8.8)")
    from planer_bringup.machine_graph import run_graph_cutting
    out = run_graph_cutting(1000.0, seed=0, processes=False, progress=True)
    out["identification"] = out.pop("identify")["message"]
    u, c, o = out["uncompensated"], out["compensated"], out[demo_report.ORACLE]
    print(f"width SD {u['width_sd_mm']:.4f} -> {c['width_sd_mm']:.4f} mm {demo_report.COMPENSATED} (camera "
          f"{u['measured']['width_sd_mm']:.4f} -> {c['measured']['width_sd_mm']:.4f}); {demo_report.ORACLE_LABEL} "
          f"{o['width_sd_mm']:.4f} mm (camera {o['measured']['width_sd_mm']:.4f}); {out['wall_s']:.0f} s for "
          f"{out['simulated_s']:.1f} s simulated")
    return out


def secondary_loop():
    step("3/4 secondary loop through the ROS graph (runout_corrector), static run-outs 3 um off")
    from planer_bringup.machine_graph import run_graph_secondary_loop
    out = run_graph_secondary_loop(1000.0, seed=0, processes=False, progress=True)
    print(f"{'converged' if out['converged'] else 'NOT converged'} after {out['passes_run']} passes: residual "
          f"{out['final_residual_runout_um']:.3f} um, width SD {out['final_width_sd_mm']:.4f} mm "
          f"(exact run-outs {out['exact_reference']['width_sd_mm']:.4f} mm)")
    return out


def main(argv=None):
    OneLineArgumentParser(prog="planer-demo", description=__doc__.split("\n\n")[0] + " Writes into "
                          "$PLANER_DEMO_OUT (default ./out).").parse_args(argv)
    OUT.mkdir(exist_ok=True)
    print(f"node log lines and warnings go to {LOG}", flush=True)
    saved = os.dup(2)
    with open(LOG, "w") as log:
        os.dup2(log.fileno(), 2)   # fd 2: rclpy's C logger writes there, not through sys.stderr
        try:
            return _run()
        except BaseException:
            sys.stderr.flush()
            os.dup2(saved, 2)
            tail = LOG.read_text(errors="replace").splitlines()[-20:]
            print(f"demo failed; last lines of {LOG}:", *tail, sep="\n", file=sys.stderr)
            traceback.print_exc()
            return 1
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


def _table(rows) -> str:
    """Rows of (label, before, after), each column as wide as its widest cell."""
    rows = [tuple(str(c) for c in r) for r in rows]
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join(f"{a:<{w[0]}}  {b:>{w[1]}}  {c:>{w[2]}}" for a, b, c in rows)


def _run():
    started = time.monotonic()
    summary = {"surface_defect": surface_defect()}
    summary["diagnosis"] = {**diagnosis(), "visible_knives": summary["surface_defect"]["visible_knives"]}
    if summary["diagnosis"]["knives_leaving_marks"] != len(summary["diagnosis"]["visible_knives"]):
        print(f"note: planer-diagnose counts {summary['diagnosis']['knives_leaving_marks']} knives leaving marks, "
              f"the simulator {summary['diagnosis']['visible_knives']}")
    summary["cutting"] = cutting()
    summary["secondary_loop"] = secondary_loop()
    summary["vibration"] = vibration()
    summary = _rounded(summary)
    cut, loop, vib = summary["cutting"], summary["secondary_loop"], summary["vibration"]
    demo_report.surface_figure(cut, OUT / "surface_before_after.png")
    demo_report.tracking_figure(cut, OUT / "tracking_one_revolution.png")
    demo_report.secondary_loop_figure(loop, OUT / "secondary_loop.png")
    report = demo_report.write_report(summary, OUT)
    summary["demo_wall_s"] = round(time.monotonic() - started, 1)
    (OUT / "demo.json").write_text(json.dumps({**_public(summary), "provenance": provenance("make demo")}, indent=2)
                                   + "\n")
    step("summary")
    u, c, o = cut["uncompensated"], cut["compensated"], cut[demo_report.ORACLE]
    first, last = loop["passes"][0], loop["passes"][-1]
    print(_table([
        ("what (cutting: after = compensated with the dial gauge's run-outs)", "before", "after"),
        ("cutting 1000 rpm: width SD, eq. 8.2, ground truth [mm]", u["width_sd_mm"], c["width_sd_mm"]),
        ("cutting 1000 rpm: width SD, camera [mm]", u["measured"]["width_sd_mm"], c["measured"]["width_sd_mm"]),
        ("cutting 1000 rpm: R_max [um]", u["rmax_um"], c["rmax_um"]),
        (f"cutting 1000 rpm: width SD, ground truth, {demo_report.ORACLE_LABEL} [mm]", "-", o["width_sd_mm"]),
        ("secondary loop: residual run-out [um] (pass 1 / last)", first["residual_runout_um"],
         last["residual_runout_um"]),
        ("secondary loop: width SD [mm] (pass 1 / last)", first["width_sd_mm"], last["width_sd_mm"]),
        (f"vibration {vib['imbalance_g_mm']:g} g mm, {vib['rpm']:g} rpm, zero run-out reference [um]",
         vib["uncontrolled"]["front_bearing_amplitude_um"], vib["controlled"]["front_bearing_amplitude_um"]),
        ("vibration: true at the cutterhead (plant) [um]", vib["uncontrolled"]["true_vibration_um"],
         vib["controlled"]["true_vibration_um"]),
        ("vibration: diagnosed amplitude (defect_classifier) [um]",
         (vib["uncontrolled"]["diagnosis"] or {}).get("amplitude_um", "-"),
         (vib["controlled"]["diagnosis"] or {}).get("amplitude_um", "-")),
    ]))
    for label in ("uncontrolled", "controlled"):
        print(f"vibration {label}: diagnosis {demo_report.diagnosis_text(vib[label]['diagnosis'])}")
    print(f"section 5.3 defect: {summary['diagnosis']['class']}, "
          f"knives leaving marks {summary['diagnosis']['visible_knives']} (simulator), "
          f"{summary['diagnosis']['knives_leaving_marks']} of 4 (planer-diagnose)")
    held = summary["diagnosis"]["heldout"]
    print(f"held-out diagnosis, 2-8 knives: class accuracy {held['accuracy']}, "
          f"per-rev correct {held['per_rev_correct']}, amplitude within 20 % {held['amplitude_within_20_pct']}")
    print(f"wrote {report}, {OUT / 'demo.json'} and the figures in {OUT} ({summary['demo_wall_s']} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
