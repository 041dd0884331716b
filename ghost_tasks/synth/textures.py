"""World-fixed procedural textures (ground, facades) and their mip-mapped, anisotropic sampling."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ghost_tasks.synth.config import SynthConfig

# Anisotropic filtering: up to 2**MAX_TAP_POWER texture taps along a pixel's long footprint axis,
# so grazing ground keeps lines crisp across the view without aliasing along it.
MAX_TAP_POWER = 3
# Points per row when sampling scattered points with cv2.remap.
REMAP_ROW = 4096
# Rows of padding between the two facades in the wall atlas, so mip levels do not bleed.
ATLAS_PADDING = 64
# Colours are BGR, 0-255.
SKY_HORIZON = np.array([228.0, 220.0, 210.0], dtype=np.float32)
SKY_ZENITH = np.array([215.0, 150.0, 85.0], dtype=np.float32)
HAZE = SKY_HORIZON
ASPHALT = (78.0, 80.0, 82.0)
CURB = (150.0, 152.0, 155.0)
GRASS = (55.0, 115.0, 70.0)
PAVING = (160.0, 168.0, 175.0)
LINE_PAINT = np.array([238.0, 240.0, 240.0], dtype=np.float32)
FACADE_PALETTE = (
    (150.0, 180.0, 205.0),  # beige render
    (60.0, 80.0, 150.0),  # brick
    (140.0, 140.0, 140.0),  # concrete
    (205.0, 210.0, 210.0),  # white render
    (150.0, 130.0, 110.0),  # blue-grey
    (115.0, 150.0, 120.0),  # pale green
    (70.0, 140.0, 190.0),  # ochre
)
# Facades on the two sides are lit differently (sun on the right), as in real streets.
FACADE_SHADE = (0.82, 1.0)


class MipTexture:
    """A BGR texture with a Gaussian pyramid, sampled trilinearly with anisotropic taps."""

    def __init__(self, image: np.ndarray) -> None:
        self.levels = [image]
        while min(self.levels[-1].shape[:2]) > 8:
            self.levels.append(cv2.pyrDown(self.levels[-1]))

    def sample(
        self,
        u: np.ndarray,
        v: np.ndarray,
        axis: tuple[np.ndarray, np.ndarray],
        major: np.ndarray,
        minor: np.ndarray,
    ) -> np.ndarray:
        """Colours (n, 3) at texel coordinates (u, v) for pixels with the given footprints.

        The footprint's long axis gets one tap per short-axis length (a power of two, at most
        2**MAX_TAP_POWER), and the mip level follows the footprint divided by the taps.
        """
        minor = np.maximum(minor, 1e-6)
        ratio = np.maximum(major / minor, 1.0)
        tap_power = np.clip(np.ceil(np.log2(ratio)), 0, MAX_TAP_POWER).astype(np.int32)
        lod = np.log2(np.maximum(major / 2.0**tap_power, minor))
        lod = np.clip(lod, 0.0, len(self.levels) - 1.0001)
        base = lod.astype(np.int32)
        frac = (lod - base)[:, None]
        group = base * (MAX_TAP_POWER + 1) + tap_power
        order = np.argsort(group, kind="stable")
        out = np.empty((len(u), 3), dtype=np.float32)
        start = 0
        for key, count in enumerate(np.bincount(group)):
            if count == 0:
                continue
            pixels = order[start : start + count]
            start += count
            level, power = divmod(key, MAX_TAP_POWER + 1)
            footprint = (u[pixels], v[pixels], axis[0][pixels], axis[1][pixels], 2**power)
            weight = frac[pixels]
            fine, coarse = self._taps(level, *footprint), self._taps(level + 1, *footprint)
            out[pixels] = (1.0 - weight) * fine + weight * coarse
        return out

    def _taps(
        self, level: int, u: np.ndarray, v: np.ndarray, axis_u: np.ndarray, axis_v: np.ndarray, taps: int
    ) -> np.ndarray:
        """Mean of `taps` samples spread along the footprint's long axis, at one pyramid level."""
        offsets = ((np.arange(taps, dtype=np.float32) + 0.5) / taps - 0.5)[:, None]
        scale = 0.5**level
        tap_u = (u[None, :] + offsets * axis_u[None, :] + 0.5) * scale - 0.5
        tap_v = (v[None, :] + offsets * axis_v[None, :] + 0.5) * scale - 0.5
        colours = _remap_points(self.levels[level], tap_u.ravel(), tap_v.ravel())
        return colours.reshape(taps, len(u), 3).mean(axis=0)


