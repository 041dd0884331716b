"""A map-style torch Dataset over one label version: (image, mask, meta) by random access.

The dataset pickles only the store URI and a small frame list; each DataLoader worker opens
its own store (and its own file handles / S3 session) on first use, so nothing opened in the
parent is shared across a fork.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import torch.utils.data

from storage.errors import InputError

if TYPE_CHECKING:
    from storage.store import Store

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FrameRef:
    video_id: str
    frame_index: int
    timestamp_s: float
    status: str
    reason: str
    camera_height: float  # NaN when unknown: default_collate cannot batch None
    model_id: int  # -1 when unknown


def _decode(data: bytes, flags: int) -> np.ndarray:
    import cv2

    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if image is None:
        raise InputError("stored image cannot be decoded")
    return image


class LabelledFrames(torch.utils.data.Dataset):
    """A damaged shard (checksum, decoding) stops the reader with the shard's name; with
    `skip_damaged` its samples are replaced by the next readable one, each logged once."""

    def __init__(
        self,
        store_uri: str,
        storage_options: dict,
        version: str,
        frames: list[FrameRef],
        skip_damaged: bool = False,
    ) -> None:
        self.store_uri = store_uri
        self.storage_options = storage_options
        self.version = version
        self.frames = frames
        self.skip_damaged = skip_damaged
        self._store: Store | None = None
        self._pid: int | None = None

    @classmethod
    def from_store(
        cls,
        store: Store,
        version: str,
        videos: Iterable[str] | None,
        statuses: Iterable[str] | None,
        skip_damaged: bool = False,
    ):
        table = store.labels(version).to_pylist()
        wanted_videos = None if videos is None else set(videos)
        wanted_statuses = None if statuses is None else set(statuses)
        if wanted_videos is not None and (missing := wanted_videos - {row["video_id"] for row in table}):
            raise InputError(f"label version {version} has no video(s) {', '.join(sorted(missing))}")
        frames = [
            FrameRef(
                row["video_id"],
                row["frame_index"],
                row["timestamp_s"],
                row["status"],
                row["reason"],
                float("nan") if row["camera_height"] is None else row["camera_height"],
                -1 if row["model_id"] is None else row["model_id"],
            )
            for row in table
            if (wanted_videos is None or row["video_id"] in wanted_videos)
            and (wanted_statuses is None or row["status"] in wanted_statuses)
        ]
        return cls(store.uri, store.storage_options, version, frames, skip_damaged)

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_store": None, "_pid": None}

    def _opened(self) -> Store:
        if self._store is None or self._pid != os.getpid():
            from storage.store import open_store

            self._store = open_store(self.store_uri, self.storage_options)
            self._pid = os.getpid()
        return self._store

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, index: int) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        for attempt in range(len(self.frames)):
            ref = self.frames[(index + attempt) % len(self.frames)]
            try:
                return self._read(ref)
            except InputError as error:
                message = f"video {ref.video_id} frame {ref.frame_index}: {error}"
                if not self.skip_damaged:
                    raise InputError(
                        f"{message} (run `ghost store verify`; pass --skip-damaged to train around it)"
                    ) from None
                logger.warning("skipping damaged sample: %s", message)
        raise InputError(f"every sample of label version {self.version} is damaged")

    def _read(self, ref: FrameRef) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        import cv2

        store = self._opened()
        image = cv2.cvtColor(
            _decode(store.read_frame(ref.video_id, ref.frame_index), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
        )
        mask_png = store.read_mask(ref.video_id, self.version, ref.frame_index)
        if mask_png is None:
            mask = np.zeros(image.shape[:2], np.uint8)
        else:
            mask = np.where(_decode(mask_png, cv2.IMREAD_GRAYSCALE) > 0, 255, 0).astype(np.uint8)
        meta = {**ref.__dict__, "label_version": self.version}
        return image, mask, meta


def torch_dataset(
    store: Store,
    version: str | None = None,
    videos: Iterable[str] | None = None,
    statuses: Iterable[str] | None = ("ok",),
    skip_damaged: bool = False,
) -> LabelledFrames:
    """Map-style torch Dataset of (RGB uint8 HxWx3, mask uint8 HxW 0/255, meta) of `store`."""
    return LabelledFrames.from_store(store, store.resolve_version(version), videos, statuses, skip_damaged)
