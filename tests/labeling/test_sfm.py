"""SfM on real footage: the forward-motion KITTI excerpt that COLMAP's default init cannot start."""

from pathlib import Path

import numpy as np
import pytest

from ghost_tasks import geometry
from ghost_tasks.config import SfmConfig
from ghost_tasks.errors import GhostError
from ghost_tasks.sfm import SfmFailure, reconstruct

FORWARD = Path(__file__).resolve().parents[3] / "shared" / "data" / "kitti_forward_straight"


def kitti_centers(path: Path) -> np.ndarray:
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    return rows[:, :, 3]


def test_forward_motion_excerpt_reconstructs(tmp_path):
    # CI lays ../shared beside the clone; a missing excerpt is a broken set-up, not a skip.
    assert FORWARD.is_dir(), f"real KITTI excerpt missing: {FORWARD}"
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    config = SfmConfig(camera_model="SIMPLE_RADIAL", num_threads=2)
    result = reconstruct(FORWARD / "image_l", names, tmp_path, config)
    assert result.models, result.notes
    model = result.models[0]
    assert model.num_frames >= 0.9 * len(names)
    assert any("relaxed init" in note for note in result.notes), result.notes
    truth = kitti_centers(FORWARD / "poses.txt")[model.frame_indices]
    estimated = geometry.camera_centers(model.rotations, model.translations)
    scale, rotation, translation = geometry.umeyama_similarity(estimated, truth)
    aligned = scale * estimated @ rotation.T + translation
    path_length = np.linalg.norm(np.diff(truth, axis=0), axis=1).sum()
    trajectory_error = np.sqrt(np.mean(np.sum((aligned - truth) ** 2, axis=1)))
    assert trajectory_error < 0.01 * path_length
    assert (tmp_path / "sparse").exists() and result.model_dirs[0].joinpath("images.bin").exists()


def test_bad_settings_are_user_errors(tmp_path):
    with pytest.raises(GhostError, match="unknown camera model"):
        reconstruct(tmp_path, ["000000.png"] * 30, tmp_path, SfmConfig(camera_model="FANCY"))
    with pytest.raises(GhostError, match="--intrinsics needs --camera-model"):
        reconstruct(tmp_path, ["000000.png"] * 30, tmp_path, SfmConfig(intrinsics=(1.0, 1.0, 1.0, 1.0)))
    with pytest.raises(SfmFailure, match="too few frames"):
        reconstruct(tmp_path, ["000000.png"] * 3, tmp_path, SfmConfig())
