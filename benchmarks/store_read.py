"""Random-access read cost of the shard store vs plain PNG files, on local disk and S3 (moto).

    .venv/bin/python benchmarks/store_read.py [--frames 120] [--size 640x360]

Reads every labelled sample (frame PNG + mask PNG) once in random order through a freshly
opened store, so shard footers are read cold, and reports samples/s and bytes read per sample
divided by the sample's own size (target <= 1.5). Writes benchmarks/results/store_read.json.
"""

from __future__ import annotations

import argparse
import os
import random
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

import storage
from benchmarks.common import add_json_argument, write_json
from storage.schema import LabelRow

VERSION = "bench"
BUCKET = "ghost-bench"


@dataclass(frozen=True)
class Result:
    backend: str
    reader: str
    samples: int
    samples_per_s: float
    bytes_per_sample: float
    sample_bytes: float  # mean PNG image + mask size
    read_amplification: float  # bytes read / sample size


def synthetic_samples(count: int, width: int, height: int, seed: int = 0) -> list[tuple[bytes, bytes]]:
    """Smooth gradients plus noise: PNG sizes in the range of real dashcam frames per pixel."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 255, width, dtype=np.float32)[None, :, None]
    y = np.linspace(0, 255, height, dtype=np.float32)[:, None, None]
    samples = []
    for index in range(count):
        base = (x * 0.5 + y * 0.5 + index) % 256
        noise = rng.normal(0, 12, (height, width, 3))
        image = np.clip(base + noise, 0, 255).astype(np.uint8)
        mask = np.zeros((height, width), np.uint8)
        cv2.fillConvexPoly(
            mask,
            np.array(
                [
                    [width // 2 - 40, height],
                    [width // 2 + 40, height],
                    [width // 2 + 5 + index % 30, height // 2],
                    [width // 2 - 5, height // 2],
                ]
            ),
            255,
        )
        samples.append((cv2.imencode(".png", image)[1].tobytes(), cv2.imencode(".png", mask)[1].tobytes()))
    return samples


def _mask(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)


def fill_store(uri: str, options: dict, samples: list[tuple[bytes, bytes]], shard_frames: int) -> str:
    store = storage.open_store(uri, options)
    video_id = storage.video_id_from_digest("0" * 64, "bench")
    frame_uris, label_uris = [], []
    for start in range(0, len(samples), shard_frames):
        indices = range(start, min(start + shard_frames, len(samples)))
        frame_uris.append(
            store.write_frame_shard(
                video_id,
                start // shard_frames,
                [{"frame_index": i, "timestamp_s": i / 10, "image": samples[i][0]} for i in indices],
            )
        )
        label_uris.append(
            store.write_unit_labels(
                video_id,
                VERSION,
                start // shard_frames,
                [
                    LabelRow(
                        frame_index=i,
                        timestamp_s=i / 10,
                        status="ok",
                        camera_height=1.5,
                        model_id=0,
                        mask=_mask(samples[i][1]),
                    )
                    for i in indices
                ],
                {},
            )
        )
    store.commit_frames(video_id, {"fps": 10}, frame_uris)
    store.commit_labels(video_id, VERSION, {"bench": True}, {}, label_uris)
    return video_id


def measure_store(
    backend: str, uri: str, options: dict, video_id: str, order: list[int], sample_bytes: float
) -> Result:
    store = storage.open_store(uri, options)
    store.stats.reset()
    started = time.perf_counter()
    for index in order:
        store.read_frame(video_id, index)
        store.read_mask(video_id, VERSION, index)
    elapsed = time.perf_counter() - started
    per_sample = store.stats.bytes_read / len(order)
    return Result(
        backend,
        "store",
        len(order),
        len(order) / elapsed,
        per_sample,
        sample_bytes,
        per_sample / sample_bytes,
    )


def measure_files(backend: str, read, order: list[int], sample_bytes: float) -> Result:
    started = time.perf_counter()
    total = sum(len(read(f"frames/{i:06d}.png")) + len(read(f"masks/{i:06d}.png")) for i in order)
    elapsed = time.perf_counter() - started
    return Result(
        backend,
        "png files",
        len(order),
        len(order) / elapsed,
        total / len(order),
        sample_bytes,
        total / len(order) / sample_bytes,
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--size", default="640x360", help="WIDTHxHEIGHT")
    parser.add_argument(
        "--shard-frames",
        "--unit",
        "--chunk",
        dest="shard_frames",
        type=int,
        default=40,
        help="frames per shard",
    )
    add_json_argument(parser, __file__, "--out")
    args = parser.parse_args()
    width, height = (int(value) for value in args.size.split("x"))

    samples = synthetic_samples(args.frames, width, height)
    sample_bytes = float(np.mean([len(image) + len(mask) for image, mask in samples]))
    order = random.Random(0).sample(range(args.frames), args.frames)
    results = []

    with tempfile.TemporaryDirectory() as scratch:
        local_uri = os.path.join(scratch, "store")
        video_id = fill_store(local_uri, {}, samples, args.shard_frames)
        results.append(measure_store("local", local_uri, {}, video_id, order, sample_bytes))
        for index, (image, mask) in enumerate(samples):
            for folder, data in (("frames", image), ("masks", mask)):
                os.makedirs(os.path.join(scratch, "png", folder), exist_ok=True)
                with open(os.path.join(scratch, "png", folder, f"{index:06d}.png"), "wb") as handle:
                    handle.write(data)

        def read_local(rel: str) -> bytes:
            with open(os.path.join(scratch, "png", rel), "rb") as handle:
                return handle.read()

        results.append(measure_files("local", read_local, order, sample_bytes))

    import boto3
    import s3fs
    from moto.server import ThreadedMotoServer

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    try:
        host, port = server.get_host_and_port()
        endpoint = f"http://{host}:{port}"
        credentials = {
            "aws_access_key_id": "bench",
            "aws_secret_access_key": "bench",
            "region_name": "us-east-1",
        }
        boto3.client("s3", endpoint_url=endpoint, **credentials).create_bucket(Bucket=BUCKET)
        options = {
            "key": "bench",
            "secret": "bench",
            "client_kwargs": {"endpoint_url": endpoint, "region_name": "us-east-1"},
        }
        s3_uri = f"s3://{BUCKET}/store"
        video_id = fill_store(s3_uri, options, samples, args.shard_frames)
        results.append(measure_store("s3 (moto, loopback)", s3_uri, options, video_id, order, sample_bytes))
        fs = s3fs.S3FileSystem(**options, skip_instance_cache=True)
        for index, (image, mask) in enumerate(samples):
            fs.pipe_file(f"{BUCKET}/png/frames/{index:06d}.png", image)
            fs.pipe_file(f"{BUCKET}/png/masks/{index:06d}.png", mask)
        results.append(
            measure_files(
                "s3 (moto, loopback)", lambda rel: fs.cat_file(f"{BUCKET}/png/{rel}"), order, sample_bytes
            )
        )
    finally:
        server.stop()

    print(
        f"{args.frames} samples of {width}x{height}, {args.shard_frames} per shard, mean sample "
        f"{sample_bytes / 1024:.1f} KiB"
    )
    print(f"{'backend':22} {'reader':10} {'samples/s':>10} {'KiB/sample':>11} {'read/size':>10}")
    for result in results:
        print(
            f"{result.backend:22} {result.reader:10} {result.samples_per_s:10.1f} "
            f"{result.bytes_per_sample / 1024:11.1f}"
            f" {result.read_amplification:10.3f}"
        )
    write_json(
        args.json,
        {
            "frames": args.frames,
            "size": [width, height],
            "shard_frames": args.shard_frames,
            "target_read_amplification": 1.5,
            "results": [asdict(result) for result in results],
        },
    )
    print(f"wrote {args.json}")
    worst = max(result.read_amplification for result in results if result.reader == "store")
    return 0 if worst <= 1.5 else 1


if __name__ == "__main__":
    sys.exit(main())
