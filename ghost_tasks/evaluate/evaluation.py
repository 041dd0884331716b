"""The two public steps: write OpenLaneV2 ground-truth masks, and score predictions on them.

The CLI and the Prefect flow both call `export_ground_truth` and `evaluate`; each takes one
frozen config and returns a small result naming the files it wrote.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import logging
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ghost_tasks.camera import Camera
from ghost_tasks.errors import GhostError, InputError
from ghost_tasks.evaluate import openlanev2, report
from ghost_tasks.evaluate.ground_truth import (
    FrameReachability,
    GroundTruthConfig,
    iter_reachability,
    render_camera,
    render_mask,
)
from ghost_tasks.evaluate.metrics import (
    BOTH_EMPTY_SCORE,
    binary_from_mask,
    mean_or_none,
    probabilities_from_png,
    soft_iou,
)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GroundTruthExportConfig:
    openlanev2_root: Path
    out_dir: Path
    size: tuple[int, int] | None = None  # (W, H) to render at; None: the camera's own size
    data_dict: Path | None = None  # split list; None: ROOT/data_dict_subset_B.json if present, else all
    ground_truth: GroundTruthConfig = field(default_factory=GroundTruthConfig)


@dataclass(frozen=True)
class GroundTruthExport:
    frames: int
    skipped: int
    skipped_by_reason: dict[str, int]
    index_path: Path
    csv_path: Path


@dataclass(frozen=True)
class EvalConfig:
    openlanev2_root: Path
    predictions_dir: Path | None = None  # <timestamp>.png, 8-bit probabilities
    checkpoint: Path | None = None  # or run the model (ghost_tasks.train.predict) on the images
    json_path: Path | None = None
    report_dir: Path | None = None  # report.md, per_frame.csv, best/worst overlays
    size: tuple[int, int] | None = None  # (W, H) for ground truth; None: each prediction's size
    data_dict: Path | None = None  # split list; None: ROOT/data_dict_subset_B.json if present, else all
    device: str = "auto"  # model device for --checkpoint: auto | cpu | cuda
    ground_truth: GroundTruthConfig = field(default_factory=GroundTruthConfig)
    both_empty_score: float = BOTH_EMPTY_SCORE  # nothing reachable and nothing predicted: right
    report_examples: int = 3  # best and worst frames shown in the report

    def __post_init__(self) -> None:
        if (self.predictions_dir is None) == (self.checkpoint is None):
            raise GhostError("give exactly one of a predictions folder or a checkpoint")


@dataclass(frozen=True)
class FrameScore:
    segment: str
    timestamp: str
    lane_count: int
    speed: float
    budget: float
    soft_iou: float


@dataclass(frozen=True)
class EvalResult:
    soft_iou: float | None
    soft_iou_multilane: float | None
    frames: int
    frames_multilane: int
    skipped: int
    skipped_by_reason: dict[str, int]
    missing_predictions: int
    frames_empty_ground_truth: int
    per_frame: tuple[FrameScore, ...]
    summary: dict  # what the JSON holds
    json_path: Path | None
    report_path: Path | None
    overlay_paths: tuple[Path, ...]


def _usable(config: EvalConfig, skipped: Counter) -> Iterator[FrameReachability]:
    """Frames with ground truth; the others are tallied by reason."""
    for reachability in iter_reachability(config.openlanev2_root, config.ground_truth, config.data_dict):
        if reachability.skip_reason is not None:
            skipped[reachability.skip_reason] += 1
            continue
        yield reachability


def _frame_row(reachability: FrameReachability) -> dict:
    frame = reachability.frame
    return {
        "segment": frame.segment,
        "timestamp": frame.timestamp,
        "lanes": reachability.lane_count,
        "lane_ids": " ".join(frame.lanes[lane.index].lane_id for lane in reachability.reached),
        "speed_mps": round(reachability.speed, 4),
        "budget_m": round(reachability.budget, 4),
    }


def export_ground_truth(config: GroundTruthExportConfig) -> GroundTruthExport:
    """Write OUT/<timestamp>.png (0/255) for every usable frame, and an index (JSON and CSV)."""
    skipped: Counter = Counter()
    skipped_frames: list[dict] = []
    rows: list[dict] = []
    for reachability in iter_reachability(config.openlanev2_root, config.ground_truth, config.data_dict):
        frame = reachability.frame
        if reachability.skip_reason is not None:
            skipped[reachability.skip_reason] += 1
            skipped_frames.append(
                {"segment": frame.segment, "timestamp": frame.timestamp, "reason": reachability.skip_reason}
            )
            continue
        camera = render_camera(frame, config.size)
        mask = render_mask(reachability, camera, config.ground_truth.masks)
        report.write_png(config.out_dir / f"{frame.timestamp}.png", mask)
        rows.append({**_frame_row(reachability), "mask_pixels": int(np.count_nonzero(mask))})
    index_path = config.out_dir / "index.json"
    csv_path = config.out_dir / "index.csv"
    report.write_json(
        index_path,
        {
            "split": config.ground_truth.split,
            "size": list(config.size) if config.size else None,
            "frames": len(rows),
            "frames_multilane": sum(r["lanes"] >= config.ground_truth.multilane_min_lanes for r in rows),
            "skipped": sum(skipped.values()),
            "skipped_by_reason": dict(skipped),
            "frame_list": rows,
            "skipped_list": skipped_frames,
        },
    )
    report.write_csv(csv_path, rows)
    log.info(
        "wrote %d ground-truth masks to %s (%d frames skipped)",
        len(rows),
        config.out_dir,
        sum(skipped.values()),
    )
    return GroundTruthExport(len(rows), sum(skipped.values()), dict(skipped), index_path, csv_path)


def _predictions_from_dir(
    config: EvalConfig, skipped: Counter
) -> Iterator[tuple[FrameReachability, np.ndarray | None]]:
    assert config.predictions_dir is not None
    if not config.predictions_dir.is_dir():
        raise InputError(f"{config.predictions_dir}: predictions folder not found")
    for reachability in _usable(config, skipped):
        path = config.predictions_dir / f"{reachability.frame.timestamp}.png"
        if not path.is_file():
            yield reachability, None
            continue
        yield reachability, probabilities_from_png(report.read_probability_png(path))


def _predictions_from_checkpoint(
    config: EvalConfig, skipped: Counter
) -> Iterator[tuple[FrameReachability, np.ndarray | None]]:
    """Stream the frames' images through the model; the queue pairs outputs with frames."""
    from ghost_tasks.train.predict import predict_probabilities

    pending: deque[FrameReachability] = deque()

    def images() -> Iterator[np.ndarray]:
        for reachability in _usable(config, skipped):
            pending.append(reachability)
            yield openlanev2.read_rgb(config.openlanev2_root, reachability.frame)

    for probabilities in predict_probabilities(config.checkpoint, images(), config.device):
        yield pending.popleft(), np.asarray(probabilities, dtype=np.float32)


