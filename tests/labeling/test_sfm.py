"""SfM on real footage: the forward-motion KITTI excerpt that COLMAP's default init cannot start."""

import logging
import shutil
import sqlite3
from contextlib import closing
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from benchmarks.common import KITTI_FORWARD
from ghost_tasks import geometry
from ghost_tasks.camera_height import estimate_camera_height
from ghost_tasks.config import HeightConfig, SfmConfig
from ghost_tasks.errors import GhostError
from ghost_tasks.progress import ProgressEvent, Stage
from ghost_tasks.sfm import SfmFailure, colmap, reconstruct, remap_variants

FORWARD = KITTI_FORWARD  # under $GHOST_SHARED_DATA, else ../shared/data beside the checkout


def kitti_centers(path: Path) -> np.ndarray:
    rows = np.loadtxt(path).reshape(-1, 3, 4)
    return rows[:, :, 3]


@pytest.mark.parametrize(
    ("relaxed_first", "thinned"),
    [(True, False), (False, False), (True, True)],
    ids=["relaxed-first", "default-then-relaxed", "thinned"],
)
def test_forward_motion_excerpt_reconstructs(tmp_path, relaxed_first, thinned):
    # CI lays ../shared beside the clone; a missing excerpt is a broken set-up, not a skip.
    assert FORWARD.is_dir(), f"real KITTI excerpt missing: {FORWARD}"
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    config = SfmConfig(camera_model="SIMPLE_RADIAL", num_threads=2, relaxed_init_first=relaxed_first)
    if thinned:  # 51 frames are below map_every_from: thin them anyway, to test the registration
        config = replace(config, map_every_from=0)
    events = []
    result = reconstruct(FORWARD / "image_l", names, tmp_path, config, events.append)
    assert result.models, result.notes
    # Each COLMAP stage reports its start and its final count (the watcher's heartbeat in between).
    finals = {event.stage: (event.done, event.total) for event in events}
    assert finals[Stage.EXTRACT] == (len(names), len(names))
    assert finals[Stage.MATCH][0] == finals[Stage.MATCH][1] > 0
    # Thinned, the mapper reconstructs every 2nd frame (and the last); the rest are registered after.
    mapped = len(names[::2]) + (len(names) - 1) % 2 if thinned else len(names)
    assert finals[Stage.MAP][0] >= 0.9 * mapped and finals[Stage.MAP][1] == mapped
    # A slow first batch repeats its start (the heartbeat): each stage counts once, in order.
    started = list(dict.fromkeys(event.stage for event in events if event.done == 0))
    assert started[:2] == [Stage.EXTRACT, Stage.MATCH]
    model = result.models[0]
    assert model.num_frames >= 0.9 * len(names)
    between = [note for note in result.notes if "in-between frames" in note]
    if thinned:
        assert between and between[0].startswith(f"mapped 1 frame in 2; registered {len(names) - mapped}/")
        assert set(range(1, len(names) - 1, 2)) <= set(model.frame_indices.tolist())  # they have poses
    else:
        assert not between, result.notes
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


