"""Training configuration (paper defaults) and result; plain values so checkpoints hold them as dicts."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from ghost_tasks.train.loss import LossConfig
from ghost_tasks.train.model import ModelConfig


@dataclass(frozen=True)
class TrainConfig:
    store: str  # store URI, read through storage.open_store (local path, s3://, memory://)
    run_dir: str  # local folder for metrics.jsonl, last.pt and best.pt
    label_version: str | None = None  # None: the store's latest complete label version
    model: ModelConfig = ModelConfig()  # paper, Trajectory as Segmentation
    loss: LossConfig = LossConfig()  # paper, Eq. loss
    epochs: int = 25  # paper, Pre-training: 25 epochs (Finetuning: 10)
    lr: float = 3e-4  # paper, Pre-training: Adam, 3e-4 (Finetuning: 1e-5)
    size: tuple[int, int] = (
        1280,
        704,
    )  # paper, Pre-training: 704x1280 (width, height here), sides divisible by 32
    batch_size: int = 8  # not in the paper; our choice, fits a 24 GB GPU at 704x1280 in bf16 for UNet-R34
    workers: int | None = (
        None  # DataLoader processes; None: min(16, cpus - 1) on CUDA, 0 on CPU (loop.default_workers)
    )
    device: str = "auto"  # auto: cuda when available, else cpu
    init: str | None = None  # ghost checkpoint to start from (paper, Finetuning: the pre-trained model)
    resume: bool = False  # continue RUN_DIR/last.pt: model, optimiser and epoch count
    val_fraction: float = (
        0.1  # not in the paper (scooter: 1k of 21k frames held out); share of videos, by hash
    )
    # Not in the paper: brightness/contrast/saturation +-20 %; 0 = off.
    # Never flips: the driving side is part of the path. Off cost 0.18 Soft IoU on held-out real
    # frames at 20 epochs, two seeds each (0.086 vs 0.261; benchmarks/learn_real.py;
    # docs/training.md, "The ablations at 20 epochs").
    photometric: float = 0.2
    max_steps: int | None = None  # cap on train and val batches per epoch, for smoke tests and benchmarks
    seed: int = 0  # initial weights (from scratch), shuffling and jitter
    skip_damaged: bool = False  # not in the paper: a damaged shard stops training with its name unless set
    # Label statuses trained on. The paper discards only null frames; a `stationary` frame has no
    # mask in the store and trains as an empty one ("do not move"). Default ok only: adding the
    # stationary frames cost 0.10 Soft IoU on held-out real frames at 20 epochs, two seeds
    # (benchmarks/learn_real.py; docs/training.md, "The ablations at 20 epochs").
    statuses: tuple[str, ...] = ("ok",)

    def to_dict(self) -> dict[str, Any]:
        """Plain dicts, lists and scalars only, so `torch.load(weights_only=True)` reads it back."""
        data = dataclasses.asdict(self)
        data["size"] = list(self.size)
        data["statuses"] = list(self.statuses)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        values["model"] = ModelConfig(**values.get("model", {}))
        values["loss"] = LossConfig(**values.get("loss", {}))
        values["size"] = tuple(values.get("size", cls.size))
        values["statuses"] = tuple(values.get("statuses", cls.statuses))
        return cls(**values)


@dataclass(frozen=True)
class TrainResult:
    run_dir: str
    best_checkpoint: str  # lowest validation loss so far
    last_checkpoint: str
    epochs_done: int
    metrics: dict[str, Any] = field(default_factory=dict)  # the last metrics.jsonl record
    label_version: str | None = None
