"""Synthetic clips: files, bicycle-model poses, stops, truth masks, camera geometry, determinism."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from ghost_cli import synth as synth_cli
from ghost_tasks import geometry
from ghost_tasks.camera import project_points
from ghost_tasks.errors import GhostError
from ghost_tasks.synth import SynthConfig, plan_clip, render_clip, write_synthetic_clip
from ghost_tasks.synth import clip as synthetic

# Coarse textures keep scene building cheap; the geometry is the same as the defaults.
FAST = dict(ground_texel=0.04, wall_texel=0.06)
CLIP = SynthConfig(frames=64, width=192, height=108, stop_frames=8, turn="left", seed=3, **FAST)


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_synthetic_clip(tmp_path_factory.mktemp("synth") / "clip", CLIP, progress=False)


def _kitti_poses(folder: Path) -> np.ndarray:
    return np.loadtxt(folder / "poses.txt").reshape(-1, 3, 4)


def _video_frames(path: Path) -> list[np.ndarray]:
    capture = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            return frames
        frames.append(frame)


def test_clip_files_agree_on_frame_count(clip: Path) -> None:
    truth = json.loads((clip / "truth.json").read_text())
    frames = _video_frames(clip / "video.mp4")
    assert len(frames) == len(_kitti_poses(clip)) == truth["num_frames"] == CLIP.frames
    assert frames[0].shape == (CLIP.height, CLIP.width, 3)
    assert truth["camera"] == {"model": "PINHOLE", "params": list(CLIP.camera().params)}
    assert truth["horizon_frames"] == 50 and truth["config"]["seed"] == CLIP.seed
    masks = sorted(path.name for path in (clip / "masks").iterdir())
    assert masks == [f"{index:06d}.png" for index in range(CLIP.frames - 50)]
    assert not [p for p in clip.parent.iterdir() if p.name.startswith(".")], "staging folder left behind"


def test_poses_follow_kinematic_bicycle_model(clip: Path) -> None:
    """Heading changes by tan(steering) / wheelbase per metre; the rear axle never slips sideways."""
    vehicle = json.loads((clip / "truth.json").read_text())["vehicle"]
    arclength, steering = np.array(vehicle["arclength_m"]), np.array(vehicle["steering_rad"])
    poses = _kitti_poses(clip)
    yaw = np.arctan2(poses[:, 0, 2], poses[:, 2, 2])  # optical axis heading, positive right
    assert np.abs(steering).max() > 0.05, "the test clip should contain part of a turn"
    curvature = np.tan(steering) / CLIP.wheelbase
    predicted = 0.5 * (curvature[1:] + curvature[:-1]) * np.diff(arclength)
    np.testing.assert_allclose(np.diff(yaw), predicted, atol=2e-4)
    assert np.all(np.diff(yaw) <= 1e-9), "a left turn only ever decreases the heading"

    forward = np.stack([np.sin(yaw), np.zeros_like(yaw), np.cos(yaw)], axis=1)
    rear_axle = poses[:, :, 3] - CLIP.camera_forward_offset * forward
    step = np.diff(rear_axle, axis=0)
    moving = np.linalg.norm(step, axis=1) > 1e-6
    mid_heading = 0.5 * (yaw[1:] + yaw[:-1])
    lateral = step[:, 0] * np.cos(mid_heading) - step[:, 2] * np.sin(mid_heading)
    np.testing.assert_allclose(lateral[moving], 0.0, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), np.diff(arclength), atol=1e-3)
    np.testing.assert_allclose(poses[:, 1, 3], 0.0, atol=1e-12)  # camera stays at its height


def test_stop_frames_stand_still(clip: Path) -> None:
    truth = json.loads((clip / "truth.json").read_text())
    start, end = truth["stop"]
    assert end - start + 1 == CLIP.stop_frames
    poses = _kitti_poses(clip)
    displacement = np.linalg.norm(np.diff(poses[:, :, 3], axis=0), axis=1)
    assert np.all(displacement[start:end] == 0.0)
    assert np.all(poses[start : end + 1] == poses[start])
    assert displacement[start - 1] > 0.0 and displacement[end] > 0.0
    speed = np.array(truth["vehicle"]["speed_m_s"])
    assert np.all(np.diff(speed[: start + 1]) <= 0.0) and speed[start] == 0.0


def test_truth_masks_cover_the_path_ahead(clip: Path) -> None:
    for path in sorted((clip / "masks").iterdir()):
        mask = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        assert mask.shape == (CLIP.height, CLIP.width) and set(np.unique(mask)) <= {0, 255}
        assert mask[-1, CLIP.width // 2] == 255, f"{path.name}: ribbon should start under the camera"
        assert (mask > 0).mean() > 0.05, path.name


@pytest.mark.parametrize(
    "overrides",
    [
        dict(camera_height=1.2),
        dict(camera_height=2.0),
        dict(camera_height=1.65, pitch_deg=3.0, distortion=-0.08),
    ],
)
def test_lane_line_lands_where_the_camera_height_puts_it(overrides: dict) -> None:
    """Project the right edge line (a known world line on the ground) and find it in the pixels."""
    config = SynthConfig(frames=2, width=320, height=180, turn="none", **FAST, **overrides)
    truth = plan_clip(config)
    image = next(render_clip(config)).astype(np.float32).mean(axis=2)
    depth = np.linspace(2.0, 30.0, 600)
    lateral, ground = config.layout.right_edge_line, config.camera_height
    line = np.stack([np.full_like(depth, lateral), np.full_like(depth, ground), depth], axis=1)
    pixels, valid = project_points(truth.camera, line @ truth.rotations[0].T + truth.translations[0])
    assert valid.all()
    near, far = np.interp([3.0, 8.0], depth, pixels[:, 1])
    errors = []
    for row in range(int(np.ceil(far)), min(int(near), config.height)):
        # Pixel index i spans [i, i + 1) in COLMAP's convention: compare at the row's centre.
        expected = np.interp(row + 0.5, pixels[::-1, 1], pixels[::-1, 0])
        columns = np.arange(int(expected) - 4, int(expected) + 5)
        values = image[row, columns]
        background = np.median(image[row, int(expected) - 12 : int(expected) - 4])
        assert values.max() > background + 40.0, f"no lane paint near ({expected:.1f}, {row})"
        weight = np.clip(values - 0.5 * (background + values.max()), 0.0, None)
        found = (weight * (columns + 0.5)).sum() / weight.sum()
        errors.append(found - expected)
    # A 5% camera-height error would move the line by ~2 px here; paint wear and asphalt flecks
    # scatter single rows by up to ~1 px, so judge the median and the bias.
    assert len(errors) > 10 and np.median(np.abs(errors)) < 0.35 and abs(np.mean(errors)) < 0.2, errors
    assert truth.camera.model == ("SIMPLE_RADIAL" if config.distortion else "PINHOLE")


def test_same_seed_same_clip_other_seed_other_textures() -> None:
    config = SynthConfig(frames=3, width=96, height=54, **FAST)
    first, again = list(render_clip(config)), list(render_clip(config))
    other = list(render_clip(dataclasses.replace(config, seed=config.seed + 1)))
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not np.array_equal(first[0], other[0])
    reseeded = plan_clip(dataclasses.replace(config, seed=9))
    np.testing.assert_array_equal(plan_clip(config).rotations, reseeded.rotations)


def test_truth_masks_use_own_down_axes_when_pitched() -> None:
    """The ribbon is the centres dropped along each camera's down axis (paper, Post Processing)."""
    truth = plan_clip(SynthConfig(frames=60, width=96, height=54, pitch_deg=5.0, turn="none"))
    centers = geometry.camera_centers(truth.rotations, truth.translations)
    track = geometry.ground_track(centers, geometry.down_axes(truth.rotations), truth.camera_height)
    expected = truth.camera_height * math.cos(math.radians(5.0))
    np.testing.assert_allclose(track[:, 1], expected)


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="ghost")
    synth_cli.register(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--size", "640by360"], "--size"),
        (["--size", "641x360"], "even"),
        (["--camera-height", "3.0"], "--camera-height"),
        (["--frames", "60", "--stop-frames", "50"], "--stop-frames"),
    ],
)
def test_cli_rejects_bad_arguments_in_one_line(tmp_path: Path, argv: list[str], message: str) -> None:
    args = _parse(["synth", str(tmp_path / "out"), *argv])
    with pytest.raises(GhostError, match=message) as error:
        args.func(args)
    assert "\n" not in str(error.value)
    assert not (tmp_path / "out").exists()


def test_crash_leaves_no_clip_and_foreign_folders_are_refused(tmp_path: Path, monkeypatch) -> None:
    def exploding_frames(config):
        yield np.zeros((config.height, config.width, 3), np.uint8)
        raise RuntimeError("renderer crashed")

    monkeypatch.setattr(synthetic, "render_clip", exploding_frames)
    with pytest.raises(RuntimeError):
        write_synthetic_clip(tmp_path / "clip", SynthConfig(frames=4, width=64, height=36), progress=False)
    assert list(tmp_path.iterdir()) == []

    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "holiday.jpg").write_bytes(b"")
    with pytest.raises(GhostError, match="not a synthetic clip"):
        write_synthetic_clip(foreign, SynthConfig(frames=4, width=64, height=36), progress=False)
