"""A dataset flow killed mid-video: the re-run labels only what was not finished.

The flow runs in its own process on a real 2-worker Dask LocalCluster, labeling a clip split
into three work units; as soon as the first unit's label shard is staged in the store, the flow
is SIGKILLed and the cluster shut down with it (the machine went away), so one or two units are
staged and at least one never ran. The re-run must reuse every staged shard (the store says
they are done), label the rest itself, verify, hold every frame exactly once and equal a clean
run's labels. COLMAP runs on one thread with fixed seeds, so a clean run is reproducible to the
byte.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from prefect.settings import PREFECT_API_URL

from flows.dataset import dataset
from flows.settings import Execution, LabelSettings
from storage import open_store
from storage.maintenance import verify
from tests.flows.conftest import local_cluster, render_clip

UNITS = LabelSettings(size="native", camera_model="SIMPLE_RADIAL", unit_frames=50, threads=1)  # 3 units
ROOT = Path(__file__).resolve().parents[2]


def staged(store_root: Path) -> set[str]:
    return (
        {str(path.relative_to(store_root)) for path in (store_root / "labels").rglob("*.parquet")}
        if (store_root / "labels").exists()
        else set()
    )


def label_rows(store_uri: str) -> list[tuple]:
    store = open_store(store_uri)
    version = store.latest_version()
    rows = store.labels(version)
    masks = []
    for video_id, frame, has_mask in zip(
        *(rows[name].to_pylist() for name in ("video_id", "frame_index", "has_mask"))
    ):
        masks.append(store.read_mask(video_id, version, frame) if has_mask else None)
    return list(
        zip(rows["frame_index"].to_pylist(), rows["status"].to_pylist(), rows["model_id"].to_pylist(), masks)
    )


@pytest.fixture(scope="module")
def clip(tmp_path_factory) -> Path:
    return render_clip(tmp_path_factory.mktemp("killed") / "clip", seed=4, turn="left", frames=130)


@pytest.fixture
def doomed_cluster():
    """A local Dask cluster of its own: the test shuts it down mid-run."""
    cluster = local_cluster()
    yield cluster
    cluster.close()


def test_killed_flow_resumes_from_the_store(clip, doomed_cluster, tmp_path):
    dask_address = doomed_cluster.scheduler_address
    store_root = tmp_path / "store"
    command = [
        sys.executable,
        "-m",
        "ghost_cli",
        "flow",
        "dataset",
        "--inputs",
        str(clip),
        "--store",
        str(store_root),
        "--size",
        "native",
        "--camera-model",
        "SIMPLE_RADIAL",
        "--unit-frames",
        "50",
        "--threads",
        "1",
        "--runner",
        "dask",
        "--address",
        dask_address,
    ]
    env = {**os.environ, "PREFECT_API_URL": PREFECT_API_URL.value(), "PYTHONPATH": str(ROOT)}
    flow_process = subprocess.Popen(
        command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True
    )
    deadline = time.monotonic() + 300
    while not staged(store_root) and flow_process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert flow_process.poll() is None, (
        f"the flow ended before any unit was staged: {flow_process.stderr.read()[-2000:]}"
    )
    os.killpg(flow_process.pid, signal.SIGKILL)  # the flow and everything it started
    flow_process.wait()
    doomed_cluster.close()  # and the workers with the units in hand: nothing lands after this
    before = staged(store_root)
    assert 1 <= len(before) <= 2, sorted(before)  # two workers: the third unit never started
    assert open_store(str(store_root)).latest_version() is None  # staged, never committed

    resumed = dataset(
        store=str(store_root), inputs=[str(clip)], labeling=UNITS, execution=Execution(workers=2)
    )
    assert resumed["counts"] == {"labeled": 1, "already labeled": 0, "failed": 0}, resumed
    store = open_store(str(store_root))
    assert verify(store) == []
    [video_id] = store.videos()
    manifest = store.labels_manifest(video_id, store.latest_version())
    referenced = {entry["path"] for entry in manifest["shards"]}
    assert len(referenced) == 3
    assert before <= referenced, f"staged units labeled again: {sorted(before - referenced)}"
    assert len(referenced - before) == 3 - len(before), "the resume did not label the rest itself"
    rows = label_rows(store.uri)
    assert [row[0] for row in rows] == list(range(130))  # every frame exactly once

    clean = tmp_path / "clean"
    dataset(store=str(clean), inputs=[str(clip)], labeling=UNITS, execution=Execution(workers=2))
    clean_rows = label_rows(str(clean))
    differ = [row[:3] + clean_row[:3] for row, clean_row in zip(rows, clean_rows) if row != clean_row]
    assert len(clean_rows) == len(rows) and not differ, (
        f"(frame, status, model) resumed vs clean; staged before {sorted(before)}: {differ}"
    )