def test_the_remap_from_the_other_initial_pair_maps_with_that_pair_alone(tmp_path, monkeypatch):
    """On forward motion COLMAP's default initial pair registers almost nothing (KITTI-03 0-299:
    0 of 151 keyframes); the remap from it then stops there, for each fallback (the relaxed pair,
    every frame, the fisheye model from scratch, COLMAP's own relaxed retry) would map the first
    mapping again."""
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    config = SfmConfig(num_threads=2, map_every_from=0)  # `auto` and thinned: every fallback applies
    first = reconstruct(FORWARD / "image_l", names, tmp_path / "first", config)
    assert first.models, first.notes
    name, other_pair = remap_variants(config)[0]
    assert name == "default initial pair"
    mappings = []
    map_frames = colmap.map_frames

    def spy(*args, relaxed, **kwargs):
        attempt = map_frames(*args, relaxed=relaxed, **kwargs)
        mappings.append((relaxed, attempt.map_every, attempt.registered))
        return attempt

    monkeypatch.setattr(colmap, "map_frames", spy)
    remap = reconstruct(FORWARD / "image_l", names, tmp_path / "remap", other_pair, features=first.database)
    [(relaxed, map_every, registered)] = mappings  # one mapping: no fallback ran
    assert not relaxed and map_every == 2 and registered < 0.5 * len(names[::2])
    assert not remap.models
    # Nor COLMAP's own fallback: from an initial-pair angle that no pair here reaches,
    # `pycolmap.incremental_mapping` halves it until one does and maps; the remap does not.
    # From the relaxed pair's own angle, which a pair reaches, both map alike.
    reachable, steep = other_pair.relaxed_init_min_tri_angle, 16.0
    registered = {}
    for angle in (reachable, steep):
        for retry in (True, False):
            out_dir = tmp_path / f"angle_{angle}_{retry}"
            out_dir.mkdir()
            variant = replace(other_pair, relaxed_init_min_tri_angle=angle, retry_failed_mapping=retry)
            attempt = map_frames(
                first.database, FORWARD / "image_l", out_dir, variant, relaxed=True, fixed=False
            )
            registered[angle, retry] = attempt.registered
    keyframes = len(names[::2])
    assert registered[reachable, True] == registered[reachable, False] >= 0.9 * keyframes, registered
    assert registered[steep, True] >= 0.9 * keyframes and registered[steep, False] == 0, registered


def test_thinned_mapping_keeps_the_road_points_of_the_camera_height(tmp_path, monkeypatch):
    """The road just ahead crosses the frame fast, so most of its points are tracked between
    neighbouring frames only: the in-between frames must triangulate them; then the
    whole model is adjusted once (its tracks are half as long)."""
    from ghost_tasks.sfm import colmap

    adjusted = []
    real_adjust = colmap.adjust_mapper_globally
    monkeypatch.setattr(
        colmap, "adjust_mapper_globally", lambda *args: adjusted.append(1) or real_adjust(*args)
    )
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    heights, adjustments = {}, {}
    for name, every_from in (("every frame", 10**9), ("thinned", 0)):
        config = SfmConfig(camera_model="SIMPLE_RADIAL", num_threads=2, map_every_from=every_from)
        [model, *_] = reconstruct(
            FORWARD / "image_l", names, tmp_path / name.replace(" ", "_"), config
        ).models
        heights[name] = estimate_camera_height(model, HeightConfig())
        adjustments[name] = len(adjusted)
        adjusted.clear()
    assert adjustments == {"every frame": 0, "thinned": 1}
    # measured: 723 road points mapping every frame, 742 thinned, 156 thinned without triangulation
    assert heights["thinned"].ground_point_count > 0.7 * heights["every frame"].ground_point_count
    assert len(heights["thinned"].per_frame) >= 0.9 * len(names)
    assert heights["thinned"].spread < 0.05


def test_in_between_frames_register_to_a_refit_camera_model(tmp_path, monkeypatch, capfd):
    """`auto` may keep a model refit with another lens than the database's camera;
    the refits, mapping and registration leave COLMAP's INFO log off (ghost's log is not DEBUG),
    and their bundle adjustments keep to the unit's threads (COLMAP's default is every core: units
    fanned out side by side would oversubscribe, and a 1-thread unit would not be repeatable)."""
    import pycolmap

    from ghost_tasks.sfm import colmap, strategy

    solver_threads = {"refit": [], "registration": []}
    real_adjuster, real_adjust_all = pycolmap.create_default_bundle_adjuster, colmap.adjust_mapper_globally

    def adjuster(options, *args):
        solver_threads["refit"].append(options.ceres.solver_options.num_threads)
        return real_adjuster(options, *args)

    def adjust_all(mapper, pipeline, *args):
        threads = pipeline.get_global_bundle_adjustment().ceres.solver_options.num_threads
        solver_threads["registration"].append(threads)
        return real_adjust_all(mapper, pipeline, *args)

    monkeypatch.setattr(pycolmap, "create_default_bundle_adjuster", adjuster)
    monkeypatch.setattr(colmap, "adjust_mapper_globally", adjust_all)
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    monkeypatch.setattr(strategy, "_pick", lambda results: results[-1])  # the refit candidate wins
    config = SfmConfig(num_threads=1, map_every_from=0)
    result = reconstruct(FORWARD / "image_l", names, tmp_path, config)
    assert result.camera_model == result.models[0].camera.model == "SIMPLE_RADIAL_FISHEYE"
    assert result.models[0].num_frames >= 0.9 * len(names), result.notes
    colmap_info = [line for line in capfd.readouterr().err.splitlines() if line.startswith("I2")]
    assert colmap_info == []
    assert solver_threads == {"refit": [1], "registration": [1]}


