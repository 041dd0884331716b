"""Priors a trained model must beat, computed from its training store alone (never from the truth).

- **mean mask**: the pixel-wise mean of every `ok` label mask of the store, each resized to the
  truth size first: the best a network that ignores the image could learn from those labels.
- **straight ribbon**: the path of a car driving straight ahead along the camera's optical axis,
  drawn by the labels' own ribbon code (`masks.render_track_mask`) through the store's dominant
  camera (the SfM model that registered the most ok frames) at its median camera height. SfM
  heights are in each model's own units, so the prior is kept in camera heights: height 1,
  length = the median over ok frames of (path length over the horizon / camera height).
"""

from __future__ import annotations

import json
import logging
import tempfile
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ghost_tasks.camera import Camera
from ghost_tasks.config import FramesConfig, MaskConfig
from ghost_tasks.errors import InputError
from ghost_tasks.frames import resize
from ghost_tasks.masks import FutureTrack, future_track, render_track_mask

log = logging.getLogger(__name__)

Size = tuple[int, int]  # (width, height)


@dataclass(frozen=True)
class StraightRibbon:
    """The straight-ahead prior's parameters, all derived from the store."""

    camera: Camera  # the dominant model's camera at the store's frame size
    camera_from: str  # "<video>/<model name>" it came from
    length_heights: float  # median future path length over ok frames, in camera heights
    frames_measured: int  # ok frames whose path length was measured
    horizon_frames: int  # the label version's horizon (fps x horizon seconds)
    masks: MaskConfig  # the label version's ribbon settings (width, near plane, step)


@dataclass(frozen=True)
class StoreBaselines:
    store: str
    label_version: str
    mean_masks: dict[Size, np.ndarray]  # float32 [0, 1] per truth size
    masks_averaged: int
    ribbon_masks: dict[Size, np.ndarray]  # float32 {0, 1} per truth size; empty without a ribbon
    ribbon: StraightRibbon | None
    ribbon_missing_reason: str | None  # why there is no straight ribbon (no readable SfM model)

    def describe(self) -> dict[str, dict[str, Any]]:
        """What the JSON says about where each prior came from."""
        ribbon: dict[str, Any] = {"reason": self.ribbon_missing_reason}
        if self.ribbon is not None:
            ribbon = {
                "camera": {
                    "model": self.ribbon.camera.model,
                    "width": self.ribbon.camera.width,
                    "height": self.ribbon.camera.height,
                    "params": list(self.ribbon.camera.params),
                },
                "camera_from": self.ribbon.camera_from,
                "length_camera_heights": self.ribbon.length_heights,
                "frames_measured": self.ribbon.frames_measured,
                "horizon_frames": self.ribbon.horizon_frames,
            }
        common = {"store": self.store, "label_version": self.label_version}
        return {
            "mean_mask": {**common, "masks_averaged": self.masks_averaged},
            "straight_ribbon": {**common, **ribbon},
        }


def store_baselines(store_uri: str, label_version: str | None, sizes: Iterable[Size]) -> StoreBaselines:
    """Both priors of the store's ok labels at every requested (width, height)."""
    from storage import open_store

    try:
        store = open_store(store_uri)
    except (FileNotFoundError, NotADirectoryError, ValueError) as error:
        raise InputError(f"cannot open store {store_uri}: {error}") from error
    version = label_version or store.latest_version()
    if version is None:
        raise InputError(f"store {store_uri} has no complete label version: no baselines")
    sizes = sorted(set(sizes))
    labels = store.labels(version)
    ok = [
        (video, int(frame))
        for video, frame, status, has_mask in zip(
            *(labels[name].to_pylist() for name in ("video_id", "frame_index", "status", "has_mask"))
        )
        if status == "ok" and has_mask
    ]
    if not ok:
        raise InputError(
            f"store {store_uri} has no ok label masks at version {version}: no mean-mask baseline"
        )
    mean_masks = _mean_masks(store, version, ok, sizes)
    ribbon, reason = _straight_ribbon(store, version, ok)
    ribbon_masks = {} if ribbon is None else {size: _draw_ribbon(ribbon, size) for size in sizes}
    log.info(
        "baselines from %s (%s): mean of %d masks; straight ribbon %s",
        store_uri,
        version,
        len(ok),
        f"{ribbon.length_heights:.2f} heights long" if ribbon else f"missing ({reason})",
    )
    return StoreBaselines(store_uri, version, mean_masks, len(ok), ribbon_masks, ribbon, reason)


def _mean_masks(
    store: Any, version: str, ok: list[tuple[str, int]], sizes: list[Size]
) -> dict[Size, np.ndarray]:
    sums = {size: np.zeros((size[1], size[0]), np.float64) for size in sizes}
    for video, frame in ok:
        data = store.read_mask(video, version, frame)
        mask = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise InputError(f"store mask of {video} frame {frame} is not a readable PNG")
        probability = mask.astype(np.float32) / 255.0
        for size, total in sums.items():
            total += resize(probability, size)
    return {size: (total / len(ok)).astype(np.float32) for size, total in sums.items()}


