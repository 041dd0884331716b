"""The training loop: Adam on the asymmetric loss, one metrics line and two checkpoints per epoch.

On CUDA it runs bf16 autocast, channels_last and pinned-memory loaders with worker processes,
so one GPU is limited by its arithmetic rather than by PNG decoding.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ghost_tasks.errors import InputError
from ghost_tasks.train.checkpoint import (
    checkpoint_normalization,
    copy_checkpoint,
    load_checkpoint,
    save_checkpoint,
)
from ghost_tasks.train.config import TrainConfig, TrainResult
from ghost_tasks.train.data import check_size, open_training_data, to_model_input, to_target
from ghost_tasks.train.loss import LossConfig, asymmetric_loss, soft_iou
from ghost_tasks.train.model import IMAGENET, Normalization, build_model, encoder_name, normalization
from storage.schema import STATUSES

if TYPE_CHECKING:
    import torch

logger = logging.getLogger(__name__)

METRICS_FILE = "metrics.jsonl"
LAST_CHECKPOINT = "last.pt"
BEST_CHECKPOINT = "best.pt"


@dataclass
class _Run:
    """One training run once set up: what the epochs read, and the running best validation loss."""

    config: TrainConfig
    device: torch.device
    run_dir: Path
    last_path: Path
    best_path: Path
    metrics_path: Path
    data: Any  # TrainingData
    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    shuffle: torch.Generator
    train_loader: Any
    val_loader: Any
    start_epoch: int  # epochs already done (resumed), 0 for a new run
    best_val: float
    last_record: dict[str, Any]  # the latest metrics line


def train(config: TrainConfig, progress: bool = False) -> TrainResult:
    """Train (or finetune with `init`, or continue with `resume`) and return where the results are."""
    run = _set_up(config)
    for epoch in range(run.start_epoch + 1, config.epochs + 1):
        _run_epoch(run, epoch, progress)
    if run.start_epoch >= config.epochs:
        logger.info(
            "%s already holds %d of %d epochs; nothing to do", run.run_dir, run.start_epoch, config.epochs
        )
    return TrainResult(
        run_dir=str(run.run_dir),
        best_checkpoint=str(run.best_path),
        last_checkpoint=str(run.last_path),
        epochs_done=max(run.start_epoch, config.epochs),
        metrics=run.last_record,
        label_version=run.data.label_version,
    )


def _set_up(config: TrainConfig) -> _Run:
    """Check the config, open the data, build (or restore) the model and optimizer, make loaders."""
    import torch

    _check_config(config)
    device = resolve_device(config.device)
    run_dir = Path(config.run_dir)
    last_path, best_path, metrics_path = (
        run_dir / name for name in (LAST_CHECKPOINT, BEST_CHECKPOINT, METRICS_FILE)
    )
    resumed = _resume_state(config, last_path, metrics_path)
    run_dir.mkdir(parents=True, exist_ok=True)
    # A resumed run keeps the label version it started on, not one labeled since.
    version = config.label_version or (resumed or {}).get("label_version")
    store = _open_store(config.store)
    data = open_training_data(
        store, version, config.size, config.val_fraction, config.skip_damaged, config.statuses
    )

    cuda = device.type == "cuda"
    if cuda:
        # One input size for the whole run: pick the fastest kernels once.
        torch.backends.cudnn.benchmark = True
    model, optimizer = _model_and_optimizer(config, device, resumed)
    start_epoch, best_val = 0, math.inf
    if resumed:
        start_epoch, best_val = int(resumed["epoch"]), float(resumed["best_val_loss"])
        logger.info("resuming %s after epoch %d", last_path, start_epoch)

    workers = config.workers if config.workers is not None else default_workers(cuda)
    shuffle = torch.Generator()
    return _Run(
        config=config,
        device=device,
        run_dir=run_dir,
        last_path=last_path,
        best_path=best_path,
        metrics_path=metrics_path,
        data=data,
        model=model,
        optimizer=optimizer,
        shuffle=shuffle,
        train_loader=make_loader(data.train, config.batch_size, workers, cuda, shuffle=shuffle),
        val_loader=make_loader(data.val, config.batch_size, workers, cuda),
        start_epoch=start_epoch,
        best_val=best_val,
        last_record=_last_record(metrics_path) if resumed else {},
    )


def _model_and_optimizer(
    config: TrainConfig, device: torch.device, resumed: dict[str, Any] | None
) -> tuple[torch.nn.Module, torch.optim.Optimizer]:
    """The network on `device` and its Adam: new, initialised from `init`, or restored to resume."""
    import torch

    # Finetuning and resuming overwrite every weight, so ImageNet weights would be looked up for nothing.
    model_config = replace(config.model, pretrained=config.model.pretrained and not (resumed or config.init))
    torch.manual_seed(config.seed)  # a from-scratch init is part of what a seed reproduces
    model = build_model(model_config)
    if config.init and not resumed:
        init = load_checkpoint(config.init)
        _check_same_model(init, config, config.init)
        model.load_state_dict(init["model"])
        logger.info("initialised from %s (epoch %s)", config.init, init.get("epoch"))
    cuda = device.type == "cuda"
    model.to(device, memory_format=torch.channels_last if cuda else torch.contiguous_format)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    if resumed:
        model.load_state_dict(resumed["model"])
        optimizer.load_state_dict(resumed["optimizer"])
        for group in optimizer.param_groups:
            group["lr"] = config.lr
    return model, optimizer


def _run_epoch(run: _Run, epoch: int, progress: bool) -> None:
    """Train one epoch, validate, and record it: a metrics line, last.pt, and best.pt when best."""
    import torch

    config = run.config
    torch.manual_seed(config.seed * 100_003 + epoch)  # jitter: reproducible, and new each epoch
    run.shuffle.manual_seed(config.seed * 100_003 + epoch)
    norm = normalization(config.model)
    stats = _train_epoch(run.model, run.optimizer, run.train_loader, run.device, config, epoch, progress)
    val_loss, val_iou = validate(run.model, run.val_loader, run.device, config.loss, config.max_steps, norm)
    run.last_record = {
        "epoch": epoch,
        **stats,
        "val_loss": val_loss,
        "val_soft_iou": val_iou,
        "val_is_train": run.data.split.val_is_train,
        "lr": config.lr,
        "label_version": run.data.label_version,
    }
    logger.info(
        "epoch %d/%d: train_loss %.4f val_loss %.4f val_soft_iou %.4f %.1f images/s",
        epoch,
        config.epochs,
        stats["train_loss"],
        val_loss,
        val_iou,
        stats["images_per_s"],
    )
    run.best_val = min(run.best_val, val_loss)
    content = {
        "model": {k: v.detach().cpu().contiguous() for k, v in run.model.state_dict().items()},
        "optimizer": run.optimizer.state_dict(),
        "epoch": epoch,
        "best_val_loss": run.best_val,
        "label_version": run.data.label_version,
        "config": config.to_dict(),
        "normalization": norm.to_dict(),  # what predict feeds the network: the same as training
    }
    # Metrics first: a crash before the checkpoint redoes the epoch, and resume drops its line.
    with open(run.metrics_path, "a", encoding="utf-8") as f:
        f.write(json.dumps(run.last_record) + "\n")
    save_checkpoint(run.last_path, **content)
    if val_loss <= run.best_val or not run.best_path.exists():
        copy_checkpoint(run.last_path, run.best_path)  # last.pt is replaced, not rewritten, so the link holds


def resolve_device(name: str) -> torch.device:
    """'auto' -> cuda when available; asking for cuda without one is the user's to fix."""
    import torch

    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise InputError(f"device {name} requested but no CUDA GPU is available (use --device cpu)")
    try:
        return torch.device(name)
    except RuntimeError as error:
        raise InputError(f"unknown device {name!r}: expected auto, cpu or cuda") from error


