"""The plant family: physically plausible spindles the controller was not built for (preset ``family``).

``draw_family_plant(plant_seed)`` draws one machine uniformly from ``FAMILY_RANGES`` with a numpy
Generator on ``SeedSequence([plant_seed, FAMILY_TAG])`` (deterministic, independent of the sim's
noise ``seed``), one value per range in the order listed. Choices that matter:

* The support stiffness stays the rig's 16 N/um (section 6.2); what varies is what a different
  cutterhead, bearing preload, actuator stack, amplifier and wiring would change: the first mode
  (rig 500 Hz, section 6.1), its damping, the static gain (rig 0.133 um/V, Table 6.1), a second mode
  900-2000 Hz carrying 5-20 % of the static compliance (``RigParameters.second_mode_share``), the
  dead time, the amplifier lag (rig 1424 Hz, section 6.5.3) and the hysteresis (rig 11 %, section 6.3).
* The dead time (``PiezoConfig.input_delay_s``) is drawn in 0.4-1.4 ms and rounded to the 0.1 ms
  integration step (it must be a whole number of sub-steps), so it takes the 11 values 0.4..1.4 ms.
* The amplifier lag is drawn as a time constant tau; ``PiezoConfig.amplifier_bandwidth_hz`` =
  1 / (2 pi tau).
* The power-up angle of the encoder is drawn too, so the knives fall anywhere relative to the
  sample grid; probe noise and drift are the rig's ``SensorConfig``.

``hold_floor_reduction_pct``: the best imbalance reduction any controller can reach on a drawn plant
with a given set-point hold (from the plant's truth, noise-free): the rotation-periodic command that
minimises the peak of imbalance vibration plus the response to the held command (a linear program).
At N = 60 / (rpm Ts) samples a revolution, the command's first harmonic, which cancels the
imbalance, also drives harmonics kN +- 1 through the hold's images, G_hold(h w) = (1 - e^{-i h w Ts}) /
(i h w Ts) for a zero-order hold and its square for the linear one.

Why each range: ``docs/plant-model.md`` ("The plant family").
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from planer_tools.machine_facts import TWO_PI

from .piezo import PiezoConfig
from .spindle_dynamics import PlantConfigError, RigParameters

__all__ = ["FamilyPlant", "draw_family_plant", "hold_floor_reduction_pct", "FAMILY_RANGES", "FAMILY_TAG",
           "DEAD_TIME_STEP_S"]

FAMILY_TAG = 0x66616D696C79        # "family" in ASCII: keeps this stream apart from any other use of the seed
DEAD_TIME_STEP_S = 1e-4            # the 0.1 ms integration step the dead time is rounded to

# (low, high) of each drawn value, in the order drawn (FamilyPlant's fields after plant_seed)
FAMILY_RANGES = {
    "first_mode_hz": (350.0, 650.0),
    "first_mode_damping": (0.05, 0.3),
    "second_mode_hz": (900.0, 2000.0),
    "second_mode_damping": (0.02, 0.1),
    "second_mode_share": (0.05, 0.20),
    "static_gain_um_per_v": (0.09, 0.16),
    "dead_time_s": (0.4e-3, 1.4e-3),
    "amplifier_time_constant_s": (0.1e-3, 0.5e-3),
    "hysteresis_pct": (0.0, 12.0),
    "power_up_angle_rad": (0.0, TWO_PI),
}


def _round_dead_time_s(d: float) -> float:
    return round(d / DEAD_TIME_STEP_S) / round(1.0 / DEAD_TIME_STEP_S)


@dataclass(frozen=True)
class FamilyPlant:
    """One drawn machine: the values that differ from the rig (stiffness and sensors as the rig)."""

    plant_seed: int
    first_mode_hz: float
    first_mode_damping: float
    second_mode_hz: float
    second_mode_damping: float
    second_mode_share: float
    static_gain_um_per_v: float
    dead_time_s: float                   # rounded to DEAD_TIME_STEP_S
    amplifier_time_constant_s: float
    hysteresis_pct: float
    power_up_angle_rad: float

    def __post_init__(self):
        _check_seed("FamilyPlant", self.plant_seed)
        for name, (lo, hi) in FAMILY_RANGES.items():
            v = getattr(self, name)
            ok = _real(v) and lo <= v <= hi
            expected = f"{lo:g} <= value <= {hi:g} (the family's range)"
            if name == "dead_time_s":
                ok = ok and abs(_round_dead_time_s(v) - v) < 1e-12
                expected = f"{lo:g} <= value <= {hi:g} s, a multiple of {DEAD_TIME_STEP_S:g} s"
            if not ok:
                raise PlantConfigError("FamilyPlant", name, v, expected)

    @property
    def amplifier_bandwidth_hz(self) -> float:
        return 1.0 / (TWO_PI * self.amplifier_time_constant_s)

    def rig_parameters(self) -> RigParameters:
        """The draw's mechanics: rig stiffness (14 + 2 N/um), two modes, static gain."""
        return RigParameters(first_mode_hz=self.first_mode_hz, damping_ratio=self.first_mode_damping,
                             static_gain_um_per_v=self.static_gain_um_per_v, second_mode_hz=self.second_mode_hz,
                             second_mode_damping=self.second_mode_damping,
                             second_mode_share=self.second_mode_share)

    def piezo_config(self) -> PiezoConfig:
        """The draw's actuator: rig range and operators, drawn hysteresis, dead time and amplifier."""
        return PiezoConfig(hysteresis_pct=self.hysteresis_pct, input_delay_s=self.dead_time_s,
                           amplifier_bandwidth_hz=self.amplifier_bandwidth_hz)

    def to_dict(self) -> dict:
        """Plain numbers for reports, units in the keys (plant_seed an int, the rest floats)."""
        out = {k: float(v) for k, v in asdict(self).items()}
        out["plant_seed"] = int(self.plant_seed)
        out["amplifier_bandwidth_hz"] = float(self.amplifier_bandwidth_hz)
        out["stiffness_n_per_um"] = float(self.rig_parameters().stiffness_n_per_m * 1e-6)
        return out


