from pathlib import Path

import cv2
import numpy as np
import pytest

from ghost_tasks.config import FramesConfig
from ghost_tasks.errors import InputError
from ghost_tasks.frames import fitted_size, plan_units, read_frames, sample_timestamps


def write_video(path: Path, frames: int, fps: float, size=(160, 90)) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    rng = np.random.default_rng(0)
    for index in range(frames):
        image = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
        cv2.putText(image, str(index), (10, 50), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
        writer.write(image)
    writer.release()
    return path


def test_sampling_follows_timestamps_not_every_kth_frame():
    at_25 = [index / 25 for index in range(50)]  # 2 s at 25 fps -> 20 samples at 10 fps
    kept = sample_timestamps(at_25, 10.0)
    assert len(kept) == 20
    assert kept[:4] == [0, 3, 5, 8]  # 0.0, 0.12, 0.2, 0.32 s: not a fixed stride
    at_2997 = [index / 29.97 for index in range(300)]
    assert len(sample_timestamps(at_2997, 10.0)) == 100  # 10.01 s of NTSC video, ticks 0.0 .. 9.9 s


def test_video_is_sampled_at_10_fps(tmp_path):
    video = write_video(tmp_path / "clip.mp4", frames=60, fps=30.0)
    frames = list(read_frames(video, FramesConfig(size=None)))
    assert len(frames) == 20
    assert [frame.frame_index for frame in frames] == list(range(20))
    np.testing.assert_allclose([frame.timestamp_s for frame in frames], np.arange(20) * 0.1, atol=0.02)


def test_resize_keeps_aspect_ratio(tmp_path):
    video = write_video(tmp_path / "clip.mp4", frames=10, fps=10.0, size=(640, 360))
    frames = list(read_frames(video, FramesConfig(size=(320, 240))))
    assert frames[0].image.shape == (180, 320, 3)
    assert fitted_size(1920, 1080, (1280, 720)) == (1280, 720)
    assert fitted_size(1242, 375, (640, 360)) == (640, 193)
    assert fitted_size(1242, 375, None) == (1242, 375)


def test_the_size_box_enlarges_small_video_as_the_paper_does(tmp_path):
    """The paper resizes every video to 720x1280, up too: SfM on the real 640x360 interstate clip
    registered no frame at its own size and every one at 1280x720 (docs/labeling.md, "Frames")."""
    video = write_video(tmp_path / "clip.mp4", frames=10, fps=10.0, size=(320, 180))
    frames = list(read_frames(video, FramesConfig(size=(1280, 720))))
    assert frames[0].image.shape == (720, 1280, 3)
    assert fitted_size(960, 540, (1280, 720)) == (1280, 720)
    assert fitted_size(1242, 375, (1280, 720)) == (1280, 386)


def test_image_folder_uses_source_fps(tmp_path):
    for index in range(30):
        cv2.imwrite(str(tmp_path / f"{index:04d}.png"), np.full((20, 30), index, dtype=np.uint8))
    frames = list(read_frames(tmp_path, FramesConfig(size=None, source_fps=30.0)))
    assert len(frames) == 10
    assert frames[1].image.shape == (20, 30, 3)
    assert frames[1].image[0, 0, 0] == 3


def test_bad_inputs_say_why(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no images"):
        list(read_frames(empty, FramesConfig()))
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"this is not a video" * 100)
    with pytest.raises(InputError, match="not a readable video"):
        list(read_frames(junk, FramesConfig()))
    with pytest.raises(InputError, match="no such file"):
        list(read_frames(tmp_path / "missing.mp4", FramesConfig()))


def test_truncated_video_is_reported(tmp_path):
    video = write_video(tmp_path / "clip.avi", frames=100, fps=10.0)
    data = video.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 3])
    with pytest.raises(InputError, match="truncated|not a readable"):
        list(read_frames(cut, FramesConfig(size=None)))


def test_units_partition_the_frames_with_warm_up_before_and_horizon_after():
    config = FramesConfig(unit_frames=12_000, unit_overlap=50, unit_warmup=10)
    units = plan_units(25_000, config)
    assert [(c.start, c.own_start, c.own_stop, c.stop) for c in units] == [
        (0, 0, 12_000, 12_050),
        (11_990, 12_000, 24_000, 24_050),
        (23_990, 24_000, 25_000, 25_000),
    ]
    owned = [frame for c in units for frame in range(c.own_start, c.own_stop)]
    assert owned == list(range(25_000))  # every frame owned exactly once
    tail = plan_units(12_010, config)
    assert [(c.start, c.own_start, c.own_stop, c.stop) for c in tail] == [(0, 0, 12_010, 12_010)]


def test_frames_are_stored_as_jpeg_by_default_png_on_request(tmp_path):
    from ghost_tasks.pipeline import ingest_video
    from storage import open_store

    clip = tmp_path / "clip"
    clip.mkdir()
    rng = np.random.default_rng(0)
    for index in range(25):
        cv2.imwrite(
            str(clip / f"{index:06d}.png"),
            cv2.GaussianBlur(rng.integers(0, 256, (90, 160, 3), dtype=np.uint8), (0, 0), 3),
        )
    sizes, ids = {}, {}
    for image_format in ("jpeg", "png"):
        store = open_store(str(tmp_path / "store"))
        result = ingest_video(str(clip), store.uri, FramesConfig(size=None, image_format=image_format))
        data = store.read_frame(result.video_id, 3)
        decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        original = cv2.imread(str(clip / "000003.png"))
        assert data[:3] == (b"\xff\xd8\xff" if image_format == "jpeg" else b"\x89PN")
        assert np.abs(decoded.astype(int) - original).mean() < (2.0 if image_format == "jpeg" else 1e-9)
        paths = store.materialize_frames(result.video_id, 0, 5, tmp_path / image_format)
        assert [Path(path).suffix for path in paths] == [".jpg" if image_format == "jpeg" else ".png"] * 5
        sizes[image_format] = sum(len(store.read_frame(result.video_id, i)) for i in range(25))
        ids[image_format] = result.video_id
    assert sizes["jpeg"] < 0.5 * sizes["png"]
    assert ids["jpeg"] != ids["png"]  # other stored bytes: another video id, never mixed frames