def default_workers(cuda: bool) -> int:
    """Loader processes: on a GPU every core but one (one worker decodes and resizes about a
    tenth of the 200 images/s goal: docs/training.md, "Throughput"); on CPU none, since
    workers would take cores from the model."""
    return min(16, max(1, (os.cpu_count() or 2) - 1)) if cuda else 0


def _single_threaded_worker(_: int) -> None:
    """One thread per loader process: N workers x N OpenCV/torch threads would thrash the cores."""
    import cv2
    import torch

    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def make_loader(dataset: Any, batch_size: int, workers: int, cuda: bool, shuffle: Any = None) -> Any:
    """A DataLoader of uint8 batches; `shuffle` is a torch.Generator for training, None for validation."""
    from torch.utils.data import DataLoader

    # Spawned, not forked: a fork of a process that already runs OpenMP/Prefect/Dask threads
    # deadlocked in the worker's first torch call (seen in the test suite after the flow tests).
    extra = (
        {
            "persistent_workers": True,
            "prefetch_factor": 4,
            "worker_init_fn": _single_threaded_worker,
            "multiprocessing_context": "spawn",
        }
        if workers > 0
        else {}
    )
    return DataLoader(
        dataset,
        batch_size=batch_size,
        shuffle=shuffle is not None,
        generator=shuffle,
        num_workers=workers,
        pin_memory=cuda,
        # A last batch of one image would make BatchNorm statistics meaningless.
        drop_last=shuffle is not None and len(dataset) > batch_size,
        **extra,
    )


