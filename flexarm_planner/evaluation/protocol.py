"""The paper's Section IV comparison, on the paper model and the coupled simulator (issue 7).

    from flexarm_planner.evaluation.protocol import EvaluationConfig, run_evaluation
    result = run_evaluation(EvaluationConfig(goals=20, model="models/default.npz"))
    result["summary"]["pso"]["coupled"]["mean_suppression"]

Protocol (spec "The paper's results to beat"):

* Goals: ``goals`` random goals, uniform in the joint-limit box, drawn with
  ``numpy.random.default_rng(seed)``, default seed :data:`EVAL_SEED` = 2020.  The trainer
  (issue 5, spec "BPNN") uses the 7^3 grid over the joint-limit box plus random goals drawn
  with seed :data:`TRAINING_SEED` = 0; the evaluation refuses seed 0 and asserts that no goal
  lies within ``GRID_TOLERANCE`` rad (max-norm) of a grid point or of a goal of the trainer's
  default sample plan (:func:`training_goals`, :func:`evaluation_goals`).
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
deterministic for a given seed (PSO seed = seed + goal index).  No ROS imports.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time
from collections import Counter
from typing import Any, Callable, Sequence

import numpy as np

from flexarm_planner.physics.arm import ArmParameters, default_arm
from flexarm_planner.physics.cost import suppression
from flexarm_planner.physics.coupled import simulate
from flexarm_planner.physics.trajectory import Trajectory, rest_state
from flexarm_planner.physics.vibration import paper_response
from flexarm_planner.errors import PlanningRequestError
from flexarm_planner.planning.planner import Planner
from flexarm_planner.planning.pso import PsoSettings
from flexarm_planner.planning.qc import qc_trajectory
from flexarm_planner.planning.shapers import ShaperTooLongError, shaped_quintic
from flexarm_planner.trainer.database import SamplePlan

__all__ = ["EVAL_SEED", "TRAINING_SEED", "ALL_METHODS", "DEFAULT_METHODS", "PLANNER_METHODS",
           "SHAPED_METHODS", "EvaluationConfig", "evaluation_goals", "training_goals", "perturbations",
           "run_evaluation", "sample_histories", "summarise"]

#: Seed of the evaluation goals (disjoint from the trainer's).
EVAL_SEED = 2020
#: Seed the trainer uses for its random goals (issue 5); refused here.
TRAINING_SEED = 0
#: Grid points per joint of the training plan (7^3 grid), for the disjointness check.
TRAINING_GRID_POINTS = 7
GRID_TOLERANCE = 1e-3

PLANNER_METHODS = ("qc", "pso", "bpnn")
#: shaped methods: (shaper kind, design)
SHAPED_METHODS = {"zv": ("zv", "per_joint"), "zvd": ("zvd", "per_joint"),
                  "zv_mm": ("zv", "multimode"), "zvd_mm": ("zvd", "multimode")}
ALL_METHODS = PLANNER_METHODS + tuple(SHAPED_METHODS)
DEFAULT_METHODS = ("qc", "pso", "bpnn", "zv", "zvd", "zv_mm")
DEFAULT_FACTORS = (-0.2, -0.1, 0.1, 0.2)
MODELS = ("paper", "coupled")


@dataclasses.dataclass
class EvaluationConfig:
    """Settings of one evaluation run (see the module docstring)."""

    goals: int = 20
    seed: int = EVAL_SEED
    duration: float = 1.0
    methods: tuple[str, ...] = DEFAULT_METHODS
    model: str | None = None          # BPNN model file; None: bpnn is skipped
    pso: PsoSettings = dataclasses.field(default_factory=PsoSettings)
    robustness: bool = True
    factors: tuple[float, ...] = DEFAULT_FACTORS
    workers: int = 2
    sim_dt: float = 1e-4
    model_dt: float = 1e-3
    t_after: float = 1.0
    sample: int = 0                   # goal index shown in the per-sample figures
    arm: ArmParameters = dataclasses.field(default_factory=default_arm)

    def __post_init__(self) -> None:
        self.methods = tuple(dict.fromkeys(("qc",) + tuple(self.methods)))  # qc first, always
        unknown = [m for m in self.methods if m not in ALL_METHODS]
        if unknown:
            raise ValueError(f"unknown method(s) {unknown}; choose from {', '.join(ALL_METHODS)}")
        if self.goals < 1:
            raise ValueError(f"goals must be at least 1, got {self.goals}")
        if not 0 <= self.sample < self.goals:
            raise ValueError(f"sample index {self.sample} is not one of the {self.goals} goals")
        if self.workers < 1:
            raise ValueError(f"workers must be at least 1, got {self.workers}")
        self.factors = tuple(float(f) for f in self.factors)
        if any(f <= -1.0 for f in self.factors):
            raise ValueError("robustness factors must be above -100 %")

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["pso"] = self.pso.to_dict()
        d["arm"] = self.arm.to_dict()
        d["arm_fingerprint"] = self.arm.fingerprint()
        d["methods"] = list(self.methods)
        d["factors"] = list(self.factors)
        return d


# ---------------------------------------------------------------------------- goals

def _training_grid(arm: ArmParameters, points: int) -> list[np.ndarray]:
    return [np.linspace(lo, hi, points) for lo, hi in zip(arm.lower, arm.upper)]


def training_goals(arm: ArmParameters) -> np.ndarray:
    """Goal positions of the trainer's default sample plan (7^3 grid + 300 random, seed 0),
    from :class:`flexarm_planner.trainer.database.SamplePlan` itself."""
    return np.stack([s.goal[:, 0] for s in SamplePlan(seed=TRAINING_SEED).samples(arm)])


def evaluation_goals(arm: ArmParameters, count: int, seed: int = EVAL_SEED) -> np.ndarray:
    """``count`` goals (count, n), uniform in the joint-limit box, disjoint from the training set.

    Drawn with ``default_rng(seed)`` (the trainer draws with ``default_rng([seed, 1])``).
    Raises ValueError for the training seed; AssertionError if a goal falls within
    GRID_TOLERANCE (max-norm) of a training grid point or of a training goal."""
    if seed == TRAINING_SEED:
        raise ValueError(f"seed {seed} is the trainer's seed: evaluation goals must be held out")
    goals = np.random.default_rng(seed).uniform(arm.lower, arm.upper, size=(count, arm.n))
    grid = _training_grid(arm, TRAINING_GRID_POINTS)
    # a goal is on the grid only if every coordinate is near a grid value
    near = np.stack([np.min(np.abs(goals[:, j, None] - grid[j][None, :]), axis=1)
                     for j in range(arm.n)], axis=1)
    assert np.all(near.max(axis=1) > GRID_TOLERANCE), "an evaluation goal coincides with a grid point"
    train = training_goals(arm)
    d = np.max(np.abs(goals[:, None, :] - train[None, :, :]), axis=-1)
    assert np.all(d > GRID_TOLERANCE), "an evaluation goal coincides with a training goal"
    return goals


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
    model = config.model if "bpnn" in config.methods else None
    planner = Planner(arm, model=model, pso=config.pso)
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


def _plan(method: str, goal: np.ndarray, index: int):
    """(trajectory or None, info dict)."""
    config: EvaluationConfig = _WORKER["config"]
    arm = config.arm
    start = np.zeros(arm.n)
    if method in SHAPED_METHODS:
        kind, design = SHAPED_METHODS[method]
        t0 = time.perf_counter()
        try:
            traj = shaped_quintic(start, goal, config.duration, kind=kind, arm=arm, design=design)
        except ShaperTooLongError as exc:
            return None, {"feasible": False, "error": str(exc), "method_used": None,
                          "planning_time": time.perf_counter() - t0, "warnings": []}
        return traj, {"feasible": True, "method_used": method,
                      "planning_time": time.perf_counter() - t0, "warnings": []}
    try:
        res = _WORKER["planner"].plan(start, goal, config.duration, method=method,
                                      seed=config.seed + index)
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
        times = [_WORKER["planner"].plan(start, goal, config.duration, method=method,
                                         seed=config.seed + index).planning_time
                 for _ in range(REPEAT_TIMING_CALLS)]
        info["planning_time_repeated"] = float(np.median(times))
    return res.trajectory, info


def _evaluate_goal(index: int, goal: np.ndarray) -> dict[str, Any]:
    config: EvaluationConfig = _WORKER["config"]
    arm = config.arm
    every = max(1, int(round(config.model_dt / config.sim_dt)))
    out: dict[str, Any] = {"index": index, "goal": np.asarray(goal).tolist(), "methods": {}}
    for method in config.methods:
        traj, info = _plan(method, goal, index)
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


# ---------------------------------------------------------------------------- summary

def _stats(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": float("nan"), "median": float("nan"), "min": float("nan"),
                "max": float("nan"), "count": 0}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "min": float(v.min()),
            "max": float(v.max()), "count": int(v.size)}


def summarise(samples: list[dict[str, Any]], methods: Sequence[str],
              cases: Sequence[dict[str, Any]]) -> tuple[dict, dict]:
    """Per-method summary and robustness summary; also writes per-sample suppression in place."""
    summary: dict[str, Any] = {}
    for s in samples:
        qc = s["methods"]["qc"]
        for m in methods:
            info = s["methods"][m]
            if not info["feasible"]:
                continue
            info["suppression"] = {mod: suppression(info[mod]["J"], qc[mod]["J"])
                                   for mod in MODELS}
            info["robustness_suppression"] = {
                name: {"paper": suppression(r["paper_J"], qc["robustness"][name]["paper_J"]),
                       "coupled": suppression(r["coupled_J"], qc["robustness"][name]["coupled_J"])}
                for name, r in info["robustness"].items()}
    for m in methods:
        ok = [s["methods"][m] for s in samples if s["methods"][m]["feasible"]]
        entry: dict[str, Any] = {
            "feasible": len(ok), "infeasible": len(samples) - len(ok),
            "errors": sorted({s["methods"][m].get("error", "") for s in samples
                              if not s["methods"][m]["feasible"]}),
            "fell_back_to_qc": sum(1 for i in ok if i.get("candidate") == "qc" and m != "qc"),
            "warnings": sum(len(i["warnings"]) for i in ok),
            "planning_time": _stats([i["planning_time"] for i in ok]),
            "planning_time_repeated": _stats([i.get("planning_time_repeated") for i in ok]),
            # which candidate each plan kept ("network", "network x0.75", "exemplar 1", ...)
            "candidates": dict(sorted(Counter(i.get("candidate", "") for i in ok).items())),
        }
        for mod in MODELS:
            sup = _stats([i["suppression"][mod] for i in ok])
            entry[mod] = {
                "mean_suppression": sup["mean"], "median_suppression": sup["median"],
                "min_suppression": sup["min"], "max_suppression": sup["max"],
                "mean_J": _stats([i[mod]["J"] for i in ok])["mean"],
                "mean_peak_end_effector_deflection":
                    _stats([i[mod]["peak_end_effector_deflection"] for i in ok])["mean"],
                "mean_residual_amplitude": _stats([i[mod]["residual_amplitude"] for i in ok])["mean"],
                "mean_final_end_effector_deflection":
                    _stats([i[mod]["final_end_effector_deflection"] for i in ok])["mean"],
            }
        summary[m] = entry
    robustness: dict[str, Any] = {}
    for case in cases:
        name = case["name"]
        row = {"case": case}
        for m in methods:
            ok = [s["methods"][m] for s in samples if s["methods"][m]["feasible"]]
            row[m] = {
                "coupled_mean_suppression": _stats(
                    [i["robustness_suppression"][name]["coupled"] for i in ok])["mean"],
                "coupled_median_suppression": _stats(
                    [i["robustness_suppression"][name]["coupled"] for i in ok])["median"],
                "paper_mean_suppression": _stats(
                    [i["robustness_suppression"][name]["paper"] for i in ok])["mean"],
                "coupled_mean_residual_amplitude": _stats(
                    [i["robustness"][name]["coupled_residual_amplitude"] for i in ok])["mean"],
            }
        robustness[name] = row
    return summary, robustness


# ---------------------------------------------------------------------------- driver

def run_evaluation(config: EvaluationConfig, progress: bool = True,
                   log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the evaluation; returns a JSON-able dict (config, goals, samples, summary,
    robustness, notes).  ``progress`` shows a tqdm bar over the goals."""
    log = log or (lambda s: None)
    notes: list[str] = []
    methods = list(config.methods)
    if "bpnn" in methods and config.model is None:
        methods.remove("bpnn")
        notes.append("bpnn skipped: no BPNN model file (train one with `flexarm train`; "
                     "the shipped model is models/default.npz)")
    if methods != list(config.methods):
        config = dataclasses.replace(config, methods=tuple(methods))
    goals = evaluation_goals(config.arm, config.goals, config.seed)
    cases = perturbations(config.factors) if config.robustness else []
    t0 = time.perf_counter()
    jobs = [(i, g) for i, g in enumerate(goals)]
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
    return {"format": "flexarm-evaluation", "version": 1, "config": config.to_dict(),
            "goals": goals.tolist(), "cases": cases, "samples": samples, "summary": summary,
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
