"""Fit the BPNN on a PSO database and write the model, its loss curve and a training report.

Uses :func:`flexarm_planner.trainer.train.train_bpnn` (validation split, seeded; the weights of
the epoch with the lowest validation loss are kept).  Next to the model
``X.npz`` it writes ``X_loss.csv`` (epoch, train_loss, val_loss in normalised units)
and ``X_loss.png``; the model file's ``training`` entry records the command line, the
database and its statistics.  No ROS imports.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import os
import platform
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from flexarm_planner.physics.arm import ArmParameters
from flexarm_planner.physics.cost import suppression
from flexarm_planner.provenance import file_sha256, git_commit
from flexarm_planner.trainer.database import DatabaseError, DatabaseMismatchError, load_database
from flexarm_planner.trainer.settings import FitSettings
from flexarm_planner.trainer.train import (finetune_bpnn, mirror_augment, mirror_groups,
                                           train_bpnn, validation_split)

__all__ = ["FitSettings", "FitSummary", "fit_database", "loss_paths", "write_report"]


@dataclasses.dataclass
class FitSummary:
    model_path: str
    samples: int
    epochs_run: int
    final_train_loss: float
    final_val_loss: float
    best_val_loss: float
    best_epoch: int
    wall_time: float
    csv_path: str
    png_path: str | None
    mean_suppression: float

    def lines(self) -> list[str]:
        return [f"model {self.model_path}: {self.samples} samples, {self.epochs_run} epochs in "
                f"{self.wall_time:.1f} s",
                f"final loss (normalised MSE): train {self.final_train_loss:.3e}, validation "
                f"{self.final_val_loss:.3e}; best validation {self.best_val_loss:.3e} at epoch "
                f"{self.best_epoch} (the weights kept)",
                f"loss curve: {self.csv_path}" + (f", {self.png_path}" if self.png_path else "")]


def defined_suppression(j: np.ndarray, j_qc: np.ndarray) -> np.ndarray:
    """The defined (finite) values of :func:`flexarm_planner.physics.cost.suppression` per
    sample: samples without motion (J_qc = 0, goal = start) are left out."""
    s = suppression(j, j_qc)
    return s[np.isfinite(s)]


def loss_paths(model_path: str | Path) -> tuple[Path, Path]:
    """(CSV, PNG) paths of the loss curve next to ``model_path``."""
    p = Path(model_path)
    stem = p.name[:-4] if p.name.endswith(".npz") else p.name
    return p.with_name(stem + "_loss.csv"), p.with_name(stem + "_loss.png")


def _write_csv(path: Path, history: dict[str, list[float]]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as fh:
        fh.write("epoch,train_loss,val_loss\n")
        for i, (a, b) in enumerate(zip(history["train"], history["val"])):
            fh.write(f"{i + 1},{a:.9e},{b:.9e}\n")
    tmp.replace(path)


def _write_png(path: Path, history: dict[str, list[float]], title: str) -> bool:
    try:
        import matplotlib  # heavy, optional: the loss plot is a convenience

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:  # noqa: BLE001 - the plot is a convenience
        return False
    epochs = np.arange(1, len(history["train"]) + 1)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    ax.semilogy(epochs, history["train"], label="train")
    ax.semilogy(epochs, history["val"], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("MSE (normalised)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return True


def fit_database(db_path: str | Path, model_path: str | Path, *, arm=None,
                 settings: FitSettings | None = None, command: str | None = None,
                 report: str | Path | None = None, extra_dbs: Sequence[str | Path] = (),
                 log: Callable[[str], None] | None = None, **changes) -> FitSummary:
    """Train the BPNN on the database at ``db_path`` and write ``model_path``.

    Args:
        arm: ArmParameters to check against the database's arm (default: the database's).
        settings: the fit's settings (:class:`FitSettings`; default: its defaults).
        report: also write a markdown training report there.
        extra_dbs: more databases whose samples are added to the fit (same arm and the same
            PSO settings as ``db_path`` are required), e.g. a second plan of random goals.
        **changes: settings to change from ``settings`` by name (``epochs=2``).
    Raises:
        DatabaseError: missing/corrupt database, too few samples, or another arm.
    """
    cfg = dataclasses.replace(settings or FitSettings(), **changes)
    # by name, not by field order: a field added to FitSettings cannot shift the others
    hidden, epochs, batch_size = cfg.hidden, cfg.epochs, cfg.batch_size
    learning_rate, weight_decay, seed = cfg.learning_rate, cfg.weight_decay, cfg.seed
    validation_fraction, max_seconds = cfg.validation_fraction, cfg.max_seconds
    log_every, threads, mirror, exemplars = cfg.log_every, cfg.threads, cfg.mirror, cfg.exemplars
    finetune_steps, finetune_batch = cfg.finetune_steps, cfg.finetune_batch
    finetune_learning_rate = cfg.finetune_learning_rate
    finetune_workers = cfg.finetune_workers or (os.cpu_count() or 1)
    log = log or (lambda s: print(s, flush=True))
    commit = git_commit()  # the code as the fit starts
    data = load_database(db_path)
    meta = data["meta"]
    db_arm = ArmParameters.from_dict(meta["arm"])
    if arm is not None and arm.fingerprint() != db_arm.fingerprint():
        raise DatabaseMismatchError(
            f"{db_path} was built for arm {db_arm.fingerprint()}, the given arm is "
            f"{arm.fingerprint()}: refusing to train a model for one arm on another's data")
    arm = arm or db_arm
    S = int(data["index"].size)
    if S < 2:
        raise DatabaseError(f"{db_path} holds {S} sample(s); the fit needs at least 2")
    supp = defined_suppression(data["j_pso"], data["j_qc"])
    planned = int(meta.get("samples_planned", S))
    if S < planned:
        log(f"note: {db_path} holds {S} of its {planned} planned samples (the database run is "
            f"unfinished); fitting on those")
    t0 = time.perf_counter()
    last = [t0]

    def progress(epoch: int, train: float, val: float) -> None:
        if log_every and (epoch % log_every == 0 or epoch == 1):
            now = time.perf_counter()
            log(f"epoch {epoch:5d}/{epochs}  train {train:.3e}  val {val:.3e}  "
                f"({now - t0:.1f} s)")
            last[0] = now

    import torch  # heavy to import: loaded by the fit only, never by planning

    saved_threads = torch.get_num_threads()
    if threads is not None:
        torch.set_num_threads(max(1, int(threads)))
    try:
        starts, goals, durations, via = (data["starts"], data["goals"], data["durations"],
                                         data["via_points"])
        for extra in extra_dbs:
            more = load_database(extra)
            if more["meta"]["arm_fingerprint"] != meta["arm_fingerprint"]:
                raise DatabaseMismatchError(f"{extra} was built for another arm than {db_path}")
            if more["meta"]["pso_hash"] != meta["pso_hash"]:
                raise DatabaseMismatchError(f"{extra} was built with other PSO settings than "
                                            f"{db_path}: refusing to mix them in one fit")
            starts, goals, durations, via = (
                np.concatenate([starts, more["starts"]]), np.concatenate([goals, more["goals"]]),
                np.concatenate([durations, more["durations"]]),
                np.concatenate([via, more["via_points"]]))
            log(f"added {more['index'].size} samples of {extra}")
        n_db = len(goals)
        if mirror:
            starts, goals, durations, via = mirror_augment(arm, starts, goals, durations, via)
            log(f"mirror images: {len(goals) - n_db} samples added to the {n_db} of the "
                f"database(s) ({len(goals)} in all)")
        # a request and its mirror image (added above, or a twin of the symmetric grid) fall
        # on the same side of the validation split, so the validation requests are held out
        groups = mirror_groups(starts, goals, durations)
        model, history = train_bpnn(
            arm, starts, goals, durations, via,
            hidden=hidden, epochs=epochs, batch_size=batch_size, learning_rate=learning_rate,
            weight_decay=weight_decay, validation_fraction=validation_fraction, seed=seed,
            n_via=int(meta["n_via"]), progress=progress, max_seconds=max_seconds,
            exemplars=exemplars, groups=groups)
        if finetune_steps > 0:
            t_ft = time.perf_counter()
            # the MSE fit's validation split (train_bpnn draws it the same way); none held
            # out (a tiny database): the training requests choose the checkpoint, as there
            val_idx = validation_split(len(goals), validation_fraction, seed, groups)[0]
            pso = meta["pso"]

            def ft_progress(step: int, c: float) -> None:
                log(f"fine-tune step {step:4d}/{finetune_steps}  mean normalised cost of the "
                    f"network's plans {c:.4f}  ({time.perf_counter() - t0:.1f} s)")

            model, ft_hist = finetune_bpnn(
                model, arm, starts, goals, durations,
                steps=finetune_steps, batch_size=finetune_batch,
                learning_rate=finetune_learning_rate,
                paper_weight=float(pso.get("paper_weight", 0.6)),
                coupled_dt=float(pso.get("coupled_dt", 4e-3)), seed=seed,
                validation=val_idx if val_idx.size else None,
                workers=finetune_workers, progress=ft_progress)
            history["finetune_cost"] = ft_hist
            log(f"fine-tune: mean normalised cost {ft_hist[0]:.4f} -> {min(ft_hist):.4f} in "
                f"{time.perf_counter() - t_ft:.1f} s")
    finally:
        torch.set_num_threads(saved_threads)
    wall = time.perf_counter() - t0
    best_epoch = int(np.argmin(history["val"])) + 1
    model_path = Path(model_path)
    model_path.parent.mkdir(parents=True, exist_ok=True)
    csv_path, png_path = loss_paths(model_path)
    summary = data["summary"]
    model.training.update({
        "command": command, "git_commit": commit,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "fit_wall_time": wall, "epochs": epochs, "best_epoch": best_epoch,
        "mirror_samples": int(len(goals) - n_db),
        "extra_databases": [str(p) for p in extra_dbs], "extra_samples": int(n_db - S),
        "weight_decay": weight_decay, "validation_fraction": validation_fraction,
        "max_seconds": max_seconds, "torch_threads": threads, "exemplars": model.n_exemplars,
        "loss_csv": csv_path.name,
        "loss_png": png_path.name,
        "database": {"path": str(db_path), "samples": S, "samples_planned": planned,
                     "plan": meta["plan"], "pso": meta["pso"], "pso_hash": meta["pso_hash"],
                     "created": meta.get("created"),
                     "mean_pso_suppression": float(np.mean(supp)),
                     "median_pso_suppression": float(np.median(supp)),
                     "min_pso_suppression": float(np.min(supp)),
                     "search_time_total": summary["search_time"],
                     "search_cpu_time_total": summary["search_cpu_time"],
                     "run_wall_time": summary["run_wall_time"],
                     "commands": [r["command"] for r in data["runs"] if r["command"]]},
    })
    model.save(model_path)
    _write_csv(csv_path, history)
    wrote_png = _write_png(png_path, history, f"{model_path.name}: {S} samples, hidden {hidden}")
    fs = FitSummary(model_path=str(model_path), samples=S, epochs_run=len(history["train"]),
                    final_train_loss=history["train"][-1], final_val_loss=history["val"][-1],
                    best_val_loss=float(np.min(history["val"])), best_epoch=best_epoch,
                    wall_time=wall, csv_path=str(csv_path),
                    png_path=str(png_path) if wrote_png else None,
                    mean_suppression=float(np.mean(supp)))
    if report is not None:
        write_report(report, fs, data, model.training)
    return fs


def write_report(path: str | Path, fs: FitSummary, data: dict[str, Any],
                 training: dict[str, Any]) -> None:
    """A small markdown training report (how the model was made, what it cost, its losses)."""
    meta = data["meta"]
    db = training["database"]
    supp = defined_suppression(data["j_pso"], data["j_qc"])
    supp_c = defined_suppression(data["j_coupled"], data["j_coupled_qc"])
    runs = data["runs"]
    lines = [
        f"# Training report: `{Path(fs.model_path).name}`", "",
        f"Created {training['created']} on {platform.node() or 'unknown host'} "
        f"({os.cpu_count()} cores, Python {platform.python_version()}, {platform.machine()}).", "",
        "## Commands", "",
        "Database:", "",
        *([f"    {c}" for c in db["commands"]] or ["    (not recorded)"]), "",
        "Fit:", "", f"    {training.get('command') or '(not recorded)'}", "",
        f"Code: git commit `{training.get('git_commit', 'unknown')}`.", "",
        "## PSO database", "",
        f"- file: `{db['path']}`, {fs.samples} of {db['samples_planned']} planned samples",
        f"- plan: {json.dumps(meta['plan'], sort_keys=True)}",
        f"- PSO settings ({meta['pso_hash']}): {json.dumps(meta['pso'], sort_keys=True)}",
        f"- arm fingerprint `{meta['arm_fingerprint']}`, stiffness formula "
        f"`{meta['arm']['stiffness_formula']}`",
        f"- wall time of the database runs: {db['run_wall_time']:.1f} s "
        f"({len(runs)} run(s): " + ", ".join(f"{r['status']} {r['wall_time']:.0f} s on {r['backend']}"
                                              for r in runs) + ")",
        f"- sum of per-sample search times: {db['search_time_total']:.1f} s "
        f"(mean {np.mean(data['wall_time']):.2f} s wall, {np.mean(data['cpu_time']):.2f} s CPU "
        f"per search)",
        f"- PSO suppression over QC on the training set (paper model): mean "
        f"{100 * np.mean(supp):.1f} %, median {100 * np.median(supp):.1f} %, min "
        f"{100 * np.min(supp):.1f} %",
        *([f"- the same on the coupled model (where measured, {int(np.sum(np.isfinite(supp_c)))} "
           f"samples): mean {100 * np.nanmean(supp_c):.1f} %, median "
           f"{100 * np.nanmedian(supp_c):.1f} %, min {100 * np.nanmin(supp_c):.1f} %"]
          if np.any(np.isfinite(supp_c)) else []), "",
        "## Fit", "",
        f"- {fs.epochs_run} epochs in {fs.wall_time:.1f} s (hidden {training['hidden']}, batch "
        f"{training['batch_size']}, learning rate {training['learning_rate']}, seed "
        f"{training['seed']}, validation {training['validation_size']} samples drawn by mirror "
        f"pair: no validation request has its mirror image in the training split)",
        f"- final loss (normalised MSE): train {fs.final_train_loss:.3e}, validation "
        f"{fs.final_val_loss:.3e}",
        f"- best validation loss {fs.best_val_loss:.3e} at epoch {fs.best_epoch} (weights kept)",
        *([f"- also trained on {training['extra_samples']} samples of "
           + ", ".join(f"`{p}`" for p in training["extra_databases"])]
          if training.get("extra_samples") else []),
        *([f"- trained on the database(s) plus {training['mirror_samples']} mirror images "
           f"(theta -> -theta, exact by the arm's symmetry)"] if training.get("mirror_samples")
          else []),
        *([f"- fine-tuned on the objective of its own plans: {training['finetune_steps']} steps, "
           f"mean normalised cost (0.6 J/J_qc paper + 0.4 J/J_qc coupled) over the held-out "
           f"validation requests {training['finetune_cost_before']:.4f} -> "
           f"{training['finetune_cost_after']:.4f} in {training['finetune_seconds']:.1f} s"]
          if training.get("finetune_steps") else []),
        *([f"- database exemplars stored in the model: {training['exemplars']} (float32; the "
           f"planner also scores the corrections of the nearest ones)"]
          if training.get("exemplars") else []),
        f"- loss curve: `{Path(fs.csv_path).name}`"
        + (f", `{Path(fs.png_path).name}`" if fs.png_path else ""),
        f"- model file: `{Path(fs.model_path).name}`, "
        f"{Path(fs.model_path).stat().st_size / 1024:.0f} KiB, sha256 "
        f"`{file_sha256(fs.model_path)}`", "",
    ]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
