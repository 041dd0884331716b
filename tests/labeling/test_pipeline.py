"""`label_units`: a video's work units side by side, each with its share of the threads."""

from __future__ import annotations

import threading
from dataclasses import replace

import pytest

from ghost_tasks import pipeline
from ghost_tasks.config import FramesConfig, LabelConfig
from ghost_tasks.frames import plan_units

UNITS = 4


def planned_video(frames: int = 4 * 60) -> pipeline.IngestResult:
    """An ingest result of UNITS 60-frame units; the fakes below never read the store."""
    units = tuple(plan_units(frames, FramesConfig(unit_frames=60)))
    assert len(units) == UNITS
    return pipeline.IngestResult("video", "memory://store", "clip.mp4", frames, units, reused=False)


def outcome(unit_index: int) -> pipeline.UnitOutcome:
    return pipeline.UnitOutcome("video", unit_index, f"shard-{unit_index}", {}, {}, "PINHOLE", (), 0.0)


def config_with_threads(threads: int) -> LabelConfig:
    config = LabelConfig()
    return replace(config, sfm=replace(config.sfm, num_threads=threads))


def test_units_run_side_by_side_each_with_its_share_of_the_threads(monkeypatch):
    both_running = threading.Barrier(2, timeout=10)  # passes only when two units run at once
    seen, scratch_shares = [], []

    def fake_unit(store_uri, video_id, unit, num_frames, config, progress, reuse_staged, units_at_once):
        seen.append((unit.index, config.sfm.num_threads, threading.current_thread().name))
        scratch_shares.append(units_at_once)
        if unit.index < 2:
            both_running.wait()
        return outcome(unit.index)

    monkeypatch.setattr(pipeline, "label_unit", fake_unit)
    outcomes = pipeline.label_units("memory://store", planned_video(), config_with_threads(4), workers=2)
    assert [item.unit_index for item in outcomes] == list(range(UNITS))  # unit order, not finish order
    assert sorted(index for index, _, _ in seen) == list(range(UNITS))
    assert {threads for _, threads, _ in seen} == {2}  # 4 threads shared by 2 units
    assert all(name.startswith("ghost-unit") for _, _, name in seen)
    assert scratch_shares == [2] * UNITS  # each checks the scratch disk for both units running


def test_one_worker_labels_in_turn_with_all_the_threads(monkeypatch):
    seen = []

    def fake_unit(store_uri, video_id, unit, num_frames, config, progress, reuse_staged, units_at_once):
        seen.append((unit.index, config.sfm.num_threads, threading.current_thread()))
        assert units_at_once == 1
        return outcome(unit.index)

    monkeypatch.setattr(pipeline, "label_unit", fake_unit)
    pipeline.label_units("memory://store", planned_video(), config_with_threads(4), workers=1)
    assert [(index, threads) for index, threads, _ in seen] == [(index, 4) for index in range(UNITS)]
    assert {thread for _, _, thread in seen} == {threading.main_thread()}


def test_more_workers_than_units_keep_the_threads_for_the_units_there_are(monkeypatch):
    seen = []

    def fake_unit(store_uri, video_id, unit, num_frames, config, progress, reuse_staged, units_at_once):
        seen.append(config.sfm.num_threads)
        return outcome(unit.index)

    monkeypatch.setattr(pipeline, "label_unit", fake_unit)
    one_unit = pipeline.IngestResult(
        "video", "memory://store", "clip.mp4", 60, planned_video().units[:1], False
    )
    pipeline.label_units("memory://store", one_unit, config_with_threads(4), workers=2)
    assert seen == [4]  # a single-unit video gets every thread, not half of them


def test_a_failed_unit_stops_the_units_not_yet_started(monkeypatch):
    started = []
    unit_one_started, unit_zero_failed = threading.Event(), threading.Event()

    def fake_unit(store_uri, video_id, unit, num_frames, config, progress, reuse_staged, units_at_once):
        started.append(unit.index)
        if unit.index == 0:
            unit_one_started.wait(10)
            unit_zero_failed.set()
            raise RuntimeError("SfM died (test)")
        if unit.index == 1:  # running when unit 0 fails: it ends, and its lane stops
            unit_one_started.set()
            unit_zero_failed.wait(10)
            threading.Event().wait(1.0)  # time for unit 0's lane to take (and skip) unit 2
        return outcome(unit.index)

    monkeypatch.setattr(pipeline, "label_unit", fake_unit)
    with pytest.raises(RuntimeError, match="SfM died"):
        pipeline.label_units("memory://store", planned_video(), config_with_threads(2), workers=2)
    assert sorted(started) == [0, 1]  # 1 ran to its end; 2 and 3 never started