def autocast(device: torch.device) -> contextlib.AbstractContextManager[Any]:
    """bf16 autocast on CUDA (same exponent range as fp32, so no loss scaling); a no-op on CPU."""
    import torch

    if device.type == "cuda":
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()


def train_step(
    model: torch.nn.Module,
    optimizer: torch.optim.Optimizer,
    images: torch.Tensor,
    masks: torch.Tensor,
    device: torch.device,
    loss_config: LossConfig,
    photometric: float,
    normalization: Normalization = IMAGENET,
) -> torch.Tensor:
    """One Adam step on a uint8 batch; returns the (detached, on-device) loss without syncing."""
    x = to_model_input(images, device, photometric, device.type == "cuda", normalization)
    y = to_target(masks, device)
    with autocast(device):
        logits = model(x)
    loss = asymmetric_loss(logits, y, loss_config)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return loss.detach()


def validate(
    model: torch.nn.Module,
    loader: Any,
    device: torch.device,
    loss_config: LossConfig,
    max_steps: int | None = None,
    normalization: Normalization = IMAGENET,
) -> tuple[float, float]:
    """Mean loss and mean per-image Soft IoU of sigmoid(logits) against the auto-labels."""
    import torch

    model.eval()
    loss_sum = torch.zeros((), device=device)
    iou_sum = torch.zeros((), device=device)
    count = 0
    with torch.inference_mode():
        for step, (images, masks) in enumerate(loader):
            if max_steps is not None and step >= max_steps:
                break
            x = to_model_input(images, device, 0.0, device.type == "cuda", normalization)
            y = to_target(masks, device)
            with autocast(device):
                logits = model(x)
            loss_sum += asymmetric_loss(logits, y, loss_config) * len(x)
            iou_sum += soft_iou(torch.sigmoid(logits.float()), y).sum()
            count += len(x)
    model.train()
    if count == 0:
        return math.nan, math.nan
    return float(loss_sum) / count, float(iou_sum) / count


def _train_epoch(
    model, optimizer, loader, device, config: TrainConfig, epoch: int, progress: bool
) -> dict[str, Any]:
    import torch
    from tqdm import tqdm

    model.train()
    total = len(loader) if config.max_steps is None else min(len(loader), config.max_steps)
    bar = tqdm(
        total=total,
        desc=f"epoch {epoch}/{config.epochs}",
        unit="batch",
        disable=not progress,
        dynamic_ncols=True,
    )
    loss_sum = torch.zeros((), device=device)
    norm = normalization(config.model)
    images_seen, data_wait = 0, 0.0
    start = time.perf_counter()
    batches = iter(loader)
    for step in range(total):
        fetch = time.perf_counter()
        images, masks = next(batches)
        data_wait += time.perf_counter() - fetch
        loss = train_step(model, optimizer, images, masks, device, config.loss, config.photometric, norm)
        loss_sum += loss * len(images)
        images_seen += len(images)
        bar.update()
        if progress and (step % 10 == 0 or step == total - 1):
            bar.set_postfix(loss=f"{float(loss):.4f}")
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    seconds = time.perf_counter() - start
    bar.close()
    if images_seen == 0:
        raise InputError("no training batches: the training split is empty")
    return {
        "train_loss": float(loss_sum) / images_seen,
        "images_per_s": images_seen / seconds,
        "train_images": images_seen,
        "seconds": seconds,
        "data_wait_s": data_wait,
    }


