"""Run-out reference generation (section 7.1, eq. 7.1-7.6, Table 8.1, Tables 8.6-8.7).

Conventions:
* ``runout_um[i]`` = e_i = R_i - R_s (eq. 7.1), radial, at the knife (the cutterhead), relative to
  the reference knife, + = knife proud.  To bring every knife tip to the reference knife's level
  at its lowest point the cutterhead is moved *up* by e_i while knife i is lowest (section 7.1;
  Table 8.7 text: knives with -12/-2 um moved down, +1 um moved up).  Vertical is + up.
* ``knife_position_counts[i]``: encoder count, absolute from the index pulse (0..1999), at which
  knife i is lowest (Tables 8.6/8.7, section 8.2); theta_i = 2 pi count / 2000.
* Frames: the reference is given at the cutterhead; the eddy-current probes and the actuators are
  at the front bearing, and the cutterhead moves 1.26 x the front bearing below the first mode
  (Table 6.1).  ``ReferenceProfile`` therefore holds the front-bearing reference e_i / 1.26; the
  probe-to-actuator frame rotation of eq. 6.1 is ``sensor_to_actuator_um``.
* Pulse shape (eq. 7.6, Figure 8.1): centred on theta_i (point C, where Table 8.2's error is
  taken), rectangular or trapezoidal.  Width = ``pulse_width_fraction`` of the knife-passing
  period (eq. 8.1); for a trapezoid it is the mean width (Table 8.1: "mean pulse width"), i.e.
  top = width - (rise + fall) / 2 and base = width + (rise + fall) / 2.  The base must fit in the
  angle to the neighbouring knives (at most 360 deg / N, section 8.2).
* Lag advance (section 8.2): "for shorter pulse width, the pulses must be triggered in advance";
  ``value_um(theta, advance_rad)`` evaluates r(theta + advance).

Placement within the actuators' reach (``place_within_reach``, the project's addition beyond eq.
7.1-7.6): eq. 7.1 is one-sided; the knives' targets are shifted by the smallest common offset that brings them
within the two-sided reach (a common offset only moves the whole surface, eq. 7.4), centred and clipped equally
when their span exceeds it; a reference that would leave more than ``max_clipped_fraction`` of its TIR
uncorrected is refused. ``RunoutReference`` stays what was measured; the offset is the controller's decision
from its identified reach and is reported in its status. Why, and what it does not cover:
``docs/controller/reach-placement.md``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planer_tools import thesis_reference
from planer_tools.frames import sensor_to_actuator_um  # noqa: F401  (eq. 6.1, re-exported)
from planer_tools.machine_facts import CUTTERHEAD_RATIO, TABLE_8_7_KNIFE_COUNTS, TWO_PI

__all__ = ["ReferenceError", "RunoutReference", "ReferenceProfile", "sensor_to_actuator_um",
           "CUTTERHEAD_RATIO", "table_8_1_reference", "TABLE_8_1", "constrained_band_limited_target",
           "BandLimitedTarget", "ReachPlacement", "place_within_reach", "MAX_CLIPPED_FRACTION"]

SHAPES = ("rectangular", "trapezoidal")

# Table 8.1: rpm -> (knife-passing period s, rise s, fall s, mean pulse width s), its pulse amplitudes;
# Table 8.7's knife positions
_T81 = thesis_reference.table("table_8_1_reference")
TABLE_8_1 = {int(rpm): tuple(float(v) for v in rest) for rpm, *rest in _T81["rows"]}
TABLE_8_1_PULSES_UM = tuple(float(e) for e in _T81["pulses_um"])
TABLE_8_7_COUNTS = TABLE_8_7_KNIFE_COUNTS
# refuse a reference of which more than half the TIR would stay uncorrected (choice, see module docstring;
# the thesis' Table 8.6 head leaves 24 of 70 um, 34 %)
MAX_CLIPPED_FRACTION = 0.5
MAX_RUNOUT_UM = 200.0   # planer knives are set to a few um; 200 um is far beyond any run-out (Table 8.6: 70)


class ReferenceError(ValueError):
    """A run-out reference was refused; ``reason`` says why (also the message)."""

    def __init__(self, reason: str):
        self.reason = reason
        super().__init__(reason)


def _finite(x) -> bool:
    return isinstance(x, (int, float, np.floating, np.integer)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class RunoutReference:
    """Per-knife run-out reference (mirrors planer_msgs/RunoutReference)."""

    runout_um: tuple
    knife_position_counts: tuple
    reference_knife: int = 0
    pulse_shape: str = "trapezoidal"
    pulse_width_fraction: float = 0.5
    rise_time_s: float = 0.0
    fall_time_s: float = 0.0
    revision: int = 0

    def __post_init__(self):
        object.__setattr__(self, "runout_um", tuple(self.runout_um))
        object.__setattr__(self, "knife_position_counts", tuple(self.knife_position_counts))

    def validate(self, knife_count: int, counts_per_rev: int = 2000, rpm: float | None = None,
                 reach_um: float | None = None, cutterhead_ratio: float = CUTTERHEAD_RATIO,
                 max_clipped_fraction: float = MAX_CLIPPED_FRACTION) -> None:
        """Raise ``ReferenceError`` naming the first problem; ``reach_um`` is the front-bearing reach
        (+- about the nominal position; the knives are placed within it by ``place_within_reach``)."""
        n = len(self.runout_um)
        if n != knife_count:
            raise ReferenceError(f"wrong knife count: {n} run-outs for a {knife_count}-knife cutterhead")
        if len(self.knife_position_counts) != n:
            raise ReferenceError(f"{len(self.knife_position_counts)} knife positions for {n} run-outs")
        for i, e in enumerate(self.runout_um):
            if not _finite(e):
                raise ReferenceError(f"runout_um[{i}] = {e!r} is not a finite number (NaN/inf refused)")
            if abs(e) > MAX_RUNOUT_UM:
                raise ReferenceError(f"runout_um[{i}] = {e!r}: expected within +-{MAX_RUNOUT_UM:g} um (a knife this "
                                     "far out is a setting error, not a run-out)")
        for i, c in enumerate(self.knife_position_counts):
            if not (_finite(c) and float(c).is_integer() and 0 <= c < counts_per_rev):
                raise ReferenceError(f"knife_position_counts[{i}] = {c!r}: expected an encoder count "
                                     f"0..{counts_per_rev - 1}")
        if len(set(int(c) for c in self.knife_position_counts)) != n:
            raise ReferenceError(f"knife_position_counts {self.knife_position_counts} has duplicate positions")
        if not (isinstance(self.reference_knife, int) and 0 <= self.reference_knife < n):
            raise ReferenceError(f"reference_knife = {self.reference_knife!r}: expected 0..{n - 1}")
        if abs(self.runout_um[self.reference_knife]) > 1e-9:
            raise ReferenceError(f"the reference knife {self.reference_knife} has run-out "
                                 f"{self.runout_um[self.reference_knife]} um; it is 0 by definition (eq. 7.1)")
        if self.pulse_shape not in SHAPES:
            raise ReferenceError(f"pulse_shape = {self.pulse_shape!r}: expected one of {SHAPES}")
        w = self.pulse_width_fraction
        if not (_finite(w) and 0 < w <= 1):
            raise ReferenceError(f"pulse_width_fraction = {w!r}: expected 0 < w <= 1 of the knife-passing period "
                                 "(at most 360 deg / N, section 8.2)")
        for name in ("rise_time_s", "fall_time_s"):
            v = getattr(self, name)
            if not (_finite(v) and 0 <= v <= 0.1):
                raise ReferenceError(f"{name} = {v!r}: expected 0 <= value <= 0.1 s")
        if self.pulse_shape == "rectangular" and (self.rise_time_s or self.fall_time_s):
            raise ReferenceError("a rectangular pulse has rise_time_s = fall_time_s = 0")
        if rpm is not None:
            geom = self._geometry(counts_per_rev, rpm)
            spacing = geom["min_spacing_rad"]
            if geom["top_rad"] < -1e-12:
                raise ReferenceError(f"rise + fall ({self.rise_time_s + self.fall_time_s:g} s) exceed twice the mean "
                                     f"pulse width at {rpm:g} rpm: the trapezoid has no top")
            if geom["base_rad"] > spacing + 1e-9:
                raise ReferenceError(f"the pulse base ({math.degrees(geom['base_rad']):.1f} deg at {rpm:g} rpm) "
                                     "is wider "
                                     f"than the {math.degrees(spacing):.1f} deg to the neighbouring knife")
        if reach_um is not None:
            if not (_finite(max_clipped_fraction) and 0 <= max_clipped_fraction <= 1):
                raise ReferenceError(f"max_clipped_fraction = {max_clipped_fraction!r}: expected 0..1")
            pl = place_within_reach(self.runout_um, reach_um, cutterhead_ratio)
            if pl.clipped_fraction > max_clipped_fraction + 1e-12:
                raise ReferenceError(
                    f"run-out beyond actuator reach: the knives span {pl.tir_um:g} um at the cutterhead "
                    f"({pl.tir_um / cutterhead_ratio:.2f} um at the front bearing), the actuators reach "
                    f"+-{reach_um:.2f} um; {100 * pl.clipped_fraction:.0f} % of the TIR would stay uncorrected "
                    f"(limit {100 * max_clipped_fraction:.0f} %)")

    def _geometry(self, counts_per_rev: int, rpm: float) -> dict:
        n = len(self.runout_um)
        omega = TWO_PI * rpm / 60.0
        width = self.pulse_width_fraction * TWO_PI / n
        rise, fall = omega * self.rise_time_s, omega * self.fall_time_s
        ang = sorted(TWO_PI * c / counts_per_rev for c in self.knife_position_counts)
        gaps = [(ang[(i + 1) % n] - ang[i]) % TWO_PI for i in range(n)] if n > 1 else [TWO_PI]
        return {"width_rad": width, "rise_rad": rise, "fall_rad": fall, "top_rad": width - 0.5 * (rise + fall),
                "base_rad": width + 0.5 * (rise + fall), "min_spacing_rad": min(gaps)}


@dataclass(frozen=True)
class ReachPlacement:
    """The knives' targets placed within the two-sided reach (see module docstring).

    Front-bearing frame unless the name says cutterhead: ``wanted_um`` = e_i / 1.26 (eq. 7.1),
    ``placed_um`` = clip(wanted + offset, -reach, +reach), ``offset_um`` the common offset.
    """

    runout_um: tuple            # e_i, cutterhead (as received)
    wanted_um: tuple
    placed_um: tuple
    offset_um: float
    reach_um: float
    cutterhead_ratio: float

    @property
    def offset_cutterhead_um(self) -> float:
        """Common offset at the cutterhead [um], + = every knife's target moved up."""
        return self.offset_um * self.cutterhead_ratio

    @property
    def clipped_um(self) -> tuple:
        """Per knife, at the cutterhead: placed - (wanted + offset) (0 where the target fits)."""
        r = self.cutterhead_ratio
        return tuple(r * (p - w - self.offset_um) for p, w in zip(self.placed_um, self.wanted_um))

    @property
    def residual_runout_um(self) -> tuple:
        """Per knife, at the cutterhead: run-out left after the placed compensation, e_i - 1.26 placed_i
        (relative to one another; a common value is a depth-of-cut change)."""
        r = self.cutterhead_ratio
        return tuple(e - r * p for e, p in zip(self.runout_um, self.placed_um))

    @property
    def tir_um(self) -> float:
        """Total indicated run-out of the knives at the cutterhead (max - min e_i)."""
        return float(max(self.runout_um) - min(self.runout_um)) if self.runout_um else 0.0

    @property
    def residual_tir_um(self) -> float:
        res = self.residual_runout_um
        return float(max(res) - min(res)) if res else 0.0

    @property
    def clipped_fraction(self) -> float:
        """Residual TIR / TIR (0 when everything fits)."""
        tir = self.tir_um
        return self.residual_tir_um / tir if tir > 0 else 0.0

    def to_dict(self) -> dict:
        return {"offset_um": self.offset_cutterhead_um, "offset_front_bearing_um": self.offset_um,
                "placed_front_bearing_um": list(self.placed_um), "clipped_um": list(self.clipped_um),
                "residual_runout_um": list(self.residual_runout_um), "residual_tir_um": self.residual_tir_um,
                "reach_front_bearing_um": self.reach_um}