def _real(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_seed(where: str, plant_seed) -> None:
    if not (isinstance(plant_seed, (int, np.integer)) and not isinstance(plant_seed, bool) and plant_seed >= 0):
        raise PlantConfigError(where, "plant_seed", plant_seed, "an integer >= 0")


def draw_family_plant(plant_seed: int) -> FamilyPlant:
    """The family member of ``plant_seed`` (an integer >= 0): same seed => the same machine."""
    _check_seed("draw_family_plant", plant_seed)
    rng = np.random.default_rng(np.random.SeedSequence([int(plant_seed), FAMILY_TAG]))
    v = {name: float(rng.uniform(lo, hi)) for name, (lo, hi) in FAMILY_RANGES.items()}
    v["dead_time_s"] = _round_dead_time_s(v["dead_time_s"])
    return FamilyPlant(plant_seed=int(plant_seed), **v)


def hold_floor_reduction_pct(plant: FamilyPlant, rpm: float, hold: str = "zoh", sample_period_s: float = 1e-3,
                             harmonics: int = 240, points: int = 600) -> float:
    """Best reduction [%] of a once-per-revolution vibration over all rotation-periodic held commands:
    100 (1 - min_u max_t |cos(w t) + y_u(t)| ), y_u from the plant's truth (amplifier, modes, dead
    time) and the hold (``"zoh"`` or ``"linear"``); see the module docstring."""
    from scipy.optimize import linprog
    from .rig_dynamics import RigDynamics
    n = int(round(60.0 / rpm / sample_period_s))
    if hold not in ("zoh", "linear") or n < 2 or abs(n * sample_period_s - 60.0 / rpm) > 1e-9:
        raise PlantConfigError("hold_floor_reduction_pct", "rpm/hold", (rpm, hold),
                               "'zoh' or 'linear' and a whole number (>= 2) of samples a revolution")
    dyn = RigDynamics(plant.rig_parameters(), sample_period_s, DEAD_TIME_STEP_S, plant.amplifier_time_constant_s)
    w = TWO_PI * rpm / 60.0
    om = np.arange(1, harmonics + 1) * w
    g = dyn.frequency_response_um_per_v(om / TWO_PI) * np.exp(-1j * om * plant.dead_time_s)
    g = g * ((1.0 - np.exp(-1j * om * sample_period_s)) / (1j * om * sample_period_s)) ** (1 if hold == "zoh" else 2)
    t = np.arange(points) * (n * sample_period_s) / points
    # response to a unit command at sample j of every revolution: U_m = e^{-2 pi i m j / N} / N
    j = np.arange(n)
    u_m = np.exp(-2j * math.pi * np.outer(np.arange(1, harmonics + 1), j) / n) / n        # (harmonics, N)
    r = 2.0 * (np.exp(1j * np.outer(t, om)) @ (g[:, None] * u_m)).real + plant.static_gain_um_per_v / n
    d = np.cos(w * t)
    a_ub = np.block([[r, -np.ones((points, 1))], [-r, -np.ones((points, 1))]])
    res = linprog(np.r_[np.zeros(n), 1.0], A_ub=a_ub, b_ub=np.r_[-d, d], bounds=[(None, None)] * n + [(0, None)],
                  method="highs")
    return float(100.0 * (1.0 - res.x[-1]))
