"""Progress for COLMAP calls that report nothing until they return."""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from ghost_tasks.progress import Progress, ProgressEvent, Stage

logger = logging.getLogger(__name__)

PROGRESS_INTERVAL_S = 10.0  # a long SfM stage reports at least this often (CLI bars, Prefect artifacts)


class Watcher:
    """Sends a ProgressEvent every PROGRESS_INTERVAL_S while a COLMAP call runs.

    `count()` is polled from this thread: frames or pairs of the COLMAP calls returned so far, or
    the mapper's registrations; never COLMAP's database, which only COLMAP's own SQLite may open
    while COLMAP writes it (`colmap.EXTRACT_BATCH_FRAMES`)."""

    def __init__(self, progress: Progress | None, stage: Stage, total: int, count: Callable[[], int]) -> None:
        self.progress, self.stage, self.total, self.count = progress, stage, total, count
        self.stopped = threading.Event()
        self.done = 0
        self.thread = threading.Thread(target=self._run, name=f"sfm-progress-{stage.value}", daemon=True)

    def _poll(self) -> None:
        self.done = min(max(int(self.count()), self.done), self.total)
        if self.progress is not None:
            self.progress(ProgressEvent(self.stage, self.done, self.total))
        logger.debug("sfm %s: %d/%d", self.stage.value, self.done, self.total)

    def _run(self) -> None:
        while not self.stopped.wait(PROGRESS_INTERVAL_S):
            self._poll()

    def __enter__(self) -> Watcher:
        if self.progress is not None:
            self.progress(ProgressEvent(self.stage, 0, self.total))
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stopped.set()
        self.thread.join()
        if exc[0] is None:
            self.done = self.total if self.stage is not Stage.MAP else self.done
            self._poll()
