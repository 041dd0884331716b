"""Sizes, the split by video, and the sample transform."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch

from ghost_tasks.config import parse_size
from ghost_tasks.errors import InputError
from ghost_tasks.train.data import (
    SIZE_MULTIPLE,
    ResizedSamples,
    open_training_data,
    photometric_jitter,
    split_by_video,
    to_model_input,
)
from tests.train.conftest import LABEL_VERSION, synthetic_frame


def test_training_sizes_are_the_size_parsers_multiples_of_32():
    def train_size(text):
        return parse_size(text, native=False, multiple_of=SIZE_MULTIPLE)

    assert train_size("1280x704") == (1280, 704)
    assert train_size(" 256X128 ") == (256, 128)
    for bad in ("1280", "axb", "1280x720", "0x64", "-32x64", "native"):
        with pytest.raises(InputError):
            train_size(bad)
    with pytest.raises(InputError, match="try 1280x704"):
        train_size("1280x710")
    assert parse_size("native") is None and parse_size("1280x720") == (1280, 720)  # labeling


def test_split_is_by_video_deterministic_and_never_empty():
    videos = [f"video-{i:03d}" for i in range(200)]
    split = split_by_video(videos, 0.1)
    assert not set(split.train) & set(split.val)
    assert set(split.train) | set(split.val) == set(videos)
    assert 5 <= len(split.val) <= 40
    # Stable: the same ids on the same side whatever the order, and as videos are added.
    assert split_by_video(list(reversed(videos)), 0.1) == split
    grown = split_by_video(videos + [f"new-{i}" for i in range(50)], 0.1)
    assert set(split.val) <= set(grown.val)
    two = split_by_video(["a", "b"], 0.1)
    assert len(two.train) == len(two.val) == 1 and not two.val_is_train
    assert split_by_video(["a", "a", "b"], 0.1) == two  # frames of a video count once


def test_val_fraction_zero_trains_on_every_video(caplog):
    with caplog.at_level(logging.WARNING):
        split = split_by_video(["b", "a", "c"], 0.0)
    assert split.train == split.val == ("a", "b", "c") and split.val_is_train
    assert "every video trains" in caplog.text


def test_single_video_validates_on_train_with_a_warning(caplog):
    with caplog.at_level(logging.WARNING):
        split = split_by_video(["only"] * 5, 0.1)
    assert split.train == split.val == ("only",) and split.val_is_train
    assert "optimistic" in caplog.text
    with pytest.raises(InputError):
        split_by_video([], 0.1)


def test_resized_samples_are_uint8_chw_with_soft_mask_edges():
    items = [(*synthetic_frame(i, 0), {"video_id": "v", "frame_index": i}) for i in range(2)]
    samples = ResizedSamples(items, (256, 128))
    image, mask = samples[1]
    assert image.dtype == mask.dtype == torch.uint8
    assert image.shape == (3, 128, 256) and mask.shape == (1, 128, 256)
    values = set(np.unique(mask.numpy()).tolist())
    assert {0, 255} <= values and len(values) > 2  # area-resampled edges carry in-between values


def test_model_input_is_imagenet_normalised_and_jitter_keeps_range():
    images = torch.full((2, 3, 4, 4), 255, dtype=torch.uint8)
    x = to_model_input(images, torch.device("cpu"))
    torch.testing.assert_close(
        x[0, :, 0, 0], (1 - torch.tensor((0.485, 0.456, 0.406))) / torch.tensor((0.229, 0.224, 0.225))
    )
    torch.manual_seed(0)
    jittered = photometric_jitter(torch.rand(4, 3, 8, 8), 0.2)
    assert jittered.min() >= 0 and jittered.max() <= 1


def test_store_data_is_split_by_video(store_uri):
    from storage import open_store

    data = open_training_data(open_store(store_uri), None, (256, 128), 0.1)
    assert data.label_version == LABEL_VERSION
    assert len(data.split.train) == len(data.split.val) == 1 and data.split.train != data.split.val
    assert len(data.train) == len(data.val) == 6
    with pytest.raises(InputError):
        open_training_data(open_store(store_uri), "no-such-version", (256, 128), 0.1)


def test_statuses_choose_the_frames_and_others_train_as_empty_masks(tmp_path):
    """TrainConfig.statuses: the paper keeps every non-null frame; a stationary one has no mask."""
    from storage import open_store
    from tests.evaluate.conftest import write_straight_store

    store = open_store(write_straight_store(str(tmp_path / "store"), tmp_path / "colmap", with_model=False))
    assert len(open_training_data(store, None, (160, 96), 0.1).train) == 10  # ok frames only
    data = open_training_data(store, None, (160, 96), 0.1, statuses=("ok", "null"))
    assert len(data.train) == 11
    masks = [data.train[index][1] for index in range(len(data.train))]
    assert sum(int(mask.max() == 0) for mask in masks) == 1  # the null frame: an empty target
