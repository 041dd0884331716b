"""Soft IoU on hand-made arrays."""

from __future__ import annotations

import numpy as np
import pytest

from ghost_tasks.errors import InputError
from ghost_tasks.evaluate.metrics import mean_or_none, probabilities_from_png, soft_iou


def _ground_truth() -> np.ndarray:
    truth = np.zeros((8, 10), np.float32)
    truth[4:, 2:7] = 1.0
    return truth


def test_identical_masks_score_one():
    assert soft_iou(_ground_truth(), _ground_truth()) == pytest.approx(1.0)


def test_disjoint_masks_score_zero():
    prediction = 1.0 - _ground_truth()
    assert soft_iou(_ground_truth(), prediction) == 0.0


def test_half_intensity_on_the_ground_truth_scores_half():
    assert soft_iou(_ground_truth(), 0.5 * _ground_truth()) == pytest.approx(0.5)


def test_soft_spill_outside_counts_in_the_union():
    prediction = _ground_truth() + 0.25 * (1.0 - _ground_truth())
    positives, negatives = _ground_truth().sum(), (1.0 - _ground_truth()).sum()
    assert soft_iou(_ground_truth(), prediction) == pytest.approx(positives / (positives + 0.25 * negatives))


def test_both_empty_is_defined_and_shape_mismatch_refused():
    empty = np.zeros((4, 4))
    assert soft_iou(empty, empty) == 1.0
    assert soft_iou(empty, empty, both_empty=0.0) == 0.0
    with pytest.raises(InputError):
        soft_iou(empty, np.zeros((4, 5)))


def test_png_probabilities_and_empty_means():
    pixels = np.array([[0, 255], [51, 102]], np.uint8)
    np.testing.assert_allclose(probabilities_from_png(pixels), [[0, 1], [0.2, 0.4]], atol=1e-6)
    assert mean_or_none([]) is None
    assert mean_or_none([0.25, 0.75]) == pytest.approx(0.5)
