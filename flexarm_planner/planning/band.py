"""The uncertainty a plan must tolerate: a robustness band (:class:`RobustnessBand`).

A real arm's springs are known to a few percent at best, and what it carries changes from one
move to the next.  A band says how far the arm may be from the arm file (and the request's
payload): every spring stiffness scaled by one factor anywhere in ``1 +- stiffness_uncertainty``,
and a tip payload anywhere in ``[payload_lower, payload_upper]`` kg (besides the arm file's).

A plan for a band is planned on a few arms sampled across it (:meth:`RobustnessBand.samples`:
``stiffness_samples`` factors evenly over the stiffness interval, times the payload interval's
ends, plus the nominal arm), as robust input shapers place their constraints at several
frequencies: it minimises the mean over those arms of J / J_qc (each arm's J, eq. 53, as a
multiple of that arm's quintic) and is never worse than the quintic at any of them
(:mod:`flexarm_planner.planning.robust`).

Pure data and its check; no ROS imports, nothing of the project but
:mod:`flexarm_planner.errors` and :mod:`.checks`.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from flexarm_planner.errors import PlanningRequestError
from flexarm_planner.planning.checks import finite_number

__all__ = ["RobustnessBand", "BandSample", "MAX_STIFFNESS_UNCERTAINTY", "STIFFNESS_SAMPLES",
           "NOMINAL", "NO_BAND_FOR_CALM"]

#: The widest stiffness band a request may ask for (relative): a spring known to within a
#: factor of two either way is not a model to plan on.
MAX_STIFFNESS_UNCERTAINTY = 0.5
#: Why a fastest calm move (duration 0) with a band is refused: the calm move's scan over
#: durations plans for the nominal arm.
NO_BAND_FOR_CALM = ("a robustness band (stiffness_uncertainty, payload_lower, payload_upper) is "
                    "not planned for by the fastest calm move (duration 0): give a duration, or "
                    "leave them 0")
#: Stiffness factors sampled across a band by default (odd: the nominal arm is one of them).
STIFFNESS_SAMPLES = 5


@dataclasses.dataclass(frozen=True)
class BandSample:
    """One arm of a band: every stiffness times ``stiffness_factor`` and ``payload`` kg at the
    tip besides the arm file's payload."""

    stiffness_factor: float
    payload: float

    def __str__(self) -> str:
        return f"k x{self.stiffness_factor:g}, payload {self.payload:g} kg"


