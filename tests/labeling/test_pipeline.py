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
