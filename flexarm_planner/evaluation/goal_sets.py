"""The evaluation's goal sets and the checks that keep them held out (docs/evaluation.md).

A *development* set (any seed but the trainer's, :data:`TRAINING_SEEDS`; every decision about
the planner, the model or the training is made on one: :data:`DEVELOPMENT_SEEDS` records those
used) or the *final* set, seed :data:`FINAL_SEED`, drawn once and never used for a decision
(:func:`check_seed` refuses every other seed for it).  The paper domain's goals
(:func:`evaluation_goals`: uniform in the joint-limit box, ``default_rng(seed)``), the general
domain's requests (:func:`general_requests`, ``default_rng([seed, 2])``), the trainer's own
goals (:func:`training_goals`) and :func:`held_out_check`, which measures the distance of every
request and its mirror image to the trainer's sample plan and to the model's stored training
requests and raises :class:`HeldOutError` within :data:`HELD_OUT_TOLERANCE`.  No ROS imports.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from flexarm_planner.errors import FlexarmError
from flexarm_planner.evaluation.families import RequestFamily, accepted_requests
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.trainer.sample_plan import SamplePlan

__all__ = ["FINAL_SEED", "RETIRED_FINAL_SEEDS", "DEVELOPMENT_SEEDS", "DEVELOPMENT_SEED",
           "TRAINING_SEEDS", "TRAINING_SEED", "GOAL_SETS", "HELD_OUT_TOLERANCE", "HeldOutError",
           "check_seed", "training_goals", "evaluation_goals", "general_requests",
           "held_out_check"]

#: The final set's seed: drawn on 2026-12-24 with
#: ``python3 -c "import secrets; print(secrets.randbelow(2**31))"`` (docs/evaluation.md) and
#: never used for a decision.  Once anything is decided after looking at its figures, it
#: moves to DEVELOPMENT_SEEDS and a new one is drawn the same way.
FINAL_SEED = 1369984144
#: Earlier final seeds, development sets now (docs/evaluation.md, "Log of looks"): 1210421149
#: until the general model's first report showed the refinement's coupled-model outliers;
#: 1530906949 (2026-12-15 to 12-24) after nine looks with decisions between them.
RETIRED_FINAL_SEEDS = (1210421149, 1530906949)
#: Seeds whose goals took part in decisions (development sets; refused as "final"):
#: 7 and 11 chose the exemplar count and rejected the variants of docs/planning.md; 2020, the
#: earlier report's set, judged the mirror images and the line search (and, with its stream 2
#: of general requests, the refinement's damping and step count; with the general streams of 11
#: and 7, the bolder paper steps and the coupled check of 2026-12-22); the retired final seeds.
DEVELOPMENT_SEEDS = (7, 11, 2020) + RETIRED_FINAL_SEEDS
#: The development set the benchmarks use.
DEVELOPMENT_SEED = 2020
#: Seeds of the trainer's random goals (the shipped database: 0; extra databases tried: 1).
TRAINING_SEEDS = (0, 1)
#: Seed the trainer's default sample plan uses (issue 5).
TRAINING_SEED = 0
GOAL_SETS = ("final", "development")
#: Smallest admitted distance of an evaluation goal (or its mirror) to a training request:
#: max-norm in rad to the sample plan's goals, Euclidean in the model's normalised request
#: features to its stored training requests (float32, so exact repeats sit below 1e-5).
HELD_OUT_TOLERANCE = 1e-4


class HeldOutError(FlexarmError, ValueError):
    """The evaluation goals are not held out: a training seed, a development seed asked for as
    the final set, or a goal (or its mirror) at a training request."""

def check_seed(seed: int, goal_set: str) -> None:
    """Raise HeldOutError unless ``seed`` may draw a ``goal_set`` ("final" or "development")."""
    if goal_set not in GOAL_SETS:
        raise ValueError(f"goal set {goal_set!r}: choose final or development")
    if seed in TRAINING_SEEDS:
        raise HeldOutError(f"seed {seed} is a trainer's seed (training seeds "
                           f"{', '.join(map(str, TRAINING_SEEDS))}): evaluation goals must be "
                           "held out")
    if goal_set == "final" and seed != FINAL_SEED:
        why = (f"seed {seed} took part in decisions (development seeds "
               f"{', '.join(map(str, DEVELOPMENT_SEEDS))})" if seed in DEVELOPMENT_SEEDS
               else f"seed {seed} is not the recorded final seed")
        raise HeldOutError(f"{why}: the final set is seed {FINAL_SEED} (docs/evaluation.md); "
                           f"evaluate seed {seed} as a development set")


def training_goals(arm: ArmParameters) -> np.ndarray:
    """Goal positions (S, n) of the trainer's default sample plan (7^3 grid + 300 random,
    seed 0), from :class:`flexarm_planner.trainer.sample_plan.SamplePlan` itself."""
    return np.stack([s.goal[:, 0] for s in SamplePlan(seed=TRAINING_SEED).samples(arm)])


def evaluation_goals(arm: ArmParameters, count: int, seed: int) -> np.ndarray:
    """``count`` goals (count, n), uniform in the joint-limit box, ``default_rng(seed)``
    (the database draws its goals with ``default_rng([seed, 1])``).  Raises HeldOutError for a training
    seed; whether the goals are held out is :func:`held_out_check`'s business."""
    check_seed(seed, "development")
    return np.random.default_rng(seed).uniform(arm.lower, arm.upper, size=(count, arm.n))


