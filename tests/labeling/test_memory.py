"""The heap a work unit freed goes back to the OS before the next unit (bounded memory)."""

from __future__ import annotations

import ctypes

import pytest

from ghost_tasks import labeling, pipeline
from ghost_tasks.memory import release_freed_heap
from tests.noise_video import ingested_noise_video


def resident_bytes() -> int:
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmRSS in /proc/self/status")


def test_freed_small_blocks_are_returned_to_the_os():
    libc = ctypes.CDLL("libc.so.6")
    libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    block, count = 1024, 200_000  # 200 MiB in blocks far below the mmap threshold: heap, like COLMAP's
    blocks = [libc.malloc(block) for _ in range(count)]
    for address in blocks:
        ctypes.memset(address, 1, block)
    for address in blocks[:-1]:  # the last one pins the heap's top, so free() alone cannot shrink it
        libc.free(address)
    held = resident_bytes()
    assert release_freed_heap()
    released = held - resident_bytes()
    libc.free(blocks[-1])
    assert released > 0.5 * block * count, f"only {released / 2**20:.0f} MiB released"


def test_each_unit_trims_the_heap_even_when_it_fails(tmp_path, monkeypatch):
    store_uri, config, ingest = ingested_noise_video(tmp_path, 24, (96, 64))
    trims = []
    monkeypatch.setattr(pipeline, "release_freed_heap", lambda: trims.append(1) or True)

    def failing_unit(*args, **kwargs):
        raise RuntimeError("SfM died (test)")

    monkeypatch.setattr(labeling, "label_unit", failing_unit)
    with pytest.raises(RuntimeError, match="SfM died"):
        pipeline.label_unit(store_uri, ingest.video_id, ingest.units[0], ingest.num_frames, config)
    assert trims == [1]
