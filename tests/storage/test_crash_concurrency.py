"""Writers killed with SIGKILL at random points, and two writer processes sharing one store."""

from __future__ import annotations

import random
import signal
import subprocess
import sys
import time

import pytest

import storage
from storage.maintenance import gc, info, verify
from tests.storage.conftest import subprocess_env
from tests.storage.synthetic import VERSION, SyntheticVideo, write_video

NAMES = ["crash-a", "crash-b", "crash-c"]


def start_writer(uri: str, names: list[str], env: dict | None = None) -> subprocess.Popen:
    process = subprocess.Popen(
        [sys.executable, "-m", "tests.storage.synthetic", uri, *names],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=subprocess_env(env),
    )
    assert process.stdout.readline().strip() == "ready", process.stderr.read()
    return process


def assert_all_or_nothing(store, videos: list[SyntheticVideo]) -> None:
    """Each video is absent or whole, at the frames level and at the labels level."""
    assert verify(store) == []
    for video in videos:
        if store.has_frames(video.video_id):
            assert store.frames(video.video_id)["frame_index"].to_pylist() == list(range(video.num_frames))
        if store.has_labels(video.video_id, VERSION):
            assert store.has_frames(video.video_id), "labels are committed after their frames"
            # Per video, so a version that is not complete yet (the mid-crash state) is checked too.
            rows = store.label_rows(video.video_id, VERSION)
            assert rows["frame_index"].to_pylist() == list(range(video.num_frames))


def crash_trials(make_uri, trials: int, seed: int, env: dict | None = None) -> None:
    videos = [SyntheticVideo(name) for name in NAMES]
    calibration = start_writer(make_uri("calibrate"), NAMES, env)  # how long a whole write takes
    started = time.perf_counter()
    assert calibration.stdout.readline().strip() == "done", calibration.stderr.read()
    duration = time.perf_counter() - started
    calibration.wait()
    rng = random.Random(seed)
    interrupted = 0
    for trial in range(trials):
        uri = make_uri(f"trial{trial}")
        writer = start_writer(uri, NAMES, env)
        time.sleep(rng.uniform(0, duration))
        writer.send_signal(signal.SIGKILL)
        writer.wait()
        # Mid-write only if the kill landed before the writer said "done" (not merely before exit).
        mid_write = writer.returncode == -signal.SIGKILL and "done" not in writer.stdout.read()
        interrupted += mid_write
        if not mid_write:  # writes run faster now than under the calibration's load: aim earlier
            duration /= 2
        store = storage.open_store(uri)
        assert_all_or_nothing(store, videos)

        for video in videos:  # the re-run completes with every frame exactly once
            write_video(store, video)
        assert_all_or_nothing(store, videos)
        assert store.label_versions() == [VERSION]
        assert store.labels().num_rows == sum(video.num_frames for video in videos)
        gc(store, older_than_s=0)
        assert verify(store) == [] and info(store)["orphan_files"] == 0
    assert interrupted >= trials // 2, f"only {interrupted}/{trials} kills landed mid-write"


def test_sigkill_mid_write_local(tmp_path):
    crash_trials(lambda name: str(tmp_path / name), trials=8, seed=1)


@pytest.mark.slow
def test_sigkill_mid_write_local_many(tmp_path):
    crash_trials(lambda name: str(tmp_path / name), trials=60, seed=2)


def test_sigkill_mid_write_s3(s3_env, s3_uri):
    crash_trials(lambda name: f"{s3_uri}/{name}", trials=4, seed=3, env=s3_env)


@pytest.mark.slow
def test_sigkill_mid_write_s3_many(s3_env, s3_uri):
    crash_trials(lambda name: f"{s3_uri}/{name}", trials=30, seed=4, env=s3_env)


@pytest.mark.parametrize("backend", ["local", "s3"])
def test_two_writers_different_videos(backend, tmp_path, request):
    env = request.getfixturevalue("s3_env") if backend == "s3" else None
    uri = request.getfixturevalue("s3_uri") if backend == "s3" else str(tmp_path / "store")
    names = [["p1-a", "p1-b", "p1-c"], ["p2-a", "p2-b", "p2-c"]]
    writers = [start_writer(uri, group, env) for group in names]
    for writer in writers:
        out, err = writer.communicate(timeout=120)
        assert writer.returncode == 0 and out.strip() == "done", err
    store = storage.open_store(uri)
    videos = [SyntheticVideo(name) for group in names for name in group]
    assert store.videos() == sorted(video.video_id for video in videos)
    assert store.label_versions() == [VERSION]
    assert store.labels().num_rows == sum(video.num_frames for video in videos)
    assert verify(store) == []
