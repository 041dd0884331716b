"""Soft IoU against a folder of 0/255 truth masks (the `ghost export` layout), with store baselines.

A user's own held-out labeled video is the truth: `ghost export --frames` of a store (or any
folder in that layout) gives DIR/<video>/masks/<frame>.png and DIR/<video>/frames/<frame>.<ext>.
The model is scored like on OpenLaneV2 (per frame, then averaged) and so are the two priors of
the training store (`baselines.py`), on the same frames, so the numbers compare directly.
"""

from __future__ import annotations

import csv
import logging
import struct
from collections import Counter, deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ghost_tasks.errors import GhostError, InputError
from ghost_tasks.evaluate import report
from ghost_tasks.evaluate.baselines import Size, StoreBaselines, store_baselines
from ghost_tasks.evaluate.metrics import (
    BOTH_EMPTY_SCORE,
    binary_from_mask,
    mean_or_none,
    probabilities_from_png,
    soft_iou,
)

log = logging.getLogger(__name__)

MASKS_DIR = "masks"  # what storage.maintenance.export writes per video
FRAMES_DIR = "frames"  # written by `ghost export --frames`; read by --checkpoint
FRAMES_CSV = "frames.csv"  # every labeled frame with its status: frames without a mask are tallied
FRAME_SUFFIXES = (".png", ".jpg", ".jpeg")
BASELINES = ("mean_mask", "straight_ribbon")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class MaskEvalConfig:
    truth_dir: Path  # DIR/<video>/masks/<frame>.png, or one video's DIR/masks/<frame>.png
    store: str  # the training store: its ok labels give both baselines (required: they are the comparison)
    predictions_dir: Path | None = None  # PRED/<video>/<frame>.png (mask path without masks/), 8-bit
    checkpoint: Path | None = None  # or run the model on DIR/<video>/frames/<frame>.<png|jpg>
    label_version: str | None = None  # store label version for the baselines; None: latest complete
    json_path: Path | None = None
    device: str = "auto"  # model device for --checkpoint: auto | cpu | cuda
    both_empty_score: float = BOTH_EMPTY_SCORE  # nothing to drive and nothing predicted: right

    def __post_init__(self) -> None:
        if (self.predictions_dir is None) == (self.checkpoint is None):
            raise GhostError("give exactly one of a predictions folder or a checkpoint")


@dataclass(frozen=True)
class TruthFrame:
    video: str  # the video folder's name ("" when DIR is one video's folder)
    name: str  # the mask's stem, e.g. 000250
    mask_path: Path
    size: Size

    @property
    def key(self) -> str:
        return f"{self.video}/{self.name}" if self.video else self.name


@dataclass(frozen=True)
class MaskFrameScore:
    video: str
    frame: str
    soft_iou: float
    baselines: dict[str, float | None]  # the same frame scored with each prior


@dataclass(frozen=True)
class MaskEvalResult:
    soft_iou: float | None
    frames: int
    missing_predictions: int
    frames_empty_ground_truth: int
    per_frame: tuple[MaskFrameScore, ...]
    baselines: dict[str, dict]  # {"mean_mask": {...}, "straight_ribbon": {...}} as in the JSON
    summary: dict  # what the JSON holds
    json_path: Path | None


@dataclass
class _Tally:
    scores: list[MaskFrameScore] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    empty_ground_truth: int = 0


