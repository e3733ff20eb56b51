"""The body of each docs/results.md section, rendered from its JSON: demo, bench and soak (``RENDER``).

The bench section has one renderer per benchmark of bench/run_all.py (``_BENCH``); a benchmark that failed
reads as its error, an unknown one is skipped.  Figures a run may not have read "-" (``Doc.opt``); any other
missing or mistyped key is a ``ResultsError``.  Plain Python (stdlib only), as ``results``.
"""
from __future__ import annotations

from .results_doc import Doc, ResultsError, table


# --- demo (out/demo.json, planer_bringup.demo) -------------------------------------------------------

def _demo(d: Doc) -> list[str]:
    known = [k for k in ("surface_defect", "diagnosis", "cutting", "secondary_loop", "vibration") if k in d.data]
    if not known:
        raise ResultsError(f"{d.path}: none of surface_defect, diagnosis, cutting, secondary_loop, vibration")
    out = []
    if "surface_defect" in d.data:
        s = d.get("surface_defect", kind=dict)
        out += ["### Surface simulator, section 5.3 defect", "",
                f"Knives leaving marks: {d.get('surface_defect', 'visible_knives', kind=list)}; pitch "
                f"{d.num('surface_defect', 'pitch_mm')} mm; {d.num('marks', obj=s)} marks.", ""]
    if "diagnosis" in d.data:
        g = d.get("diagnosis", kind=dict)
        out += ["### Diagnosis", "",
                f"`planer-diagnose` on the section 5.3 profile ({d.get('defect', obj=g)}): "
                f"{d.get('class', obj=g)}, {d.num('per_rev', obj=g)} per revolution, "
                f"{d.num('amplitude_um', obj=g)} um, confidence {d.num('confidence', obj=g)}.", ""]
        if "heldout" in g:
            h = d.get("diagnosis", "heldout", kind=dict)
            out += [f"Held-out set: {d.num('records', obj=h)} records, {d.num('scored', obj=h)} scored; class "
                    f"accuracy {d.num('accuracy', obj=h)}, rate correct {d.num('per_rev_correct', obj=h)}, "
                    f"amplitude within 20 % {d.num('amplitude_within_20_pct', obj=h)}.", ""]
            per_knife = d.get("diagnosis", "heldout", "per_knife", kind=dict)
            out += table(["knives", "accuracy"],
                          [[k, d.num("accuracy", obj=d.get(k, obj=per_knife, kind=dict))] for k in per_knife])
            out.append("")
    if "cutting" in d.data:
        out += _cutting(d, d.get("cutting", kind=dict))
    if "secondary_loop" in d.data:
        s = d.get("secondary_loop", kind=dict)
        passes = d.get("passes", obj=s, kind=list)
        rows = [[d.num("pass", obj=p), d.num("revision", obj=p), d.num("residual_runout_um", obj=p),
                 d.num("width_sd_mm", obj=p), d.num("measured_width_sd_mm", obj=p), d.get("update", obj=p)]
                for p in passes]
        out += [f"### Secondary loop, static run-outs {d.num('static_error_um', obj=s)} um off", ""]
        out += table(["pass", "revision", "residual run-out [um]", "width SD [mm]", "camera [mm]", "update"], rows)
        out += ["", f"Converged: {d.get('converged', obj=s)} after {d.num('passes_run', obj=s)} passes; the exact "
                    f"run-outs (oracle) give {d.num('exact_reference', 'width_sd_mm', obj=s)} mm; "
                    f"{d.num('wall_s', obj=s)} s.", ""]
    if "vibration" in d.data:
        v = d.get("vibration", kind=dict)
        rows = []
        for label, key in (("without cancellation", "uncontrolled"), ("with cancellation", "controlled")):
            o = d.get(key, obj=v, kind=dict)
            rows.append([label, d.num("front_bearing_amplitude_um", obj=o), d.num("width_sd_mm", obj=o),
                         d.num("rmax_um", obj=o), d.get("visible_knives", obj=o),
                         d.get("diagnosis", "class", obj=o)])
        out += [f"### Vibration, {d.num('imbalance_g_mm', obj=v)} g mm at {d.num('rpm', obj=v)} rpm", ""]
        ref = d.get("controlled", obj=v, kind=dict).get("runout_reference_um")
        if isinstance(ref, list):       # demo.json since the zero reference (older ones tracked Table 8.7's run-outs)
            out += [f"Imbalance vibration only: `lqg_controller` tracks a zero run-out reference ({ref} um), so the "
                    "knives' run-outs are left uncompensated on both sides (the compensated surface is the cutting "
                    "section's).", ""]
        out += table(["", "front bearing [um]", "width SD [mm]", "R_max [um]", "knives", "diagnosis"], rows)
        out.append("")
    if "demo_wall_s" in d.data:
        out += [f"The whole demo: {d.num('demo_wall_s')} s.", ""]
    return out


