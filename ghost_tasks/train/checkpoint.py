"""Checkpoint files: only tensors and plain values, so they load with `weights_only=True`."""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

from ghost_tasks.errors import InputError
from ghost_tasks.train.model import IMAGENET, Normalization

FORMAT = 1  # bump when the layout below changes; new optional keys (normalization) do not


def save_checkpoint(path: Path, **content: Any) -> None:
    """Write atomically (temp file + rename): a crash mid-save leaves the previous checkpoint."""
    import torch

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    torch.save({"format": FORMAT, **content}, tmp)
    os.replace(tmp, path)


def copy_checkpoint(source: Path, target: Path) -> None:
    """Make `target` the same file as `source` (a hard link when the disk allows: no second write)."""
    tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}")
    tmp.unlink(missing_ok=True)
    try:
        os.link(source, tmp)
    except OSError:
        shutil.copyfile(source, tmp)
    os.replace(tmp, target)


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A ghost checkpoint's dict (model, optimizer, epoch, best_val_loss, config, normalization).

    Bad files are InputErrors."""
    import torch

    path = Path(path)
    if not path.is_file():
        raise InputError(f"checkpoint {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise InputError(f"checkpoint {path} is unreadable: {str(error).splitlines()[0]}") from error
    if not isinstance(state, dict) or "model" not in state or "config" not in state:
        raise InputError(f"{path} is not a ghost training checkpoint (no model/config)")
    if state.get("format") != FORMAT:
        raise InputError(f"checkpoint {path} has format {state.get('format')}, this ghost reads {FORMAT}")
    return state


def checkpoint_normalization(state: dict[str, Any]) -> Normalization:
    """The input normalisation the checkpoint's network was trained with; checkpoints from before
    it was recorded all trained with ImageNet's."""
    recorded = state.get("normalization")
    if recorded is None:
        return IMAGENET
    try:
        norm = Normalization.from_dict(recorded)
        if len(norm.mean) == len(norm.std) == 3:
            return norm
    except (KeyError, TypeError, ValueError):
        pass
    raise InputError(f"checkpoint normalization {recorded!r} is not an RGB mean/std pair")
