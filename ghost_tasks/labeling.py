"""One unit, end to end in memory: keyframes -> SfM -> camera height -> masks -> QC.

This is the unit of work that flows fan out (one task per unit) and that the CLI runs in a
loop; it reads frames from a local scratch folder and returns values, never writing the store.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ghost_tasks import geometry
from ghost_tasks.camera_height import HeightEstimate, estimate_camera_height, height_spread
from ghost_tasks.config import LabelConfig, SfmConfig
from ghost_tasks.frames import WorkUnit
from ghost_tasks.keyframes import select_keyframes
from ghost_tasks.masks import FutureTrack, ends_below_view, future_track, render_trajectory_mask
from ghost_tasks.motion import ModelMotion, bottom_ray_slope, frame_motion, model_motion
from ghost_tasks.progress import Progress, ProgressEvent, Stage
from ghost_tasks.qc import FrameEvidence, classify_before_mask, classify_mask
from ghost_tasks.sfm import SfmFailure, SfmResult, SparseModel, reconstruct, remap_while_bent

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameLabel:
    frame_index: int
    status: str
    reason: str
    model_id: int | None
    camera_height: float | None  # model units of the frame's model
    mask: np.ndarray | None  # 0/255 uint8, frame size; only for status ok
    window_rule: str = ""  # the window rule that nulled it (qc.WINDOW_RULES), "" otherwise


@dataclass(frozen=True)
class UnitLabels:
    unit: WorkUnit
    labels: tuple[FrameLabel, ...]  # one per owned frame, in order
    sfm: SfmResult
    heights: dict[int, HeightEstimate]  # per model id
    keyframe_of: np.ndarray  # (stop - start,) keyframe frame index of each unit frame
    stage_seconds: dict[str, float]  # wall time per stage, for benchmarks and UI artifacts


def label_unit(
    frame_paths: list[Path],
    unit: WorkUnit,
    num_video_frames: int,
    work_dir: Path,
    config: LabelConfig,
    progress: Progress | None = None,
) -> UnitLabels:
    """Label the owned frames of `unit`; `frame_paths[i]` is frame `unit.start + i`.

    `progress` hears each stage as it starts (done 0 of total 1) and SfM's own counts
    (Stage.EXTRACT, MATCH, MAP) at least every 10 s, each with detail "unit <index>"."""
    detail = f"unit {unit.index}"
    stage_seconds: dict[str, float] = {}
    clock = {"stage": None, "since": time.perf_counter()}

    def notify(event: ProgressEvent) -> None:
        """Pass the event on; the first event of another stage (SfM's own ones too) starts its clock."""
        if event.stage is not clock["stage"]:
            now = time.perf_counter()
            if clock["stage"] is not None:
                key = clock["stage"].value  # a unit mapped again passes its stages again: summed
                stage_seconds[key] = stage_seconds.get(key, 0.0) + now - clock["since"]
            clock["stage"], clock["since"] = event.stage, now
        event = replace(event, detail=detail)
        if progress is None:
            logger.info("%s: %s", detail, event.stage.value)
        else:
            progress(event)

    def report(stage: Stage) -> None:
        notify(ProgressEvent(stage, 0, 1))

    frame_indices = list(range(unit.start, unit.stop))
    report(Stage.KEYFRAMES)
    keyframe_local = select_keyframes(frame_paths, frame_indices, config.keyframes)
    keyframe_of = np.arange(num_video_frames, dtype=np.int64)
    keyframe_of[unit.start : unit.stop] = keyframe_local
    keyframes = sorted(set(int(index) for index in keyframe_local))
    report(Stage.SFM)
    logger.info("unit %d: sfm on %d keyframes of %d frames", unit.index, len(keyframes), len(frame_indices))
    image_dir = frame_paths[0].parent
    names = [frame_paths[index - unit.start].name for index in keyframes]
    owned = range(unit.own_start, unit.own_stop)

    def attempt(sfm_config: SfmConfig, folder: Path, features: Path | None) -> _Mapping:
        if features is not None:
            report(Stage.SFM)  # mapping again
        sfm = _reconstruct(
            image_dir, names, folder, replace(config, sfm=sfm_config), notify, unit.index, features
        )
        report(Stage.HEIGHT)
        heights = _estimate_heights(sfm, config)
        report(Stage.MASKS)
        labels = label_frames(owned, num_video_frames, keyframe_of, sfm.models, heights, config)
        return _Mapping(sfm, heights, labels)

    first = attempt(config.sfm, work_dir, None)
    chosen = first
    if first.sfm.database is not None:  # features to map again from
        chosen, note = remap_while_bent(
            first,
            lambda retry, sfm_config: attempt(sfm_config, work_dir / f"remap{retry}", first.sfm.database),
            bent=lambda mapping: mapping.implausible,
            kept_by=lambda mapping: mapping.ok,
            frames=len(first.labels),
            config=first.sfm.config or config.sfm,  # a retry's settings made those features
            what=detail,
        )
        if note is not None:
            chosen = replace(chosen, sfm=replace(chosen.sfm, notes=chosen.sfm.notes + (note,)))
    report(Stage.DONE)
    return UnitLabels(unit, chosen.labels, chosen.sfm, chosen.heights, keyframe_local, stage_seconds)


def _reconstruct(
    image_dir: Path,
    names: list[str],
    work_dir: Path,
    config: LabelConfig,
    notify: Progress,
    unit_index: int,
    features: Path | None = None,
) -> SfmResult:
    try:
        return reconstruct(image_dir, names, work_dir, config.sfm, notify, features)
    except SfmFailure as failure:
        # A unit SfM cannot reconstruct still gets labels: every frame unregistered, with why.
        logger.warning("unit %d: %s", unit_index, failure)
        return SfmResult((), config.sfm.camera_model, (), (str(failure),))


def _estimate_heights(sfm: SfmResult, config: LabelConfig) -> dict[int, HeightEstimate]:
    return {model.model_id: estimate_camera_height(model, config.height) for model in sfm.models}


@dataclass(frozen=True, eq=False)
class _Mapping:
    """One mapping of a unit and the labels it gives."""

    sfm: SfmResult
    heights: dict[int, HeightEstimate]
    labels: tuple[FrameLabel, ...]

    @property
    def ok(self) -> int:
        return sum(label.status == "ok" for label in self.labels)

    @property
    def implausible(self) -> int:
        """Frames a forward dashcam could not have driven: the sign of a bent mapping."""
        return sum(label.window_rule != "" for label in self.labels)


def label_frames(
    frame_indices: range,
    num_video_frames: int,
    keyframe_of: np.ndarray,
    models: tuple[SparseModel, ...],
    heights: dict[int, HeightEstimate],
    config: LabelConfig,
) -> tuple[FrameLabel, ...]:
    """Masks and QC alone, from given models and heights: one label per frame of `frame_indices`.

    `label_unit` calls it with what SfM and the height step found; the accuracy sweep
    (benchmarks/label_sweep.py) calls it with true heights or true poses substituted, to measure
    how much of the error each step owns. `keyframe_of` covers the whole video."""
    motions = {model.model_id: _model_motion(model, heights[model.model_id], config) for model in models}
    slopes = {model.model_id: bottom_ray_slope(model.camera) for model in models}
    return tuple(
        _label_frame(frame_index, num_video_frames, keyframe_of, models, heights, motions, slopes, config)
        for frame_index in frame_indices
    )


def _model_motion(model: SparseModel, height: HeightEstimate, config: LabelConfig) -> ModelMotion | None:
    """The model's directions of travel, measured in its own units through its camera height."""
    if height.camera_height is None:
        return None
    scale = height.camera_height
    return model_motion(
        model.rotations,
        model.translations,
        chord=config.qc.travel_chord * scale,
        lever=config.qc.sideslip_lever * scale,
        noise_deg=config.qc.heading_noise_deg,
        min_radius=config.qc.min_turn_radius * scale,
    )


def _label_frame(
    frame_index: int,
    num_video_frames: int,
    keyframe_of: np.ndarray,
    models: tuple[SparseModel, ...],
    heights: dict[int, HeightEstimate],
    motions: dict[int, ModelMotion | None],
    slopes: dict[int, float],
    config: LabelConfig,
) -> FrameLabel:
    horizon = config.horizon_frames
    track, model = _best_track(frame_index, keyframe_of, models, horizon)
    height = heights[model.model_id] if model is not None else None
    camera_height = height.camera_height if height is not None else None
    evidence = FrameEvidence()
    if track is not None and camera_height is not None:
        evidence = _frame_evidence(
            track, model, height, motions[model.model_id], slopes[model.model_id], config
        )
    status = classify_before_mask(
        frame_index, num_video_frames, horizon, track, camera_height, config.qc, evidence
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
        window_rule=status.rule,
    )


def _frame_evidence(
    track: FutureTrack,
    model: SparseModel,
    height: HeightEstimate,
    motion: ModelMotion,
    bottom_slope: float,
    config: LabelConfig,
) -> FrameEvidence:
    """What the frame's own window says: its motion, and how its frames agree on the height."""
    camera_height = height.camera_height
    ground = geometry.ground_track(track.centers, track.downs, camera_height)
    frame_motion_ = frame_motion(
        motion,
        track.rows,
        model.frame_indices,
        ground @ track.rotation.T + track.translation,
        camera_height,
        bottom_slope,
        config.masks.width_factor * camera_height,
    )
    window = np.unique(model.frame_indices[track.rows])
    window_heights = np.array(
        [height.per_frame[int(frame)] for frame in window if int(frame) in height.per_frame]
    )
    return FrameEvidence(frame_motion_, height_spread(window_heights))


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
