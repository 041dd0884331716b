"""One chunk, end to end in memory: keyframes -> SfM -> camera height -> masks -> QC.

This is the unit of work that flows fan out (one task per chunk) and that the CLI runs in a
loop; it reads frames from a local scratch folder and returns values, never writing the store.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ghost_tasks.camera_height import HeightEstimate, estimate_camera_height
from ghost_tasks.config import LabelConfig
from ghost_tasks.frames import Chunk
from ghost_tasks.keyframes import select_keyframes
from ghost_tasks.masks import FutureTrack, ends_below_view, future_track, render_trajectory_mask
from ghost_tasks.progress import Progress, ProgressEvent, Stage
from ghost_tasks.qc import classify_before_mask, classify_mask
from ghost_tasks.sfm import SfmFailure, SfmResult, SparseModel, reconstruct

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameLabel:
    frame_index: int
    status: str
    reason: str
    model_id: int | None
    camera_height: float | None  # model units of the frame's model
    mask: np.ndarray | None  # 0/255 uint8, frame size; only for status ok


@dataclass(frozen=True)
class ChunkLabels:
    chunk: Chunk
    labels: tuple[FrameLabel, ...]  # one per owned frame, in order
    sfm: SfmResult
    heights: dict[int, HeightEstimate]  # per model id
    keyframe_of: np.ndarray  # (stop - start,) keyframe frame index of each chunk frame
    stage_seconds: dict[str, float]  # wall time per stage, for benchmarks and UI artifacts


def label_chunk(
    frame_paths: list[Path],
    chunk: Chunk,
    num_video_frames: int,
    work_dir: Path,
    config: LabelConfig,
    progress: Progress | None = None,
) -> ChunkLabels:
    """Label the owned frames of `chunk`; `frame_paths[i]` is frame `chunk.start + i`.

    `progress` hears each stage as it starts (done 0 of total 1) and SfM's own counts
    (Stage.EXTRACT, MATCH, MAP) at least every 10 s, each with detail "chunk <index>"."""
    unit = f"chunk {chunk.chunk_index}"

    def notify(event: ProgressEvent) -> None:
        event = replace(event, detail=unit)
        if progress is None:
            logger.info("%s: %s", unit, event.stage.value)
        else:
            progress(event)

    stage_seconds: dict[str, float] = {}
    clock = {"stage": None, "since": time.perf_counter()}

    def report(stage: Stage) -> None:
        now = time.perf_counter()
        if clock["stage"] is not None:
            stage_seconds[clock["stage"].value] = now - clock["since"]
        clock["stage"], clock["since"] = stage, now
        notify(ProgressEvent(stage, 0, 1))

    frame_indices = list(range(chunk.start, chunk.stop))
    report(Stage.KEYFRAMES)
    keyframe_local = select_keyframes(frame_paths, frame_indices, config.keyframes)
    keyframe_of = np.arange(num_video_frames, dtype=np.int64)
    keyframe_of[chunk.start : chunk.stop] = keyframe_local
    keyframes = sorted(set(int(index) for index in keyframe_local))
    report(Stage.SFM)
    logger.info(
        "chunk %d: sfm on %d keyframes of %d frames", chunk.chunk_index, len(keyframes), len(frame_indices)
    )
    image_dir = frame_paths[0].parent
    names = [frame_paths[index - chunk.start].name for index in keyframes]
    sfm = _reconstruct(image_dir, names, work_dir, config, notify, chunk.chunk_index)
    report(Stage.HEIGHT)
    heights = _estimate_heights(sfm, config)
    sfm, heights = _remap_if_inconsistent(
        sfm, heights, image_dir, names, work_dir, config, notify, chunk.chunk_index
    )
    report(Stage.MASKS)
    labels = label_frames(
        range(chunk.own_start, chunk.own_stop), num_video_frames, keyframe_of, sfm.models, heights, config
    )
    report(Stage.DONE)
    return ChunkLabels(chunk, labels, sfm, heights, keyframe_local, stage_seconds)


def _reconstruct(
    image_dir: Path, names: list[str], work_dir: Path, config: LabelConfig, notify: Progress, chunk_index: int
) -> SfmResult:
    try:
        return reconstruct(image_dir, names, work_dir, config.sfm, notify)
    except SfmFailure as failure:
        # A chunk SfM cannot reconstruct still gets labels: every frame unregistered, with why.
        logger.warning("chunk %d: %s", chunk_index, failure)
        return SfmResult((), config.sfm.camera_model, (), (str(failure),))


def _estimate_heights(sfm: SfmResult, config: LabelConfig) -> dict[int, HeightEstimate]:
    return {model.model_id: estimate_camera_height(model, config.height) for model in sfm.models}


def _largest_model_spread(sfm: SfmResult, heights: dict[int, HeightEstimate]) -> float | None:
    return heights[sfm.models[0].model_id].spread if sfm.models else None


def _remap_if_inconsistent(
    sfm: SfmResult,
    heights: dict[int, HeightEstimate],
    image_dir: Path,
    names: list[str],
    work_dir: Path,
    config: LabelConfig,
    notify: Progress,
    chunk_index: int,
) -> tuple[SfmResult, dict[int, HeightEstimate]]:
    """Map once more, from the other initial pair, when the largest model's heights disagree.

    QC would null every frame of such a model (`QcConfig.max_height_spread`); a bent model is one
    outcome of a chaotic mapper, and another start usually is not bent (docs/labeling.md, issue 14)."""
    spread = _largest_model_spread(sfm, heights)
    if not config.sfm.remap_inconsistent or spread is None or spread <= config.qc.max_height_spread:
        return sfm, heights
    other = replace(config.sfm, relaxed_init_first=not config.sfm.relaxed_init_first)
    start = "relaxed" if other.relaxed_init_first else "default"
    logger.warning(
        "chunk %d: camera heights spread %.0f%% (limit %.0f%%): mapping again from the %s initial pair",
        chunk_index,
        100 * spread,
        100 * config.qc.max_height_spread,
        start,
    )
    remapped = _reconstruct(
        image_dir, names, work_dir / "remap", replace(config, sfm=other), notify, chunk_index
    )
    remapped_heights = _estimate_heights(remapped, config)
    remapped_spread = _largest_model_spread(remapped, remapped_heights)
    better = remapped_spread is not None and remapped_spread < spread
    note = (
        f"camera heights spread {spread:.1%} (limit {config.qc.max_height_spread:.0%}); "
        f"mapped again from the {start} initial pair: "
        + (f"spread {remapped_spread:.1%}" if remapped_spread is not None else "no model")
        + (", kept" if better else ", first model kept")
    )
    chosen, chosen_heights = (remapped, remapped_heights) if better else (sfm, heights)
    return replace(chosen, notes=chosen.notes + (note,)), chosen_heights


def label_frames(
    frame_indices: range,
    num_video_frames: int,
    keyframe_of: np.ndarray,
    models: tuple[SparseModel, ...],
    heights: dict[int, HeightEstimate],
    config: LabelConfig,
) -> tuple[FrameLabel, ...]:
    """Masks and QC alone, from given models and heights: one label per frame of `frame_indices`.

    `label_chunk` calls it with what SfM and the height step found; the accuracy sweep
    (benchmarks/label_sweep.py) calls it with true heights or true poses substituted, to measure
    how much of the error each step owns (issue 14). `keyframe_of` covers the whole video."""
    return tuple(
        _label_frame(frame_index, num_video_frames, keyframe_of, models, heights, config)
        for frame_index in frame_indices
    )


def _label_frame(
    frame_index: int,
    num_video_frames: int,
    keyframe_of: np.ndarray,
    models: tuple[SparseModel, ...],
    heights: dict[int, HeightEstimate],
    config: LabelConfig,
) -> FrameLabel:
    horizon = config.horizon_frames
    track, model = _best_track(frame_index, keyframe_of, models, horizon)
    height = heights[model.model_id] if model is not None else None
    camera_height = height.camera_height if height is not None else None
    spread = height.spread if height is not None else None
    status = classify_before_mask(
        frame_index, num_video_frames, horizon, track, camera_height, config.qc, height_spread=spread
    )
    mask = None
    if status is None:
        mask = render_trajectory_mask(track, camera_height, model, config.masks)
        status = classify_mask(frame_index, mask, ends_below_view(track, camera_height, model), config.qc)
    return FrameLabel(
        frame_index=frame_index,
        status=status.status,
        reason=status.reason,
        model_id=model.model_id if model is not None else None,
        camera_height=camera_height,
        mask=mask if status.status == "ok" else None,
    )


def _best_track(
    frame_index: int, keyframe_of: np.ndarray, models: tuple[SparseModel, ...], horizon: int
) -> tuple[FutureTrack | None, SparseModel | None]:
    """The frame's track in the model that registers most of its horizon (models may overlap)."""
    best: tuple[FutureTrack | None, SparseModel | None] = (None, None)
    for model in models:
        track = future_track(model, keyframe_of, frame_index, horizon)
        if track is not None and (best[0] is None or track.registered_fraction > best[0].registered_fraction):
            best = (track, model)
    return best
