"""Synthetic dashcam clips with exact ground truth: the default data set and the benchmarks' truth.

A vehicle follows a kinematic bicycle model through a street canyon (textured asphalt, lane
markings, curbs, verges, sidewalks, facades on both sides); a camera rigidly mounted at a known
height films it. Each frame is ray cast per pixel against the ground plane and the two facade
walls, and coloured from world-fixed, mip-mapped procedural textures, so SIFT features stay put
from frame to frame and distant texture does not shimmer.

Conventions: the world frame is the (un-pitched) vehicle frame at frame 0 with its origin at the
camera centre: x right, y down, z forward, so the ground is the plane y = camera_height. Poses
follow COLMAP, p_c = R p_w + t. Steering and yaw are positive towards +x (a right turn).

Only `plan_clip`, `render_clip` and `truth_masks` are public; nothing here writes files
(storage.synthetic does).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import cv2
import numpy as np

from ghost_tasks import geometry
from ghost_tasks.camera import Camera, max_valid_radius
from ghost_tasks.errors import GhostError
from ghost_tasks.config import MaskConfig
from ghost_tasks.masks import draw_ribbon

logger = logging.getLogger(__name__)

TURNS = ("left", "right", "s", "none")

# Path sampling step for integrating positions from the heading (m); error ~ step^2 * curvature.
PATH_STEP_M = 0.05
# Road kept behind the first frame and ahead of the last one so the view never runs out (m).
PATH_BEHIND_M = 20.0
PATH_AHEAD_M = 160.0
# Facade polyline step (m); its chord error at a 15 m radius is 2 mm.
WALL_STEP_M = 0.5
# Cells of the world grid that stores each ground point's road coordinates (s, d).
ROAD_GRID_CELL_M = 0.25
ROAD_GRID_MAX_CELLS = 2_000_000
# cv2.remap addresses source pixels with 16-bit integers, so textures stay below this size.
MAX_TEXTURE_SIDE = 30_000
# Relative-azimuth samples per image column for the per-frame facade distance table.
AZIMUTH_SAMPLES_PER_COLUMN = 2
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


@dataclass(frozen=True)
class RoadLayout:
    """Street cross-section in metres; lateral offsets d are measured from the ego lane centre."""

    lane_width: float = 3.5  # common urban lane width (3.0-3.75 m in EU/US design guides)
    lanes_left: int = 1  # lanes left of the ego lane (the oncoming one: right-hand traffic)
    curb_width: float = 0.2  # curb stone between road and verge
    verge_width: float = 1.0  # grass strip between curb and sidewalk
    sidewalk_width: float = 2.0  # paving between verge and facade; small keeps walls close (parallax)
    edge_line_inset: float = 0.25  # edge-line centre inside the road edge
    line_width: float = 0.15  # painted line width (EU: 0.12-0.15 m)
    dash_length: float = 3.0  # centre-line dash (urban marking, 3 m dash)
    dash_gap: float = 6.0  # centre-line gap (urban marking, 6 m gap)

    @property
    def road_right(self) -> float:
        return 0.5 * self.lane_width

    @property
    def road_left(self) -> float:
        return -(0.5 + self.lanes_left) * self.lane_width

    @property
    def roadside_width(self) -> float:
        return self.curb_width + self.verge_width + self.sidewalk_width

    @property
    def wall_right(self) -> float:
        return self.road_right + self.roadside_width

    @property
    def wall_left(self) -> float:
        return self.road_left - self.roadside_width

    @property
    def right_edge_line(self) -> float:
        """Lateral offset of the right edge line's centre (used by tests as a known landmark)."""
        return self.road_right - self.edge_line_inset


