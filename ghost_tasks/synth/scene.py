"""The street canyon in world coordinates: ground texture and road grid, facade walls, their atlas."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ghost_tasks.synth.config import RoadLayout, SynthConfig
from ghost_tasks.synth.kinematics import PATH_STEP_M, DrivenPath
from ghost_tasks.synth.textures import Facades, MipTexture, facade_texture, ground_texture

logger = logging.getLogger(__name__)

# Facade polyline step (m); its chord error at a 15 m radius is 2 mm.
WALL_STEP_M = 0.5
# Cells of the world grid that stores each ground point's road coordinates (s, d).
ROAD_GRID_CELL_M = 0.25
ROAD_GRID_MAX_CELLS = 2_000_000
# cv2.remap addresses source pixels with 16-bit integers, so textures stay below this size.
MAX_TEXTURE_SIDE = 30_000


@dataclass(frozen=True)
class _RoadGrid:
    """Road coordinates (s, d) of ground points on a world grid, for bilinear lookup."""

    s: np.ndarray  # (rows, cols) float32, rows along world z
    d: np.ndarray
    x0: float
    z0: float
    cell: float


def _road_grid(path: DrivenPath, reach: float) -> _RoadGrid:
    """Project grid points onto the path (nearest sample, then two Newton steps along it)."""
    from scipy.spatial import cKDTree

    lo_x, hi_x = path.x.min() - reach, path.x.max() + reach
    lo_z, hi_z = path.z.min() - reach, path.z.max() + reach
    cell = max(ROAD_GRID_CELL_M, math.sqrt((hi_x - lo_x) * (hi_z - lo_z) / ROAD_GRID_MAX_CELLS))
    xs = np.arange(lo_x, hi_x + cell, cell)
    zs = np.arange(lo_z, hi_z + cell, cell)
    gx, gz = np.meshgrid(xs, zs)
    points = np.stack([gx.ravel(), gz.ravel()], axis=1)
    stride = max(int(round(cell / PATH_STEP_M)), 1)
    tree = cKDTree(np.stack([path.x[::stride], path.z[::stride]], axis=1))
    _, nearest = tree.query(points)
    s = path.s[::stride][nearest]
    for _ in range(3):
        x, z, yaw = path.at(s)
        s = s + (points[:, 0] - x) * np.sin(yaw) + (points[:, 1] - z) * np.cos(yaw)
    x, z, yaw = path.at(s)
    d = (points[:, 0] - x) * np.cos(yaw) - (points[:, 1] - z) * np.sin(yaw)
    shape = gx.shape
    s, d = s.reshape(shape).astype(np.float32), d.reshape(shape).astype(np.float32)
    return _RoadGrid(s, d, lo_x, lo_z, cell)


@dataclass(frozen=True)
class Walls:
    """Both facades as 2D polylines (top view) with the road arclength of every vertex."""

    points: np.ndarray  # (2, K, 2) x, z per side (0 left, 1 right)
    s: np.ndarray  # (K,)


def _walls(path: DrivenPath, layout: RoadLayout) -> Walls:
    s = np.arange(path.s[0], path.s[-1], WALL_STEP_M)
    x, z, yaw = path.at(s)
    sides = []
    for offset in (layout.wall_left, layout.wall_right):
        sides.append(np.stack([x + offset * np.cos(yaw), z - offset * np.sin(yaw)], axis=1))
    return Walls(np.stack(sides), s)


@dataclass(frozen=True)
class Scene:
    ground: MipTexture
    ground_d0: float
    ground_s0: float
    ground_texel: float
    grid: _RoadGrid
    facades: Facades
    walls: Walls


def build_scene(config: SynthConfig, path: DrivenPath) -> Scene:
    s_lo, s_hi = float(path.s[0]), float(path.s[-1])
    span = s_hi - s_lo
    ground_texel = max(config.ground_texel, span / MAX_TEXTURE_SIDE)
    wall_texel = max(config.wall_texel, span / MAX_TEXTURE_SIDE)
    ground, d0, s0 = ground_texture(config, s_lo, s_hi, ground_texel)
    reach = max(-config.layout.wall_left, config.layout.wall_right) + 2.0
    scene = Scene(
        ground=MipTexture(ground),
        ground_d0=d0,
        ground_s0=s0,
        ground_texel=ground_texel,
        grid=_road_grid(path, reach),
        facades=facade_texture(config, s_lo, s_hi, wall_texel),
        walls=_walls(path, config.layout),
    )
    logger.debug("scene: ground texture %s, road grid %s", ground.shape, scene.grid.s.shape)
    return scene
