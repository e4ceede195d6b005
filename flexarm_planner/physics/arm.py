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

The springs are given either by the beam's Young's modulus and second moments of area
(``youngs_modulus``, ``area_moments``, ``stiffness_formula``) or directly as ``stiffness``
[N m/rad] (what ``flexarm identify`` writes).  ``payload`` [kg] is a point mass at the tip of
the last link; ``damping_ratios`` is the structural damping of each spring (the simulated
"true" arm only: the planner's models are undamped).  Examples: ``config/arms/``.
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
    "MOTION_LIMIT_FIELDS",
    "PAPER_ACCELERATION_LIMITS",
    "PAPER_TORQUE_LIMITS",
    "PAPER_VELOCITY_LIMITS",
    "STIFFNESS_FORMULAS",
    "load_arm",
    "lumped_tip",
    "save_arm",
    "default_arm",
    "MAX_LINKS",
]

#: The largest arm the planner takes (the kernels and the network are sized per arm; the
#: tests cover n = 1 to 6).
MAX_LINKS = 6


class ArmParameterError(ConfigurationError):
    """Raised for an invalid arm parameter; the message names the field."""


def lumped_tip(mass: Any, centroid: Any, length: Any, payload: Any) -> tuple[Any, Any]:
    """The last link's point mass ``mass`` kg at ``centroid`` m from its joint and a payload
    ``payload`` kg at its tip (``length`` m) as one point mass: (mass + payload kg, their
    common centroid m) (:attr:`ArmParameters.effective_masses`).  Arithmetic only, so floats,
    numpy arrays and torch tensors alike, broadcast (a payload per request: the differentiable
    models' :meth:`~flexarm_planner.physics.differentiable.TorchArm.with_payloads`)."""
    total = mass + payload
    return total, (mass * centroid + payload * length) / total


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
    # (with a tip payload, m[-1] and lg[-1] are those of the last link and the payload lumped
    # into one point mass: ArmParameters.effective_masses)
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

#: Motor limits of the paper's arm (the paper gives none): the peaks over the 643 PSO plans and
#: their quintics (1 s motions from rest at 0, models/pso_database.npz) times 1.25, rounded up;
#: ``tools/derive_limits.py`` computes them (docs/physics.md, "Motor limits").
PAPER_VELOCITY_LIMITS = (14.0, 12.0, 13.0)               # rad/s
PAPER_ACCELERATION_LIMITS = (130.0, 110.0, 140.0)        # rad/s^2
PAPER_TORQUE_LIMITS = (140000.0, 63000.0, 47000.0)       # N m

