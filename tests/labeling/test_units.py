"""Several SfM work units per video, and several models per unit, end to end through `ghost label`."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np
import pytest

from ghost_cli import main
from ghost_tasks.config import FramesConfig
from ghost_tasks.frames import plan_units
from ghost_tasks.geometry import mask_iou
from storage import open_store
from storage.maintenance import verify

UNIT_FRAMES = 60  # three units on a 170-frame clip


def render(out: Path, frames: int, seed: int, turn: str) -> Path:
    from ghost_tasks.synth import SynthConfig, write_synthetic_clip

    return write_synthetic_clip(
        out, SynthConfig(frames=frames, width=320, height=180, seed=seed, turn=turn), progress=False
    )


def label(inputs: list[str], store: Path, *flags: str) -> None:
    assert main(["label", *inputs, "--store", str(store), "--size", "native", "--threads", "2", *flags]) == 0


@pytest.fixture(scope="module")
def units_store(tmp_path_factory) -> tuple[Path, Path]:
    clip = render(tmp_path_factory.mktemp("clip") / "drive", 170, seed=5, turn="s")
    store = tmp_path_factory.mktemp("store") / "store"
    label([str(clip / "video.mp4")], store, "--unit-frames", str(UNIT_FRAMES))
    return clip, store


def test_every_frame_is_labeled_once_across_units(units_store):
    clip, store_dir = units_store
    store = open_store(str(store_dir))
    assert verify(store) == []
    [video_id] = store.videos()
    version = store.latest_version()
    rows = store.label_rows(video_id, version)
    assert rows["frame_index"].to_pylist() == list(range(170))
    manifest_units = {entry["unit_index"] for entry in store.labels_manifest(video_id, version)["shards"]}
    assert manifest_units == {0, 1, 2}
    assert len(store.label_summary(video_id, version)["camera_heights"]) >= 3  # a height per unit's model


def test_boundary_frames_keep_their_masks_and_accuracy(units_store):
    clip, store_dir = units_store
    store = open_store(str(store_dir))
    [video_id] = store.videos()
    version = store.latest_version()
    starts = [unit.own_start for unit in plan_units(170, FramesConfig(unit_frames=UNIT_FRAMES))][1:]
    labels = store.labels(version)
    statuses = dict(zip(labels["frame_index"].to_pylist(), labels["status"].to_pylist()))
    boundary, interior = [], []
    for frame, status in statuses.items():
        truth_path = clip / "masks" / f"{frame:06d}.png"
        if not truth_path.exists():
            continue
        near = any(abs(frame - start) <= 3 for start in starts)
        if near:
            assert status == "ok", (frame, status)
        if status != "ok":
            continue
        mask = cv2.imdecode(
            np.frombuffer(store.read_mask(video_id, version, frame), np.uint8), cv2.IMREAD_GRAYSCALE
        )
        (boundary if near else interior).append(
            mask_iou(mask, cv2.imread(str(truth_path), cv2.IMREAD_GRAYSCALE))
        )
    assert len(boundary) >= 8 and len(interior) >= 40
    assert np.mean(interior) > 0.85
    assert np.mean(boundary) >= np.mean(interior) - 0.02


def test_a_unit_sfm_left_unregistered_is_mapped_again_with_the_camera_of_its_neighbour(tmp_path, monkeypatch):
    """As SfM leaves a straight stretch with no model (docs/labeling.md, "Correct before
    discarding"): unit 1's first mapping is replaced by no model, its retry runs for real."""
    from dataclasses import replace

    from ghost_tasks import labeling, pipeline
    from ghost_tasks.settings import label_config
    from ghost_tasks.sfm import SfmResult

    clip = render(tmp_path / "clip", 2 * UNIT_FRAMES, seed=2, turn="left")
    real_label_unit = labeling.label_unit
    intrinsics_seen = []

    def no_model_at_first(paths, unit, num_video_frames, work_dir, config, progress=None):
        intrinsics_seen.append((unit.index, config.sfm.intrinsics))
        result = real_label_unit(paths, unit, num_video_frames, work_dir, config, progress)
        if unit.index == 1 and config.sfm.intrinsics is None:
            unregistered = [
                replace(
                    label,
                    status="unregistered",
                    reason="no model",
                    model_id=None,
                    camera_height=None,
                    mask=None,
                )
                for label in result.labels
            ]
            no_model = SfmResult((), result.sfm.camera_model, (), ("no model reached the minimum size",))
            result = replace(result, labels=tuple(unregistered), sfm=no_model, heights={})
        return result

    monkeypatch.setattr(labeling, "label_unit", no_model_at_first)
    store_dir = tmp_path / "store"
    config = label_config({"size": "native", "unit_frames": UNIT_FRAMES, "threads": 2})
    ingest = pipeline.ingest_video(str(clip / "video.mp4"), str(store_dir), config.frames)
    outcomes = pipeline.label_units(str(store_dir), ingest, config)
    first, again = outcomes
    assert first.camera is not None and again.camera_from == 0
    assert sorted(intrinsics_seen[:2]) == [(0, None), (1, None)]  # side by side, then the retry alone
    assert intrinsics_seen[2:] == [(1, tuple(first.camera["params"]))]
    assert again.counts["ok"] >= 0.8 * UNIT_FRAMES - config.horizon_frames
    assert "mapped again with unit 0's camera" in again.notes[-1]
    summary = pipeline.commit_video_labels(str(store_dir), ingest, config, outcomes)
    store = open_store(str(store_dir))
    rows = store.label_rows(summary.video_id, summary.label_version)
    scores = []
    for frame, status in zip(rows["frame_index"].to_pylist(), rows["status"].to_pylist()):
        truth_path = clip / "masks" / f"{frame:06d}.png"
        if frame >= UNIT_FRAMES and status == "ok" and truth_path.exists():
            mask = store.read_mask(summary.video_id, summary.label_version, frame)
            decoded = cv2.imdecode(np.frombuffer(mask, np.uint8), cv2.IMREAD_GRAYSCALE)
            scores.append(mask_iou(decoded, cv2.imread(str(truth_path), cv2.IMREAD_GRAYSCALE)))
    assert len(scores) >= 0.8 * (UNIT_FRAMES - config.horizon_frames) and np.mean(scores) > 0.85
    # A re-run before the commit reuses the retry's staged shard and maps nothing again.
    intrinsics_seen.clear()
    assert [item.shard_uri for item in pipeline.label_units(str(store_dir), ingest, config)] == [
        item.shard_uri for item in outcomes
    ]
    assert intrinsics_seen == []


def test_a_cut_in_the_middle_gives_two_models_both_labeled(tmp_path):
    first = render(tmp_path / "first", 70, seed=1, turn="left")
    second = render(tmp_path / "second", 70, seed=8, turn="right")
    folder = tmp_path / "cut"
    folder.mkdir()
    index = 0
    for clip in (first, second):  # an abrupt cut: nothing matches across it
        capture = cv2.VideoCapture(str(clip / "video.mp4"))
        while (frame := capture.read())[0]:
            cv2.imwrite(str(folder / f"{index:06d}.png"), frame[1])
            index += 1
    store_dir = tmp_path / "store"
    label([str(folder)], store_dir)
    store = open_store(str(store_dir))
    assert verify(store) == []
    [video_id] = store.videos()
    version = store.latest_version()
    rows = store.labels(version)
    ok_models = {
        model
        for model, status in zip(rows["model_id"].to_pylist(), rows["status"].to_pylist())
        if status == "ok"
    }
    assert len(ok_models) == 2  # frames of both halves labeled, each from its own model
    halves = {
        frame < 70
        for frame, status in zip(rows["frame_index"].to_pylist(), rows["status"].to_pylist())
        if status == "ok"
    }
    assert halves == {True, False}
    heights = store.label_summary(video_id, version)["camera_heights"]
    assert len([value for value in heights.values() if value]) == 2
    out = tmp_path / "export"
    assert main(["export", "--store", str(store_dir), "--out", str(out)]) == 0
    assert len(list((out / video_id / "models").iterdir())) == 2
    with open(out / video_id / "frames.csv") as handle:
        exported = list(csv.DictReader(handle))
    assert len(exported) == 140 and {row["model_id"] for row in exported if row["status"] == "ok"} == {
        str(m) for m in ok_models
    }
