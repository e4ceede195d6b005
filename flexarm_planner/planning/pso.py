"""Offline PSO search for the via-points that minimise J (paper Sec. III.B, eq. 55).

The search vector X is the (N, n, 3) via-point array (theta, omega, alpha per
via-point and joint) flattened, D = 3 n N (27 for the paper's arm).  The whole
swarm is evaluated in one batched call of :func:`objective_batch`.

Search box (per dimension, centred on X0 = the QC state at the via times):
with s_i = max(|theta_if - theta_i0|, ``min_scale``) the joint's displacement
and T the duration, half-widths are ``theta_span`` s_i, ``omega_span`` s_i / T
and ``alpha_span`` s_i / T^2; via-point angles are also kept inside the joint
limits.  X0 itself is particle 0, so the result is never worse than QC.  A particle that leaves
the joint limits or the arm's motor limits (velocity, acceleration, torque:
:mod:`flexarm_planner.physics.limits`) is infeasible (J = inf); the polish penalises both.

Anytime search: with a ``deadline`` the swarm and the polish are evaluated in chunks of a few
milliseconds (at the measured cost per trajectory) and a chunk is started only if it still
ends, with the final evaluations, before the deadline; the best point found so far is then
returned with ``deadline_reached``.  Chunked evaluation gives the same J bit for bit (every
trajectory is scored on its own), so a search the deadline does not cut is the same search.
No ROS imports.
"""
from __future__ import annotations

import dataclasses
import enum
import time
from typing import Callable, Sequence

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import POLISH_LIMIT_POWER, blended_cost, suppression
from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.physics.limits import limit_ratio
from flexarm_planner.physics.trajectory import limit_violation, rest_state
from flexarm_planner.physics.vibration import objective_batch, objective_step
from flexarm_planner.planning.qc import via_point_coefficients, x0_via_points

__all__ = ["PsoSettings", "PsoResult", "SearchCut", "pso_search", "search_box", "swarm_like_trajectories"]