def place_within_reach(runout_um, reach_um: float, cutterhead_ratio: float = CUTTERHEAD_RATIO) -> ReachPlacement:
    """Place the knives' targets (front bearing, e_i / 1.26) within +-``reach_um``: unchanged when they fit,
    else the smallest common offset that fits them, else centred and clipped (module docstring)."""
    if not (_finite(reach_um) and reach_um >= 0):
        raise ReferenceError(f"reach_um = {reach_um!r}: expected a finite reach >= 0")
    if not (_finite(cutterhead_ratio) and cutterhead_ratio > 0):
        raise ReferenceError(f"cutterhead_ratio = {cutterhead_ratio!r}: expected a finite ratio > 0")
    e = tuple(float(v) for v in runout_um)
    wanted = tuple(v / cutterhead_ratio for v in e)
    if not wanted:
        return ReachPlacement(e, (), (), 0.0, float(reach_um), float(cutterhead_ratio))
    lo, hi = min(wanted), max(wanted)
    if lo >= -reach_um and hi <= reach_um:
        offset = 0.0
    elif hi - lo <= 2.0 * reach_um:
        offset = reach_um - hi if hi > reach_um else -reach_um - lo      # the smallest shift that fits
    else:
        offset = -0.5 * (hi + lo)                                        # centred, clipped equally
    placed = tuple(min(reach_um, max(-reach_um, w + offset)) for w in wanted)
    return ReachPlacement(e, wanted, placed, float(offset), float(reach_um), float(cutterhead_ratio))


