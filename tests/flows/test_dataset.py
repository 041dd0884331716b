"""The dataset and relabel flows end to end on synthetic clips, plus a corrupt file."""

from __future__ import annotations

import json
import shutil

from prefect import tags
from prefect.client.orchestration import get_client
from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterKey

from flows.settings import Execution
from storage import open_store
from storage.maintenance import verify
from tests.flows.conftest import LABELING, THREADS, dask_task_names, render_clip, task_runs, unit_runs


def by_name(result: dict) -> dict:
    return {video["source_uri"].rsplit("/", 1)[-1]: video for video in result["videos"]}


def latest_artifact(key: str):
    with get_client(sync_client=True) as client:
        artifacts = client.read_artifacts(artifact_filter=ArtifactFilter(key=ArtifactFilterKey(any_=[key])))
    return max(artifacts, key=lambda artifact: artifact.created)


def test_dataset_labels_good_clips_and_reports_the_corrupt_one(labeled_store):
    videos = by_name(labeled_store)
    assert labeled_store["counts"] == {"labeled": 2, "already labeled": 0, "failed": 1}
    assert videos["a.mp4"]["status"] == videos["b.mp4"]["status"] == "labeled"
    assert videos["a.mp4"]["summary"]["label_version"] == LABELING.to_config().label_version
    assert videos["a.mp4"]["summary"]["counts"]["ok"] > 0
    assert videos["bad.mp4"]["status"] == "failed" and "InputError" in videos["bad.mp4"]["reason"]
    store = open_store(labeled_store["store"])
    assert verify(store) == []
    assert len(store.videos()) == 2
    runs = task_runs("first-run")
    assert sorted(run.state_name for run in unit_runs("first-run")) == ["Completed", "Completed"]
    bad_ingest = next(run for run in runs if run.name.endswith("bad.mp4"))
    assert bad_ingest.state_name == "Failed" and bad_ingest.run_count == 1  # deterministic: no retries


def test_run_artifacts_table_and_report_with_overlays(labeled_store):
    rows = json.loads(latest_artifact("ghost-label-videos").data)
    assert {row["video"]: row["status"] for row in rows} == {
        "a.mp4": "labeled",
        "b.mp4": "labeled",
        "bad.mp4": "failed",
    }
    assert {"frames", "yield", "null frames", "camera height", "models", "seconds"} <= set(rows[0])
    report = latest_artifact("ghost-label-report").data
    assert "InputError" in report and report.count("data:image/jpeg;base64,") >= 2


def test_second_run_hits_the_cache_without_sfm(labeled_store, inbox):
    from flows.dataset import dataset

    with tags("second-run"):
        result = dataset(store=labeled_store["store"], inbox=str(inbox), labeling=LABELING, execution=THREADS)
    assert result["counts"] == {"labeled": 0, "already labeled": 2, "failed": 1}
    assert unit_runs("second-run") == []  # no unit task at all: the store says both are done
    assert not [run for run in task_runs("second-run") if run.name.startswith("commit ")]


def test_relabel_on_dask_labels_only_the_new_clip(labeled_store, inbox, dask_address, tmp_path):
    from flows.relabel import relabel

    shutil.copy(render_clip(tmp_path / "c", seed=2, turn="s"), inbox / "c.mp4")
    execution = Execution(runner="dask", address=dask_address)
    with tags("relabel"):
        result = relabel(
            inbox=str(inbox), store=labeled_store["store"], labeling=LABELING, execution=execution
        )
    videos = by_name(result)
    assert result["counts"] == {"labeled": 1, "already labeled": 2, "failed": 1}
    assert videos["c.mp4"]["status"] == "labeled"
    [unit] = unit_runs("relabel")
    assert unit.state_name == "Completed" and videos["c.mp4"]["summary"]["video_id"] in unit.name
    assert {"ingest", "label_unit"} <= dask_task_names(dask_address)  # SfM ran on a Dask worker
    store = open_store(labeled_store["store"])
    assert len(store.videos()) == 3 and verify(store) == []


def test_dataset_flow_on_dask_reuses_the_store(labeled_store, inbox, dask_address):
    from flows.dataset import dataset

    inputs = [str(inbox / "a.mp4"), str(inbox / "b.mp4")]
    with tags("dask-dataset"):
        result = dataset(
            store=labeled_store["store"],
            inputs=inputs,
            labeling=LABELING,
            execution=Execution(runner="dask", address=dask_address),
        )
    assert result["counts"] == {"labeled": 0, "already labeled": 2, "failed": 0}
    ingests = [run for run in task_runs("dask-dataset") if run.name.startswith("ingest ")]
    assert sorted(run.state_name for run in ingests) == ["Completed", "Completed"]


def test_relabel_all_with_an_unchanged_config_has_nothing_to_do(labeled_store, inbox):
    from flows.relabel import relabel

    result = relabel(
        inbox=str(inbox), store=labeled_store["store"], all=True, labeling=LABELING, execution=THREADS
    )
    assert result["counts"]["labeled"] == 0
    assert result["counts"]["already labeled"] == len(open_store(labeled_store["store"]).videos())


def test_relabel_all_after_a_setting_change_finds_videos_first_labeled_by_relative_path(
    inbox, tmp_path, monkeypatch
):
    """The nightly job runs from another folder than the `ghost label ./x.mp4` that added the
    video; it must still find the video from the source the store recorded."""
    from flows.dataset import dataset
    from flows.relabel import relabel

    first_folder, nightly_folder = tmp_path / "user", tmp_path / "worker"
    (first_folder / "clips").mkdir(parents=True)
    (nightly_folder / "inbox").mkdir(parents=True)
    shutil.copy(inbox / "a.mp4", first_folder / "clips" / "a.mp4")
    store = str(tmp_path / "store")
    monkeypatch.chdir(first_folder)
    first = dataset(store=store, inputs=["./clips/a.mp4"], labeling=LABELING, execution=THREADS)
    assert first["counts"]["labeled"] == 1

    monkeypatch.chdir(nightly_folder)
    changed = LABELING.model_copy(update={"camera_model": "SIMPLE_PINHOLE"})
    result = relabel(inbox="inbox", store=store, all=True, labeling=changed, execution=THREADS)
    assert result["counts"] == {"labeled": 1, "already labeled": 0, "failed": 0}, result["videos"]
    assert result["label_version"] != first["label_version"]
    assert open_store(store).label_versions() == [
        first["label_version"],
        result["label_version"],
    ]  # oldest first
