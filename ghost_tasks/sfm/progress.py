"""Progress for COLMAP calls that report nothing until they return."""

from __future__ import annotations

import logging
import sqlite3
import threading
from collections.abc import Callable
from pathlib import Path

from ghost_tasks.progress import Progress, ProgressEvent, Stage

logger = logging.getLogger(__name__)

PROGRESS_INTERVAL_S = 10.0  # a long SfM stage reports at least this often (CLI bars, Prefect artifacts)


class Watcher:
    """Sends a ProgressEvent every PROGRESS_INTERVAL_S while a COLMAP call runs.

    `count()` is polled from this thread: rows of the feature database (read-only SQLite, so
    COLMAP's writer is never blocked) or the mapper's registrations. Errors while polling
    (a locked database) keep the last count; the watcher never fails the reconstruction."""

    def __init__(self, progress: Progress | None, stage: Stage, total: int, count: Callable[[], int]) -> None:
        self.progress, self.stage, self.total, self.count = progress, stage, total, count
        self.stopped = threading.Event()
        self.done = 0
        self.thread = threading.Thread(target=self._run, name=f"sfm-progress-{stage.value}", daemon=True)

    def _poll(self) -> None:
        try:
            self.done = min(max(int(self.count()), self.done), self.total)
        except (sqlite3.Error, OSError):
            pass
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


def count_rows(database: Path, table: str) -> Callable[[], int]:
    def count() -> int:
        with sqlite3.connect(f"file:{database}?mode=ro", uri=True, timeout=0.5) as connection:
            return int(connection.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0])

    return count