@dataclass(frozen=True)
class SynthConfig:
    """Everything that determines a synthetic clip; the same config and seed give the same bytes."""

    frames: int = 240  # `make dataset` clip: 24 s at 10 fps
    fps: float = 10.0  # the paper samples video at 10 fps (50 frames = 5 s horizon)
    width: int = 640  # image width (px)
    height: int = 360  # image height (px)
    camera_height: float = 1.5  # metres above the ground; dashcams sit at 1.0-2.2 m (KITTI: 1.65)
    fov_deg: float = 90.0  # horizontal field of view of the undistorted pinhole
    pitch_deg: float = 0.0  # constant downward tilt of the optical axis (positive: nose down)
    distortion: float = 0.0  # SIMPLE_RADIAL k (x_d = x (1 + k r^2)); 0 gives a PINHOLE camera
    speed: float = 8.0  # cruise speed (m/s, ~29 km/h, urban); 0.8 m per frame at 10 fps
    turn: str = "left"  # one of TURNS: a single turn, an S-bend, or straight
    turn_angle_deg: float = 90.0  # heading change of a turn; an S-bend swings +-angle/3
    min_turn_radius: float = 15.0  # tightest turn (m); must exceed the far facade's offset
    stop_frames: int = 0  # frames standing still (traffic light); 0: no stop
    deceleration: float = 2.5  # peak braking into a stop (m/s^2, comfortable urban braking)
    acceleration: float = 1.5  # peak acceleration after a stop (m/s^2)
    wheelbase: float = 2.7  # bicycle model wheelbase (m, mid-size car)
    camera_forward_offset: float = 1.5  # camera ahead of the rear axle (m, windscreen mount)
    horizon_frames: int = 50  # paper, Post Processing: the next 50 frames (5 s) form the path
    seed: int = 0  # texture, facade and building layout randomness
    layout: RoadLayout = field(default_factory=RoadLayout)
    ground_texel: float = 0.02  # ground texture resolution (m); ~2 px at the bottom of 640x360
    wall_texel: float = 0.03  # facade texture resolution (m)
    building_height_range: tuple[float, float] = (6.0, 15.0)  # facade heights (m)
    building_length_range: tuple[float, float] = (7.0, 20.0)  # facade widths along the street (m)
    fog_distance: float = 220.0  # e-folding distance of aerial haze (m); hides the far field

    def __post_init__(self) -> None:
        checks = (
            (self.frames >= 2, f"--frames must be at least 2, got {self.frames}"),
            (self.fps > 0, f"--fps must be positive, got {self.fps}"),
            (
                self.width >= 32 and self.height >= 32 and self.width % 2 == 0 and self.height % 2 == 0,
                f"--size must be even and at least 32x32, got {self.width}x{self.height}",
            ),
            (
                1.0 <= self.camera_height <= 2.2,
                f"--camera-height must be within 1.0-2.2 m, got {self.camera_height}",
            ),
            (20.0 <= self.fov_deg <= 150.0, f"--fov must be within 20-150 degrees, got {self.fov_deg}"),
            (abs(self.pitch_deg) <= 10.0, f"--pitch must be within +-10 degrees, got {self.pitch_deg}"),
            (abs(self.distortion) <= 0.5, f"--distortion must be within +-0.5, got {self.distortion}"),
            (0.0 < self.speed <= 40.0, f"--speed must be within (0, 40] m/s, got {self.speed}"),
            (self.turn in TURNS, f"--turn must be one of {', '.join(TURNS)}, got {self.turn!r}"),
            (self.stop_frames >= 0, f"--stop-frames must be >= 0, got {self.stop_frames}"),
            (self.horizon_frames >= 1, f"horizon_frames must be >= 1, got {self.horizon_frames}"),
            (
                self.min_turn_radius > max(-self.layout.wall_left, self.layout.wall_right) + 2.0,
                "min_turn_radius must exceed the facade offsets by 2 m",
            ),
        )
        for ok, message in checks:
            if not ok:
                raise GhostError(message)
        if self.stop_frames:
            start = self.stop_start_frame
            if start + self.stop_frames > self.frames - 1:
                raise GhostError(
                    f"--stop-frames {self.stop_frames} does not fit in --frames {self.frames}: the "
                    f"stop starts at frame {start} (after braking) and must end before the last frame"
                )

    @property
    def stop_start_frame(self) -> int:
        """First standing frame: a third into the clip, but never before braking could finish."""
        braking_frames = math.ceil(self.speed / self.deceleration * self.fps)
        return max(round(self.frames / 3), braking_frames)

    def camera(self) -> Camera:
        """The clip's intrinsics in COLMAP conventions (principal point at the image centre)."""
        focal = 0.5 * self.width / math.tan(math.radians(self.fov_deg) / 2.0)
        cx, cy = 0.5 * self.width, 0.5 * self.height
        if self.distortion == 0.0:
            return Camera("PINHOLE", self.width, self.height, (focal, focal, cx, cy))
        return Camera("SIMPLE_RADIAL", self.width, self.height, (focal, cx, cy, self.distortion))


