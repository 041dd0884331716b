"""SfM on real footage: the forward-motion KITTI excerpt that COLMAP's default init cannot start."""

from pathlib import Path

import numpy as np
import pytest

from ghost_tasks import geometry
from ghost_tasks.config import SfmConfig
from ghost_tasks.errors import GhostError
from ghost_tasks.progress import ProgressEvent, Stage
from ghost_tasks.sfm import SfmFailure, reconstruct

FORWARD = Path(__file__).resolve().parents[3] / "shared" / "data" / "kitti_forward_straight"


def kitti_centers(path: Path) -> np.ndarray:
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    return rows[:, :, 3]


@pytest.mark.parametrize("relaxed_first", [True, False], ids=["relaxed-first", "default-then-relaxed"])
def test_forward_motion_excerpt_reconstructs(tmp_path, relaxed_first):
    # CI lays ../shared beside the clone; a missing excerpt is a broken set-up, not a skip.
    assert FORWARD.is_dir(), f"real KITTI excerpt missing: {FORWARD}"
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    config = SfmConfig(camera_model="SIMPLE_RADIAL", num_threads=2, relaxed_init_first=relaxed_first)
    events = []
    result = reconstruct(FORWARD / "image_l", names, tmp_path, config, events.append)
    assert result.models, result.notes
    # Each COLMAP stage reports its start and its final count (the watcher's heartbeat in between).
    finals = {event.stage: (event.done, event.total) for event in events}
    assert finals[Stage.EXTRACT] == (len(names), len(names))
    assert finals[Stage.MATCH][0] == finals[Stage.MATCH][1] > 0
    assert finals[Stage.MAP][0] >= 0.9 * len(names) and finals[Stage.MAP][1] == len(names)
    assert [event.stage for event in events if event.done == 0][:2] == [Stage.EXTRACT, Stage.MATCH]
    model = result.models[0]
    assert model.num_frames >= 0.9 * len(names)
    # Relaxed first maps once; COLMAP's default init first fails on pure forward motion and retries.
    retried = [note for note in result.notes if "init registered" in note]
    if relaxed_first:
        assert not retried, result.notes
    else:
        assert retried and "relaxed init registered" in retried[0], result.notes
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


def test_the_watcher_reports_while_a_silent_call_runs(monkeypatch):
    import threading

    from ghost_tasks import sfm

    monkeypatch.setattr(sfm, "PROGRESS_INTERVAL_S", 0.02)
    events, count, finished = [], [0], threading.Event()

    def silent_call():  # stands in for a COLMAP call that says nothing until it returns
        for _ in range(10):
            count[0] += 1
            finished.wait(0.02)

    with sfm._Watcher(events.append, Stage.EXTRACT, 10, lambda: count[0]):
        silent_call()
    heartbeats = [event.done for event in events[1:-1]]
    assert events[0] == ProgressEvent(Stage.EXTRACT, 0, 10) and events[-1] == ProgressEvent(
        Stage.EXTRACT, 10, 10
    )
    assert len(heartbeats) >= 3 and heartbeats == sorted(
        heartbeats
    )  # reported during the call, never backwards


def test_the_watcher_survives_a_locked_or_missing_database(tmp_path, monkeypatch):
    from ghost_tasks import sfm

    monkeypatch.setattr(sfm, "PROGRESS_INTERVAL_S", 0.01)
    events = []
    with sfm._Watcher(events.append, Stage.MATCH, 5, sfm._count_rows(tmp_path / "none.db", "matches")):
        import time

        time.sleep(0.05)
    assert events[0] == ProgressEvent(Stage.MATCH, 0, 5) and events[-1] == ProgressEvent(Stage.MATCH, 5, 5)


def test_the_mapper_gets_the_video_settings_of_the_config(tmp_path, monkeypatch):
    """Each SfmConfig lever reaches COLMAP's options (issue 10: measured in docs/labeling.md)."""
    import pycolmap

    from ghost_tasks import sfm

    seen = {}

    def fake_mapping(database, image_dir, out_dir, options, next_image_callback=None):
        seen["options"] = options
        return {}

    monkeypatch.setattr(pycolmap, "incremental_mapping", fake_mapping)
    monkeypatch.setattr(sfm, "_num_images", lambda database: 0)
    config = SfmConfig(num_threads=1)
    sfm._map(tmp_path / "db", tmp_path, tmp_path, config, relaxed=True, fixed=False)
    options = seen["options"]
    assert options.ba_global_frames_ratio == config.ba_global_frames_ratio
    assert options.ba_global_max_num_iterations == config.ba_global_max_iterations == 20
    assert (
        options.mapper.ba_global_ignore_redundant_points3D is config.ba_global_ignore_redundant_points is True
    )
    assert options.mapper.init_min_tri_angle == config.relaxed_init_min_tri_angle