def _check_config(config: TrainConfig) -> None:
    check_size(tuple(config.size))
    encoder_name(config.model)  # unknown arch -> InputError
    for name in ("epochs", "batch_size"):
        if getattr(config, name) < 1:
            raise InputError(f"{name} must be at least 1, got {getattr(config, name)}")
    if not config.lr > 0:
        raise InputError(f"learning rate must be positive, got {config.lr}")
    if config.max_steps is not None and config.max_steps < 1:
        raise InputError(f"max_steps must be at least 1, got {config.max_steps}")
    unknown = set(config.statuses) - set(STATUSES)
    if not config.statuses or unknown:
        given = ", ".join(config.statuses) or "none"
        raise InputError(f"statuses must be some of {', '.join(STATUSES)}, got {given}")
    if config.resume and config.init:
        raise InputError(
            "--resume continues a run, --init starts a new one from a checkpoint: pass one of them"
        )


def _resume_state(config: TrainConfig, last_path: Path, metrics_path: Path) -> dict[str, Any] | None:
    if not config.resume:
        if last_path.exists() or metrics_path.exists():
            raise InputError(
                f"{config.run_dir} already holds a run; pass --resume to continue it or pick a new --run-dir"
            )
        return None
    if not last_path.exists():
        raise InputError(f"nothing to resume: {last_path} does not exist")
    state = load_checkpoint(last_path)
    _check_same_model(state, config, last_path)
    if metrics_path.exists():  # lines of an epoch whose checkpoint never landed are redone
        lines = metrics_path.read_text(encoding="utf-8").splitlines()
        kept = [line for line in lines if line.strip() and json.loads(line)["epoch"] <= int(state["epoch"])]
        if len(kept) != len(lines):
            metrics_path.write_text("".join(line + "\n" for line in kept), encoding="utf-8")
    return state


def _check_same_model(state: dict[str, Any], config: TrainConfig, path: Any) -> None:
    saved = TrainConfig.from_dict(state["config"])
    if encoder_name(saved.model) != encoder_name(config.model) or saved.model.arch != config.model.arch:
        raise InputError(
            f"checkpoint {path} is a {saved.model.arch} ({encoder_name(saved.model)}), not "
            f"{config.model.arch}: pass --arch {saved.model.arch}"
        )
    trained_with, expected = checkpoint_normalization(state), normalization(config.model)
    if trained_with != expected:
        raise InputError(
            f"checkpoint {path} trained on input normalised with mean {trained_with.mean}, std"
            f" {trained_with.std}; {config.model.arch} now takes mean {expected.mean}, std {expected.std}"
        )
    if config.resume and tuple(saved.size) != tuple(config.size):
        raise InputError(
            f"checkpoint {path} trained at {saved.size[0]}x{saved.size[1]}; resume with the same --size"
        )


def _last_record(metrics_path: Path) -> dict[str, Any]:
    if not metrics_path.exists():
        return {}
    lines = [line for line in metrics_path.read_text(encoding="utf-8").splitlines() if line.strip()]
    return json.loads(lines[-1]) if lines else {}


def _open_store(uri: str) -> Any:
    if "://" not in uri and not Path(uri).expanduser().exists():
        raise InputError(f"store {uri} does not exist")
    from storage import open_store

    try:
        return open_store(uri)
    except (FileNotFoundError, NotADirectoryError, ValueError) as error:
        raise InputError(f"cannot open store {uri}: {error}") from error
