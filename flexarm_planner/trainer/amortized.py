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
The via-points' positions go through the planner's box map
(:func:`~flexarm_planner.physics.box.box_correction`), so they stay inside the joint limits by
construction, in training as online.  Joint 1's absolute angle is not an input (the models do
not depend on it), so only joints 2..n pay the position penalty for the trajectory between
the knots; joint 1's is the planner's exact joint-limit check's.

A share of every batch (``family_fraction``) is drawn from the request families
(:mod:`flexarm_planner.planning.families`: goals at and near the limits, short, single-joint,
short and long moves), so that the network sees the requests it is judged on.

A share of every batch (``paper_slice_fraction``) comes from the paper's slice (from rest at
0, 1 s), the requests the paper evaluates on.

With ``payload_upper`` P > 0 every request carries a tip payload drawn uniformly in [0, P] kg:
its cost is that of the arm carrying it, the network reads it as one more input, and the model
declares the payload range [0, P], so that the planner answers payload requests inside it on
the network path (outside it: the seeded short PSO).  A model without the payload input (P 0,
e.g. the shipped one) can start such a training (``init``): the payload's weights start at 0.

Reproducible: one seeded ``numpy.random.Generator`` draws every batch, torch is seeded, and
the checkpoint (written atomically every ``checkpoint_every`` steps and at a time limit)
holds the weights, the optimiser, the generator's state and the history, so a killed run
resumes where its checkpoint left it and ends with the same model as an uninterrupted run on
the same number of threads.

This module holds the training loop, its checkpoints, the export and the outputs; the settings,
the domain and the validation stream are :mod:`.amortized_settings`', the network and its
cost :mod:`.general_network`'s (both re-exported here).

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
from flexarm_planner.planning.qc import motion_scale, request_features, x0_via_points
from flexarm_planner.provenance import file_sha256
from flexarm_planner.serialization import jsonable
from flexarm_planner.trainer.amortized_settings import (VALIDATION_STREAM, AmortizedSettings,
                                                        RequestBatch, general_domain,
                                                        validation_stream)
from flexarm_planner.trainer.general_network import (GeneralNetwork, input_normalisation,
                                                     load_weights, modal_phase,
                                                     network_via_points, plan_cost,
                                                     sample_requests)

__all__ = ["AmortizedSettings", "general_domain", "sample_requests", "GeneralNetwork",
           "RequestBatch", "plan_cost", "train_general", "CHECKPOINT_VERSION",
           "write_general_outputs", "input_normalisation", "network_via_points", "load_weights",
           "modal_phase", "VALIDATION_STREAM", "validation_stream"]

CHECKPOINT_VERSION = 2  # 2: the validation requests from validation_stream (was [seed, 1])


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
                         settings.heads, settings.head_spread, settings.payload_upper > 0.0)
    opt = torch.optim.Adam(net.parameters(), lr=settings.learning_rate)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=settings.steps,
                                                       eta_min=settings.learning_rate * 0.01)
    rng = np.random.default_rng(settings.seed)
    val_rng = validation_stream(settings.seed)  # its own stream: fixed requests
    validation = sample_requests(arm, val_rng, settings.validation_size, settings, tarm)
    identity = {"settings": _settings_identity(settings), "arm": arm.fingerprint(),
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


def _settings_identity(settings: AmortizedSettings) -> dict[str, Any]:
    """The settings as a checkpoint's identity holds them: ``payload_upper`` only when it is
    not 0, so that the checkpoints made before the option resume."""
    out = dataclasses.asdict(settings)
    if out["payload_upper"] == 0.0:
        del out["payload_upper"]
    return out


def _export(arm: ArmParameters, settings: AmortizedSettings, norm: MinMax,
            state: dict[str, torch.Tensor], exemplars: dict[str, np.ndarray] | None,
            info: dict[str, Any], command: str) -> BpnnModel:
    """The trained weights as a :class:`BpnnModel` (``general``, mirror-symmetric; with
    ``payload_upper`` > 0 its payload input and range, the exemplars at payload 0)."""
    n, N = arm.n, settings.n_via
    payload = 0.0 if settings.payload_upper > 0.0 else None  # the exemplars' (PSO database's)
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
            general_input(request_features(a, b, T), arm if settings.phase_features else None,
                          payload) for a, b, T in rests]))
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
        phase_arm=arm if settings.phase_features else None, heads=settings.heads,
        payload_input=payload is not None)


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
