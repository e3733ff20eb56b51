"""Synthetic training set from the surface simulator and the packaged network (section 5.4.3).

The thesis trained on 600 simulated records; here every record is a random machine and
defect drawn from a seeded generator, simulated with ``plant_sim.ecat`` (ECAT, chapter 3),
sampled every 0.01 mm, given Gaussian roughness (Figure 5.23) and put through exactly the
analysis ``diagnose`` uses (filter, EMD, envelopes, 3x3 PCA).  Labels are what the marks can
show (``observable_vibration``: the sampling theorem at N samples per revolution), not the
simulated cause: twice per revolution on three knives is labelled once per revolution,
and records whose visible amplitude is under 1 um are left out of the training set.

Command: ``python -m defect_analysis.training --seed S --out PATH [--records N]``
regenerates the model file (default: the packaged models/competitive_v1.json).
"""
from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass

import numpy as np

from planer_tools.cli import OneLineArgumentParser, fail

from .competitive import FORMAT_VERSION, NetworkBank
from .diagnosis import DEFAULT_MODEL_PATH
from .profile_analysis import PER_REV, Analysis, DiagnosisInputError, analyse_profile, observable_vibration

__all__ = ["KNIVES", "Record", "RANGES", "generate_records", "main", "observable_class",
           "record_profile", "train"]

KNIVES = tuple(range(2, 11))
RANGES = {  # what the generator draws from (uniformly)
    "pitch_mm": (1.0, 3.0), "rpm": (2500.0, 6000.0), "radius_mm": (50.0, 80.0),
    "amplitude_um": (1.0, 8.0), "psi_rad": (-math.pi, math.pi), "revs": (4, 8),
    "noise_fraction": (0.0, 0.15),  # roughness sigma / ideal mark height
}
SPACING_MM = 0.01
MIN_TRAIN_AMPLITUDE_UM = 1.0
_CLASS_OF_RATE = {0.5: "once_per_two_revs", 1.0: "once_per_rev", 2.0: "twice_per_rev"}
DEFAULT_RECORDS = 720
DEFAULT_SEED = 1  # the packaged model
MIN_RECORDS = len(KNIVES) * (1 + len(PER_REV))  # one per knife count and class
NETWORK = {"nodes_per_class": 3, "learning_rate": 0.1, "epochs": 300}


def _ecat():
    try:
        from plant_sim import ecat
    except ImportError as exc:  # pragma: no cover - depends on the workspace
        raise ImportError("plant_sim is needed to generate training data "
                          "(source the workspace or add src/plant_sim to PYTHONPATH)") from exc
    return ecat


@dataclass(frozen=True)
class Record:
    knives: int
    rpm: float
    feed_mm_s: float
    radius_mm: float
    per_rev: float  # simulated vibration (0: none)
    amplitude_um: float
    psi_rad: float
    revs: int
    noise_um: float
    seed: int  # of the noise

    @property
    def nominal_class(self) -> str:
        return "none" if self.amplitude_um == 0 else _CLASS_OF_RATE[self.per_rev]


def observable_class(rec: Record, surface=None, threshold_um: float = 0.5) -> tuple[str, float, float]:
    """(class, rate, amplitude) that the marks of this record can show.

    Rate: the simulated rate folded by sampling at N lowest points per revolution
    (``observable_vibration``).  Amplitude: a least-squares sinusoid at that rate through the
    exact lowest points of the simulated marks (their pass index gives the sample time), so
    knives whose marks are cut away (section 5.3) count as missing samples; without the
    surface, the sampling-theorem amplitude.  Below ``threshold_um`` the class is "none".
    """
    if rec.amplitude_um == 0:
        return "none", 0.0, 0.0
    rate, amp = observable_vibration(rec.knives, rec.per_rev, rec.amplitude_um, rec.psi_rad)
    if rate > 0 and surface is not None:
        table = surface.marks
        j = table.revolution * rec.knives + table.knife
        phase = 2 * math.pi * rec.per_rev * j / rec.knives
        design = np.column_stack((np.cos(phase), np.sin(phase), np.ones_like(phase)))
        if j.size >= 4:
            coef, *_ = np.linalg.lstsq(design, table.bottom_um, rcond=1e-9)
            amp = float(math.hypot(coef[0], coef[1]))
        else:
            amp = 0.0
    if amp < threshold_um or rate == 0:
        return "none", rate, amp
    return _CLASS_OF_RATE[min(_CLASS_OF_RATE, key=lambda r: abs(r - rate))], rate, amp


def draw_record(rng: np.random.Generator, knives: int, vib_class: str, **fixed) -> Record:
    """One random machine for ``knives`` and ``vib_class`` (fixed= overrides any field)."""
    lo, hi = RANGES["pitch_mm"]
    pitch = rng.uniform(lo, hi)
    rpm = rng.uniform(*RANGES["rpm"])
    radius = rng.uniform(*RANGES["radius_mm"])
    amp = 0.0 if vib_class == "none" else rng.uniform(*RANGES["amplitude_um"])
    psi = rng.uniform(*RANGES["psi_rad"])
    revs = int(rng.integers(RANGES["revs"][0], RANGES["revs"][1] + 1))
    ideal_um = (pitch * pitch / 8 / radius) * 1e3  # eq. 3.2 for p << R
    noise = rng.uniform(*RANGES["noise_fraction"]) * ideal_um
    values = dict(knives=knives, rpm=rpm, feed_mm_s=pitch * knives * rpm / 60, radius_mm=radius,
                  per_rev=PER_REV.get(vib_class, 1.0), amplitude_um=amp, psi_rad=psi, revs=revs,
                  noise_um=noise, seed=int(rng.integers(2**31)))
    values.update(fixed)
    return Record(**values)


