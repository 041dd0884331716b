"""End to end: a CI-sized synthetic clip through `ghost label` and `ghost export`."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from ghost_cli import main
from ghost_tasks.frames import IMAGE_SUFFIXES
from ghost_tasks.geometry import mask_iou


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    from ghost_tasks.synth import SynthConfig, write_synthetic_clip

    out = tmp_path_factory.mktemp("clip") / "drive"
    return write_synthetic_clip(
        out, SynthConfig(frames=90, width=480, height=270, turn="right", seed=3), progress=False
    )


@pytest.fixture(scope="module")
def labeled(clip, tmp_path_factory):
    store = tmp_path_factory.mktemp("store") / "store"
    bad = tmp_path_factory.mktemp("bad")
    (bad / "broken.mp4").write_bytes(b"\x00not a video" * 500)
    empty = bad / "empty_folder"
    empty.mkdir()
    code = main(
        [
            "label",
            str(clip / "video.mp4"),
            str(bad / "broken.mp4"),
            str(empty),
            "--store",
            str(store),
            "--size",
            "native",
            "--threads",
            "2",
        ]
    )
    return store, code


def test_failing_inputs_are_reported_and_the_others_complete(labeled, capsys):
    store, code = labeled
    assert code == 1
    from storage import open_store

    assert len(open_store(str(store)).videos()) == 1


def test_one_line_errors_without_traceback(clip, tmp_path, capsys):
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"junk" * 100)
    code = main(["label", str(broken), "--store", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 1
    assert "broken.mp4: " in err and "not a readable video" in err
    assert "Traceback" not in err
    assert main(["label", str(clip / "video.mp4"), "--size", "12x", "--store", str(tmp_path / "s")]) == 2
    assert "size must be WxH" in capsys.readouterr().err
    assert main(["label", str(clip / "video.mp4"), "--workers", "0", "--store", str(tmp_path / "s")]) == 2
    assert capsys.readouterr().err.strip() == "ghost: error: workers must be an int of at least 1, got 0"


def test_each_bad_input_is_one_stderr_line_naming_it_once(tmp_path):
    """Run as a user would (FFmpeg writes to the process's stderr, not Python's)."""
    import subprocess
    import sys

    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"junk" * 100)
    empty = tmp_path / "empty"
    empty.mkdir()
    inputs = ["missing.mp4", str(broken), str(empty)]
    run = subprocess.run(
        [sys.executable, "-m", "ghost_cli", "label", *inputs, "--store", str(tmp_path / "s")],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={key: value for key, value in os.environ.items() if key != "OPENCV_FFMPEG_LOGLEVEL"},
    )
    assert run.returncode == 1
    assert run.stderr.splitlines() == [
        "ghost: missing.mp4: no such file or folder",
        f"ghost: {broken}: not a readable video",
        f"ghost: {empty}: folder holds no images ({', '.join(IMAGE_SUFFIXES)})",
    ]


def test_an_error_that_does_not_name_its_input_gets_it_prefixed():
    from ghost_cli.label import error_line

    assert (
        error_line("a.mp4", "too few frames for SfM: 3 < 8") == "ghost: a.mp4: too few frames for SfM: 3 < 8"
    )
    assert error_line("a.mp4", "a.mp4: not a readable video") == "ghost: a.mp4: not a readable video"


def test_labels_match_truth(labeled, clip, tmp_path):
    store, _ = labeled
    out = tmp_path / "export"
    assert main(["export", "--store", str(store), "--out", str(out)]) == 0
    (video_dir,) = list(out.iterdir())
    rows = list(csv.DictReader(open(video_dir / "frames.csv")))
    assert [int(row["frame_index"]) for row in rows] == list(range(90))
    with_future = [row for row in rows if row["status"] != "no_future"]
    ok = [row for row in with_future if row["status"] == "ok"]
    assert len(with_future) == 90 - 50
    assert len(ok) >= 0.95 * len(with_future)
    ious = []
    for row in ok:
        index = int(row["frame_index"])
        produced = cv2.imread(str(video_dir / "masks" / f"{index:06d}.png"), cv2.IMREAD_GRAYSCALE)
        truth = cv2.imread(str(clip / "masks" / f"{index:06d}.png"), cv2.IMREAD_GRAYSCALE)
        ious.append(mask_iou(produced, truth))
    assert np.mean(ious) > 0.85, np.mean(ious)
    assert any((video_dir / "models").iterdir())


def test_rerun_is_a_no_op(labeled, clip, capsys):
    store, _ = labeled
    from storage import open_store

    before = open_store(str(store)).frames(open_store(str(store)).videos()[0]).num_rows
    assert main(["label", str(clip / "video.mp4"), "--store", str(store), "--size", "native"]) == 0
    assert "already labeled" in capsys.readouterr().out
    after_store = open_store(str(store))
    assert after_store.frames(after_store.videos()[0]).num_rows == before == 90
    assert len(after_store.label_versions()) == 1


@pytest.mark.parametrize(
    "clip",
    ["interstate", pytest.param("udacity", marks=pytest.mark.slow)],  # udacity maps 3 times: ~2 min
)
def test_the_defaults_label_the_real_dashcam_clips_enlarged_to_720p(tmp_path, clip):
    """Both real dashcam clips are smaller than 1280x720 and enlarged to it by the default
    `--size`. With SIFT scaled back to 640x360's pixels (`sift_max_pixels`) the interstate clip
    (640x360) registered none of its frames, and the Udacity clip (960x540) kept no road points:
    every frame null, no ground points (docs/labeling.md, "Speed at 720p"). So the default runs
    SIFT on the full frame."""
    from benchmarks.common import INTERSTATE, UDACITY
    from storage import open_store

    source = {"interstate": INTERSTATE, "udacity": UDACITY}[clip]
    assert source.is_file(), f"real dashcam clip missing: {source}"
    store = tmp_path / "store"
    assert main(["label", str(source), "--store", str(store)]) == 0
    opened = open_store(str(store))
    [video_id] = opened.videos()
    statuses = opened.label_rows(video_id, opened.latest_version())["status"].to_pylist()
    assert statuses.count("ok") >= 0.9 * (len(statuses) - statuses.count("no_future")) > 0


def test_a_video_sfm_leaves_unregistered_at_a_small_size_gets_a_hint(tmp_path, capsys):
    folder = tmp_path / "noise"
    folder.mkdir()
    rng = np.random.default_rng(0)
    for index in range(80):  # noise: features, but no two frames match
        cv2.imwrite(str(folder / f"{index:06d}.png"), rng.integers(0, 256, (180, 320, 3), dtype=np.uint8))
    assert main(["label", str(folder), "--store", str(tmp_path / "s"), "--size", "native"]) == 0
    out = capsys.readouterr().out
    assert "unregistered 30" in out and "yield 0.0%" in out  # the last 50 have no 5 s future
    assert "hint: SfM registered too few frames at this size" in out and "try --size 1280x720" in out


def test_the_size_hint_names_the_default_only_for_an_unregistered_video_at_another_size():
    from types import SimpleNamespace

    from ghost_cli.label import size_hint
    from ghost_tasks.config import FramesConfig

    def summary(unregistered: int) -> SimpleNamespace:
        counts = {"ok": 100 - unregistered, "unregistered": unregistered, "no_future": 50}
        return SimpleNamespace(frames=150, counts=counts)

    def config(size) -> SimpleNamespace:
        return SimpleNamespace(frames=FramesConfig(size=size))

    assert size_hint(summary(60), config(None)) is not None
    assert size_hint(summary(60), config((640, 360))) is not None
    assert size_hint(summary(60), config((1280, 720))) is None  # the default already
    assert size_hint(summary(50), config(None)) is None  # half or more registered
