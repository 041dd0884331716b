"""label_chunk's orchestration around SfM: a bent model is mapped again (issue 14)."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from ghost_tasks import labeling
from ghost_tasks.config import LabelConfig
from ghost_tasks.frames import Chunk
from ghost_tasks.sfm import SfmResult

FRAMES = 60


@pytest.fixture
def frame_paths(tmp_path):
    """Distinct noise frames: every frame is its own keyframe."""
    rng = np.random.default_rng(0)
    paths = []
    for index in range(FRAMES):
        path = tmp_path / "frames" / f"{index:06d}.png"
        path.parent.mkdir(exist_ok=True)
        cv2.imwrite(str(path), rng.integers(0, 255, (90, 160, 3), dtype=np.uint8))
        paths.append(path)
    return paths


class StandInSfm:
    """Replaces `reconstruct`: hands out the given models in turn and records each call's config."""

    def __init__(self, *models):
        self.models, self.calls = list(models), []

    def __call__(self, image_dir, names, work_dir, config, progress=None):
        self.calls.append((config, work_dir))
        return SfmResult((self.models.pop(0),), "PINHOLE", (), ("mapped",))


def label(frame_paths, tmp_path, config=LabelConfig()):
    return labeling.label_chunk(frame_paths, Chunk(0, 0, 0, FRAMES, FRAMES), 100, tmp_path / "work", config)


def test_a_bent_model_is_mapped_again_from_the_other_initial_pair(
    frame_paths, tmp_path, straight_drive, monkeypatch
):
    sfm = StandInSfm(straight_drive(frames=FRAMES, ground_slope=0.05), straight_drive(frames=FRAMES))
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    result = label(frame_paths, tmp_path)
    (first, first_dir), (second, second_dir) = sfm.calls
    assert first.relaxed_init_first and not second.relaxed_init_first
    assert first_dir != second_dir  # the second mapping does not overwrite the first's scratch
    assert result.heights[0].spread == pytest.approx(0.0, abs=0.01)
    assert {label.status for label in result.labels[:9]} == {"ok"}
    assert "mapped again from the default initial pair" in result.sfm.notes[-1]
    assert result.sfm.notes[-1].endswith(", kept")


def test_the_first_model_stays_when_the_second_is_as_bent(frame_paths, tmp_path, straight_drive, monkeypatch):
    bent = straight_drive(frames=FRAMES, ground_slope=0.05)
    monkeypatch.setattr(
        labeling, "reconstruct", StandInSfm(bent, straight_drive(frames=FRAMES, ground_slope=0.08))
    )
    result = label(frame_paths, tmp_path)
    assert result.sfm.notes[-1].endswith("first model kept")
    assert {label.status for label in result.labels[:9]} == {"null"}
    assert result.labels[0].reason.startswith("model inconsistent")


def test_a_consistent_model_is_mapped_once(frame_paths, tmp_path, straight_drive, monkeypatch):
    sfm = StandInSfm(straight_drive(frames=FRAMES))
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    label(frame_paths, tmp_path)
    assert len(sfm.calls) == 1


def test_remapping_can_be_turned_off(frame_paths, tmp_path, straight_drive, monkeypatch):
    sfm = StandInSfm(straight_drive(frames=FRAMES, ground_slope=0.05))
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    config = LabelConfig()
    result = label(frame_paths, tmp_path, replace(config, sfm=replace(config.sfm, remap_inconsistent=False)))
    assert len(sfm.calls) == 1
    assert {label.status for label in result.labels[:9]} == {"null"}
