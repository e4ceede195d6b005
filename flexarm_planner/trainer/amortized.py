"""The general network, trained on the objective itself (amortised optimisation; beyond the paper).

The domain (:func:`general_domain`): every rest-to-rest motion with start and goal inside the
joint limits and a duration in [0.5, 2.5] s whose quintic keeps the motor limits (the
planner refuses the others).  A PSO label per request would be needed for a regression in
this six-dimensional space (and the labels are multi-basin: docs/planning.md), so the
network is trained on what counts online: each step draws a fresh batch of random requests
(:func:`sample_requests`), plans them with the network (correction AD = net(x) * motion
scale added to X0, eq. 51-52; the input x is :func:`~flexarm_planner.planning.bpnn.general_input`),
and descends the mean of

    C = J(plan) / J(QC)                      (paper's model, the fast stepper, eq. 53)
        + limit_weight * sum_q,j relu(peak_qj / limit_qj - 1)^2     (motor limits)
        + position_weight * sum_j>=2 (excess of the joint limits, rad)^2

(with ``loss`` ``log`` the first term is its logarithm; with ``coupled_weight`` c > 0 it is
the planner's blended cost (1 - c) J/J_qc (paper) + c J_lin/J_lin,qc of the coupled model
linearised about the plan, :func:`~flexarm_planner.physics.differentiable.linearized_objective`)

With ``heads`` H > 1 the network proposes H plans per request and the request's cost is
winner-takes-all, relaxed: (1 - eps) C of its best head + eps times the mean C of the others
(``head_epsilon``).  The planner scores every head and keeps the best, so only the best has to
be good: each head can stay a smooth function of the request while the heads together follow
an optimum that jumps between basins (multiple-choice learning; the relaxation keeps the heads
that lose everywhere from freezing).

through the differentiable models of :mod:`flexarm_planner.physics.differentiable`
(torch autograd; the gradient is checked against finite differences in the tests).  The
mean of J / J_qc is one minus the mean suppression, the figure the evaluation reports.
Joint 1's absolute angle is not an input (the models do not depend on it), so its joint
limit is left to the planner's selection (it scales a correction that leaves them).

A share of every batch (``paper_slice_fraction``) comes from the paper's slice (from rest at
0, 1 s), the requests the paper evaluates on.

Reproducible: one seeded ``numpy.random.Generator`` draws every batch, torch is seeded, and
the checkpoint (written atomically every ``checkpoint_every`` steps and at a time limit)
holds the weights, the optimiser, the generator's state and the history, so a killed run
resumes where its checkpoint left it and ends with the same model as an uninterrupted run on
the same number of threads.

Imports torch (heavy): the trainer only.  No ROS imports.
"""
from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

from flexarm_planner.physics import differentiable as dm
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.trajectory import rest_state
from flexarm_planner.planning.bpnn import FORMAT_VERSION, BpnnModel, MinMax, general_input
from flexarm_planner.planning.planner import linear_per_segment
from flexarm_planner.planning.qc import motion_scale, request_features, x0_via_points
from flexarm_planner.provenance import file_sha256
from flexarm_planner.serialization import jsonable

__all__ = ["AmortizedSettings", "general_domain", "sample_requests", "GeneralNetwork",
           "RequestBatch", "plan_cost", "train_general", "CHECKPOINT_VERSION",
           "write_general_outputs", "input_normalisation", "network_via_points", "load_weights",
           "VALIDATION_STREAM", "validation_stream"]

CHECKPOINT_VERSION = 2  # 2: the validation requests from validation_stream (was [seed, 1])
#: the spawn key of the validation requests' stream (:func:`validation_stream`)
VALIDATION_STREAM = 1


@dataclasses.dataclass(frozen=True)
class AmortizedSettings:
    """Settings of :func:`train_general` (all stored in the model's meta and the checkpoint).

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
    """

    hidden: int = 256
    steps: int = 5000
    batch_size: int = 256
    learning_rate: float = 1e-3
    objective_steps: int = 160
    duration_lower: float = 0.5
    duration_upper: float = 2.5
    paper_slice_fraction: float = 0.2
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
        if not 0.0 <= self.coupled_weight <= 1.0:
            raise ValueError(f"coupled_weight must lie in [0, 1], got {self.coupled_weight}")
        if not self.linear_step > 0.0:
            raise ValueError(f"linear_step must be positive, got {self.linear_step}")
        if not 0.0 <= self.head_epsilon < 1.0:
            raise ValueError(f"head_epsilon must lie in [0, 1), got {self.head_epsilon}")
        if not self.head_spread >= 0.0:
            raise ValueError(f"head_spread must be >= 0, got {self.head_spread}")
        for name in ("heads", "hidden", "steps", "batch_size", "validation_size", "validate_every",
                     "checkpoint_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")


