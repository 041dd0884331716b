"""Soft IoU (Ruzicka similarity), the paper's Eq. (soft_iou): no threshold on the prediction."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from ghost_tasks.errors import InputError

# Both masks empty: the prediction is exactly right (nothing reachable, nothing predicted).
# The paper does not say; 1.0 is the limit of min/max agreement and keeps the frame counted.
BOTH_EMPTY_SCORE = 1.0


def soft_iou(
    ground_truth: np.ndarray, probabilities: np.ndarray, both_empty: float = BOTH_EMPTY_SCORE
) -> float:
    """sum(min(G, P)) / sum(max(G, P)) for G in {0, 1} and P in [0, 1] of the same shape."""
    if ground_truth.shape != probabilities.shape:
        raise InputError(
            f"ground truth {ground_truth.shape} and prediction {probabilities.shape} differ in size"
        )
    truth = np.asarray(ground_truth, dtype=np.float64)
    predicted = np.clip(np.asarray(probabilities, dtype=np.float64), 0.0, 1.0)
    union = float(np.maximum(truth, predicted).sum())
    if union == 0.0:
        return both_empty
    return float(np.minimum(truth, predicted).sum() / union)


def binary_from_mask(mask: np.ndarray) -> np.ndarray:
    """A 0/255 (or 0/1) ground-truth mask as float {0, 1}."""
    return (mask > 0).astype(np.float32)


def probabilities_from_png(pixels: np.ndarray) -> np.ndarray:
    """8-bit probability PNG (0..255) as float [0, 1]; colour images use the first channel."""
    if pixels.ndim == 3:
        pixels = pixels[..., 0]
    if pixels.dtype != np.uint8:
        raise InputError(f"prediction PNGs must be 8-bit, got {pixels.dtype}")
    return pixels.astype(np.float32) / 255.0


def mean_or_none(values: Iterable[float]) -> float | None:
    """Average, or None for no values (an empty subset is reported as null, not 0 or NaN)."""
    values = list(values)
    if not values:
        return None
    mean = float(np.mean(values))
    return None if math.isnan(mean) else mean
