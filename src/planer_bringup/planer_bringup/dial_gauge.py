"""The static run-out measurement of the cutting scenarios: a dial test indicator on the stopped spindle.

Section 8.2: the cutterhead, mounted on the spindle, is turned by hand under a dial test indicator
(DTI) set to zero at the reference knife's highest point; every other knife is read relative to it,
so the reference knife is 0 by definition.  Appendix D: Mitutoyo 543-391B, 1 um resolution, 3 um
accuracy.  Section 8.4: the repeatability of these readings is within 1-3 um (run-out added when the
cutterhead is turned by hand).

Error model (choice): reading_k = the true run-out of knife k relative to the reference knife plus a
setting error drawn uniformly in +-``error_um``, independent per knife (it lumps that knife's
hand-turned peak and the zeroing), then read to the nearest graduation (``resolution_um``), so
|reading - true| <= error_um + resolution_um / 2.  Uniform because the thesis gives a bound
("within 1-3 um"), not a distribution.  ``DialGauge()`` = 1 um graduation, 2 um setting error (the
middle of section 8.4's range); the secondary loop uses 3 um (the top of it).  Seeded: a numpy Generator
from ``SeedSequence([seed, DIAL_GAUGE_STREAM])``, one draw per knife, the reference knife's discarded,
so the readings depend on the scenario seed only and not on the plant's noise streams (spawned from
``SeedSequence(seed)``).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = ["DialGauge", "DIAL_GAUGE_STREAM", "THESIS_DTI_RESOLUTION_UM", "THESIS_REPEATABILITY_UM"]

DIAL_GAUGE_STREAM = 86                    # the gauge's stream of the scenario seed
THESIS_DTI_RESOLUTION_UM = 1.0            # Appendix D: Mitutoyo 543-391B resolution 0.001 mm
THESIS_REPEATABILITY_UM = (1.0, 3.0)      # section 8.4: repeatability of the TIR measurements


def _finite(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(float(v))


@dataclass(frozen=True)
class DialGauge:
    """A dial test indicator read to the nearest graduation, with a per-knife setting error.

    ``resolution_um``: the graduation [um], > 0.  ``error_um``: the setting error's bound [um], >= 0
    (uniform in +-error_um, module docstring).
    """

    resolution_um: float = THESIS_DTI_RESOLUTION_UM
    error_um: float = 2.0
    instrument: ClassVar[str] = "dial gauge"

    def __post_init__(self):
        if not (_finite(self.resolution_um) and self.resolution_um > 0):
            raise ValueError(f"DialGauge resolution_um = {self.resolution_um!r}: expected a finite graduation "
                             "> 0 um (the thesis' DTI: 1 um)")
        if not (_finite(self.error_um) and self.error_um >= 0):
            raise ValueError(f"DialGauge error_um = {self.error_um!r}: expected a finite setting error >= 0 um "
                             "(section 8.4: 1-3 um)")

    @property
    def max_error_um(self) -> float:
        """The largest |reading - true| the gauge can give: setting error plus half a graduation."""
        return float(self.error_um) + 0.5 * float(self.resolution_um)

    def measure(self, head_or_true_runouts, seed: int, reference_knife: int | None = None) -> tuple:
        """Run-outs [um] relative to the reference knife (0 there), one per knife, read on this gauge.

        ``head_or_true_runouts``: a cutterhead (``runout_um`` and ``reference_knife``) or the knives'
        true run-outs [um]; ``reference_knife`` (0-based) overrides the cutterhead's (default 0 for a
        sequence).  ``seed``: the scenario seed, an integer >= 0.
        """
        if hasattr(head_or_true_runouts, "runout_um"):
            runouts = head_or_true_runouts.runout_um
            if reference_knife is None:
                reference_knife = getattr(head_or_true_runouts, "reference_knife", 0)
        else:
            runouts = head_or_true_runouts
        true = self.relative_runouts(runouts, 0 if reference_knife is None else reference_knife)
        ref = 0 if reference_knife is None else int(reference_knife)
        if not (isinstance(seed, numbers.Integral) and not isinstance(seed, bool) and seed >= 0):
            raise ValueError(f"DialGauge.measure seed = {seed!r}: expected an integer >= 0 (the scenario seed)")
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), DIAL_GAUGE_STREAM]))
        err = rng.uniform(-self.error_um, self.error_um, len(true))
        q = float(self.resolution_um)
        out = [q * float(np.round((t + e) / q)) + 0.0 for t, e in zip(true, err)]
        out[ref] = 0.0
        return tuple(out)

    @staticmethod
    def relative_runouts(runouts, reference_knife: int = 0) -> tuple:
        """True run-outs [um] relative to the reference knife (what an exact gauge would read)."""
        try:
            values = [float(v) for v in runouts]
        except (TypeError, ValueError):
            raise ValueError(f"DialGauge: run-outs = {runouts!r}: expected a sequence of finite numbers [um]") from None
        if not values or not all(math.isfinite(v) for v in values):
            raise ValueError(f"DialGauge: run-outs = {runouts!r}: expected at least one knife, each a finite run-out "
                             "[um]")
        if not (isinstance(reference_knife, numbers.Integral) and not isinstance(reference_knife, bool)
                and 0 <= reference_knife < len(values)):
            raise ValueError(f"DialGauge: reference_knife = {reference_knife!r}: expected an integer "
                             f"0..{len(values) - 1} (0-based knife index)")
        r0 = values[int(reference_knife)]
        return tuple(v - r0 + 0.0 for v in values)

    def to_dict(self) -> dict:
        """What the JSON says about the instrument."""
        return {"instrument": self.instrument, "resolution_um": float(self.resolution_um),
                "error_um": float(self.error_um), "max_error_um": self.max_error_um,
                "error_model": f"setting error uniform in +-{self.error_um:g} um per knife (section 8.4: 1-3 um), "
                               f"read to the nearest {self.resolution_um:g} um graduation; reference knife 0"}
