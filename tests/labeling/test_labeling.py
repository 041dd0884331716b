"""label_unit's orchestration around SfM: a bent mapping is mapped again from the same features,
and QC judges every frame by its own window."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from ghost_tasks import labeling
from ghost_tasks.camera_height import HeightEstimate
from ghost_tasks.config import LabelConfig
from ghost_tasks.frames import WorkUnit
from ghost_tasks.sfm import SfmResult

from .conftest import make_model

FRAMES = 60


@pytest.fixture
def frame_paths(tmp_path):
    """Distinct noise frames: every frame is its own keyframe."""
    rng = np.random.default_rng(0)
    paths = []
    for index in range(FRAMES):
        path = tmp_path / "frames" / f"{index:06d}.png"
        path.parent.mkdir(exist_ok=True)
        cv2.imwrite(str(path), rng.integers(0, 255, (90, 160, 3), dtype=np.uint8))
        paths.append(path)
    return paths


class StandInSfm:
    """Replaces `reconstruct`: hands out the given models in turn (None: a mapping that registered
    nothing) and records each call."""

    def __init__(self, *models):
        self.models, self.calls = list(models), []

    def __call__(self, image_dir, names, work_dir, config, progress=None, features=None):
        self.calls.append((config, work_dir, features))
        model = self.models.pop(0)
        models = () if model is None else (model,)
        return SfmResult(models, "PINHOLE", (), ("mapped",), work_dir / "features.db")


def label(frame_paths, tmp_path, config=LabelConfig()):
    return labeling.label_unit(frame_paths, WorkUnit(0, 0, 0, FRAMES, FRAMES), 100, tmp_path / "work", config)


def test_a_bent_mapping_is_mapped_again_from_its_own_features(
    frame_paths, tmp_path, straight_drive, monkeypatch
):
    """Every camera 40 deg off its path: no frame is plausible, so the unit is mapped again."""
    sfm = StandInSfm(straight_drive(frames=FRAMES, yaw_deg=40.0), straight_drive(frames=FRAMES))
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    result = label(frame_paths, tmp_path)
    (first, first_dir, first_features), (second, second_dir, second_features) = sfm.calls
    assert first_features is None and second_features == first_dir / "features.db"  # no new extraction
    assert first.relaxed_init_first and not second.relaxed_init_first
    # Alone: where it fails, its fallback (the relaxed pair) would map the first mapping again.
    assert first.retry_failed_mapping and not second.retry_failed_mapping
    assert second_dir != first_dir  # the second mapping does not overwrite the first's models
    assert {label.status for label in result.labels[:9]} == {"ok"}
    assert result.sfm.notes[-1] == (
        "mapped again (first mapping: 0 ok, 35 implausible; default initial pair: 35 ok, 0 implausible): "
        "kept the default initial pair"
    )


def test_a_retry_s_settings_are_what_the_unit_is_mapped_again_with(
    frame_paths, tmp_path, straight_drive, monkeypatch
):
    """`sfm.reconstruct` may extract a unit again with other settings (a small frame, enlarged);
    mapping again from those features keeps that retry's thresholds."""
    enlarged = replace(LabelConfig().sfm, first_octave=-1, pixel_error_scale=0.5)

    class RetriedSfm(StandInSfm):
        def __call__(self, *args, **kwargs):
            return replace(super().__call__(*args, **kwargs), config=enlarged)

    sfm = RetriedSfm(straight_drive(frames=FRAMES, yaw_deg=40.0), straight_drive(frames=FRAMES))
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    label(frame_paths, tmp_path)
    (first, _, _), (second, _, features) = sfm.calls
    assert first.pixel_error_scale == 1.0 and features is not None
    assert second.pixel_error_scale == 0.5 and second.first_octave == -1
    assert not second.relaxed_init_first  # still the remap's own change


def test_the_mapping_with_most_ok_labels_is_kept(frame_paths, tmp_path, straight_drive, monkeypatch):
    bent = straight_drive(frames=FRAMES, yaw_deg=40.0)
    sfm = StandInSfm(bent, bent, bent, bent)
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    result = label(frame_paths, tmp_path)
    assert [call[0].random_seed for call in sfm.calls] == [0, 0, 1, 2]  # the other pair, then two seeds
    assert [call[0].retry_failed_mapping for call in sfm.calls] == [True, False, True, True]
    assert len(sfm.calls) == 1 + LabelConfig().sfm.remap_attempts
    assert result.sfm.notes[-1].endswith("kept the first mapping")  # all as bad: the first stays
    assert {label.status for label in result.labels[:9]} == {"null"}
    assert result.labels[0].reason.startswith("implausible path: it leaves 40 deg off the camera's axis")


def partly_bent(straight_drive):
    """A straight drive with its first 5 of 60 cameras turned 40 deg off their path."""
    clean = straight_drive(frames=FRAMES)
    turned = straight_drive(frames=FRAMES, yaw_deg=40.0)
    rotations, translations = clean.rotations.copy(), clean.translations.copy()
    rotations[:5], translations[:5] = turned.rotations[:5], turned.translations[:5]
    return replace(clean, rotations=rotations, translations=translations)


