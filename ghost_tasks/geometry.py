"""Pure geometry for trajectory ribbons: poses, ground tracks, clipping and rasterisation.

Conventions (COLMAP's): a pose maps world to camera, p_c = R p_w + t; camera x right, y down,
z forward. Labels and every ground truth (synthetic, KITTI, OpenLaneV2) are drawn by the same
`rasterize_ribbon`, so a benchmark compares poses and heights, not two drawing codes.
"""

from __future__ import annotations

import cv2
import numpy as np

from ghost_tasks.camera import FISHEYE_MODELS, Camera, max_valid_radius, normalized_to_pixels

# Sub-pixel precision for cv2.fillPoly (coordinates are multiplied by 2**SHIFT_BITS).
SHIFT_BITS = 4
# Vertices per lateral ribbon edge on distorting lenses, so curved edges stay curved.
LATERAL_SUBDIVISIONS = 8
# Sides of the polygon that approximates the disk of valid normalised radii.
DISK_SIDES = 48


def camera_centers(rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """World positions of camera centres, c = -R^T t, for (N,3,3) and (N,3) arrays."""
    return -np.einsum("nji,nj->ni", rotations, translations)


def down_axes(rotations: np.ndarray) -> np.ndarray:
    """Each camera's +y (down) axis in world coordinates: the second row of R."""
    return rotations[:, 1, :]


def ground_track(centers: np.ndarray, down: np.ndarray, camera_height: float) -> np.ndarray:
    """Camera centres dropped by the camera height along the down axis (one or per point)."""
    return centers + camera_height * np.broadcast_to(down, centers.shape)


def resample_polyline(points: np.ndarray, max_step: float) -> np.ndarray:
    """Insert points so no segment is longer than max_step; drops repeated points."""
    if len(points) < 2:
        return points
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    keep = np.concatenate([[True], steps > max_step * 1e-3])
    points = points[keep]
    if len(points) < 2:
        return points
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    arclength = np.concatenate([[0.0], np.cumsum(steps)])
    count = max(int(np.ceil(arclength[-1] / max_step)) + 1, 2)
    samples = np.linspace(0.0, arclength[-1], count)
    samples = np.union1d(samples, arclength)
    return np.stack([np.interp(samples, arclength, points[:, k]) for k in range(3)], axis=1)


def ribbon_pieces(
    track: np.ndarray, down: np.ndarray, half_width: float, lateral_subdivisions: int = 1
) -> list[np.ndarray]:
    """Convex 3D pieces whose union is the ribbon: a rectangle per segment, wedges at joints.

    Per-segment rectangles stay convex through sharp turns, where a single strip polygon
    would self-intersect; the wedges close the gaps between consecutive rectangles.
    """
    if len(track) < 2:
        return []
    down = np.broadcast_to(down, track.shape)
    segments = np.diff(track, axis=0)
    lateral = np.cross(down[:-1], segments)
    norms = np.linalg.norm(lateral, axis=1)
    good = norms > 1e-12
    if not np.any(good):
        return []
    lateral = lateral[good] / norms[good, None] * half_width
    starts, ends = track[:-1][good], track[1:][good]
    fractions = np.linspace(0.0, 1.0, lateral_subdivisions + 1)[:, None]
    pieces: list[np.ndarray] = []
    for index in range(len(starts)):
        left_start, right_start = starts[index] - lateral[index], starts[index] + lateral[index]
        left_end, right_end = ends[index] - lateral[index], ends[index] + lateral[index]
        start_edge = left_start + fractions * (right_start - left_start)
        end_edge = right_end + fractions * (left_end - right_end)
        pieces.append(np.concatenate([start_edge, end_edge]))
        if index > 0:
            joint = starts[index]
            for side in (-1.0, 1.0):
                pieces.append(
                    np.stack([joint, joint + side * lateral[index - 1], joint + side * lateral[index]])
                )
    return pieces


def clip_polygon_halfplane(polygon: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Sutherland-Hodgman: keep the part of a convex polygon where normal . p >= offset."""
    if len(polygon) == 0:
        return polygon
    distances = polygon @ normal - offset
    kept: list[np.ndarray] = []
    count = len(polygon)
    for index in range(count):
        current, following = polygon[index], polygon[(index + 1) % count]
        d_current, d_following = distances[index], distances[(index + 1) % count]
        if d_current >= 0:
            kept.append(current)
        if (d_current >= 0) != (d_following >= 0):
            fraction = d_current / (d_current - d_following)
            kept.append(current + fraction * (following - current))
    return np.array(kept) if kept else np.zeros((0, polygon.shape[1]))


def _disk_halfplanes(radius: float) -> list[tuple[np.ndarray, float]]:
    """Inward half-planes of a regular polygon inscribed in the disk of valid radii."""
    angles = np.linspace(0.0, 2.0 * np.pi, DISK_SIDES, endpoint=False)
    apothem = radius * np.cos(np.pi / DISK_SIDES)
    return [(-np.array([np.cos(a), np.sin(a)]), -apothem) for a in angles]


def _fill(mask: np.ndarray, pixel_polygons: list[np.ndarray]) -> None:
    if not pixel_polygons:
        return
    scale = float(1 << SHIFT_BITS)
    limit = 8.0 * max(mask.shape)  # far outside: clamp only to keep int32 arithmetic sane
    # COLMAP puts pixel centres at +0.5, OpenCV's fill at integers: shift by half a pixel.
    polygons = [
        np.round(np.clip(poly - 0.5, -limit, limit) * scale).astype(np.int32).reshape(-1, 1, 2)
        for poly in pixel_polygons
        if len(poly) >= 3
    ]
    for polygon in polygons:
        cv2.fillPoly(mask, [polygon], 255, lineType=cv2.LINE_8, shift=SHIFT_BITS)


def rasterize_pieces(
    pieces_world: list[np.ndarray],
    rotation: np.ndarray,
    translation: np.ndarray,
    camera: Camera,
    near: float,
) -> np.ndarray:
    """Binary mask (0/255) of convex world polygons seen by one camera, clipped, not dropped.

    Pieces crossing behind the camera are clipped at a near plane; pieces reaching past the
    lens's monotonic radius are clipped there, so nothing folds back into the image.
    """
    mask = np.zeros((camera.height, camera.width), dtype=np.uint8)
    if not pieces_world:
        return mask
    radius = max_valid_radius(camera)
    sizes = [len(piece) for piece in pieces_world]
    vertices_camera = np.concatenate(pieces_world) @ rotation.T + translation
    depth = vertices_camera[:, 2]
    safe_depth = np.where(depth > near, depth, 1.0)
    normalized = vertices_camera[:, :2] / safe_depth[:, None]
    valid = (depth > near) & (np.linalg.norm(normalized, axis=1) < radius)
    pixels = normalized_to_pixels(camera, normalized)

    fast: list[np.ndarray] = []
    slow: list[np.ndarray] = []
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    for index in range(len(pieces_world)):
        begin, end = offsets[index], offsets[index + 1]
        if np.all(valid[begin:end]):
            fast.append(pixels[begin:end])
        elif np.any(depth[begin:end] > near):
            slow.append(vertices_camera[begin:end])
    _fill(mask, fast)

    halfplanes = _disk_halfplanes(radius)
    for piece_camera in slow:
        clipped = clip_polygon_halfplane(piece_camera, np.array([0.0, 0.0, 1.0]), near)
        if len(clipped) < 3:
            continue
        planar = clipped[:, :2] / clipped[:, 2:3]
        for normal, offset in halfplanes:
            planar = clip_polygon_halfplane(planar, normal, offset)
            if len(planar) < 3:
                break
        if len(planar) < 3:
            continue
        if camera.model not in ("PINHOLE", "SIMPLE_PINHOLE"):
            planar = _densify_closed(planar, max_step=0.02)
        _fill(mask, [normalized_to_pixels(camera, planar)])
    return mask


def _densify_closed(polygon: np.ndarray, max_step: float) -> np.ndarray:
    """Subdivide the edges of a closed 2D polygon so distortion can bend them."""
    following = np.roll(polygon, -1, axis=0)
    out: list[np.ndarray] = []
    for start, end in zip(polygon, following):
        count = max(int(np.ceil(np.linalg.norm(end - start) / max_step)), 1)
        fractions = np.arange(count)[:, None] / count
        out.append(start + fractions * (end - start))
    return np.concatenate(out)


def rasterize_ribbon(
    rotation: np.ndarray,
    translation: np.ndarray,
    track: np.ndarray,
    down: np.ndarray,
    half_width: float,
    camera: Camera,
    near: float,
    max_step: float,
) -> np.ndarray:
    """Mask of a ground ribbon (centre line `track`, world) seen from one camera pose.

    `down` is one world direction or one per track point; the ribbon's lateral direction is
    perpendicular to both the track and `down`.
    """
    down = np.broadcast_to(np.asarray(down, dtype=float), track.shape)
    if len(track) >= 2:
        resampled = resample_polyline(track, max_step)
        if down.ndim == 2 and not np.allclose(down, down[0]):
            # Carry per-point down axes along the resampled arclength.
            steps = np.linalg.norm(np.diff(track, axis=0), axis=1)
            arclength = np.concatenate([[0.0], np.cumsum(steps)])
            new_steps = np.linalg.norm(np.diff(resampled, axis=0), axis=1)
            new_arclength = np.concatenate([[0.0], np.cumsum(new_steps)])
            down = np.stack([np.interp(new_arclength, arclength, down[:, k]) for k in range(3)], axis=1)
            down = down / np.linalg.norm(down, axis=1, keepdims=True)
        else:
            down = np.broadcast_to(down[0], resampled.shape)
        track = resampled
    distorting = camera.model not in ("PINHOLE", "SIMPLE_PINHOLE")
    subdivisions = LATERAL_SUBDIVISIONS if distorting or camera.model in FISHEYE_MODELS else 1
    pieces = ribbon_pieces(track, down, half_width, subdivisions)
    return rasterize_pieces(pieces, rotation, translation, camera, near)


def mask_iou(first: np.ndarray, second: np.ndarray) -> float:
    """IoU of two binary masks; two empty masks agree perfectly."""
    a, b = first > 0, second > 0
    union = np.logical_or(a, b).sum()
    if union == 0:
        return 1.0
    return float(np.logical_and(a, b).sum() / union)


def umeyama_similarity(source: np.ndarray, target: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Scale s, rotation R, translation t minimising |target - (s R source + t)| (Umeyama 1991)."""
    mean_source, mean_target = source.mean(axis=0), target.mean(axis=0)
    centered_source, centered_target = source - mean_source, target - mean_target
    covariance = centered_target.T @ centered_source / len(source)
    u, singular, vt = np.linalg.svd(covariance)
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0
    rotation = u @ sign @ vt
    variance = (centered_source**2).sum() / len(source)
    scale = float(np.trace(np.diag(singular) @ sign) / variance) if variance > 0 else 1.0
    translation = mean_target - scale * rotation @ mean_source
    return scale, rotation, translation