@dataclass(frozen=True)
class SynthTruth:
    """Per-frame ground truth of a clip: poses (world->camera), intrinsics and vehicle state."""

    rotations: np.ndarray  # (N, 3, 3) world -> camera
    translations: np.ndarray  # (N, 3), p_c = R p_w + t
    camera: Camera
    camera_height: float
    fps: float
    horizon_frames: int
    stop: tuple[int, int] | None  # first and last standing frame, inclusive
    arclength: np.ndarray  # (N,) rear-axle distance travelled (m)
    speed: np.ndarray  # (N,) m/s
    steering: np.ndarray  # (N,) front-wheel angle (rad), positive right
    yaw: np.ndarray  # (N,) heading (rad), positive right

    @property
    def num_frames(self) -> int:
        return len(self.rotations)

    def camera_to_world(self) -> np.ndarray:
        """(N, 3, 4) [R^T | c] matrices: the KITTI odometry pose format."""
        centers = geometry.camera_centers(self.rotations, self.translations)
        return np.concatenate([self.rotations.transpose(0, 2, 1), centers[:, :, None]], axis=2)


# --------------------------------------------------------------------------- trajectory


@dataclass(frozen=True)
class _CurvatureBump:
    """A raised-cosine curvature pulse: steering in and out smoothly, as a driver does."""

    start: float  # arclength where steering starts (m)
    length: float  # arclength of the pulse (m)
    peak: float  # signed peak curvature (1/m), positive right

    def curvature(self, s: np.ndarray) -> np.ndarray:
        tau = (s - self.start) / self.length
        inside = (tau > 0.0) & (tau < 1.0)
        return np.where(inside, 0.5 * self.peak * (1.0 - np.cos(2.0 * np.pi * tau)), 0.0)

    def heading(self, s: np.ndarray) -> np.ndarray:
        """Integral of the curvature from -inf to s (closed form)."""
        tau = np.clip((s - self.start) / self.length, 0.0, 1.0)
        return 0.5 * self.peak * self.length * (tau - np.sin(2.0 * np.pi * tau) / (2.0 * np.pi))


@dataclass(frozen=True)
class _Path:
    """The rear axle's path (the ego lane centre) sampled densely by arclength."""

    s: np.ndarray
    x: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    bumps: tuple[_CurvatureBump, ...]

    def at(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.interp(s, self.s, self.x), np.interp(s, self.s, self.z), np.interp(s, self.s, self.yaw)

    def curvature(self, s: np.ndarray) -> np.ndarray:
        return sum((bump.curvature(s) for bump in self.bumps), np.zeros_like(s))


def _speed_profile(config: SynthConfig) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None]:
    """Arclength and speed per frame: cruise, or brake (cosine ramp), stand, pull away again.

    Standing frames get the very same arclength, so their poses are bit-identical.
    """
    cruise = config.speed
    times = np.arange(config.frames) / config.fps
    if not config.stop_frames:
        return cruise * times, np.full(config.frames, cruise), None
    start = config.stop_start_frame
    end = start + config.stop_frames - 1
    t_stop, t_go = start / config.fps, end / config.fps
    brake, pull = cruise / config.deceleration, cruise / config.acceleration
    t_brake = t_stop - brake
    s_stop = cruise * t_brake + 0.5 * cruise * brake
    braking = times - t_brake
    pulling = times - t_go
    standing = (times >= t_stop) & (times <= t_go)
    conditions = [standing, times <= t_brake, times < t_stop, pulling <= pull]
    arclength = np.select(
        conditions,
        [
            np.full_like(times, s_stop),
            cruise * times,
            cruise * t_brake + 0.5 * cruise * (braking + brake / np.pi * np.sin(np.pi * braking / brake)),
            s_stop + 0.5 * cruise * (pulling - pull / np.pi * np.sin(np.pi * pulling / pull)),
        ],
        s_stop + 0.5 * cruise * pull + cruise * (pulling - pull),
    )
    speed = np.select(
        conditions,
        [
            np.zeros_like(times),
            np.full_like(times, cruise),
            0.5 * cruise * (1.0 + np.cos(np.pi * braking / brake)),
            0.5 * cruise * (1.0 - np.cos(np.pi * pulling / pull)),
        ],
        cruise,
    )
    return arclength, speed, (start, end)


def _curvature_bumps(config: SynthConfig, travel: float) -> tuple[_CurvatureBump, ...]:
    """Turns centred on the clip's travelled distance, no tighter than min_turn_radius."""
    if config.turn == "none":
        return ()
    angle = math.radians(config.turn_angle_deg)
    swings = {"left": [-angle], "right": [angle], "s": [-angle / 3, angle / 3]}[config.turn]
    share = 0.4 / len(swings)  # fraction of the travel each swing takes, before the radius limit
    bumps: list[_CurvatureBump] = []
    lengths = [max(share * travel, 2.0 * abs(swing) * config.min_turn_radius) for swing in swings]
    start = 0.5 * travel - 0.5 * sum(lengths)
    for swing, length in zip(swings, lengths):
        bumps.append(_CurvatureBump(start=start, length=length, peak=2.0 * swing / length))
        start += length
    return tuple(bumps)


