"""The general network in torch and the cost it is trained on (:mod:`.amortized` trains it).

:class:`GeneralNetwork` (one tanh layer, odd in the angle inputs, ``heads`` plans per request),
its fixed input map (:func:`input_normalisation`, with the modal phases of :func:`modal_phase`),
:func:`load_weights` from a general model file, :func:`sample_requests` (random requests of the
domain whose quintic keeps the motor limits), :func:`network_via_points` (the plans, eq. 51-52)
and :func:`plan_cost` (the cost C of :mod:`flexarm_planner.trainer.amortized`'s docstring, per
request, through the differentiable models of :mod:`flexarm_planner.physics.differentiable`).

A tip payload per request (``AmortizedSettings.payload_upper`` > 0): the sampler draws one for
every request, the cost is that of the arm carrying it (a batched
:class:`~flexarm_planner.physics.differentiable.TorchArm`), and the network reads it as its last
input (normalised over [0, payload_upper]; even under the mirror, like T), its modal phases
those of the arm carrying it.

Imports torch (heavy): the trainer only.  No ROS imports.
"""
from __future__ import annotations

import numpy as np
import torch

from flexarm_planner.physics import differentiable as dm
from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.box import BOX_MARGIN, box_correction
from flexarm_planner.planning.bpnn import BpnnModel, MinMax
from flexarm_planner.planning.families import (GENERAL_DURATIONS, RequestFamily, draw_request)
from flexarm_planner.planning.planner import linear_per_segment
from flexarm_planner.trainer.amortized_settings import AmortizedSettings, RequestBatch

__all__ = ["GeneralNetwork", "load_weights", "input_normalisation", "modal_phase",
           "sample_requests", "network_via_points", "plan_cost"]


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
    quintic); further heads start from it plus noise (:meth:`spread_heads`).  The inputs are
    those of :func:`~flexarm_planner.planning.bpnn.general_input`: the 2 n - 1 angles first
    (odd), then T, the phases' sin and cos (``phase_features``) and, with ``payload_input``,
    the request's payload last (all even: the mirror leaves them as they are)."""

    def __init__(self, n_joints: int, n_via: int, hidden: int, phase_features: bool = False,
                 heads: int = 1, spread: float = 0.5, payload_input: bool = False):
        super().__init__()
        self.angles = 2 * n_joints - 1
        self.heads = int(heads)
        self.outputs = 3 * n_via * n_joints
        self.payload_input = bool(payload_input)
        inputs = (4 if phase_features else 2) * n_joints + int(self.payload_input)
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
    (:meth:`GeneralNetwork.spread_heads` with ``settings.head_spread``); a model without the
    payload input into a net with one gets the payload column's weights 0 (the net then plans
    every payload as the model plans the arm without one); raises ValueError when it is not a
    general model of net's size, heads (one or net's) and ``settings``' inputs (a payload
    model's payload range must be [0, ``settings.payload_upper``])."""
    rows = net.W1.shape[0] - int(net.payload_input and not model.payload_input)
    if (model.inputs != "general" or model.W1.shape != (rows, net.W1.shape[1])
            or (model.phase_arm is not None) != settings.phase_features
            or model.heads not in (1, net.heads)):
        raise ValueError(f"{name}: not a general model of this size, heads and these inputs "
                         f"(its weights {model.W1.shape}, {model.heads} head(s), inputs "
                         f"{model.inputs}; the network: {tuple(net.W1.shape)}, {net.heads})")
    if model.payload_input and model.payload_range != (0.0, settings.payload_upper):
        lo, hi = model.payload_range
        raise ValueError(f"{name}: a payload model of the range [{lo:g}, {hi:g}] kg, the "
                         f"training's is [0, {settings.payload_upper:g}] kg (its payload input "
                         "is normalised over the range)")
    with torch.no_grad():
        net.W1.zero_()
        net.W1[:rows] = torch.as_tensor(model.W1)
        net.b1.copy_(torch.as_tensor(model.b1))
        net.W2[:, :model.W2.shape[1]] = torch.as_tensor(model.W2)
    if model.heads != net.heads:
        net.spread_heads(settings.head_spread)


