"""Write a synthetic clip folder: video.mp4, poses.txt, truth.json and masks/<frame>.png.

The folder is assembled beside its destination and renamed into place at the end, so a crash
never leaves a half-written clip that looks complete (truth.json is the last file written).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import shutil
import tempfile
import uuid
from pathlib import Path

import cv2
import numpy as np

from ghost_tasks.errors import InputError
from ghost_tasks.synth.config import SynthConfig, SynthTruth
from ghost_tasks.synth.kinematics import plan_clip
from ghost_tasks.synth.render import render_clip
from ghost_tasks.synth.truth import truth_masks

logger = logging.getLogger(__name__)

VIDEO_NAME = "video.mp4"
POSES_NAME = "poses.txt"
TRUTH_NAME = "truth.json"
MASKS_DIR = "masks"


def write_synthetic_clip(out_dir: str | os.PathLike[str], config: SynthConfig, progress: bool = True) -> Path:
    """Render `config` into the folder `out_dir` and return its path.

    An existing synthetic clip there is replaced; any other non-empty folder is refused.
    """
    out = Path(out_dir)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / TRUTH_NAME).is_file())):
        raise InputError(f"{out} exists and is not a synthetic clip; choose another output folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        truth = plan_clip(config)
        _write_video(staging / VIDEO_NAME, config, truth, progress)
        _write_masks(staging / MASKS_DIR, truth)
        np.savetxt(staging / POSES_NAME, truth.camera_to_world().reshape(-1, 12), fmt="%.9e")
        (staging / TRUTH_NAME).write_text(json.dumps(_truth_record(config, truth), indent=2) + "\n")
        _swap_into_place(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    logger.info("wrote %d frames to %s", truth.num_frames, out)
    return out


def _write_video(path: Path, config: SynthConfig, truth: SynthTruth, progress: bool) -> None:
    from tqdm import tqdm

    fourcc = cv2.VideoWriter_fourcc(*"mp4v")
    writer = cv2.VideoWriter(str(path), fourcc, config.fps, (config.width, config.height))
    if not writer.isOpened():
        raise InputError(f"cannot open an mp4v video writer for {path} (OpenCV built without FFmpeg?)")
    try:
        frames = render_clip(config)
        for frame in tqdm(frames, total=truth.num_frames, desc="synth", unit="frame", disable=not progress):
            writer.write(frame)
    finally:
        writer.release()


def _write_masks(folder: Path, truth: SynthTruth) -> None:
    folder.mkdir()
    masks = truth_masks(
        truth.rotations, truth.translations, truth.camera, truth.camera_height, truth.horizon_frames
    )
    for index, mask in masks:
        if not cv2.imwrite(str(folder / f"{index:06d}.png"), mask):
            raise InputError(f"cannot write {folder / f'{index:06d}.png'}")


def _truth_record(config: SynthConfig, truth: SynthTruth) -> dict:
    return {
        "fps": config.fps,
        "width": config.width,
        "height": config.height,
        "camera": {"model": truth.camera.model, "params": list(truth.camera.params)},
        "camera_height": truth.camera_height,
        "num_frames": truth.num_frames,
        "horizon_frames": truth.horizon_frames,
        "stop": list(truth.stop) if truth.stop else None,
        "config": dataclasses.asdict(config),
        "vehicle": {
            "arclength_m": truth.arclength.tolist(),
            "speed_m_s": truth.speed.tolist(),
            "steering_rad": truth.steering.tolist(),
            "yaw_rad": truth.yaw.tolist(),
        },
    }


def _swap_into_place(staging: Path, out: Path) -> None:
    """Rename the finished folder to `out`, moving an older clip aside first."""
    if not out.exists():
        os.replace(staging, out)
        return
    retired = out.with_name(f".{out.name}.{uuid.uuid4().hex[:8]}.old")
    os.replace(out, retired)
    os.replace(staging, out)
    shutil.rmtree(retired, ignore_errors=True)
