"""Inference: path probabilities for RGB frames, and `ghost predict` for images, folders and videos.

The output is sigmoid(logits) as is, not thresholded (paper, Trajectory as Segmentation: the
probabilities keep the model's confidence and its several hypotheses), at the input's own size.
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Iterable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ghost_tasks.errors import InputError
from ghost_tasks.frames import IMAGE_SUFFIXES as FRAME_SUFFIXES
from ghost_tasks.frames import VIDEO_SUFFIXES, resize
from ghost_tasks.overlays import overlay_red
from ghost_tasks.train.checkpoint import checkpoint_normalization, load_checkpoint
from ghost_tasks.train.config import TrainConfig
from ghost_tasks.train.data import to_model_input
from ghost_tasks.train.model import Normalization, build_model

if TYPE_CHECKING:
    import numpy as np
    import torch

logger = logging.getLogger(__name__)

# Single images to predict on: what labeling reads, and .webp (phone screenshots, web images).
IMAGE_SUFFIXES = (*FRAME_SUFFIXES, ".webp")


def load_model(
    checkpoint_path: str | Path, device: str = "auto"
) -> tuple[torch.nn.Module, tuple[int, int], torch.device, Normalization]:
    """The trained network in eval mode on `device`, the (width, height) it was trained at, and
    the input normalisation it was trained with (recorded in the checkpoint; ImageNet's before)."""
    import torch

    from ghost_tasks.train.loop import resolve_device

    state = load_checkpoint(checkpoint_path)
    config = TrainConfig.from_dict(state["config"])
    torch_device = resolve_device(device)
    model = build_model(replace(config.model, pretrained=False))
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as error:
        raise InputError(
            f"checkpoint {checkpoint_path} does not match its {config.model.arch} config"
        ) from error
    cuda = torch_device.type == "cuda"
    model.to(torch_device, memory_format=torch.channels_last if cuda else torch.contiguous_format).eval()
    return model, tuple(config.size), torch_device, checkpoint_normalization(state)


def predict_probabilities(
    checkpoint_path: str | Path, images: Iterable[np.ndarray], device: str = "auto", batch_size: int = 8
) -> Iterator[np.ndarray]:
    """Float32 HxW path probabilities in [0, 1], one per RGB uint8 HxWx3 image, lazily and in order.

    Each image is resized to the training size, run in batches, and the map resized back to
    the image's own size, so callers compare it with ground truth pixel for pixel. The
    checkpoint loads now (a bad one fails here); the images are read as the result is.
    """
    return _probabilities(load_model(checkpoint_path, device), images, batch_size)


def _probabilities(
    loaded: tuple[Any, tuple[int, int], Any, Normalization], images: Iterable[np.ndarray], batch_size: int = 8
) -> Iterator[np.ndarray]:
    import numpy as np
    import torch

    from ghost_tasks.train.loop import autocast

    model, size, torch_device, normalization = loaded
    shapes: list[tuple[int, int]] = []
    tensors: list[torch.Tensor] = []

    def flush() -> Iterator[np.ndarray]:
        x = to_model_input(
            torch.stack(tensors), torch_device, 0.0, torch_device.type == "cuda", normalization
        )
        with torch.inference_mode(), autocast(torch_device):
            p = torch.sigmoid(model(x).float())[:, 0].cpu().numpy()
        for prob, (height, width) in zip(p, list(shapes)):
            yield np.clip(resize(prob, (width, height)), 0, 1).astype(np.float32, copy=False)
        shapes.clear()
        tensors.clear()

    for image in images:
        image = np.asarray(image)
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(f"expected an RGB uint8 HxWx3 image, got {image.dtype} {image.shape}")
        shapes.append(image.shape[:2])
        tensors.append(torch.from_numpy(np.ascontiguousarray(resize(image, size))).permute(2, 0, 1))
        if len(shapes) == batch_size:
            yield from flush()
    if shapes:
        yield from flush()


def predict_path(
    input_path: str | Path,
    checkpoint_path: str | Path,
    out_dir: str | Path,
    overlay: bool = False,
    device: str = "auto",
) -> list[Path]:
    """Write 8-bit probability PNGs (p x 255) for an image, a folder of images or a video.

    Image `a.jpg` -> OUT/a.png (+ OUT/a.overlay.png); video `v.mp4` -> OUT/v/000000.png per
    frame (+ OUT/v.overlay.mp4). Returns the files written.
    """
    import cv2
    import numpy as np

    source, out = Path(input_path), Path(out_dir)
    if not source.exists():
        raise InputError(f"input {source} does not exist")
    loaded = load_model(checkpoint_path, device)  # a bad checkpoint fails before any output appears
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def to_png(prob: np.ndarray) -> np.ndarray:
        return np.round(prob * 255).astype(np.uint8)

    if source.is_dir() or source.suffix.lower() in IMAGE_SUFFIXES:
        files = (
            sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if source.is_dir()
            else [source]
        )
        if not files:
            raise InputError(f"no images ({', '.join(sorted(IMAGE_SUFFIXES))}) in {source}")
        frames = (_read_rgb(p) for p in files)
        for path, (frame, prob) in zip(files, _with_frames(loaded, frames)):
            written.append(_write_png(out / f"{path.stem}.png", to_png(prob)))
            if overlay:
                written.append(
                    _write_png(out / f"{path.stem}.overlay.png", overlay_red(frame, prob)[..., ::-1])
                )
        return written

    if source.suffix.lower() not in VIDEO_SUFFIXES:
        raise InputError(
            f"{source} is neither an image ({', '.join(sorted(IMAGE_SUFFIXES))}) nor a video "
            f"({', '.join(sorted(VIDEO_SUFFIXES))})"
        )
    capture = cv2.VideoCapture(str(source))
    if not capture.isOpened():
        raise InputError(f"cannot open video {source}")
    fps = capture.get(cv2.CAP_PROP_FPS) or 10.0
    frame_dir = out / source.stem
    frame_dir.mkdir(exist_ok=True)
    writer = None
    try:
        for index, (frame, prob) in enumerate(_with_frames(loaded, _video_frames(capture))):
            written.append(_write_png(frame_dir / f"{index:06d}.png", to_png(prob)))
            if overlay:
                if writer is None:
                    video_path = out / f"{source.stem}.overlay.mp4"
                    height, width = frame.shape[:2]
                    writer = cv2.VideoWriter(
                        str(video_path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height)
                    )
                    if not writer.isOpened():
                        raise InputError(f"cannot write video {video_path} (no mp4v encoder in this OpenCV)")
                    written.append(video_path)
                writer.write(np.ascontiguousarray(overlay_red(frame, prob)[..., ::-1]))
    finally:
        capture.release()
        if writer is not None:
            writer.release()
    if not any(p.suffix == ".png" for p in written):
        raise InputError(f"video {source} has no readable frames")
    return written


def _with_frames(loaded: Any, frames: Iterable[np.ndarray]) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Pairs (frame, probability); only the frames of the batch in flight stay in memory."""
    pending: collections.deque[np.ndarray] = collections.deque()

    def remember() -> Iterator[np.ndarray]:
        for frame in frames:
            pending.append(frame)
            yield frame

    for prob in _probabilities(loaded, remember()):
        yield pending.popleft(), prob


def _read_rgb(path: Path) -> np.ndarray:
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise InputError(f"cannot read image {path}")
    return image[..., ::-1].copy()


def _video_frames(capture: Any) -> Iterator[np.ndarray]:
    while True:
        ok, frame = capture.read()
        if not ok:
            return
        yield frame[..., ::-1].copy()


def _write_png(path: Path, image: np.ndarray) -> Path:
    import cv2

    if not cv2.imwrite(str(path), image):
        raise InputError(f"cannot write {path}")
    return path