def input_normalisation(arm: ArmParameters, settings: AmortizedSettings) -> MinMax:
    """The fixed map of the general input to [-1, 1] (from the domain, not from data): start
    angles of joints 2..n by +-max|limit|, displacements by +-(upper - lower), T by its range
    (odd in the angles, as the mirror symmetry needs), the payload (``payload_upper`` > 0) by
    [0, payload_upper] kg."""
    reach = np.maximum(np.abs(arm.lower), np.abs(arm.upper))[1:]
    span = arm.upper - arm.lower
    lo = np.concatenate([-reach, -span, [settings.duration_lower]])
    hi = np.concatenate([reach, span, [settings.duration_upper]])
    if settings.phase_features:  # sin and cos of the phases: already in [-1, 1]
        lo = np.concatenate([lo, -np.ones(2 * arm.n)])
        hi = np.concatenate([hi, np.ones(2 * arm.n)])
    if settings.payload_upper > 0.0:
        lo = np.concatenate([lo, [0.0]])
        hi = np.concatenate([hi, [settings.payload_upper]])
    return MinMax(lo, hi)


def modal_phase(tarm: dm.TorchArm, start: torch.Tensor, goal: torch.Tensor,
                duration: torch.Tensor) -> torch.Tensor:
    """:func:`flexarm_planner.planning.qc.modal_phase` in torch: start, goal (B, n) rad,
    duration (B,) s -> (B, n) rad; ``tarm`` may be batched (the arm of each request)."""
    w = [torch.sqrt(tarm.k / dm.rigid(tarm, th, torch.zeros_like(th), torch.zeros_like(th),
                                      full_mass=False)[0])
         for th in (start, 0.5 * (start + goal), goal)]
    return duration[:, None] * (w[0] + 4.0 * w[1] + w[2]) / 6.0


def _qc_peak_ratio(tarm: dm.TorchArm, start: np.ndarray, goal: np.ndarray,
                   duration: np.ndarray, steps: int, n_via: int) -> np.ndarray:
    """Largest motor-limit ratio of each request's quintic on the objective grid, (B,) (``tarm``
    may be batched: the arm carrying each request's payload)."""
    with torch.no_grad():
        knots = _rest_knots(torch.as_tensor(start), torch.as_tensor(goal), None)
        dur = torch.as_tensor(duration)
        coeffs = dm.quintic_coefficients(dur, knots)
        motion = dm.sample_motion(coeffs, dur, steps)
        peaks = dm.motion_peaks(tarm, motion)
        return torch.amax(peaks / tarm.motion_limits, dim=(1, 2)).numpy()


#: The families a share ``family_fraction`` of each batch is drawn from, in equal shares.
TRAINING_FAMILIES = tuple(f for f in RequestFamily if f is not RequestFamily.UNIFORM)


