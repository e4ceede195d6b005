"""Arm parameters of an n-link planar flexible arm (paper eq. 68 defaults).

Pure Python: no ROS imports.  The same :class:`ArmParameters` object is used by
the planner, the trainer, the simulator and the evaluation, so that every
equation sees the same numbers.

The parameters file is a ROS 2 parameters YAML (``config/arm.yaml``)::

    /**:
      ros__parameters:
        arm:
          joint_names: [joint1, joint2, joint3]
          lengths: [2.0, 1.0, 1.0]
          ...
"""
from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from pathlib import Path
from typing import Any, Callable, Mapping, NamedTuple, Sequence

import numpy as np
import yaml

from flexarm_planner.errors import ConfigurationError

__all__ = [
    "ArmArrays",
    "ArmParameterError",
    "ArmParameters",
    "STIFFNESS_FORMULAS",
    "load_arm",
    "save_arm",
    "default_arm",
]


class ArmParameterError(ConfigurationError):
    """Raised for an invalid arm parameter; the message names the field."""


class ArmArrays(NamedTuple):
    """The arm as the compiled kernels take it (:mod:`flexarm_planner.physics.kernels`): one
    argument, read-only contiguous float64 arrays, each (n,)."""

    #: link lengths l_i, m
    l: np.ndarray
    #: link masses m_i, kg
    m: np.ndarray
    #: joint-to-centroid distances l_ig, m
    lg: np.ndarray
    #: joint stiffnesses k_i, N m/rad
    k: np.ndarray
    #: joint limits, rad
    lower: np.ndarray
    upper: np.ndarray


def _cantilever(E: float, I: np.ndarray, l: np.ndarray) -> np.ndarray:
    # Tip stiffness of a cantilever 3EI/l^3 times l^2 gives a torsion stiffness about the joint.
    return 3.0 * E * I / l


def _clamped_guided(E: float, I: np.ndarray, l: np.ndarray) -> np.ndarray:
    # Alternative first-mode estimate (guided end): 12EI/l^3 * l^2.
    return 12.0 * E * I / l


#: Named stiffness formulas k_i = f(E, I_i, l_i). Recorded with every trained model.
STIFFNESS_FORMULAS: dict[str, Callable[[float, np.ndarray, np.ndarray], np.ndarray]] = {
    "cantilever_3EI_over_l": _cantilever,
    "guided_12EI_over_l": _clamped_guided,
}

_LIMIT = 0.75 * math.pi