def test_bad_settings_are_user_errors(tmp_path):
    with pytest.raises(GhostError, match="--camera-model must be one of"):
        reconstruct(tmp_path, ["000000.png"] * 30, tmp_path, SfmConfig(camera_model="FANCY"))
    with pytest.raises(GhostError, match="--intrinsics needs --camera-model"):
        reconstruct(tmp_path, ["000000.png"] * 30, tmp_path, SfmConfig(intrinsics=(1.0, 1.0, 1.0, 1.0)))
    with pytest.raises(SfmFailure, match="too few frames"):
        reconstruct(tmp_path, ["000000.png"] * 3, tmp_path, SfmConfig())
    with pytest.raises(GhostError, match="sift_max_pixels must be at least"):
        reconstruct(tmp_path, ["000000.png"] * 30, tmp_path, SfmConfig(sift_max_pixels=100))


def test_the_watcher_reports_while_a_silent_call_runs(monkeypatch):
    import threading

    from ghost_tasks.sfm import progress as sfm_progress

    monkeypatch.setattr(sfm_progress, "PROGRESS_INTERVAL_S", 0.02)
    events, count, finished = [], [0], threading.Event()

    def silent_call():  # stands in for a COLMAP call that says nothing until it returns
        for _ in range(10):
            count[0] += 1
            finished.wait(0.02)

    with sfm_progress.Watcher(events.append, Stage.EXTRACT, 10, lambda: count[0]):
        silent_call()
    heartbeats = [event.done for event in events[1:-1]]
    assert events[0] == ProgressEvent(Stage.EXTRACT, 0, 10) and events[-1] == ProgressEvent(
        Stage.EXTRACT, 10, 10
    )
    assert len(heartbeats) >= 3 and heartbeats == sorted(
        heartbeats
    )  # reported during the call, never backwards


def test_the_mapper_gets_the_video_settings_of_the_config(tmp_path, monkeypatch):
    """Each SfmConfig lever reaches COLMAP's options (measured in docs/labeling.md, "SfM")."""
    import pycolmap

    from ghost_tasks.sfm import colmap

    seen = {}

    def fake_mapping(database, image_dir, out_dir, options, next_image_callback=None):
        seen["options"] = options
        return {}

    names = [f"{index:06d}.png" for index in range(7)]
    monkeypatch.setattr(pycolmap, "incremental_mapping", fake_mapping)
    monkeypatch.setattr(colmap, "num_images", lambda database: len(names))
    monkeypatch.setattr(colmap, "all_names", lambda database: names)
    config = SfmConfig(num_threads=1)
    colmap.map_frames(tmp_path / "db", tmp_path, tmp_path, config, relaxed=True, fixed=False)
    assert seen["options"].image_names == []  # a unit shorter than map_every_from: every frame
    config = replace(config, map_every_from=len(names))
    colmap.map_frames(tmp_path / "db", tmp_path, tmp_path, config, relaxed=True, fixed=False)
    options = seen["options"]
    # every 2nd frame and the last go to the mapper; _register_between adds the rest
    assert options.image_names == [names[0], names[2], names[4], names[6]]
    colmap.map_frames(
        tmp_path / "db", tmp_path, tmp_path, replace(config, map_every=3), relaxed=True, fixed=False
    )
    assert seen["options"].image_names == [names[0], names[3], names[6]]
    colmap.map_frames(
        tmp_path / "db", tmp_path, tmp_path, replace(config, map_every=1), relaxed=True, fixed=False
    )
    assert seen["options"].image_names == []  # COLMAP's "all"
    options = seen["options"]
    assert options.ba_global_frames_ratio == config.ba_global_frames_ratio
    assert options.ba_global_max_num_iterations == config.ba_global_max_iterations == 20
    assert (
        options.mapper.ba_global_ignore_redundant_points3D is config.ba_global_ignore_redundant_points is True
    )
    assert options.mapper.init_min_tri_angle == config.relaxed_init_min_tri_angle


