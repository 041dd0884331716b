"""Re-runs are decided by the store, not by a result cache.

`make clean dataset`, a second clone with the same relative store path, and staged shards
deleted or damaged between runs: each re-run completes and the store verifies.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from flows.dataset import dataset
from ghost_tasks import labeling, pipeline
from ghost_tasks.errors import InputError
from ghost_tasks.labeling import FrameLabel, UnitLabels
from ghost_tasks.sfm import SfmResult
from storage import open_store
from storage.maintenance import verify
from tests.flows.conftest import LABELING, THREADS

RELATIVE_STORE = "./data/store"  # the Makefile's STORE, as a user types it


def label(clip: Path) -> dict:
    [video] = dataset(store=RELATIVE_STORE, inputs=[str(clip)], labeling=LABELING, execution=THREADS)[
        "videos"
    ]
    return video


def staged_shards(store_root: Path) -> list[Path]:
    return sorted((store_root / "labels").rglob("*.parquet"))


class CountingLabeler:
    """Stands in for the in-memory labeling of a unit: every frame unregistered, calls counted."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, frame_paths, unit, num_video_frames, work_dir, config, progress=None) -> UnitLabels:
        self.calls += 1
        labels = tuple(
            FrameLabel(index, "unregistered", "stand-in", None, None, None)
            for index in range(unit.own_start, unit.own_stop)
        )
        sfm = SfmResult((), "SIMPLE_RADIAL", (), ("stand-in labeler",))
        return UnitLabels(unit, labels, sfm, {}, np.arange(unit.start, unit.stop), {})


@pytest.fixture
def clip(inbox) -> Path:
    return inbox / "a.mp4"


def test_make_clean_and_a_second_clone_relabel_from_scratch(clip, tmp_path, monkeypatch):
    first_clone, second_clone = tmp_path / "clone", tmp_path / "clone2"
    first_clone.mkdir(), second_clone.mkdir()
    monkeypatch.chdir(first_clone)
    assert label(clip)["status"] == "labeled"
    shutil.rmtree(first_clone / "data")  # make clean
    again = label(clip)
    assert again["status"] == "labeled", again["reason"]
    assert again["summary"]["manifest_uri"].startswith(f"file://{first_clone}/data/store/")
    monkeypatch.chdir(second_clone)
    other = label(clip)
    assert other["status"] == "labeled", other["reason"]
    assert other["summary"]["manifest_uri"].startswith(f"file://{second_clone}/data/store/")
    for root in (first_clone, second_clone):
        store = open_store(str(root / "data" / "store"))
        assert verify(store) == [] and store.latest_version() == LABELING.to_config().label_version


@pytest.fixture
def failed_commit_store(clip, tmp_path, monkeypatch) -> Path:
    """A store where a first run staged its unit, then died at the commit (nothing committed)."""
    monkeypatch.chdir(tmp_path)
    real_commit = pipeline.commit_video_labels

    def broken_commit(*args, **kwargs):
        raise InputError("commit interrupted (test)")

    monkeypatch.setattr(pipeline, "commit_video_labels", broken_commit)
    monkeypatch.setattr(labeling, "label_unit", CountingLabeler())
    first = label(clip)
    assert first["status"] == "failed" and "commit interrupted" in first["reason"]
    monkeypatch.setattr(pipeline, "commit_video_labels", real_commit)
    store_root = tmp_path / "data" / "store"
    assert len(staged_shards(store_root)) == 1 and open_store(str(store_root)).latest_version() is None
    return store_root


def rerun(clip: Path, store_root: Path, monkeypatch) -> tuple[dict, int]:
    labeler = CountingLabeler()
    monkeypatch.setattr(labeling, "label_unit", labeler)
    video = label(clip)
    assert video["status"] == "labeled", video["reason"]
    store = open_store(str(store_root))
    assert verify(store) == []
    assert store.labels()["frame_index"].to_pylist() == list(
        range(video["summary"]["frames"])
    )  # each frame once
    return video, labeler.calls


