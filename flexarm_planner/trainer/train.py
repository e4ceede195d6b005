"""Training of the paper's BPNN on a PSO database (eq. 56-67) and its fine-tuning on the
objective; the database helpers the fit uses (mirror images, the split by mirror group).

Moved out of :mod:`flexarm_planner.planning.bpnn` (which keeps the model file and the online
inference): training belongs to the offline pipeline.  Imports torch inside the training
functions (heavy to import).  No ROS imports.
"""
from __future__ import annotations

import dataclasses
import hashlib
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import (FINETUNE_LIMIT_POWER, FINETUNE_LIMIT_WEIGHT,
                                          blended_cost)
from flexarm_planner.physics.coupled import coupled_objective_batch
from flexarm_planner.physics.trajectory import limit_violation
from flexarm_planner.physics.vibration import objective_batch
from flexarm_planner.planning.bpnn import BpnnModel, MinMax, exemplar_key_index, network_input
from flexarm_planner.planning.qc import motion_scale, via_point_coefficients

__all__ = ["train_bpnn", "finetune_bpnn", "mirror_augment", "mirror_groups", "validation_split",
           "domain_from_samples", "dataset_hash"]


def dataset_hash(inputs: np.ndarray, targets: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(inputs, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(targets, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def domain_from_samples(starts: np.ndarray, goals: np.ndarray, durations: np.ndarray) -> dict:
    """Training domain = the bounding box of the training requests."""
    return {"start_lower": starts.min(axis=0), "start_upper": starts.max(axis=0),
            "goal_lower": goals.min(axis=0), "goal_upper": goals.max(axis=0),
            "duration_lower": float(np.min(durations)), "duration_upper": float(np.max(durations))}


def _request_key(start: np.ndarray, goal: np.ndarray, duration: float) -> bytes:
    # + 0.0 folds -0.0 into 0.0, so a mirrored zero matches
    return (np.round(np.concatenate([np.ravel(start), np.ravel(goal), [duration]]), 9)
            + 0.0).tobytes()


def mirror_groups(starts: np.ndarray, goals: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Group label (S,) int of each request: a request, its mirror image theta -> -theta and
    any repeat of either share one label (the one exact symmetry the fit uses,
    :func:`mirror_augment`; the symmetric 7^3 grid holds such pairs itself).

    Requests are compared rounded to 1e-9.  Labels are 0, 1, ... in order of first
    appearance."""
    starts, goals = np.asarray(starts, float), np.asarray(goals, float)
    durations = np.asarray(durations, float)
    label: dict[bytes, int] = {}
    out = np.empty(len(goals), dtype=np.int64)
    count = 0
    for i in range(len(goals)):
        k = _request_key(starts[i], goals[i], durations[i])
        km = _request_key(-starts[i], -goals[i], durations[i])
        g = label.get(k, label.get(km))
        if g is None:
            g, count = count, count + 1
        label[k] = label[km] = g
        out[i] = g
    return out


def validation_split(size: int, fraction: float, seed: int,
                     groups: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Seeded split of ``size`` samples: (validation indices, training indices), sorted.

    With ``groups`` ((size,) labels, e.g. :func:`mirror_groups`) whole groups are drawn: a
    seeded permutation of the groups, taken until the validation part holds at least
    ``round(fraction * size)`` samples, so that no validation sample has a member of its
    group (its mirror twin) in the training part.  Without, each sample is its own group."""
    n_val = int(round(fraction * size)) if size > 1 else 0
    if groups is None:
        order = np.random.default_rng(seed).permutation(size)
        return np.sort(order[:n_val]), np.sort(order[n_val:])
    groups = np.asarray(groups)
    if groups.shape != (size,):
        raise ValueError(f"groups has shape {groups.shape}, expected ({size},)")
    labels = np.unique(groups)
    order = np.random.default_rng(seed).permutation(labels.size)
    counts = np.array([np.count_nonzero(groups == g) for g in labels[order]])
    taken = int(np.searchsorted(np.cumsum(counts), n_val)) + 1 if n_val else 0
    if taken >= labels.size and labels.size > 1:
        taken = labels.size - 1  # leave at least one group to train on
    val = np.isin(groups, labels[order[:taken]])
    return np.nonzero(val)[0], np.nonzero(~val)[0]


def train_bpnn(arm: ArmParameters, starts: np.ndarray, goals: np.ndarray, durations: np.ndarray,
               via_points: np.ndarray, *, hidden: int = 256, epochs: int = 3000,
               batch_size: int = 64, learning_rate: float = 3e-3, weight_decay: float = 0.0,
               validation_fraction: float = 0.1, seed: int = 0, n_via: int = 3,
               domain: dict | None = None,
               progress: Callable[[int, float, float], None] | None = None,
               max_seconds: float | None = None,
               exemplars: bool = True,
               groups: np.ndarray | None = None) -> tuple[BpnnModel, dict[str, list[float]]]:
    """Train the BPNN on a PSO database (eq. 56-67).

    Args:
        starts, goals: (S, n, 3) request states; durations (S,); via_points (S, N, n, 3)
            best PSO via-points.
        domain: training domain to record (default: bounding box of the requests).
        progress: called as progress(epoch, train_loss, val_loss) each epoch.
        exemplars: also store the samples as the model's database exemplars (float32, about
            0.1 KiB each).
        groups: (S,) labels of samples that must fall on the same side of the validation
            split (:func:`validation_split`); default :func:`mirror_groups` of the requests,
            so that a mirror twin is never on the other side.
    Returns:
        (model, history) with history['train'], history['val'] MSE per epoch in
        normalised units.  The weights of the epoch with the lowest validation loss are kept.
    """
    import torch  # heavy to import: imported by training only, never by online inference

    t_start = time.perf_counter()
    starts = np.asarray(starts, float)
    goals = np.asarray(goals, float)
    durations = np.asarray(durations, float)
    S = starts.shape[0]
    inputs = np.stack([network_input(starts[i], goals[i], durations[i], n_via) for i in range(S)])
    x0 = inputs[:, 8 * arm.n:]
    scales = np.stack([motion_scale(starts[i], goals[i], durations[i], n_via).ravel()
                       for i in range(S)])
    targets = (np.asarray(via_points, float).reshape(S, -1) - x0) / scales
    in_norm, out_norm = MinMax.fit(inputs), MinMax.fit(targets)
    X = in_norm.forward(inputs)
    Y = out_norm.forward(targets)

    if groups is None:
        groups = mirror_groups(starts, goals, durations)
    val_idx, train_idx = validation_split(S, validation_fraction, seed, groups)
    n_val = val_idx.size

    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    dtype = torch.float64
    net = torch.nn.Sequential(torch.nn.Linear(X.shape[1], hidden), torch.nn.Tanh(),
                              torch.nn.Linear(hidden, Y.shape[1])).to(dtype)
    opt = torch.optim.Adam(net.parameters(), lr=learning_rate, weight_decay=weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=learning_rate * 0.01)
    Xt = torch.tensor(X[train_idx], dtype=dtype)
    Yt = torch.tensor(Y[train_idx], dtype=dtype)
    Xv = torch.tensor(X[val_idx], dtype=dtype)
    Yv = torch.tensor(Y[val_idx], dtype=dtype)
    loss_fn = torch.nn.MSELoss()
    history: dict[str, list[float]] = {"train": [], "val": []}
    best = (float("inf"), None)
    for epoch in range(epochs):
        net.train()
        perm = torch.randperm(Xt.shape[0], generator=gen)
        total = 0.0
        for b in range(0, Xt.shape[0], batch_size):
            idx = perm[b:b + batch_size]
            opt.zero_grad()
            loss = loss_fn(net(Xt[idx]), Yt[idx])
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.numel()
        sched.step()
        net.eval()
        with torch.no_grad():
            train_loss = float(loss_fn(net(Xt), Yt))
            val_loss = float(loss_fn(net(Xv), Yv)) if n_val else train_loss
        history["train"].append(train_loss)
        history["val"].append(val_loss)
        if val_loss < best[0]:
            best = (val_loss, [p.detach().clone() for p in net.parameters()])
        if progress is not None:
            progress(epoch + 1, train_loss, val_loss)
        if max_seconds is not None and time.perf_counter() - t_start > max_seconds:
            break
    W1, b1, W2, b2 = (p.numpy().astype(np.float64) for p in best[1])
    model = BpnnModel(
        W1=np.ascontiguousarray(W1.T), b1=b1, W2=np.ascontiguousarray(W2.T), b2=b2,
        input_norm=in_norm, output_norm=out_norm, arm_fingerprint=arm.fingerprint(),
        stiffness_formula=arm.stiffness_formula, n_joints=arm.n, n_via=n_via,
        domain=domain if domain is not None else domain_from_samples(starts, goals, durations),
        dataset={"size": int(S), "sha256": dataset_hash(inputs, targets)},
        # every sample (validation included) as an exemplar: the planner's memory of the database
        exemplar_keys=X[:, exemplar_key_index(in_norm, arm.n)] if exemplars else None,
        exemplar_outputs=Y if exemplars else None,
        training={"epochs_run": len(history["train"]), "best_val_loss": best[0],
                  "final_train_loss": history["train"][-1], "final_val_loss": history["val"][-1],
                  "validation_size": int(n_val), "validation_split": "by mirror group",
                  "hidden": hidden, "learning_rate": learning_rate,
                  "batch_size": batch_size, "seed": seed,
                  "wall_time": time.perf_counter() - t_start})
    return model, history


def finetune_bpnn(model: BpnnModel, arm: ArmParameters, starts: np.ndarray, goals: np.ndarray,
                  durations: np.ndarray, *, steps: int = 60, batch_size: int = 64,
                  learning_rate: float = 3e-4, paper_weight: float = 0.6,
                  coupled_dt: float = 4e-3, seed: int = 0,
                  validation: np.ndarray | None = None, workers: int = 1,
                  progress: Callable[[int, float], None] | None = None,
                  max_seconds: float | None = None) -> tuple[BpnnModel, list[float]]:
    """Fine-tune a trained network on the objective itself, not on the PSO targets.

    Beyond the paper.  The PSO optimum is flat along some via-point directions, so the
    MSE fit averages neighbours' optima; what matters online is the J of the network's
    own plan.  Each step takes a mini-batch of requests, computes the gradient of the
    PSO polish's blended cost  C = w J/J_qc (paper) + (1 - w) J/J_qc (coupled) + a linear
    joint-limit penalty (:func:`flexarm_planner.physics.cost.blended_cost`)  with respect to
    the network's via-points by forward differences (one batched call per model), and
    back-propagates g . OU(weights) through the network (Adam).  Returns the model with
    the weights of the checkpoint (every 10 steps) with the lowest mean C over the
    ``validation`` requests, and that C history (entry 0: before fine-tuning).  The
    normalisation is unchanged.

    Args:
        validation: indices of requests held out of the mini-batches and used to choose the
            checkpoint (None: all requests serve for both).
        workers: threads computing the per-request gradients (the compiled objectives
            release the GIL; timings in docs/training.md).
    """
    import torch  # heavy: imported by training only, never by online inference

    t_start = time.perf_counter()
    S = starts.shape[0]
    n, N = model.n_joints, model.n_via
    inputs = np.stack([network_input(starts[i], goals[i], durations[i], N) for i in range(S)])
    X0 = inputs[:, 8 * n:].reshape(S, N, n, 3)
    scales = np.stack([motion_scale(starts[i], goals[i], durations[i], N) for i in range(S)])
    span = model.output_norm.half_span
    Xin = torch.tensor(model.input_norm.forward(inputs))

    def cost(i: int, X: np.ndarray) -> np.ndarray:
        """C of via-point sets X (B, N, n, 3) for request i (entry 0 of X: X0)."""
        times, coeffs = via_point_coefficients(starts[i], goals[i], X, durations[i])
        Jp = objective_batch(arm, times, coeffs)
        Jc = coupled_objective_batch(arm, times, coeffs, coupled_dt)
        if Jp[0] <= 1e-9 or Jc[0] <= 1e-9:  # no motion, nothing to suppress
            return np.ones(X.shape[0])
        return blended_cost(paper_weight, Jp, Jp[0], Jc, Jc[0],
                            limit_violation(arm, coeffs, durations[i]), FINETUNE_LIMIT_WEIGHT,
                            FINETUNE_LIMIT_POWER)

    net = torch.nn.Sequential(torch.nn.Linear(model.W1.shape[0], model.W1.shape[1]),
                              torch.nn.Tanh(),
                              torch.nn.Linear(model.W1.shape[1], model.W2.shape[1])).double()
    with torch.no_grad():
        net[0].weight.copy_(torch.tensor(model.W1.T))
        net[0].bias.copy_(torch.tensor(model.b1))
        net[2].weight.copy_(torch.tensor(model.W2.T))
        net[2].bias.copy_(torch.tensor(model.b2))
    opt = torch.optim.Adam(net.parameters(), lr=learning_rate)
    rng = np.random.default_rng(seed)

    def via_of(out: np.ndarray, idx: np.ndarray) -> np.ndarray:
        ad = model.output_norm.inverse(out).reshape(len(idx), N, n, 3)
        return X0[idx] + ad * scales[idx]

    if validation is None:
        val_idx = train_idx = np.arange(S)
    else:
        val_idx = np.unique(np.asarray(validation, dtype=int))
        train_idx = np.setdiff1d(np.arange(S), val_idx)
        if train_idx.size == 0 or val_idx.size == 0:
            raise ValueError("fine-tuning needs requests both to train on and to validate on")
    pool = ThreadPoolExecutor(max(1, int(workers))) if workers > 1 else None

    def map_(f: Callable, items) -> list:
        return list(pool.map(f, items)) if pool is not None else [f(x) for x in items]

    def mean_cost() -> float:
        with torch.no_grad():
            out = net(Xin[val_idx]).numpy()
        via = via_of(out, val_idx)
        return float(np.mean(map_(lambda b: cost(val_idx[b], np.stack([X0[val_idx[b]], via[b]]))[1],
                                  range(len(val_idx)))))

    eps = 1e-7
    D = N * n * 3

    def gradient(i: int, v: np.ndarray) -> np.ndarray:
        """dC/dX at the network's via-points v (N, n, 3) of request i, forward differences."""
        h = eps * np.maximum(np.abs(scales[i]).ravel(), 1e-9)
        P = np.concatenate([X0[i][None], v[None], (v.ravel() + np.diag(h)).reshape(D, N, n, 3)])
        c = cost(i, P)
        return (c[2:] - c[1]) / h

    try:
        history = [mean_cost()]
        best = (history[0], [p.detach().clone() for p in net.parameters()])
        for step in range(steps):
            idx = rng.choice(train_idx, size=min(batch_size, train_idx.size), replace=False)
            out = net(Xin[idx])
            via = via_of(out.detach().numpy(), idx)
            grads = np.stack(map_(lambda b: gradient(idx[b], via[b]), range(len(idx))))
            # dC/d(out) = dC/dX * dX/d(out); dX/d(out) = span * scale (min-max inverse, motion scale)
            g_out = grads * (span[None, :] * scales[idx].reshape(len(idx), -1))
            opt.zero_grad()
            (out * torch.tensor(g_out)).sum().div(len(idx)).backward()
            opt.step()
            if (step + 1) % 10 == 0 or step + 1 == steps:
                c_all = mean_cost()
                history.append(c_all)
                if c_all < best[0]:
                    best = (c_all, [p.detach().clone() for p in net.parameters()])
                if progress is not None:
                    progress(step + 1, c_all)
            if max_seconds is not None and time.perf_counter() - t_start > max_seconds:
                break
    finally:
        if pool is not None:
            pool.shutdown()
    W1, b1, W2, b2 = (p.numpy().astype(np.float64) for p in best[1])
    tuned = dataclasses.replace(model, W1=np.ascontiguousarray(W1.T), b1=b1,
                                W2=np.ascontiguousarray(W2.T), b2=b2,
                                training=dict(model.training, finetune_steps=steps,
                                              finetune_cost_before=history[0],
                                              finetune_cost_after=best[0],
                                              finetune_seconds=time.perf_counter() - t_start))
    return tuned, history


def mirror_augment(arm: ArmParameters, starts: np.ndarray, goals: np.ndarray,
                   durations: np.ndarray, via_points: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The database plus the mirror image theta -> -theta of each sample (beyond the paper).

    A planar arm without gravity is symmetric under reflection: M(-theta) = M(theta) and
    tau(-theta, -omega, -alpha) = -tau, so the mirror image of a plan has the same J under
    both the paper's and the coupled model, and the mirror of an optimal plan is optimal for
    the mirrored request (test_bpnn_mirror_symmetry).  Mirrors that leave the joint limits,
    or repeat a request already present (the symmetric 7^3 grid), are left out.

    Shapes as :func:`train_bpnn`; returns the augmented (starts, goals, durations, via_points).
    """
    starts, goals, durations, via_points = (np.asarray(a, float) for a in
                                            (starts, goals, durations, via_points))
    ms, mg, mv = -starts, -goals, -via_points
    inside = np.ones(len(goals), dtype=bool)
    for pos in (ms[..., 0], mg[..., 0], mv[..., 0]):
        axes = tuple(range(1, pos.ndim))
        inside &= np.all((pos >= arm.lower) & (pos <= arm.upper), axis=axes)

    seen = {_request_key(s, g, d) for s, g, d in zip(starts, goals, durations)}
    new = []
    for i in np.nonzero(inside)[0]:
        k = _request_key(ms[i], mg[i], durations[i])
        if k not in seen:
            seen.add(k)
            new.append(i)
    new = np.asarray(new, dtype=int)
    return (np.concatenate([starts, ms[new]]), np.concatenate([goals, mg[new]]),
            np.concatenate([durations, durations[new]]), np.concatenate([via_points, mv[new]]))