def test_image_ids_follow_the_frame_names_whatever_thread_finishes_first(tmp_path):
    """COLMAP's extractor numbers images as its threads finish them, and the mapper breaks ties by
    id: the same frames then map differently run to run. Heavy (textured) and light (flat) frames
    alternate here, so on two threads the light ones finish first."""
    import cv2
    import pycolmap

    from ghost_tasks.sfm import colmap

    rng = np.random.default_rng(0)
    names = []
    for index in range(24):
        image = (
            rng.integers(0, 255, (360, 640), np.uint8)
            if index % 2 == 0
            else np.full((360, 640), 128, np.uint8)
        )
        names.append(f"{index:06d}.png")
        cv2.imwrite(str(tmp_path / names[-1]), image)
    database = tmp_path / "features.db"
    colmap.extract_features(database, tmp_path, names, SfmConfig(num_threads=2))
    db = pycolmap.Database.open(database)
    try:
        images = sorted((image.image_id, image.name) for image in db.read_all_images())
        assert [name for _, name in images] == names
        assert all(db.num_keypoints_for_image(image_id) > 0 for image_id, _ in images[::2])
    finally:
        db.close()


@pytest.mark.parametrize(
    ("frame_size", "long_side"),
    [((1280, 720), 640), ((640, 360), None), ((320, 180), None), ((1242, 375), 873), ((720, 1280), 640)],
)
def test_sift_long_side_keeps_the_frame_within_the_pixel_budget(frame_size, long_side):
    from ghost_tasks.sfm.colmap import sift_long_side

    assert sift_long_side(frame_size, 640 * 360) == long_side
    assert sift_long_side(frame_size, None) is None
    if long_side is not None:  # the scaled frame fits the budget at the frame's own aspect ratio
        scale = long_side / max(frame_size)
        assert frame_size[0] * frame_size[1] * scale**2 <= 640 * 360


def test_sift_on_a_scaled_frame_gives_keypoints_in_the_frame_own_pixels(tmp_path, monkeypatch):
    """A 1280x720 frame under a 640x360 budget: COLMAP's SIFT is asked for a 640-pixel long side,
    yet keypoints and camera stay in full-frame pixels, as heights and masks need."""
    import cv2
    import pycolmap

    from ghost_tasks.sfm import colmap

    rng = np.random.default_rng(1)
    texture = cv2.GaussianBlur(rng.integers(0, 255, (720, 1280), np.uint8), (0, 0), 2.0)
    names = []
    for index in range(2):
        names.append(f"{index:06d}.png")
        cv2.imwrite(str(tmp_path / names[-1]), np.roll(texture, 8 * index, axis=1))
    asked = []
    real_extract = pycolmap.extract_features

    def extract(*args, extraction_options, **kwargs):
        asked.append((extraction_options.max_image_size, extraction_options.sift.max_num_orientations))
        return real_extract(*args, extraction_options=extraction_options, **kwargs)

    monkeypatch.setattr(pycolmap, "extract_features", extract)
    widest = {}
    for budget in (None, 640 * 360):
        database = tmp_path / f"features-{budget}.db"
        orientations = 2 if budget is None else 1  # the orientation lever reaches COLMAP too
        config = SfmConfig(num_threads=1, sift_max_pixels=budget, max_num_orientations=orientations)
        colmap.extract_features(database, tmp_path, names, config)
        db = pycolmap.Database.open(database)
        try:
            (camera,) = db.read_all_cameras()
            assert (camera.width, camera.height) == (1280, 720)
            widest[budget] = db.read_keypoints(1)[:, 0].max()
        finally:
            db.close()
    assert asked[1] == (640, 1) and asked[0][0] != 640 and asked[0][1] == 2
    assert widest[640 * 360] > 1200 and widest[None] > 1200


