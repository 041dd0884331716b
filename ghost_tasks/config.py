"""Frozen configs for every labeling step, with the paper's values as defaults.

Each field cites where its value comes from. The label version is a stable hash of these
configs plus the package version, so a changed setting writes a new label version.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field

from ghost_tasks import __version__
from ghost_tasks.errors import InputError

CAMERA_MODEL_CHOICES = (
    "auto",
    "SIMPLE_RADIAL_FISHEYE",
    "SIMPLE_RADIAL",
    "RADIAL",
    "RADIAL_FISHEYE",
    "OPENCV",
    "OPENCV_FISHEYE",
    "PINHOLE",
    "SIMPLE_PINHOLE",
)
MAPPERS = ("incremental", "global")  # SfmConfig.mapper: COLMAP's incremental mapper or GLOMAP
SFM_DEVICES = ("auto", "cpu", "cuda")  # SfmConfig.device


@dataclass(frozen=True)
class FramesConfig:
    fps: float = 10.0  # paper §III-A: "temporally subsampled at 10 fps"
    size: tuple[int, int] | None = (1280, 720)  # paper §III-A: 720x1280 (W, H); None = native
    source_fps: float = 10.0  # image folders carry no timing; KITTI and the paper run at 10 Hz
    # Frames one SfM work unit labels. The paper maps 20-minute (12,000-frame) chunks (§III-B); a
    # label needs only 5 s of poses in one model: KITTI-03 scored the same with 100-300-frame units,
    # and 600-frame ones cost more per frame than their smaller overlap saves (docs/labeling.md,
    # "Work units").
    unit_frames: int = 300
    unit_overlap: int = 50  # = mask horizon, so a unit's last owned frames keep their 5 s future
    # Frames before a unit's own range: its first owned poses get neighbours on both sides,
    # as the sequential matcher's 10-frame overlap gives every interior frame.
    unit_warmup: int = 10
    min_frames: int = 20  # below this SfM has too little baseline to make a model (measured)
    # Stored frame encoding. PNG cost 588 KiB per 720p dashcam frame (~0.6 TB for the paper's million
    # frames); JPEG at quality 95 is 126 KiB and SIFT on the decoded frame gave the
    # same IoU (docs/labeling.md, "Frames"). "png" keeps them lossless.
    image_format: str = "jpeg"
    jpeg_quality: int = 95  # at least 95: the quality that same-IoU comparison was made at

    def sampling(self) -> dict:
        """What makes the same file another video in the store (`storage.names.video_id_of`)."""
        settings = {"fps": self.fps, "size": self.size, "source_fps": self.source_fps}
        if self.image_format != "png":  # PNG stores keep the ids they had before JPEG existed
            settings |= {"image_format": self.image_format, "jpeg_quality": self.jpeg_quality}
        return settings


@dataclass(frozen=True)
class KeyframeConfig:
    # Stops in traffic make many near-identical frames that multiplied pose error ~10x
    # (measured on a 22-frame stop); frames whose median optical flow to the last keyframe
    # is below this fraction of the image diagonal are folded into that keyframe.
    min_flow_fraction: float = 0.002
    analysis_width: int = 480  # flow is measured on a downscaled copy: fast, still sub-pixel


@dataclass(frozen=True)
class SfmConfig:
    max_num_features: int = 1000  # paper §III-B: "maximum of 1,000 features per frame"
    # COLMAP's default -1 upsamples every frame 2x before SIFT; with 1000 features kept that buys
    # nothing on video: 0 extracts 3.8x and maps 1.6x faster, every frame still registered
    # (docs/labeling.md, "SfM").
    first_octave: int = 0
    # COLMAP's pixel thresholds (two-view RANSAC 4 px; mapper: initial pair 4, absolute pose 12,
    # observation filter 4) are multiplied by this; 1 keeps COLMAP's. The small-frame retry
    # (`sfm.reconstruct`) sets 0.5 with first_octave -1: SIFT then sees the frame enlarged 2x,
    # and the thresholds keep their size in those pixels.
    pixel_error_scale: float = 1.0
    # COLMAP's SIFT gives a place up to 2 orientations (2 features there): 1000 kept places are
    # ~1050-1600 features. 1 made matching (quadratic in features) cheaper at the same IoU on
    # KITTI-03 0-299 and a 1280x720 clip, but with `sift_max_pixels` it lost 5 of the 51 frames of
    # pure forward motion in kitti_forward_straight, thinned (docs/labeling.md, "Speed at 720p").
    max_num_orientations: int = 2
    # SIFT runs on the frame scaled down to at most this many pixels (COLMAP's max_image_size, set
    # per video from its frame size); keypoints come back in the frame's own pixels, so the camera,
    # heights and masks stay at full size. SIFT's cost grows with the pixels while 1000 features are
    # kept at any size: on a 1280x720 clip, 640x360's pixels extracted 3x faster at the same IoU
    # (docs/labeling.md, "Speed at 720p"). Frames this small or smaller are not scaled. None: full frame,
    # the default: on both real dashcam clips the budget failed. The interstate clip (640x360 enlarged
    # to 1280x720) registers none of its frames under it, and a unit the budget leaves mostly
    # unregistered is extracted again on the full frame (`sfm.reconstruct`, 74 of 74 there); the
    # Udacity clip registers all 89 but keeps no points on the road, so every frame is null for
    # "no ground points" (0 % yield, 5 of 5 runs; 100 % on the full frame).
    sift_max_pixels: int | None = None
    max_ratio: float = 0.7  # paper §III-B: "maximum matching ratio of 0.7"
    min_num_inliers: int = 30  # paper §III-B: "minimum number of inliers to 30"
    overlap: int = 10  # COLMAP sequential matcher default: 10 neighbours (1 s at 10 fps)
    # COLMAP's quadratic overlap adds pairs at offsets 2^k up to 512 frames (51 s): on forward
    # driving those almost never share view, so they cost matching time for no tracks.
    quadratic_overlap: bool = False
    camera_model: str = "auto"  # paper: SIMPLE_RADIAL_FISHEYE; auto picks it or SIMPLE_RADIAL per video
    auto_candidates: tuple[str, ...] = ("SIMPLE_RADIAL", "SIMPLE_RADIAL_FISHEYE")
    # `auto` maps once with the first candidate and refits the others by bundle adjustment on
    # that model (a short BA instead of another reconstruction; docs/labeling.md, "SfM"); only
    # when the first registers fewer than this share of the keyframes are the others mapped from scratch.
    auto_remap_below: float = 0.8
    intrinsics: tuple[float, ...] | None = None  # known camera params (COLMAP order), kept fixed
    focal_length_factor: float = 1.2  # COLMAP's guess f = 1.2 max(W, H) when nothing is known
    calibration_frames: int = 120  # keyframes in the self-calibration pass that picks the model
    mapper: str = "incremental"  # paper: incremental; "global" = GLOMAP
    min_model_frames: int = 20  # smaller models are dropped (too short for a 5 s horizon)
    # Forward motion gives "no good initial pair" with COLMAP's init defaults (16 deg, 0.95);
    # these relaxed values reconstructed kitti_forward_straight 51/51 (measured).
    relaxed_init_min_tri_angle: float = 4.0
    relaxed_init_max_forward_motion: float = 0.999
    relaxed_init_min_num_inliers: int = 50
    # Video starts with forward motion more often than not, so the relaxed initial pair is
    # tried first and COLMAP's defaults only when it registers under half the frames: a
    # failed default first attempt mapped every straight unit twice (docs/labeling.md, "SfM").
    relaxed_init_first: bool = True
    # A mapping that registers under `sfm.strategy.RETRY_BELOW` of its frames is tried another
    # way: the other initial pair, then every frame, then (`auto`) the other camera models from
    # scratch. The remap from the other initial pair turns this off, and COLMAP's own retry with
    # it (`sfm.colmap.map_without_relaxing`): on forward motion COLMAP's default pair registered
    # 0 of KITTI-03 0-299's 151 keyframes, and its fallback, the relaxed pair, mapped the first
    # mapping again (labels equal to it, 59 s against 28-29 s a seed remap); on the Udacity clip
    # it grew a model of 2 frames and COLMAP's relaxed thresholds then mapped the first mapping
    # again (docs/labeling.md, "Correct before discarding").
    retry_failed_mapping: bool = True
    # When this share of a unit's frames is nulled by a window rule (QcConfig: the mapping is bent),
    # the unit is mapped again from the same features: the other initial pair first, then
    # `remap_seeds` other seeds, at most `remap_attempts` mappings; the one with most ok labels
    # is kept (docs/labeling.md, "Correct before discarding").
    remap_when_implausible: float = 0.05
    remap_seeds: int = 2
    remap_attempts: int = 3
    # One camera per video (paper §III-B): a unit SfM leaves mostly unregistered (under
    # `sfm.strategy.RETRY_BELOW` of its frames) while another unit of the video mapped is mapped
    # again with that unit's camera, kept fixed, and with the initial pair's forward-motion limit at
    # `video_camera_init_max_forward_motion`: the limit guards self-calibration, whose focal a
    # straight road leaves unobservable. Measured on the last unit of the 1200-frame 1280x720 render
    # (frames 890-1199, straight after the turn; no model from either initial pair, 0 of 156
    # keyframes): the camera fixed at 640 px registered 0 with the limit at 0.999 and all 156 at
    # 1.0; self-calibrated at 1.0, all 156 at a focal of 330 px (truth 640). docs/labeling.md,
    # "Correct before discarding".
    remap_with_video_camera: bool = True
    video_camera_init_max_forward_motion: float = 1.0
    # COLMAP runs a global bundle adjustment each time the model grows by 10 % (ratio 1.1); on
    # video the local BA already holds the new frames: 1.4 cut mapping time by ~30 % at the same
    # focal (docs/labeling.md, "SfM").
    ba_global_frames_ratio: float = 1.4
    ba_global_points_ratio: float = 1.4
    # Mapping cost per frame grows with the unit (global BA over long forward-motion tracks). On a
    # 360-frame unit, leaving out points whose frames other points already cover and 20 global BA
    # iterations (COLMAP: 50) cut mapping time by ~27 %, focal within 2 px; local BA over 4 frames
    # instead of 6 was slower (benchmarks/sfm_levers.py; docs/labeling.md, "SfM").
    ba_global_ignore_redundant_points: bool = True
    ba_global_max_iterations: int = 20
    # 10 fps video is denser than SfM needs, and most (~3/4) of a 360-frame unit's mapping was
    # global BA, whose cost grows faster than the unit. Mapping every 2nd frame and registering the
    # others by PnP afterwards was ~6x faster there, the registered frames as close to the true path
    # as the mapped ones (docs/labeling.md, "SfM"). 1 maps every frame.
    map_every: int = 2
    # Shorter units map every frame: their global BAs are cheap, and thinned, the two 70-frame
    # halves of the cut clip in tests/labeling/test_units.py (35 mapped frames each) split into a
    # third model in 1 run of 2.
    map_every_from: int = 150
    # Tracks of a thinned model are half as long: its frames scored 0.986 vs 0.991 mapping every
    # frame (the 180-frame middle clip; mapped and registered frames alike). One global BA over
    # all frames after the registration gave 0.991 again, at the cost of one BA per unit.
    adjust_after_register: bool = True
    num_threads: int = field(default_factory=lambda: os.cpu_count() or 1)
    device: str = "auto"  # auto | cpu | cuda (pycolmap-cuda12 when installed)
    random_seed: int = 0  # deterministic RANSAC and mapper

    def version_dict(self) -> dict:
        """Fields that change results (thread count and device do not)."""
        values = dataclasses.asdict(self)
        values.pop("num_threads")
        values.pop("device")
        return values

    def check(self) -> None:
        """The rules between fields, one place for `ghost label` and `sfm.reconstruct`."""
        from ghost_tasks.camera import MODEL_PARAMS

        for flag, value, choices in (
            ("--camera-model", self.camera_model, CAMERA_MODEL_CHOICES),
            ("--mapper", self.mapper, MAPPERS),
            ("--device", self.device, SFM_DEVICES),
        ):
            if value not in choices:
                raise InputError(f"{flag} must be one of {', '.join(choices)}, got {value!r}")
        if not self.pixel_error_scale > 0:
            raise InputError(f"pixel_error_scale must be above 0, got {self.pixel_error_scale}")
        if self.sift_max_pixels is not None and self.sift_max_pixels < 64 * 64:
            raise InputError(f"sift_max_pixels must be at least {64 * 64}, got {self.sift_max_pixels}")
        if self.map_every < 1:
            raise InputError(f"map_every must be at least 1 (1 maps every frame), got {self.map_every}")
        if self.intrinsics is None:
            return
        if self.camera_model == "auto":
            raise InputError(
                "--intrinsics needs --camera-model, e.g. --camera-model PINHOLE --intrinsics fx,fy,cx,cy"
            )
        names = MODEL_PARAMS[self.camera_model]
        if len(self.intrinsics) != len(names):
            raise InputError(
                f"--camera-model {self.camera_model} takes {len(names)} parameters "
                f"({','.join(names)}), got {len(self.intrinsics)}"
            )


@dataclass(frozen=True)
class HeightConfig:
    roi_u_min: float = 0.20  # paper §III-C: 0.20 W < u
    roi_u_max: float = 0.80  # paper §III-C: u < 0.80 W
    roi_v_min: float = 0.75  # paper §III-C: v > 0.75 H
    # Paper: d_max = 1.0 SfM unit, which only fits its reconstruction scale. Scale-free here:
    # the radius is this many median inter-keyframe steps (20 steps gave 1.71 m for 1.65 m on KITTI-03).
    radius_in_steps: float = 20.0
    min_points: int = 8  # fewer local ground points give no per-frame estimate
    max_points: int = 400  # Theil-Sen is O(n^2): subsample the nearest points beyond this


@dataclass(frozen=True)
class MaskConfig:
    horizon_seconds: float = 5.0  # paper §III-C: "subsequent 50 frames (5 seconds)"
    width_factor: float = 1.5  # paper §III-C: "lateral width ... 1.5 x H_cam"
    near_fraction: float = 1e-3  # near clipping plane, as a fraction of the camera height
    step_fraction: float = 0.1  # ribbon resampling step, as a fraction of the camera height


@dataclass(frozen=True)
class QcConfig:
    # Paper: null frames move more than 1e-4 SfM units yet give no mask; scale-free here:
    # a frame is stationary when the path over its horizon is shorter than this x height.
    stationary_travel_fraction: float = 0.5
    min_mask_fraction: float = 1e-4  # a mask smaller than this share of the image is not valid
    min_future_fraction: float = 0.5  # share of the horizon that must be registered in the model
    # Paper §III-C: the camera is rigidly mounted on a car that follows a kinematic bicycle model.
    # Each frame's own 5 s window is held to that (ghost_tasks/motion.py), never the whole model:
    # - its direction of travel lies near its optical axis: a forward dashcam faces within ~10 deg
    #   of the car's heading, and the sideslip ahead of the rear axle adds <= ~15 deg at the
    #   tightest turns (KITTI-03's true poses: at most 7.6 deg);
    max_off_axis_deg: float = 25.0
    # - its path starts in front of the camera: at the first visible road (the bottom row under
    #   the principal point) within one ribbon width of the camera, beyond what its turn explains;
    max_near_end_widths: float = 1.0
    # - the camera turns with its path: every window frame's direction of travel stays within this
    #   of the model's median one, beyond the sideslip its curvature allows, atan(lever x curvature);
    heading_noise_deg: float = 5.0
    sideslip_lever: float = 3.0  # camera heights: a windscreen camera up to ~3 m ahead of the rear axle
    # - its path turns no tighter than a car can: a radius of at least this many camera heights
    #   (a car's tightest, ~4-5 m at the rear axle, is >= 2.5 heights for cameras up to 2 m;
    #   KITTI-03's sharp right turn is 3.6). A kink tighter than that is a pose glitch.
    min_turn_radius: float = 2.0
    travel_chord: float = 2.0  # camera heights of path one direction of travel is measured over
    # - the window's own per-frame heights agree (median |h_j - h| / h): a bent stretch of a model
    #   puts the road at different depths below its cameras.
    max_window_height_spread: float = 0.35


@dataclass(frozen=True)
class LabelConfig:
    frames: FramesConfig = field(default_factory=FramesConfig)
    keyframes: KeyframeConfig = field(default_factory=KeyframeConfig)
    sfm: SfmConfig = field(default_factory=SfmConfig)
    height: HeightConfig = field(default_factory=HeightConfig)
    masks: MaskConfig = field(default_factory=MaskConfig)
    qc: QcConfig = field(default_factory=QcConfig)

    @property
    def horizon_frames(self) -> int:
        return int(round(self.masks.horizon_seconds * self.frames.fps))

    def version_dict(self) -> dict:
        values = dataclasses.asdict(self)
        values["sfm"] = self.sfm.version_dict()
        values["package_version"] = __version__
        return values

    @property
    def label_version(self) -> str:
        """Stable hash of everything that changes labels: `v-<12 hex>`."""
        canonical = json.dumps(self.version_dict(), sort_keys=True, default=list)
        return "v-" + hashlib.sha256(canonical.encode()).hexdigest()[:12]


def parse_size(text: str, native: bool = True, multiple_of: int = 1) -> tuple[int, int] | None:
    """`1280x720` -> (1280, 720), width first; `native` -> None where native size is allowed.

    The one size parser: labeling takes any size or `native`; training sizes are multiples of
    the network's stride (`train.data.SIZE_MULTIPLE`)."""
    if text.strip().lower() == "native":
        if native:
            return None
        raise InputError(
            f"--size must be WxH here (e.g. {multiple_of * 40}x{multiple_of * 22}), not 'native'"
        )
    try:
        width, height = (int(part) for part in text.lower().split("x"))
    except ValueError:
        example = "1280x720 or 'native'" if native else f"{multiple_of * 40}x{multiple_of * 22}"
        raise InputError(f"--size must be WxH (e.g. {example}), got {text!r}") from None
    if width <= 0 or height <= 0:
        raise InputError(f"--size must be positive, got {text!r}")
    check_multiple((width, height), multiple_of)
    return width, height


def check_multiple(size: tuple[int, int], multiple_of: int) -> None:
    """Both sides of `size` multiples of `multiple_of`, or a one-line error with the nearest size."""
    width, height = size
    if width % multiple_of or height % multiple_of:
        near = "x".join(str(max(multiple_of, round(v / multiple_of) * multiple_of)) for v in size)
        raise InputError(
            f"size {width}x{height} is not a multiple of {multiple_of} on both sides; try {near}"
        )


def format_size(size: tuple[int, int] | None) -> str:
    """The inverse of `parse_size`: (1280, 720) -> `1280x720`; None -> `native`."""
    return "native" if size is None else "x".join(str(side) for side in size)