# the cut keys of planer_bringup.cutting (not imported: it needs numpy) and demo_report's labels for them
ORACLE = "compensated_exact_runouts_oracle"
COMPENSATED_LABEL = "compensated (dial-gauge run-outs)"
ORACLE_LABEL = "exact run-outs (oracle)"


def _cutting(d: Doc, c) -> list[str]:
    """The cutting table: uncompensated, compensated with the dial gauge's run-outs and, beside it and named so,
    the oracle (the plant's exact run-outs entered).  A demo.json from before the dial gauge has no oracle row;
    its ``static_runout_um`` were the plant's exact run-outs, so its compensated row is named the oracle."""
    rows_of = [("uncompensated", "uncompensated")]
    notes = []
    if ORACLE in c:
        rows_of += [(COMPENSATED_LABEL, "compensated"), (ORACLE_LABEL, ORACLE)]
    elif "static_runout_um" in c:
        rows_of.append((f"compensated, {ORACLE_LABEL}", "compensated"))
        notes.append(f"This `demo.json` is from before the dial gauge: `runout_reference` was given the plant's "
                     f"exact run-outs ({d.get('static_runout_um', obj=c)} um, `static_runout_um`), so its "
                     "compensated figure is the oracle's; there is no dial-gauge figure.")
    else:
        rows_of.append(("compensated", "compensated"))
    if "static_measurement" in c:
        st = d.get("static_measurement", obj=c, kind=dict)
        notes.append(f"Static run-outs: a {d.get('instrument', obj=st)} ({d.num('resolution_um', obj=st)} um "
                     f"graduation, +-{d.num('error_um', obj=st)} um setting error, seed {d.num('seed', obj=st)}) "
                     f"reads {d.get('measured_runout_um', obj=st)} um for the true {d.get('true_runout_um', obj=st)} "
                     f"um; \"{COMPENSATED_LABEL}\" is cut with these readings. \"{ORACLE_LABEL}\" is the same "
                     f"graph afterwards with the plant's exact run-outs entered (`{ORACLE}`): no measurement gives "
                     "them, so it is no result of the machine but what the secondary loop can still gain.")
    rows = []
    for label, key in rows_of:
        o = d.get(key, obj=c, kind=dict)
        rows.append([label, d.num("width_sd_mm", obj=o), d.num("measured", "width_sd_mm", obj=o),
                     d.num("rmax_um", obj=o), d.num("measured", "rmax_um", obj=o),
                     f"{d.num('marks', obj=o)} / {d.num('expected_marks', obj=o)}"])
    out = [f"### Cutting through the graph ({d.get('graph', obj=c)}), {d.num('rpm', obj=c)} rpm, "
           f"{d.num('feed_mm_s', obj=c)} mm/s", "",
           f"Identification: {d.get('identification', obj=c)}.", ""]
    for note in notes:
        out += [note, ""]
    out += table(["", "width SD, eq. 8.2 [mm]", "camera [mm]", "R_max [um]", "camera [um]", "marks"], rows)
    if "thesis" in c:
        t = d.get("thesis", obj=c, kind=dict)
        out += ["", f"Thesis Table {d.get('table', obj=t)}: {d.num('uncompensated_sd_mm', obj=t)} / "
                    f"{d.num('compensated_sd_mm', obj=t)} mm (steamed beech)."]
    return out + ["", f"{d.num('simulated_s', obj=c)} s simulated in {d.num('wall_s', obj=c)} s.", ""]