@dataclasses.dataclass(frozen=True)
class PsoSettings:
    """PSO settings; defaults are the paper's (Sec. IV.B) plus our search box and the four
    additions of docs/planning.md (polish, coupled objective, regularisation, limit penalty:
    why, and what each measurably changes, is there).

    Attributes:
        particles, iterations: swarm size and iteration count (paper: 99 x 80).
        inertia, cognitive, social: w, c1, c2 of eq. 55 (paper: 0.7298, 1.49618, 1.49618).
        velocity_clamp: v_max per dimension as a fraction of the box width.
        init_spread: initial particles uniform in X0 +- init_spread * half-width.
        theta_span, omega_span, alpha_span, min_scale: the search box (module docstring).
        n_via: via-points per joint (N = 3).
        dt: objective resolution, s (1 ms).
        resolution_duration: motions up to this long (s) are scored at ``dt``; a longer one
            with the step count of one this long (2000 steps per motion at the defaults,
            :func:`~flexarm_planner.physics.vibration.objective_step`), so the swarm costs the
            same for any duration above it; J is then within 1.5e-4 of its 1 ms value
            (tested).  None: ``dt`` at every duration (the swarm's cost grows with T).  The
            coupled term of the polish keeps its ``coupled_dt`` at every duration: the coupled
            model's stiff 529 rad/s mode bounds a stable RK4 step to about 5 ms, so the
            polish still costs more for longer motions (a deadline bounds it).
        patience: stop early after this many iterations without a relative improvement of
            ``tolerance`` in the best J (None: run all iterations).
        polish_iterations: after the swarm, at most this many L-BFGS-B iterations (box
            constrained, forward-difference gradient evaluated as one batch) from the best
            particle; 0 gives the paper's plain PSO.
        polish_objective: what the polish minimises: ``paper`` (J of the paper's decoupled
            model, as the swarm), ``coupled`` (J measured on the coupled model, the
            simulator's ground truth) or ``both`` (default): the blended cost
            paper_weight * J/J_qc (paper) + (1 - paper_weight) * J/J_qc (coupled)
            (:func:`flexarm_planner.physics.cost.blended_cost`).
        paper_weight: w of the blended cost, in [0, 1].
        regularization: lambda of the polish's Tikhonov term lambda * sum(((X - X0) / width)^2)
            (box-normalised), >= 0.  The polish starts from X0; the swarm's best is kept
            instead when its regularised cost is lower.
        coupled_dt: RK4 step of the coupled objective in the polish, s (the reported J is
            re-measured at ``dt``).
        limit_penalty: weight (per rad^2, in units of the polish's normalised cost) of the
            squared joint-limit excursion, or of the squared motor-limit excess (largest
            peak / limit - 1), in the polish (``POLISH_LIMIT_POWER``).  A polished point that
            still leaves the limits is pulled back towards X0 (bisection on the correction's
            scale) until it is feasible.

    Raises ValueError (naming the field) for a setting out of its range.
    """

    particles: int = 99
    iterations: int = 80
    inertia: float = 0.7298
    cognitive: float = 1.49618
    social: float = 1.49618
    velocity_clamp: float = 0.2
    init_spread: float = 0.5
    theta_span: float = 0.5
    omega_span: float = 2.5
    alpha_span: float = 10.0
    min_scale: float = 0.1
    n_via: int = 3
    dt: float = 1e-3
    resolution_duration: float | None = 2.0
    patience: int | None = None
    tolerance: float = 1e-4
    polish_iterations: int = 100
    polish_objective: str = "both"
    paper_weight: float = 0.6
    coupled_dt: float = 4e-3
    regularization: float = 0.03
    limit_penalty: float = 1e4

    def __post_init__(self) -> None:
        if self.polish_objective not in ("paper", "coupled", "both"):
            raise ValueError(f"PSO polish_objective must be paper, coupled or both, got "
                             f"{self.polish_objective!r}")
        if not (np.isfinite(self.regularization) and self.regularization >= 0):
            raise ValueError(f"PSO regularization must be >= 0, got {self.regularization}")
        if not (np.isfinite(self.limit_penalty) and self.limit_penalty >= 0):
            raise ValueError(f"PSO limit_penalty must be >= 0, got {self.limit_penalty}")
        if not 0.0 <= self.paper_weight <= 1.0:
            raise ValueError(f"PSO paper_weight must lie in [0, 1], got {self.paper_weight}")
        if int(self.polish_iterations) < 0:
            raise ValueError(f"PSO polish_iterations must be >= 0, got {self.polish_iterations}")
        for name in ("particles", "iterations", "n_via"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"PSO {name} must be at least 1, got {getattr(self, name)}")
        if self.resolution_duration is not None and not (
                np.isfinite(self.resolution_duration) and self.resolution_duration > 0):
            raise ValueError(f"PSO resolution_duration must be positive or None, got "
                             f"{self.resolution_duration}")
        for name in ("velocity_clamp", "init_spread", "theta_span", "omega_span", "alpha_span",
                     "min_scale", "dt"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"PSO {name} must be positive, got {v}")
        for name in ("inertia", "cognitive", "social"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"PSO {name} must be non-negative, got {v}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


class SearchCut(enum.Enum):
    """Where a deadline stopped a search (:attr:`PsoResult.cut_during`)."""

    NONE = "none"      # it ran to its end
    SWARM = "swarm"    # during the initial swarm or an iteration
    POLISH = "polish"  # during the L-BFGS-B polish


@dataclasses.dataclass
class PsoResult:
    """Outcome of one search.

    via_points (N, n, 3); x0 (N, n, 3); objective = best J; objective_qc = J of X0
    (QC); objective_swarm = best J of the swarm before the polish; history
    (iterations + 1,) best swarm J after each iteration (entry 0: initial swarm), shorter
    when the deadline stopped the swarm; swarm_iterations = completed swarm iterations;
    polish_completed = the polish ran to its own end (False: not run, or cut);
    deadline_reached = the deadline stopped the search (the result is its best so far);
    cut_during = where it stopped it (:class:`SearchCut`: ``SWARM``, the initial swarm or an
    iteration; ``POLISH``; ``NONE`` when it did not).
    J values are at the search's resolution (``PsoSettings.resolution_duration``)."""

    via_points: np.ndarray
    x0: np.ndarray
    objective: float
    objective_qc: float
    history: np.ndarray
    evaluations: int
    wall_time: float
    objective_swarm: float = float("nan")
    objective_coupled: float = float("nan")
    objective_coupled_qc: float = float("nan")
    swarm_iterations: int = 0
    polish_completed: bool = False
    deadline_reached: bool = False
    cut_during: SearchCut = SearchCut.NONE

    @property
    def suppression(self) -> float:
        """1 - J_pso / J_qc (Sec. IV.D; :func:`flexarm_planner.physics.cost.suppression`)."""
        return suppression(self.objective, self.objective_qc)


def search_box(arm: ArmParameters, start: np.ndarray, goal: np.ndarray, duration: float,
               settings: PsoSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X0 and the box (lower, upper), each (N, n, 3)."""
    x0 = x0_via_points(start, goal, duration, settings.n_via)
    scale = np.maximum(np.abs(np.asarray(goal, float)[:, 0] - np.asarray(start, float)[:, 0]),
                       settings.min_scale)                                       # (n,)
    half = np.stack([settings.theta_span * scale,
                     settings.omega_span * scale / duration,
                     settings.alpha_span * scale / duration**2], axis=-1)        # (n, 3)
    lower = x0 - half
    upper = x0 + half
    lower[..., 0] = np.maximum(lower[..., 0], arm.lower)
    upper[..., 0] = np.minimum(upper[..., 0], arm.upper)
    return x0, lower, upper


def swarm_like_trajectories(arm: ArmParameters, duration: float, rng: np.random.Generator,
                            count: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Trajectories like those a swarm scores, for checking objectives: from rest at 0 to rest
    at a goal drawn uniformly in the joint limits, X0 and ``count - 1`` particles spread over
    half the default search box (:func:`search_box` with ``PsoSettings()``) around it.

    Draws the goal (n,) and then the (count, N, n, 3) particles from ``rng``, in that order.
    Returns the knot times (N+2,), s, and the quintic coefficients (count, N+1, n, 6)
    (:func:`flexarm_planner.planning.qc.via_point_coefficients`); row 0 is X0's."""
    start, goal = rest_state(np.zeros(arm.n)), rest_state(rng.uniform(arm.lower, arm.upper))
    x0, lower, upper = search_box(arm, start, goal, duration, PsoSettings())
    X = x0 + 0.5 * (rng.uniform(lower, upper, size=(count,) + x0.shape) - x0)
    X[0] = x0
    return via_point_coefficients(start, goal, X, duration)


def pso_search(arm: ArmParameters, start: np.ndarray, goal: np.ndarray, duration: float,
               settings: PsoSettings | None = None, *, seed: int | np.random.Generator | None = 0,
               initial: np.ndarray | None = None,
               progress: Callable[[int, float], None] | None = None,
               deadline: float | None = None,
               band_arms: Sequence[ArmParameters] | None = None) -> PsoResult:
    """Search the via-points minimising J between ``start`` and ``goal`` (n, 3) states.

    Args:
        seed: seed or Generator; the same seed gives the same result.
        initial: optional extra particle (N, n, 3), e.g. a network's prediction, kept
            in the swarm beside X0.
        progress: called as progress(iteration, best_J) after each iteration.
        deadline: ``time.perf_counter()`` value by which the search returns (None: no limit).
            Anytime: the swarm stops after its last chunk of evaluations that fits, the
            polish likewise, and the best point so far is returned with
            ``deadline_reached``.  The one evaluation that always runs is X0's (under both
            models; the answer if nothing else fits): a deadline shorter than that is
            overrun by it.  Without a cut the result is bit-identical to the one without
            a deadline.
        band_arms: the arms of a robustness band (:mod:`flexarm_planner.planning.robust`;
            ``arm`` is the nominal one and need not be among them): the search minimises the
            mean over them of J / J_qc (each arm's quintic), in the nominal arm's J units
            (J_qc of ``arm`` times that mean; the same for the coupled J of the polish), and a
            particle is infeasible when it leaves the motor limits of any of them.  The
            result's objectives are then those band objectives.  None: ``arm`` alone.
    """
    settings = settings or PsoSettings()
    t_start = time.perf_counter()
    budget = _Budget(deadline)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    start = np.asarray(start, float)
    goal = np.asarray(goal, float)
    x0, lower, upper = search_box(arm, start, goal, duration, settings)
    shape = x0.shape
    lo, hi, x0f = lower.ravel(), upper.ravel(), x0.ravel()
    width = hi - lo
    P, D = settings.particles, x0f.size
    vmax = settings.velocity_clamp * width
    dt = objective_step(duration, settings.dt, settings.resolution_duration)

    def coefficients(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return via_point_coefficients(start, goal, X.reshape((-1,) + shape), duration)

    band = None if band_arms is None else tuple(band_arms)
    paper, coupled = objective_batch, coupled_objective_batch  # of ``arm``, or the band's
    if band is not None:
        x0_coeffs = coefficients(x0f[None])
        paper = _band_objective(arm, band, objective_batch, x0_coeffs, dt)
        coupled = _band_objective(arm, band, coupled_objective_batch, x0_coeffs,
                                  settings.coupled_dt)

    def cost(X: np.ndarray) -> np.ndarray:
        times, coeffs = coefficients(X)
        J = paper(arm, times, coeffs, dt)
        return np.where(infeasibility(times, coeffs) > 0.0, np.inf, J)

    def infeasibility(times: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
        """> 0 where a trajectory leaves the joint limits (rad beyond) or the motor limits
        (peak / limit - 1, of any band arm), 0 where it keeps both."""
        ratio = limit_ratio(arm, times, coeffs)
        for a in band or ():
            ratio = np.maximum(ratio, limit_ratio(a, times, coeffs))
        return np.maximum(limit_violation(arm, coeffs, duration), np.maximum(ratio - 1.0, 0.0))

    def coupled_cost(X: np.ndarray) -> np.ndarray:
        times, coeffs = coefficients(X)
        return coupled(arm, times, coeffs, settings.coupled_dt)

    # Initial swarm around X0; particle 0 is X0 itself (never worse than QC).
    X = x0f + settings.init_spread * (rng.uniform(lo, hi, size=(P, D)) - x0f)
    X[0] = x0f
    if initial is not None and P > 1:
        X[1] = np.clip(np.asarray(initial, float).ravel(), lo, hi)
    X = np.clip(X, lo, hi)
    Vel = rng.uniform(-vmax, vmax, size=(P, D)) * 0.1
    if deadline is None:
        f, complete = cost(X), True
        Jc_qc = float(coupled_cost(x0f[None])[0])
    else:  # X0 first, under both models: the answer if nothing else fits, and the costs
        f = np.full(P, np.inf)
        f[:1] = budget.timed("paper", cost, X[:1])
        Jc_qc = float(budget.timed("coupled", coupled_cost, x0f[None])[0])
        # what always follows the search: the kept point re-scored under both models
        budget.reserve = 2.0 * (budget.per["paper"] + budget.per["coupled"]) + _RESERVE
        f[1:], complete = budget.evaluate("paper", cost, X[1:])
    evaluations = P
    # J of the quintic itself, also when it breaks the motor limits (then every particle may)
    J_qc = float(f[0]) if np.isfinite(f[0]) else float(
        paper(arm, *coefficients(x0f[None]), settings.dt)[0])
    pbest, pbest_f = X.copy(), f.copy()
    g = int(np.argmin(f))
    gbest, gbest_f = X[g].copy(), float(f[g])
    history = [gbest_f]
    stall = 0
    swarm_iterations = 0
    for it in range(settings.iterations if complete else 0):
        r1 = rng.random((P, D))
        r2 = rng.random((P, D))
        # eq. 55: v <- w v + c1 r1 (pbest - x) + c2 r2 (gbest - x); x <- x + v
        Vel = (settings.inertia * Vel + settings.cognitive * r1 * (pbest - X)
               + settings.social * r2 * (gbest - X))
        np.clip(Vel, -vmax, vmax, out=Vel)
        X = X + Vel
        out = (X < lo) | (X > hi)
        Vel[out] = 0.0  # absorbing walls: stop at the box edge
        np.clip(X, lo, hi, out=X)
        f, complete = budget.evaluate("paper", cost, X)  # unevaluated particles: inf
        evaluations += P
        better = f < pbest_f
        pbest[better] = X[better]
        pbest_f[better] = f[better]
        g = int(np.argmin(pbest_f))
        improved = pbest_f[g] < gbest_f * (1.0 - settings.tolerance)
        if pbest_f[g] < gbest_f:
            gbest, gbest_f = pbest[g].copy(), float(pbest_f[g])
        if not complete:
            break
        swarm_iterations += 1
        history.append(gbest_f)
        if progress is not None:
            progress(it + 1, gbest_f)
        stall = 0 if improved else stall + 1
        if settings.patience is not None and stall >= settings.patience:
            break
    swarm_f = gbest_f

    polish_completed = False
    cut_during = SearchCut.NONE if complete else SearchCut.SWARM
    if complete and settings.polish_iterations > 0 and J_qc > 0 and Jc_qc > 0:  # J_qc = 0: no motion
        wp = {"paper": 1.0, "coupled": 0.0, "both": settings.paper_weight}[settings.polish_objective]

        def polish_cost(X: np.ndarray) -> np.ndarray:
            times, coeffs = coefficients(X)  # once for both models and the limit check
            f = blended_cost(
                wp, paper(arm, times, coeffs, dt) if wp > 0 else None, J_qc,
                coupled(arm, times, coeffs, settings.coupled_dt) if wp < 1
                else None, Jc_qc, infeasibility(times, coeffs),
                settings.limit_penalty, POLISH_LIMIT_POWER)
            return f + settings.regularization * np.sum(((X - x0f) / width) ** 2, axis=-1)

        def timed_polish_cost(X: np.ndarray) -> np.ndarray:
            f, done = budget.evaluate("polish", polish_cost, X)
            if not done:
                raise _DeadlineReached
            return f

        # Polish from X0: the result then moves continuously with the request (a smooth
        # database for the BPNN); the swarm's best is kept if it is still better.
        f_pair, done = budget.evaluate("polish", polish_cost, np.stack([x0f, gbest]))
        if done:
            f_x0, f_swarm = f_pair
            x, _, n_eval, polish_completed = _polish(timed_polish_cost, x0f, float(f_x0), lo, hi,
                                                     settings.polish_iterations)
            x, n_back = _feasible_towards(
                lambda X: infeasibility(*coefficients(X)), x0f, x)
            f_best = float(polish_cost(x[None])[0])
            evaluations += n_eval + n_back + 1
            if f_best < f_swarm:
                gbest = x
                gbest_f = float(cost(gbest[None])[0])
        if budget.reached:
            cut_during = SearchCut.POLISH
    Jc = float(coupled_cost(gbest[None])[0])
    return PsoResult(via_points=gbest.reshape(shape), x0=x0, objective=gbest_f, objective_qc=J_qc,
                     history=np.asarray(history), evaluations=evaluations,
                     wall_time=time.perf_counter() - t_start, objective_swarm=swarm_f,
                     objective_coupled=Jc, objective_coupled_qc=Jc_qc,
                     swarm_iterations=swarm_iterations, polish_completed=polish_completed,
                     deadline_reached=budget.reached, cut_during=cut_during)


def _band_objective(arm: ArmParameters, band: tuple[ArmParameters, ...], objective: Callable,
                    x0_coeffs: tuple[np.ndarray, np.ndarray], h: float) -> Callable:
    """``objective`` (objective_batch or coupled_objective_batch: (arm, times, coeffs, h) ->
    (B,)) over a band: J_qc(arm) x the mean over ``band`` of J_k / J_qc,k, the quintic's J
    (x0_coeffs) at the step ``h`` of the call (an arm whose quintic does not vibrate counts
    its J as is)."""
    qc = {h: np.array([float(objective(a, *x0_coeffs, h)[0]) for a in band])}
    nominal = {h: float(objective(arm, *x0_coeffs, h)[0])}

    def band_objective(_arm: ArmParameters, times: np.ndarray, coeffs: np.ndarray,
                       step: float) -> np.ndarray:
        if step not in qc:
            qc[step] = np.array([float(objective(a, *x0_coeffs, step)[0]) for a in band])
            nominal[step] = float(objective(arm, *x0_coeffs, step)[0])
        total = np.zeros(len(coeffs))
        for a, jq in zip(band, qc[step]):
            J = objective(a, times, coeffs, step)
            total += J / jq if jq > 0.0 else J
        return nominal[step] * total / len(band)

    return band_objective


#: Seconds of each chunk of a deadline search's evaluations (the granularity of the cut).
CHUNK_SECONDS = 4e-3
#: Seconds kept free before the deadline beside the measured final evaluations (the
#: feasibility bisection, the result's assembly).
_RESERVE = 5e-4


class _DeadlineReached(Exception):
    """Raised inside the polish's cost when its next evaluation would pass the deadline."""


class _Budget:
    """The deadline of one search and the measured cost of one trajectory of each objective.

    Without a deadline every evaluation is one call, as it always was."""

    def __init__(self, deadline: float | None):
        self.deadline = deadline
        self.per: dict[str, float] = {}  # objective -> seconds per trajectory (last measured)
        self.reserve = 0.0
        self.reached = False

    def timed(self, key: str, cost: Callable[[np.ndarray], np.ndarray],
              X: np.ndarray) -> np.ndarray:
        """cost(X), measuring its cost per trajectory (always runs)."""
        t = time.perf_counter()
        f = cost(X)
        self.per[key] = (time.perf_counter() - t) / len(X)
        return f

    def evaluate(self, key: str, cost: Callable[[np.ndarray], np.ndarray],
                 X: np.ndarray) -> tuple[np.ndarray, bool]:
        """(cost of each row of X, complete): rows evaluated in chunks of about CHUNK_SECONDS,
        each started only if it ends, with the reserve, before the deadline; rows left
        unevaluated get inf."""
        if self.deadline is None:
            return cost(X), True
        f = np.full(len(X), np.inf)
        i = 0
        while i < len(X):
            per = self.per.get(key)
            size = 1 if per is None else int(min(len(X) - i, max(1, CHUNK_SECONDS // per)))
            if time.perf_counter() + size * (per or 0.0) + self.reserve > self.deadline:
                self.reached = True
                return f, False
            f[i:i + size] = self.timed(key, cost, X[i:i + size])
            i += size
        return f, True


def _feasible_towards(excursion: Callable[[np.ndarray], np.ndarray], x0: np.ndarray,
                      x: np.ndarray, steps: int = 20) -> tuple[np.ndarray, int]:
    """x itself if it keeps the joint limits, else the point x0 + s (x - x0) with the largest
    feasible s in [0, 1] (bisection, ``steps`` halvings; x0 is feasible), and the number
    of trajectories checked."""
    if excursion(x[None])[0] <= 0.0:
        return x, 1
    lo_s, hi_s = 0.0, 1.0
    for _ in range(steps):
        mid = 0.5 * (lo_s + hi_s)
        if excursion((x0 + mid * (x - x0))[None])[0] <= 0.0:
            lo_s = mid
        else:
            hi_s = mid
    return x0 + lo_s * (x - x0), steps + 1


def _polish(cost: Callable[[np.ndarray], np.ndarray], x: np.ndarray, fx: float, lo: np.ndarray,
            hi: np.ndarray, iterations: int) -> tuple[np.ndarray, float, int, bool]:
    """Box-constrained L-BFGS-B from x in box-normalised coordinates z = (x - lo) / width.

    The forward-difference gradient costs one batched call of D + 1 trajectories.  Returns
    the best point probed, its cost, the trajectories evaluated and whether the minimiser
    ran to its end (False: ``cost`` raised _DeadlineReached; the best so far is returned)."""
    from scipy.optimize import minimize  # the polish only: online planning never loads it

    width = hi - lo
    D = x.size
    eps = 1e-7
    scale = fx if fx > 0 else 1.0  # J of order 1 for the line search
    count = [0]
    best = [fx, x.copy()]

    def fun(z: np.ndarray) -> tuple[float, np.ndarray]:
        xc = lo + z * width
        # step inwards at the upper wall so every probe stays inside the box
        h = np.where(z + eps <= 1.0, eps, -eps)
        P = np.vstack([xc, xc + np.diag(h * width)])
        f = cost(P)
        # infeasible probes (joint limits) get a large finite cost so the gradient stays
        # finite, and so do absurd ones (a coupled RK4 step that diverged: J ~ 1e300 made
        # the difference quotient overflow to inf)
        big = 1e3 * max(abs(fx), 1.0)
        f = np.where(np.isfinite(f) & (np.abs(f) < 1e100 * big), f, big)
        count[0] += D + 1
        if f[0] < best[0]:
            best[0], best[1] = float(f[0]), xc.copy()
        return float(f[0]) / scale, (f[1:] - f[0]) / h / scale

    z0 = np.clip((x - lo) / width, 0.0, 1.0)
    try:
        minimize(fun, z0, jac=True, method="L-BFGS-B", bounds=[(0.0, 1.0)] * D,
                 options={"maxiter": iterations, "ftol": 1e-10, "gtol": 1e-9})
    except _DeadlineReached:
        return best[1], best[0], count[0], False
    return best[1], best[0], count[0], True
