"""Structure from motion with pycolmap: SIFT, sequential matching, incremental or global mapping.

The paper's recipe (§III-B: 1000 SIFT features, ratio 0.7, 30 inliers, one SIMPLE_RADIAL_FISHEYE
camera per video, incremental mapper) plus what real footage needed (docs/labeling.md, "SfM").
One module per job:
- `types`: what other steps read (`SparseModel`, `SfmResult`); steps import only these.
- `database`: the COLMAP feature database (one context manager opens and closes it).
- `progress`: reports COLMAP's silent calls, counting the batches of frames and pairs that returned.
- `colmap`: one pycolmap call each: extract, match, map, register in-between frames, refit.
- `strategy`: which calls to make and when to try again: the camera model (`auto`), the
  initial pair, thinning, mapping a bent unit again (`remap_while_bent`), and the config that
  maps a unit again with the video's camera from another unit (`with_video_camera`).
pycolmap is imported inside functions: imported before prefect it aborts the process at exit.
"""

from __future__ import annotations

import importlib

# Attributes load lazily: a step that reads `sfm.types` does not load the mapping strategy.
_EXPORTS = {
    "reconstruct": "ghost_tasks.sfm.strategy",
    "remap_variants": "ghost_tasks.sfm.strategy",
    "remap_while_bent": "ghost_tasks.sfm.strategy",
    "with_video_camera": "ghost_tasks.sfm.strategy",
    "RETRY_BELOW": "ghost_tasks.sfm.strategy",
    "SfmFailure": "ghost_tasks.sfm.types",
    "SfmResult": "ghost_tasks.sfm.types",
    "SparseModel": "ghost_tasks.sfm.types",
    "frame_index_of": "ghost_tasks.sfm.types",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module 'ghost_tasks.sfm' has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
