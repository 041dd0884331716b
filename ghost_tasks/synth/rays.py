"""Per-pixel camera rays (distortion included) and the sky behind them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ghost_tasks.camera import Camera, max_valid_radius
from ghost_tasks.synth.config import SynthConfig
from ghost_tasks.synth.kinematics import pitch_rotation
from ghost_tasks.synth.textures import SKY_HORIZON, SKY_ZENITH

# Relative-azimuth samples per image column for the per-frame facade distance table.
AZIMUTH_SAMPLES_PER_COLUMN = 2


@dataclass(frozen=True)
class PixelRays:
    """Per-pixel rays in the vehicle frame: constant over a clip since the vehicle only yaws."""

    direction: np.ndarray  # (3, H, W), camera centre to the point at unit forward depth
    valid: np.ndarray  # (H, W) pixels inside the lens's monotonic radius
    horizontal: np.ndarray  # (H, W) |(dx, dz)|
    length: np.ndarray  # (H, W) |direction|, turns ray parameters into distances
    azimuths: np.ndarray  # (K,) relative azimuths of the facade distance table
    table_index: np.ndarray  # (H, W) fractional index into `azimuths`
    sky: np.ndarray  # (H, W, 3) float32 sky colour


def _undistort_radius(radius: np.ndarray, k: float) -> np.ndarray:
    """Invert r_d = r (1 + k r^2) by Newton's method (NaN where no monotonic root exists)."""
    r = radius.copy()
    for _ in range(30):
        r = r - (r * (1.0 + k * r * r) - radius) / (1.0 + 3.0 * k * r * r)
    residual = np.abs(r * (1.0 + k * r * r) - radius)
    return np.where((residual < 1e-9) & (r >= 0), r, np.nan)


def pixel_rays(config: SynthConfig, camera: Camera) -> PixelRays:
    """Rays through pixel centres (COLMAP convention: pixel (0, 0) is centred at (0.5, 0.5))."""
    fx, fy = camera.focal_xy
    cx, cy = camera.principal_point
    u, v = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
    xd, yd = (u - cx) / fx, (v - cy) / fy
    valid = np.ones(xd.shape, dtype=bool)
    if config.distortion:
        radius_d = np.hypot(xd, yd)
        radius = _undistort_radius(radius_d, config.distortion)
        valid = np.isfinite(radius) & (radius < max_valid_radius(camera))
        scale = np.where(valid & (radius_d > 0), np.nan_to_num(radius) / np.maximum(radius_d, 1e-12), 1.0)
        xd, yd = xd * scale, yd * scale
    camera_rays = np.stack([xd, yd, np.ones_like(xd)])
    direction = np.einsum("ij,jhw->ihw", pitch_rotation(config.pitch_deg), camera_rays)
    horizontal = np.hypot(direction[0], direction[2])
    azimuth = np.arctan2(direction[0], direction[2])
    lo, hi = azimuth[valid].min(), azimuth[valid].max()
    count = AZIMUTH_SAMPLES_PER_COLUMN * camera.width + 1
    azimuths = np.linspace(lo, hi, count)
    table_index = np.clip((azimuth - lo) / (hi - lo) * (count - 1), 0, count - 1 - 1e-6)
    elevation = np.arctan2(-direction[1], horizontal)
    blend = np.clip(elevation / (np.pi / 2), 0.0, 1.0)[:, :, None] ** 0.6
    sky = (SKY_HORIZON * (1.0 - blend) + SKY_ZENITH * blend).astype(np.float32)
    length = np.sqrt(horizontal**2 + direction[1] ** 2)
    return PixelRays(
        direction.astype(np.float32),
        valid,
        horizontal.astype(np.float32),
        length.astype(np.float32),
        azimuths,
        table_index.astype(np.float32),
        sky,
    )