def test_a_pixel_budget_that_registers_too_few_frames_gets_the_full_frame(tmp_path):
    """Under `sift_max_pixels` a real 640x360 clip enlarged to 1280x720 registered none of its
    frames: such a unit is extracted once more on the full frame, and the better kept. Here the
    KITTI excerpt under the smallest budget (116x35 pixels for SIFT) must come out as SfM on the
    full frame makes it, with a note that says why."""
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    config = SfmConfig(camera_model="SIMPLE_RADIAL", num_threads=2)
    full_frame = reconstruct(FORWARD / "image_l", names, tmp_path / "full", config)
    # Its own 1242x375 (under 1280 wide) registers: not extracted again enlarged either.
    assert not (tmp_path / "full" / "enlarged").exists() and full_frame.config == config
    budget = reconstruct(
        FORWARD / "image_l", names, tmp_path / "budget", replace(config, sift_max_pixels=64 * 64)
    )
    [note] = [note for note in budget.notes if note.startswith("SIFT within 4096 pixels")]
    assert note.endswith(f"on the full frame {full_frame.models[0].num_frames}"), note
    assert budget.database == tmp_path / "budget" / "full_frame" / "features.db"  # remaps use these
    np.testing.assert_array_equal(budget.models[0].camera.params, full_frame.models[0].camera.params)
    np.testing.assert_array_equal(budget.models[0].translations, full_frame.models[0].translations)
    # A budget SfM can work with is kept: no second extraction.
    fits = reconstruct(
        FORWARD / "image_l", names, tmp_path / "fits", replace(config, sift_max_pixels=640 * 360)
    )
    assert fits.models and not (tmp_path / "fits" / "full_frame").exists()
    assert not [note for note in fits.notes if note.startswith("SIFT within")]


def shrunk_excerpt(folder: Path, width: int) -> list[str]:
    """The KITTI excerpt's frames, area-averaged to `width` wide, in `folder`."""
    folder.mkdir(parents=True)
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    for name in names:
        image = cv2.imread(str(FORWARD / "image_l" / name))
        size = (width, round(image.shape[0] * width / image.shape[1]))
        cv2.imwrite(str(folder / name), cv2.resize(image, size, interpolation=cv2.INTER_AREA))
    return names


def test_a_small_frame_that_registers_too_few_frames_is_mapped_as_at_twice_its_size(tmp_path):
    """A real 640x360 clip at its own size registered none of its frames, all with SIFT on the
    frame enlarged 2x and COLMAP's pixel thresholds halved. The KITTI excerpt at 310x94 does the
    same (0 of 51 at octave 0): the unit is extracted again that way, and that kept."""
    names = shrunk_excerpt(tmp_path / "small", 310)
    config = SfmConfig(camera_model="SIMPLE_RADIAL", num_threads=2)
    result = reconstruct(tmp_path / "small", names, tmp_path / "sfm", config)
    assert f"SIFT on the 310x94 frame registered 0/{len(names)} frames; on the frame enlarged 2x 51" in (
        result.notes
    )
    assert result.models and result.models[0].num_frames == 51
    assert result.database == tmp_path / "sfm" / "enlarged" / "features.db"  # remaps use these
    assert (result.config.first_octave, result.config.pixel_error_scale) == (-1, 0.5)