@pytest.mark.parametrize(
    ("first", "other_pair", "tried"),
    [
        # KITTI-03 0-299's forward motion: the default pair registered 0 of 151 keyframes.
        (
            lambda drive: drive(frames=FRAMES, yaw_deg=40.0),
            lambda drive: None,
            "0 ok, 35 implausible; default initial pair: 0 ok",
        ),
        (partly_bent, lambda drive: drive(frames=30), "30 ok, 5 implausible; default initial pair: 5 ok"),
    ],
    ids=["registers-nothing", "clean-but-fewer-ok"],
)
def test_a_remap_that_fixes_nothing_does_not_end_the_remaps(
    frame_paths, tmp_path, straight_drive, monkeypatch, first, other_pair, tried
):
    """A remap that would not be kept over the bent first (nothing registered, or no frame bent
    but fewer ok) fixes nothing: mapping again goes on until the mapping it would keep is not bent."""
    sfm = StandInSfm(first(straight_drive), other_pair(straight_drive), straight_drive(frames=FRAMES))
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    result = label(frame_paths, tmp_path)
    assert [call[0].random_seed for call in sfm.calls] == [0, 0, 1]
    assert result.sfm.notes[-1] == (
        f"mapped again (first mapping: {tried}, 0 implausible; seed 1: 35 ok, 0 implausible): kept the seed 1"
    )
    assert {label.status for label in result.labels[:9]} == {"ok"}


def test_a_plausible_mapping_is_mapped_once(frame_paths, tmp_path, straight_drive, monkeypatch):
    sfm = StandInSfm(straight_drive(frames=FRAMES))
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    label(frame_paths, tmp_path)
    assert len(sfm.calls) == 1


def test_mapping_again_can_be_turned_off(frame_paths, tmp_path, straight_drive, monkeypatch):
    sfm = StandInSfm(straight_drive(frames=FRAMES, yaw_deg=40.0))
    monkeypatch.setattr(labeling, "reconstruct", sfm)
    config = LabelConfig()
    result = label(frame_paths, tmp_path, replace(config, sfm=replace(config.sfm, remap_attempts=0)))
    assert len(sfm.calls) == 1
    assert {label.status for label in result.labels[:9]} == {"null"}


def bent_stretch(pinhole, frames: int = 200, bend=(100, 130), turn_deg: float = 30.0):
    """A straight drive whose path bends by `turn_deg` over frames `bend` while every camera
    keeps facing +z: a mapping bent in one stretch only."""
    headings = np.zeros(frames)
    start, stop = bend
    headings[start:stop] = np.linspace(0.0, np.radians(turn_deg), stop - start)
    headings[stop:] = np.radians(turn_deg)
    steps = np.stack([np.sin(headings), np.zeros(frames), np.cos(headings)], axis=1)
    centers = np.concatenate([[[0.0, 0.0, 0.0]], np.cumsum(steps, axis=0)[:-1]])
    return make_model(pinhole, centers, np.zeros(frames), np.zeros((0, 3)))


def test_a_bent_stretch_nulls_its_frames_and_keeps_the_rest(pinhole):
    model = bent_stretch(pinhole)
    heights = {0: HeightEstimate(1.5, {}, 0, 0.0, 1.0)}
    labels = labeling.label_frames(range(0, 150), 250, np.arange(250), (model,), heights, LabelConfig())
    statuses = [label.status for label in labels]
    # Windows (frame .. frame + 50) that end before the bend are consistent and keep their labels;
    # the first 10 frames of the bend turn it by 10 deg, within the sideslip allowed at each end.
    assert set(statuses[:56]) == {"ok"}
    # Windows holding the bend: the camera does not turn with its path, and the reason says so.
    bent = labels[60:121]
    assert {label.status for label in bent} == {"null"} and {label.window_rule for label in bent} == {
        "heading"
    }
    assert bent[20].reason.startswith("inconsistent window: the camera does not turn with its path (2")
    assert bent[20].reason.endswith("at frame 130)")  # the window frame where it has turned the most
    # After the bend the straight path runs 30 deg off every camera's axis: no forward dashcam.
    after = labels[126:150]
    assert {label.window_rule for label in after} == {"off_axis"}
    assert "leaves 30 deg off the camera's axis" in after[-1].reason
    assert all(label.mask is None for label in bent + after)


def test_overlapping_models_give_a_frame_the_track_that_registers_most_of_its_horizon(straight_drive):
    whole = replace(straight_drive(frames=FRAMES), model_id=1)  # registers frames 0-59
    short = replace(straight_drive(frames=30), model_id=2)  # ends at frame 29
    keyframe_of = np.arange(FRAMES)
    for models in ((whole, short), (short, whole)):  # the order they come in must not matter
        track, model = labeling._best_track(5, keyframe_of, models, horizon=50)
        assert model.model_id == whole.model_id
        assert track.registered_fraction == pytest.approx(51 / 51)