@dataclasses.dataclass(frozen=True)
class ArmParameters:
    """Planar n-link flexible arm, one torsion spring per link (paper Fig. 2, eq. 68).

    All per-link fields are tuples of length n.  Each link is a point mass at
    its centroid (the paper's ``I_jOi = m_j d^2``).

    Attributes:
        lengths: l_i, m.
        masses: m_i, kg.
        centroids: l_ig, distance of link i's centroid from joint i, m (0 <= l_ig <= l_i).
        area_moments: I_i, second moment of area of the link section, m^4.
        youngs_modulus: E, Pa.
        stiffness_formula: key of :data:`STIFFNESS_FORMULAS`.
        joint_lower_limits, joint_upper_limits: rad.
        joint_names: names used in ROS messages.
        stiffness_override: optional explicit k_i (N m/rad), replaces the formula when given.
    """

    lengths: tuple[float, ...] = (2.0, 1.0, 1.0)
    masses: tuple[float, ...] = (100.0, 50.0, 250.0)
    centroids: tuple[float, ...] = (1.0, 0.5, 1.0)
    area_moments: tuple[float, ...] = (300e-8, 200e-8, 100e-8)
    youngs_modulus: float = 0.7e11
    stiffness_formula: str = "cantilever_3EI_over_l"
    joint_lower_limits: tuple[float, ...] = (-_LIMIT, -_LIMIT, -_LIMIT)
    joint_upper_limits: tuple[float, ...] = (_LIMIT, _LIMIT, _LIMIT)
    joint_names: tuple[str, ...] = ("joint1", "joint2", "joint3")
    stiffness_override: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("lengths", "masses", "centroids", "area_moments",
                     "joint_lower_limits", "joint_upper_limits"):
            object.__setattr__(self, name, _float_tuple(name, getattr(self, name)))
        if self.stiffness_override is not None:
            object.__setattr__(self, "stiffness_override",
                               _float_tuple("stiffness_override", self.stiffness_override))
        object.__setattr__(self, "joint_names", tuple(str(j) for j in self.joint_names))
        self._validate()

    # ------------------------------------------------------------------ validation
    def _validate(self) -> None:
        n = len(self.lengths)
        if n < 1:
            raise ArmParameterError("lengths: the arm needs at least one link")
        fields = ["masses", "centroids", "area_moments", "joint_lower_limits",
                  "joint_upper_limits", "joint_names"]
        if self.stiffness_override is not None:
            fields.append("stiffness_override")
        for name in fields:
            if len(getattr(self, name)) != n:
                raise ArmParameterError(
                    f"{name}: expected {n} values (one per link, as in lengths), "
                    f"got {len(getattr(self, name))}")
        for name in ("lengths", "masses", "area_moments"):
            values = np.asarray(getattr(self, name))
            if np.any(values <= 0.0):
                i = int(np.argmax(values <= 0.0))
                raise ArmParameterError(f"{name}[{i}] = {values[i]}: must be positive")
        for i, (lg, l) in enumerate(zip(self.centroids, self.lengths)):
            if not 0.0 <= lg <= l:
                raise ArmParameterError(
                    f"centroids[{i}] = {lg}: centroid must lie on the link, in [0, {l}] m")
        if not (math.isfinite(self.youngs_modulus) and self.youngs_modulus > 0.0):
            raise ArmParameterError(
                f"youngs_modulus = {self.youngs_modulus}: must be positive and finite")
        if self.stiffness_formula not in STIFFNESS_FORMULAS:
            raise ArmParameterError(
                f"stiffness_formula = {self.stiffness_formula!r}: unknown, choose one of "
                f"{sorted(STIFFNESS_FORMULAS)}")
        if self.stiffness_override is not None and any(k <= 0 for k in self.stiffness_override):
            raise ArmParameterError("stiffness_override: every k_i must be positive")
        for i, (lo, hi) in enumerate(zip(self.joint_lower_limits, self.joint_upper_limits)):
            if not lo < hi:
                raise ArmParameterError(
                    f"joint_lower_limits[{i}] = {lo} must be below joint_upper_limits[{i}] = {hi}")
        if len(set(self.joint_names)) != n:
            raise ArmParameterError(f"joint_names: names must be unique, got {list(self.joint_names)}")

    # ------------------------------------------------------------------ derived
    @property
    def n(self) -> int:
        """Number of links / joints."""
        return len(self.lengths)

    # The arrays below are computed once per (frozen) instance and read-only: they are read
    # on every objective call and every online request.
    @functools.cached_property
    def stiffness(self) -> np.ndarray:
        """k_i, N m/rad, shape (n,)."""
        if self.stiffness_override is not None:
            return _read_only(self.stiffness_override)
        return _read_only(STIFFNESS_FORMULAS[self.stiffness_formula](
            self.youngs_modulus, np.asarray(self.area_moments), np.asarray(self.lengths)))

    @functools.cached_property
    def lower(self) -> np.ndarray:
        return _read_only(self.joint_lower_limits)

    @functools.cached_property
    def upper(self) -> np.ndarray:
        return _read_only(self.joint_upper_limits)

    @functools.cached_property
    def _kernel_arrays(self) -> ArmArrays:
        return ArmArrays(_read_only(self.lengths), _read_only(self.masses),
                         _read_only(self.centroids), self.stiffness, self.lower, self.upper)

    def arrays(self) -> ArmArrays:
        """The arm's arrays for the compiled kernels (lengths, masses, centroids, stiffness,
        joint limits), computed once."""
        return self._kernel_arrays

    def to_dict(self) -> dict[str, Any]:
        d = {
            "joint_names": list(self.joint_names),
            "lengths": list(self.lengths),
            "masses": list(self.masses),
            "centroids": list(self.centroids),
            "area_moments": list(self.area_moments),
            "youngs_modulus": float(self.youngs_modulus),
            "stiffness_formula": self.stiffness_formula,
            "joint_lower_limits": list(self.joint_lower_limits),
            "joint_upper_limits": list(self.joint_upper_limits),
        }
        if self.stiffness_override is not None:
            d["stiffness_override"] = list(self.stiffness_override)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ArmParameters":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ArmParameterError(f"{sorted(unknown)[0]}: unknown arm parameter "
                                    f"(known: {sorted(known)})")
        kwargs = {k: (tuple(v) if isinstance(v, (list, tuple)) else v) for k, v in data.items()}
        if "youngs_modulus" in kwargs:
            kwargs["youngs_modulus"] = _float_scalar("youngs_modulus", kwargs["youngs_modulus"])
        return cls(**kwargs)

    def fingerprint(self) -> str:
        """Stable SHA-256 (16 hex chars) of the physical parameters.

        Joint names are excluded (renaming joints does not change the physics);
        values are rounded to 12 significant digits so YAML round trips are stable.
        """
        d = self.to_dict()
        d.pop("joint_names")
        d["stiffness"] = [float(f"{k:.12g}") for k in self.stiffness]
        canon = json.dumps({k: _round(v) for k, v in sorted(d.items())}, sort_keys=True)
        return hashlib.sha256(canon.encode()).hexdigest()[:16]

    def scaled(self, stiffness_factor: float = 1.0, payload_factor: float = 1.0) -> "ArmParameters":
        """A copy with all k_i times ``stiffness_factor`` and the last link's mass times
        ``payload_factor`` (robustness studies: the real arm differs from the model)."""
        masses = list(self.masses)
        masses[-1] *= payload_factor
        return dataclasses.replace(
            self, masses=tuple(masses),
            stiffness_override=tuple(float(k) * stiffness_factor for k in self.stiffness))


