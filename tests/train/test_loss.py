"""The asymmetric loss against its formula: values, offset, gradients on both classes, the clip."""

from __future__ import annotations

import math

import pytest
import torch

from ghost_tasks.train.loss import LossConfig, asymmetric_loss, soft_iou

CONFIG = LossConfig()


def per_pixel_grad(x: torch.Tensor, y: torch.Tensor, config: LossConfig = CONFIG) -> torch.Tensor:
    x = x.clone().requires_grad_(True)
    (asymmetric_loss(x, y, config) * x.numel()).backward()  # undo the mean
    return x.grad


def test_offset_is_eps_times_clip():
    assert CONFIG.offset == pytest.approx(0.1 * -math.log(1e-4))
    assert LossConfig(eps=0.2, log_clip=-5.0).offset == pytest.approx(1.0)


def test_values_match_formula_and_are_non_negative():
    x = torch.linspace(-30, 30, 601)
    for label in (0.0, 0.3, 1.0):
        y = torch.full_like(x, label)
        got = torch.stack([asymmetric_loss(v[None], t[None]) for v, t in zip(x, y)])
        log_p = torch.clamp(torch.log(torch.sigmoid(x.double())), min=CONFIG.log_clip)
        want = -(label - CONFIG.eps) * log_p + CONFIG.offset
        torch.testing.assert_close(got.double(), want, atol=1e-5, rtol=1e-5)
        assert got.min() >= -1e-6
    # The bound is tight: background at the clip costs exactly 0.
    assert asymmetric_loss(torch.tensor([-50.0]), torch.tensor([0.0])).item() == pytest.approx(0.0, abs=1e-6)


def test_gradient_on_positives_pulls_logits_up_nine_times_harder():
    x = torch.tensor([-5.0, -1.0, 0.0, 2.0, 6.0])
    sig = torch.sigmoid(x)
    g_pos = per_pixel_grad(x, torch.ones_like(x))
    g_neg = per_pixel_grad(x, torch.zeros_like(x))
    # d/dx [-(y - eps) log sigmoid(x)] = -(y - eps) (1 - sigmoid(x))
    torch.testing.assert_close(g_pos, -(1 - CONFIG.eps) * (1 - sig))
    torch.testing.assert_close(g_neg, CONFIG.eps * (1 - sig))
    assert (g_pos < 0).all() and (g_neg > 0).all()
    torch.testing.assert_close(g_pos / g_neg, torch.full_like(x, -9.0))


def test_no_log_one_minus_sigmoid_term():
    # With BCE a confident false positive would cost ~x; here the background pull stays <= eps.
    g = per_pixel_grad(torch.tensor([8.0]), torch.tensor([0.0]))
    assert 0 < g.item() <= CONFIG.eps
    assert asymmetric_loss(torch.tensor([8.0]), torch.tensor([0.0])).item() == pytest.approx(
        CONFIG.offset, abs=1e-3
    )


def test_clip_stops_gradient_and_bounds_loss():
    x = torch.tensor([-12.0, -40.0, -1e4])  # log sigmoid below log(1e-4)
    assert torch.equal(per_pixel_grad(x, torch.ones_like(x)), torch.zeros_like(x))
    assert torch.equal(per_pixel_grad(x, torch.zeros_like(x)), torch.zeros_like(x))
    worst = asymmetric_loss(torch.tensor([-1e4]), torch.tensor([1.0])).item()
    assert worst == pytest.approx((1 - CONFIG.eps) * -CONFIG.log_clip + CONFIG.offset)
    assert math.isfinite(worst)


def test_bf16_logits_are_computed_in_float32():
    x = torch.tensor([-3.0, 0.5, 4.0], dtype=torch.bfloat16)
    y = torch.tensor([1.0, 0.0, 1.0])
    loss = asymmetric_loss(x, y)
    assert loss.dtype == torch.float32
    torch.testing.assert_close(loss, asymmetric_loss(x.float(), y))


def test_soft_iou_is_ruzicka():
    g = torch.tensor([[1.0, 1.0, 0.0, 0.0]])
    p = torch.tensor([[0.5, 1.0, 0.5, 0.0]])
    assert soft_iou(p, g).item() == pytest.approx(1.5 / 2.5)
    assert soft_iou(torch.zeros(1, 4), torch.zeros(1, 4)).item() == 1.0
    assert soft_iou(g, g).item() == 1.0