@dataclasses.dataclass(frozen=True)
class RobustnessBand:
    """The uncertainty a plan must tolerate (all zero: none, the nominal plan).

    Attributes:
        stiffness_uncertainty: u, relative (0.2: every spring anywhere in 0.8-1.2 x its
            nominal stiffness, all scaled by one factor), in [0, MAX_STIFFNESS_UNCERTAINTY].
        payload_lower, payload_upper: the tip payload interval, kg besides the arm file's
            (0, 0: none); the request's own payload must lie in it.
        stiffness_samples: stiffness factors sampled evenly over [1 - u, 1 + u], odd, >= 3.

    Raises PlanningRequestError (a precise message per field) for values out of range.
    """

    stiffness_uncertainty: float = 0.0
    payload_lower: float = 0.0
    payload_upper: float = 0.0
    stiffness_samples: int = STIFFNESS_SAMPLES

    def __post_init__(self) -> None:
        u = finite_number(self.stiffness_uncertainty, "stiffness_uncertainty", "relative number")
        if not 0.0 <= u <= MAX_STIFFNESS_UNCERTAINTY:
            raise PlanningRequestError(
                f"stiffness_uncertainty must be in [0, {MAX_STIFFNESS_UNCERTAINTY:g}] (0.2: "
                f"+-20 %), got {u:g}")
        lo = finite_number(self.payload_lower, "payload_lower", "mass in kg")
        hi = finite_number(self.payload_upper, "payload_upper", "mass in kg")
        if lo < 0.0:
            raise PlanningRequestError(f"payload_lower must be >= 0 kg, got {lo:g} kg")
        if hi < lo:
            raise PlanningRequestError(f"payload band [{lo:g}, {hi:g}] kg: payload_upper must "
                                       "not be below payload_lower")
        s = self.stiffness_samples
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 3 or s % 2 == 0:
            raise PlanningRequestError(f"stiffness_samples must be an odd integer >= 3, got {s!r}")
        object.__setattr__(self, "stiffness_uncertainty", u)
        object.__setattr__(self, "payload_lower", lo)
        object.__setattr__(self, "payload_upper", hi)
        object.__setattr__(self, "stiffness_samples", int(s))

    @classmethod
    def of_request(cls, stiffness_uncertainty: float, payload_lower: float,
                   payload_upper: float, default: "RobustnessBand") -> "RobustnessBand | None":
        """The band of a request's three fields, where 0 means the node's (``default``'s): the
        stiffness uncertainty, and the payload interval when both its ends are 0; None when
        all three are 0 (the planner's settings give the band).  Raises as construction
        does."""
        u, lo, hi = float(stiffness_uncertainty), float(payload_lower), float(payload_upper)
        if u == 0.0 and lo == 0.0 and hi == 0.0:
            return None
        if lo == 0.0 and hi == 0.0:
            lo, hi = default.payload_lower, default.payload_upper
        return cls(u if u != 0.0 else default.stiffness_uncertainty, lo, hi)

    @property
    def active(self) -> bool:
        """Whether the band asks for anything beyond the nominal arm."""
        return self.stiffness_uncertainty > 0.0 or self.payload_upper > 0.0

    def check_payload(self, payload: float) -> None:
        """Raise PlanningRequestError unless the request's ``payload`` (kg) lies in the band's
        payload interval (a band without one allows any: the request's payload is then the
        only one planned for)."""
        if self.payload_upper > 0.0 and not (self.payload_lower <= payload <= self.payload_upper):
            raise PlanningRequestError(
                f"payload {payload:g} kg is outside the request's payload band "
                f"[{self.payload_lower:g}, {self.payload_upper:g}] kg (the payload planned for "
                "must be one the band allows)")

    def stiffness_factors(self) -> np.ndarray:
        """The sampled stiffness factors, (stiffness_samples,) from 1 - u to 1 + u (1 alone
        without a stiffness band)."""
        u = self.stiffness_uncertainty
        if u == 0.0:
            return np.ones(1)
        f = np.linspace(1.0 - u, 1.0 + u, self.stiffness_samples)
        f[self.stiffness_samples // 2] = 1.0  # exactly: the nominal arm is the planner's own
        return f

    def samples(self, payload: float = 0.0) -> tuple[BandSample, ...]:
        """The arms a plan for the band is planned on, the nominal one (factor 1, the request's
        ``payload``) first: every sampled stiffness factor with each end of the payload
        interval (the request's payload alone without one)."""
        payloads = ((self.payload_lower, self.payload_upper) if self.payload_upper > 0.0
                    else (payload,))
        nominal = BandSample(1.0, float(payload))
        out = [nominal]
        for q in dict.fromkeys(payloads):
            for f in self.stiffness_factors():
                s = BandSample(float(f), float(q))
                if s not in out:
                    out.append(s)
        return tuple(out)

    def describe(self) -> str:
        """The band in words ("stiffness +-20 %, payload 0-0.3 kg")."""
        parts = []
        if self.stiffness_uncertainty > 0.0:
            parts.append(f"stiffness +-{100 * self.stiffness_uncertainty:g} %")
        if self.payload_upper > 0.0:
            parts.append(f"payload {self.payload_lower:g}-{self.payload_upper:g} kg")
        return ", ".join(parts) if parts else "none"


#: No band: the nominal plan.
NOMINAL = RobustnessBand()