def simulate_record(rec: Record):
    """The simulated surface of a record (ECAT, exact marks)."""
    ecat = _ecat()
    params = ecat.CuttingParams((rec.radius_mm,) * rec.knives, rec.feed_mm_s, rec.rpm,
                                rec.amplitude_um, rec.per_rev, rec.psi_rad)
    return ecat.simulate_surface(params, revs=rec.revs, check=False)


def record_profile(rec: Record, spacing_mm: float = SPACING_MM, surface=None):
    """Simulated, uniformly sampled, noisy profile of a record: x_mm, height_um."""
    surface = simulate_record(rec) if surface is None else surface
    x, z = _ecat().resample_uniform(surface, spacing_mm, exact=False)
    noise = np.random.default_rng(rec.seed).normal(0.0, rec.noise_um, z.size) if rec.noise_um else 0.0
    return x, z + noise


def generate_records(seed: int, count: int = DEFAULT_RECORDS, knives=KNIVES,
                     classes=("none",) + tuple(PER_REV)) -> list[Record]:
    """``count`` records spread evenly over knife counts and classes, reproducible from ``seed``."""
    rng = np.random.default_rng(seed)
    combos = [(n, c) for n in knives for c in classes]
    out = []
    for i in range(count):
        n, c = combos[i % len(combos)]
        out.append(draw_record(rng, n, c))
    return out


def analyse_record(rec: Record, surface=None) -> Analysis | None:
    x, z = record_profile(rec, surface=surface)
    try:
        return analyse_profile(x, z, rec.knives, rec.rpm, rec.feed_mm_s, rec.radius_mm)
    except DiagnosisInputError:
        return None


def training_set(records):
    """(X, labels, knives, kept records) for the network."""
    X, y, kn, kept = [], [], [], []
    for rec in records:
        surface = simulate_record(rec)
        label, _, amp = observable_class(rec, surface)
        if label == "none" and rec.amplitude_um > 0:
            continue  # a vibration the marks cannot show is no example of "none" either
        if label != "none" and amp < MIN_TRAIN_AMPLITUDE_UM:
            continue
        a = analyse_record(rec, surface)
        if a is None or a.pca3 is None:
            continue
        X.append(a.features)
        y.append(label)
        kn.append(rec.knives)
        kept.append(rec)
    return np.asarray(X), np.asarray(y), np.asarray(kn), kept


def train(seed: int, count: int = DEFAULT_RECORDS) -> tuple[NetworkBank, dict]:
    """Generate, analyse and train; returns the bank and timing/size statistics."""
    t0 = time.perf_counter()
    records = generate_records(seed, count)
    X, y, kn, kept = training_set(records)
    t1 = time.perf_counter()
    bank = NetworkBank().fit(X, y, kn, seed=seed, **NETWORK)
    t2 = time.perf_counter()
    train_acc = float(np.mean(bank.predict(X, kn) == y))
    stats = {"seed": seed, "records": count, "used": int(len(kept)), "knives": list(KNIVES),
             "ranges": {k: list(v) for k, v in RANGES.items()}, "spacing_mm": SPACING_MM,
             "network": dict(NETWORK), "train_accuracy_4_class": round(train_acc, 4),
             "format_version": FORMAT_VERSION,
             "generate_s": round(t1 - t0, 3), "train_s": round(t2 - t1, 3)}
    bank.metadata = {k: v for k, v in stats.items() if not k.endswith("_s")}
    return bank, stats


def main(argv=None) -> int:
    ap = OneLineArgumentParser(prog="python -m defect_analysis.training",
                               description="Regenerate the competitive-network model file.")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="generator seed (default 1, the packaged model)")
    ap.add_argument("--out", default=str(DEFAULT_MODEL_PATH), help="model file to write")
    ap.add_argument("--records", type=int, default=DEFAULT_RECORDS,
                    help=f"records to simulate (default {DEFAULT_RECORDS}; the thesis used 600; at least "
                         f"{MIN_RECORDS}, one per knife count and class)")
    args = ap.parse_args(argv)
    prog = ap.prog
    if args.records < MIN_RECORDS:
        return fail(prog, f"--records {args.records}: expected at least {MIN_RECORDS} "
                          "(one per knife count and class)")
    if args.seed < 0:
        return fail(prog, f"--seed {args.seed}: expected an integer >= 0")
    out_dir = os.path.dirname(os.path.abspath(args.out or "."))
    if not args.out or os.path.isdir(args.out) or not os.path.isdir(out_dir) or not os.access(out_dir, os.W_OK):
        return fail(prog, f"--out {args.out!r}: expected a writable file path for the model (JSON)")
    bank, stats = train(args.seed, args.records)
    bank.save(args.out)
    print(f"wrote {args.out}: {stats['used']} of {stats['records']} records, "
          f"{len(bank.knife_counts)} networks, training accuracy {stats['train_accuracy_4_class']:.3f}, "
          f"{stats['generate_s']:.1f} s to generate, {stats['train_s']:.1f} s to train")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
