"""Surface simulator for rotary wood planing: generalised CAT and ECAT (thesis chapter 3).

Pure numpy, no ROS: the simulated machine calls ``simulate_trajectory`` with its spindle
trajectory, the defect classifier calls ``simulate_surface`` in bulk, and the ``planer-surface``
command wraps both for people.

Pipeline: knife-tip paths of every pass (``knife_paths``: eq. 3.4-3.25) -> exact lower envelope
with hidden knives removed (``envelope``: section 3.5, eq. 3.26 replaced by an exact solver) ->
cuttermarks and profile (``cuttermarks``: section 3.5, depth of cut eq. 3.27).  Written by hand
because no maintained library does trochoid-envelope surface extraction; every step is
vectorised over all knives and revolutions so that one profile costs well under a millisecond.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from fractions import Fraction
from math import pi

import numpy as np

from planer_tools.cuttermark_table import CutterMarks
from planer_tools.surface_stats import knives_leaving_marks

from . import cuttermarks
from .cuttermarks import ProfileGeometry
from .envelope import lower_envelope
from .knife_paths import CentreMotion, KnifePasses, Trajectory, Vibration

__all__ = [
    "CuttingParams", "CuttingParamsError", "CutterMarks", "Surface", "Trajectory",
    "Vibration", "default_revs", "ideal_height_um", "knife_paths", "pitch_mm",
    "resample_uniform", "simulate_surface", "simulate_trajectory", "validate_params",
]

MODELS = ("ecat", "cat")
LEAD_REVS = 1  # revolutions simulated before and after, so that edge marks are bounded
PROFILE_TOLERANCE_UM = 0.01  # default: profile polyline within 0.01 um of the exact surface
_MAX_PATTERN_REVS = 24
# Beyond these the geometry is degenerate (no marks, or below float resolution), not a planer:
MAX_RADIUS_MM = 10_000.0
MAX_PER_REV = 1000.0          # 100 kHz at 6000 rpm
MAX_ABS_PSI_RAD = 1e6         # larger angles lose the phase to rounding
MIN_PITCH_MM = 1e-4


@dataclass(frozen=True)
class CuttingParams:
    """Cutting conditions.  One vibration component here; more via ``vibrations=`` arguments.

    ``psi_rad`` defaults to -pi/2, the thesis' common basis for CAT and ECAT: knife 1 then cuts
    while a once-per-revolution vibration holds the cutterhead at its highest (eq. 3.8).
    ``depth_of_cut_um`` None means deep enough never to matter (section 3.6).
    """

    radii_mm: tuple[float, ...]
    feed_mm_s: float
    rpm: float
    vib_um: float = 0.0
    vib_per_rev: float = 1.0
    psi_rad: float = -pi / 2
    depth_of_cut_um: float | None = None

    @property
    def knives(self) -> int:
        return len(self.radii_mm)

    def vibration(self) -> Vibration:
        return Vibration(self.vib_um, self.vib_per_rev, self.psi_rad)


class CuttingParamsError(ValueError):
    """Invalid cutting parameter: ``field`` (where), ``problem`` (what), ``expected``."""

    def __init__(self, field_name: str, problem: str, expected: str):
        self.field = field_name
        self.problem = problem
        self.expected = expected
        super().__init__(f"{field_name}: {problem}; expected {expected}")


def _finite(value, name: str, expected: str) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise CuttingParamsError(name, f"got {value!r}", expected) from None
    if not math.isfinite(number):
        raise CuttingParamsError(name, f"got {number}", expected)
    return number


def _positive(value, name: str, expected: str) -> float:
    number = _finite(value, name, expected)
    if number <= 0:
        raise CuttingParamsError(name, f"got {number:g}", expected)
    return number


def validate_params(params: CuttingParams, vibrations=(), trajectory=None, revs=None) -> CuttingParams:
    """Check everything the simulator relies on; returns params with radii as a float tuple."""
    radii = params.radii_mm
    if np.ndim(radii) == 0 or len(radii) < 1:
        raise CuttingParamsError("radii_mm", f"got {radii!r}", "at least one knife (N >= 1)")
    radii = tuple(_positive(r, f"radii_mm[{i}]", "a positive finite radius in mm")
                  for i, r in enumerate(radii))
    for i, r in enumerate(radii):
        if r > MAX_RADIUS_MM:
            raise CuttingParamsError(f"radii_mm[{i}]", f"got {r:g}", f"a radius up to {MAX_RADIUS_MM:g} mm")
    feed = _positive(params.feed_mm_s, "feed_mm_s", "a positive finite feed speed in mm/s")
    rpm = _positive(params.rpm, "rpm", "a positive finite spindle speed in rpm")
    vib = _finite(params.vib_um, "vib_um", "a finite amplitude >= 0 um")
    if vib < 0:
        raise CuttingParamsError("vib_um", f"got {vib:g}", "a finite amplitude >= 0 um")
    per_rev = _positive(params.vib_per_rev, "vib_per_rev",
                        "a positive finite number of oscillations per revolution")
    if per_rev > MAX_PER_REV:
        raise CuttingParamsError("vib_per_rev", f"got {per_rev:g}",
                                 f"at most {MAX_PER_REV:g} oscillations per revolution")
    psi = _finite(params.psi_rad, "psi_rad", "a finite angle in rad")
    if abs(psi) > MAX_ABS_PSI_RAD:
        raise CuttingParamsError("psi_rad", f"got {psi:g}", f"an angle within +-{MAX_ABS_PSI_RAD:g} rad")
    doc = params.depth_of_cut_um
    r_min = min(radii)
    if doc is not None:
        doc = _positive(doc, "depth_of_cut_um", "a positive finite depth in um (or none)")
        if doc > 1e3 * r_min:
            raise CuttingParamsError("depth_of_cut_um", f"got {doc:g}",
                                     f"a depth below the smallest radius ({1e3 * r_min:g} um)")
    pitch = feed / (len(radii) * rpm / 60)
    if pitch < MIN_PITCH_MM:
        raise CuttingParamsError("feed_mm_s", f"gives a pitch of {pitch:g} mm with {len(radii)} knives at {rpm:g} rpm",
                                 f"a pitch of at least {MIN_PITCH_MM:g} mm (0.1 um)")
    if pitch >= 0.5 * r_min:
        raise CuttingParamsError(
            "feed_mm_s", f"gives a pitch of {pitch:g} mm with {len(radii)} knives at {rpm:g} rpm",
            f"a pitch below half the smallest radius ({0.5 * r_min:g} mm)")
    limit_um = 10 * r_min  # 1 % of the radius: far beyond any real vibration
    total = vib + sum(abs(v.amplitude_um) + abs(v.horizontal_um or 0) for v in vibrations)
    if total >= limit_um:
        raise CuttingParamsError("vib_um", f"total vibration amplitude {total:g} um",
                                 f"below 1 % of the smallest radius ({limit_um:g} um)")
    for i, v in enumerate(vibrations):
        _finite(v.amplitude_um, f"vibrations[{i}].amplitude_um", "a finite amplitude in um")
        _positive(v.per_rev, f"vibrations[{i}].per_rev", "a positive finite number per revolution")
        _finite(v.psi_rad, f"vibrations[{i}].psi_rad", "a finite angle in rad")
        if v.horizontal_um is not None:
            _finite(v.horizontal_um, f"vibrations[{i}].horizontal_um", "a finite amplitude in um")
    if trajectory is not None:
        _check_trajectory(trajectory, limit_um)
    if revs is not None and (isinstance(revs, bool) or int(revs) != revs or revs < 1):
        raise CuttingParamsError("revs", f"got {revs!r}", "a whole number of revolutions >= 1")
    return CuttingParams(radii, feed, rpm, vib, per_rev, psi, doc)


def _check_trajectory(traj: Trajectory, limit_um: float) -> None:
    t = np.asarray(traj.times_s, float)
    arrays = {"times_s": t, "vertical_um": np.asarray(traj.vertical_um, float),
              "horizontal_um": np.asarray(traj.horizontal_um, float)}
    for name, a in arrays.items():
        if a.ndim != 1 or a.size != t.size:
            raise CuttingParamsError(f"trajectory.{name}", f"shape {a.shape}",
                                     f"a 1-D array as long as times_s ({t.size})")
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:
            raise CuttingParamsError(f"trajectory.{name}[{bad[0]}]", f"got {a[bad[0]]}",
                                     "finite numbers")
    if t.size < 2:
        raise CuttingParamsError("trajectory.times_s", f"{t.size} sample(s)", "at least 2 samples")
    step = np.flatnonzero(np.diff(t) <= 0)
    if step.size:
        raise CuttingParamsError(f"trajectory.times_s[{step[0] + 1}]",
                                 "not after the previous sample", "strictly increasing times")
    for name in ("vertical_um", "horizontal_um"):
        peak = np.abs(arrays[name]).max()
        if peak >= limit_um:
            raise CuttingParamsError(f"trajectory.{name}", f"peak {peak:g} um",
                                     f"below 1 % of the smallest radius ({limit_um:g} um)")


def _check_angles(angles, knives: int) -> None:
    expected = f"{knives} angles in [0, 2*pi) rad, knife 1 first at 0"
    if len(angles) != knives:
        raise CuttingParamsError("knife_angles_rad", f"{len(angles)} angles", expected)
    for i, a in enumerate(angles):
        value = _finite(a, f"knife_angles_rad[{i}]", expected)
        if not 0 <= value < 2 * pi or (i == 0 and value != 0):
            raise CuttingParamsError(f"knife_angles_rad[{i}]", f"got {value:g}", expected)


def pitch_mm(params: CuttingParams) -> float:
    """Cuttermark pitch p = v_f / (N * omega) (eq. 3.1)."""
    return params.feed_mm_s / (params.knives * params.rpm / 60)


def ideal_height_um(params: CuttingParams) -> float:
    """Idealised cuttermark height h = R - sqrt(R^2 - p^2/4) (eq. 3.2), R = mean radius."""
    r = float(np.mean(params.radii_mm))
    p = pitch_mm(params)
    return (p * p / 4) / (r + math.sqrt(r * r - p * p / 4)) * 1e3  # same as eq. 3.2, no cancellation


def _pattern_revs(per_rev_values) -> int | None:
    """Revolutions after which all vibrations are back in phase (None if they never are)."""
    revs = 1
    for f in per_rev_values:
        frac = Fraction(f).limit_denominator(_MAX_PATTERN_REVS)
        if abs(float(frac) - f) > 1e-6 * max(1.0, f):   # 0.3333333 typed for 1/3 repeats after 3 revolutions
            return None
        revs = math.lcm(revs, frac.denominator)
    return revs if revs <= _MAX_PATTERN_REVS else None


def default_revs(params: CuttingParams, vibrations=()) -> int:
    """Revolutions after which the mark pattern repeats: K for once per K revolutions
    (eq. 3.19-3.23), the least common multiple for several components, 1 without vibration.
    Patterns that never repeat (irrational ratios) get 2 revolutions.
    """
    active = [v.per_rev for v in (params.vibration(), *vibrations) if v.amplitude_um]
    period = _pattern_revs(active)
    return 2 if period is None else period


@dataclass(frozen=True)
class Surface:
    """A simulated surface: its cuttermarks and the profile they form.

    ``marks`` are the marks cut in the requested revolutions (a lead-in and a lead-out
    revolution are simulated too, so that the first and last of them are bounded as in
    continuous cutting); the profile runs from the first mark's left cusp to the last mark's
    right cusp.  x is v_f * t (t on the simulation clock), heights are above the deepest point.
    """

    x_mm: np.ndarray  # along the workpiece
    height_um: np.ndarray  # above the deepest point
    marks: CutterMarks  # 0-based knives and revolutions (knife 0 is the thesis's knife 1)
    model: str
    revs: int
    pitch_mm: float
    ideal_height_um: float
    knives: int
    geometry: ProfileGeometry = field(repr=False, compare=False)

    @property
    def visible_knives(self) -> tuple[int, ...]:
        """Sorted 0-based knives that leave at least one mark of their own (``surface_stats.has_own_trough``:
        a pass that only leaves a sliver on a neighbour's flank is in ``marks`` but not visible)."""
        t = self.marks
        return knives_leaving_marks(t.knife, t.left_um, t.right_um, t.bottom_um)


def _run(params, model, revs, points_per_mark, tolerance_um, vibrations, trajectory, t0_s,
         knife_angles_rad, check) -> Surface:
    if model not in MODELS:
        raise CuttingParamsError("model", f"got {model!r}", "'ecat' or 'cat'")
    if check:
        params = validate_params(params, vibrations, trajectory, revs)
        if knife_angles_rad is not None:
            _check_angles(knife_angles_rad, params.knives)
        if points_per_mark is not None and (int(points_per_mark) != points_per_mark
                                            or points_per_mark < 3):
            raise CuttingParamsError("points_per_mark", f"got {points_per_mark!r}",
                                     "a whole number >= 3 (or None)")
        _positive(tolerance_um, "profile_tolerance_um", "a positive tolerance in um")
    if revs is None:
        revs = default_revs(params, vibrations)
    motion = CentreMotion(params.rpm, (params.vibration(), *vibrations), trajectory)
    passes = KnifePasses(params.radii_mm, params.feed_mm_s, params.rpm, int(revs), model, motion,
                         t0_s, knife_angles_rad, lead_revs=LEAD_REVS)
    env = lower_envelope(passes)
    table, x, h, geometry = cuttermarks.extract(passes, env, points_per_mark, tolerance_um,
                                                params.depth_of_cut_um)
    table = table.with_columns(knife_count=params.knives, pitch_mm=pitch_mm(params))
    return Surface(x, h, table, model, int(revs), pitch_mm(params), ideal_height_um(params),
                   params.knives, geometry)


def simulate_surface(params: CuttingParams, *, model: str = "ecat", revs: int | None = None,
                     vibrations: tuple[Vibration, ...] = (), t0_s: float = 0.0,
                     knife_angles_rad=None, points_per_mark: int | None = None,
                     profile_tolerance_um: float = PROFILE_TOLERANCE_UM,
                     check: bool = True) -> Surface:
    """Simulate ``revs`` revolutions (default: what the pattern needs) of the cutterhead.

    ``vibrations`` adds sinusoidal components to the one in ``params``; ``knife_angles_rad``
    gives the angle by which each knife trails knife 1 in the direction of rotation (default
    evenly spaced, eq. 3.7; e.g. from encoder counts as in Table 8.6).  Marks are exact;
    the profile is sampled so that its polyline stays within ``profile_tolerance_um`` of the
    exact surface (or with a fixed ``points_per_mark``).  ``check=False`` skips validation for
    trusted bulk generation.
    """
    return _run(params, model, revs, points_per_mark, profile_tolerance_um, tuple(vibrations),
                None, t0_s, knife_angles_rad, check)


def simulate_trajectory(params: CuttingParams, times_s, vertical_um, horizontal_um=None, *,
                        model: str = "ecat", revs: int | None = None,
                        vibrations: tuple[Vibration, ...] = (), t0_s: float | None = None,
                        knife_angles_rad=None, points_per_mark: int | None = None,
                        profile_tolerance_um: float = PROFILE_TOLERANCE_UM,
                        check: bool = True) -> Surface:
    """Simulate with the cutterhead centre following a sampled trajectory (plus vibrations).

    ``vertical_um``/``horizontal_um`` [um, + = up / along x] at ``times_s`` [s] are linearly
    interpolated and held outside their span.  Knife 1 points along -x (starting its cut) at
    ``t0_s`` on the same clock; by default one revolution after the first sample, so that the
    lead-in revolution is covered, and ``revs`` defaults to the whole revolutions that then fit
    before the last sample with the lead-out revolution.
    """
    times = np.asarray(times_s, float)
    vertical = np.asarray(vertical_um, float)
    horizontal = np.zeros_like(vertical) if horizontal_um is None else np.asarray(horizontal_um, float)
    traj = Trajectory(times, vertical, horizontal)
    if check:  # before the defaults below read the samples
        validate_params(params, vibrations, traj, revs)
    period = 60.0 / float(params.rpm) if _is_positive(params.rpm) else None  # else: validation
    if t0_s is None:
        t0_s = float(times[0]) + period * LEAD_REVS if period and times.size else 0.0
    if revs is None:
        revs = 1
        if period and times.size and math.isfinite(times[-1]):
            revs = max(1, int(math.floor((times[-1] - t0_s) / period + 1e-9)) - LEAD_REVS)
    return _run(params, model, revs, points_per_mark, profile_tolerance_um, tuple(vibrations),
                traj, t0_s, knife_angles_rad, check)


def _is_positive(value) -> bool:
    try:
        return math.isfinite(float(value)) and float(value) > 0
    except (TypeError, ValueError):
        return False


def knife_paths(params: CuttingParams, *, model: str = "ecat", revs: int | None = None,
                points: int = 721, half_width_mm: float | None = None,
                vibrations: tuple[Vibration, ...] = (), trajectory: Trajectory | None = None,
                t0_s: float = 0.0):
    """Sampled knife-tip paths: x_mm, y_um (rows = passes), knife and revolution (0-based) per row.

    y is measured from the bottom of the largest knife circle at rest.  Without
    ``half_width_mm`` each row covers the whole lower half-turn (theta from pi to 2*pi).
    """
    params = validate_params(params, vibrations, trajectory, revs)
    if revs is None:
        revs = default_revs(params, vibrations)
    motion = CentreMotion(params.rpm, (params.vibration(), *vibrations), trajectory)
    passes = KnifePasses(params.radii_mm, params.feed_mm_s, params.rpm, int(revs), model, motion,
                         t0_s)
    x, y = passes.sample(points, half_width_mm)
    return x, y * 1e3, passes.knife.copy(), passes.rev.copy()


def resample_uniform(surface: Surface, spacing_mm: float, exact: bool = True):
    """The profile on a uniform x grid from its first cusp: x_mm, height_um.

    ``exact`` evaluates the knife paths at every grid point (no interpolation error);
    otherwise the sampled profile is interpolated linearly (faster, within its tolerance).
    """
    spacing = _positive(spacing_mm, "spacing_mm", "a positive finite spacing in mm")
    if surface.x_mm.size < 2:
        return surface.x_mm.copy(), surface.height_um.copy()
    x0, x1 = surface.x_mm[0], surface.x_mm[-1]
    count = int(math.floor((x1 - x0) / spacing + 1e-9)) + 1
    x = np.minimum(x0 + spacing * np.arange(count), x1)  # rounding must not step past the last cusp
    if exact:
        return x, surface.geometry.heights_um(x)
    return x, np.interp(x, surface.x_mm, surface.height_um)
