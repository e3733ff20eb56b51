"""Knowledge base of identified models and controller gains (section 7.6), persisted as YAML.

Section 7.6: identification and controller optimisation run on demand; the results are kept and
the controller runs on fixed gains until a re-identification is requested.  Only K_r and alpha
are re-tuned when the process changes (R fixed; V, Z depend on the noise, not the dynamics).
Here an entry is keyed by the cutterhead mass [g] (which changes the dynamics, section 6.5.3:
no cutterhead, 106 g, 190 g, 293 g) and the spindle speed [rpm]; it holds the identified model
(and the inter-sample grey-box model, if any) and the tuning (alpha, beta, rho, gamma, kr).

``lookup(mass_g, rpm)``: entries of the same cutterhead (|mass difference| <= ``mass_tolerance_g``)
and the nearest speed.  The file is written atomically (temporary file + rename) and re-read at
start (``KnowledgeBase.load``); a malformed file raises ``KnowledgeBaseError`` naming the entry
and field.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass, field

import yaml

from .inter_sample import InterSampleModel
from .plant_model import IdentificationError, StateSpaceModel

__all__ = ["KnowledgeBase", "KnowledgeBaseEntry", "KnowledgeBaseError"]

SCHEMA_VERSION = 1


class KnowledgeBaseError(ValueError):
    """The knowledge-base file or an entry is invalid; the message says where."""


def _num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass
class KnowledgeBaseEntry:
    cutterhead_mass_g: float
    rpm: float
    model: StateSpaceModel
    alpha: float
    beta: float = 1.0
    rho: float = 1.0
    gamma: float = 1.0
    kr: float | None = None
    inter_sample: InterSampleModel | None = None
    model_order: int = 0
    fit_pct: float = math.nan
    created_s: float = field(default_factory=time.time)
    note: str = ""

    def gains(self) -> dict:
        """Keyword arguments for ``ControllerConfig`` / ``SpindleController.set_model``."""
        return {"alpha": self.alpha, "beta": self.beta, "rho": self.rho, "gamma": self.gamma, "kr": self.kr}

    def to_dict(self) -> dict:
        return {"cutterhead_mass_g": float(self.cutterhead_mass_g), "rpm": float(self.rpm),
                "alpha": float(self.alpha), "beta": float(self.beta), "rho": float(self.rho),
                "gamma": float(self.gamma), "kr": None if self.kr is None else float(self.kr),
                "model_order": int(self.model_order or self.model.order),
                "fit_pct": None if not math.isfinite(self.fit_pct) else float(self.fit_pct),
                "created_s": float(self.created_s), "note": self.note, "model": self.model.to_dict(),
                "inter_sample": self.inter_sample.to_dict() if self.inter_sample is not None else None}

    @classmethod
    def from_dict(cls, d: dict, where: str = "entry") -> "KnowledgeBaseEntry":
        if not isinstance(d, dict):
            raise KnowledgeBaseError(f"{where}: expected a mapping, got {type(d).__name__}")
        for key in ("cutterhead_mass_g", "rpm", "alpha", "model"):
            if key not in d:
                raise KnowledgeBaseError(f"{where}: missing field '{key}'")
        for key in ("cutterhead_mass_g", "rpm", "alpha", "beta", "rho", "gamma"):
            if key in d and not (_num(d[key]) and d[key] >= 0 and (key == "cutterhead_mass_g" or d[key] > 0)):
                raise KnowledgeBaseError(f"{where}.{key} = {d[key]!r}: expected a finite positive number")
        if d.get("kr") is not None and not _num(d["kr"]):
            raise KnowledgeBaseError(f"{where}.kr = {d['kr']!r}: expected a finite number or null")
        try:
            model = StateSpaceModel.from_dict(d["model"])
            grey = InterSampleModel.from_dict(d["inter_sample"]) if d.get("inter_sample") else None
        except (IdentificationError, AttributeError, TypeError) as err:
            raise KnowledgeBaseError(f"{where}.model: {err}") from err
        fit = d.get("fit_pct")
        return cls(float(d["cutterhead_mass_g"]), float(d["rpm"]), model, float(d["alpha"]), float(d.get("beta", 1.0)),
                   float(d.get("rho", 1.0)), float(d.get("gamma", 1.0)),
                   None if d.get("kr") is None else float(d["kr"]), grey, int(d.get("model_order", model.order)),
                   math.nan if fit is None else float(fit), float(d.get("created_s", 0.0)), str(d.get("note", "")))


class KnowledgeBase:
    """Entries keyed by (cutterhead mass, speed); YAML persistence."""

    def __init__(self, entries=None, mass_tolerance_g: float = 5.0):
        self.entries: list[KnowledgeBaseEntry] = list(entries or [])
        self.mass_tolerance_g = float(mass_tolerance_g)

    def __len__(self) -> int:
        return len(self.entries)

    def store(self, entry: KnowledgeBaseEntry, rpm_tolerance: float = 1.0) -> None:
        """Add, replacing an entry of the same cutterhead and speed (within ``rpm_tolerance``)."""
        if not isinstance(entry, KnowledgeBaseEntry):
            raise KnowledgeBaseError(f"store: expected a KnowledgeBaseEntry, got {type(entry).__name__}")
        self.entries = [e for e in self.entries
                        if not (abs(e.cutterhead_mass_g - entry.cutterhead_mass_g) <= self.mass_tolerance_g
                                and abs(e.rpm - entry.rpm) <= rpm_tolerance)]
        self.entries.append(entry)
        self.entries.sort(key=lambda e: (e.cutterhead_mass_g, e.rpm))

    def lookup(self, cutterhead_mass_g: float, rpm: float) -> KnowledgeBaseEntry | None:
        """The entry of this cutterhead at the nearest speed, or None."""
        same = [e for e in self.entries if abs(e.cutterhead_mass_g - cutterhead_mass_g) <= self.mass_tolerance_g]
        if not same:
            return None
        return min(same, key=lambda e: (abs(e.rpm - rpm), -e.created_s))

    def to_dict(self) -> dict:
        return {"schema_version": SCHEMA_VERSION, "source": "spindle_control knowledge base (thesis section 7.6)",
                "entries": [e.to_dict() for e in self.entries]}

    def save(self, path) -> None:
        """Atomic write: a reader never sees a half-written file."""
        path = os.fspath(path)
        directory = os.path.dirname(os.path.abspath(path))
        os.makedirs(directory, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".kb-", suffix=".yaml", dir=directory)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                yaml.safe_dump(self.to_dict(), fh, sort_keys=False)
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise

    @classmethod
    def load(cls, path, missing_ok: bool = True) -> "KnowledgeBase":
        path = os.fspath(path)
        if not os.path.exists(path):
            if missing_ok:
                return cls()
            raise KnowledgeBaseError(f"{path}: no such knowledge-base file")
        try:
            with open(path, encoding="utf-8") as fh:
                data = yaml.safe_load(fh)
        except yaml.YAMLError as err:
            raise KnowledgeBaseError(f"{path}: not valid YAML ({' '.join(str(err).split())})") from None
        except (OSError, UnicodeDecodeError) as err:
            raise KnowledgeBaseError(f"{path}: cannot read ({getattr(err, 'strerror', None) or err}); expected a "
                                     "YAML knowledge-base file") from None
        if data is None:
            return cls()
        if not isinstance(data, dict) or not isinstance(data.get("entries", []), list):
            raise KnowledgeBaseError(f"{path}: expected a mapping with a list 'entries'")
        if data.get("schema_version", SCHEMA_VERSION) != SCHEMA_VERSION:
            raise KnowledgeBaseError(f"{path}: schema_version {data.get('schema_version')!r}, "
                                     f"expected {SCHEMA_VERSION}")
        return cls([KnowledgeBaseEntry.from_dict(d, f"{path}: entries[{i}]") for i, d in enumerate(data["entries"])])
