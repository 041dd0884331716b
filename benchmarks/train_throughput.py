"""Training throughput: loader images/s, compute images/s and end-to-end train images/s.

    python benchmarks/train_throughput.py                                   # CPU, 256x128, under a minute
    python benchmarks/train_throughput.py --device cuda --size 1280x704     # one GPU, about 3 minutes
    python benchmarks/train_throughput.py --loader-only --frame-size 1280x720 --size 1280x704 --workers 2

Three figures tell where the limit is: the DataLoader alone (PNG decode + resize from a
synthetic store of camera-sized frames), the model alone on a batch already in memory, and
both together as `ghost train` runs them. Goal: >= 200 images/s on one H100 at
704x1280 with the loader never the limit (loader images/s > compute images/s).
Prints the figures and writes benchmarks/results/train_throughput.json.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run as a script: benchmarks.common

from benchmarks.common import add_json_argument, write_json


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    parser.add_argument(
        "--size", default=None, help="training WIDTHxHEIGHT (default 256x128 on CPU, 1280x704 on CUDA)"
    )
    parser.add_argument(
        "--frame-size",
        default=None,
        help="stored frame WIDTHxHEIGHT (default 320x160 on CPU, 1280x720 on CUDA)",
    )
    from ghost_tasks.train.model import ARCHITECTURES, ModelConfig

    parser.add_argument("--arch", default=ModelConfig.arch, choices=tuple(ARCHITECTURES))
    parser.add_argument("--batch-size", type=int, default=None, help="default 4 on CPU, 16 on CUDA")
    parser.add_argument(
        "--workers", type=int, default=None, help="DataLoader workers (default: as ghost train)"
    )
    parser.add_argument(
        "--steps", type=int, default=None, help="timed batches per figure (default 8 on CPU, 150 on CUDA)"
    )
    parser.add_argument(
        "--warmup", type=int, default=None, help="untimed batches first (default 2 on CPU, 20 on CUDA)"
    )
    parser.add_argument("--frames", type=int, default=96, help="synthetic store frames, cycled through")
    parser.add_argument(
        "--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)"
    )
    parser.add_argument(
        "--loader-only", action="store_true", help="measure the loader only (e.g. 720p decode on a CPU box)"
    )
    parser.add_argument("--store", default=None, help="read this store instead of writing a synthetic one")
    add_json_argument(parser, __file__, "--out")
    args = parser.parse_args()

    import torch

    from ghost_tasks.config import parse_size
    from ghost_tasks.train.data import SIZE_MULTIPLE, ResizedSamples
    from ghost_tasks.train.loop import default_workers, make_loader, resolve_device

    if args.threads:
        torch.set_num_threads(args.threads)
    device = resolve_device(args.device)
    cuda = device.type == "cuda"
    size = parse_size(
        args.size or ("1280x704" if cuda else "256x128"), native=False, multiple_of=SIZE_MULTIPLE
    )
    frame_size = tuple(
        int(v) for v in (args.frame_size or ("1280x720" if cuda else "320x160")).lower().split("x")
    )
    batch = args.batch_size or (16 if cuda else 4)
    steps = args.steps or (150 if cuda else 8)
    warmup = args.warmup if args.warmup is not None else (20 if cuda else 2)
    workers = args.workers if args.workers is not None else default_workers(cuda)
    if cuda:
        torch.backends.cudnn.benchmark = True

    figures: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        store_uri = args.store
        if store_uri is None:
            from ghost_tasks.train.synthetic import write_synthetic_store

            start = time.perf_counter()
            half = args.frames // 2
            store_uri = write_synthetic_store(
                f"{tmp}/store", {"bench-a": args.frames - half, "bench-b": half}, frame_size
            )
            print(
                f"wrote synthetic store: {args.frames} frames {frame_size[0]}x{frame_size[1]} in "
                f"{time.perf_counter() - start:.1f}s"
            )
        from storage import open_store, torch_dataset

        dataset = ResizedSamples(torch_dataset(open_store(store_uri)), size)
        loader = make_loader(dataset, batch, workers, cuda, shuffle=torch.Generator().manual_seed(0))
        stream = endless(loader)

        # 1. The loader alone (with the host-to-device copy on CUDA).
        for _ in range(warmup):
            next(stream)
        start = time.perf_counter()
        for _ in range(steps):
            for tensor in next(stream):
                tensor.to(device, non_blocking=True)
        if cuda:
            torch.cuda.synchronize()
        figures["loader_images_per_s"] = round(steps * batch / (time.perf_counter() - start), 2)
        if not args.loader_only:
            figures.update(measure_model(args.arch, device, stream, batch, steps, warmup))
            figures["loader_is_limit"] = figures["loader_images_per_s"] < figures["compute_images_per_s"]

    result = {
        "device": torch.cuda.get_device_name(device) if cuda else cpu_name(),
        "cpu_count": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "arch": args.arch,
        "size": list(size),
        "frame_size": list(frame_size),
        "batch_size": batch,
        "workers": workers,
        "steps": steps,
        "precision": "bf16 autocast, channels_last" if cuda else "fp32",
        **figures,
    }
    for key, value in result.items():
        print(f"{key:>22}: {value}")
    write_json(args.json, result)
    print(f"wrote {args.json}")


def measure_model(
    arch: str, device: Any, stream: Iterator, batch: int, steps: int, warmup: int
) -> dict[str, Any]:
    """Compute-only images/s (one resident batch, reused) and train images/s (fresh loader batches)."""
    import torch

    from ghost_tasks.train.config import TrainConfig
    from ghost_tasks.train.loop import train_step
    from ghost_tasks.train.model import ModelConfig, build_model

    cuda = device.type == "cuda"
    defaults = TrainConfig(store="", run_dir="")
    model = build_model(ModelConfig(arch=arch, pretrained=False))
    model.to(device, memory_format=torch.channels_last if cuda else torch.contiguous_format).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=defaults.lr)

    def timed(source: Iterator) -> float:
        for _ in range(warmup):
            train_step(model, optimizer, *next(source), device, defaults.loss, defaults.photometric)
        if cuda:
            torch.cuda.synchronize()
        start = time.perf_counter()
        for _ in range(steps):
            loss = train_step(model, optimizer, *next(source), device, defaults.loss, defaults.photometric)
        float(loss)  # waits for the last step
        return steps * batch / (time.perf_counter() - start)

    fixed = next(stream)
    if cuda:
        fixed = tuple(t.pin_memory() for t in fixed)
    figures: dict[str, Any] = {"compute_images_per_s": round(timed(repeat(fixed)), 2)}
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    figures["train_images_per_s"] = round(timed(stream), 2)
    if cuda:
        figures["peak_memory_gib"] = round(torch.cuda.max_memory_allocated(device) / 2**30, 2)
    return figures


def endless(loader: Any) -> Iterator:
    while True:
        yield from loader


def repeat(item: Any) -> Iterator:
    while True:
        yield item


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


if __name__ == "__main__":
    main()
