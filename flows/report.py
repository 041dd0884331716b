"""What a labeling run shows in the Prefect UI: a table per run and a markdown report.

Overlays are embedded as small JPEG data URIs: the UI cannot open files on the worker's
disk or in a private bucket, and a few 320-pixel previews keep the artifact small.
"""

from __future__ import annotations

import base64
import statistics
from dataclasses import dataclass
from pathlib import PurePosixPath

from prefect import task
from prefect.artifacts import create_markdown_artifact, create_table_artifact
from prefect.cache_policies import NO_CACHE

from flows.tasks import RETRY_OPTIONS
from ghost_tasks.overlays import overlay_preview
from ghost_tasks.pipeline import VideoSummary, summary_dict

OVERLAY_WIDTH = 320  # pixels; ~15 KB per JPEG preview
OVERLAYS_PER_VIDEO = 2
OVERLAY_VIDEOS = 3  # at most this many videos get previews in one report


# A source's fate in a run, as the flows' result counts and the run report name it.
RUN_STATUSES = LABELED, ALREADY_LABELED, FAILED = ("labeled", "already labeled", "failed")


def run_counts(runs) -> dict[str, int]:
    """Sources per RUN_STATUSES entry, every status present (0 when none)."""
    return {status: sum(run.status == status for run in runs) for status in RUN_STATUSES}


@dataclass(frozen=True)
class VideoRun:
    """One source's fate in a run: labeled now, labeled before, or failed with a reason."""

    source_uri: str
    status: str  # one of RUN_STATUSES
    summary: VideoSummary | None = None
    reason: str | None = None

    def as_dict(self) -> dict:
        return {
            "source_uri": self.source_uri,
            "status": self.status,
            "reason": self.reason,
            "summary": summary_dict(self.summary) if self.summary else None,
        }


def _name(uri: str) -> str:
    return PurePosixPath(uri.rstrip("/")).name or uri


def table_row(run: VideoRun) -> dict:
    """One UI table row; camera height is in SfM model units (median over models)."""
    summary = run.summary
    heights = [h for h in (summary.camera_heights.values() if summary else ()) if h is not None]
    return {
        "video": _name(run.source_uri),
        "status": run.status,
        "video_id": summary.video_id if summary else "",
        "frames": summary.frames if summary else 0,
        "yield": f"{summary.yield_:.1%}" if summary else "",
        "null frames": summary.counts.get("null", 0) if summary else 0,
        "camera height": f"{statistics.median(heights):.3f}" if heights else "",
        "models": summary.models if summary else 0,
        "seconds": round(summary.seconds, 1) if summary else 0,
        "reason": run.reason or "",
    }


def _overlay_markdown(store, summary: VideoSummary) -> list[str]:
    rows = store.label_rows(summary.video_id, summary.label_version)
    ok_frames = [
        index
        for index, status in zip(rows["frame_index"].to_pylist(), rows["status"].to_pylist())
        if status == "ok"
    ]
    if not ok_frames:
        return []
    picks = sorted(
        {
            ok_frames[(2 * k + 1) * len(ok_frames) // (2 * OVERLAYS_PER_VIDEO)]
            for k in range(OVERLAYS_PER_VIDEO)
        }
    )
    lines = []
    for frame_index in picks:
        mask_png = store.read_mask(summary.video_id, summary.label_version, frame_index)
        if mask_png is not None:
            jpeg = overlay_preview(store.read_frame(summary.video_id, frame_index), mask_png, OVERLAY_WIDTH)
            data = base64.b64encode(jpeg).decode()
            lines.append(f"![{summary.video_id} frame {frame_index}](data:image/jpeg;base64,{data})")
    return (
        [f"### {_name(summary.source_uri)} (`{summary.video_id}`)", "", " ".join(lines), ""] if lines else []
    )


def markdown_report(store_uri: str, label_version: str, runs: list[VideoRun]) -> str:
    from storage import open_store

    store = open_store(store_uri)
    counts = run_counts(runs)
    lines = [
        "# ghost labeling run",
        "",
        f"Store `{store_uri}`, label version `{label_version}`: "
        + ", ".join(f"{count} {status}" for status, count in counts.items()),
        "",
    ]
    failed = [run for run in runs if run.status == FAILED]
    if failed:
        lines += ["## Failed", ""] + [f"- `{_name(run.source_uri)}`: {run.reason}" for run in failed] + [""]
    shown = [run.summary for run in runs if run.summary is not None][:OVERLAY_VIDEOS]
    if shown:
        lines += ["## Mask overlays (path in red)", ""]
        for summary in shown:
            lines += _overlay_markdown(store, summary)
    lines += [
        "## Next",
        "",
        f"- `ghost store info --store {store_uri}`",
        f"- `ghost export --store {store_uri} --out ./export --label-version {label_version}`",
    ]
    return "\n".join(lines)


@task(name="publish-report", cache_policy=NO_CACHE, **RETRY_OPTIONS)
def publish_report(store_uri: str, label_version: str, runs: list[VideoRun]) -> None:
    """The run's table and markdown report, under stable keys so the UI keeps their history."""
    create_table_artifact(
        [table_row(run) for run in runs],
        key="ghost-label-videos",
        description=f"videos of this run, label version {label_version}",
    )
    create_markdown_artifact(
        markdown_report(store_uri, label_version, runs),
        key="ghost-label-report",
        description="summary, failures and mask overlays",
    )