# --- bench (out/bench.json, bench/run_all.py) --------------------------------------------------------

def _bench(d: Doc) -> list[str]:
    out = []
    for name, doc in d.data.items():
        if isinstance(doc, dict) and "error" in doc:
            out += [f"### {name}", "", f"Failed: {doc['error']}.", ""]
            continue
        render = _BENCH.get(name)
        if render is None:
            continue
        out += [f"### {name}", ""] + render(d, d.get(name, kind=dict)) + [""]
    if not out:
        raise ResultsError(f"{d.path}: no known benchmark (known: {', '.join(_BENCH)})")
    return out


def _b_controller(d, b):
    rows = [[case, d.num("p50_us", obj=c), d.num("p99_us", obj=c), d.num("max_us", obj=c)]
            for case, c in d.get("cases", obj=b, kind=dict).items()]
    rows += [[f"baseline: {case}", d.num("p50_us", obj=c), d.num("p99_us", obj=c), d.num("max_us", obj=c)]
             for case, c in d.get("baselines", obj=b, kind=dict).items()]
    return [f"`{d.get('benchmark', obj=b)}`, {d.get('unit', obj=b)}.", ""] + table(
        ["case", "p50 [us]", "p99 [us]", "max [us]"], rows)


def _b_controller_node(d, b):
    rows = [[d.num("processes", obj=r), d.opt("p50_us", obj=r), d.opt("p99_us", obj=r), d.opt("max_us", obj=r),
             f"{d.opt('missed_deadlines', obj=r)} of {d.opt('samples', obj=r)}"]
            for r in d.get("node_latency", obj=b, kind=list)]
    return ["Sample-to-command latency through `lqg_controller`, 1 kHz real time.", ""] + table(
        ["processes", "p50 [us]", "p99 [us]", "max [us]", "missed deadlines"], rows)


def _b_diagnosis(d, b):
    return [f"{d.get('case', obj=b)}: {d.num('diagnoses_per_s', obj=b)} diagnoses/s (EMD alone "
            f"{d.num('emd_alone_per_s', obj=b)}/s, surface simulation {d.num('simulate_surface_per_s', obj=b)}/s); "
            f"training set of {d.num('training_records', obj=b)} records generated in "
            f"{d.num('training_generate_s', obj=b)} s, trained in {d.num('training_train_s', obj=b)} s."]


def _b_plant_loop(d, b):
    rows = [[d.num("control_rate_hz", obj=r), d.num("processes", obj=r), d.num("round_trips_per_s", obj=r),
             d.num("x_real_time", obj=r), d.num("round_trip_us", obj=r), d.num("missed", obj=r)]
            for r in d.get("lockstep", obj=b, kind=list)]
    core = [f"{d.num('control_rate_hz', obj=r)} Hz: {d.num('steps_per_s', obj=r)} steps/s "
            f"({d.num('x_real_time', obj=r)}x real time)" for r in d.get("plant_core", obj=b, kind=list)]
    return ["Lock-step round trips `spindle_plant` <-> `zero_controller`.", ""] + table(
        ["rate [Hz]", "processes", "round trips/s", "x real time", "round trip [us]", "missed"], rows) + [
        "", "Plant core alone: " + "; ".join(core) + "."]


def _b_surface(d, b):
    s = d.get("surface", obj=b, kind=dict)
    base = d.get("baseline", obj=s, kind=dict)
    return [f"{d.num('profiles_per_s', obj=s)} profiles/s at {d.num('points_per_path', obj=s)} points per path "
            f"(height error {d.num('height_error_um', obj=s)} um, target {d.num('target_height_error_um', obj=s)} "
            f"um); dense sampling (eq. 3.26) needs {d.num('points_per_path', obj=base)} points per path for "
            f"{d.num('height_error_um', obj=base)} um at {d.num('profiles_per_s', obj=base)} profiles/s: "
            f"{d.num('speedup_vs_baseline_at_target', obj=s)}x faster at the target accuracy."]