def test_the_pixel_error_scale_reaches_colmap_s_thresholds(tmp_path, monkeypatch):
    import pycolmap

    seen = {}
    match, mapping = pycolmap.match_image_pairs, pycolmap.incremental_mapping

    def spy_match(database, **kwargs):
        seen["ransac"] = kwargs["verification_options"].ransac.max_error
        return match(database, **kwargs)

    def spy_mapping(database, image_dir, out_dir, options, **kwargs):
        mapper = options.mapper
        seen["mapper"] = (mapper.init_max_error, mapper.abs_pose_max_error, mapper.filter_max_reproj_error)
        return mapping(database, image_dir, out_dir, options, **kwargs)

    monkeypatch.setattr(pycolmap, "match_image_pairs", spy_match)
    monkeypatch.setattr(pycolmap, "incremental_mapping", spy_mapping)
    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))[:30]
    config = SfmConfig(camera_model="SIMPLE_RADIAL", num_threads=2, pixel_error_scale=0.5)
    reconstruct(FORWARD / "image_l", names, tmp_path / "sfm", config)
    defaults = pycolmap.IncrementalMapperOptions()
    assert seen["ransac"] == pycolmap.TwoViewGeometryOptions().ransac.max_error / 2 == 2.0
    assert seen["mapper"] == (
        defaults.init_max_error / 2,
        defaults.abs_pose_max_error / 2,
        defaults.filter_max_reproj_error / 2,
    )


