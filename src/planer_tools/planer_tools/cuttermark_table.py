"""The one cuttermark table: simulator (ECAT), camera and diagnosis all pass marks as a ``CutterMarks``.

Convention (sections 3.5-3.6, the one that reproduces Tables 3.1, 3.2 and 3.4): a mark is the stretch
of surface cut by one knife pass between the two cusps that bound it; ``width_mm`` is the distance
between those cusps (or cut edges, with depth of cut), ``height_um`` the mean of the two cusp heights
above the mark's lowest point.  ``left_um``, ``right_um`` and ``bottom_um`` are heights above the
origin of the profile the marks came from (the deepest point, for ECAT).

Knives and revolutions are 0-based everywhere (knife 0 is the thesis's knife 1); -1 means unknown.
Columns a stage cannot fill yet are -1 (integers) or NaN (floats): a camera mark has no knife until the
encoders attribute it (``with_knives``), ECAT marks have no fitted curvature.  Heights are in um unless
``heights_normalised`` (a camera profile without absolute scale, as in ``SurfaceQuality``).
``knife_count`` and ``pitch_mm`` (eq. 3.1) describe the cut, where known.

Indexing with an integer gives a one-mark table whose columns are numpy scalars (``m.width_mm`` is a
number), iteration yields those; a boolean mask or index array gives a sub-table.  Pure numpy.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

__all__ = ["CutterMarks", "FLOAT_COLUMNS", "INT_COLUMNS"]

FLOAT_COLUMNS = ("x_mm", "width_mm", "height_um", "left_mm", "right_mm", "left_um", "right_um",
                 "bottom_um", "vertex_mm", "curvature_um_per_mm2", "knife_error_rad")
INT_COLUMNS = ("knife", "revolution", "slot")


@dataclass(frozen=True, eq=False)
class CutterMarks:
    """Complete cuttermarks, one row per mark, in order along x (module docstring)."""

    x_mm: np.ndarray  # the mark's lowest point
    width_mm: np.ndarray  # cusp to cusp
    height_um: np.ndarray  # mean of the two bounds above the lowest point
    left_mm: np.ndarray  # left bound: cusp x (or where the cut starts, with depth of cut)
    right_mm: np.ndarray
    left_um: np.ndarray  # height of the left bound above the profile's origin
    right_um: np.ndarray
    bottom_um: np.ndarray  # height of the lowest point above the profile's origin
    knife: np.ndarray  # 0-based knife that cut it, -1 unknown
    revolution: np.ndarray  # 0-based cutterhead turn (knife 0 opens it), -1 unknown
    vertex_mm: np.ndarray  # lowest point of the fitted knife path (camera); NaN if not fitted
    curvature_um_per_mm2: np.ndarray  # d2h/dx2 of the fitted arc (camera); NaN if not fitted
    knife_error_rad: np.ndarray  # spindle angle at the mark minus its knife's lowest-point angle
    slot: np.ndarray  # knife slot along the profile, 0 = the first mark's knife (diagnosis), -1 unknown
    knife_count: int = 0  # knives on the cutterhead (0: unknown)
    pitch_mm: float = float("nan")  # desired mark pitch v_f / (N n), eq. 3.1
    heights_normalised: bool = False  # heights relative (camera without absolute scale), not um

    @classmethod
    def build(cls, x_mm, width_mm, height_um, left_mm, right_mm, left_um, right_um, bottom_um, *,
              knife=None, revolution=None, vertex_mm=None, curvature_um_per_mm2=None,
              knife_error_rad=None, slot=None, knife_count: int = 0, pitch_mm: float = float("nan"),
              heights_normalised: bool = False) -> "CutterMarks":
        """A table from its columns; omitted columns are unknown (-1 or NaN).  Lengths must agree."""
        given = dict(x_mm=x_mm, width_mm=width_mm, height_um=height_um, left_mm=left_mm,
                     right_mm=right_mm, left_um=left_um, right_um=right_um, bottom_um=bottom_um,
                     vertex_mm=vertex_mm, curvature_um_per_mm2=curvature_um_per_mm2,
                     knife_error_rad=knife_error_rad, knife=knife, revolution=revolution, slot=slot)
        n = np.asarray(x_mm).size
        cols = {}
        for name, value in given.items():
            integer = name in INT_COLUMNS
            if value is None:
                cols[name] = np.full(n, -1 if integer else np.nan, int if integer else np.float64)
                continue
            arr = np.asarray(value, int if integer else np.float64).reshape(-1)
            if arr.size != n:
                raise ValueError(f"CutterMarks column {name}: got {arr.size} values; expected {n} "
                                 "(one per mark, as x_mm)")
            cols[name] = arr
        return cls(**cols, knife_count=int(knife_count), pitch_mm=float(pitch_mm),
                   heights_normalised=bool(heights_normalised))

    @classmethod
    def empty(cls, **scalars) -> "CutterMarks":
        e = np.empty(0)
        return cls.build(e, e, e, e, e, e, e, e, **scalars)

    def _columns(self):
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name in FLOAT_COLUMNS or f.name in INT_COLUMNS}

    def __len__(self) -> int:
        return int(np.size(self.x_mm))

    def __getitem__(self, index) -> "CutterMarks":
        return dataclasses.replace(self, **{k: v[index] for k, v in self._columns().items()})

    def __iter__(self):
        for i in range(len(self)):
            yield self[i]

    def __eq__(self, other) -> bool:
        if not isinstance(other, CutterMarks):
            return NotImplemented
        same = (self.knife_count, self.heights_normalised) == (other.knife_count, other.heights_normalised)
        same = same and np.array_equal(self.pitch_mm, other.pitch_mm, equal_nan=True)
        return same and all(np.array_equal(a, getattr(other, k), equal_nan=k in FLOAT_COLUMNS)
                            for k, a in self._columns().items())

    __hash__ = None

    @property
    def centre_mm(self) -> np.ndarray:
        """Mid-point of the bounding cusps."""
        return 0.5 * (self.left_mm + self.right_mm)

    def with_columns(self, **columns) -> "CutterMarks":
        """A copy with some columns (or the scalars) replaced; lengths must agree."""
        n = len(self)
        for name, value in columns.items():
            if name in INT_COLUMNS or name in FLOAT_COLUMNS:
                arr = np.asarray(value, int if name in INT_COLUMNS else np.float64).reshape(-1)
                if arr.size != n:
                    raise ValueError(f"CutterMarks column {name}: got {arr.size} values; expected {n}")
                columns[name] = arr
            elif name not in ("knife_count", "pitch_mm", "heights_normalised"):
                raise ValueError(f"CutterMarks has no column {name!r}")
        return dataclasses.replace(self, **columns)

    def with_knives(self, knife, revolution=None, knife_error_rad=None) -> "CutterMarks":
        """The attribution step: each mark's 0-based knife (and turn, angle error) filled in."""
        cols = {"knife": knife}
        if revolution is not None:
            cols["revolution"] = revolution
        if knife_error_rad is not None:
            cols["knife_error_rad"] = knife_error_rad
        return self.with_columns(**cols)

    def rescaled_heights(self, factor: float, origin: float = 0.0, new_origin: float = 0.0,
                         normalised: bool | None = None) -> "CutterMarks":
        """Heights in new units: level h becomes new_origin + (h - origin) * factor (widths and
        positions unchanged; mark heights and curvatures scale by ``factor``)."""
        f = float(factor)

        def level(h):
            return new_origin + (h - origin) * f
        return dataclasses.replace(
            self, height_um=self.height_um * f, left_um=level(self.left_um), right_um=level(self.right_um),
            bottom_um=level(self.bottom_um), curvature_um_per_mm2=self.curvature_um_per_mm2 * f,
            heights_normalised=self.heights_normalised if normalised is None else bool(normalised))