def mapped(unit_index: int, ok: int, unregistered: int, focal: float | None = 300.0, **fields):
    camera = None if focal is None else {"model": "SIMPLE_RADIAL", "params": [focal, 160.0, 90.0, 0.0]}
    counts = {"ok": ok, "unregistered": unregistered}
    return replace(outcome(unit_index), counts=counts, camera=camera, **fields)


def test_a_unit_sfm_left_unregistered_gets_the_camera_of_the_nearest_unit_that_mapped():
    from ghost_tasks.sfm import RETRY_BELOW, with_video_camera

    frames = 60
    failed = round((1.0 - RETRY_BELOW) * frames) + 1  # just over the share
    outcomes = [
        mapped(0, frames, 0, focal=310.0),
        mapped(1, frames - failed, failed, focal=None),
        mapped(2, frames, 0, focal=320.0),
        mapped(3, 0, frames, focal=None),
    ]
    retries = pipeline.units_to_map_again(outcomes, LabelConfig())
    assert [(position, retry.from_unit, retry.params[0], retry.first_ok) for position, retry in retries] == [
        (1, 0, 310.0, frames - failed),  # units 0 and 2 are as near: the earlier
        (3, 2, 320.0, 0),
    ]
    # At the share itself, a unit keeps its mapping; nobody to learn the camera from: nothing.
    at_share = round((1.0 - RETRY_BELOW) * frames)
    assert (
        pipeline.units_to_map_again([outcomes[0], mapped(1, frames - at_share, at_share)], LabelConfig())
        == []
    )
    assert pipeline.units_to_map_again([mapped(0, 0, frames, focal=None)] * 2, LabelConfig()) == []
    # A unit already mapped with another's camera is not mapped again, nor with a known camera.
    assert (
        pipeline.units_to_map_again([outcomes[0], mapped(1, 0, frames, camera_from=0)], LabelConfig()) == []
    )
    config = LabelConfig()
    known = replace(
        config, sfm=replace(config.sfm, camera_model="PINHOLE", intrinsics=(300.0, 300.0, 160.0, 90.0))
    )
    off = replace(config, sfm=replace(config.sfm, remap_with_video_camera=False))
    assert pipeline.units_to_map_again(outcomes, known) == pipeline.units_to_map_again(outcomes, off) == []
    # The retry's SfM: that camera, kept fixed, and a pure forward initial pair allowed.
    retry_config = with_video_camera(config.sfm, "SIMPLE_RADIAL", [310.0, 160.0, 90.0, 0.0])
    assert (retry_config.camera_model, retry_config.intrinsics) == (
        "SIMPLE_RADIAL",
        (310.0, 160.0, 90.0, 0.0),
    )
    assert retry_config.relaxed_init_max_forward_motion == config.sfm.video_camera_init_max_forward_motion


def test_a_retry_that_labels_no_more_frames_keeps_the_first_mapping(monkeypatch):
    calls = []

    def no_better(store_uri, video_id, unit, num_frames, config, progress, reuse_staged, retry):
        calls.append((unit.index, reuse_staged, retry.from_unit))
        return None  # what label_unit returns for a retry with no more frames ok: nothing staged

    monkeypatch.setattr(pipeline, "label_unit", no_better)
    outcomes = [mapped(0, 60, 0), mapped(1, 0, 60, focal=None), mapped(2, 60, 0), mapped(3, 60, 0)]
    kept = pipeline.map_again_with_video_camera("memory://store", planned_video(), LabelConfig(), outcomes)
    assert calls == [(1, False, 0)]  # never the staged shard of the first mapping
    assert [item.shard_uri for item in kept] == [item.shard_uri for item in outcomes]
    assert kept[1].notes[-1] == "mapped again with unit 0's camera: no more frames ok than 0"