def table_8_1_reference(rpm: float, knife_counts=TABLE_8_7_COUNTS, pulses_um=TABLE_8_1_PULSES_UM,
                        revision: int = 0) -> RunoutReference:
    """Table 8.1's trapezoidal pulse train at ``rpm`` (2000-5000 rpm rows).

    Other speeds (Table 8.5 runs at 1000 rpm): 1 ms rise and fall and a mean width of half the
    knife-passing period, as in section 7.5.3's 1000 rpm test (choice; Table 8.1 has no row).
    Knife positions: Table 8.7's four-knife cutterhead (60, 560, 1060, 1560 counts); the reference
    knife is the one with 0 um (knife 4).
    """
    n = len(pulses_um)
    period = 60.0 / (rpm * n)                       # eq. 8.1
    row = TABLE_8_1.get(int(round(rpm)))
    if row is not None and abs(row[0] - period) < 1e-9:
        _, rise, fall, width = row
    else:
        rise, fall, width = 0.001, 0.001, 0.5 * period
    ref = list(pulses_um).index(0.0) if 0.0 in pulses_um else 0
    return RunoutReference(tuple(pulses_um), tuple(knife_counts), ref, "trapezoidal", width / period, rise, fall,
                           revision)


class ReferenceProfile:
    """A validated reference at one speed, tabulated over one revolution in the front-bearing frame."""

    def __init__(self, reference: RunoutReference, rpm: float, counts_per_rev: int = 2000,
                 cutterhead_ratio: float = CUTTERHEAD_RATIO, table_points: int = 4000,
                 reach_um: float | None = None):
        """``reach_um`` (front bearing): place the pulses within +-reach (``place_within_reach``);
        None: the pulses are e_i / 1.26 as received (eq. 7.6)."""
        self.reference = reference
        self.rpm = float(rpm)
        self.counts_per_rev = counts_per_rev
        self.cutterhead_ratio = float(cutterhead_ratio)
        self.table_points = int(table_points)
        self.theta_grid_rad = np.arange(self.table_points) * (TWO_PI / self.table_points)
        self.knife_angles_rad = np.array([TWO_PI * c / counts_per_rev for c in reference.knife_position_counts])
        self.placement = (place_within_reach(reference.runout_um, reach_um, self.cutterhead_ratio)
                          if reach_um is not None else None)
        self.front_bearing_um = (np.array(self.placement.placed_um, dtype=float) if self.placement is not None
                                 else np.array(reference.runout_um, dtype=float) / self.cutterhead_ratio)
        self.table_um = self.evaluate_um(self.theta_grid_rad)
        self._scale = self.table_points / TWO_PI
        self._tab = self.table_um.tolist() + [float(self.table_um[0])]
        self._tab_grid = None

    def evaluate_um(self, theta_rad) -> np.ndarray:
        """Front-bearing reference r(theta) [um] (eq. 7.6 with the trapezoid of Figure 8.1)."""
        ref = self.reference
        geom = ref._geometry(self.counts_per_rev, self.rpm)
        w, rise, fall = geom["width_rad"], geom["rise_rad"], geom["fall_rad"]
        th = np.asarray(theta_rad, dtype=float)
        out = np.zeros_like(th)
        for ang, amp in zip(self.knife_angles_rad, self.front_bearing_um):
            d = np.mod(th - ang + math.pi, TWO_PI) - math.pi       # signed angle from knife i's lowest point
            if ref.pulse_shape == "rectangular" or (rise == 0 and fall == 0):
                shape = (np.abs(d) <= 0.5 * w).astype(float)
            else:
                start, top0 = -0.5 * w - 0.5 * rise, -0.5 * w + 0.5 * rise
                top1, end = 0.5 * w - 0.5 * fall, 0.5 * w + 0.5 * fall
                up = np.clip((d - start) / rise, 0, 1) if rise > 0 else (d >= top0).astype(float)
                down = np.clip((end - d) / fall, 0, 1) if fall > 0 else (d <= top1).astype(float)
                shape = np.minimum(up, down)
            out += amp * shape
        return out

    def value_um(self, theta_rad: float, advance_rad: float = 0.0) -> float:
        """r(theta + advance) by linear interpolation in the table (cheap, per sample)."""
        x = ((theta_rad + advance_rad) % TWO_PI) * self._scale
        i = int(x)
        if i >= self.table_points:
            i -= self.table_points
            x -= self.table_points
        f = x - i
        t = self._tab
        return t[i] + f * (t[i + 1] - t[i])

    def values_um(self, theta_rad: np.ndarray, advance_rad: float = 0.0) -> np.ndarray:
        """``value_um`` at many angles at once (the command horizon's future angles)."""
        if self._tab_grid is None:           # built on first use: most profiles never predict
            self._tab_grid = (np.arange(self.table_points + 1, dtype=float), np.asarray(self._tab))
        x = np.mod(np.asarray(theta_rad, dtype=float) + advance_rad, TWO_PI) * self._scale
        return np.interp(x, *self._tab_grid)

    def fourier_um(self, harmonics: int) -> np.ndarray:
        """Complex Fourier coefficients R_h, h = 0..harmonics, r = R_0 + sum Re(R_h e^{i h theta})."""
        spec = np.fft.rfft(self.table_um) / self.table_points
        out = np.zeros(harmonics + 1, dtype=complex)
        k = min(harmonics + 1, spec.size)
        out[:k] = spec[:k]
        out[1:] *= 2.0
        return out

    def knife_points(self):
        """(angle rad, front-bearing target um (placed), cutterhead run-out um) of each knife's lowest point
        (point C)."""
        return [(float(a), float(v), float(e)) for a, v, e in
                zip(self.knife_angles_rad, self.front_bearing_um, self.reference.runout_um)]


