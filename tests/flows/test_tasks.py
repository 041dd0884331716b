"""Retry, cache and runner behaviour without SfM (fakes stand in for the pipeline)."""

from __future__ import annotations

import os

import pytest
from prefect import flow

from flows import tasks
from flows.runners import build_task_runner
from flows.settings import Execution, LabelSettings
from ghost_cli import main
from ghost_tasks.errors import GhostError, InputError
from ghost_tasks.frames import WorkUnit
from ghost_tasks.pipeline import IngestResult, UnitOutcome
from ghost_tasks.progress import ProgressEvent, Stage


@pytest.mark.parametrize(
    ("error", "transient"),
    [
        (ConnectionResetError("peer"), True),
        (TimeoutError("slow"), True),
        (OSError(5, "I/O error"), True),
        (FileNotFoundError("gone"), False),
        (InputError("bad.mp4: not a readable video"), False),
        (GhostError("bad setting"), False),
        (ValueError("bug"), False),
    ],
)
def test_only_transient_errors_are_retried(error, transient):
    assert tasks.is_transient(error) is transient


def test_transient_ingest_error_is_retried_and_input_error_is_not(monkeypatch):
    calls = []

    def flaky_ingest(source_uri, store_uri, frames, progress):
        calls.append(source_uri)
        if source_uri == "bad.mp4":
            raise InputError("bad.mp4: not a readable video")
        if calls.count(source_uri) == 1:
            raise ConnectionResetError("S3 hung up")
        return IngestResult("video-0", store_uri, source_uri, 30, (), False)

    monkeypatch.setattr(tasks.pipeline, "ingest_video", flaky_ingest)
    fast_ingest = tasks.ingest.with_options(retry_delay_seconds=0, retry_jitter_factor=None)

    @flow
    def ingest_both():
        good, bad = (
            fast_ingest.submit("good.mp4", "memory://s", None),
            fast_ingest.submit("bad.mp4", "memory://s", None),
        )
        bad.wait()
        return good.result().num_frames, bad.state.is_failed()

    assert ingest_both() == (30, True)
    assert calls.count("good.mp4") == 2 and calls.count("bad.mp4") == 1


def test_unit_tasks_have_no_result_cache_the_store_decides(monkeypatch):
    calls = []

    def fake_label(store_uri, video_id, unit, num_frames, config, progress, reuse_staged, units_at_once):
        calls.append((store_uri, reuse_staged, units_at_once))
        progress(ProgressEvent(Stage.MATCH, 1, 4, "unit 0"))
        return UnitOutcome(video_id, unit.index, f"{store_uri}/shard", {"ok": 1}, {}, "PINHOLE", (), 0.1)

    monkeypatch.setattr(tasks.pipeline, "label_unit", fake_label)
    unit = WorkUnit(index=0, start=0, own_start=0, own_stop=30, stop=30)
    config = LabelSettings().to_config()

    @flow
    def label_once(reuse: bool = True):
        return tasks.label_unit("memory://same", "video-x", unit, 30, config, reuse, 2, return_state=True)

    assert [label_once().name, label_once().name, label_once(reuse=False).name] == ["Completed"] * 3
    assert calls == [("memory://same", True, 2), ("memory://same", True, 2), ("memory://same", False, 2)]


def test_missing_ray_is_one_clear_error(monkeypatch):
    import sys

    import prefect_dask  # noqa: F401 (a test dependency: missing, the test fails)

    monkeypatch.setitem(sys.modules, "prefect_ray", None)  # `import prefect_ray` now raises ImportError
    with pytest.raises(GhostError, match=r"pip install -e '\.\[ray\]'"):
        build_task_runner(Execution(runner="ray"))


def test_cluster_runner_refuses_the_ephemeral_server():
    from prefect.settings import PREFECT_API_URL, temporary_settings

    with temporary_settings(updates={PREFECT_API_URL: None}):
        with pytest.raises(GhostError, match="make serve"):
            build_task_runner(Execution(runner="dask"))
    assert type(build_task_runner(Execution(workers=3))).__name__ == "ThreadPoolTaskRunner"


def test_concurrent_units_share_this_machines_threads(monkeypatch):
    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    assert Execution(workers=2).colmap_threads(LabelSettings()) == 4
    assert Execution(workers=3).colmap_threads(LabelSettings(threads=6)) == 2
    assert Execution(runner="dask", workers=4).colmap_threads(LabelSettings()) == 2  # a local cluster
    remote = Execution(runner="dask", address="tcp://10.0.0.5:8786", workers=4)
    assert remote.colmap_threads(LabelSettings()) is None  # remote workers use their own cores
    assert remote.colmap_threads(LabelSettings(threads=3)) == 3
    assert (Execution(workers=3).units_per_machine, remote.units_per_machine) == (3, 1)


def test_cli_maps_flags_to_the_label_config(capsys):
    assert LabelSettings(size="native", fps=5).to_config().frames.size is None
    assert main(["flow", "dataset", "--store", "memory://x", "--size", "12x"]) == 2
    assert "size must be WxH" in capsys.readouterr().err
    assert main(["flow", "dataset", "--store", "memory://x", "--runner", "ray"]) == 2


def test_the_progress_artifact_shows_the_event_and_spares_the_api(monkeypatch):
    sent = []
    monkeypatch.setattr(
        tasks,
        "create_progress_artifact",
        lambda percent, description: sent.append((percent, description)) or "artifact-1",
    )
    monkeypatch.setattr(
        tasks,
        "update_progress_artifact",
        lambda artifact_id, percent, description: sent.append((percent, description)),
    )
    artifact = tasks.ProgressArtifact("video-x unit 0", step=10.0)
    for done in range(0, 101):  # one event per pair: only every 10 % reaches the API
        artifact(ProgressEvent(Stage.MATCH, done, 100, "unit 0"))
    artifact(ProgressEvent(Stage.DONE, 1, 1))
    assert sent[0] == (0.0, "video-x unit 0: match 0/100")
    assert sent[-2] == (100.0, "video-x unit 0: match 100/100")
    assert sent[-1] == (100.0, "video-x unit 0: done")
    assert len(sent) == 12


def test_the_flows_workers_follow_the_cli_rule():
    import pydantic

    with pytest.raises(pydantic.ValidationError, match="workers must be an int of at least 1, got 0"):
        Execution(workers=0)