def _b_vision(d, b):
    base = d.get("baseline", obj=b, kind=dict)
    out = [f"{d.num('pairs_per_s', obj=b)} pairs/s ({d.num('x_real_time', obj=b)}x real time; with marks "
           f"{d.num('pairs_per_s_with_marks', obj=b)}/s, {d.num('x_real_time_with_marks', obj=b)}x; aim "
           f"{d.num('aim_x_real_time', obj=b)}x); full remap {d.num('pairs_per_s_full_remap', obj=b)} pairs/s; "
           f"one undistortion {d.num('undistort_frames_per_s', obj=base)} frames/s."]
    fast = b.get("fast_setups")
    if isinstance(fast, list) and fast:
        rows = [[d.get("setup", obj=f, kind=str), " x ".join(str(v) for v in f.get("frame_px", [])),
                 d.num("speed_mm_s", obj=f), d.num("fps", obj=f), d.num("pairs_per_s", obj=f),
                 d.num("pairs_per_s_with_marks", obj=f), d.num("x_real_time", obj=f),
                 d.num("x_real_time_with_marks", obj=f)] for f in fast]
        out += ["", "Fast set-ups (`vision_ps.camera_setup.NAMED_SETUPS`) at their region of interest, against "
                "their frame rate (each frame pairs with the one before: a pair per frame).", ""]
        out += table(["set-up", "frame [px]", "feed [mm/s]", "fps", "pairs/s", "with marks", "x fps",
                       "with marks, x fps"], rows)
    return out


def _b_realtime(d, b):
    """bench/bench_realtime.py: each scenario's real-time runs against its lock-step figure."""
    def row(label, figure, lockstep, r):
        dl = d.get("deadline", obj=r, kind=dict)
        prio = r.get("rt_priority") if isinstance(r, dict) else None
        return [label, d.num("horizon_samples", obj=r), d.num("load_processes", obj=r),
                f"RR {prio}" if prio else "default", figure,
                d.opt(figure, obj=r), lockstep, d.opt("predicted_fraction", obj=dl),
                f"{d.opt('driver_watchdog_trips', obj=dl)} + {d.opt('controller_watchdog_trips', obj=dl)}"]
    rows = []
    for scenario, s in d.get("scenarios", obj=b, kind=dict).items():
        figure = d.get("figure", obj=s, kind=str)
        lockstep = d.opt("lockstep", figure, obj=s)
        rows += [row(scenario, figure, lockstep, r) for r in d.get("realtime", obj=s, kind=dict).values()]
    ident = b.get("realtime_identify_load_2")
    if isinstance(ident, dict):
        r = d.get("realtime_identify_load_2", obj=b, kind=dict)
        rows.append(row(f"tracking, Identify in real time (fit {d.opt('realtime_fit_pct', obj=r)} %, lock-step "
                        f"{d.opt('lockstep_fit_pct', obj=r)} %)", "average_error_pct", "-", r))
    return [f"Real time across processes at {d.opt('rpm', obj=b)} rpm ({b.get('preset', '-')} preset), against "
            "the lock-step figure (medians over the plant seeds; lock-step on the same seeds); predicted fraction "
            "and trips (driver + controller watchdog) over the settle and measure windows.", ""] + table(
        ["scenario", "horizon", "load", "scheduling", "figure", "real time", "lock-step", "predicted fraction",
         "trips"], rows)


_BENCH = {"controller": _b_controller, "controller_node": _b_controller_node, "diagnosis": _b_diagnosis,
          "plant_loop": _b_plant_loop, "realtime": _b_realtime, "surface": _b_surface, "vision": _b_vision}


# --- soak (out/soak.json, bench/soak.py) -------------------------------------------------------------