def _read_only(values: Any) -> np.ndarray:
    a = np.array(values, dtype=float)  # a copy, contiguous
    a.setflags(write=False)
    return a


def _round(v: Any) -> Any:
    if isinstance(v, float):
        return float(f"{v:.12g}")
    if isinstance(v, list):
        return [_round(x) for x in v]
    return v


def _float_scalar(name: str, v: Any) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ArmParameterError(f"{name}: expected a number, got {v!r}") from None
    if not math.isfinite(f):
        raise ArmParameterError(f"{name}: must be finite, got {v!r}")
    return f


def _float_tuple(name: str, values: Sequence[Any]) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__len__"):
        raise ArmParameterError(f"{name}: expected a list of numbers, got {values!r}")
    out = []
    for i, v in enumerate(values):
        out.append(_float_scalar(f"{name}[{i}]", v))
    return tuple(out)


def default_arm() -> ArmParameters:
    """The paper's 3-link arm (eq. 68)."""
    return ArmParameters()


def load_arm(path: str | Path) -> ArmParameters:
    """Load arm parameters from a ROS parameters YAML (``/**: ros__parameters: arm: {...}``)
    or a plain mapping with an ``arm`` key or the fields at top level."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ArmParameterError(f"arm parameters file not found: {path}") from None
    except yaml.YAMLError as exc:
        raise ArmParameterError(f"arm parameters file {path} is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ArmParameterError(f"arm parameters file {path}: expected a mapping")
    # Unwrap the ROS parameter file layout: <node or /**>: ros__parameters: arm: ...
    for value in data.values():
        if isinstance(value, dict) and "ros__parameters" in value:
            data = value["ros__parameters"]
            break
    if "arm" in data:
        data = data["arm"]
    return ArmParameters.from_dict(data)


def save_arm(arm: ArmParameters, path: str | Path) -> None:
    """Write ``arm`` as a ROS parameters YAML that :func:`load_arm` (and a ROS node) reads."""
    Path(path).write_text(yaml.safe_dump({"/**": {"ros__parameters": {"arm": arm.to_dict()}}},
                                         sort_keys=False))
