"""Ray casting one frame against the ground plane and the facade walls, with haze; `render_clip`."""

from __future__ import annotations

import math
from collections.abc import Iterator

import cv2
import numpy as np

from ghost_tasks import geometry
from ghost_tasks.synth.config import SynthConfig
from ghost_tasks.synth.kinematics import PATH_AHEAD_M, plan_with_path
from ghost_tasks.synth.rays import PixelRays, pixel_rays
from ghost_tasks.synth.scene import WALL_STEP_M, Scene, Walls, build_scene
from ghost_tasks.synth.textures import HAZE


def _footprints(u: np.ndarray, v: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
    """Per-pixel texel footprint from screen-space differences of texture coordinates (H, W).

    Each axis takes the smaller of its forward and backward difference, so an occlusion edge
    (a jump in u, v) is not mistaken for a huge footprint. NaN marks pixels without coordinates.
    Returns the long axis vector (du, dv), its length and the short axis length.
    """

    def derivative(axis: int) -> tuple[np.ndarray, np.ndarray]:
        du, dv = np.diff(u, axis=axis), np.diff(v, axis=axis)
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        forward = [np.pad(a, pad, constant_values=np.nan) for a in (du, dv)]
        pad[axis] = (1, 0)
        backward = [np.pad(a, pad, constant_values=np.nan) for a in (du, dv)]
        forward_size = np.abs(forward[0]) + np.abs(forward[1])
        backward_size = np.abs(backward[0]) + np.abs(backward[1])
        use_forward = ~(backward_size < forward_size)  # NaN comparisons are False
        use_forward &= ~np.isnan(forward_size) | np.isnan(backward_size)
        picked = [np.where(use_forward, f, b) for f, b in zip(forward, backward)]
        return tuple(np.nan_to_num(p, nan=0.0) for p in picked)

    xu, xv = derivative(1)
    yu, yv = derivative(0)
    x_len, y_len = np.hypot(xu, xv), np.hypot(yu, yv)
    x_major = x_len >= y_len
    axis = (np.where(x_major, xu, yu), np.where(x_major, xv, yv))
    return axis, np.maximum(x_len, y_len), np.minimum(x_len, y_len)


def _facade_table(
    walls: Walls, origin: np.ndarray, yaw: float, azimuths: np.ndarray, s_cam: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Horizontal distance, road arclength and side of the first facade hit per azimuth."""
    window = (walls.s >= s_cam - 10.0) & (walls.s <= s_cam + PATH_AHEAD_M)
    index = np.nonzero(window)[0]
    index = index[index < len(walls.s) - 1]
    starts = walls.points[:, index].reshape(-1, 2)
    edges = (walls.points[:, index + 1] - walls.points[:, index]).reshape(-1, 2)
    seg_s = np.tile(walls.s[index], 2)
    seg_side = np.repeat([0, 1], len(index))
    rays = np.stack([np.sin(yaw + azimuths), np.cos(yaw + azimuths)], axis=1)
    rel = starts - origin
    denom = rays[:, None, 0] * edges[None, :, 1] - rays[:, None, 1] * edges[None, :, 0]
    safe = np.where(np.abs(denom) > 1e-12, denom, np.inf)
    t = (rel[:, 0] * edges[:, 1] - rel[:, 1] * edges[:, 0])[None, :] / safe
    frac = (rel[None, :, 0] * rays[:, None, 1] - rel[None, :, 1] * rays[:, None, 0]) / safe
    hit = (t > 1e-6) & (frac >= 0.0) & (frac <= 1.0)
    t = np.where(hit, t, np.inf)
    best = np.argmin(t, axis=1)
    rows = np.arange(len(azimuths))
    distance = t[rows, best]
    arclength = seg_s[best] + frac[rows, best] * WALL_STEP_M
    side = np.where(np.isfinite(distance), seg_side[best], -1)
    return distance, arclength, side


def _interpolate_table(
    table_index: np.ndarray, distance: np.ndarray, arclength: np.ndarray, side: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel facade hit from the azimuth table: linear within a facade, nearest across edges."""
    low = np.minimum(table_index.astype(np.int64), len(distance) - 2)
    frac = table_index - low
    high = low + 1
    d0, d1 = distance[low], distance[high]
    with np.errstate(invalid="ignore"):  # inf - inf where neither azimuth hits a facade
        close = np.abs(d0 - d1) < 0.05 * np.minimum(d0, d1) + 0.2
        same = (side[low] == side[high]) & (side[low] >= 0) & close
        nearest = np.where(frac < 0.5, low, high)
        dist = np.where(same, d0 + frac * (d1 - d0), distance[nearest])
        s = np.where(same, arclength[low] + frac * (arclength[high] - arclength[low]), arclength[nearest])
    return dist, s, np.where(same, side[low], side[nearest])


def _render_frame(
    config: SynthConfig, scene: Scene, rays: PixelRays, center: np.ndarray, yaw: float, s_cam: float
) -> np.ndarray:
    """One frame: ground and facade hits per pixel, textured, hazed, composited over the sky."""
    camera_height = np.float32(config.camera_height)
    dx, dy, dz = rays.direction
    origin = np.array([center[0], center[2]])
    cos, sin = np.float32(math.cos(yaw)), np.float32(math.sin(yaw))

    # Ground: hit of every downward ray with the plane, looked up in road coordinates.
    below = rays.valid & (dy > 1e-6)
    t_ground = np.where(below, camera_height / np.where(below, dy, 1.0), np.nan).astype(np.float32)
    local_x, local_z = t_ground * dx, t_ground * dz
    grid = scene.grid
    per_cell = np.float32(1.0 / grid.cell)
    gx = (cos * local_x + sin * local_z) * per_cell + np.float32((origin[0] - grid.x0) / grid.cell)
    gz = (cos * local_z - sin * local_x) * per_cell + np.float32((origin[1] - grid.z0) / grid.cell)
    road_s = cv2.remap(grid.s, gx, gz, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    road_d = cv2.remap(grid.d, gx, gz, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    ground_u = np.where(below, (road_s - scene.ground_s0) / scene.ground_texel, np.nan)
    ground_v = np.where(below, (road_d - scene.ground_d0) / scene.ground_texel, np.nan)

    # Facades: first wall hit per azimuth, and the hit's height above the ground.
    table = _facade_table(scene.walls, origin, yaw, rays.azimuths, s_cam)
    wall_horizontal, wall_s, wall_side = _interpolate_table(rays.table_index, *table)
    has_wall = rays.valid & (wall_side >= 0)
    t_wall = np.where(has_wall, wall_horizontal / rays.horizontal, np.nan).astype(np.float32)
    hit_height = camera_height - t_wall * dy
    facades = scene.facades
    side = np.clip(wall_side, 0, 1)
    wall_u = np.where(has_wall, (wall_s - facades.s_lo) / facades.texel, np.nan).astype(np.float32)
    row_offsets = np.asarray(facades.row_offsets, dtype=np.float32)
    wall_v = row_offsets[side] + (facades.max_height - hit_height) / facades.texel
    column = np.clip(np.nan_to_num(wall_u).astype(np.int64), 0, facades.heights.shape[1] - 1)
    building = facades.heights[side, column]
    wall_axis, wall_major, wall_minor = _footprints(wall_u, wall_v)
    # Anti-aliased facade coverage at its foot (against the ground) and top (against the sky).
    metres_per_pixel = np.maximum(np.hypot(*wall_axis) * facades.texel, 1e-6)
    coverage = np.clip(0.5 + np.minimum(hit_height, building - hit_height) / metres_per_pixel, 0.0, 1.0)
    coverage = np.where(has_wall, coverage, 0.0)

    image = rays.sky.copy()
    ground_seen = below & (coverage < 1.0) & (~has_wall | (hit_height < 0.5 * building))
    if np.any(ground_seen):
        axis, major, minor = _footprints(ground_u, ground_v)
        colour = scene.ground.sample(
            ground_u[ground_seen],
            ground_v[ground_seen],
            (axis[0][ground_seen], axis[1][ground_seen]),
            major[ground_seen],
            minor[ground_seen],
        )
        image[ground_seen] = _haze(colour, (t_ground * rays.length)[ground_seen], config.fog_distance)
    wall_seen = coverage > 0.0
    if np.any(wall_seen):
        colour = facades.texture.sample(
            wall_u[wall_seen],
            wall_v[wall_seen],
            (wall_axis[0][wall_seen], wall_axis[1][wall_seen]),
            wall_major[wall_seen],
            wall_minor[wall_seen],
        )
        colour = _haze(colour, (t_wall * rays.length)[wall_seen], config.fog_distance)
        alpha = coverage[wall_seen][:, None]
        image[wall_seen] = alpha * colour + (1.0 - alpha) * image[wall_seen]
    image[~rays.valid] = 0.0
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)


def _haze(colour: np.ndarray, distance: np.ndarray, fog_distance: float) -> np.ndarray:
    """Aerial perspective: blend towards the horizon colour with distance."""
    clear = np.exp(-distance / fog_distance)[:, None]
    return colour * clear + HAZE * (1.0 - clear)


def render_clip(config: SynthConfig) -> Iterator[np.ndarray]:
    """BGR uint8 frames of the clip, in order; `plan_clip(config)` gives their ground truth."""
    truth, path = plan_with_path(config)
    scene = build_scene(config, path)
    rays = pixel_rays(config, truth.camera)
    centers = geometry.camera_centers(truth.rotations, truth.translations)
    for index in range(truth.num_frames):
        yaw, arclength = float(truth.yaw[index]), float(truth.arclength[index])
        yield _render_frame(config, scene, rays, centers[index], yaw, arclength)