def general_requests(arm: ArmParameters, count: int, seed: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``count`` rest-to-rest requests of the general domain: starts and goals (count, n)
    uniform in the joint limits, durations (count,) uniform in
    :data:`~.families.GENERAL_DURATIONS`,
    drawn from ``default_rng([seed, 2])`` (a stream of its own: the trainer draws from
    ``default_rng(training seed)``); a request whose quintic breaks the motor limits (the
    planner refuses it: :func:`~flexarm_planner.planning.request.validate_request`) is drawn
    again.  Raises HeldOutError for a training seed."""
    check_seed(seed, "development")
    return accepted_requests(arm, RequestFamily.UNIFORM, count, np.random.default_rng([seed, 2]))


def held_out_check(arm: ArmParameters, goals: np.ndarray, model: Any = None,
                   duration: float = 1.0, tolerance: float = HELD_OUT_TOLERANCE, *,
                   starts: np.ndarray | None = None,
                   durations: np.ndarray | None = None) -> dict[str, Any]:
    """Distances of the requests and of their mirror images to the training requests; raises
    HeldOutError if one lies within ``tolerance``.

    Requests: from rest at ``starts`` (count, n) (None: 0) to rest at ``goals`` (count, n) in
    ``durations`` (count,) s (None: ``duration`` each).  Against the trainer's default
    sample plan (:func:`training_goals`, from rest at 0 in 1 s; max-norm in rad over start,
    goal and duration) and, for a :class:`~flexarm_planner.planning.bpnn.BpnnModel` with
    exemplars, its own stored training requests (Euclidean in its normalised request
    features, as its exemplar search measures).  (A general model's training requests are
    fresh random draws of its own generator, never stored: disjoint from these with
    probability 1, docs/evaluation.md.)  Returns {"sample_plan": {"requests",
    "min_distance", "units"}, "model": {...} or None, "tolerance"}."""
    goals = np.asarray(goals, dtype=float)
    starts = np.zeros_like(goals) if starts is None else np.asarray(starts, dtype=float)
    durations = (np.full(len(goals), float(duration)) if durations is None
                 else np.asarray(durations, dtype=float))
    # a request's mirror is as close to the mirrored set
    req = np.concatenate([np.concatenate([starts, goals, durations[:, None]], axis=1),
                          np.concatenate([-starts, -goals, durations[:, None]], axis=1)])
    train_goals = training_goals(arm)
    train = np.concatenate([np.zeros_like(train_goals), train_goals,
                            np.ones((len(train_goals), 1))], axis=1)
    d_plan = float(np.max(np.abs(req[:, None, :] - train[None, :, :]), axis=-1).min())
    out: dict[str, Any] = {"tolerance": tolerance,
                           "sample_plan": {"requests": int(len(train)), "min_distance": d_plan,
                                           "units": "rad (s), max-norm over start, goal and "
                                                    "duration"},
                           "model": None}
    if d_plan <= tolerance:
        raise HeldOutError(f"an evaluation request (or its mirror) lies {d_plan:.3g} rad from a "
                           f"request of the trainer's sample plan (tolerance {tolerance:g}): "
                           "not held out")
    if model is not None and model.n_exemplars:
        n = arm.n
        keys = np.stack([model.request_key(rest_state(r[:n]), rest_state(r[n:2 * n]), r[-1])
                         for r in req])
        ex = model.exemplar_keys.astype(float)
        d2 = (np.sum(keys**2, axis=1)[:, None] + np.sum(ex**2, axis=1)[None, :]
              - 2.0 * keys @ ex.T)
        d_model = float(np.sqrt(max(float(d2.min()), 0.0)))
        out["model"] = {"requests": model.n_exemplars, "min_distance": d_model,
                        "units": "Euclidean in the model's normalised request features"}
        if d_model <= tolerance:
            raise HeldOutError(f"an evaluation request (or its mirror) lies {d_model:.3g} "
                               f"(normalised) from one of the model's {model.n_exemplars} "
                               f"stored training requests (tolerance {tolerance:g}): not held out")
    return out