def test_units_in_threads_take_turns_and_map_as_each_does_alone(tmp_path, monkeypatch):
    """COLMAP reseeds the process-wide `rand()` whenever a thread seeds its generator, so two
    units matched and mapped at once in one process gave other models than alone (KITTI-03,
    docs/labeling.md "Reproducible labels"). They extract side by side, then take turns."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from ghost_tasks.sfm import colmap

    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))
    config = SfmConfig(camera_model="SIMPLE_RADIAL", num_threads=1)
    together = threading.Barrier(2, timeout=60)  # both units must be extracting at once
    inside = {"now": 0, "most": 0}
    lock = threading.Lock()
    extract, match, map_frames = colmap.extract_features, colmap.match, colmap.map_frames

    def counted(call):
        def run(*args, **kwargs):
            with lock:
                inside["now"] += 1
                inside["most"] = max(inside["most"], inside["now"])
            try:
                return call(*args, **kwargs)
            finally:
                with lock:
                    inside["now"] -= 1

        return run

    def extract_together(*args, **kwargs):
        together.wait()
        return extract(*args, **kwargs)

    def poses(work: str):
        [model, *_] = reconstruct(FORWARD / "image_l", names, tmp_path / work, config).models
        return model.camera.params, model.rotations, model.translations

    alone = poses("alone")
    monkeypatch.setattr(colmap, "extract_features", extract_together)
    monkeypatch.setattr(colmap, "match", counted(match))
    monkeypatch.setattr(colmap, "map_frames", counted(map_frames))
    with ThreadPoolExecutor(2) as pool:
        side_by_side = list(pool.map(poses, ["a", "b"]))
    assert inside["most"] == 1, "two units matched or mapped at once"
    for result in side_by_side:
        for mine, theirs in zip(result, alone):
            np.testing.assert_array_equal(mine, theirs)


def test_a_unit_that_waits_for_the_turn_says_so_and_gets_it_after(monkeypatch):
    import threading

    import pycolmap

    from ghost_tasks.sfm import colmap

    seeds, log = [], []
    monkeypatch.setattr(pycolmap, "set_random_seed", seeds.append)

    def second_unit():
        with colmap.random_turn(5, on_wait=lambda: log.append("waiting")):
            log.append("second's turn")

    with colmap.random_turn(3, on_wait=lambda: log.append("the first never waits")):
        other = threading.Thread(target=second_unit)
        other.start()
        other.join(timeout=0.5)
        assert other.is_alive() and log == ["waiting"]  # blocked while the first holds the turn
        log.append("first done")
    other.join(timeout=10)
    assert log == ["waiting", "first done", "second's turn"] and seeds == [3, 5]


def test_mapping_and_solvers_run_on_the_one_repeatable_thread(tmp_path, monkeypatch):
    """Extraction takes the unit's threads; mapping and bundle adjustment one (multi-threaded
    Ceres is not repeatable: docs/labeling.md)."""
    import pycolmap

    from ghost_tasks.sfm import colmap

    seen = {}

    def fake_mapping(database, image_dir, out_dir, options, next_image_callback=None):
        seen["map"] = (options.num_threads, options.mapper.num_threads)
        return {}

    names = [f"{index:06d}.png" for index in range(30)]
    monkeypatch.setattr(pycolmap, "incremental_mapping", fake_mapping)
    monkeypatch.setattr(pycolmap.Database, "open", lambda path: _FakeDatabase(len(names)))
    monkeypatch.setattr(colmap, "all_names", lambda database: names)
    config = SfmConfig(num_threads=8)
    colmap.map_frames(tmp_path / "db", tmp_path, tmp_path, config, relaxed=True, fixed=False)
    assert seen == {"map": (1, 1)}


def _sequential_pairs(frames: int, overlap: int) -> int:
    """Pairs the sequential matcher tries: each frame with its `overlap` successors."""
    return sum(min(overlap, frames - 1 - index) for index in range(frames))


def _pair_rows(database: Path) -> dict[str, list[tuple]]:
    """Every byte of the pair tables, read once COLMAP has closed the database."""
    with closing(sqlite3.connect(database)) as connection:
        return {
            table: connection.execute(f"SELECT * FROM {table} ORDER BY pair_id").fetchall()
            for table in ("matches", "two_view_geometries")
        }


def test_matching_in_batches_on_one_thread_gives_the_rows_of_one_sequential_run(tmp_path, monkeypatch):
    """COLMAP's matcher on several threads is not repeatable (one pair of the Udacity clip had 0
    matches instead of 199 in 1 run of 6), so pairs are matched on one thread, a batch at a time
    for progress: the same rows as the bare recipe's one sequential run on one thread."""
    import pycolmap

    from ghost_tasks.sfm import colmap

    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))[:24]
    config = SfmConfig(num_threads=2)
    extracted = tmp_path / "extracted.db"
    colmap.extract_features(extracted, FORWARD / "image_l", names, config)
    one_run, batched = tmp_path / "one_run.db", tmp_path / "batched.db"
    shutil.copyfile(extracted, one_run)
    shutil.copyfile(extracted, batched)

    matching = pycolmap.FeatureMatchingOptions()
    matching.sift.max_ratio = config.max_ratio
    matching.num_threads = 1
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap, pairing.quadratic_overlap, pairing.num_threads = (
        config.overlap,
        config.quadratic_overlap,
        1,
    )
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = config.min_num_inliers
    verification.ransac.random_seed = config.random_seed
    with colmap.random_turn(0):
        pycolmap.match_sequential(
            one_run, matching_options=matching, pairing_options=pairing, verification_options=verification
        )

    calls = []
    match_image_pairs = pycolmap.match_image_pairs

    def spy(database, matching_options, pairing_options, **kwargs):
        calls.append(
            (matching_options.num_threads, Path(pairing_options.match_list_path).read_text().splitlines())
        )
        return match_image_pairs(database, matching_options, pairing_options, **kwargs)

    monkeypatch.setattr(pycolmap, "match_image_pairs", spy)
    monkeypatch.setattr(colmap, "MATCH_BATCH_PAIRS", 40)  # several calls
    with colmap.random_turn(0):
        colmap.match(batched, config)
    assert {threads for threads, _ in calls} == {1} and len(calls) > 1
    listed = [pair for _, pairs in calls for pair in pairs]
    assert len(listed) == len(set(listed)) == _sequential_pairs(len(names), config.overlap)
    assert sorted(path.name for path in tmp_path.iterdir()) == ["batched.db", "extracted.db", "one_run.db"]
    rows = _pair_rows(batched)
    assert rows == _pair_rows(one_run)
    verified = [row for row in rows["two_view_geometries"] if row[1] >= config.min_num_inliers]
    assert len(verified) > len(names)  # real matches to compare, not empty tables


