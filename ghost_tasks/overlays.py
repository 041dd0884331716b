"""Masks painted over frames, for people to look at: `ghost predict --overlay` and run reports.

`overlay_preview` makes the small JPEGs a labeling run's report embeds as data URIs (the
Prefect UI cannot open files on the worker's disk or in a private bucket); `overlay_red` is
the blend it shares with `ghost predict --overlay`. `blend` is the one blending rule, also
used by the evaluation report's overlays (with their own alpha).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ghost_tasks.errors import InputError

if TYPE_CHECKING:
    import numpy as np

OVERLAY_ALPHA = 0.5  # red blended in proportion to p, at most half over the frame
JPEG_QUALITY = 80  # a 320-pixel preview stays near 15 KB


def overlay_preview(frame_image: bytes, mask_png: bytes, width: int) -> bytes:
    """JPEG bytes of the frame scaled to `width` pixels wide, the mask's nonzero pixels in red.

    Small on purpose: a report embeds a few of these as data URIs, so the UI shows them
    without reaching the store.
    """
    import cv2
    import numpy as np

    frame = _decode(frame_image, cv2.IMREAD_COLOR, "frame")
    mask = _decode(mask_png, cv2.IMREAD_GRAYSCALE, "mask")
    height = round(frame.shape[0] * width / frame.shape[1])
    frame = cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA)
    mask = cv2.resize(mask, (width, height), interpolation=cv2.INTER_NEAREST)
    blended = overlay_red(frame[..., ::-1], (mask > 0).astype(np.float32))[..., ::-1]
    ok, encoded = cv2.imencode(
        ".jpg", np.ascontiguousarray(blended), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY]
    )
    if not ok:
        raise InputError("overlay preview: JPEG encoding failed")
    return encoded.tobytes()


def overlay_red(frame: np.ndarray, prob: np.ndarray, alpha: float = OVERLAY_ALPHA) -> np.ndarray:
    """RGB frame with pure red blended in where the path is likely (weight alpha x p)."""
    import numpy as np

    return blend(frame, np.array((255, 0, 0), dtype=np.float32), prob, alpha)


def blend(image: np.ndarray, layer: np.ndarray, coverage: np.ndarray, alpha: float) -> np.ndarray:
    """uint8 `image` x (1 - w) + `layer` x w per pixel, w = alpha x coverage (HxW, 0..1).

    `layer` is a colour (3,) or an image like `image`; alpha caps how much of the image a
    fully covered pixel hides, so the photo always shows through.
    """
    import numpy as np

    weight = (alpha * np.asarray(coverage, dtype=np.float32))[..., None]
    return np.clip(np.round(image * (1 - weight) + layer * weight), 0, 255).astype(np.uint8)


def _decode(data: bytes, flags: int, what: str) -> np.ndarray:
    import cv2
    import numpy as np

    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags) if data else None
    if image is None:
        raise InputError(f"overlay preview: the {what} is not a readable image")
    return image
