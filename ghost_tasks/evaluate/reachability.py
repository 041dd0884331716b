"""Where the ego can drive in the next 5 s: travel budget, lane graph, budgeted traversal.

Pure numpy on ego-frame polylines (x forward, y left, z up); the paper's "Evaluation Setup":
estimate the average speed over the next five seconds from future pose translations, turn it
into a distance budget, start on the centerline closest to the ego, follow successors of the
directed lane graph while budget remains and clip each lane to the part reached.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

# Two keyframe times closer than this are the same instant (nuScenes stamps are microseconds).
TIME_TOLERANCE_S = 1e-3
# Clipped pieces shorter than this are not a lane the ego can reach (numerical leftovers).
MIN_REACHED_LENGTH_M = 1e-6


def future_travel(times: np.ndarray, positions: np.ndarray, index: int, horizon: float) -> float | None:
    """Path length driven from `times[index]` to `times[index] + horizon`; None without that future.

    Keyframes are 2 Hz, so the horizon ends between two keyframes: the last position is
    linearly interpolated there. The path sums segment lengths, so a curve counts fully.
    """
    start = times[index]
    end = start + horizon
    if times[-1] < end - TIME_TOLERANCE_S:
        return None
    after = int(np.searchsorted(times, end, side="left"))
    after = min(after, len(times) - 1)
    before = after - 1
    fraction = 0.0
    if after > index and times[after] > times[before]:
        fraction = float(np.clip((end - times[before]) / (times[after] - times[before]), 0.0, 1.0))
    last = positions[before] + fraction * (positions[after] - positions[before])
    path = np.concatenate([positions[index : before + 1], last[None]])
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())


def arclength(points: np.ndarray) -> np.ndarray:
    """Cumulative length along a polyline, starting at 0."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])


def project_onto_polyline(points: np.ndarray, query_xy: np.ndarray) -> tuple[float, float, np.ndarray]:
    """Ground-plane (xy) distance from a point to a polyline, the arclength there, and the tangent."""
    starts, ends = points[:-1, :2], points[1:, :2]
    segments = ends - starts
    lengths_sq = np.einsum("ij,ij->i", segments, segments)
    fractions = np.einsum("ij,ij->i", query_xy - starts, segments) / np.maximum(lengths_sq, 1e-18)
    fractions = np.clip(fractions, 0.0, 1.0)
    closest = starts + fractions[:, None] * segments
    distances = np.linalg.norm(closest - query_xy, axis=1)
    best = int(np.argmin(distances))
    cumulative = arclength(points)
    along = cumulative[best] + fractions[best] * (cumulative[best + 1] - cumulative[best])
    tangent = segments[best] / max(math.sqrt(lengths_sq[best]), 1e-12)
    return float(distances[best]), float(along), tangent


def clip_polyline(points: np.ndarray, start: float, end: float) -> np.ndarray:
    """The sub-polyline between two arclengths, with the cut points interpolated."""
    cumulative = arclength(points)
    start, end = max(start, 0.0), min(end, float(cumulative[-1]))
    if end <= start:
        return points[:0]
    inside = (cumulative > start) & (cumulative < end)
    samples = np.concatenate([[start], cumulative[inside], [end]])
    return np.stack([np.interp(samples, cumulative, points[:, k]) for k in range(3)], axis=1)


@dataclass(frozen=True)
class ReachedLane:
    """The reachable part of one centerline: where on it, and the driven distance to its start."""

    index: int
    distance_to_start: float  # along centerlines from the ego's projection to `start`
    start: float  # arclength on the lane where the reachable part begins
    end: float
    points: np.ndarray  # the clipped polyline (ego frame)

    @property
    def length(self) -> float:
        return self.end - self.start


def ego_lane_index(lanes: list[np.ndarray], max_heading_deviation_deg: float | None = None) -> int | None:
    """The centerline closest to the ego origin (paper), optionally only among forward ones.

    With `max_heading_deviation_deg` set, lanes whose direction at the projection differs
    from the ego's +x heading by more than that are ignored (not the paper's rule).
    """
    origin = np.zeros(2)
    best_index, best_distance = None, math.inf
    for index, points in enumerate(lanes):
        distance, _, tangent = project_onto_polyline(points, origin)
        if max_heading_deviation_deg is not None:
            heading_deviation = math.degrees(math.atan2(abs(tangent[1]), tangent[0]))
            if heading_deviation > max_heading_deviation_deg:
                continue
        if distance < best_distance:
            best_index, best_distance = index, distance
    return best_index


def reachable_lanes(
    lanes: list[np.ndarray], successors: np.ndarray, ego_index: int, budget: float
) -> list[ReachedLane]:
    """Lanes reachable within `budget` metres from the ego's projection, each clipped.

    Dijkstra over lane starts: a lane reached by several routes keeps the shortest one, so its
    clipped part is the longest any route allows. Edges follow `successors[i, j]` (i -> j)
    only, which is what keeps oncoming lanes out. The ego lane starts at the projection.
    """
    lengths = [float(arclength(points)[-1]) for points in lanes]
    _, ego_start, _ = project_onto_polyline(lanes[ego_index], np.zeros(2))
    best: dict[int, tuple[float, float]] = {}  # lane -> (distance to start, start arclength)
    queue: list[tuple[float, int, float]] = [(0.0, ego_index, ego_start)]
    while queue:
        distance, index, start = heapq.heappop(queue)
        if index in best or distance >= budget:
            continue
        best[index] = (distance, start)
        distance_at_end = distance + lengths[index] - start
        if distance_at_end >= budget:
            continue
        for following in np.flatnonzero(successors[index]):
            following = int(following)
            if following not in best and following != index:
                heapq.heappush(queue, (distance_at_end, following, 0.0))
    reached = []
    for index, (distance, start) in sorted(best.items()):
        end = min(lengths[index], start + budget - distance)
        if end - start < MIN_REACHED_LENGTH_M:
            continue
        reached.append(ReachedLane(index, distance, start, end, clip_polyline(lanes[index], start, end)))
    return reached
