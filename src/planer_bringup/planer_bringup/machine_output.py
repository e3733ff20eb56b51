"""What ``planer-machine`` prints and draws: the one-line summary per run, the JSON and the ``--png`` figures.

The JSON is the runs' result dicts made JSON-safe (``clean``): keys starting with ``_`` are the records the
figures draw from and stay out, NaN becomes null.  The figures are drawn with matplotlib's Agg backend,
imported only when a figure is asked for.
"""
from __future__ import annotations

import math

from .machine_args import CUTTING


def clean(obj):
    """JSON-safe copy without the private record fields; NaN -> null."""
    if isinstance(obj, dict):
        return {k: clean(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [clean(v) for v in obj]
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if hasattr(obj, "item"):
        return clean(obj.item())
    return obj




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


def realtime_summary(args, out) -> str:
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
    clock = "real time" if out.get("realtime", True) else "lock-step"
    where = "processes" if out.get("processes", True) else "one process"
    return (f"{s} {out['rpm']:g} rpm {clock}, {where} ({out['preset']}, horizon {out['horizon_samples']}, load "
            f"{out['load_processes']}): {figure}; {d.get('samples', 0)} samples ({parts}), watchdog trips "
            f"{d['watchdog_trips']} (driver {d['driver_watchdog_trips']}, controller "
            f"{d['controller_watchdog_trips']}), re-arms {d['rearms']}")


def _preset_label(out) -> str:
    ps = out.get("plant_seed")
    return f"{out['preset']} plant {ps}" if out.get("preset") == "family" and ps is not None else out["preset"]


def summary(args, out) -> str:
    s = args.scenario
    if "deadline" in out:                  # through the graph's driver: real time or lock-step
        return realtime_summary(args, out)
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


def plot(args, out, path):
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


def family_lines(args, doc) -> list[str]:
    """The --plant-seeds summary: worst and median over the family plants, this controller and the thesis'."""
    summ = doc["summary"]
    unit = "%"
    lines = []
    for name, label in (("controller", "this controller (LQG + harmonic learning)"),
                        ("thesis_structure", "thesis-structure LQG (no learning, no feedforward)")):
        st = summ[name]
        per = ", ".join(f"{rpm} rpm worst {v['worst']:.2f} median {v['median']:.2f}"
                        for rpm, v in st["per_rpm"].items())
        lines.append(f"{args.scenario} over family plants {args.plant_seeds} ({summ['figure']}), {label}: worst "
                     f"{st['worst']:.2f} {unit} (plant {st['worst_plant_seed']}, {st['worst_rpm']:g} rpm), median "
                     f"{st['median']:.2f} {unit}; {per}; bar {summ['bar']:g} {unit}: "
                     f"{'met' if st['meets_bar'] else 'not met'}")
    return lines