def test_progress_comes_from_calls_that_returned_never_from_colmap_s_database(tmp_path, monkeypatch):
    """Python's sqlite3 is a second SQLite library in the process: opening COLMAP's database with
    it while COLMAP writes truncated the WAL index COLMAP had mapped (a SIGBUS, three times). Progress
    counts the frames and pairs of the calls that returned instead, and batches change nothing."""
    import pycolmap

    from ghost_tasks.sfm import colmap
    from ghost_tasks.sfm import progress as sfm_progress

    names = sorted(path.name for path in (FORWARD / "image_l").glob("*.png"))[:12]
    one_call = tmp_path / "one_call.db"
    colmap.extract_features(one_call, FORWARD / "image_l", names, SfmConfig(num_threads=2))

    def forbidden(*args, **kwargs):
        raise AssertionError("COLMAP's database opened with Python's sqlite3")

    monkeypatch.setattr(sqlite3, "connect", forbidden)
    monkeypatch.setattr(sfm_progress, "PROGRESS_INTERVAL_S", 0.001)
    monkeypatch.setattr(colmap, "EXTRACT_BATCH_FRAMES", 5)
    monkeypatch.setattr(colmap, "MATCH_BATCH_PAIRS", 20)
    events = []
    batched = tmp_path / "batched.db"
    colmap.extract_features(batched, FORWARD / "image_l", names, SfmConfig(num_threads=2), events.append)
    with colmap.random_turn(0):
        colmap.match(batched, SfmConfig(num_threads=2), events.append)
    extracted = {event.done for event in events if event.stage is Stage.EXTRACT}
    matched = {event.done for event in events if event.stage is Stage.MATCH}
    assert extracted == {0, 5, 10, 12}
    assert matched and max(matched) == _sequential_pairs(len(names), SfmConfig().overlap)

    def keypoints(database: Path) -> list[bytes]:
        db = pycolmap.Database.open(database)
        try:
            images = sorted(db.read_all_images(), key=lambda image: image.image_id)
            return [db.read_keypoints(image.image_id).tobytes() for image in images]
        finally:
            db.close()

    assert keypoints(batched) == keypoints(one_call)


class _FakeDatabase:
    def __init__(self, images: int) -> None:
        self.images = images

    def clear_matches(self) -> None: ...

    def clear_two_view_geometries(self) -> None: ...

    def num_images(self) -> int:
        return self.images

    def close(self) -> None: ...


@pytest.mark.parametrize("debug", [False, True], ids=["quiet", "debug"])
def test_colmap_errors_reach_stderr_only_under_debug(tmp_path, capfd, caplog, debug):
    # A unit's failing first mapping is retried; COLMAP's own ERROR line before ghost's note
    # reads as a failure of the run. An empty database makes COLMAP's mapper log one.
    from ghost_tasks.sfm import colmap
    from ghost_tasks.sfm.database import open_database

    caplog.set_level(logging.DEBUG if debug else logging.INFO, logger=colmap.logger.name)
    database, images, out = tmp_path / "database.db", tmp_path / "images", tmp_path / "out"
    images.mkdir()
    out.mkdir()
    with open_database(database):
        pass
    colmap.quiet_colmap()
    attempt = colmap.map_frames(database, images, out, SfmConfig(), relaxed=False, fixed=False)
    assert attempt.registered == 0
    stderr = capfd.readouterr().err
    assert ("Failed to create any sparse model" in stderr) is debug, stderr