def _family_draws(arm: ArmParameters, rng: np.random.Generator, m: int,
                  settings: AmortizedSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``m`` requests, each of a family drawn uniformly from :data:`TRAINING_FAMILIES`, their
    durations mapped from the general domain's range onto the settings' (identity for the
    default [0.5, 2.5] s): starts, goals (m, n), durations (m,)."""
    families = rng.integers(len(TRAINING_FAMILIES), size=m)
    draws = [draw_request(arm, TRAINING_FAMILIES[f], rng) for f in families]
    (lo, hi), (a, b) = GENERAL_DURATIONS, (settings.duration_lower, settings.duration_upper)
    dur = np.array([d for _, _, d in draws])
    if (a, b) != (lo, hi):
        dur = a + (dur - lo) * (b - a) / (hi - lo)
    return (np.array([s for s, _, _ in draws]).reshape(m, arm.n),
            np.array([g for _, g, _ in draws]).reshape(m, arm.n), dur)


def sample_requests(arm: ArmParameters, rng: np.random.Generator, size: int,
                    settings: AmortizedSettings, tarm: dm.TorchArm | None = None) -> RequestBatch:
    """``size`` random requests of the domain: start and goal uniform in the joint limits,
    duration uniform in [duration_lower, duration_upper] s; a share ``paper_slice_fraction``
    from rest at 0 in 1 s instead, and a share ``family_fraction`` from the other request
    families (:func:`_family_draws`; both shares of the whole batch); with ``payload_upper``
    > 0 a tip payload per request uniform in [0, payload_upper] kg (drawn last, so that the
    other draws are those of payload_upper 0, whose batches have no payload: None); requests
    whose quintic breaks the motor limits (of the arm carrying the request's payload) are drawn
    again (the planner refuses them).  With ``family_fraction`` 0 the draws are those of the
    models trained before the families (the same stream).  ``tarm``: ``arm`` in torch (None:
    made here)."""
    tarm = tarm or dm.TorchArm.from_arm(arm)
    n = arm.n
    starts, goals, durs, loads = [], [], [], []
    have = 0
    while have < size:
        m = 2 * (size - have) + 8
        start = rng.uniform(arm.lower, arm.upper, size=(m, n))
        goal = rng.uniform(arm.lower, arm.upper, size=(m, n))
        dur = rng.uniform(settings.duration_lower, settings.duration_upper, size=m)
        paper = rng.random(m) < settings.paper_slice_fraction
        start[paper] = 0.0
        dur[paper] = 1.0
        if settings.family_fraction > 0.0:  # of the whole batch: from the rows not the paper's
            share = settings.family_fraction / (1.0 - settings.paper_slice_fraction)
            family = ~paper & (rng.random(m) < share)
            start[family], goal[family], dur[family] = _family_draws(arm, rng,
                                                                     int(family.sum()), settings)
        carrying = tarm
        if settings.payload_upper > 0.0:
            payload = rng.uniform(0.0, settings.payload_upper, size=m)
            carrying = tarm.with_payloads(payload)
            loads.append(payload)
        ok = (_qc_peak_ratio(carrying, start, goal, dur, settings.objective_steps, settings.n_via)
              <= 1.0)
        starts.append(start[ok])
        goals.append(goal[ok])
        durs.append(dur[ok])
        if loads:
            loads[-1] = loads[-1][ok]
        have += int(ok.sum())
    return RequestBatch(np.concatenate(starts)[:size], np.concatenate(goals)[:size],
                        np.concatenate(durs)[:size],
                        np.concatenate(loads)[:size] if loads else None)


def _rest_knots(start: torch.Tensor, goal: torch.Tensor, via: torch.Tensor | None) -> torch.Tensor:
    """Knots (B, N+2, n, 3) from rest at ``start`` (B, n) through ``via`` (B, N, n, 3) (None:
    no via-points) to rest at ``goal``."""
    z = torch.zeros_like(start)
    s = torch.stack([start, z, z], dim=-1)[:, None]
    g = torch.stack([goal, z, z], dim=-1)[:, None]
    return torch.cat([s, g] if via is None else [s, via, g], dim=1)


def network_via_points(net: GeneralNetwork, norm: MinMax, batch: RequestBatch, n_via: int,
                       tarm: dm.TorchArm | None = None,
                       limits: tuple[torch.Tensor, torch.Tensor] | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor]:
    """The network's via-points OU = X0 + AD of every head (B, heads, N, n, 3) and X0 (B, N,
    n, 3) (eq. 51-52), for the rest-to-rest requests ``batch`` (what
    :meth:`BpnnModel.head_via_points` computes in numpy); ``tarm``: the arm of the modal-phase
    inputs (None: the network has none); ``limits``: the joint limits (lower, upper) (n,) the
    positions are kept inside by the box map, as the planner keeps them
    (:func:`~flexarm_planner.planning.candidates.boxed_via`; None: X0 + AD as it is).  A
    network with the payload input reads the batch's payloads (None: 0 kg), kg, as its last
    input, and its modal phases are those of ``tarm`` carrying them; a network without it
    reads no payload."""
    start = torch.as_tensor(batch.start)
    goal = torch.as_tensor(batch.goal)
    T = torch.as_tensor(batch.duration)
    delta = goal - start
    raw = [start[:, 1:], delta, T[:, None]]  # general_input
    payload = None
    if net.payload_input:
        payload = (torch.zeros_like(T) if batch.payload is None
                   else torch.as_tensor(batch.payload, dtype=T.dtype))
    if tarm is not None:
        phi = modal_phase(tarm if payload is None else tarm.with_payloads(payload),
                          start, goal, T)
        raw += [torch.sin(phi), torch.cos(phi)]
    if payload is not None:
        raw.append(payload[:, None])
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
    via = x0[:, None] + ad
    if limits is not None:  # the planner's box map (candidates.boxed_via), differentiable
        lower, upper = limits
        p0 = x0[:, None, :, :, 0]
        via = torch.cat([(p0 + box_correction(ad[..., 0], upper - p0, p0 - lower, BOX_MARGIN,
                                              xp=torch))[..., None], via[..., 1:]], dim=-1)
    return via, x0


def _arms_of(tarm: dm.TorchArm, batch: RequestBatch, heads: int
             ) -> tuple[dm.TorchArm, dm.TorchArm, dm.TorchArm]:
    """The arms of plan_cost's rows: of the heads' plans (heads B rows, head after head), of the
    quintics (B) and of both (the plans, then the quintics): ``tarm`` itself for a batch
    without payloads, else ``tarm`` carrying each request's (batched arms)."""
    if batch.payload is None:
        return tarm, tarm, tarm
    p = torch.as_tensor(batch.payload, dtype=tarm.m.dtype)
    plans = p.repeat(heads)
    return (tarm.with_payloads(plans), tarm.with_payloads(p),
            tarm.with_payloads(torch.cat([plans, p])))


def plan_cost(net: GeneralNetwork, arm: ArmParameters, tarm: dm.TorchArm, norm: MinMax,
              batch: RequestBatch, settings: AmortizedSettings,
              epsilon: float | None = None) -> tuple[torch.Tensor, dict[str, np.ndarray]]:
    """C (:mod:`flexarm_planner.trainer.amortized`'s docstring) of the network's plans for ``batch``, (B,): with several
    heads (1 - eps) C of the request's best head + eps times the others' mean (``epsilon``, None:
    ``settings.head_epsilon``; 0: the best head's C, what the planner's choice sees), and the
    parts of the best head's (numpy, (B,)): ``ratio`` J / J_qc (paper model), ``linear_ratio``
    J_lin / J_lin,qc (with ``coupled_weight`` > 0), ``limit`` the largest motor-limit ratio,
    ``position`` the joint-limit excess of joints 2..n, rad, and ``head`` its index.  ``tarm``
    is the nominal arm; a batch with payloads is costed on the arm carrying each request's
    (the plans, the quintics and the motor limits)."""
    N = settings.n_via
    start = torch.as_tensor(batch.start)
    goal = torch.as_tensor(batch.goal)
    T = torch.as_tensor(batch.duration)
    via, x0 = network_via_points(net, norm, batch, N, tarm if settings.phase_features else None,
                                 (tarm.lower, tarm.upper))
    B, H = via.shape[:2]
    arms = _arms_of(tarm, batch, H)  # of the plans, of the quintics, of both
    # the heads' plans head after head (row h B + b), then the quintics
    starts, goals, Ts = start.repeat(H, 1), goal.repeat(H, 1), T.repeat(H)
    plans = via.transpose(0, 1).reshape((H * B,) + x0.shape[1:])
    knots = torch.cat([_rest_knots(starts, goals, plans), _rest_knots(start, goal, x0)])
    dur2 = torch.cat([Ts, T])
    coeffs = dm.quintic_coefficients(dur2 / (N + 1), knots)
    motion = dm.sample_motion(coeffs, dur2, settings.objective_steps)
    J = dm.paper_objective(arms[2], motion)
    J_plan, J_qc = J[:H * B], J[H * B:].detach().repeat(H)
    ratio = J_plan / torch.clamp(J_qc, min=1e-12)
    fit = ratio
    linear_ratio = None
    if settings.coupled_weight > 0.0:
        K = N + 1  # one step count for the batch: that of its longest motion
        steps = K * linear_per_segment(float(T.max()), K, settings.linear_step)
        with torch.no_grad():  # QC's is a constant of the request
            Jl_qc = torch.clamp(dm.linearized_objective(
                arms[1], dm.sample_motion(coeffs[H * B:], T, steps)), min=1e-12).repeat(H)
        Jl = dm.linearized_objective(arms[0], dm.sample_motion(coeffs[:H * B], Ts, steps))
        linear_ratio = Jl / Jl_qc
        c = settings.coupled_weight  # physics.cost.blended_cost's weighting, per request
        fit = (1.0 - c) * ratio + c * linear_ratio
    plan = dm.Motion(*(a[:H * B] for a in (motion.theta, motion.omega, motion.alpha)),
                     motion.h[:H * B], motion.duration[:H * B])
    peaks = dm.motion_peaks(arms[0], plan) / tarm.motion_limits  # (H B, 3, n)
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