def _remap_points(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples (n, 3) float32 of an image at n points (cv2.remap wants < 32767 columns)."""
    width = REMAP_ROW
    count = len(u)
    rows = max(-(-count // width), 1)
    map_u = np.zeros(rows * width, dtype=np.float32)
    map_v = np.zeros(rows * width, dtype=np.float32)
    map_u[:count], map_v[:count] = u, v
    sampled = cv2.remap(
        image,
        map_u.reshape(rows, width),
        map_v.reshape(rows, width),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT_101,
    )
    return sampled.reshape(rows * width, -1)[:count].astype(np.float32)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cell: float) -> np.ndarray:
    """Zero-mean, unit-variance noise whose blobs are about `cell` texels across."""
    height, width = shape
    if cell <= 1.0:
        return rng.standard_normal(shape, dtype=np.float32)
    rows, cols = int(math.ceil(height / cell)) + 2, int(math.ceil(width / cell)) + 2
    coarse = rng.standard_normal((rows, cols), dtype=np.float32)
    fine = cv2.resize(coarse, (int(cols * cell), int(rows * cell)), interpolation=cv2.INTER_CUBIC)
    fine = fine[:height, :width]
    return (fine - fine.mean()) / max(float(fine.std()), 1e-6)


def _octaves(
    rng: np.random.Generator, shape: tuple[int, int], texel: float, scales: dict[float, float]
) -> np.ndarray:
    """Sum of smooth noises: {feature size in metres: amplitude}."""
    total = np.zeros(shape, dtype=np.float32)
    for size, amplitude in scales.items():
        total += amplitude * _smooth_noise(rng, shape, size / texel)
    return total


def _band_coverage(coordinate: np.ndarray, centre: float, width: float, texel: float) -> np.ndarray:
    """Anti-aliased coverage (0..1) of a band |coordinate - centre| < width/2 at texel resolution."""
    return np.clip((0.5 * width - np.abs(coordinate - centre)) / texel + 0.5, 0.0, 1.0).astype(np.float32)


def _periodic_coverage(coordinate: np.ndarray, period: float, on: float, texel: float) -> np.ndarray:
    """Anti-aliased coverage of the repeating interval [0, on) of each period."""
    phase = np.mod(coordinate, period)
    rising = np.clip(phase / texel + 0.5, 0.0, 1.0)
    falling = np.clip((on - phase) / texel + 0.5, 0.0, 1.0)
    wrap = np.clip((phase - period) / texel + 0.5, 0.0, 1.0)  # the next interval's start
    return np.maximum(np.minimum(rising, falling), wrap).astype(np.float32)


def ground_texture(
    config: SynthConfig, s_lo: float, s_hi: float, texel: float
) -> tuple[np.ndarray, float, float]:
    """Road texture indexed by road coordinates: column = arclength s, row = lateral offset d.

    Returns the uint8 image and the d of row 0 and s of column 0.
    """
    layout = config.layout
    rng = np.random.default_rng([config.seed, 1])
    d_lo, d_hi = layout.wall_left - 1.0, layout.wall_right + 1.0
    d = (d_lo + texel * np.arange(int(math.ceil((d_hi - d_lo) / texel)))).astype(np.float32)
    s = (s_lo + texel * np.arange(int(math.ceil((s_hi - s_lo) / texel)))).astype(np.float32)
    shape = (len(d), len(s))

    road = (d >= layout.road_left) & (d <= layout.road_right)
    outside = np.maximum(layout.road_left - d, d - layout.road_right)  # distance beyond the road edge
    curb = ~road & (outside <= layout.curb_width)
    verge = ~road & ~curb & (outside <= layout.curb_width + layout.verge_width)
    paving = ~road & ~curb & ~verge
    base = np.where(
        road[:, None], ASPHALT, np.where(curb[:, None], CURB, np.where(verge[:, None], GRASS, PAVING))
    ).astype(np.float32)
    amplitude = np.where(road, 1.0, np.where(verge, 1.3, 0.8)).astype(np.float32)

    # One grey modulation for all channels keeps memory at a few bytes per texel.
    # Asphalt-like grain over several scales, plus dark and light aggregate blobs.
    shade = _octaves(rng, shape, texel, {texel: 14.0, 0.06: 12.0, 0.25: 9.0, 1.0: 7.0, 4.0: 5.0})
    shade -= 45.0 * np.clip((_smooth_noise(rng, shape, 0.08 / texel) - 1.6) / 0.4, 0.0, 1.0)
    shade += 55.0 * np.clip((_smooth_noise(rng, shape, 0.04 / texel) - 2.0) / 0.4, 0.0, 1.0)
    shade *= amplitude[:, None]

    # Sidewalk paving slabs: per-slab tone and dark joints (world-fixed in road coordinates).
    slab, joint = 0.6, 0.02
    slab_rows = np.floor((d[paving] - layout.wall_left) / slab).astype(np.int64)
    slab_cols = np.floor((s - s_lo) / slab).astype(np.int64)
    tones = rng.normal(0.0, 12.0, size=(slab_rows.max() - slab_rows.min() + 1, slab_cols.max() + 1))
    joints = np.maximum(
        _periodic_coverage(d[paving] - layout.wall_left + joint / 2, slab, joint, texel)[:, None],
        _periodic_coverage(s - s_lo + joint / 2, slab, joint, texel)[None, :],
    )
    shade[paving] += tones.astype(np.float32)[slab_rows - slab_rows.min()][:, slab_cols] - 60.0 * joints
    del joints

    # Road repairs: a few darker or lighter patches of a metre or two.
    patches = np.zeros(shape, dtype=np.float32)
    for _ in range(int((s_hi - s_lo) / 12.0)):
        s0, d0 = rng.uniform(s_lo, s_hi), rng.uniform(layout.road_left, layout.road_right)
        half_s, half_d = rng.uniform(0.3, 1.5), rng.uniform(0.3, 1.0)
        corner_a = (int((s0 - half_s - s_lo) / texel), int((d0 - half_d - d_lo) / texel))
        corner_b = (int((s0 + half_s - s_lo) / texel), int((d0 + half_d - d_lo) / texel))
        cv2.rectangle(patches, corner_a, corner_b, float(rng.choice([-22.0, 18.0])), thickness=-1)
    shade[road] += patches[road]
    del patches

    # Lane markings: solid edge lines and a dashed centre line, a little worn.
    paint = np.zeros(shape, dtype=np.float32)
    for offset in (layout.road_left + layout.edge_line_inset, layout.right_edge_line):
        paint = np.maximum(paint, _band_coverage(d, offset, layout.line_width, texel)[:, None])
    dashes = _periodic_coverage(s - s_lo, layout.dash_length + layout.dash_gap, layout.dash_length, texel)
    for lane in range(layout.lanes_left):
        centre = -(0.5 + lane) * layout.lane_width
        line = _band_coverage(d, centre, layout.line_width, texel)
        paint = np.maximum(paint, line[:, None] * dashes[None, :])
    paint *= np.clip(0.8 + 0.25 * _smooth_noise(rng, shape, 0.1 / texel), 0.0, 1.0)

    image = np.empty(shape + (3,), dtype=np.uint8)
    for channel in range(3):
        colour = base[:, channel][:, None] + shade
        colour += paint * (LINE_PAINT[channel] - colour)
        image[:, :, channel] = np.clip(colour, 0, 255)
    return image, float(d_lo), float(s_lo)


@dataclass(frozen=True)
class Facades:
    """Both facades' texture atlas and building heights, indexed by road arclength."""

    texture: MipTexture
    heights: np.ndarray  # (2, columns) building height per texture column; side 0 left, 1 right
    row_offsets: tuple[int, int]  # atlas row of each side's top (height = max_height)
    max_height: float
    s_lo: float
    texel: float


class _WallCanvas:
    """One facade's texture rows, drawn in metres: `along` the street from s_lo, `up` from the ground."""

    def __init__(self, pixels: np.ndarray, texel: float) -> None:
        self.pixels = pixels
        self.texel = texel

    def point(self, along: float, up: float) -> tuple[int, int]:
        return int(round(along / self.texel)), self.pixels.shape[0] - int(round(up / self.texel))

    def rect(self, along: tuple[float, float], up: tuple[float, float], colour: np.ndarray | tuple) -> None:
        colour = tuple(float(c) for c in colour)
        cv2.rectangle(self.pixels, self.point(along[0], up[1]), self.point(along[1], up[0]), colour, -1)

    def ellipse(
        self, along: float, up: float, axes: tuple[float, float], angle: float, colour: np.ndarray
    ) -> None:
        size = (int(round(axes[0] / self.texel)), int(round(axes[1] / self.texel)))
        colour = tuple(float(c) for c in colour)
        cv2.ellipse(self.pixels, self.point(along, up), size, angle, 0, 360, colour, -1, cv2.LINE_AA)


def facade_texture(config: SynthConfig, s_lo: float, s_hi: float, texel: float) -> Facades:
    """Rows of buildings: rendered walls with window grids, shop fronts, posters and grime."""
    rng = np.random.default_rng([config.seed, 2])
    max_height = config.building_height_range[1] + 0.5
    rows = int(math.ceil(max_height / texel))
    cols = int(math.ceil((s_hi - s_lo) / texel))
    atlas = np.empty((2 * rows + ATLAS_PADDING, cols, 3), dtype=np.float32)
    atlas[:] = SKY_HORIZON
    heights = np.zeros((2, cols), dtype=np.float32)
    offsets = (0, rows + ATLAS_PADDING)
    for side, top in enumerate(offsets):
        canvas = _WallCanvas(atlas[top : top + rows], texel)
        start = 0.0
        while start < s_hi - s_lo:
            length = rng.uniform(*config.building_length_range)
            height = rng.uniform(*config.building_height_range)
            _draw_building(rng, canvas, start, start + length, height)
            first, last = canvas.point(start, 0.0)[0], min(canvas.point(start + length, 0.0)[0], cols)
            heights[side, first:last] = height
            start += length
        # Weathering and grain over the whole facade row.
        grime = _octaves(rng, (rows, cols), texel, {texel: 9.0, 0.1: 11.0, 0.6: 9.0, 3.0: 6.0})
        built = heights[side][None, :] >= (rows - np.arange(rows))[:, None] * texel
        canvas.pixels += (grime * built)[:, :, None]
        canvas.pixels *= FACADE_SHADE[side]
    image = np.clip(atlas, 0, 255).astype(np.uint8)
    return Facades(MipTexture(image), heights, offsets, max_height, s_lo, texel)


def _draw_building(
    rng: np.random.Generator, canvas: _WallCanvas, left: float, right: float, height: float
) -> None:
    """A facade with cornice, drainpipe, window grid, street-level shop fronts and posters.

    Every pane, shop front and poster gets its own random tone, so no two look alike to SIFT.
    """
    colour = np.array(FACADE_PALETTE[rng.integers(len(FACADE_PALETTE))]) * rng.uniform(0.8, 1.1)
    canvas.rect((left, right), (0.0, height), colour)
    canvas.rect((left, right), (height - 0.35, height), colour * 0.75)  # cornice
    canvas.rect((left, left + 0.15), (0.0, height), (55.0, 55.0, 60.0))  # drainpipe

    spacing = rng.uniform(2.2, 3.5)
    pane_width, pane_height = rng.uniform(0.8, 1.5), rng.uniform(1.1, 1.6)
    frame = rng.uniform(170, 235, 3)
    count = max(int((right - left) / spacing), 1)
    first = left + 0.5 * ((right - left) - count * spacing) + 0.5 * (spacing - pane_width)
    sill = 4.3
    while sill + pane_height + 0.8 < height:
        for k in range(count):
            x0 = first + k * spacing
            x1 = x0 + pane_width
            canvas.rect((x0 - 0.07, x1 + 0.07), (sill - 0.07, sill + pane_height + 0.07), frame)
            canvas.rect((x0, x1), (sill, sill + pane_height), rng.uniform(25, 95) * rng.uniform(0.7, 1.2, 3))
            if rng.random() < 0.35:  # a curtain or blind
                blind = (x0, x0 + pane_width * rng.uniform(0.3, 1.0))
                canvas.rect(blind, (sill + 0.5 * pane_height, sill + pane_height), rng.uniform(120, 230, 3))
            mullion = x0 + 0.5 * pane_width
            canvas.rect((mullion - 0.02, mullion + 0.02), (sill, sill + pane_height), frame)
        sill += 3.0

    along = left + 0.4
    while along < right - 1.5:  # street level: shop windows and doors of random widths
        width = rng.uniform(0.9, 3.5)
        glass = rng.uniform(20, 80) * rng.uniform(0.7, 1.3, 3)
        canvas.rect((along, min(along + width, right - 0.3)), (0.25, rng.uniform(2.2, 2.9)), glass)
        along += width + rng.uniform(0.6, 2.0)

    for _ in range(int(rng.integers(4, 12))):  # posters, graffiti, stains at eye level
        centre, up = rng.uniform(left, right), rng.uniform(0.3, 3.0)
        axes = (rng.uniform(0.15, 0.8), rng.uniform(0.1, 0.6))
        tone = rng.uniform(0, 255, 3)
        if rng.random() < 0.5:
            canvas.ellipse(centre, up, axes, float(rng.uniform(0, 180)), tone)
        else:
            canvas.rect((centre - axes[0], centre + axes[0]), (up - axes[1], up + axes[1]), tone)
