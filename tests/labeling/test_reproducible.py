"""The same footage, settings and thread count give the same labels: statuses, heights, masks."""

from __future__ import annotations

import numpy as np

from ghost_cli import main
from storage import open_store


def labels_of(store_dir) -> dict[int, tuple]:
    store = open_store(str(store_dir))
    [video_id] = store.videos()
    version = store.latest_version()
    rows = store.label_rows(video_id, version)
    return {
        frame: (status, height, store.read_mask(video_id, version, frame))
        for frame, status, height in zip(
            rows["frame_index"].to_pylist(), rows["status"].to_pylist(), rows["camera_height"].to_pylist()
        )
    }


def test_two_runs_on_two_threads_give_the_same_labels(tmp_path):
    """Two COLMAP threads: extraction numbers images as its threads finish, the CPU matcher and
    multi-threaded bundle adjustment sum in thread order; each made runs differ before."""
    from ghost_tasks.synth import SynthConfig, write_synthetic_clip

    clip = write_synthetic_clip(
        tmp_path / "clip", SynthConfig(frames=90, width=320, height=180, seed=7, turn="right"), progress=False
    )
    runs = []
    for run in range(2):
        store = tmp_path / f"store{run}"
        flags = ["--store", str(store), "--size", "native", "--threads", "2"]
        assert main(["label", str(clip / "video.mp4"), *flags]) == 0
        runs.append(labels_of(store))
    first, second = runs
    assert sorted(first) == sorted(second) == list(range(90))
    assert sum(status == "ok" for status, _, _ in first.values()) >= 30
    differing = [frame for frame in first if first[frame] != second[frame]]
    assert differing == [], f"frames labeled differently: {differing[:10]}"
    heights = [height for _, height, _ in first.values() if height is not None]
    assert np.isfinite(heights).all() and heights