def _label_settings(store: Any, version: str) -> tuple[int, MaskConfig]:
    """Horizon frames and ribbon settings of the version (defaults for a config without them)."""
    config = store.label_config(version)
    frames, masks = config.get("frames", {}), config.get("masks", {})
    if "fps" not in frames or "horizon_seconds" not in masks:
        log.warning("label version %s records no fps/horizon; using the labeling defaults", version)
    known = {field.name for field in fields(MaskConfig)}
    mask_config = MaskConfig(**{key: value for key, value in masks.items() if key in known})
    fps = float(frames.get("fps", FramesConfig.fps))
    return round(mask_config.horizon_seconds * fps), mask_config


def _straight_ribbon(
    store: Any, version: str, ok: list[tuple[str, int]]
) -> tuple[StraightRibbon | None, str | None]:
    """Median path length in camera heights over ok frames, and the camera of the busiest model."""
    from ghost_tasks.sfm.types import to_sparse_model

    horizon, mask_config = _label_settings(store, version)
    ok_frames: dict[str, set[int]] = {}
    for video, frame in ok:
        ok_frames.setdefault(video, set()).add(frame)
    lengths: dict[tuple[str, int], float] = {}
    frames_per_model: Counter = Counter()
    cameras: dict[str, Camera] = {}
    unreadable = 0
    for video in sorted(ok_frames):
        heights = store.label_summary(video, version).get("camera_heights", {})
        keyframe_of = _keyframes(store, video, version)
        for name, files in sorted(store.models(video, version).items()):
            unit, _, model_id = name.partition("-")
            height = heights.get(f"{unit}/{model_id}")
            model = _read_model(files, to_sparse_model)
            if model is None:
                unreadable += 1
                continue
            if not height or height <= 0:
                continue
            for frame in sorted(ok_frames[video]):
                if (video, frame) in lengths or frame >= len(keyframe_of):
                    continue
                track = future_track(model, keyframe_of, frame, horizon)
                if track is None:
                    continue
                lengths[(video, frame)] = track.travel / height
                frames_per_model[f"{video}/{name}"] += 1
                cameras[f"{video}/{name}"] = model.camera
    if not lengths:
        reason = f"no readable SfM model with a camera height in store {store.uri}"
        return None, reason + (f" ({unreadable} unreadable)" if unreadable else "")
    busiest, _ = max(frames_per_model.items(), key=lambda item: (item[1], item[0]))
    ribbon = StraightRibbon(
        cameras[busiest],
        busiest,
        float(np.median(list(lengths.values()))),
        len(lengths),
        horizon,
        mask_config,
    )
    return ribbon, None


def _keyframes(store: Any, video: str, version: str) -> np.ndarray:
    """keyframe_of[f]: the frame whose pose frame f shares (labels record it in `extra`)."""
    rows = store.label_rows(video, version)
    frames = rows["frame_index"].to_pylist()
    keyframe_of = np.arange(max(frames) + 1, dtype=np.int64)
    for frame, extra in zip(frames, rows["extra"].to_pylist()):
        keyframe = json.loads(extra or "{}").get("keyframe")
        if keyframe is not None:
            keyframe_of[frame] = int(keyframe)
    return keyframe_of


def _read_model(files: dict[str, bytes], to_sparse_model: Any) -> Any:
    """A stored COLMAP model as a SparseModel, or None when its files are not a readable model."""
    import pycolmap

    with tempfile.TemporaryDirectory(prefix="ghost-model-") as folder:
        for filename, data in files.items():
            (Path(folder) / Path(filename).name).write_bytes(data)
        try:
            reconstruction = pycolmap.Reconstruction(folder)
            if reconstruction.num_reg_images() == 0:
                return None
            return to_sparse_model(reconstruction, 0)
        except Exception as error:
            log.warning(
                "stored SfM model unreadable (%s); left out of the straight ribbon",
                str(error).splitlines()[0],
            )
            return None


def _draw_ribbon(ribbon: StraightRibbon, size: Size) -> np.ndarray:
    """The straight path through the camera resized to `size`, as the labels would draw it."""
    steps = np.linspace(0.0, ribbon.length_heights, ribbon.horizon_frames + 1)
    track = FutureTrack(
        frame_index=0,
        model_id=0,
        rotation=np.eye(3),
        translation=np.zeros(3),
        centers=np.stack([np.zeros_like(steps), np.zeros_like(steps), steps], axis=1),
        registered_fraction=1.0,
        travel=ribbon.length_heights,
    )
    mask = render_track_mask(track, 1.0, ribbon.camera.scaled(*size), ribbon.masks)
    return (mask > 0).astype(np.float32)
