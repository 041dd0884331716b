"""The store decides which shards are done: staged shards found, checked, or refused."""

from __future__ import annotations

import os
import time

import pytest

import storage
from ghost_tasks.errors import InputError
from storage.names import GC_GRACE_S, resolve_store_uri
from tests.storage.synthetic import VERSION, SyntheticVideo, label_rows, model_files

VIDEO = SyntheticVideo("staged")
BOUNDS = [1, 5, 10, 10]
META = {"bounds": BOUNDS, "outcome": {"counts": {"ok": 4}, "camera_model": "PINHOLE"}}


def stage(store, shard: int = 1, meta: dict | None = META) -> str:
    return store.write_unit_labels(
        VIDEO.video_id, VERSION, shard, label_rows(VIDEO, shard), model_files(shard), meta
    )


def local_path(uri: str) -> str:
    return uri[len("file://") :]


@pytest.mark.parametrize("kind", ["local", "memory"])
def test_an_intact_staged_shard_is_found_with_its_meta(kind, tmp_path, memory_uri):
    store = storage.open_store(str(tmp_path / "store") if kind == "local" else memory_uri)
    uri = stage(store)
    assert store.staged_unit_labels(VIDEO.video_id, VERSION, 1, BOUNDS) == (uri, META)


def test_other_bounds_version_video_or_shard_are_not_this_shard(local_store):
    stage(local_store)
    assert local_store.staged_unit_labels(VIDEO.video_id, VERSION, 1, [1, 5, 10, 12]) is None
    assert local_store.staged_unit_labels(VIDEO.video_id, "v2-test", 1, BOUNDS) is None
    assert local_store.staged_unit_labels(SyntheticVideo("other").video_id, VERSION, 1, BOUNDS) is None
    assert local_store.staged_unit_labels(VIDEO.video_id, VERSION, 2, BOUNDS) is None
    stage(local_store, shard=2, meta=None)  # a shard without shard meta (an older writer) is not reused
    assert local_store.staged_unit_labels(VIDEO.video_id, VERSION, 2, BOUNDS) is None


def test_deleted_or_damaged_shards_are_refused_not_raised(local_store):
    uri = stage(local_store)
    path = local_path(uri)
    with open(path, "r+b") as handle:  # one flipped byte in the middle: the name's checksum no longer holds
        handle.seek(os.path.getsize(path) // 2)
        byte = handle.read(1)
        handle.seek(-1, os.SEEK_CUR)
        handle.write(bytes([byte[0] ^ 0xFF]))
    assert local_store.staged_unit_labels(VIDEO.video_id, VERSION, 1, BOUNDS) is None
    os.remove(path)
    assert local_store.staged_unit_labels(VIDEO.video_id, VERSION, 1, BOUNDS) is None


def test_a_damaged_models_shard_refuses_the_shard(local_store):
    stage(local_store)
    models_dir = os.path.join(local_store.backend.root, "models", VERSION, VIDEO.video_id)
    [name] = os.listdir(models_dir)
    with open(os.path.join(models_dir, name), "ab") as handle:
        handle.write(b"x")
    assert local_store.staged_unit_labels(VIDEO.video_id, VERSION, 1, BOUNDS) is None


def test_the_newest_intact_shard_wins_and_old_ones_are_left_for_gc(local_store):
    first = stage(local_store)
    newer_meta = {**META, "outcome": {"counts": {"ok": 5}}}
    second = stage(local_store, meta=newer_meta)
    old = time.time() - 60
    os.utime(local_path(first), (old, old))
    assert local_store.staged_unit_labels(VIDEO.video_id, VERSION, 1, BOUNDS) == (second, newer_meta)
    expired = time.time() - GC_GRACE_S  # gc may delete it before the commit: not reused
    for uri in (first, second):
        os.utime(local_path(uri), (expired, expired))
    assert local_store.staged_unit_labels(VIDEO.video_id, VERSION, 1, BOUNDS) is None


def test_relative_store_paths_resolve_against_the_working_directory(tmp_path, monkeypatch):
    for clone in ("one", "two"):
        (tmp_path / clone).mkdir()
    monkeypatch.chdir(tmp_path / "one")
    first = resolve_store_uri("./data/store")
    monkeypatch.chdir(tmp_path / "two")
    second = resolve_store_uri("./data/store")
    assert first == f"file://{tmp_path}/one/data/store" and second == f"file://{tmp_path}/two/data/store"
    assert resolve_store_uri("file://data/store") == second
    assert resolve_store_uri(" s3://bucket/ghost ") == "s3://bucket/ghost"
    assert storage.open_store("./data/store").uri == second
    monkeypatch.setenv("GHOST_STORE", "elsewhere")
    assert resolve_store_uri(None) == f"file://{tmp_path}/two/elsewhere"
    with pytest.raises(InputError, match="empty store uri"):
        resolve_store_uri("  ")
