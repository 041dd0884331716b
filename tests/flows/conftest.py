"""Fixtures: one Prefect test server, tiny synthetic clips, an inbox and one labeled store.

SfM on a 70-frame 320x180 clip is the slow part of these tests, so the labeled store is made
once per session and the tests read it (the cache tests prove that nothing is relabeled).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

# Before prefect is imported: results, the cache and the test database stay in a temp dir.
os.environ["PREFECT_HOME"] = tempfile.mkdtemp(prefix="ghost-prefect-home-")
os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")

import pytest
from prefect import tags
from prefect.client.orchestration import get_client
from prefect.client.schemas.filters import TaskRunFilter, TaskRunFilterTags
from prefect.settings import PREFECT_API_URL
from prefect.testing.utilities import prefect_test_harness

from flows.settings import Execution, LabelSettings

CLIP_FRAMES = 70  # min_frames is 20; 70 leaves 20 frames with a full 5 s future
CLIP_SIZE = (320, 180)
# Native size (no resize) and a fixed camera model (no calibration pass): the cheapest SfM.
LABELING = LabelSettings(size="native", camera_model="SIMPLE_RADIAL")
THREADS = Execution(runner="threads", workers=2)


def render_clip(out: Path, seed: int, turn: str, frames: int = CLIP_FRAMES) -> Path:
    from ghost_tasks.synth import SynthConfig, write_synthetic_clip

    config = SynthConfig(frames=frames, width=CLIP_SIZE[0], height=CLIP_SIZE[1], seed=seed, turn=turn)
    return write_synthetic_clip(out, config, progress=False) / "video.mp4"


def task_runs(tag: str) -> list:
    """Task runs of the flow runs started under `prefect.tags(tag)`, as the API recorded them."""
    with get_client(sync_client=True) as client:
        return client.read_task_runs(task_run_filter=TaskRunFilter(tags=TaskRunFilterTags(all_=[tag])))


def dask_task_names(address: str) -> set[str]:
    """Functions the Dask scheduler has run tasks of (prefect-dask keys them by function name)."""
    import distributed

    with distributed.Client(address) as client:
        return set(client.run_on_scheduler(lambda dask_scheduler: sorted(dask_scheduler.task_prefixes)))


def unit_runs(tag: str) -> list:
    return [run for run in task_runs(tag) if run.name.startswith("label ")]


@pytest.fixture(scope="session", autouse=True)
def prefect_server():
    with prefect_test_harness(server_startup_timeout=120):
        yield


@pytest.fixture(scope="session")
def inbox(tmp_path_factory) -> Path:
    """Two clips and a corrupt file (random bytes named like a video)."""
    folder = tmp_path_factory.mktemp("inbox")
    clips = tmp_path_factory.mktemp("clips")
    for name, seed, turn in (("a", 0, "left"), ("b", 1, "right")):
        shutil.copy(render_clip(clips / name, seed, turn), folder / f"{name}.mp4")
    (folder / "bad.mp4").write_bytes(os.urandom(100_000))
    return folder


@pytest.fixture(scope="session")
def labeled_store(inbox, tmp_path_factory) -> dict:
    """The dataset flow's first run over the inbox, into a fresh store."""
    from flows.dataset import dataset

    store = str(tmp_path_factory.mktemp("store") / "store")
    with tags("first-run"):
        result = dataset(store=store, inbox=str(inbox), labeling=LABELING, execution=THREADS)
    return result


def local_cluster():
    """A real local Dask cluster on loopback: two worker processes, one thread each, reporting to
    the test server (without PREFECT_API_URL each worker starts a Prefect server of its own)."""
    import distributed  # test dependencies ([test] extra): a missing one fails, never skips
    import prefect_dask  # noqa: F401

    return distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
        env={"PREFECT_API_URL": PREFECT_API_URL.value()},
    )


@pytest.fixture(scope="session")
def dask_address():
    with local_cluster() as cluster:
        yield cluster.scheduler_address
