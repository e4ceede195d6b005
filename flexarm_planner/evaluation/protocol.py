"""The paper's Section IV comparison, on the paper model and the coupled simulator (issue 7).

    from flexarm_planner.evaluation.protocol import EvaluationConfig, run_evaluation
    result = run_evaluation(EvaluationConfig(goals=20, model="models/default.npz"))
    result["summary"]["pso"]["coupled"]["mean_suppression"]

Protocol (spec "The paper's results to beat"):

* Goals (docs/evaluation.md): ``goals`` random goals, uniform in the joint-limit box, drawn
  with ``numpy.random.default_rng(seed)``.  Two kinds of set: a *development* set (any seed
  but the trainer's; every decision about the planner, the model or the training is made on
  one: :data:`DEVELOPMENT_SEEDS` records those used) and the *final* set, seed
  :data:`FINAL_SEED`, drawn once and never used for a decision.  The final set refuses every
  other seed.  Before any plan :func:`held_out_check` measures the distance of every goal and
  of its mirror image to the trainer's default sample plan (7^3 grid + 300 random goals, seed
  0) and to the model's own stored training requests (its exemplars: the database, any extra
  database and the mirror images), and raises :class:`HeldOutError` if one lies within
  :data:`HELD_OUT_TOLERANCE`; the measured minimum distances go into the result.
* Every motion: from rest at 0 to rest at the goal in ``duration`` = 1 s.
* Methods: ``qc``, ``pso``, ``bpnn`` (the :class:`~flexarm_planner.planning.planner.Planner`), and the
  input-shaping peers ``zv``, ``zvd`` (the QC quintic shaped per joint, see
  :mod:`flexarm_planner.planning.shapers`) and ``zv_mm`` / ``zvd_mm`` (multimode shaper: every joint
  shaped with the convolution of all joints' shapers).  A shaper longer than the motion makes
  the method infeasible for that goal (recorded, not averaged).
* Measurement: every trajectory under the paper model (:func:`paper_response`, 1 ms) and the
  coupled simulator (:func:`simulate`, ``sim_dt`` = 1e-4 s, recorded at 1 ms), both continued
  ``t_after`` = 1 s past the motion for the residual amplitude.  J is over the motion only.
  Suppression of a method = 1 - J_method / J_qc on the same goal, model and arm.
* Robustness: the same trajectories (planned for the nominal arm) on arms whose stiffness
  (all k_i) or payload (last link mass) is off by each of ``factors``
  (:meth:`ArmParameters.scaled`); suppression against QC on the same perturbed arm.

Goals are evaluated in parallel (``workers`` processes, spawn start method); results are
deterministic for a given seed (PSO seed = seed + goal index).

This module holds the config, the methods, the worker and the driver; the goal sets, seeds and
held-out checks are :mod:`.goal_sets`' (re-exported here), the summary :mod:`.summary`'s.
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import os
import time
from typing import Any, Callable, Sequence

import numpy as np

from flexarm_planner.errors import PlanningRequestError
from flexarm_planner.evaluation.families import RequestFamily, family_requests
from flexarm_planner.evaluation.goal_sets import (DEVELOPMENT_SEED, DEVELOPMENT_SEEDS, FINAL_SEED,
                                                  GOAL_SETS, HELD_OUT_TOLERANCE,
                                                  RETIRED_FINAL_SEEDS, TRAINING_SEED,
                                                  TRAINING_SEEDS, HeldOutError, check_seed,
                                                  evaluation_goals, general_requests,
                                                  held_out_check, training_goals)
from flexarm_planner.evaluation.summary import summarise
from flexarm_planner.physics.arm import ArmParameters, default_arm
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.trajectory import Trajectory, rest_state
from flexarm_planner.physics.vibration import paper_response
from flexarm_planner.planning.bpnn import BpnnModel
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.planning.band import RobustnessBand
from flexarm_planner.planning.shapers import ShaperTooLongError, shaped_quintic
from flexarm_planner.provenance import file_sha256, git_commit

__all__ = ["FINAL_SEED", "RETIRED_FINAL_SEEDS", "DEVELOPMENT_SEEDS", "DEVELOPMENT_SEED",
           "TRAINING_SEEDS", "TRAINING_SEED", "GOAL_SETS", "HELD_OUT_TOLERANCE", "HeldOutError",
           "ALL_METHODS", "DEFAULT_METHODS", "DEFAULT_FACTORS", "PLANNER_METHODS", "BAND_SUFFIX",
           "DEFAULT_BAND", "uses_model", "planner_method", "SHAPED_METHODS", "EvaluationConfig",
           "evaluation_goals", "training_goals", "held_out_check", "general_requests", "DOMAINS",
           "check_seed", "perturbations", "run_evaluation", "evaluate_goals",
           "sample_histories", "summarise"]

PLANNER_METHODS = ("qc", "pso", "bpnn", "pso_band", "bpnn_band")
#: the planner methods that plan for the config's robustness band (``band``): the method
#: before the suffix, with RobustnessBand(stiffness_uncertainty=band)
BAND_SUFFIX = "_band"
#: the stiffness uncertainty the ``*_band`` methods plan for by default
DEFAULT_BAND = 0.2
#: shaped methods: (shaper kind, design)
SHAPED_METHODS = {"zv": ("zv", "per_joint"), "zvd": ("zvd", "per_joint"),
                  "zv_mm": ("zv", "multimode"), "zvd_mm": ("zvd", "multimode"),
                  "ei": ("ei", "per_joint"), "ei_mm": ("ei", "multimode")}
ALL_METHODS = PLANNER_METHODS + tuple(SHAPED_METHODS)
DEFAULT_METHODS = ("qc", "pso", "bpnn", "zv", "zvd", "zv_mm")
DEFAULT_FACTORS = (-0.2, -0.1, 0.1, 0.2)
DOMAINS = ("paper", "general")


@dataclasses.dataclass
class EvaluationConfig:
    """Settings of one evaluation run (see the module docstring)."""

    goals: int = 20
    seed: int = FINAL_SEED
    goal_set: str = "final"           # "final" (seed FINAL_SEED only) or "development"
    duration: float = 1.0
    methods: tuple[str, ...] = DEFAULT_METHODS
    model: str | None = None          # BPNN model file; None: bpnn is skipped
    #: the model file of the bpnn requests carrying a payload (the Planner's ``payload_model``;
    #: None: ``model`` plans them); the evaluation's requests carry none, so their plans are
    #: ``model``'s either way, and the file is recorded with the run
    payload_model: str | None = None
    pso: PsoSettings = dataclasses.field(default_factory=PsoSettings)
    robustness: bool = True
    factors: tuple[float, ...] = DEFAULT_FACTORS
    workers: int = 2
    sim_dt: float = 1e-4
    model_dt: float = 1e-3
    t_after: float = 1.0
    sample: int = 0                   # goal index shown in the per-sample figures
    arm: ArmParameters = dataclasses.field(default_factory=default_arm)
    #: "paper": from rest at 0 to the goals in ``duration``; "general": rest-to-rest requests
    #: of the general domain (:func:`general_requests`; ``duration`` unused)
    domain: str = "paper"
    #: the general domain's request family (:class:`~.families.RequestFamily` value; "uniform":
    #: :func:`general_requests`)
    family: str = "uniform"
    #: relative stiffness uncertainty the ``*_band`` methods plan for (RobustnessBand)
    band: float = DEFAULT_BAND

    def __post_init__(self) -> None:
        self.methods = tuple(dict.fromkeys(("qc",) + tuple(self.methods)))  # qc first, always
        unknown = [m for m in self.methods if m not in ALL_METHODS]
        if unknown:
            raise ValueError(f"unknown method(s) {unknown}; choose from {', '.join(ALL_METHODS)}")
        if self.goals < 1:
            raise ValueError(f"goals must be at least 1, got {self.goals}")
        check_seed(self.seed, self.goal_set)
        if not 0 <= self.sample < self.goals:
            raise ValueError(f"sample index {self.sample} is not one of the {self.goals} goals")
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")
        self.factors = tuple(float(f) for f in self.factors)
        if any(f <= -1.0 for f in self.factors):
            raise ValueError("robustness factors must be above -100 %")
        if self.domain not in DOMAINS:
            raise ValueError(f"domain {self.domain!r}: choose {' or '.join(DOMAINS)}")
        names = [f.value for f in RequestFamily]
        if self.family not in names:
            raise ValueError(f"request family {self.family!r}: choose one of {', '.join(names)}")
        if any(m.endswith(BAND_SUFFIX) for m in self.methods):
            RobustnessBand(self.band)  # raises for a band out of range
        if self.family != "uniform" and self.domain != "general":
            raise ValueError("a request family other than uniform is of the general domain")

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "EvaluationConfig":
        """The config recorded in a result (``result["config"]``, :meth:`to_dict`)."""
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        kw.update(pso=PsoSettings(**d["pso"]), arm=ArmParameters.from_dict(d["arm"]),
                  methods=tuple(d["methods"]), factors=tuple(d["factors"]))
        return cls(**kw)

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["pso"] = self.pso.to_dict()
        d["arm"] = self.arm.to_dict()
        d["arm_fingerprint"] = self.arm.fingerprint()
        d["methods"] = list(self.methods)
        d["factors"] = list(self.factors)
        return d


def perturbations(factors: Sequence[float]) -> list[dict[str, Any]]:
    """Robustness cases: stiffness error and payload error, one at a time."""
    out = []
    for kind in ("stiffness", "payload"):
        for e in factors:
            out.append({"name": f"{kind}{e * 100:+.0f}%", "kind": kind, "error": float(e),
                        "stiffness_factor": 1.0 + e if kind == "stiffness" else 1.0,
                        "payload_factor": 1.0 + e if kind == "payload" else 1.0})
    return out


# ---------------------------------------------------------------------------- worker

#: Plans faster than this (s) are timed again REPEAT_TIMING_CALLS times in a row.
REPEAT_TIMING_BELOW = 0.05
REPEAT_TIMING_CALLS = 5

_WORKER: dict[str, Any] = {}


def _measure(resp) -> dict[str, Any]:
    m = resp.metrics()
    return {"J": float(m["J"]), "V_end": float(m["V_end"]),
            "peak_end_effector_deflection": m["peak_end_effector_deflection"],
            "final_end_effector_deflection": m["final_end_effector_deflection"],
            "residual_amplitude": m["residual_amplitude"],
            "peak_deflection": m["peak_deflection"], "residual_deflection": m["residual_deflection"]}


def _init_worker(config: EvaluationConfig) -> None:
    arm = config.arm
    model = config.model if uses_model(config.methods) else None
    payload_model = config.payload_model if uses_model(config.methods) else None
    planner = Planner(arm, model=model, pso=config.pso, payload_model=payload_model)
    _WORKER.clear()
    _WORKER.update(config=config, planner=planner,
                   arms={p["name"]: arm.scaled(p["stiffness_factor"], p["payload_factor"])
                         for p in (perturbations(config.factors) if config.robustness else [])})
    # warm-up: load every compiled kernel so that no plan pays for it
    qc = qc_trajectory(rest_state(np.zeros(arm.n)), rest_state(np.full(arm.n, 0.1)), 0.2)
    paper_response(arm, qc)
    simulate(arm, qc, dt=config.sim_dt, record_every=10)
    planner.plan(np.zeros(arm.n), np.full(arm.n, 0.1), config.duration, "qc")
    if planner.model is not None:
        planner.plan(np.zeros(arm.n), np.full(arm.n, 0.1), config.duration, "bpnn")
        if "bpnn" + BAND_SUFFIX in config.methods:
            planner.plan(np.zeros(arm.n), np.full(arm.n, 0.1), config.duration, "bpnn",
                         band=RobustnessBand(config.band))


def uses_model(methods: Sequence[str]) -> bool:
    """Whether any of ``methods`` plans with the BPNN model (bpnn, bpnn_band)."""
    return any(m.removesuffix(BAND_SUFFIX) == "bpnn" for m in methods)


def planner_method(method: str, band: float) -> tuple[str, RobustnessBand | None]:
    """The planner's method and robustness band of an evaluation method (``bpnn_band``:
    bpnn for a stiffness band of +-``band``)."""
    if method.endswith(BAND_SUFFIX):
        return method.removesuffix(BAND_SUFFIX), RobustnessBand(band)
    return method, None


def _plan(method: str, start: np.ndarray, goal: np.ndarray, duration: float, index: int):
    """(trajectory or None, info dict)."""
    config: EvaluationConfig = _WORKER["config"]
    arm = config.arm
    if method in SHAPED_METHODS:
        kind, design = SHAPED_METHODS[method]
        t0 = time.perf_counter()
        try:
            traj = shaped_quintic(start, goal, duration, kind=kind, arm=arm, design=design)
        except ShaperTooLongError as exc:
            return None, {"feasible": False, "error": str(exc), "method_used": None,
                          "planning_time": time.perf_counter() - t0, "warnings": []}
        return traj, {"feasible": True, "method_used": method,
                      "planning_time": time.perf_counter() - t0, "warnings": []}
    base, band = planner_method(method, config.band)
    try:
        res = _WORKER["planner"].plan(start, goal, duration, method=base,
                                      seed=config.seed + index, band=band)
    except PlanningRequestError as exc:
        return None, {"feasible": False, "error": str(exc), "method_used": None,
                      "planning_time": float("nan"), "warnings": []}
    info = {"feasible": True, "method_used": res.method, "candidate": str(res.candidate),
            "fallback": res.fallback,
            "planning_time": res.planning_time,
            "warnings": list(res.warnings), "predicted_J": res.objective,
            "predicted_J_qc": res.objective_qc}
    if res.planning_time < REPEAT_TIMING_BELOW:
        # The first call above follows the previous plan's simulation, with the caches full
        # of its data; the same request planned again at once shows the planner's own speed
        # (what benchmarks/bench_planner.py measures).  Both are reported.
        times = [_WORKER["planner"].plan(start, goal, duration, method=base,
                                         seed=config.seed + index, band=band).planning_time
                 for _ in range(REPEAT_TIMING_CALLS)]
        info["planning_time_repeated"] = float(np.median(times))
    return res.trajectory, info


def _evaluate_goal(index: int, goal: np.ndarray, start: np.ndarray | None = None,
                   duration: float | None = None) -> dict[str, Any]:
    """One request's record: from rest at ``start`` (None: 0) to rest at ``goal`` (n,) in
    ``duration`` s (None: the config's)."""
    config: EvaluationConfig = _WORKER["config"]
    arm = config.arm
    start = np.zeros(arm.n) if start is None else np.asarray(start, dtype=float)
    duration = config.duration if duration is None else float(duration)
    every = max(1, int(round(config.model_dt / config.sim_dt)))
    out: dict[str, Any] = {"index": index, "goal": np.asarray(goal).tolist(),
                           "start": start.tolist(), "duration": duration,
                           "move": float(np.max(np.abs(np.asarray(goal) - start))),
                           "methods": {}}
    for method in config.methods:
        traj, info = _plan(method, start, goal, duration, index)
        if traj is not None:
            info["trajectory"] = {"knot_times": traj.knot_times.tolist(),
                                  "knots": traj.knots.tolist()}
            info["paper"] = _measure(paper_response(arm, traj, dt=config.model_dt,
                                                    t_after=config.t_after))
            info["coupled"] = _measure(simulate(arm, traj, dt=config.sim_dt,
                                                t_after=config.t_after, record_every=every))
            rob = {}
            for name, parm in _WORKER["arms"].items():
                p = paper_response(parm, traj, dt=config.model_dt, t_after=config.t_after)
                c = simulate(parm, traj, dt=config.sim_dt, t_after=config.t_after,
                             record_every=every)
                rob[name] = {"paper_J": p.J, "coupled_J": c.J,
                             "coupled_residual_amplitude": c.metrics()["residual_amplitude"]}
            info["robustness"] = rob
        out["methods"][method] = info
    return out


def _evaluate_star(args):
    return _evaluate_goal(*args)


def evaluate_goals(config: EvaluationConfig, indices: Sequence[int]) -> list[dict[str, Any]]:
    """The per-goal records (as ``run_evaluation``'s ``samples``) of the goals ``indices`` of
    the config's goal set, in this process: to recompute part of a report.  Runs the same
    worker code as :func:`run_evaluation` (suppression fields are added by :func:`summarise`)."""
    starts, goals, durations = _requests(config)
    _init_worker(config)
    return [_evaluate_goal(int(i), goals[int(i)], starts[int(i)], durations[int(i)])
            for i in indices]


def _requests(config: EvaluationConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The config's requests: starts, goals (count, n) and durations (count,)."""
    if config.domain == "general" and config.family != "uniform":
        return family_requests(config.arm, RequestFamily(config.family), config.goals,
                               config.seed)
    if config.domain == "general":
        return general_requests(config.arm, config.goals, config.seed)
    goals = evaluation_goals(config.arm, config.goals, config.seed)
    return np.zeros_like(goals), goals, np.full(len(goals), float(config.duration))


# ---------------------------------------------------------------------------- driver

def run_evaluation(config: EvaluationConfig, progress: bool = True,
                   log: Callable[[str], None] | None = None,
                   command: str | None = None, commit: str | None = None) -> dict[str, Any]:
    """Run the evaluation; returns a JSON-able dict (config, goals, held_out, provenance,
    samples, summary, robustness, notes).  ``progress`` shows a tqdm bar over the goals;
    ``command`` is recorded in ``provenance`` with the model's sha256 and ``commit``, the git
    commit of the code (default: :func:`~flexarm_planner.provenance.git_commit` now; a caller
    that writes tracked files between runs takes it once before the first).

    Raises HeldOutError (a ValueError) when the goals are not held out (:func:`check_seed`,
    :func:`held_out_check`), ModelFileError for an unreadable model."""
    log = log or (lambda s: None)
    notes: list[str] = []
    methods = list(config.methods)
    if uses_model(methods) and config.model is None:
        skipped = [m for m in methods if uses_model([m])]
        methods = [m for m in methods if m not in skipped]
        notes.append(f"{', '.join(skipped)} skipped: no BPNN model file (train one with "
                     "`flexarm train`; the shipped model is models/default.npz)")
    if methods != list(config.methods):
        config = dataclasses.replace(config, methods=tuple(methods))
    check_seed(config.seed, config.goal_set)
    starts, goals, durations = _requests(config)
    model = BpnnModel.load(config.model, config.arm) if config.model else None
    held_out = held_out_check(config.arm, goals, model, config.duration,
                              starts=starts if config.domain == "general" else None,
                              durations=durations if config.domain == "general" else None)
    provenance = {"git_commit": commit or git_commit(), "command": command,
                  "model_sha256": file_sha256(config.model) if config.model else None,
                  "payload_model_sha256": (file_sha256(config.payload_model)
                                           if config.payload_model else None)}
    cases = perturbations(config.factors) if config.robustness else []
    t0 = time.perf_counter()
    jobs = [(i, g, st, d) for i, (g, st, d) in enumerate(zip(goals, starts, durations))]
    bar = None
    if progress:
        from tqdm import tqdm  # the progress bar only: not loaded for a quiet run

        bar = tqdm(total=len(jobs), desc="evaluate", unit="goal")
    samples: list[dict[str, Any]] = []
    workers = min(config.workers, len(jobs), os.cpu_count() or 1)
    if workers <= 1:
        _init_worker(config)
        for job in jobs:
            samples.append(_evaluate_star(job))
            if bar is not None:
                bar.update()
    else:
        import multiprocessing as mp  # worker processes only (--workers > 1)
        from concurrent.futures import ProcessPoolExecutor

        ctx = mp.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                 initargs=(config,)) as pool:
            for res in pool.map(_evaluate_star, jobs):
                samples.append(res)
                if bar is not None:
                    bar.update()
    if bar is not None:
        bar.close()
    samples.sort(key=lambda s: s["index"])
    summary, robustness = summarise(samples, config.methods, cases)
    for m in config.methods:
        e = summary[m]
        if e["infeasible"]:
            notes.append(f"{m}: infeasible on {e['infeasible']} of {len(samples)} goals "
                         f"({'; '.join(e['errors'])[:300]})")
        if e["fell_back_to_qc"]:
            notes.append(f"{m}: the planner answered with the QC trajectory on "
                         f"{e['fell_back_to_qc']} of {e['feasible']} goals (see per-sample "
                         "warnings; these count as 0 % suppression under the paper model)")
    wall = time.perf_counter() - t0
    log(f"evaluated {len(samples)} goals x {len(config.methods)} methods in {wall:.1f} s")
    return {"format": "flexarm-evaluation", "version": 2, "config": config.to_dict(),
            "goals": goals.tolist(), "starts": starts.tolist(),
            "durations": durations.tolist(), "held_out": held_out, "provenance": provenance,
            "cases": cases, "samples": samples, "summary": summary,
            "robustness": robustness, "notes": notes, "wall_time": wall,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def sample_histories(result: dict[str, Any], index: int | None = None) -> dict[str, Any]:
    """Time histories (paper model and coupled simulator) of every method for one goal,
    recomputed from the stored trajectories (for the per-sample figures)."""

    cfg = result["config"]
    arm = ArmParameters.from_dict(cfg["arm"])
    index = cfg["sample"] if index is None else index
    s = result["samples"][index]
    every = max(1, int(round(cfg["model_dt"] / cfg["sim_dt"])))
    out = {"index": index, "goal": s["goal"], "methods": {}}
    for m, info in s["methods"].items():
        if not info["feasible"]:
            continue
        tr = Trajectory(info["trajectory"]["knot_times"], np.array(info["trajectory"]["knots"]))
        out["methods"][m] = {
            "paper": paper_response(arm, tr, dt=cfg["model_dt"], t_after=cfg["t_after"]),
            "coupled": simulate(arm, tr, dt=cfg["sim_dt"], t_after=cfg["t_after"],
                                record_every=every)}
    return out
