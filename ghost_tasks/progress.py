"""Progress of the labeling steps as one typed event, from the steps up to tqdm and Prefect.

A step calls `progress(ProgressEvent(...))`; listeners read the fields, never parse text.
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass


class Stage(enum.Enum):
    """The stages a video goes through, in order; the value is how they are shown."""

    FRAMES = "frames"  # ingest: decode, sample, resize, store (counts frames)
    KEYFRAMES = "keyframes"  # fold near-identical frames of a stop (labeling.label_unit)
    SFM = "sfm"  # SfM starts; its own stages follow
    EXTRACT = "extract"  # SIFT per keyframe (counts frames)
    QUEUED = "queued"  # another unit of this process matches or maps (sfm.colmap.random_turn)
    MATCH = "match"  # sequential matching (counts image pairs)
    MAP = "map"  # incremental or global mapping (counts registered frames)
    REFIT = "refit"  # `auto` camera model: another candidate refit on the mapped model
    REGISTER = "register"  # the frames the mapper left out (`map_every`), by PnP, then one BA
    HEIGHT = "camera height"
    MASKS = "masks"
    DONE = "done"

    @property
    def unit(self) -> str:
        """What `done` and `total` count."""
        return _UNITS.get(self, "stage")


_UNITS = {Stage.FRAMES: "frame", Stage.EXTRACT: "frame", Stage.MATCH: "pair", Stage.MAP: "frame"}


@dataclass(frozen=True)
class ProgressEvent:
    stage: Stage
    done: int  # units done so far (0 when a stage starts)
    total: int  # units in the stage (1 for a stage that only reports its start)
    detail: str = ""  # the work unit the stage runs on, e.g. "unit 3"; "" for the whole video

    @property
    def fraction(self) -> float:
        return self.done / self.total if self.total else 0.0


Progress = Callable[[ProgressEvent], None]


def no_progress(event: ProgressEvent) -> None:
    """A listener that ignores every event (the default of the steps)."""