def test_an_intact_staged_unit_is_reused_from_the_store(clip, failed_commit_store, monkeypatch):
    video, calls = rerun(clip, failed_commit_store, monkeypatch)
    assert calls == 0
    assert video["summary"]["counts"]["unregistered"] == video["summary"]["frames"]


def test_a_deleted_staged_shard_is_labeled_again(clip, failed_commit_store, monkeypatch):
    [shard] = staged_shards(failed_commit_store)
    shard.unlink()
    _, calls = rerun(clip, failed_commit_store, monkeypatch)
    assert calls == 1


def test_a_damaged_staged_shard_is_labeled_again(clip, failed_commit_store, monkeypatch):
    [shard] = staged_shards(failed_commit_store)
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    _, calls = rerun(clip, failed_commit_store, monkeypatch)
    assert calls == 1
    assert len(staged_shards(failed_commit_store)) == 2  # the damaged one stays for `ghost store gc`


def test_reuse_staged_false_labels_every_unit_again(clip, failed_commit_store, monkeypatch):
    labeler = CountingLabeler()
    monkeypatch.setattr(labeling, "label_unit", labeler)
    [video] = dataset(
        store=RELATIVE_STORE,
        inputs=[str(clip)],
        labeling=LABELING,
        execution=THREADS.model_copy(update={"reuse_staged": False}),
    )["videos"]
    assert video["status"] == "labeled" and labeler.calls == 1
    assert os.path.isdir(failed_commit_store)


def test_the_flow_maps_a_unit_left_unregistered_again_with_its_neighbours_camera(clip, tmp_path, monkeypatch):
    """The flow's path to `map_again_with_video_camera` (its SfM: tests/labeling/test_units.py)."""
    from ghost_tasks.camera import Camera
    from ghost_tasks.camera_height import HeightEstimate
    from ghost_tasks.sfm import SparseModel
    from tests.flows.conftest import CLIP_SIZE

    width, height = CLIP_SIZE
    camera = Camera("SIMPLE_RADIAL", width, height, (160.0, width / 2, height / 2, 0.0))
    calls = []

    def unit_1_needs_unit_0s_camera(frame_paths, unit, num_video_frames, work_dir, config, progress=None):
        calls.append((unit.index, config.sfm.intrinsics))
        if unit.index == 1 and config.sfm.intrinsics != camera.params:
            return CountingLabeler()(frame_paths, unit, num_video_frames, work_dir, config)
        mask = np.full((height, width), 255, np.uint8)
        labels = tuple(
            FrameLabel(index, "ok", "", 0, 1.0, mask) for index in range(unit.own_start, unit.own_stop)
        )
        frames = np.arange(unit.start, unit.stop)
        none = np.zeros(0, np.int64)
        model = SparseModel(
            0, camera, frames, np.tile(np.eye(3), (len(frames), 1, 1)), np.zeros((len(frames), 3)),
            np.zeros((0, 3)), none, none, np.zeros((0, 2)), 0.0,
        )  # fmt: skip
        heights = {0: HeightEstimate(1.0, {}, 0, 0.0, 0.0)}
        return UnitLabels(unit, labels, SfmResult((model,), camera.model, (), ()), heights, frames, {})

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(labeling, "label_unit", unit_1_needs_unit_0s_camera)
    two_units = LABELING.model_copy(update={"unit_frames": 50})
    [video] = dataset(store=RELATIVE_STORE, inputs=[str(clip)], labeling=two_units, execution=THREADS)[
        "videos"
    ]
    assert video["status"] == "labeled", video["reason"]
    assert sorted(calls[:2]) == [(0, None), (1, None)] and calls[2:] == [(1, camera.params)]
    assert video["summary"]["counts"].get("unregistered", 0) == 0
    assert any("unit 1: mapped again with unit 0's camera" in note for note in video["summary"]["notes"])
