"""The paper's asymmetric path loss and the Soft IoU used to watch validation.

L(x, y) = -(y - eps) * max(log sigmoid(x), log_clip) + C          (paper, Eq. "loss")

There is no log(1 - sigmoid) term: a background pixel (y = 0) contributes +eps * log sigmoid(x),
which it lowers by pushing x down with a small, constant pull (eps), while a path pixel
(y = 1) pays (1 - eps) * -log sigmoid(x): missing the path costs (1 - eps) / eps = 9x more
than covering an extra region, so the model covers every plausible path.

Why C = eps * |log_clip|: with l = max(log sigmoid(x), log_clip) in [log_clip, 0] and
y in [0, 1], the term -(y - eps) * l is smallest for y = 0 and l = log_clip, where it equals
eps * log_clip. Every other (y, l) gives more (for y >= eps it is >= 0; for y < eps it is
(eps - y) * l >= eps * log_clip). So C = -eps * log_clip = eps * |log_clip| is the smallest
offset that makes L >= 0, and L = 0 exactly at background pixels whose logit reached the clip
and at path pixels with sigmoid(x) = 1. (It is not (1 - eps) * |log_clip|: that is the
largest value a path pixel can pay, the loss's upper bound minus C.)

The clip (the paper gives no value) is log(1e-4): it binds only where the 8-bit probability
PNG already reads 0 (p < 1/510), bounds a pixel's loss by (1 - eps) * 9.21 + C, and stops
background logits near -9.2 instead of letting them drift without end. Below the clip the
gradient is 0 for both classes, as the formula says.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import torch


@dataclass(frozen=True)
class LossConfig:
    eps: float = 0.1  # paper, Pre-training: epsilon 0.1 (9x weight on false negatives)
    log_clip: float = math.log(1e-4)  # paper: "log probability is clipped", no value; see module doc

    @property
    def offset(self) -> float:
        """C, the smallest constant that keeps the loss non-negative (derived above)."""
        return self.eps * -self.log_clip


def asymmetric_loss(
    logits: torch.Tensor, target: torch.Tensor, config: LossConfig = LossConfig()
) -> torch.Tensor:
    """Mean per-pixel loss; `target` holds path probabilities in [0, 1] (soft at resized edges).

    Computed in float32 through logsigmoid, so bf16 logits neither overflow nor lose the clip.
    """
    import torch
    import torch.nn.functional as F

    log_p = torch.clamp(F.logsigmoid(logits.float()), min=config.log_clip)
    return (-(target.float() - config.eps) * log_p + config.offset).mean()


def soft_iou(probabilities: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-image Soft IoU (Ruzicka): sum min(G, P) / sum max(G, P); 1 where both are empty.

    Inputs are (N, 1, H, W) or (N, H, W) in [0, 1]; returns (N,).
    """
    import torch

    p = probabilities.float().flatten(1)
    g = target.float().flatten(1)
    inter = torch.minimum(p, g).sum(1)
    union = torch.maximum(p, g).sum(1)
    return torch.where(union > 0, inter / union.clamp_min(1e-12), torch.ones_like(union))
