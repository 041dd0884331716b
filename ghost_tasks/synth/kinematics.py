"""The vehicle: speed profile (cruise, optional stop), curvature bumps, bicycle-model path and poses."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ghost_tasks.synth.config import SynthConfig, SynthTruth

# Path sampling step for integrating positions from the heading (m); error ~ step^2 * curvature.
PATH_STEP_M = 0.05
# Road kept behind the first frame and ahead of the last one so the view never runs out (m).
PATH_BEHIND_M = 20.0
PATH_AHEAD_M = 160.0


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
class DrivenPath:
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


def _build_path(config: SynthConfig, travel: float) -> DrivenPath:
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
    return DrivenPath(s=s, x=x, z=z, yaw=yaw, bumps=bumps)


def pitch_rotation(pitch_deg: float) -> np.ndarray:
    """Camera -> vehicle rotation for a nose-down pitch (optical axis towards +y)."""
    p = math.radians(pitch_deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(p), math.sin(p)], [0.0, -math.sin(p), math.cos(p)]])


def _yaw_rotations(yaw: np.ndarray) -> np.ndarray:
    """(N, 3, 3) vehicle -> world rotations about the down axis; +yaw turns z towards +x."""
    cos, sin = np.cos(yaw), np.sin(yaw)
    zeros, ones = np.zeros_like(yaw), np.ones_like(yaw)
    rows = [(cos, zeros, sin), (zeros, ones, zeros), (-sin, zeros, cos)]
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=1)


def plan_with_path(config: SynthConfig) -> tuple[SynthTruth, DrivenPath]:
    arclength, speed, stop = _speed_profile(config)
    path = _build_path(config, float(arclength[-1]))
    rear_x, rear_z, yaw = path.at(arclength)
    offset = config.camera_forward_offset
    centers = np.stack([rear_x + offset * np.sin(yaw), np.zeros_like(yaw), rear_z + offset * np.cos(yaw)], 1)
    camera_to_world = _yaw_rotations(yaw) @ pitch_rotation(config.pitch_deg)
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
    return plan_with_path(config)[0]
