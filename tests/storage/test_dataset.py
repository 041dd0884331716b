"""The torch Dataset: random access to (image, mask, meta), safe across DataLoader workers."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

import storage
from ghost_tasks.errors import InputError
from tests.storage.synthetic import VERSION, SyntheticVideo, write_video


@pytest.fixture
def labelled(tmp_path):
    store = storage.open_store(tmp_path / "store")
    videos = [SyntheticVideo("a"), SyntheticVideo("b", shards=2)]
    for video in videos:
        write_video(store, video)
    return store, {video.video_id: video for video in videos}


def test_items_match_what_was_written(labelled):
    store, videos = labelled
    dataset = storage.torch_dataset(store)
    expected = sum(video.status(i) == "ok" for video in videos.values() for i in range(video.num_frames))
    assert len(dataset) == expected
    for index in (0, len(dataset) // 2, len(dataset) - 1):
        image, mask, meta = dataset[index]
        video = videos[meta["video_id"]]
        assert image.dtype == np.uint8 and image.shape == (video.height, video.width, 3)
        np.testing.assert_array_equal(image, video.image(meta["frame_index"]))
        np.testing.assert_array_equal(mask, video.mask(meta["frame_index"]))
        assert meta["status"] == "ok" and meta["label_version"] == VERSION


def test_filters(labelled):
    store, videos = labelled
    a = next(video for video in videos.values() if video.name == "a")
    everything = storage.torch_dataset(store, version=VERSION, videos=[a.video_id], statuses=None)
    assert len(everything) == a.num_frames
    image, mask, meta = everything[3]
    assert meta["status"] == "null" and not mask.any() and np.isnan(meta["camera_height"])
    with pytest.raises(InputError, match="has no video"):
        storage.torch_dataset(store, videos=["nope-0000000000000000"])


def test_dataloader_with_two_workers(labelled):
    store, videos = labelled
    dataset = storage.torch_dataset(store)
    assert pickle.loads(pickle.dumps(dataset))._store is None, "workers must open their own store"
    loader = torch.utils.data.DataLoader(
        dataset, batch_size=4, shuffle=True, num_workers=2, generator=torch.Generator().manual_seed(0)
    )
    seen = []
    for images, masks, meta in loader:
        assert images.shape[1:] == (12, 16, 3) and masks.shape[1:] == (12, 16)
        for image, mask, video_id, frame_index in zip(
            images, masks, meta["video_id"], meta["frame_index"].tolist()
        ):
            np.testing.assert_array_equal(image.numpy(), videos[video_id].image(frame_index))
            np.testing.assert_array_equal(mask.numpy(), videos[video_id].mask(frame_index))
            seen.append((video_id, frame_index))
    assert len(seen) == len(set(seen)) == len(dataset)