def _soak(d: Doc) -> list[str]:
    s = d.get("soak", kind=dict)
    out = _soak_run(d, s, "closed loop")
    base = s.get("baseline_horizon_0")
    if isinstance(base, dict):
        out += [""] + _soak_run(d, d.get("baseline_horizon_0", obj=s, kind=dict), "baseline")
        ratio = s.get("ratio_to_baseline_per_minute")
        if isinstance(ratio, dict):
            r = d.get("ratio_to_baseline_per_minute", obj=s, kind=dict)
            x = {k: d.opt(k, obj=r) + ("x" if d.opt(k, obj=r) != "-" else "")
                 for k in ("watchdog_trips", "driver_watchdog_trips", "zero_periods")}
            out += ["", f"Per minute against the baseline: controller watchdog trips {x['watchdog_trips']}, driver "
                        f"watchdog trips {x['driver_watchdog_trips']}, zero periods {x['zero_periods']}."]
    if isinstance(s.get("default_policy"), dict):
        out += [""] + _soak_run(d, d.get("default_policy", obj=s, kind=dict), "default policy")
    if isinstance(s.get("graph_memory"), dict):
        out += [""] + _graph_memory(d, d.get("graph_memory", obj=s, kind=dict))
    return out


def _graph_memory(d: Doc, m) -> list[str]:
    bars = d.get("bars", obj=m, kind=dict)
    rows = []
    for name, n in d.get("nodes", obj=m, kind=dict).items():
        rows.append([f"`{name}`", d.opt("rss_mb_first_minute", obj=n), d.opt("rss_mb_peak", obj=n),
                     d.opt("rss_mb_last", obj=n), d.opt("growth_pct_after_first_minute", obj=n),
                     "yes" if d.get("within_bars", obj=n) else "**no**"])
    return ([f"Resident memory of each node of the launched machine graph over {d.num('minutes', obj=m)} min "
             f"(one process per node; bars: at most {d.num('max_node_rss_mb', obj=bars)} MB, growth after the "
             f"first minute at most {d.num('max_growth_pct_after_first_minute', obj=bars)} %):", ""]
            + table(["node", "RSS after 1 min [MB]", "peak [MB]", "last [MB]", "growth after 1 min [%]",
                      "within the bars"], rows))


def _policy(priority) -> str:
    if not isinstance(priority, int) or isinstance(priority, bool):
        return "-"
    return f"SCHED_RR {priority}" if priority else "the default policy"


def _soak_run(d: Doc, s, label: str) -> list[str]:
    """One soak run (bench/soak.py): its totals and a row per window; figures a window lacks read "-"."""
    rows = [[d.num("t_end_s", obj=w), d.opt("samples", obj=w), d.opt("fresh", obj=w), d.opt("predicted", obj=w),
             d.opt("held", obj=w), d.opt("zero", obj=w), d.opt("driver_watchdog_trips", obj=w),
             d.opt("watchdog_trips", obj=w), d.opt("rearms", obj=w), d.opt("p50_us", obj=w), d.opt("p99_us", obj=w),
             d.opt("rss_mb_plant", obj=w), d.opt("rss_mb_controller", obj=w)]
            for w in d.get("windows", obj=s, kind=list)]
    return [f"{label.capitalize()}: {d.num('minutes', obj=s)} min at 1 kHz real time, horizon "
            f"{d.opt('horizon_samples', obj=s)} samples, {d.opt('load_processes', obj=s)} load processes, plant "
            f"and controller at {_policy(s.get('rt_priority'))}: "
            f"{d.opt('samples_total', obj=s)} periods, predicted fraction {d.opt('predicted_fraction', obj=s)}, "
            f"{d.opt('zero_total', obj=s)} zero; watchdog trips {d.opt('driver_watchdog_trips_total', obj=s)} "
            f"driver + {d.opt('watchdog_trips_total', obj=s)} controller, {d.opt('rearms_total', obj=s)} re-arms; "
            f"tracking at least {d.opt('tracking_fraction_min', obj=s)} of each window; RSS growth "
            f"{d.opt('rss_growth_mb_plant', obj=s)} MB plant, {d.opt('rss_growth_mb_controller', obj=s)} MB "
            "controller.", ""] + table(
        ["t [s]", "samples", "fresh", "predicted", "held", "zero", "driver trips", "controller trips", "re-arms",
         "p50 [us]", "p99 [us]", "RSS plant [MB]", "RSS controller [MB]"], rows)


RENDER = {"demo": _demo, "bench": _bench, "soak": _soak}