def evaluate_masks(config: MaskEvalConfig) -> MaskEvalResult:
    """Soft IoU of the predictions and of both store baselines against the truth masks."""
    videos = _video_dirs(config.truth_dir)
    truth = [frame for video, folder in videos for frame in _truth_frames(video, folder)]
    if not truth:
        raise InputError(f"{config.truth_dir}: no {MASKS_DIR}/*.png truth masks")
    skipped = _skipped_by_status(videos)
    baselines = store_baselines(config.store, config.label_version, {frame.size for frame in truth})
    tally = _Tally()
    stream = (
        _from_predictions(config, truth)
        if config.predictions_dir is not None
        else _from_checkpoint(config, videos, truth)
    )
    for frame, probabilities in stream:
        if probabilities is None:
            tally.missing.append(frame.key)
            continue
        tally.scores.append(_score(config, frame, probabilities, baselines, tally))
    if tally.missing:
        log.warning(
            "%d truth frames have no prediction (first: %s); they are not scored",
            len(tally.missing),
            tally.missing[0],
        )
    summary = _summary(config, videos, tally, skipped, baselines)
    log.info(
        "Soft IoU %s over %d frames; mean mask %s, straight ribbon %s",
        summary["soft_iou"],
        len(tally.scores),
        summary["baselines"]["mean_mask"]["soft_iou"],
        summary["baselines"]["straight_ribbon"]["soft_iou"],
    )
    if config.json_path is not None:
        report.write_json(config.json_path, summary)
    return MaskEvalResult(
        soft_iou=summary["soft_iou"],
        frames=len(tally.scores),
        missing_predictions=len(tally.missing),
        frames_empty_ground_truth=tally.empty_ground_truth,
        per_frame=tuple(tally.scores),
        baselines=summary["baselines"],
        summary=summary,
        json_path=config.json_path,
    )


def _video_dirs(truth_dir: Path) -> list[tuple[str, Path]]:
    """(video name, folder) per video: DIR itself when it holds masks/, else DIR/<video>/."""
    if not truth_dir.is_dir():
        raise InputError(f"{truth_dir}: truth folder not found")
    if (truth_dir / MASKS_DIR).is_dir():
        return [("", truth_dir)]
    videos = [(path.name, path) for path in sorted(truth_dir.iterdir()) if (path / MASKS_DIR).is_dir()]
    if not videos:
        raise InputError(
            f"{truth_dir}: no {MASKS_DIR}/ folder (expected the `ghost export` layout "
            f"DIR/<video>/{MASKS_DIR}/<frame>.png)"
        )
    return videos


def _png_size(path: Path) -> Size:
    """(width, height) from the PNG header: sizes are needed before any mask is decoded."""
    with path.open("rb") as handle:
        head = handle.read(24)
    if len(head) < 24 or head[:8] != PNG_SIGNATURE:
        raise InputError(f"{path}: not a PNG truth mask")
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)


def _truth_frames(video: str, folder: Path) -> list[TruthFrame]:
    return [
        TruthFrame(video, path.stem, path, _png_size(path))
        for path in sorted((folder / MASKS_DIR).glob("*.png"))
    ]


def _skipped_by_status(videos: list[tuple[str, Path]]) -> Counter:
    """Frames that frames.csv lists without a truth mask, by status (stationary, null, no_future...)."""
    skipped: Counter = Counter()
    for _, folder in videos:
        csv_path = folder / FRAMES_CSV
        if not csv_path.is_file():
            continue
        masked = {path.stem for path in (folder / MASKS_DIR).glob("*.png")}
        with csv_path.open(newline="") as handle:
            for row in csv.DictReader(handle):
                try:
                    name = f"{int(row['frame_index']):06d}"
                except (KeyError, ValueError):
                    raise InputError(f"{csv_path}: no integer frame_index column") from None
                if name not in masked:
                    skipped[row.get("status") or "unknown"] += 1
    return skipped


def _read_truth(frame: TruthFrame) -> np.ndarray:
    mask = cv2.imread(str(frame.mask_path), cv2.IMREAD_GRAYSCALE)
    if mask is None:
        raise InputError(f"{frame.mask_path}: truth mask unreadable")
    return binary_from_mask(mask)


def _from_predictions(
    config: MaskEvalConfig, truth: list[TruthFrame]
) -> Iterator[tuple[TruthFrame, np.ndarray | None]]:
    assert config.predictions_dir is not None
    if not config.predictions_dir.is_dir():
        raise InputError(f"{config.predictions_dir}: predictions folder not found")
    for frame in truth:
        path = config.predictions_dir / frame.video / f"{frame.name}.png"
        if not path.is_file():
            yield frame, None
            continue
        yield frame, probabilities_from_png(report.read_probability_png(path))


def _frame_image(folder: Path, frame: TruthFrame) -> Path | None:
    return next(
        (
            path
            for suffix in FRAME_SUFFIXES
            if (path := folder / FRAMES_DIR / f"{frame.name}{suffix}").is_file()
        ),
        None,
    )


