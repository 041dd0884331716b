"""Typed progress: steps send ProgressEvents; the CLI's bars read their fields, never parse text."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ghost_cli.label import StageBars
from ghost_tasks import labeling
from ghost_tasks.config import LabelConfig
from ghost_tasks.frames import WorkUnit
from ghost_tasks.progress import ProgressEvent, Stage
from ghost_tasks.sfm import SfmFailure


def test_a_unit_reports_its_stages_with_its_work_unit(monkeypatch):
    def fake_reconstruct(image_dir, names, work_dir, config, progress, features=None):
        progress(ProgressEvent(Stage.EXTRACT, 0, len(names)))
        progress(ProgressEvent(Stage.EXTRACT, len(names), len(names)))
        raise SfmFailure("no model (test)")

    monkeypatch.setattr(labeling, "select_keyframes", lambda paths, indices, config: np.asarray(indices))
    monkeypatch.setattr(labeling, "reconstruct", fake_reconstruct)
    unit = WorkUnit(index=2, start=0, own_start=0, own_stop=30, stop=30)
    paths = [Path(f"/nowhere/{index:06d}.png") for index in range(30)]
    events = []
    result = labeling.label_unit(paths, unit, 30, Path("/nowhere/sfm"), LabelConfig(), events.append)
    assert [event.stage for event in events] == [
        Stage.KEYFRAMES,
        Stage.SFM,
        Stage.EXTRACT,
        Stage.EXTRACT,
        Stage.HEIGHT,
        Stage.MASKS,
        Stage.DONE,
    ]
    assert {event.detail for event in events} == {"unit 2"}
    assert events[3] == ProgressEvent(Stage.EXTRACT, 30, 30, "unit 2")
    # SfM's own stages are timed too (benchmarks/label_speed.py shows where the time goes).
    assert set(result.stage_seconds) == {"keyframes", "sfm", "extract", "camera height", "masks"}


@pytest.fixture
def opened_bars(monkeypatch) -> list:
    """tqdm replaced by a recorder: the bars StageBars opens, in order, with their counts."""
    import tqdm

    opened = []

    class FakeBar:
        def __init__(self, total, desc, unit, leave):
            self.total, self.desc, self.unit, self.n, self.closed = total, desc, unit, 0, False
            opened.append(self)

        def update(self, count):
            self.n += count

        def refresh(self):
            pass

        def close(self):
            self.closed = True

    monkeypatch.setattr(tqdm, "tqdm", FakeBar)
    return opened


def test_stage_bars_open_one_bar_per_stage_and_unit(opened_bars):
    bars = StageBars("drive.mp4")
    for event in (
        ProgressEvent(Stage.FRAMES, 1, 90),
        ProgressEvent(Stage.FRAMES, 90, 90),
        ProgressEvent(Stage.MATCH, 0, 40, "unit 0"),
        ProgressEvent(Stage.MATCH, 40, 40, "unit 0"),
        ProgressEvent(Stage.MATCH, 0, 40, "unit 1"),
    ):
        bars(event)
    bars.close()
    assert [(bar.desc, bar.unit, bar.total, bar.n) for bar in opened_bars] == [
        ("drive.mp4 frames", "frame", 90, 90),
        ("drive.mp4 unit 0 match", "pair", 40, 40),
        ("drive.mp4 unit 1 match", "pair", 40, 0),
    ]
    assert all(bar.closed for bar in opened_bars)


def test_units_side_by_side_each_keep_their_bar(opened_bars):
    bars = StageBars("drive.mp4")
    for event in (  # two units labeled at once (ghost label --workers 2): their events interleave
        ProgressEvent(Stage.MATCH, 0, 40, "unit 0"),
        ProgressEvent(Stage.EXTRACT, 0, 30, "unit 1"),
        ProgressEvent(Stage.MATCH, 20, 40, "unit 0"),
        ProgressEvent(Stage.EXTRACT, 30, 30, "unit 1"),
        ProgressEvent(Stage.MATCH, 40, 40, "unit 0"),
        ProgressEvent(Stage.MAP, 0, 10, "unit 0"),
        ProgressEvent(Stage.DONE, 0, 1, "unit 0"),
    ):
        bars(event)
    assert [(bar.desc, bar.n, bar.closed) for bar in opened_bars] == [
        ("drive.mp4 unit 0 match", 40, True),  # closed by its own unit's next stage
        ("drive.mp4 unit 1 extract", 30, False),  # still open: unit 1 has not moved on
        ("drive.mp4 unit 0 map", 0, True),  # unit 0 done: its bar closed, no "done" bar opened
    ]
    bars.close()
    assert all(bar.closed for bar in opened_bars)