#: The three motor-limit fields, in the row order of ``ArmParameters.motion_limits``.
MOTION_LIMIT_FIELDS = ("velocity_limits", "acceleration_limits", "torque_limits")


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
        velocity_limits: top joint speed |theta_i'|, rad/s (+inf: none).
        acceleration_limits: top joint acceleration |theta_i''|, rad/s^2 (+inf: none).
        torque_limits: top joint torque |tau_i| of the rigid inverse dynamics
            tau = M theta'' + c (eq. 15-27), N m (+inf: none).  The three motor limits
            constrain plans (:mod:`flexarm_planner.physics.limits`), not the physics: they
            are not part of :meth:`fingerprint`.  None (or an arm file without them): no
            limit, +inf on every joint; :func:`default_arm` and ``config/arm.yaml`` carry the
            paper arm's derived defaults (``PAPER_*_LIMITS``).
        stiffness_override: optional explicit k_i (N m/rad), replaces the formula when given
            (the arm file's key ``stiffness``; then ``area_moments`` may be left out).
        payload: point mass at the tip of the last link, kg (>= 0).  The model's links are
            point masses without rotational inertia (the paper's); the payload and the last
            link's mass are lumped into one point mass at their common centroid
            (:attr:`effective_masses`), which leaves out the rotational inertia
            m_n m_p (l_n - l_ng)^2 / (m_n + m_p) of the pair about it (zero when the
            centroid is at the tip, as on the paper's arm).
        damping_ratios: structural damping ratio zeta_i of each spring (>= 0, < 1), or None
            (undamped).  Spring i's damping coefficient is c_i = 2 zeta_i sqrt(k_i M_ii(0)),
            M(0) the mass matrix of the stretched arm
            (:func:`flexarm_planner.physics.dynamics.damping_coefficients`).  Only
            the simulator's true arm is damped (:mod:`flexarm_planner.physics.coupled`); the
            planner's models are not, and it is not part of :meth:`fingerprint`.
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
    velocity_limits: tuple[float, ...] | None = None
    acceleration_limits: tuple[float, ...] | None = None
    torque_limits: tuple[float, ...] | None = None
    payload: float = 0.0
    damping_ratios: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for name in ("lengths", "masses", "centroids", "joint_lower_limits",
                     "joint_upper_limits"):
            object.__setattr__(self, name, _float_tuple(name, getattr(self, name)))
        if self.area_moments is None:
            if self.stiffness_override is None:
                raise ArmParameterError("area_moments: needed unless the springs are given "
                                        "directly as stiffness")
        else:
            object.__setattr__(self, "area_moments",
                               _float_tuple("area_moments", self.area_moments))
        object.__setattr__(self, "payload", _float_scalar("payload", self.payload))
        if self.damping_ratios is not None:
            object.__setattr__(self, "damping_ratios",
                               _float_tuple("damping_ratios", self.damping_ratios))
        for name in MOTION_LIMIT_FIELDS:  # None: no limit on any joint
            value = getattr(self, name)
            value = (math.inf,) * len(self.lengths) if value is None else value
            object.__setattr__(self, name, _float_tuple(name, value, allow_inf=True))
        if self.stiffness_override is not None:
            object.__setattr__(self, "stiffness_override",
                               _float_tuple("stiffness_override", self.stiffness_override))
        object.__setattr__(self, "joint_names", tuple(str(j) for j in self.joint_names))
        self._validate()

    # ------------------------------------------------------------------ validation
    def _validate(self) -> None:
        n = len(self.lengths)
        if not 1 <= n <= MAX_LINKS:
            raise ArmParameterError(f"lengths: the arm has {n} links; flexarm plans arms of 1 "
                                    f"to {MAX_LINKS} links")
        fields = ["masses", "centroids", "joint_lower_limits",
                  "joint_upper_limits", "joint_names", *MOTION_LIMIT_FIELDS]
        for optional in ("area_moments", "stiffness_override", "damping_ratios"):
            if getattr(self, optional) is not None:
                fields.append(optional)
        for name in fields:
            if len(getattr(self, name)) != n:
                hint = (" (or None: the springs are given as stiffness)"
                        if name == "area_moments" and self.stiffness_override is not None else "")
                raise ArmParameterError(
                    f"{name}: expected {n} values (one per link, as in lengths), "
                    f"got {len(getattr(self, name))}{hint}")
        for name in ("lengths", "masses", "area_moments"):
            if getattr(self, name) is None:
                continue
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
        if self.stiffness_override is not None:
            for i, k in enumerate(self.stiffness_override):
                if not k > 0.0:
                    raise ArmParameterError(f"stiffness[{i}] = {k}: every spring stiffness k_i "
                                            "must be positive (N m/rad)")
        if not self.payload >= 0.0:
            raise ArmParameterError(f"payload = {self.payload}: the tip payload must be >= 0 kg")
        if self.damping_ratios is not None:
            for i, z in enumerate(self.damping_ratios):
                if not 0.0 <= z < 1.0:
                    raise ArmParameterError(f"damping_ratios[{i}] = {z}: a damping ratio lies "
                                            "in [0, 1)")
        for i, (lo, hi) in enumerate(zip(self.joint_lower_limits, self.joint_upper_limits)):
            if not lo < hi:
                raise ArmParameterError(
                    f"joint_lower_limits[{i}] = {lo} must be below joint_upper_limits[{i}] = {hi}")
        for name, unit in zip(MOTION_LIMIT_FIELDS, ("rad/s", "rad/s^2", "N m")):
            for i, v in enumerate(getattr(self, name)):
                if not v > 0.0:
                    raise ArmParameterError(f"{name}[{i}] = {v}: must be positive ({unit}; "
                                            f".inf for no limit)")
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
    def effective_masses(self) -> tuple[np.ndarray, np.ndarray]:
        """(masses, centroids) (n,) each as the model sees them: the tip payload lumped with
        the last link's point mass at their common centroid (see ``payload``)."""
        m = np.array(self.masses, dtype=float)
        lg = np.array(self.centroids, dtype=float)
        if self.payload > 0.0:
            m[-1], lg[-1] = lumped_tip(m[-1], lg[-1], self.lengths[-1], self.payload)
        return _read_only(m), _read_only(lg)

    @property
    def damped(self) -> bool:
        """Whether any spring has a damping ratio above 0."""
        return self.damping_ratios is not None and any(z > 0.0 for z in self.damping_ratios)

    @functools.cached_property
    def lower(self) -> np.ndarray:
        return _read_only(self.joint_lower_limits)

    @functools.cached_property
    def upper(self) -> np.ndarray:
        return _read_only(self.joint_upper_limits)

    @functools.cached_property
    def motion_limits(self) -> np.ndarray:
        """(3, n) read-only: velocity (rad/s), acceleration (rad/s^2) and torque (N m) limits
        per joint, rows in the order of :data:`MOTION_LIMIT_FIELDS` (+inf: none)."""
        return _read_only([getattr(self, name) for name in MOTION_LIMIT_FIELDS])

    @functools.cached_property
    def _kernel_arrays(self) -> ArmArrays:
        m, lg = self.effective_masses
        return ArmArrays(_read_only(self.lengths), m, lg, self.stiffness, self.lower, self.upper)

    def __getstate__(self) -> dict[str, Any]:
        """The fields only: the cached arrays are recomputed (read-only again) after
        unpickling.  Pickled, an array comes back writable, and the compiled kernels are typed
        by that flag: a spawned worker's planner would miss the ahead-of-time copies and
        compile numba's (physics/precompiled.py)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def __setstate__(self, state: dict[str, Any]) -> None:
        for name, value in state.items():
            object.__setattr__(self, name, value)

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
            "area_moments": None if self.area_moments is None else list(self.area_moments),
            "youngs_modulus": float(self.youngs_modulus),
            "stiffness_formula": self.stiffness_formula,
            "joint_lower_limits": list(self.joint_lower_limits),
            "joint_upper_limits": list(self.joint_upper_limits),
        }
        if self.area_moments is None:  # springs given as stiffness: E and I play no part
            for name in ("area_moments", "youngs_modulus", "stiffness_formula"):
                d.pop(name)
        for name in MOTION_LIMIT_FIELDS:
            d[name] = list(getattr(self, name))
        if self.stiffness_override is not None:
            d["stiffness_override"] = list(self.stiffness_override)
        # written only when set, so that the fingerprint of an arm without them is unchanged
        if self.payload != 0.0:
            d["payload"] = float(self.payload)
        if self.damping_ratios is not None:
            d["damping_ratios"] = list(self.damping_ratios)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "ArmParameters":
        data = dict(data)
        if "stiffness" in data:  # the file's name for the springs given directly
            if "stiffness_override" in data:
                raise ArmParameterError("stiffness: give the springs once, as stiffness "
                                        "(stiffness_override is its older name)")
            data["stiffness_override"] = data.pop("stiffness")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - known - {"stiffness_std", "payload_std", "identification"}
        if unknown:
            raise ArmParameterError(f"{sorted(unknown)[0]}: unknown arm parameter "
                                    f"(known: {sorted(known)})")
        # what flexarm identify adds beside the fitted values (their standard errors, how they
        # were found) is kept in the file for people, not read into the parameters
        data = {k: v for k, v in data.items() if k in known}
        if data.get("stiffness_override") is not None and "area_moments" not in data:
            data["area_moments"] = None
        kwargs = {k: (tuple(v) if isinstance(v, (list, tuple)) else v) for k, v in data.items()}
        if "youngs_modulus" in kwargs:
            kwargs["youngs_modulus"] = _float_scalar("youngs_modulus", kwargs["youngs_modulus"])
        return cls(**kwargs)

    def fingerprint(self) -> str:
        """Stable SHA-256 (16 hex chars) of the physical parameters.

        Joint names and the motor limits are excluded (renaming joints or changing a motor
        limit does not change the physics, so a trained model stays valid); values are
        rounded to 12 significant digits so YAML round trips are stable.
        """
        d = self.to_dict()
        for name in ("joint_names", *MOTION_LIMIT_FIELDS):
            d.pop(name)
        d.pop("damping_ratios", None)  # the planner's models are undamped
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


def _float_scalar(name: str, v: Any, allow_inf: bool = False) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ArmParameterError(f"{name}: expected a number, got {v!r}") from None
    if allow_inf and math.isinf(f):  # -inf is refused by the positivity check
        return f
    if not math.isfinite(f):
        raise ArmParameterError(f"{name}: must be finite, got {v!r}")
    return f


def _float_tuple(name: str, values: Sequence[Any], allow_inf: bool = False
                 ) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or not hasattr(values, "__len__"):
        raise ArmParameterError(f"{name}: expected a list of numbers, got {values!r}")
    out = []
    for i, v in enumerate(values):
        out.append(_float_scalar(f"{name}[{i}]", v, allow_inf))
    return tuple(out)


def default_arm() -> ArmParameters:
    """The paper's 3-link arm (eq. 68) with the derived motor limits ``PAPER_*_LIMITS``
    (the same values as ``config/arm.yaml``)."""
    return ArmParameters(velocity_limits=PAPER_VELOCITY_LIMITS,
                         acceleration_limits=PAPER_ACCELERATION_LIMITS,
                         torque_limits=PAPER_TORQUE_LIMITS)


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