class BandLimitedTarget:
    """The band-limited signal closest to the reference that passes through every knife's run-out.

    A periodic signal sampled at 1 kHz can only follow harmonics below the Nyquist frequency.  Of
    all signals s = S_0 + sum_{h<=H} Re(S_h e^{i h theta}), ``solve`` returns the one that takes the
    value e_i / 1.26 at every knife's lowest point (where the knife cuts, eq. 7.4) and is otherwise
    closest, in weighted least squares, to the reference (weight ``plateau_weight`` where the
    reference is flat - pulse tops and the zero level between pulses - and ``edge_weight`` on the
    ramps).  ``kernel`` (knives x H, complex) corrects the constraint for what the plant does
    between samples: the value at the knife instant is sum Re(S_h e^{i h theta_i} kernel_ih) when
    the *sampled* output has harmonics S_h (see ``identification.InterSampleModel``).
    The weighted normal matrix is factorised once; ``solve`` is a small Schur-complement solve.
    """

    def __init__(self, profile: ReferenceProfile, harmonics: int, plateau_weight: float = 1.0,
                 edge_weight: float = 0.05):
        self.profile = profile
        self.harmonics = int(harmonics)
        th = profile.theta_grid_rad[::4]
        r = profile.evaluate_um(th)
        h = np.arange(1, self.harmonics + 1)
        basis = np.column_stack([np.ones_like(th), np.cos(np.outer(th, h)), -np.sin(np.outer(th, h))])
        dr = np.abs(np.gradient(np.r_[r[-1], r, r[0]]))[1:-1]
        wgt = np.where(dr > 1e-9, edge_weight, plateau_weight)
        wa = basis * wgt[:, None]
        g = basis.T @ wa
        self._ginv = np.linalg.inv(g + 1e-12 * np.trace(g) / g.shape[0] * np.eye(g.shape[0]))
        self._x0 = self._ginv @ (wa.T @ r)                   # unconstrained weighted LS solution
        self._ph = np.exp(1j * np.outer(profile.knife_angles_rad, h))
        self._b = profile.front_bearing_um.copy()

    def prepare(self, kernel: np.ndarray | None = None):
        """Factor the constraints once: the solution is then affine in the knife values b,
        coef = x0 - W (A x0 - b), so a new right-hand side costs one small matrix-vector product."""
        ph = self._ph if kernel is None else self._ph * kernel
        cons = np.column_stack([np.ones(ph.shape[0]), ph.real, -ph.imag])
        gic = self._ginv @ cons.T
        try:
            w = gic @ np.linalg.inv(cons @ gic)
        except np.linalg.LinAlgError:
            w = gic @ np.linalg.pinv(cons @ gic)
        return self._x0 - w @ (cons @ self._x0), w

    def solve(self, kernel: np.ndarray | None = None, rhs_shift_um: np.ndarray | None = None,
              prepared=None) -> np.ndarray:
        """Complex S_0..S_H (S_0 real).  ``rhs_shift_um`` is added to the knife values (front bearing)."""
        hh = self.harmonics
        base, w = prepared if prepared is not None else self.prepare(kernel)
        b = self._b if rhs_shift_um is None else self._b + rhs_shift_um
        coef = base + w @ b
        out = np.zeros(hh + 1, dtype=complex)
        out[0] = coef[0]
        out[1:] = coef[1:1 + hh] + 1j * coef[1 + hh:]
        return out


def constrained_band_limited_target(profile: ReferenceProfile, harmonics: int, plateau_weight: float = 1.0,
                                    edge_weight: float = 0.05, knife_kernel: np.ndarray | None = None) -> np.ndarray:
    """Fourier coefficients S_0..S_H of ``BandLimitedTarget`` (one-shot helper)."""
    return BandLimitedTarget(profile, harmonics, plateau_weight, edge_weight).solve(knife_kernel)
