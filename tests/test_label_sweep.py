"""label_sweep's pose diagnoses carry true rotations and centres into a model's own frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from benchmarks.common import CaseWithTruth
from benchmarks.label_sweep import true_pose_part
from ghost_tasks import geometry
from ghost_tasks.camera import Camera
from ghost_tasks.sfm import SparseModel

FRAMES = 12


def _truth() -> tuple[np.ndarray, np.ndarray]:
    """A camera driving forward on a gentle left curve, yawing with it."""
    rotations = Rotation.from_euler("y", np.linspace(0, 20, FRAMES)[:, None], degrees=True).as_matrix()
    centres = np.stack([np.sin(np.linspace(0, 0.5, FRAMES)), np.zeros(FRAMES), np.linspace(0, 6, FRAMES)], 1)
    return rotations, -np.einsum("nij,nj->ni", rotations, centres)


def _model_of(rotations: np.ndarray, translations: np.ndarray) -> SparseModel:
    empty = np.zeros(0, np.int64)
    return SparseModel(
        model_id=0,
        camera=Camera("PINHOLE", 64, 48, (50.0, 50.0, 32.0, 24.0)),
        frame_indices=np.arange(FRAMES),
        rotations=rotations,
        translations=translations,
        points_xyz=np.zeros((0, 3)),
        observation_frame=empty,
        observation_point=empty,
        observation_xy=np.zeros((0, 2)),
        mean_reprojection_error=0.0,
    )


def _case_and_model():
    """The truth, and a model of it in another frame (a similarity) whose rotations and centres both err."""
    true_rotations, true_translations = _truth()
    case = CaseWithTruth(Path("."), FRAMES, true_rotations, true_translations, None, 1.5)
    scale, align = 0.3, Rotation.from_euler("xyz", [10, -40, 5], degrees=True).as_matrix()
    offset = np.array([2.0, -1.0, 0.5])
    # model point X maps to the true world as scale * align @ X + offset
    true_centres = geometry.camera_centers(true_rotations, true_translations)
    centres = (true_centres - offset) @ align / scale
    noise = np.random.default_rng(0)
    centres = centres + noise.normal(scale=0.05, size=centres.shape)
    rotations = true_rotations @ align
    rotations = Rotation.from_rotvec(noise.normal(scale=0.02, size=(FRAMES, 3))).as_matrix() @ rotations
    return case, _model_of(rotations, -np.einsum("nij,nj->ni", rotations, centres)), centres


def _angles(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(first @ np.swapaxes(second, 1, 2)).magnitude()


def test_true_rotations_keep_the_models_centres_and_take_the_true_turn():
    case, model, centres = _case_and_model()
    fixed = true_pose_part(model, case, "rotations")
    np.testing.assert_allclose(
        geometry.camera_centers(fixed.rotations, fixed.translations), centres, atol=1e-9
    )
    # camera-to-camera rotations are the truth's; each camera stays in the model's frame (within the fit's
    # error about the nearly straight path)
    relative = fixed.rotations[1:] @ np.swapaxes(fixed.rotations[:-1], 1, 2)
    true_relative = case.rotations[1:] @ np.swapaxes(case.rotations[:-1], 1, 2)
    np.testing.assert_allclose(relative, true_relative, atol=1e-9)
    assert _angles(fixed.rotations, model.rotations).max() < 0.3  # the fit is 40+ deg from identity


def test_true_centres_keep_the_models_rotations_and_take_the_true_path_in_its_units():
    case, model, centres = _case_and_model()
    fixed = true_pose_part(model, case, "centres")
    np.testing.assert_allclose(fixed.rotations, model.rotations)
    fixed_centres = geometry.camera_centers(fixed.rotations, fixed.translations)
    true_centres = geometry.camera_centers(case.rotations, case.translations)
    # the model's own similarity to the truth carries the new centres exactly onto the true ones
    scale, rotation, translation = geometry.umeyama_similarity(centres, true_centres)
    np.testing.assert_allclose(scale * fixed_centres @ rotation.T + translation, true_centres, atol=1e-9)
    assert np.abs(fixed_centres - centres).max() < 0.5  # in the model's frame, not the truth's


def test_an_unknown_pose_part_is_refused():
    case, model, _ = _case_and_model()
    with pytest.raises(ValueError, match="unknown pose part"):
        true_pose_part(model, case, "heights")


def test_comparing_mappings_keeps_the_one_with_most_ok_labels_and_names_the_best_by_iou(
    monkeypatch, tmp_path
):
    """`--mappings` labels the case once through `label_unit`, whose remap ladder (other initial
    pair, then seeds) is told every mapping is bent, so all are tried even where none is, each
    from the first mapping's features as the pipeline's remaps; the kept one is the pipeline's
    (most ok labels, the first of equals), and each is scored by IoU with unlabeled frames as 0:
    here the most-ok mapping is not the best one, so the shortfall shows."""
    from benchmarks import label_sweep
    from ghost_tasks import labeling
    from ghost_tasks.config import LabelConfig
    from ghost_tasks.labeling import FrameLabel
    from ghost_tasks.sfm import SfmResult

    # (relaxed initial pair first, seed) -> (ok frames of 10 with a future, mean IoU of the ok ones)
    outcomes = {(True, 0): (6, 0.9), (False, 0): (9, 0.5), (True, 1): (9, 0.6), (True, 2): (8, 0.99)}
    tried = []

    def reconstruct(image_dir, names, work_dir, config, notify, unit_index, features=None):
        key = (config.sfm.relaxed_init_first, config.sfm.random_seed)
        tried.append((key, features))
        note = f"relaxed first {key[0]}, seed {key[1]}"
        database = tmp_path / "first.db"
        return SfmResult((key,), "SIMPLE_RADIAL", (), (note,), database=database, config=config.sfm)

    def label_frames(owned, num_video_frames, keyframe_of, models, heights, config):
        ok, _ = outcomes[models[0]]  # none implausible: only the stand-in "bent" maps them again
        return tuple(FrameLabel(index, "ok" if index < ok else "null", "", 0, 1.0, None) for index in owned)

    def unit_scores(result, *args):
        ok, iou = outcomes[result.sfm.models[0]]
        assert sum(label.status == "ok" for label in result.labels) == ok  # that mapping's own labels
        return {"ok_frames": ok, "mean_iou": iou, "yield": ok / 10}

    for index in range(10):
        (tmp_path / f"{index:06d}.png").touch()
    monkeypatch.setattr(labeling, "select_keyframes", lambda paths, indices, config: np.arange(len(paths)))
    monkeypatch.setattr(labeling, "_reconstruct", reconstruct)
    monkeypatch.setattr(labeling, "_estimate_heights", lambda sfm, config: {})
    monkeypatch.setattr(labeling, "label_frames", label_frames)
    monkeypatch.setattr(label_sweep, "unit_scores", unit_scores)
    monkeypatch.setattr(label_sweep, "camera_and_pose_errors", lambda result, case: {"focal_px": 1.0})
    case = CaseWithTruth(tmp_path, 10, None, None, None, 1.5)
    compared = label_sweep.compare_mappings(case, LabelConfig(), mappings=4)
    first_features = tmp_path / "first.db"
    assert tried == [
        ((True, 0), None),
        ((False, 0), first_features),
        ((True, 1), first_features),
        ((True, 2), first_features),
    ]
    assert [row["mapping"] for row in compared["mappings"]] == [
        "first mapping",
        "default initial pair",
        "seed 1",
        "seed 2",
    ]
    assert [row["ok"] for row in compared["mappings"]] == [6, 9, 9, 8]
    assert [row["sfm_notes"] for row in compared["mappings"]] == [  # each mapping's own SfM notes
        [f"relaxed first {relaxed}, seed {seed}"] for relaxed, seed in outcomes
    ]
    assert compared["kept"] == "default initial pair"  # 9 ok, before seed 1's 9
    assert compared["best"] == "seed 2"  # 8 x 0.99 / 10
    assert compared["kept_iou_unlabeled_as_0"] == pytest.approx(0.45)
    assert compared["shortfall"] == pytest.approx(0.792 - 0.45)
    assert compared["iou_range_unlabeled_as_0"] == pytest.approx([0.45, 0.792])


def test_the_held_out_kitti_stretch_is_a_case_of_its_own_jpeg_frames_and_poses(monkeypatch, tmp_path):
    """KITTI-03 300-800 (never tuned on) is shared as JPEG frames: one unit of all 501, linked as
    frames 0-500, since SfM numbers a frame by its name."""
    from benchmarks.common import KITTI_REST, label_folder
    from benchmarks.label_sweep import real_case
    from ghost_tasks import labeling
    from ghost_tasks.config import LabelConfig

    # CI lays ../shared beside the clone; missing frames are a broken set-up, not a skip.
    assert KITTI_REST.is_dir(), f"KITTI-03 frames 300-800 missing: {KITTI_REST}"
    case = real_case("kitti03_heldout", tmp_path)
    assert case.frame_count == len(case.rotations) == len(case.translations) == 501
    given = []
    monkeypatch.setattr(labeling, "label_unit", lambda paths, unit, frames, work, config: given.append(paths))
    label_folder(case.frames_dir, case.frame_count, LabelConfig())
    [paths] = given
    assert len(paths) == 501 and [path.name for path in (paths[0], paths[-1])] == ["000000.jpg", "000500.jpg"]
    assert [path.resolve().name for path in (paths[0], paths[-1])] == ["000300.jpg", "000800.jpg"]
