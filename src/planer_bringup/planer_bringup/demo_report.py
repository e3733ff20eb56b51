"""Figures and out/report.md for `make demo`.

Every number written into the report is taken from the summary dict that `planer-demo` (`make demo`) writes to
out/demo.json (rounded there once, printed here with ``str``), so the two always agree.
"""
from __future__ import annotations

import pathlib

import numpy as np

from .cutting import ORACLE            # "compensated_exact_runouts_oracle": the cut with the plant's exact run-outs

COMPENSATED = "compensated (dial-gauge run-outs)"
ORACLE_LABEL = "exact run-outs (oracle)"
LABELS = {"uncompensated": "uncompensated", "compensated": COMPENSATED, ORACLE: ORACLE_LABEL}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _legend_beside(ax, **kw) -> None:
    """Legend to the right of the axes, never over the curves."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8, **kw)


def surface_figure(cut: dict, path: pathlib.Path) -> None:
    """Ground truth and camera over the same three revolutions, before and after compensation."""
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(12, 7), sharey=True)
    for ax, key in zip(axes, ("uncompensated", "compensated")):
        o = cut[key]
        xt, ht = o["_profile"]
        xm, hm = o["measured"]["_profile"]
        x0 = xt[0] if len(xt) else 0.0
        ax.plot(np.asarray(xt) - x0, ht, "k-", lw=1, label="ground truth (plant, ECAT)")
        if len(xm):
            ax.plot(np.asarray(xm) - x0, hm, "c--", lw=1, label="camera (dps_pipeline)")
        ax.set_title(f"{LABELS[key]}: width SD {o['width_sd_mm']} mm (camera {o['measured']['width_sd_mm']} mm), "
                     f"knives {o['visible_knives']}", fontsize=10)
        ax.set_ylabel("height [um]")
        ax.grid(True, alpha=0.3)
        _legend_beside(ax)
    axes[1].set_xlabel("workpiece x from the start of the three revolutions [mm]")
    fig.suptitle(f"Table 8.7 cutterhead, {cut['rpm']} rpm, {cut['feed_mm_s']} mm/s: surface before and after")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def tracking_figure(cut: dict, path: pathlib.Path) -> None:
    """Front-bearing position (probes, eq. 6.1) against the run-out reference over one revolution."""
    plt = _plt()
    rev = cut["_one_revolution"]
    fig, ax = plt.subplots(figsize=(12, 4.5))
    ax.plot(rev["angle_deg"], rev["reference_um"], "k--", lw=1.2, label="reference (front bearing, eq. 7.1-7.6)")
    ax.plot(rev["angle_deg"], rev["position_um"], "b.", ms=3, label="spindle position (eddy-current probes)")
    ax.set_xlabel("spindle angle from the index [deg]")
    ax.set_ylabel("vertical position at the front bearing [um]")
    ax.set_title(f"one revolution at {cut['rpm']} rpm, {COMPENSATED}; controller rms error "
                 f"{cut['compensated']['controller']['rms_tracking_error_um']} um")
    ax.grid(True, alpha=0.3)
    _legend_beside(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def secondary_loop_figure(loop: dict, path: pathlib.Path) -> None:
    """Each knife's reference per pass against its true run-out, and the residual."""
    plt = _plt()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    passes = loop["passes"]
    k = [p["pass"] for p in passes]
    for i, true in enumerate(loop["true_runout_um"]):
        line, = ax1.plot(k, [p["reference_um"][i] for p in passes], "o-", label=f"knife {i + 1} reference")
        ax1.axhline(true, color=line.get_color(), ls=":", lw=1)
    ax1.set_ylabel("run-out reference [um]")
    ax1.set_title(f"secondary loop: static run-outs with +-{loop['static_error_um']} um error; dotted = true")
    _legend_beside(ax1)
    ax2.semilogy(k, [max(p["residual_runout_um"], 1e-3) for p in passes], "bo-", label="max |true - reference|")
    ax2.axhline(1.0, color="r", ls="--", lw=0.8, label="bar 1 um")
    ax2.axhline(0.5, color="g", ls=":", lw=0.8, label="goal 0.5 um")
    ax2.set_ylabel("residual run-out [um]")
    ax2.set_xlabel("pass (the reference the pass was cut with)")
    ax2.set_xticks(k)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    _legend_beside(ax2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def vibration_figure(curves: dict, vib: dict, path: pathlib.Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(12, 4.5))
    for label, (angle, vertical) in curves.items():
        ax.plot(angle, vertical, ".", ms=2,
                label=f"{label}: once-per-revolution\namplitude {vib[label]['front_bearing_amplitude_um']} um")
    ax.set_xlabel("spindle angle from the index [deg]")
    ax.set_ylabel("front-bearing vertical, mean removed [um]")
    ax.set_title(f"{vib['imbalance_g_mm']} g mm imbalance at {vib['rpm']} rpm: without and with cancellation")
    ax.grid(True, alpha=0.3)
    _legend_beside(ax, markerscale=4)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _row(*cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def diagnosis_text(d) -> str:
    """Class, oscillations per revolution, amplitude and confidence as the summary holds them (rounded once
    there: the report's number is the JSON's); a field the diagnosis lacks is left out."""
    if not d:
        return "no diagnosis"
    parts = [str(d["class"])]
    if d.get("oscillations_per_rev") is not None:
        parts.append(f"{d['oscillations_per_rev']} per rev")
    parts.append(f"{d['amplitude_um']} um")
    if d.get("confidence") is not None:
        parts.append(f"confidence {d['confidence']}")
    if d.get("detection_limit_um") is not None:
        parts.append(f"detection limit {d['detection_limit_um']} um")
    return ", ".join(parts)


def _caveats(d) -> list:
    """The classifier's own notes on what it could not separate in this profile, its detection limit's and the
    probes' findings."""
    return [n for n in (d or {}).get("notes", []) if any(w in n for w in ("cannot", "only", "detection limit",
                                                                         "contradict"))]


def write_report(s: dict, out: pathlib.Path) -> pathlib.Path:
    cut, loop, vib, diag = s["cutting"], s["secondary_loop"], s["vibration"], s["diagnosis"]
    u, c, o = cut["uncompensated"], cut["compensated"], cut[ORACLE]
    st = cut["static_measurement"]
    lines = [
        "# The active planing machine: demo report",
        "",
        "Written by `make demo` from the run it just made; every number here is in `out/demo.json`.",
        "Every node of the graph ran: " + ", ".join(f"`{n}`" for n in cut["nodes"]) + " (and `runout_corrector` "
        "for the secondary loop); the figures come from their topics.",
        "",
        f"## Cutting (Table 8.7 cutterhead, {cut['rpm']} rpm, {cut['feed_mm_s']} mm/s, {cut['pitch_mm']} mm pitch)",
        "",
        f"Identification through `Identify`: {cut['identification']}.",
        "",
        f"Static run-outs: a {st['instrument']} ({st['resolution_um']} um graduation, +-{st['error_um']} um setting "
        f"error, seed {st['seed']}) reads {st['measured_runout_um']} um for the true {st['true_runout_um']} um "
        "(relative to the reference knife); the compensated cut tracks these readings. The oracle is the same graph "
        "afterwards with the plant's exact run-outs entered (a `runout_reference` parameter change; "
        f"`{ORACLE}` in `out/demo.json`): no measurement gives them, so it is no result of the machine but what "
        "the secondary loop can still gain.",
        "",
        _row("", "uncompensated", COMPENSATED, ORACLE_LABEL, "thesis (Table 8.8)"),
        _row("---", "---", "---", "---", "---"),
        _row("width SD, eq. 8.2, ground truth [mm]", u["width_sd_mm"], c["width_sd_mm"], o["width_sd_mm"],
             f"{cut['thesis']['uncompensated_sd_mm']} / {cut['thesis']['compensated_sd_mm']}"),
        _row("width SD, camera [mm]", u["measured"]["width_sd_mm"], c["measured"]["width_sd_mm"],
             o["measured"]["width_sd_mm"], ""),
        _row("R_max, ground truth [um]", u["rmax_um"], c["rmax_um"], o["rmax_um"],
             f"{cut['thesis']['uncompensated_rmax_um']} / {cut['thesis']['compensated_rmax_um']}"),
        _row("knives leaving marks (ground truth / camera)",
             f"{u['visible_knives']} / {u['measured']['visible_knives']}",
             f"{c['visible_knives']} / {c['measured']['visible_knives']}",
             f"{o['visible_knives']} / {o['measured']['visible_knives']}", ""),
        "",
        "The thesis measured 1.26 mm uncompensated on steamed beech, where knife 2 vanished; the cutting",
        "kinematics of these run-outs alone give the value above with every knife visible (no effect was",
        "added to imitate the wood).",
        "",
        "![surface before and after](surface_before_after.png)",
        "",
        "![spindle against reference](tracking_one_revolution.png)",
        "",
        f"## Secondary loop ({loop['rpm']} rpm; static run-outs measured with +-{loop['static_error_um']} um error)",
        "",
        _row("pass", "reference revision", "reference [um]", "estimate [um]", "residual run-out [um]",
             "width SD [mm]", "update"),
        _row("---", "---", "---", "---", "---", "---", "---"),
    ]
    for p in loop["passes"]:
        lines.append(_row(p["pass"], p["revision"], p["reference_um"], p["estimate_um"], p["residual_runout_um"],
                          p["width_sd_mm"], p["update"]))
    lines += [
        "",
        f"Converged: {loop['converged']} after {loop['passes_run']} passes; with the exact run-outs the same graph "
        f"cuts {loop['exact_reference']['width_sd_mm']} mm (final pass {loop['final_width_sd_mm']} mm).",
        "",
        "![run-out estimates per pass](secondary_loop.png)",
        "",
        f"## Vibration ({vib['imbalance_g_mm']} g mm imbalance, {vib['rpm']} rpm)",
        "",
        _row("", "without cancellation", "with cancellation"),
        _row("---", "---", "---"),
        _row("once-per-revolution amplitude at the front bearing (probes) [um]",
             vib["uncontrolled"]["front_bearing_amplitude_um"], vib["controlled"]["front_bearing_amplitude_um"]),
        _row("width SD, eq. 8.2, ground truth [mm]", vib["uncontrolled"]["width_sd_mm"],
             vib["controlled"]["width_sd_mm"]),
        _row("knives leaving marks (ground truth)", vib["uncontrolled"]["visible_knives"],
             vib["controlled"]["visible_knives"]),
        _row("defect_classifier on the camera's profile of the stretch",
             diagnosis_text(vib["uncontrolled"]["diagnosis"]), diagnosis_text(vib["controlled"]["diagnosis"])),
        _row("true vibration at the cutterhead over that stretch, once per revolution (plant's ground truth) [um]",
             vib["uncontrolled"].get("true_vibration_um", "-"), vib["controlled"].get("true_vibration_um", "-")),
        "",
        "Imbalance vibration only, as the lock-step `imbalance` scenario: `runout_reference` gives `lqg_controller` "
        f"a zero run-out reference ({vib['controlled']['runout_reference_um']} um), so both sides leave the",
        f"knives' run-outs (Table 8.7: {vib['controlled']['true_runout_um']} um) uncompensated and the table "
        "compares the imbalance cancellation alone; the compensated surface is the cutting section's.",
        "The camera sees the run-outs and the imbalance in one surface (with cancellation, the run-outs alone). An",
        "integer number of oscillations per revolution gives every knife a fixed offset, so on the surface alone the",
        "two look alike; the classifier is given the dial gauge's readings "
        f"({vib['controlled'].get('static_measurement', {}).get('measured_runout_um', '-')} um) apart from the",
        "controller's reference and removes them from the marks before diagnosing. What the gauge's error (+-"
        f"{vib['controlled'].get('static_measurement', {}).get('max_error_um', '-')} um per knife) can leave on the",
        "marks is its detection limit: a pattern below it is diagnosed none (docs/diagnosis.md). Its notes:",
        *[f"- {n}" for n in sorted(set(_caveats(vib["uncontrolled"]["diagnosis"])
                                       + _caveats(vib["controlled"]["diagnosis"])))],
        "",
        "![vibration](vibration.png)",
        "",
        f"## Diagnosis (section 5.3 defect: {diag['defect']})",
        "",
        f"`planer-diagnose`: class {diag['class']}, {diag['per_rev']} oscillations per revolution, amplitude "
        f"{diag['amplitude_um']} um, confidence {diag['confidence']}; knives leaving marks "
        f"{diag['visible_knives']} (surface simulator), {diag['knives_leaving_marks']} of 4 (planer-diagnose).",
        "",
        "![diagnosis](diagnosis.png)",
        "",
    ]
    held = diag["heldout"]
    lines += [
        f"The packaged model on the held-out set (`python -m defect_analysis.heldout`: {held['scored']} records "
        f"scored, {held['borderline_not_scored']} borderline not scored): class accuracy {held['accuracy']}, "
        f"oscillations per revolution correct in {held['per_rev_correct']}, amplitude within 20 % in "
        f"{held['amplitude_within_20_pct']} of {held['vibration_records']} vibration records. Confusion per knife "
        "count: each cell counts the records of one true class diagnosed as " + " / ".join(held["classes"]) + ".",
        "",
        _row("knives", "accuracy", *(f"truth {c}" for c in held["classes"])),
        _row(*["---"] * (2 + len(held["classes"]))),
    ]
    for n, cell in held["per_knife"].items():
        lines.append(_row(n, cell["accuracy"], *(" / ".join(str(v) for v in row)
                                                   for row in cell["confusion_truth_by_diagnosed"])))
    lines.append("")
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
