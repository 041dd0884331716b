"""Flow parameters as pydantic models: JSON in the UI and prefect.yaml, a LabelConfig inside.

Prefect parameters must be JSON-able, so flows take these plain settings and build the
frozen `LabelConfig` themselves, through the same mapping the `ghost label` flags use.
"""

from __future__ import annotations

import argparse
import os
from typing import Literal

from pydantic import BaseModel, Field

from ghost_tasks.config import CAMERA_MODEL_CHOICES, FramesConfig, LabelConfig

CameraModel = Literal[CAMERA_MODEL_CHOICES]  # type: ignore[valid-type]  # the CLI's list, one source


class LabelSettings(BaseModel):
    """What `ghost label` takes as flags; any change here makes a new label version."""

    size: str = Field("1280x720", description="WxH box to fit frames in, or 'native'")
    fps: float = Field(10.0, description="sampling rate (paper: 10 fps)")
    source_fps: float = Field(10.0, description="frame rate of image folders")
    chunk_frames: int = Field(FramesConfig.chunk_frames, description="frames each SfM work unit labels (docs/labeling.md)")
    frame_format: Literal["jpeg", "png"] = Field(FramesConfig.image_format, description="how frames are stored")
    mapper: Literal["incremental", "global"] = Field("incremental", description="COLMAP mapper; global = GLOMAP")
    camera_model: CameraModel = Field("auto", description="COLMAP camera model")
    intrinsics: str | None = Field(None, description="known camera params in COLMAP order, e.g. fx,fy,cx,cy")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="SfM device")
    threads: int | None = Field(None, description="COLMAP threads per chunk (default: cores / max_workers)")

    def to_config(self) -> LabelConfig:
        from ghost_tasks.cli.label import config_from_args

        return config_from_args(argparse.Namespace(**self.model_dump()))


class Execution(BaseModel):
    """Where tasks run and how many at once; none of this changes the labels."""

    runner: Literal["threads", "dask", "ray"] = Field("threads", description="task runner")
    address: str | None = Field(None, description="dask scheduler (tcp://host:8786) or ray address; none: a local cluster")
    max_workers: int = Field(2, ge=1, description="concurrent tasks (threads, or local cluster workers)")
    reuse_staged: bool = Field(True, description="reuse chunks an earlier run staged in the store (checked intact there)")

    def colmap_threads(self, labeling: LabelSettings) -> int | None:
        """Split this machine's cores between concurrent chunks; remote workers use their own."""
        if labeling.threads or self.runner != "threads":
            return labeling.threads
        return max(1, (os.cpu_count() or 1) // self.max_workers)
