"""verify finds damage, gc removes only what no manifest references, and the `ghost store` CLI."""

from __future__ import annotations

import os
import time

import pytest

import storage
from ghost_cli import main as ghost
from storage.maintenance import gc, info, verify
from storage.schema import LabelRow
from tests.storage.synthetic import VERSION, SyntheticVideo, frame_rows, label_rows, png, write_video


def committed_store(path):
    store = storage.open_store(path)
    write_video(store, SyntheticVideo("a"))
    return store


def test_verify_clean_store(tmp_path):
    assert verify(committed_store(tmp_path / "store")) == []


@pytest.mark.parametrize("damage", ["delete", "truncate", "flip"])
def test_verify_finds_damaged_shards(tmp_path, damage):
    root = tmp_path / "store"
    store = committed_store(root)
    shard = sorted((root / "labels" / VERSION).rglob("*.parquet"))[1]
    data = shard.read_bytes()
    if damage == "delete":
        shard.unlink()
    elif damage == "truncate":
        shard.write_bytes(data[: len(data) // 2])
    else:  # same size, one byte changed inside a PNG: only the checksum can tell
        middle = len(data) // 2
        shard.write_bytes(data[:middle] + bytes([data[middle] ^ 1]) + data[middle + 1 :])
    problems = verify(storage.open_store(root))
    assert problems and all(shard.name in problem for problem in problems)
    expected = {"delete": "missing", "truncate": "bytes", "flip": "checksum"}[damage]
    assert any(expected in problem for problem in problems)
    assert ghost(["store", "verify", "--store", str(root)]) == 1
    del store


def test_gc_removes_orphans_and_temps_only(tmp_path):
    root = tmp_path / "store"
    store = committed_store(root)
    before = sorted(p for p in root.rglob("*") if p.is_file())
    video = SyntheticVideo("crashed")
    orphan_frames = store.write_frame_shard(video.video_id, 0, frame_rows(video, 0))
    orphan_labels = store.write_unit_labels(
        SyntheticVideo("a").video_id, VERSION, 7, label_rows(video, 0), {7: {"cameras.bin": b"x"}}
    )
    temp = root / "manifests" / "frames" / f"{video.video_id}.json.tmp-123-abcd"
    temp.write_bytes(b"{half")
    assert gc(store) == [], "young files may belong to a live writer"
    removed = gc(store, older_than_s=0)
    assert len(removed) == 4  # frames shard, labels shard, models shard, temp manifest
    assert orphan_frames in removed and orphan_labels in removed
    assert sorted(p for p in root.rglob("*") if p.is_file()) == before
    assert verify(store) == []
    assert storage.open_store(root).labels().num_rows == SyntheticVideo("a").num_frames


def test_gc_age_threshold(tmp_path):
    root = tmp_path / "store"
    store = committed_store(root)
    video = SyntheticVideo("old")
    orphan = store.write_frame_shard(video.video_id, 0, frame_rows(video, 0))
    path = orphan[len("file://") :]
    old = time.time() - 7200
    os.utime(path, (old, old))
    assert gc(store, older_than_s=3600) == [orphan]


def test_cli_info_verify_gc(tmp_path, capsys, monkeypatch):
    root = tmp_path / "store"
    committed_store(root)
    monkeypatch.setenv("GHOST_STORE", str(root))
    assert ghost(["store", "info"]) == 0
    out = capsys.readouterr().out
    assert "videos    1" in out and "frames    15" in out and VERSION in out and "complete" in out
    assert ghost(["store", "verify"]) == 0
    assert "OK" in capsys.readouterr().out
    assert ghost(["store", "gc", "--older-than", "0"]) == 0
    assert "removed 0 file(s)" in capsys.readouterr().out
    assert ghost(["store", "info", "--store", "nosuchfs://x/y"]) == 2


def test_info_yield_counts_only_frames_with_a_future(tmp_path):
    store = storage.open_store(tmp_path / "store")
    video_id = "clip-0123456789abcdef"
    video = SyntheticVideo("y")
    rows = [{"frame_index": i, "timestamp_s": i / 10, "image": png(video.image(i))} for i in range(5)]
    store.commit_frames(video_id, {"num_frames": 5}, [store.write_frame_shard(video_id, 0, rows)])
    statuses = ["ok", "ok", "null", "no_future", "no_future"]
    labels = [LabelRow(frame_index=i, timestamp_s=i / 10, status=status) for i, status in enumerate(statuses)]
    shard = store.write_unit_labels(video_id, VERSION, 0, labels, {})
    store.commit_labels(video_id, VERSION, {}, {}, [shard])
    (version,) = info(store)["label_versions"]
    assert version["yield"] == pytest.approx(2 / 3)
