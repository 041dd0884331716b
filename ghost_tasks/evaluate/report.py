"""Files the evaluation leaves behind: GT PNGs and index, metrics JSON, markdown, overlays."""

from __future__ import annotations

import csv
import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ghost_tasks.errors import InputError
from ghost_tasks.overlays import blend

log = logging.getLogger(__name__)

OVERLAY_ALPHA = 0.55  # share of the colour layer where a mask is on; the image shows through


@dataclass(frozen=True)
class Example:
    """A scored frame kept for the report: masks at the evaluated size, the photo if found."""

    timestamp: str
    segment: str
    score: float
    lane_count: int
    ground_truth: np.ndarray  # uint8 0/255
    probabilities: np.ndarray  # uint8 0..255
    image: np.ndarray | None  # RGB uint8, any size


def write_png(path: Path, pixels: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), pixels):
        raise InputError(f"{path}: could not write PNG")


def read_probability_png(path: Path) -> np.ndarray:
    """An 8-bit probability PNG as stored (uint8, HxW or HxWxC)."""
    pixels = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if pixels is None:
        raise InputError(f"{path}: prediction PNG unreadable")
    return pixels


def write_json(path: Path, payload: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2, sort_keys=True) + "\n")


def write_csv(path: Path, rows: Sequence[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        if not rows:
            return
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def overlay(example: Example) -> np.ndarray:
    """BGR image: prediction in red (by probability), ground truth in green, as in the paper's figures."""
    height, width = example.ground_truth.shape
    if example.image is not None:
        base = cv2.resize(example.image, (width, height), interpolation=cv2.INTER_AREA).astype(np.float32)
    else:
        base = np.full((height, width, 3), 40.0, dtype=np.float32)
    red = example.probabilities.astype(np.float32) / 255.0
    green = (example.ground_truth > 0).astype(np.float32)
    layer = np.stack([red, green, np.zeros_like(red)], axis=-1) * 255.0
    blended = blend(base, layer, np.maximum(red, green), alpha=OVERLAY_ALPHA)
    return cv2.cvtColor(blended, cv2.COLOR_RGB2BGR)


def write_overlays(report_dir: Path, best: Sequence[Example], worst: Sequence[Example]) -> list[Path]:
    paths = []
    for label, examples in (("best", best), ("worst", worst)):
        for rank, example in enumerate(examples, start=1):
            path = report_dir / overlay_name(label, rank, example)
            write_png(path, overlay(example))
            paths.append(path)
    return paths


def _score_text(value: float | None) -> str:
    return "n/a (no frames)" if value is None else f"{value:.4f}"


def overlay_name(label: str, rank: int, example: Example) -> str:
    return f"{label}_{rank}_{example.timestamp}.png"


def write_markdown(path: Path, summary: dict, best: Sequence[Example], worst: Sequence[Example]) -> None:
    """A Table I style summary plus the best and worst frames with their overlays."""
    lines = [
        "# OpenLaneV2 evaluation",
        "",
        f"Source: {summary['source']}  ",
        f"Split: {summary['split']}",
        "",
        "| Overall Soft IoU | Multi-Lane Soft IoU (>= {} lanes) |".format(summary["multilane_min_lanes"]),
        "|---|---|",
        f"| {_score_text(summary['soft_iou'])} | {_score_text(summary['soft_iou_multilane'])} |",
        "",
        "| frames | multi-lane frames | skipped | missing predictions | empty ground truth |",
        "|---|---|---|---|---|",
        "| {frames} | {frames_multilane} | {skipped} | {missing_predictions} | "
        "{frames_empty_ground_truth} |".format(**summary),
        "",
        "Skipped frames by reason: "
        + (", ".join(f"{k}: {v}" for k, v in summary["skipped_by_reason"].items()) or "none"),
        "",
        "Overlays: prediction red (by probability), ground truth green, overlap yellow.",
    ]
    for label, examples in (("Best", best), ("Worst", worst)):
        lines += ["", f"## {label} frames", ""]
        for rank, example in enumerate(examples, start=1):
            image = overlay_name(label.lower(), rank, example)
            lines += [
                f"{rank}. segment {example.segment}, frame {example.timestamp}: Soft IoU "
                f"{example.score:.4f}, {example.lane_count} reachable lanes",
                "",
                f"   ![{label.lower()} {rank}]({image})",
                "",
            ]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