class _ExampleKeeper:
    """The k best and k worst frames seen so far, masks included, in bounded memory."""

    def __init__(self, count: int) -> None:
        self.count = count
        self._heaps: dict[str, list[tuple[float, int, report.Example, openlanev2.Frame]]] = {
            "best": [],
            "worst": [],
        }
        self._order = itertools.count()

    def offer(
        self, score: float, frame: openlanev2.Frame, make_example: Callable[[], report.Example]
    ) -> None:
        """Keep the frame if it ranks; `make_example` builds the (copied) masks only then."""
        for name, key in (("best", score), ("worst", -score)):
            heap = self._heaps[name]
            if self.count <= 0 or (len(heap) == self.count and key <= heap[0][0]):
                continue
            entry = (key, next(self._order), make_example(), frame)
            if len(heap) < self.count:
                heapq.heappush(heap, entry)
            else:
                heapq.heapreplace(heap, entry)

    def ranked(self, name: str, root: Path) -> list[report.Example]:
        """Best first (or worst first), with the camera image behind each when it is on disk."""
        entries = sorted(self._heaps[name], key=lambda entry: (-entry[0], entry[1]))
        return [_with_photo(root, example, frame) for _, _, example, frame in entries]


def _ground_truth_camera(config: EvalConfig, frame: openlanev2.Frame, probabilities: np.ndarray) -> Camera:
    prediction_size = (probabilities.shape[1], probabilities.shape[0])
    if config.size is not None and config.size != prediction_size:
        raise InputError(
            f"prediction for {frame.timestamp} is {prediction_size[0]}x{prediction_size[1]}, "
            f"not the requested --size {config.size[0]}x{config.size[1]}"
        )
    return render_camera(frame, prediction_size)


def _with_photo(root: Path, example: report.Example, frame: openlanev2.Frame) -> report.Example:
    if not (root / frame.image_path).is_file():
        return example
    return replace(example, image=openlanev2.read_rgb(root, frame))


@dataclass
class _Tally:
    scores: list[FrameScore] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)
    empty_ground_truth: int = 0
    skipped: Counter = field(default_factory=Counter)