def _build_path(config: SynthConfig, travel: float) -> _Path:
    """Integrate the heading into positions, then move the origin to the camera at frame 0."""
    bumps = _curvature_bumps(config, travel)
    s_lo = -PATH_BEHIND_M - config.camera_forward_offset
    s_hi = travel + PATH_AHEAD_M
    s = np.arange(s_lo, s_hi + PATH_STEP_M, PATH_STEP_M)
    s = s - s[np.argmin(np.abs(s))]  # put a sample exactly at s = 0
    yaw = sum((bump.heading(s) for bump in bumps), np.zeros_like(s))
    zero = int(np.argmin(np.abs(s)))
    yaw = yaw - yaw[zero]

    def integrate(values: np.ndarray) -> np.ndarray:
        steps = 0.5 * (values[1:] + values[:-1]) * np.diff(s)
        cumulative = np.concatenate([[0.0], np.cumsum(steps)])
        return cumulative - cumulative[zero]

    x = integrate(np.sin(yaw))
    z = integrate(np.cos(yaw)) - config.camera_forward_offset
    return _Path(s=s, x=x, z=z, yaw=yaw, bumps=bumps)


def _pitch_rotation(pitch_deg: float) -> np.ndarray:
    """Camera -> vehicle rotation for a nose-down pitch (optical axis towards +y)."""
    p = math.radians(pitch_deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(p), math.sin(p)], [0.0, -math.sin(p), math.cos(p)]])


def _yaw_rotations(yaw: np.ndarray) -> np.ndarray:
    """(N, 3, 3) vehicle -> world rotations about the down axis; +yaw turns z towards +x."""
    cos, sin = np.cos(yaw), np.sin(yaw)
    zeros, ones = np.zeros_like(yaw), np.ones_like(yaw)
    rows = [(cos, zeros, sin), (zeros, ones, zeros), (-sin, zeros, cos)]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=1)


def _plan(config: SynthConfig) -> tuple[SynthTruth, _Path]:
    arclength, speed, stop = _speed_profile(config)
    path = _build_path(config, float(arclength[-1]))
    rear_x, rear_z, yaw = path.at(arclength)
    offset = config.camera_forward_offset
    centers = np.stack([rear_x + offset * np.sin(yaw), np.zeros_like(yaw), rear_z + offset * np.cos(yaw)], 1)
    camera_to_world = _yaw_rotations(yaw) @ _pitch_rotation(config.pitch_deg)
    rotations = camera_to_world.transpose(0, 2, 1)
    translations = -np.einsum("nij,nj->ni", rotations, centers)
    truth = SynthTruth(
        rotations=rotations,
        translations=translations,
        camera=config.camera(),
        camera_height=config.camera_height,
        fps=config.fps,
        horizon_frames=config.horizon_frames,
        stop=stop,
        arclength=arclength,
        speed=speed,
        steering=np.arctan(config.wheelbase * path.curvature(arclength)),
        yaw=yaw,
    )
    return truth, path


def plan_clip(config: SynthConfig) -> SynthTruth:
    """The clip's ground truth without rendering it (cheap: poses, intrinsics, vehicle state)."""
    return _plan(config)[0]


# --------------------------------------------------------------------------- truth masks


def truth_masks(
    rotations: np.ndarray,
    translations: np.ndarray,
    camera: Camera,
    camera_height: float,
    horizon_frames: int,
    masks: MaskConfig = MaskConfig(),
) -> Iterator[tuple[int, np.ndarray]]:
    """(frame, 0/255 mask) of the driven path for every frame with a full future.

    Frame i's path is its own centre and the next `horizon_frames` centres, each dropped by the
    camera height along its own camera's down axis, 1.5 x camera height wide (paper, Post
    Processing). The synthetic and KITTI benchmarks both draw truth here, with the labels' code
    and (by default) the labels' ribbon settings, so only poses and heights differ.
    """
    centers = geometry.camera_centers(rotations, translations)
    down = geometry.down_axes(rotations)
    for index in range(len(rotations) - horizon_frames):
        window = slice(index, index + horizon_frames + 1)
        track = geometry.ground_track(centers[window], down[window], camera_height)
        yield index, draw_ribbon(rotations[index], translations[index], track, down[window], camera, camera_height, masks)


# --------------------------------------------------------------------------- textures


