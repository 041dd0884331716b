"""What determines a synthetic clip (SynthConfig, RoadLayout) and the truth it comes with (SynthTruth)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ghost_tasks import geometry
from ghost_tasks.camera import Camera
from ghost_tasks.errors import GhostError

TURNS = ("left", "right", "s", "none")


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
    # Metres above the ground; dashcams sit at 1.0-2.2 m (KITTI: 1.65), a low sports car's at
    # ~0.8 m and a van's or truck's at ~2.5 m: the range the accuracy sweep covers
    # (benchmarks/label_sweep.py).
    camera_height: float = 1.5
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
                0.8 <= self.camera_height <= 2.5,
                f"--camera-height must be within 0.8-2.5 m, got {self.camera_height}",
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
