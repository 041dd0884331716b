"""Training samples from the shard store: split by video, resize, and batch-side normalisation.

The loader does only what must happen per sample on the CPU (PNG decode in the store's
Dataset, one resize) and hands uint8 tensors over, a quarter of the bytes of float32 through
pinned memory; photometric jitter and the encoder's normalisation (ImageNet's, or what its
weights expect: `Architecture.normalization`) run on the batch on the device.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from ghost_tasks.config import check_multiple
from ghost_tasks.errors import InputError
from ghost_tasks.frames import resize
from ghost_tasks.train.model import ARCHITECTURES, IMAGENET, Normalization

if TYPE_CHECKING:
    import torch

logger = logging.getLogger(__name__)

# paper, Pre-training: both sides divisible by 32 (five encoder stride-2 stages); a size every
# registered network takes
SIZE_MULTIPLE = max(arch.size_multiple for arch in ARCHITECTURES.values())


def check_size(size: tuple[int, int]) -> None:
    if size[0] <= 0 or size[1] <= 0:
        raise InputError(f"size must be positive, got {size[0]}x{size[1]}")
    check_multiple(tuple(size), SIZE_MULTIPLE)


@dataclass(frozen=True)
class VideoSplit:
    train: tuple[str, ...]
    val: tuple[str, ...]
    val_is_train: bool  # one video only: validation reuses the training frames (optimistic)


def video_bucket(video_id: str) -> float:
    """A stable number in [0, 1) per video: its side of the split never changes as videos are added."""
    digest = hashlib.sha256(video_id.encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") / 2**64


def split_by_video(video_ids: list[str] | tuple[str, ...], val_fraction: float) -> VideoSplit:
    """Hold out whole videos (never frames of one video on both sides) by hash of their id.

    At least one video is held out when there are two or more; with a single video, or with
    `val_fraction` 0 (every video trains: a benchmark that scores the last checkpoint on its own
    held-out truth), validation reuses the training set and says so.
    """
    videos = sorted(set(video_ids), key=lambda v: (video_bucket(v), v))
    if not videos:
        raise InputError("the store holds no labeled frames with status 'ok' for this version")
    if val_fraction <= 0:
        logger.warning("val_fraction 0: every video trains; validating on the training frames (optimistic)")
        return VideoSplit(train=tuple(sorted(videos)), val=tuple(sorted(videos)), val_is_train=True)
    if len(videos) == 1:
        logger.warning(
            "only one video (%s): validating on the training frames; val metrics are optimistic", videos[0]
        )
        return VideoSplit(train=tuple(videos), val=tuple(videos), val_is_train=True)
    val = [v for v in videos if video_bucket(v) < val_fraction] or videos[:1]
    if len(val) == len(videos):
        val = val[:-1]
    train = [v for v in videos if v not in set(val)]
    return VideoSplit(train=tuple(sorted(train)), val=tuple(sorted(val)), val_is_train=False)


class ResizedSamples:
    """Map-style Dataset over the store's (image, mask, meta) items: (uint8 3xHxW, uint8 1xHxW).

    The mask is resized with area averaging like the image, so boundary pixels carry soft path
    probabilities the loss takes as they are. No flips: mirroring swaps the driving side.
    """

    def __init__(self, base: Any, size: tuple[int, int]):
        check_size(size)
        self.base = base
        self.size = size

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        import torch

        image, mask, _meta = self.base[index]
        image = resize(image, self.size)
        mask = resize(mask, self.size)
        return (
            torch.from_numpy(image).permute(2, 0, 1).contiguous(),
            torch.from_numpy(mask)[None].contiguous(),
        )


def to_model_input(
    images: torch.Tensor,
    device: torch.device,
    photometric: float = 0.0,
    channels_last: bool = False,
    normalization: Normalization = IMAGENET,
) -> torch.Tensor:
    """uint8 (N, 3, H, W) -> float32 on `device` normalised as the encoder's weights expect
    (`normalization`, ImageNet's by default), optionally jittered."""
    import torch

    x = images.to(device, non_blocking=True).float().div_(255)
    if photometric > 0:
        x = photometric_jitter(x, photometric)
    mean = torch.tensor(normalization.mean, device=device).view(1, 3, 1, 1)
    std = torch.tensor(normalization.std, device=device).view(1, 3, 1, 1)
    x = (x - mean) / std
    return x.contiguous(memory_format=torch.channels_last) if channels_last else x


def to_target(masks: torch.Tensor, device: torch.device) -> torch.Tensor:
    """uint8 0..255 (N, 1, H, W) -> path probability in [0, 1] on `device`."""
    return masks.to(device, non_blocking=True).float().div_(255)


def photometric_jitter(x: torch.Tensor, strength: float) -> torch.Tensor:
    """Per-image brightness, contrast and saturation factors in [1 - s, 1 + s] on [0, 1] RGB.

    Only colour changes: the path's geometry in the image is the label, so nothing moves.
    """
    import torch

    n = x.shape[0]

    def factor() -> torch.Tensor:
        return 1 + (torch.rand(n, 1, 1, 1, device=x.device) * 2 - 1) * strength

    weights = torch.tensor((0.299, 0.587, 0.114), device=x.device).view(1, 3, 1, 1)
    x = x * factor()
    mean = (x * weights).sum(1, keepdim=True).mean((2, 3), keepdim=True)
    x = (x - mean) * factor() + mean
    gray = (x * weights).sum(1, keepdim=True)
    x = (x - gray) * factor() + gray
    return x.clamp_(0, 1)


@dataclass(frozen=True)
class TrainingData:
    train: Any  # ResizedSamples over the training videos
    val: Any  # ResizedSamples over the held-out videos (or the training ones, see split)
    split: VideoSplit
    label_version: str


def open_training_data(
    store: Any,
    label_version: str | None,
    size: tuple[int, int],
    val_fraction: float,
    skip_damaged: bool = False,
    statuses: tuple[str, ...] = ("ok",),
) -> TrainingData:
    """Pin a label version (default: the store's latest complete one) and split its frames of
    `statuses` by video (a video counts when it has ok frames; others train as empty masks).

    `store` is what `storage.open_store` returns (or anything with the same reader methods).
    """
    version = label_version or store.latest_version()
    if not version:
        raise InputError("the store has no complete label version yet; label some video first (ghost label)")
    try:
        table = store.labels(version)
    except (KeyError, FileNotFoundError, LookupError, ValueError) as error:
        raise InputError(f"label version {version!r} is not in the store: {error}") from error
    frame_statuses = table.column("status").to_pylist()
    videos = [v for v, s in zip(table.column("video_id").to_pylist(), frame_statuses) if s == "ok"]
    split = split_by_video(videos, val_fraction)
    logger.info(
        "label version %s: %d training video(s), %d validation video(s)",
        version,
        len(split.train),
        len(split.val),
    )

    from storage import torch_dataset

    def samples(ids: tuple[str, ...]) -> ResizedSamples:
        return ResizedSamples(
            torch_dataset(
                store, version=version, videos=list(ids), statuses=statuses, skip_damaged=skip_damaged
            ),
            size,
        )

    train = samples(split.train)
    return TrainingData(
        train=train,
        val=train if split.val_is_train else samples(split.val),
        split=split,
        label_version=version,
    )