def general_domain(arm: ArmParameters, settings: AmortizedSettings) -> dict[str, Any]:
    """The domain a general model declares (the format of ``BpnnModel.domain``): positions
    inside the joint limits, velocities and accelerations 0 at both ends, durations in
    [duration_lower, duration_upper] s; ``kind`` names it for the docs and the CLI."""
    lo = np.stack([arm.lower, np.zeros(arm.n), np.zeros(arm.n)], axis=1)
    hi = np.stack([arm.upper, np.zeros(arm.n), np.zeros(arm.n)], axis=1)
    return {"kind": "rest_to_rest", "start_lower": lo, "start_upper": hi, "goal_lower": lo,
            "goal_upper": hi, "duration_lower": float(settings.duration_lower),
            "duration_upper": float(settings.duration_upper),
            "motor_limits": "the quintic of the request keeps them (else it is refused)"}


@dataclasses.dataclass(frozen=True)
class RequestBatch:
    """B rest-to-rest requests: start and goal positions (B, n) rad, durations (B,) s."""

    start: np.ndarray
    goal: np.ndarray
    duration: np.ndarray

    def __len__(self) -> int:
        return int(self.duration.shape[0])


def _s_curve(n_via: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rest-to-rest quintic s(u) = 10 u^3 - 15 u^4 + 6 u^5 and its first two derivatives
    at the via-point times u = k / (N + 1), k = 1..N: X0 = start + delta [s, s'/T, s''/T^2]."""
    u = np.arange(1, n_via + 1) / (n_via + 1)
    return (10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4,
            60 * u - 180 * u**2 + 120 * u**3)


class GeneralNetwork(torch.nn.Module):
    """The general network in torch: normalised input x (B, I) -> ADN (B, heads * 3 N n) (head
    k's block k), one tanh layer, odd in the angle inputs (:attr:`BpnnModel.symmetric`).  The
    first head's output layer starts at zero, so the untrained network answers X0 (the
    quintic); further heads start from it plus noise (:meth:`spread_heads`)."""

    def __init__(self, n_joints: int, n_via: int, hidden: int, phase_features: bool = False,
                 heads: int = 1, spread: float = 0.5):
        super().__init__()
        self.angles = 2 * n_joints - 1
        self.heads = int(heads)
        self.outputs = 3 * n_via * n_joints
        inputs = (4 if phase_features else 2) * n_joints
        self.W1 = torch.nn.Parameter(torch.empty(inputs, hidden, dtype=torch.float64))
        self.b1 = torch.nn.Parameter(torch.empty(hidden, dtype=torch.float64))
        self.W2 = torch.nn.Parameter(torch.zeros(hidden, self.heads * self.outputs,
                                                 dtype=torch.float64))
        bound = 1.0 / np.sqrt(inputs)
        torch.nn.init.uniform_(self.W1, -bound, bound)
        torch.nn.init.uniform_(self.b1, -bound, bound)
        self.spread_heads(spread)

    def spread_heads(self, spread: float) -> None:
        """Set heads 2.. to head 1's output weights plus N(0, s^2) noise, s = ``spread`` *
        max(std of head 1's weights, 1 / sqrt(hidden)) (torch's generator: seeded by the
        caller).  Identical heads would stay identical: the noise is what lets them part."""
        if self.heads == 1:
            return
        with torch.no_grad():
            first = self.W2[:, :self.outputs]
            s = spread * max(float(first.std()), 1.0 / np.sqrt(first.shape[0]))
            for k in range(1, self.heads):
                self.W2[:, k * self.outputs:(k + 1) * self.outputs] = (
                    first + s * torch.randn(first.shape, dtype=first.dtype))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = self.angles
        za = x[:, :a] @ self.W1[:a]
        zt = x[:, a:] @ self.W1[a:] + self.b1
        return 0.5 * (torch.tanh(zt + za) - torch.tanh(zt - za)) @ self.W2


def load_weights(net: GeneralNetwork, model: BpnnModel, settings: AmortizedSettings,
                 name: str = "model") -> None:
    """Copy the weights of the general ``model`` into ``net`` (the inverse of the export); a
    one-head model into a net of several heads starts them all from it
    (:meth:`GeneralNetwork.spread_heads` with ``settings.head_spread``); raises ValueError when
    it is not a general model of net's size, heads (one or net's) and ``settings``' inputs."""
    if (model.inputs != "general" or model.W1.shape != tuple(net.W1.shape)
            or (model.phase_arm is not None) != settings.phase_features
            or model.heads not in (1, net.heads)):
        raise ValueError(f"{name}: not a general model of this size, heads and these inputs "
                         f"(its weights {model.W1.shape}, {model.heads} head(s), inputs "
                         f"{model.inputs}; the network: {tuple(net.W1.shape)}, {net.heads})")
    with torch.no_grad():
        net.W1.copy_(torch.as_tensor(model.W1))
        net.b1.copy_(torch.as_tensor(model.b1))
        net.W2[:, :model.W2.shape[1]] = torch.as_tensor(model.W2)
    if model.heads != net.heads:
        net.spread_heads(settings.head_spread)


def input_normalisation(arm: ArmParameters, settings: AmortizedSettings) -> MinMax:
    """The fixed map of the general input to [-1, 1] (from the domain, not from data): start
    angles of joints 2..n by +-max|limit|, displacements by +-(upper - lower), T by its range
    (odd in the angles, as the mirror symmetry needs)."""
    reach = np.maximum(np.abs(arm.lower), np.abs(arm.upper))[1:]
    span = arm.upper - arm.lower
    lo = np.concatenate([-reach, -span, [settings.duration_lower]])
    hi = np.concatenate([reach, span, [settings.duration_upper]])
    if settings.phase_features:  # sin and cos of the phases: already in [-1, 1]
        lo = np.concatenate([lo, -np.ones(2 * arm.n)])
        hi = np.concatenate([hi, np.ones(2 * arm.n)])
    return MinMax(lo, hi)


def modal_phase(tarm: dm.TorchArm, start: torch.Tensor, goal: torch.Tensor,
                duration: torch.Tensor) -> torch.Tensor:
    """:func:`flexarm_planner.planning.qc.modal_phase` in torch: (B, n)."""
    w = [torch.sqrt(tarm.k / dm.rigid(tarm, th, torch.zeros_like(th), torch.zeros_like(th),
                                      full_mass=False)[0])
         for th in (start, 0.5 * (start + goal), goal)]
    return duration[:, None] * (w[0] + 4.0 * w[1] + w[2]) / 6.0


def _qc_peak_ratio(tarm: dm.TorchArm, start: np.ndarray, goal: np.ndarray,
                   duration: np.ndarray, steps: int, n_via: int) -> np.ndarray:
    """Largest motor-limit ratio of each request's quintic on the objective grid, (B,)."""
    with torch.no_grad():
        knots = _rest_knots(torch.as_tensor(start), torch.as_tensor(goal), None)
        dur = torch.as_tensor(duration)
        coeffs = dm.quintic_coefficients(dur, knots)
        motion = dm.sample_motion(coeffs, dur, steps)
        peaks = dm.motion_peaks(tarm, motion)
        return torch.amax(peaks / tarm.motion_limits, dim=(1, 2)).numpy()


def sample_requests(arm: ArmParameters, rng: np.random.Generator, size: int,
                    settings: AmortizedSettings, tarm: dm.TorchArm | None = None) -> RequestBatch:
    """``size`` random requests of the domain: start and goal uniform in the joint limits,
    duration uniform in [duration_lower, duration_upper] s, a share ``paper_slice_fraction``
    from rest at 0 in 1 s instead; requests whose quintic breaks the motor limits are drawn
    again (the planner refuses them)."""
    tarm = tarm or dm.TorchArm.from_arm(arm)
    n = arm.n
    starts, goals, durs = [], [], []
    have = 0
    while have < size:
        m = 2 * (size - have) + 8
        start = rng.uniform(arm.lower, arm.upper, size=(m, n))
        goal = rng.uniform(arm.lower, arm.upper, size=(m, n))
        dur = rng.uniform(settings.duration_lower, settings.duration_upper, size=m)
        paper = rng.random(m) < settings.paper_slice_fraction
        start[paper] = 0.0
        dur[paper] = 1.0
        ok = _qc_peak_ratio(tarm, start, goal, dur, settings.objective_steps, settings.n_via) <= 1.0
        starts.append(start[ok])
        goals.append(goal[ok])
        durs.append(dur[ok])
        have += int(ok.sum())
    return RequestBatch(np.concatenate(starts)[:size], np.concatenate(goals)[:size],
                        np.concatenate(durs)[:size])


def _rest_knots(start: torch.Tensor, goal: torch.Tensor, via: torch.Tensor | None) -> torch.Tensor:
    """Knots (B, N+2, n, 3) from rest at ``start`` (B, n) through ``via`` (B, N, n, 3) (None:
    no via-points) to rest at ``goal``."""
    z = torch.zeros_like(start)
    s = torch.stack([start, z, z], dim=-1)[:, None]
    g = torch.stack([goal, z, z], dim=-1)[:, None]
    return torch.cat([s, g] if via is None else [s, via, g], dim=1)


def network_via_points(net: GeneralNetwork, norm: MinMax, batch: RequestBatch, n_via: int,
                       tarm: dm.TorchArm | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The network's via-points OU = X0 + AD of every head (B, heads, N, n, 3) and X0 (B, N,
    n, 3) (eq. 51-52), for the rest-to-rest requests ``batch`` (what
    :meth:`BpnnModel.head_via_points` computes in numpy); ``tarm``: the arm of the modal-phase
    inputs (None: the network has none)."""
    start = torch.as_tensor(batch.start)
    goal = torch.as_tensor(batch.goal)
    T = torch.as_tensor(batch.duration)
    delta = goal - start
    raw = [start[:, 1:], delta, T[:, None]]  # general_input
    if tarm is not None:
        phi = modal_phase(tarm, start, goal, T)
        raw += [torch.sin(phi), torch.cos(phi)]
    raw = torch.cat(raw, dim=1)
    x = raw * torch.as_tensor(norm.forward_gain) + torch.as_tensor(norm.forward_offset)
    s, sd, sdd = (torch.as_tensor(a) for a in _s_curve(n_via))
    x0 = torch.stack([start[:, None] + delta[:, None] * s[None, :, None],
                      delta[:, None] * sd[None, :, None] / T[:, None, None],
                      delta[:, None] * sdd[None, :, None] / T[:, None, None] ** 2], dim=-1)
    scale = torch.clamp(delta.abs().amax(dim=1), min=0.1)  # motion_scale's s
    unit = torch.stack([torch.ones_like(T), 1.0 / T, 1.0 / T**2], dim=-1)  # (B, 3)
    B = x0.shape[0]
    ad = (net(x).reshape((B, net.heads) + x0.shape[1:])
          * (scale[:, None] * unit)[:, None, None, None, :])
    return x0[:, None] + ad, x0


def plan_cost(net: GeneralNetwork, arm: ArmParameters, tarm: dm.TorchArm, norm: MinMax,
              batch: RequestBatch, settings: AmortizedSettings,
              epsilon: float | None = None) -> tuple[torch.Tensor, dict[str, np.ndarray]]:
    """C (see the module docstring) of the network's plans for ``batch``, (B,): with several
    heads (1 - eps) C of the request's best head + eps times the others' mean (``epsilon``, None:
    ``settings.head_epsilon``; 0: the best head's C, what the planner's choice sees), and the
    parts of the best head's (numpy, (B,)): ``ratio`` J / J_qc (paper model), ``linear_ratio``
    J_lin / J_lin,qc (with ``coupled_weight`` > 0), ``limit`` the largest motor-limit ratio,
    ``position`` the joint-limit excess of joints 2..n, rad, and ``head`` its index."""
    N = settings.n_via
    start = torch.as_tensor(batch.start)
    goal = torch.as_tensor(batch.goal)
    T = torch.as_tensor(batch.duration)
    via, x0 = network_via_points(net, norm, batch, N, tarm if settings.phase_features else None)
    B, H = via.shape[:2]
    # the heads' plans head after head (row h B + b), then the quintics
    starts, goals, Ts = start.repeat(H, 1), goal.repeat(H, 1), T.repeat(H)
    plans = via.transpose(0, 1).reshape((H * B,) + x0.shape[1:])
    knots = torch.cat([_rest_knots(starts, goals, plans), _rest_knots(start, goal, x0)])
    dur2 = torch.cat([Ts, T])
    coeffs = dm.quintic_coefficients(dur2 / (N + 1), knots)
    motion = dm.sample_motion(coeffs, dur2, settings.objective_steps)
    J = dm.paper_objective(tarm, motion)
    J_plan, J_qc = J[:H * B], J[H * B:].detach().repeat(H)
    ratio = J_plan / torch.clamp(J_qc, min=1e-12)
    fit = ratio
    linear_ratio = None
    if settings.coupled_weight > 0.0:
        K = N + 1  # one step count for the batch: that of its longest motion
        steps = K * linear_per_segment(float(T.max()), K, settings.linear_step)
        with torch.no_grad():  # QC's is a constant of the request
            Jl_qc = torch.clamp(dm.linearized_objective(
                tarm, dm.sample_motion(coeffs[H * B:], T, steps)), min=1e-12).repeat(H)
        Jl = dm.linearized_objective(tarm, dm.sample_motion(coeffs[:H * B], Ts, steps))
        linear_ratio = Jl / Jl_qc
        c = settings.coupled_weight  # physics.cost.blended_cost's weighting, per request
        fit = (1.0 - c) * ratio + c * linear_ratio
    plan = dm.Motion(*(a[:H * B] for a in (motion.theta, motion.omega, motion.alpha)),
                     motion.h[:H * B], motion.duration[:H * B])
    peaks = dm.motion_peaks(tarm, plan) / tarm.motion_limits  # (H B, 3, n)
    limit_excess = torch.sum(torch.relu(peaks - 1.0) ** 2, dim=(1, 2))
    pos = plan.theta[:, :, 1:]
    over = torch.relu(pos - tarm.upper[1:]) + torch.relu(tarm.lower[1:] - pos)
    position_excess = over.amax(dim=1)
    if settings.loss == "log":
        fit = torch.log(torch.clamp(fit, min=1e-9))
    cost = (fit + settings.limit_weight * limit_excess
            + settings.position_weight * torch.sum(position_excess**2, dim=1)).reshape(H, B)
    best = torch.argmin(cost.detach(), dim=0)  # (B,)
    rows = best * B + torch.arange(B)  # the best head's row of each request
    if H > 1:
        eps = settings.head_epsilon if epsilon is None else float(epsilon)
        weight = torch.full_like(cost, eps / (H - 1))
        weight[best, torch.arange(B)] = 1.0 - eps
        cost = torch.sum(weight * cost, dim=0)
    else:
        cost = cost[0]
    parts = {"ratio": ratio.detach()[rows].numpy(),
             "limit": torch.amax(peaks, dim=(1, 2)).detach()[rows].numpy(),
             "position": position_excess.detach().amax(dim=1)[rows].numpy(),
             "head": best.numpy()}
    if linear_ratio is not None:
        parts["linear_ratio"] = linear_ratio.detach()[rows].numpy()
    return cost, parts


def _checkpoint_path(model_path: Path) -> Path:
    return model_path.with_name(model_path.name + ".ckpt")


def _save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)  # atomic: a kill never leaves a half-written checkpoint


def train_general(arm: ArmParameters, model_path: str | Path,
                  settings: AmortizedSettings | None = None, *, resume: bool = True,
                  max_seconds: float | None = None, exemplars: dict[str, np.ndarray] | None = None,
                  progress: Callable[[int, dict[str, float]], None] | None = None,
                  command: str = "", init: str | Path | None = None,
                  checkpoint: str | Path | None = None
                  ) -> tuple[BpnnModel | None, dict[str, Any]]:
    """Train the general network and write it to ``model_path`` (a ``.npz`` model file).

    Args:
        resume: continue from ``<model_path>.ckpt`` when it exists (its settings and arm must
            match, else ValueError); False starts afresh (overwriting the checkpoint).
        max_seconds: stop after this much wall time this run, checkpoint and return (None, info);
            a later call with ``resume`` goes on.
        exemplars: database exemplars to store in the model: ``start``, ``goal`` (S, n)
            positions, ``duration`` (S,), ``via_points`` (S, N, n, 3) (e.g. the PSO database
            of the paper's slice); the planner scores the nearest ones beside the network.
        progress: called as progress(step, figures) after every step (figures: ``cost``,
            ``ratio``, and ``val_cost``/``val_ratio`` when validated).
        init: a general model file (same arm, hidden size and inputs) whose weights start the
            training instead of the random initialisation: a second stage of training, e.g.
            at a lower learning rate (its sha256 is part of the checkpoint's identity).
        checkpoint: the checkpoint file (default ``<model_path>.ckpt``).
    Returns:
        (model, info): the model with the best validation weights (None when stopped by
        ``max_seconds`` before the last step), and info (history, timings, checkpoint path).
    """
    settings = settings or AmortizedSettings()
    model_path = Path(model_path)
    ckpt_path = Path(checkpoint) if checkpoint is not None else _checkpoint_path(model_path)
    tarm = dm.TorchArm.from_arm(arm)
    norm = input_normalisation(arm, settings)
    torch.manual_seed(settings.seed)
    net = GeneralNetwork(arm.n, settings.n_via, settings.hidden, settings.phase_features,
                         settings.heads, settings.head_spread)
    opt = torch.optim.Adam(net.parameters(), lr=settings.learning_rate)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=settings.steps,
                                                       eta_min=settings.learning_rate * 0.01)
    rng = np.random.default_rng(settings.seed)
    val_rng = validation_stream(settings.seed)  # its own stream: fixed requests
    validation = sample_requests(arm, val_rng, settings.validation_size, settings, tarm)
    identity = {"settings": dataclasses.asdict(settings), "arm": arm.fingerprint(),
                "version": CHECKPOINT_VERSION}
    if init is not None:
        load_weights(net, BpnnModel.load(init, arm), settings, str(init))
        identity["init_sha256"] = file_sha256(init)
    step = 0
    history: dict[str, list] = {"step": [], "cost": [], "ratio": [], "val_step": [],
                                "val_cost": [], "val_ratio": [], "val_limit_ok": []}
    best: tuple[float, dict | None, int] = (float("inf"), None, 0)
    wall_before = cpu_before = 0.0
    if resume and ckpt_path.is_file():
        state = torch.load(ckpt_path, weights_only=False)
        if state["identity"] != identity:
            raise ValueError(f"checkpoint {ckpt_path} was made with other settings or for "
                             "another arm; delete it or pass the same settings")
        net.load_state_dict(state["net"])
        opt.load_state_dict(state["opt"])
        sched.load_state_dict(state["sched"])
        rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        step, history = state["step"], state["history"]
        best = (state["best_cost"], state["best_net"], state["best_step"])
        wall_before, cpu_before = state["wall"], state["cpu"]
    t_wall, t_cpu = time.perf_counter(), time.process_time()

    def checkpoint() -> None:
        _save_checkpoint(ckpt_path, {
            "identity": identity, "net": net.state_dict(), "opt": opt.state_dict(),
            "sched": sched.state_dict(), "rng": rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(), "step": step, "history": history,
            "best_cost": best[0], "best_net": best[1], "best_step": best[2],
            "wall": wall_before + time.perf_counter() - t_wall,
            "cpu": cpu_before + time.process_time() - t_cpu})

    while step < settings.steps:
        batch = sample_requests(arm, rng, settings.batch_size, settings, tarm)
        cost, parts = plan_cost(net, arm, tarm, norm, batch, settings)
        loss = cost.mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        step += 1
        figures = {"cost": float(loss.detach()), "ratio": float(np.mean(parts["ratio"]))}
        history["step"].append(step)
        history["cost"].append(figures["cost"])
        history["ratio"].append(figures["ratio"])
        if step % settings.validate_every == 0 or step == settings.steps:
            with torch.no_grad():
                # the best head's cost: what the planner's choice among the heads sees
                vcost, vparts = plan_cost(net, arm, tarm, norm, validation, settings, epsilon=0.0)
            vc = float(vcost.mean())
            figures.update(val_cost=vc, val_ratio=float(np.mean(vparts["ratio"])))
            history["val_step"].append(step)
            history["val_cost"].append(vc)
            history["val_ratio"].append(figures["val_ratio"])
            history["val_limit_ok"].append(float(np.mean(vparts["limit"] <= 1.0)))
            if "linear_ratio" in vparts:
                figures["val_linear_ratio"] = float(np.mean(vparts["linear_ratio"]))
                history.setdefault("val_linear_ratio", []).append(figures["val_linear_ratio"])
            # the figure the selection sees: a plan worse than QC is answered by QC
            history.setdefault("val_clipped", []).append(float(np.mean(np.minimum(vparts["ratio"], 1.0))))
            figures["val_clipped"] = history["val_clipped"][-1]
            if vc < best[0]:
                best = (vc, {k: v.detach().clone() for k, v in net.state_dict().items()}, step)
        if progress is not None:
            progress(step, figures)
        if step % settings.checkpoint_every == 0:
            checkpoint()
        if max_seconds is not None and time.perf_counter() - t_wall > max_seconds \
                and step < settings.steps:
            checkpoint()
            return None, {"stopped_at": step, "checkpoint": str(ckpt_path), "history": history}
    checkpoint()
    wall = wall_before + time.perf_counter() - t_wall
    cpu = cpu_before + time.process_time() - t_cpu
    final = best[1] if best[1] is not None else net.state_dict()
    info = {"history": history, "best_step": best[2], "best_val_cost": best[0],
            "wall_time": wall, "cpu_time": cpu, "checkpoint": str(ckpt_path),
            "threads": torch.get_num_threads(), "init": identity.get("init_sha256")}
    model = _export(arm, settings, norm, final, exemplars, info, command)
    model.save(model_path)
    return model, info


def _export(arm: ArmParameters, settings: AmortizedSettings, norm: MinMax,
            state: dict[str, torch.Tensor], exemplars: dict[str, np.ndarray] | None,
            info: dict[str, Any], command: str) -> BpnnModel:
    """The trained weights as a :class:`BpnnModel` (``general``, mirror-symmetric)."""
    n, N = arm.n, settings.n_via
    O = 3 * N * n
    out_norm = MinMax(-np.ones(O), np.ones(O))  # the network outputs AD / motion scale itself
    keys = outs = None
    size = 0
    if exemplars is not None:
        start, goal = np.asarray(exemplars["start"], float), np.asarray(exemplars["goal"], float)
        dur = np.asarray(exemplars["duration"], float)
        via = np.asarray(exemplars["via_points"], float).reshape(len(dur), N, n, 3)
        # the planner's own X0, motion scale and inputs (planning.qc, planning.bpnn)
        rests = [(rest_state(a), rest_state(b), float(T)) for a, b, T in zip(start, goal, dur)]
        x0 = np.stack([x0_via_points(a, b, T, N) for a, b, T in rests])
        scale = np.stack([motion_scale(a, b, T, N) for a, b, T in rests])
        outs = ((via - x0) / scale).reshape(len(dur), O)
        keys = norm.forward(np.stack([
            general_input(request_features(a, b, T), arm if settings.phase_features else None)
            for a, b, T in rests]))
        size = len(dur)
    c = settings.coupled_weight
    objective = ("mean J/J_qc (paper model) + limit penalties" if c == 0.0 else
                 f"mean of {1.0 - c:g} J/J_qc (paper model) + {c:g} J/J_qc (coupled model "
                 "linearised about the plan) + limit penalties")
    training = {"kind": "amortized", "objective": objective,
                "settings": dataclasses.asdict(settings),
                "best_step": info["best_step"], "best_val_cost": info["best_val_cost"],
                "final_val_ratio": info["history"]["val_ratio"][-1],
                "wall_time": info["wall_time"], "cpu_time": info["cpu_time"],
                "threads": info["threads"], "command": command,
                "init_sha256": info.get("init")}
    return BpnnModel(
        W1=state["W1"].numpy().copy(), b1=state["b1"].numpy().copy(),
        W2=state["W2"].numpy().copy(), b2=np.zeros(settings.heads * O), input_norm=norm,
        output_norm=out_norm,
        arm_fingerprint=arm.fingerprint(), stiffness_formula=arm.stiffness_formula,
        n_joints=n, n_via=N, domain=general_domain(arm, settings),
        dataset={"size": size, "exemplars": "PSO database" if size else "none",
                 "requests_seen": settings.steps * settings.batch_size},
        training=json.loads(json.dumps(jsonable(training))), format_version=FORMAT_VERSION,
        exemplar_keys=keys, exemplar_outputs=outs, inputs="general", symmetric=True,
        phase_arm=arm if settings.phase_features else None, heads=settings.heads)


def validation_stream(seed: int) -> np.random.Generator:
    """The generator of the trainer's validation requests for training seed ``seed``:
    ``SeedSequence(seed, spawn_key=(VALIDATION_STREAM,))``, a stream no other purpose draws
    from (``default_rng([seed, 1])``, its earlier stream, is the database's random goals')."""
    return np.random.default_rng(np.random.SeedSequence(int(seed),
                                                        spawn_key=(VALIDATION_STREAM,)))


def write_general_outputs(model_path: str | Path, model: BpnnModel, info: dict[str, Any]
                          ) -> list[str]:
    """The learning curve (CSV and PNG: training cost per step, validation J / J_qc) and the
    training report (Markdown) next to ``model_path``; returns the lines to print."""
    p = Path(model_path)
    stem = p.name[:-4] if p.name.endswith(".npz") else p.name
    csv, png, md = (p.with_name(stem + suffix) for suffix in ("_loss.csv", "_loss.png",
                                                              "_training.md"))
    h = info["history"]
    columns = ["val_cost", "val_ratio", "val_clipped"]
    header = "step,cost,ratio,val_cost,val_ratio,val_clipped_ratio"
    if h.get("val_linear_ratio"):  # trained on the blended cost (coupled_weight > 0)
        columns.append("val_linear_ratio")
        header += ",val_linear_ratio"
    val = dict(zip(h["val_step"], zip(*(h[c] for c in columns))))
    with open(csv, "w") as fh:
        fh.write(header + "\n")
        for step, c, r in zip(h["step"], h["cost"], h["ratio"]):
            v = val.get(step)
            fh.write(f"{step},{c:.6e},{r:.6e}," + (",".join(f"{x:.6e}" for x in v) if v
                                                    else "," * (len(columns) - 1)) + "\n")
    plotted = _plot(png, h)
    t = model.training
    lines = [f"model: {p} (general, {model.n_joints} joints, hidden {model.W1.shape[1]}, "
             f"{model.n_exemplars} exemplars)",
             f"sha256 `{file_sha256(p)}`",
             f"steps: {t['settings']['steps']} x {t['settings']['batch_size']} requests; best "
             f"validation step {t['best_step']}",
             f"validation (its own {t['settings']['validation_size']} requests): mean J/J_qc "
             f"{h['val_ratio'][-1]:.4f} (last), mean min(J/J_qc, 1) {min(h['val_clipped']):.4f} "
             "(best)" + (f"; linearised coupled model: mean J/J_qc {h['val_linear_ratio'][-1]:.4f}"
                         " (last)" if h.get("val_linear_ratio") else ""),
             f"wall time {t['wall_time']:.0f} s, CPU time {t['cpu_time']:.0f} s, "
             f"{t['threads']} torch threads",
             f"learning curve: {csv}" + (f", {png}" if plotted else "")]
    md.write_text("# Training report: general model\n\n" + "\n".join(f"- {x}" for x in lines)
                  + f"\n- command: `{t.get('command') or '(library call)'}`\n")
    return lines + [f"training report: {md}"]


def _plot(path: Path, h: dict[str, list]) -> bool:
    try:
        import matplotlib  # optional: the plot is a convenience

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:  # noqa: BLE001 - the plot is a convenience
        return False
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    ax.plot(h["val_step"], h["val_ratio"], label="validation mean J/J_qc")
    ax.plot(h["val_step"], h["val_clipped"], label="validation mean min(J/J_qc, 1)")
    if h.get("val_linear_ratio"):
        ax.plot(h["val_step"], h["val_linear_ratio"],
                label="validation mean J/J_qc, linearised coupled model")
    ax.set_xlabel("step")
    ax.set_ylabel("J / J_qc (paper model unless labelled)")
    ax.set_ylim(0, 1.2)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return True
