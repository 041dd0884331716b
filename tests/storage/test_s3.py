"""S3 specifics against a real moto server: create-once manifests (If-None-Match) and races."""

from __future__ import annotations

import json
from dataclasses import replace

import storage
from storage.maintenance import gc, verify
from tests.storage.conftest import BUCKET, s3_options
from tests.storage.synthetic import VERSION, SyntheticVideo, frame_rows, label_rows, write_video


def test_put_once_is_enforced_by_the_server(s3_endpoint):
    """The second conditional PUT gets 412 from the server: nothing client-side decides."""
    store = storage.open_store(f"s3://{BUCKET}/put-once", s3_options(s3_endpoint))
    assert store.backend.put_once("manifests/x.json", b"first")
    assert not store.backend.put_once("manifests/x.json", b"second")
    assert store.backend.get("manifests/x.json") == b"first"
    import boto3

    client = boto3.client(
        "s3",
        endpoint_url=s3_endpoint,
        region_name="us-east-1",
        aws_access_key_id="testing",
        aws_secret_access_key="testing",
    )
    try:
        client.put_object(Bucket=BUCKET, Key="put-once/manifests/x.json", Body=b"third", IfNoneMatch="*")
        raise AssertionError("server accepted a second create-once PUT")
    except client.exceptions.ClientError as error:
        assert error.response["ResponseMetadata"]["HTTPStatusCode"] == 412


def test_racing_commits_of_one_video_keep_the_first(s3_endpoint):
    """Two writers (separate clients) commit the same video with different shards: one wins whole."""
    uri = f"s3://{BUCKET}/race/store"
    first, second = (storage.open_store(uri, s3_options(s3_endpoint)) for _ in range(2))
    video = SyntheticVideo("race", shards=2)
    first_shards = [first.write_frame_shard(video.video_id, c, frame_rows(video, c)) for c in range(2)]
    second_shards = [second.write_frame_shard(video.video_id, 0, frame_rows(video, 0))]
    assert first.commit_frames(video.video_id, {"writer": 1}, first_shards) == second.commit_frames(
        video.video_id, {"writer": 2}, second_shards
    )
    reader = storage.open_store(uri, s3_options(s3_endpoint))
    assert reader.video_meta(video.video_id)["writer"] == 1
    assert reader.frames(video.video_id).num_rows == video.num_frames
    assert verify(reader) == []


def test_s3_gc_and_labels(s3_endpoint):
    store = storage.open_store(f"s3://{BUCKET}/gc/store", s3_options(s3_endpoint))
    video = SyntheticVideo("s3")
    write_video(store, video)
    orphan = store.write_unit_labels(video.video_id, VERSION, 9, label_rows(video, 0), {})
    assert gc(store, older_than_s=0) == [orphan]
    assert verify(store) == []
    manifest = json.loads(store.backend.get(f"manifests/labels/{VERSION}/{video.video_id}.json"))
    assert [shard["unit_index"] for shard in manifest["shards"]] == [0, 1, 2]


def _commit_after_barrier(uri: str, options: dict, writer: int, barrier, results) -> None:
    """One of two racing writers: stage its own shards, wait for the other, commit at once."""
    import logging

    messages: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            messages.append(record.getMessage())

    logging.getLogger("storage").addHandler(Collect())
    logging.getLogger("storage").setLevel(logging.INFO)
    store = storage.open_store(uri, options)
    video = SyntheticVideo("barrier", shards=2)
    frames = [store.write_frame_shard(video.video_id, c, frame_rows(video, c)) for c in range(2)]
    labels = [
        store.write_unit_labels(
            video.video_id,
            VERSION,
            c,
            [replace(row, extra={"writer": writer}) for row in label_rows(video, c)],
        )
        for c in range(2)
    ]
    barrier.wait(timeout=60)
    store.commit_frames(video.video_id, {"writer": writer}, frames)
    store.commit_labels(video.video_id, VERSION, {"writer": "any"}, {"writer": writer}, labels)
    results.put((writer, [message for message in messages if "already committed" in message]))


def test_two_processes_racing_one_commit_exactly_one_wins(s3_endpoint):
    """A true race: two processes released by a barrier create the same manifests at once."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    uri, options = f"s3://{BUCKET}/barrier/store", s3_options(s3_endpoint)
    barrier, results = context.Barrier(2), context.Queue()
    writers = [
        context.Process(target=_commit_after_barrier, args=(uri, options, writer, barrier, results))
        for writer in (1, 2)
    ]
    for process in writers:
        process.start()
    reports = dict(results.get(timeout=120) for _ in writers)
    for process in writers:
        process.join(timeout=60)
        assert process.exitcode == 0
    reader = storage.open_store(uri, options)
    video = SyntheticVideo("barrier", shards=2)
    winner = reader.label_summary(video.video_id, VERSION)["writer"]
    won = {"frames": reader.frames_manifest(video.video_id)["meta"]["writer"], "labels": winner}
    for writer in (1, 2):  # each manifest its own race: frames and labels may go to different writers
        lost = sorted(message.split("/")[1] for message in reports[writer])  # "manifests/<kind>/..."
        assert lost == sorted(kind for kind, by in won.items() if by != writer)  # logged each lost create
    rows = reader.label_rows(video.video_id, VERSION)
    assert rows["frame_index"].to_pylist() == list(range(video.num_frames))
    assert {json.loads(extra)["writer"] for extra in rows["extra"].to_pylist()} == {
        winner
    }  # whole, never mixed
    assert verify(reader) == []


def test_injected_s3_faults_are_retried_and_nothing_is_lost(s3_endpoint):
    """Throttling, 500s and dropped connections on every 4th request: the writes complete."""
    from tests.storage.faults import FaultyProxy

    videos = [SyntheticVideo(f"flaky-{index}") for index in range(2)]
    with FaultyProxy(s3_endpoint, every=4) as proxy:
        store = storage.open_store(f"s3://{BUCKET}/flaky/store", s3_options(proxy.endpoint))
        for video in videos:
            write_video(store, video)
        assert verify(store) == []
    assert all(count > 0 for count in proxy.injected.values()), proxy.injected
    reader = storage.open_store(f"s3://{BUCKET}/flaky/store", s3_options(s3_endpoint))
    assert verify(reader) == []
    assert reader.labels(VERSION)["frame_index"].to_pylist() == [
        i for video in videos for i in range(video.num_frames)
    ]