def _score_frames(config: EvalConfig, tally: _Tally, keeper: _ExampleKeeper) -> None:
    stream = (
        _predictions_from_dir(config, tally.skipped)
        if config.predictions_dir is not None
        else _predictions_from_checkpoint(config, tally.skipped)
    )
    for reachability, probabilities in stream:
        frame = reachability.frame
        if probabilities is None:
            tally.missing.append(frame.timestamp)
            continue
        mask = render_mask(
            reachability, _ground_truth_camera(config, frame, probabilities), config.ground_truth.masks
        )
        tally.empty_ground_truth += int(not mask.any())
        score = soft_iou(binary_from_mask(mask), probabilities, config.both_empty_score)
        tally.scores.append(
            FrameScore(
                frame.segment,
                frame.timestamp,
                reachability.lane_count,
                reachability.speed,
                reachability.budget,
                score,
            )
        )
        keeper.offer(
            score, frame, functools.partial(_example, frame, score, reachability, mask, probabilities)
        )
    if tally.missing:
        log.warning(
            "%d frames have no prediction (first: %s); they are not scored",
            len(tally.missing),
            tally.missing[0],
        )


# The summary's figures a person reads first: the CLI prints them, the evaluate flows publish them.
HEADLINE = ("soft_iou", "soft_iou_multilane", "frames", "frames_multilane", "skipped", "missing_predictions")


def headline(summary: dict) -> dict:
    """The HEADLINE figures of an evaluation summary (None where a kind of evaluation has none)."""
    return {key: summary.get(key) for key in HEADLINE}


def evaluate(config: EvalConfig) -> EvalResult:
    """Soft IoU of predictions against OpenLaneV2 reachability ground truth, overall and multi-lane."""
    gt_config = config.ground_truth
    tally = _Tally()
    keeper = _ExampleKeeper(config.report_examples)
    _score_frames(config, tally, keeper)
    scores = tally.scores
    multilane = [s for s in scores if s.lane_count >= gt_config.multilane_min_lanes]
    summary = {
        "soft_iou": mean_or_none(s.soft_iou for s in scores),
        "soft_iou_multilane": mean_or_none(s.soft_iou for s in multilane),
        "frames": len(scores),
        "frames_multilane": len(multilane),
        "skipped": sum(tally.skipped.values()),
        "skipped_by_reason": dict(tally.skipped),
        "missing_predictions": len(tally.missing),
        "missing_prediction_timestamps": tally.missing,
        "frames_empty_ground_truth": tally.empty_ground_truth,
        "both_empty_score": config.both_empty_score,
        "multilane_min_lanes": gt_config.multilane_min_lanes,
        "split": gt_config.split,
        "source": str(config.predictions_dir or config.checkpoint),
        "ground_truth_config": asdict(gt_config),
    }
    log.info(
        "Soft IoU %s over %d frames; multi-lane %s over %d",
        summary["soft_iou"],
        len(scores),
        summary["soft_iou_multilane"],
        len(multilane),
    )
    if config.json_path is not None:
        report.write_json(config.json_path, summary)
    report_path, overlay_paths = None, []
    if config.report_dir is not None:
        best = keeper.ranked("best", config.openlanev2_root)
        worst = keeper.ranked("worst", config.openlanev2_root)
        overlay_paths = report.write_overlays(config.report_dir, best, worst)
        report_path = config.report_dir / "report.md"
        report.write_markdown(report_path, summary, best, worst)
        report.write_csv(config.report_dir / "per_frame.csv", [asdict(s) for s in scores])
    return EvalResult(
        soft_iou=summary["soft_iou"],
        soft_iou_multilane=summary["soft_iou_multilane"],
        frames=len(scores),
        frames_multilane=len(multilane),
        skipped=summary["skipped"],
        skipped_by_reason=dict(tally.skipped),
        missing_predictions=len(tally.missing),
        frames_empty_ground_truth=tally.empty_ground_truth,
        per_frame=tuple(scores),
        summary=summary,
        json_path=config.json_path,
        report_path=report_path,
        overlay_paths=tuple(overlay_paths),
    )


def _example(
    frame: openlanev2.Frame,
    score: float,
    reachability: FrameReachability,
    mask: np.ndarray,
    probabilities: np.ndarray,
) -> report.Example:
    """A report example (8-bit probabilities), built only for frames that rank best or worst."""
    probabilities_png = np.round(np.clip(probabilities, 0.0, 1.0) * 255).astype(np.uint8)
    return report.Example(
        frame.timestamp, frame.segment, score, reachability.lane_count, mask, probabilities_png, None
    )
