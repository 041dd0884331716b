"""Camera models in COLMAP's parameter conventions, as pure numpy.

Masks must be projected through the *estimated* camera, distortion included, so the
projection lives here instead of calling pycolmap (which would tie geometry to a C++ object
that neither pickles nor hashes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ghost_tasks.errors import GhostError

# Parameter names per model, in COLMAP order.
MODEL_PARAMS: dict[str, tuple[str, ...]] = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    "SIMPLE_RADIAL_FISHEYE": ("f", "cx", "cy", "k"),
    "RADIAL_FISHEYE": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV_FISHEYE": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"),
}
FISHEYE_MODELS = frozenset({"SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "OPENCV_FISHEYE"})

# Beyond this normalised radius (about 88 degrees off-axis) projections are not trusted.
MAX_NORMALIZED_RADIUS = 30.0


@dataclass(frozen=True)
class Camera:
    """An intrinsic camera: COLMAP model name, image size in pixels, COLMAP-ordered params."""

    model: str
    width: int
    height: int
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.model not in MODEL_PARAMS:
            raise GhostError(f"unknown camera model {self.model!r}; choose one of {', '.join(MODEL_PARAMS)}")
        if len(self.params) != len(MODEL_PARAMS[self.model]):
            raise GhostError(
                f"camera model {self.model} takes {len(MODEL_PARAMS[self.model])} parameters "
                f"({','.join(MODEL_PARAMS[self.model])}), got {len(self.params)}"
            )

    @property
    def named_params(self) -> dict[str, float]:
        return dict(zip(MODEL_PARAMS[self.model], self.params))

    @property
    def focal_xy(self) -> tuple[float, float]:
        named = self.named_params
        if "f" in named:
            return named["f"], named["f"]
        return named["fx"], named["fy"]

    @property
    def principal_point(self) -> tuple[float, float]:
        named = self.named_params
        return named["cx"], named["cy"]

    def scaled(self, width: int, height: int) -> Camera:
        """The same lens for a resized image (focal lengths and principal point scale)."""
        sx, sy = width / self.width, height / self.height
        named = dict(self.named_params)
        for key in ("fx", "cx"):
            if key in named:
                named[key] *= sx
        for key in ("fy", "cy"):
            if key in named:
                named[key] *= sy
        if "f" in named:
            named["f"] *= (sx + sy) / 2
        return Camera(self.model, width, height, tuple(named[k] for k in MODEL_PARAMS[self.model]))


def distort_normalized(camera: Camera, normalized: np.ndarray) -> np.ndarray:
    """Map ideal normalised coordinates (x/z, y/z), shape (N, 2), to distorted ones."""
    named = camera.named_params
    u, v = normalized[:, 0], normalized[:, 1]
    model = camera.model
    if model in ("SIMPLE_PINHOLE", "PINHOLE"):
        return normalized.copy()
    r2 = u * u + v * v
    if model in ("SIMPLE_RADIAL", "RADIAL", "OPENCV"):
        k1 = named.get("k", named.get("k1", 0.0))
        k2 = named.get("k2", 0.0)
        radial = 1.0 + k1 * r2 + k2 * r2 * r2
        du = u * radial
        dv = v * radial
        if model == "OPENCV":
            p1, p2 = named["p1"], named["p2"]
            uv = u * v
            du = du + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u * u)
            dv = dv + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v * v)
        return np.stack([du, dv], axis=1)
    # Fisheye models: equidistant angle theta = atan(r), polynomial in theta.
    radius = np.sqrt(r2)
    theta = np.arctan(radius)
    t2 = theta * theta
    if model == "OPENCV_FISHEYE":
        poly = 1.0 + t2 * (named["k1"] + t2 * (named["k2"] + t2 * (named["k3"] + t2 * named["k4"])))
    else:
        k1 = named.get("k", named.get("k1", 0.0))
        k2 = named.get("k2", 0.0)
        poly = 1.0 + k1 * t2 + k2 * t2 * t2
    theta_d = theta * poly
    scale = np.where(radius > 1e-12, theta_d / np.maximum(radius, 1e-12), 1.0)
    return normalized * scale[:, None]


def normalized_to_pixels(camera: Camera, normalized: np.ndarray) -> np.ndarray:
    """Project ideal normalised coordinates through distortion and K to pixels."""
    distorted = distort_normalized(camera, normalized)
    fx, fy = camera.focal_xy
    cx, cy = camera.principal_point
    return np.stack([fx * distorted[:, 0] + cx, fy * distorted[:, 1] + cy], axis=1)


def project_points(camera: Camera, points_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of camera-frame points (N, 3) and a mask of those in front within the valid radius."""
    depth = points_camera[:, 2]
    in_front = depth > 1e-9
    safe_depth = np.where(in_front, depth, 1.0)
    normalized = points_camera[:, :2] / safe_depth[:, None]
    valid = in_front & (np.linalg.norm(normalized, axis=1) <= max_valid_radius(camera))
    return normalized_to_pixels(camera, normalized), valid


def max_valid_radius(camera: Camera) -> float:
    """Largest normalised radius where the distortion is still monotonic.

    A barrel polynomial folds back beyond its turning point, so points far outside the field
    of view would land inside the image; clipping at the turning point prevents that.
    """
    radii = np.linspace(0.0, MAX_NORMALIZED_RADIUS, 6001)
    probe = np.stack([radii, np.zeros_like(radii)], axis=1)
    distorted_radius = distort_normalized(camera, probe)[:, 0]
    decreasing = np.nonzero(np.diff(distorted_radius) <= 0)[0]
    if decreasing.size == 0:
        return MAX_NORMALIZED_RADIUS
    return float(radii[max(int(decreasing[0]), 1)])
