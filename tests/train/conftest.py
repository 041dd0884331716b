"""Fixtures: a tiny store of synthetic road clips, written through storage's writer API."""

from __future__ import annotations

import os

import pytest
import torch

from ghost_tasks.train.synthetic import road_sample, write_synthetic_store

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing here may download weights
# One thread: on a shared 2-core machine, two OpenMP threads spin against other jobs and ran
# the tiny training 5x slower.
torch.set_num_threads(1)

FRAME_SIZE = (320, 160)  # stored frames (width, height); training resizes to 256x128
LABEL_VERSION = "test-v1"


def synthetic_frame(index: int, seed: int, size: tuple[int, int] = FRAME_SIZE):
    return road_sample(index, seed, size)


@pytest.fixture(scope="session")
def store_uri(tmp_path_factory) -> str:
    """Two 6-frame videos: enough for a split by video and a few batches."""
    return write_synthetic_store(
        str(tmp_path_factory.mktemp("store")), {"clip-a": 6, "clip-b": 6}, FRAME_SIZE, LABEL_VERSION
    )
