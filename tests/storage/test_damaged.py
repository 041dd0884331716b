"""Damaged shards: caught by verify, and readers name the shard or skip when asked.

One flipped byte inside a stored image is the case that matters: the Parquet file still parses,
so only the per-page CRC stops it from decoding as a silently wrong frame or mask.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import storage
from ghost_cli import main
from ghost_tasks.errors import InputError
from storage.maintenance import verify
from tests.storage.synthetic import VERSION, SyntheticVideo, png, write_video

VIDEO = SyntheticVideo("damaged", shards=2, frames_per_shard=6, height=24, width=32)


def flip_byte_inside(path: Path, blob: bytes) -> None:
    data = bytearray(path.read_bytes())
    offset = data.find(blob)
    assert offset >= 0, "the blob is stored verbatim (uncompressed pages)"
    data[offset + len(blob) // 2] ^= 0x40
    path.write_bytes(bytes(data))


@pytest.fixture
def store(tmp_path):
    opened = storage.open_store(str(tmp_path / "store"))
    write_video(opened, VIDEO)
    return opened


def shard_of(store, tree: str, shard: int) -> Path:
    [path] = Path(store.backend.root, tree).rglob(f"{shard:06d}-*.parquet")
    return path


def test_a_flipped_byte_in_a_mask_is_caught_everywhere(store, tmp_path, capsys):
    frame = 0  # status ok, shard 0
    shard = shard_of(store, "labels", 0)
    flip_byte_inside(shard, png(VIDEO.mask(frame)))
    assert any(shard.name in problem and "checksum" in problem for problem in verify(store))

    reopened = storage.open_store(store.uri)  # a fresh reader: nothing cached from before
    dataset = storage.torch_dataset(reopened, VERSION)
    position = [ref.frame_index for ref in dataset.frames].index(frame)
    with pytest.raises(InputError, match=rf"frame {frame}: corrupt shard .*{shard.name}"):
        dataset[position]
    skipping = storage.torch_dataset(reopened, VERSION, skip_damaged=True)
    image, mask, meta = skipping[position]
    assert meta["frame_index"] != frame and image.shape == (VIDEO.height, VIDEO.width, 3)

    assert main(["export", "--store", store.uri, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert shard.name in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main(["export", "--store", store.uri, "--out", str(tmp_path / "skip"), "--skip-damaged"]) == 0
    exported = sorted(path.stem for path in (tmp_path / "skip" / VIDEO.video_id / "masks").glob("*.png"))
    ok_frames = [i for i in range(VIDEO.num_frames) if VIDEO.status(i) == "ok" and i != frame]
    assert exported == [f"{i:06d}" for i in ok_frames]
    assert (tmp_path / "skip" / "damaged.txt").read_text().startswith(f"{VIDEO.video_id} {frame} ")


def test_a_flipped_byte_in_a_frame_names_its_shard(store):
    frame = 8  # status ok, shard 1
    shard = shard_of(store, "frames", 1)
    flip_byte_inside(shard, png(VIDEO.image(frame)))
    dataset = storage.torch_dataset(storage.open_store(store.uri), VERSION)
    position = [ref.frame_index for ref in dataset.frames].index(frame)
    with pytest.raises(InputError, match=rf"corrupt shard .*{shard.name}"):
        dataset[position]
    intact = [i for i, ref in enumerate(dataset.frames) if ref.frame_index < 6]
    assert all(np.asarray(dataset[i][0]).any() for i in intact)  # other shards read fine
