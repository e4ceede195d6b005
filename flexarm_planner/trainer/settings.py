"""The settings of the trainer's fit (``flexarm train fit``) in one frozen value, with its
defaults in one place: :func:`flexarm_planner.trainer.fit.fit_database` and the command line both
read them from here.  (The amortised trainer's are :class:`~flexarm_planner.trainer.amortized.
AmortizedSettings`.)  Imports nothing heavy: ``flexarm train --help`` reads the defaults.

No ROS imports.
"""
from __future__ import annotations

import dataclasses

__all__ = ["FitSettings"]


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """Every setting of :func:`fit_database` (``flexarm train fit``), with its defaults in one
    place: the library and the command line read them from here.

    Attributes:
        hidden: hidden tanh units.
        epochs, batch_size, learning_rate, weight_decay: the MSE fit (Adam).
        validation_fraction: share of the requests held out (by mirror group).
        seed: seed of the split and the weights.
        max_seconds: stop the MSE fit after this many seconds (best weights kept); None: no limit.
        log_every: print a loss line every this many epochs (0: none).
        threads: torch intra-op threads during the fit (1: the network is tiny, see
            docs/training.md; None: torch's default).
        finetune_steps: after the MSE fit, this many steps of
            :func:`flexarm_planner.trainer.train.finetune_bpnn` (the network fine-tuned on the
            objective of its own plans, on the database's requests; the checkpoint is chosen
            on the validation requests); 0: none (the paper's fit).
        finetune_batch, finetune_learning_rate: requests per fine-tuning step, its Adam step.
        finetune_workers: threads of the fine-tuning's objective evaluations (0: the cores).
        mirror: also train on the mirror image theta -> -theta of each sample
            (:func:`flexarm_planner.trainer.train.mirror_augment`; exact by symmetry).
        exemplars: store the (augmented) samples in the model as database exemplars, the
            planner's nearest-neighbour candidates (:meth:`BpnnModel.exemplar_via_points`).
    """

    hidden: int = 256
    epochs: int = 1000
    batch_size: int = 64
    learning_rate: float = 3e-3
    weight_decay: float = 0.0
    validation_fraction: float = 0.1
    seed: int = 0
    max_seconds: float | None = None
    log_every: int = 100
    threads: int | None = 1
    finetune_steps: int = 250
    finetune_batch: int = 32
    finetune_learning_rate: float = 1e-4
    finetune_workers: int = 0
    mirror: bool = True
    exemplars: bool = True

    def __post_init__(self) -> None:
        for name in ("hidden", "epochs", "batch_size", "finetune_batch"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("finetune_steps", "finetune_workers", "log_every"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.validation_fraction < 1.0:
            raise ValueError(f"validation_fraction must lie in [0, 1), got "
                             f"{self.validation_fraction}")
