"""One ribbon-drawing code: labels, synthetic truth and OpenLaneV2 truth draw the same ribbon."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from ghost_tasks import geometry
from ghost_tasks.config import MaskConfig
from ghost_tasks.masks import FutureTrack, draw_ribbon, render_trajectory_mask
from ghost_tasks.synth import SynthConfig, plan_clip, truth_masks

CLIP = SynthConfig(frames=60, width=160, height=90, turn="left")
WIDE = MaskConfig(width_factor=3.0)


@pytest.fixture(scope="module")
def truth():
    return plan_clip(CLIP)


def _label_mask(truth, index: int, masks: MaskConfig) -> np.ndarray:
    """The labels' mask of frame `index`, drawn from the true poses (a flat road, no pitch)."""
    window = slice(index, index + truth.horizon_frames + 1)
    centers = geometry.camera_centers(truth.rotations[window], truth.translations[window])
    track = FutureTrack(index, 0, truth.rotations[index], truth.translations[index], centers, 1.0, 1.0)
    return render_trajectory_mask(track, truth.camera_height, SimpleNamespace(camera=truth.camera), masks)


@pytest.mark.parametrize("masks", [MaskConfig(), WIDE])
def test_labels_and_synthetic_truth_draw_one_ribbon(truth, masks):
    synthetic = dict(
        truth_masks(
            truth.rotations,
            truth.translations,
            truth.camera,
            truth.camera_height,
            truth.horizon_frames,
            masks,
        )
    )
    label = _label_mask(truth, 5, masks)
    assert label.any() and np.array_equal(synthetic[5], label)


def test_the_ribbon_widens_with_the_mask_config(truth):
    narrow, wide = (np.count_nonzero(_label_mask(truth, 5, masks)) for masks in (MaskConfig(), WIDE))
    assert wide > 1.5 * narrow


def test_openlanev2_truth_draws_with_draw_ribbon(monkeypatch):
    """render_mask hands each reachable lane to masks.draw_ribbon with the frame's height and config."""
    from ghost_tasks.evaluate import ground_truth

    calls = []

    def record(*args):
        calls.append(args)
        return np.zeros((2, 2), np.uint8)

    monkeypatch.setattr(ground_truth, "draw_ribbon", record)
    frame = SimpleNamespace(
        camera_height=1.6,
        camera_rotation=np.eye(3),
        camera_translation=np.zeros(3),
        split="val",
        segment="s",
        timestamp="0",
    )
    lane = SimpleNamespace(points=np.zeros((2, 3)))
    camera = SimpleNamespace(width=2, height=2)
    ground_truth.render_mask(SimpleNamespace(frame=frame, reached=(lane,)), camera, WIDE)
    assert [(args[-2], args[-1]) for args in calls] == [(1.6, WIDE)]
    assert draw_ribbon.__module__ == "ghost_tasks.masks"