class _MipTexture:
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
        image, map_u.reshape(rows, width), map_v.reshape(rows, width), cv2.INTER_LINEAR,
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


def _ground_texture(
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
class _Facades:
    """Both facades' texture atlas and building heights, indexed by road arclength."""

    texture: _MipTexture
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


def _facade_texture(config: SynthConfig, s_lo: float, s_hi: float, texel: float) -> _Facades:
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
    return _Facades(_MipTexture(image), heights, offsets, max_height, s_lo, texel)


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


# --------------------------------------------------------------------------- scene


@dataclass(frozen=True)
class _RoadGrid:
    """Road coordinates (s, d) of ground points on a world grid, for bilinear lookup."""

    s: np.ndarray  # (rows, cols) float32, rows along world z
    d: np.ndarray
    x0: float
    z0: float
    cell: float


def _road_grid(path: _Path, reach: float) -> _RoadGrid:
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
class _Walls:
    """Both facades as 2D polylines (top view) with the road arclength of every vertex."""

    points: np.ndarray  # (2, K, 2) x, z per side (0 left, 1 right)
    s: np.ndarray  # (K,)


def _walls(path: _Path, layout: RoadLayout) -> _Walls:
    s = np.arange(path.s[0], path.s[-1], WALL_STEP_M)
    x, z, yaw = path.at(s)
    sides = []
    for offset in (layout.wall_left, layout.wall_right):
        sides.append(np.stack([x + offset * np.cos(yaw), z - offset * np.sin(yaw)], axis=1))
    return _Walls(np.stack(sides), s)


@dataclass(frozen=True)
class _Scene:
    ground: _MipTexture
    ground_d0: float
    ground_s0: float
    ground_texel: float
    grid: _RoadGrid
    facades: _Facades
    walls: _Walls


def _build_scene(config: SynthConfig, path: _Path) -> _Scene:
    s_lo, s_hi = float(path.s[0]), float(path.s[-1])
    span = s_hi - s_lo
    ground_texel = max(config.ground_texel, span / MAX_TEXTURE_SIDE)
    wall_texel = max(config.wall_texel, span / MAX_TEXTURE_SIDE)
    ground, d0, s0 = _ground_texture(config, s_lo, s_hi, ground_texel)
    reach = max(-config.layout.wall_left, config.layout.wall_right) + 2.0
    scene = _Scene(
        ground=_MipTexture(ground),
        ground_d0=d0,
        ground_s0=s0,
        ground_texel=ground_texel,
        grid=_road_grid(path, reach),
        facades=_facade_texture(config, s_lo, s_hi, wall_texel),
        walls=_walls(path, config.layout),
    )
    logger.debug("scene: ground texture %s, road grid %s", ground.shape, scene.grid.s.shape)
    return scene


# --------------------------------------------------------------------------- rays


@dataclass(frozen=True)
class _Rays:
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


def _pixel_rays(config: SynthConfig, camera: Camera) -> _Rays:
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
    direction = np.einsum("ij,jhw->ihw", _pitch_rotation(config.pitch_deg), camera_rays)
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
    return _Rays(
        direction.astype(np.float32), valid, horizontal.astype(np.float32), length.astype(np.float32),
        azimuths, table_index.astype(np.float32), sky,
    )


# --------------------------------------------------------------------------- rendering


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
    walls: _Walls, origin: np.ndarray, yaw: float, azimuths: np.ndarray, s_cam: float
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
    config: SynthConfig, scene: _Scene, rays: _Rays, center: np.ndarray, yaw: float, s_cam: float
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
            ground_u[ground_seen], ground_v[ground_seen], (axis[0][ground_seen], axis[1][ground_seen]),
            major[ground_seen], minor[ground_seen],
        )
        image[ground_seen] = _haze(colour, (t_ground * rays.length)[ground_seen], config.fog_distance)
    wall_seen = coverage > 0.0
    if np.any(wall_seen):
        colour = facades.texture.sample(
            wall_u[wall_seen], wall_v[wall_seen], (wall_axis[0][wall_seen], wall_axis[1][wall_seen]),
            wall_major[wall_seen], wall_minor[wall_seen],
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
    truth, path = _plan(config)
    scene = _build_scene(config, path)
    rays = _pixel_rays(config, truth.camera)
    centers = geometry.camera_centers(truth.rotations, truth.translations)
    for index in range(truth.num_frames):
        yaw, arclength = float(truth.yaw[index]), float(truth.arclength[index])
        yield _render_frame(config, scene, rays, centers[index], yaw, arclength)
