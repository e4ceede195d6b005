"""Every setting of a :class:`~flexarm_planner.planning.planner.Planner`, in one frozen value.

:class:`PlannerSettings` holds each knob with its default in one place.  The planner node builds
it from its parameters and ``flexarm plan --local --config config/planner.yaml`` from the same
file, both through :meth:`PlannerSettings.from_parameters` (:func:`read_parameter_file` reads
the file without ROS), the benchmarks and tests directly, so a node and a local plan with the
same file plan alike.  A setting that has no effect under the
chosen refinement (``refine_model``) is refused at construction when it is set away from its
default, with a message that says which refinement it belongs to, instead of being ignored.

No ROS imports.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Mapping

import yaml

from flexarm_planner.errors import ConfigurationError, PlanningRequestError
from flexarm_planner.planning.band import NOMINAL, RobustnessBand
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.qc import NEGLIGIBLE_VIBRATION

__all__ = ["PlannerSettings", "PARAMETER_FIELDS", "PSO_PARAMETER_FIELDS", "BAND_PARAMETER_FIELDS",
           "SETTINGS_PARAMETERS",
           "read_parameter_file", "REFINE_STEPS", "REFINE_MODELS", "REFINE_MODEL", "BLENDED_STEPS",
           "LINEAR_STEP", "FALLBACK_PSO", "OBJECTIVE_DT", "EXEMPLARS"]

#: Gauss-Newton steps on the paper model's J refining a ``bpnn`` plan (node parameter
#: ``bpnn_refine``; the steps themselves: refinement.py, ``REFINE_DAMPING`` and its neighbours).
REFINE_STEPS = 5

#: What the refinement's Gauss-Newton steps minimise (``Planner(refine_model=...)``, node
#: parameter ``bpnn_refine_model``): ``"paper"``, J of the paper's model alone (``refine``
#: steps; then the coupled guard checks the plan); ``"linearized"`` (the default,
#: :data:`REFINE_MODEL`), those steps followed by ``blended_steps`` steps on the blended cost
#: w J/J_qc (paper) + (1 - w) J/J_qc of the coupled model linearised about the commanded motion
#: (:func:`flexarm_planner.physics.reference.linearized_objective`; w =
#: ``PsoSettings.paper_weight``), which tracks the coupled arm far better than the paper's
#: model.  A blended step is kept only if it lowers the blended cost and stays no worse than QC
#: under both models.
REFINE_MODELS = ("paper", "linearized")
REFINE_MODEL = "linearized"

#: Blended Gauss-Newton steps after the paper model's under ``refine_model`` ``linearized``
#: (``Planner(blended_steps=...)``, node parameter ``bpnn_blended_steps``).  The blended steps
#: take the coupled suppression far above the paper steps with the coupled guard, with no plan
#: worse than QC on the coupled model; more steps buy a little more suppression for more plan
#: time, and two after the paper steps are the default's trade (measured on general
#: development requests with benchmarks/refinement_ablation.py; figures in docs/history.md,
#: "From docs/planning.md, section The general domain and online refinement").
BLENDED_STEPS = 2

#: Longest exact step of the linearised model in the refinement, s (``Planner(linear_step=
#: ...)``, node parameter ``bpnn_linear_step``; frozen matrices per step,
#: :func:`~flexarm_planner.physics.kernels.linear_objective_kernel`; a whole number of steps per
#: segment, :func:`linear_per_segment`), and its Gauss-Newton rows (every LINEAR_STRIDE steps).
#: Chosen for the plans, not for J: at 30 ms J is far coarser than at 10 ms, yet the plans its
#: steps make are as calm under RK4 of the coupled model, for a fraction of the cost; from 40 ms
#: on, plans that ring more than QC get through (benchmarks/coupled_surrogates.py and
#: benchmarks/refinement_ablation.py; figures in docs/planning.md and docs/history.md).
LINEAR_STEP = 3e-2

#: The short PSO that answers a ``bpnn`` request outside the model's domain, seeded with the
#: network's output.
FALLBACK_PSO = PsoSettings(particles=30, iterations=20, polish_iterations=20)
#: Step of the paper model's objective (eq. 53) that scores QC and the candidates, s (its
#: accuracy against 0.1 ms and its cost: docs/planning.md).
OBJECTIVE_DT = 4e-3
#: Nearest stored exemplars a ``bpnn`` plan also scores (node parameter ``bpnn_exemplars``).
EXEMPLARS = 2


@dataclasses.dataclass(frozen=True)
class PlannerSettings:
    """The planner's settings (defaults: the shipped node's, config/planner.yaml).

    Attributes:
        pso: settings of the ``pso`` method (node parameters ``pso.*``).
        fallback_pso: the short PSO for ``bpnn`` requests outside the model's domain, seeded
            with the network's output (:data:`FALLBACK_PSO`).
        dt: step of the objective (eq. 53, paper's model) that scores QC and the candidates,
            s; the answered ``objective`` is this J (:data:`OBJECTIVE_DT`).
        exemplars: ``bpnn`` requests inside the domain also score the corrections of this
            many nearest database requests stored in the model (0: the network alone).
        resolution_duration: motions longer than this (s) are scored with the step count of
            one this long, so that scoring costs the same for every longer motion (J within
            3e-3 of its 1 ms value up to 60 s, tested); None: ``dt`` at every duration.
        negligible_vibration: J_qc / motion_energy at or below which a ``pso`` or ``bpnn``
            request is answered with QC at once
            (:data:`~flexarm_planner.planning.qc.NEGLIGIBLE_VIBRATION`).
        refine: Gauss-Newton steps on the paper model's J refining a ``bpnn`` plan inside the
            model's domain (:data:`REFINE_STEPS`; 0: none).
        refine_model: one of :data:`REFINE_MODELS`: ``linearized`` (the default), the
            ``refine`` steps followed by ``blended_steps`` steps on the blended cost with the
            coupled model linearised about the motion, judged by the coupled check;
            ``paper``, the ``refine`` steps alone, judged by the coupled guard.
        blended_steps: the blended steps (``linearized`` only; :data:`BLENDED_STEPS`).
        linear_step: longest exact step of the linearised model in those steps and their
            checks, s (:data:`LINEAR_STEP`).
        coupled_guard: with ``refine_model`` ``paper`` only: check every ``bpnn`` plan of the
            network path under the coupled model linearised about it (exact steps of at most
            safeguards.py's ``GUARD_STEP``); one predicted to ring more than its quintic is
            refined on the blended cost instead (``linearized``'s steps), else answered by its
            unrefined candidate or by QC; ``PlanResult.note`` says so (no warning, no
            fallback: the answer is still the network path's).  The paper model is the one the
            steps optimise and it drops the coupling (figures: docs/history.md).
        coupled_check: with ``refine_model`` ``linearized`` only: run every refined ``bpnn``
            plan and its quintic on the coupled model itself (RK4 at safeguards.py's
            ``COUPLED_CHECK_STEP``, again at half the step where that puts it above
            ``COUPLED_CHECK_DOUBT`` x the quintic's J but not above it); one that rings more
            than the quintic is replaced by the last refinement step before it that does not,
            else by the quintic, and ``PlanResult.note`` says so.  The selection's second
            round (the network's correction scaled down) is checked too.  The linearised model
            the blended steps use misjudges some large, fast moves; its cost per plan:
            benchmarks/plan_profile.py, docs/planning.md "The time target".
        rescue: rescue the network path's poor answers of ``bpnn`` requests inside the
            domain with a short PSO search seeded by them (:mod:`~flexarm_planner.planning.
            rescue`: the quintic answered, the refinement stalled at 0.35 x the quintic's J or above,
            or the coupled check measured far more than the paper model); the result says so
            (``outcome`` SEARCHED, ``note``).  Only with ``refine_model`` ``linearized``,
            whose coupled check judges the rescued plan too.  Node parameter ``bpnn_rescue``.
        band: the robustness band of a request that names none (node parameters
            ``robustness.*``; :class:`~flexarm_planner.planning.band.RobustnessBand`,
            docs/uncertainty.md); ``NOMINAL``: none.

    Raises ValueError at construction, with one message per failure: ``exemplars``,
    ``refine`` or ``blended_steps`` negative or not whole, ``resolution_duration`` <= 0,
    ``negligible_vibration`` < 0, ``dt`` or ``linear_step`` not a positive number, an unknown
    ``refine_model``, and a setting of the other refinement set away from its default
    (``blended_steps`` or ``coupled_check`` with ``paper``, ``coupled_guard`` with
    ``linearized``).
    """

    pso: PsoSettings = PsoSettings()
    fallback_pso: PsoSettings = FALLBACK_PSO
    dt: float = OBJECTIVE_DT
    exemplars: int = EXEMPLARS
    resolution_duration: float | None = 2.0
    negligible_vibration: float = NEGLIGIBLE_VIBRATION
    refine: int = REFINE_STEPS
    refine_model: str = REFINE_MODEL
    blended_steps: int = BLENDED_STEPS
    linear_step: float = LINEAR_STEP
    coupled_guard: bool = True
    coupled_check: bool = True
    rescue: bool = True
    band: RobustnessBand = NOMINAL

    def __post_init__(self) -> None:
        if not isinstance(self.band, RobustnessBand):
            raise ValueError(f"band must be a RobustnessBand, got {self.band!r}")
        if self.refine_model not in REFINE_MODELS:
            raise ValueError(f"refine_model must be one of {', '.join(REFINE_MODELS)}, got "
                             f"{self.refine_model!r}")
        for name in ("exemplars", "refine", "blended_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or int(value) != value:
                raise ValueError(f"{name} must be a whole number, got {value!r}")
            if value < 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
            object.__setattr__(self, name, int(value))
        for name in ("dt", "linear_step"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number of seconds, got {value!r}")
        if self.resolution_duration is not None and not self.resolution_duration > 0:
            raise ValueError(f"resolution_duration must be positive or None, got "
                             f"{self.resolution_duration}")
        if not self.negligible_vibration >= 0:
            raise ValueError(f"negligible_vibration must be >= 0, got "
                             f"{self.negligible_vibration}")
        for name in ("coupled_guard", "coupled_check", "rescue"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if self.refine_model == "paper":
            if self.blended_steps != BLENDED_STEPS:
                raise ValueError(f"blended_steps ({self.blended_steps}) has no effect with "
                                 "refine_model 'paper': the blended steps are the 'linearized' "
                                 "refinement's (leave it at its default "
                                 f"{BLENDED_STEPS}, or choose 'linearized')")
            if not self.coupled_check:
                raise ValueError("coupled_check has no effect with refine_model 'paper': the "
                                 "coupled check judges the 'linearized' refinement's plans, "
                                 "coupled_guard the paper one's")
        elif not self.coupled_guard:
            raise ValueError("coupled_guard has no effect with refine_model 'linearized': the "
                             "coupled guard judges the 'paper' refinement's plans, "
                             "coupled_check the linearised one's")

    # the settings in force (the other refinement's knobs are off, whatever their defaults)
    @property
    def active_blended_steps(self) -> int:
        """Blended steps taken: ``blended_steps`` under ``linearized``, else 0."""
        return self.blended_steps if self.refine_model == "linearized" else 0

    @property
    def active_coupled_guard(self) -> bool:
        """Whether the coupled guard runs (``paper`` with ``coupled_guard``)."""
        return self.coupled_guard and self.refine_model == "paper"

    @property
    def active_coupled_check(self) -> bool:
        """Whether the coupled check runs (``linearized`` with ``coupled_check``)."""
        return self.coupled_check and self.refine_model == "linearized"

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> "PlannerSettings":
        """The settings of planner-node parameter values (name -> value: ``bpnn_refine``,
        ``pso.particles``, ... of :data:`SETTINGS_PARAMETERS`; other names are not read, a
        missing one is at its default).  The one translation from the node's parameters (and
        its parameter file) to settings.  Raises ValueError as construction does (the message
        names the field; its parameter is in :data:`PARAMETER_FIELDS`)."""
        pso = dataclasses.replace(PsoSettings(), **{
            field: values[f"pso.{field}"] for field in PSO_PARAMETER_FIELDS
            if f"pso.{field}" in values})
        try:
            band = RobustnessBand(**{field: values[f"robustness.{field}"]
                                     for field in BAND_PARAMETER_FIELDS
                                     if f"robustness.{field}" in values})
        except PlanningRequestError as exc:
            raise ValueError(f"robustness.{exc}") from None
        return cls(pso=pso, band=band,
                   **{field: values[name] for name, field in PARAMETER_FIELDS.items()
                      if name in values})

    def replace(self, **changes) -> "PlannerSettings":
        """These settings with ``changes`` (checked again); unknown names raise TypeError."""
        return dataclasses.replace(self, **changes)


#: the planner node's parameters that set a field of PlannerSettings, by field name
PARAMETER_FIELDS = {"bpnn_exemplars": "exemplars", "bpnn_refine": "refine",
                    "bpnn_refine_model": "refine_model", "bpnn_blended_steps": "blended_steps",
                    "bpnn_linear_step": "linear_step", "bpnn_coupled_guard": "coupled_guard",
                    "bpnn_coupled_check": "coupled_check", "bpnn_rescue": "rescue"}
#: the PsoSettings fields the node's ``pso.*`` parameters set
PSO_PARAMETER_FIELDS = ("particles", "iterations", "inertia", "cognitive", "social",
                        "polish_iterations")
#: the RobustnessBand fields the node's ``robustness.*`` parameters set (the default band)
BAND_PARAMETER_FIELDS = ("stiffness_uncertainty", "payload_lower", "payload_upper")
#: every parameter :meth:`PlannerSettings.from_parameters` reads
SETTINGS_PARAMETERS = (tuple(PARAMETER_FIELDS) + tuple(f"pso.{f}" for f in PSO_PARAMETER_FIELDS)
                       + tuple(f"robustness.{f}" for f in BAND_PARAMETER_FIELDS))
#: the keys of a parameter file's sections that the planner node reads
_NODE_KEYS = ("/**", "planner", "/planner", "flexarm/planner", "/flexarm/planner")
#: the prefixes of the settings' parameters: another name with one is a misspelling
_SETTINGS_PREFIXES = ("bpnn_", "pso.", "robustness.")


def read_parameter_file(path: str | Path) -> dict[str, Any]:
    """The planner node's parameter values in the ROS parameter file ``path``
    (``config/planner.yaml`` layout: a ``/**`` or node-name section with ``ros__parameters``;
    nested sections joined with dots, ``pso: {particles: 99}`` -> ``pso.particles``).  No ROS
    needed: ``flexarm plan --local --config`` reads it in a process without rclpy.  The values
    are checked where they are used (:meth:`PlannerSettings.from_parameters`; the node checks
    each against its parameter table when it is started with the file).

    Raises ConfigurationError, one message per failure: the file missing or not YAML, no
    section for the planner node, a ``bpnn_*``, ``pso.*`` or ``robustness.*`` name that is not
    a setting."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ConfigurationError(f"cannot read parameter file {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ConfigurationError(f"parameter file {path} is not YAML: {exc}") from None
    sections = [data[k]["ros__parameters"] for k in _NODE_KEYS
                if isinstance(data, dict) and isinstance(data.get(k), dict)
                and isinstance(data[k].get("ros__parameters"), dict)]
    if not sections:
        raise ConfigurationError(f"parameter file {path} has no ros__parameters section for "
                                 f"the planner node (keys {', '.join(_NODE_KEYS)})")
    flat: dict[str, Any] = {}

    def walk(prefix: str, d: dict) -> None:
        for key, value in d.items():
            if isinstance(value, dict):
                walk(f"{prefix}{key}.", value)
            else:
                flat[f"{prefix}{key}"] = value

    for section in sections:
        walk("", section)
    for name in flat:
        if name.startswith(_SETTINGS_PREFIXES) and name not in SETTINGS_PARAMETERS:
            raise ConfigurationError(f"parameter file {path}: the planner node has no setting "
                                     f"{name!r} (its settings: {', '.join(SETTINGS_PARAMETERS)})")
    return flat
