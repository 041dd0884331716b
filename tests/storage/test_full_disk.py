"""A disk that fills up mid-write: one clear error, nothing half-written, a re-run completes.

The small disks are real tmpfs mounts with a size limit (the suite runs as root, as CI does);
a failing mount fails the test with its reason rather than skipping it.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

import storage
from ghost_tasks.errors import StorageFull
from storage.maintenance import gc, info, verify
from storage.names import TEMP_TAG
from tests.storage.synthetic import VERSION, SyntheticVideo, write_video

# 320x240 random frames: ~230 KB each as PNG, so a 1 MiB disk fills within the first shard.
VIDEO = SyntheticVideo("full-disk", shards=3, frames_per_shard=5, height=240, width=320)


@pytest.fixture
def small_disk(tmp_path):
    mount_point = tmp_path / "disk"
    mount_point.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount_point)], capture_output=True, text=True
    )
    assert done.returncode == 0, f"cannot mount a small tmpfs (the test needs root, as CI has): {done.stderr}"
    yield mount_point
    subprocess.run(["umount", "-l", str(mount_point)], check=False)


def grow(mount_point: Path, size: str) -> None:
    subprocess.run(["mount", "-o", f"remount,size={size}", str(mount_point)], check=True)


def test_a_full_store_disk_says_where_and_how_much_and_a_rerun_completes(small_disk):
    store = storage.open_store(str(small_disk / "store"))
    with pytest.raises(
        StorageFull, match=rf"no space left on the disk of {small_disk}.*needs [0-9,]+ bytes, [0-9,]+ free"
    ):
        write_video(store, VIDEO)
    assert verify(store) == []
    assert not [
        entry.path for entry in store.backend.list_files() if TEMP_TAG in entry.path
    ]  # no half-written file
    assert store.videos() == []  # nothing committed

    grow(small_disk, "64m")
    write_video(store, VIDEO)
    assert verify(store) == []
    assert store.labels(VERSION)["frame_index"].to_pylist() == list(range(VIDEO.num_frames))
    gc(store, older_than_s=0)
    assert verify(store) == [] and info(store)["orphan_files"] == 0


def test_a_full_scratch_disk_is_refused_before_sfm(small_disk, tmp_path, monkeypatch):
    import tempfile

    from ghost_tasks import labeling, pipeline
    from tests.noise_video import ingested_noise_video

    store_uri, config, ingest = ingested_noise_video(tmp_path, 30, (320, 240))
    monkeypatch.setattr(tempfile, "tempdir", str(small_disk))
    calls = []
    monkeypatch.setattr(labeling, "label_unit", lambda *args, **kwargs: calls.append(args))
    with pytest.raises(
        StorageFull, match=rf"no space left for scratch in {small_disk}: unit 0 .* needs about [0-9,]+ bytes"
    ):
        pipeline.label_unit(store_uri, ingest.video_id, ingest.units[0], ingest.num_frames, config)
    assert calls == [] and list(small_disk.iterdir()) == []  # refused before any scratch was written


def test_units_side_by_side_count_each_others_scratch(small_disk, tmp_path, monkeypatch):
    import tempfile

    from ghost_tasks import pipeline
    from tests.noise_video import ingested_noise_video

    store_uri, config, ingest = ingested_noise_video(tmp_path, 30, (320, 240))
    [shard] = ingest.units
    store = storage.open_store(store_uri)
    one_unit = (
        store.frame_bytes(ingest.video_id, shard.start, shard.stop)
        + 30 * pipeline.SFM_SCRATCH_BYTES_PER_FRAME
    )
    grow(small_disk, f"{int(1.5 * one_unit) // 1024}k")  # room for one unit's scratch, not for two
    monkeypatch.setattr(tempfile, "tempdir", str(small_disk))
    labeled = []
    monkeypatch.setattr(pipeline, "_label_unit", lambda *args: labeled.append(args) or "labeled")
    label = pipeline.label_unit
    assert label(store_uri, ingest.video_id, shard, ingest.num_frames, config, units_at_once=1) == "labeled"
    with pytest.raises(StorageFull, match=r"with 2 units side by side, [0-9,]+ free .*--workers"):
        label(store_uri, ingest.video_id, shard, ingest.num_frames, config, units_at_once=2)
    assert len(labeled) == 1
