"""The general network's training settings (:class:`AmortizedSettings`), the domain a general
model declares (:func:`general_domain`), a batch of its requests (:class:`RequestBatch`) and the
validation requests' random stream (:func:`validation_stream`).  Imports neither torch nor the
compiled kernels; the training itself is :mod:`flexarm_planner.trainer.amortized`'s.
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from flexarm_planner.physics.arm import ArmParameters

__all__ = ["AmortizedSettings", "general_domain", "RequestBatch", "VALIDATION_STREAM",
           "validation_stream"]

#: the spawn key of the validation requests' stream (:func:`validation_stream`)
VALIDATION_STREAM = 1


@dataclasses.dataclass(frozen=True)
class AmortizedSettings:
    """Settings of :func:`~.amortized.train_general` (all stored in the model's meta and the checkpoint).

    Attributes:
        hidden: tanh units of the one hidden layer.
        steps: optimiser steps (one fresh batch each).
        batch_size: requests per step.
        learning_rate: Adam's initial rate, cosine-annealed to 1 % of it over ``steps``.
        objective_steps: grid steps per motion of the paper objective (a multiple of N + 1;
            160: J close to its value at a fine step over the domain's durations; the
            figure: docs/history.md, "From code comments").
        duration_lower, duration_upper: the domain's durations, s.
        paper_slice_fraction: share of each batch from rest at 0 in 1 s.
        family_fraction: share of each batch (at most 1 - ``paper_slice_fraction``) drawn
            from the request families other than the uniform one
            (:mod:`flexarm_planner.planning.families`: goals and starts at and near the joint
            limits, short moves, single-joint moves, short and long durations), the families
            in equal shares, their durations mapped onto [duration_lower, duration_upper]; 0:
            the uniform draw alone (the models trained before issue 34).
        limit_weight: weight of the squared motor-limit excess (per unit of limit ratio).
        position_weight: weight of the squared joint-limit excess, per rad^2.
        validation_size: fixed validation requests (own seed stream), scored every
            ``validate_every`` steps; the best are the weights kept.
        checkpoint_every: steps between checkpoints.
        seed: seed of the request generator and of torch.
        n_via: via-points per joint (N).
        loss: the per-request fit term, ``log`` (log J/J_qc: every request counts alike) or
            ``ratio`` (J/J_qc itself).
        phase_features: the network also reads sin and cos of each joint's modal phase over
            the motion (:func:`~flexarm_planner.planning.qc.modal_phase`).
        coupled_weight: weight c of the linearised coupled model in the fit term, (1 - c)
            J/J_qc (paper) + c J_lin/J_lin,qc (0: the paper model alone, as the shipped model;
            0.4: the planner's blend, 1 - ``PsoSettings.paper_weight``); in [0, 1].
        linear_step: longest exact step of the linearised model, s (a whole number per
            segment for the batch's longest motion; the planner's ``LINEAR_STEP`` was 0.01 until
            2026-12-21 and is 0.03 since, chosen for its plans, not for J).
        heads: plans the network proposes per request (its output layer's blocks).
        head_epsilon: share of a request's cost carried by its losing heads (their mean), in
            [0, 1); the best head carries the rest (0 with one head).
        head_spread: the heads beyond the first start as the first plus Gaussian noise of this
            many times the first's weight spread (at least 1 / sqrt(hidden)): from ``init``
            (a one-head model) or from scratch.
        payload_upper: tip payloads of the training requests, kg besides the arm file's:
            each request carries one drawn uniformly in [0, payload_upper], is costed (and
            its quintic checked against the motor limits) on the arm carrying it, and the
            network reads it as an input; the model declares the payload range [0,
            payload_upper] (``BpnnModel.payload_range``).  0 (default): no payload, no
            payload input (the models trained so far); >= 0 and finite.
    """

    hidden: int = 256
    steps: int = 5000
    batch_size: int = 256
    learning_rate: float = 1e-3
    objective_steps: int = 160
    duration_lower: float = 0.5
    duration_upper: float = 2.5
    paper_slice_fraction: float = 0.2
    family_fraction: float = 0.5
    limit_weight: float = 10.0
    position_weight: float = 100.0
    validation_size: int = 512
    validate_every: int = 100
    checkpoint_every: int = 100
    seed: int = 0
    n_via: int = 3
    loss: str = "log"
    phase_features: bool = True
    coupled_weight: float = 0.0
    linear_step: float = 1e-2
    heads: int = 1
    head_epsilon: float = 0.05
    head_spread: float = 0.5
    payload_upper: float = 0.0

    def __post_init__(self) -> None:
        if self.loss not in ("ratio", "log"):
            raise ValueError(f"loss must be 'ratio' or 'log', got {self.loss!r}")
        if self.objective_steps % (self.n_via + 1):
            raise ValueError(f"objective_steps ({self.objective_steps}) must be a multiple of "
                             f"N + 1 = {self.n_via + 1}")
        if not 0.0 < self.duration_lower < self.duration_upper:
            raise ValueError("need 0 < duration_lower < duration_upper")
        if not 0.0 <= self.paper_slice_fraction <= 1.0:
            raise ValueError("paper_slice_fraction must lie in [0, 1]")
        if not 0.0 <= self.family_fraction <= 1.0 - self.paper_slice_fraction:
            raise ValueError(f"family_fraction must lie in [0, 1 - paper_slice_fraction], got "
                             f"{self.family_fraction} (paper_slice_fraction "
                             f"{self.paper_slice_fraction})")
        if not 0.0 <= self.coupled_weight <= 1.0:
            raise ValueError(f"coupled_weight must lie in [0, 1], got {self.coupled_weight}")
        if not self.linear_step > 0.0:
            raise ValueError(f"linear_step must be positive, got {self.linear_step}")
        if not 0.0 <= self.head_epsilon < 1.0:
            raise ValueError(f"head_epsilon must lie in [0, 1), got {self.head_epsilon}")
        if not self.head_spread >= 0.0:
            raise ValueError(f"head_spread must be >= 0, got {self.head_spread}")
        if not (math.isfinite(self.payload_upper) and self.payload_upper >= 0.0):
            raise ValueError(f"payload_upper must be a finite mass >= 0 kg (0: no payload), "
                             f"got {self.payload_upper}")
        for name in ("heads", "hidden", "steps", "batch_size", "validation_size", "validate_every",
                     "checkpoint_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


def general_domain(arm: ArmParameters, settings: AmortizedSettings) -> dict[str, Any]:
    """The domain a general model declares (the format of ``BpnnModel.domain``): positions
    inside the joint limits, velocities and accelerations 0 at both ends, durations in
    [duration_lower, duration_upper] s, and with ``payload_upper`` > 0 the payload range
    (``payload_lower`` 0, ``payload_upper``, kg at the tip besides the arm file's); ``kind``
    names it for the docs and the CLI."""
    lo = np.stack([arm.lower, np.zeros(arm.n), np.zeros(arm.n)], axis=1)
    hi = np.stack([arm.upper, np.zeros(arm.n), np.zeros(arm.n)], axis=1)
    domain = {"kind": "rest_to_rest", "start_lower": lo, "start_upper": hi, "goal_lower": lo,
              "goal_upper": hi, "duration_lower": float(settings.duration_lower),
              "duration_upper": float(settings.duration_upper),
              "motor_limits": "the quintic of the request keeps them (else it is refused)"}
    if settings.payload_upper > 0.0:
        domain.update(payload_lower=0.0, payload_upper=float(settings.payload_upper))
    return domain


@dataclasses.dataclass(frozen=True)
class RequestBatch:
    """B rest-to-rest requests: start and goal positions (B, n) rad, durations (B,) s, and
    optionally tip payloads (B,) kg besides the arm file's (None: none, 0 kg each)."""

    start: np.ndarray
    goal: np.ndarray
    duration: np.ndarray
    payload: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.duration.shape[0])


def validation_stream(seed: int) -> np.random.Generator:
    """The generator of the trainer's validation requests for training seed ``seed``:
    ``SeedSequence(seed, spawn_key=(VALIDATION_STREAM,))``, a stream no other purpose draws
    from (``default_rng([seed, 1])``, its earlier stream, is the database's random goals')."""
    return np.random.default_rng(np.random.SeedSequence(int(seed),
                                                        spawn_key=(VALIDATION_STREAM,)))