def _from_checkpoint(
    config: MaskEvalConfig, videos: list[tuple[str, Path]], truth: list[TruthFrame]
) -> Iterator[tuple[TruthFrame, np.ndarray | None]]:
    """Stream the truth frames' images through the model; frames without an image are missing."""
    from ghost_tasks.train.predict import predict_probabilities

    folders = dict(videos)
    for _video, folder in videos:
        if not (folder / FRAMES_DIR).is_dir():
            raise InputError(
                f"{folder / FRAMES_DIR}: no frames for --checkpoint "
                f"(export with `ghost export --frames`, or put <frame>.png|.jpg there)"
            )
    pending: deque[TruthFrame] = deque()
    without_image: list[TruthFrame] = []

    def images() -> Iterator[np.ndarray]:
        for frame in truth:
            path = _frame_image(folders[frame.video], frame)
            if path is None:
                without_image.append(frame)
                continue
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise InputError(f"{path}: frame image unreadable")
            pending.append(frame)
            yield np.ascontiguousarray(image[..., ::-1])

    for probabilities in predict_probabilities(config.checkpoint, images(), config.device):
        yield pending.popleft(), np.asarray(probabilities, dtype=np.float32)
    for frame in without_image:
        yield frame, None


def _score(
    config: MaskEvalConfig,
    frame: TruthFrame,
    probabilities: np.ndarray,
    baselines: StoreBaselines,
    tally: _Tally,
) -> MaskFrameScore:
    truth = _read_truth(frame)
    if probabilities.shape != truth.shape:
        raise InputError(
            f"prediction for {frame.key} is {probabilities.shape[1]}x{probabilities.shape[0]}, "
            f"its truth mask {truth.shape[1]}x{truth.shape[0]}"
        )
    tally.empty_ground_truth += int(not truth.any())
    priors = {
        "mean_mask": baselines.mean_masks.get(frame.size),
        "straight_ribbon": baselines.ribbon_masks.get(frame.size),
    }
    return MaskFrameScore(
        frame.video,
        frame.name,
        soft_iou(truth, probabilities, config.both_empty_score),
        {
            name: None if prior is None else soft_iou(truth, prior, config.both_empty_score)
            for name, prior in priors.items()
        },
    )


def _per_video(scores: list[MaskFrameScore], value) -> dict[str, dict]:
    videos = sorted({score.video for score in scores})
    return {
        video or ".": {
            "soft_iou": mean_or_none(value(s) for s in scores if s.video == video),
            "frames": sum(s.video == video for s in scores),
        }
        for video in videos
    }


def _summary(
    config: MaskEvalConfig,
    videos: list[tuple[str, Path]],
    tally: _Tally,
    skipped: Counter,
    baselines: StoreBaselines,
) -> dict:
    scores = tally.scores
    described = baselines.describe()
    prior_summaries = {}
    for name in BASELINES:
        scored = [s for s in scores if s.baselines[name] is not None]
        prior_summaries[name] = {
            "soft_iou": mean_or_none(s.baselines[name] for s in scored),
            "frames": len(scored),
            "per_video": _per_video(scored, lambda s, name=name: s.baselines[name]),
            **described[name],
        }
    return {
        "soft_iou": mean_or_none(s.soft_iou for s in scores),
        "soft_iou_multilane": None,  # truth masks carry no lane graph
        "frames": len(scores),
        "frames_multilane": 0,
        "skipped": sum(skipped.values()),  # frames.csv rows without a truth mask
        "skipped_by_reason": dict(skipped),
        "missing_predictions": len(tally.missing),
        "missing_prediction_timestamps": tally.missing,  # <video>/<frame>
        "frames_empty_ground_truth": tally.empty_ground_truth,
        "both_empty_score": config.both_empty_score,
        "multilane_min_lanes": None,
        "split": None,
        "source": str(config.predictions_dir or config.checkpoint),
        "ground_truth_config": {"truth_dir": str(config.truth_dir), "videos": [video for video, _ in videos]},
        "per_video": _per_video(scores, lambda s: s.soft_iou),
        "baselines": prior_summaries,
    }
