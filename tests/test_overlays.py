import cv2
import numpy as np
import pytest

from ghost_tasks.errors import InputError
from ghost_tasks.overlays import OVERLAY_ALPHA, overlay_preview, overlay_red


def png(image: np.ndarray) -> bytes:
    ok, encoded = cv2.imencode(".png", image)
    assert ok
    return encoded.tobytes()


def test_preview_is_a_small_jpeg_with_the_mask_in_red():
    frame = np.full((360, 640, 3), 128, np.uint8)  # BGR grey
    mask = np.zeros((360, 640), np.uint8)
    mask[:, :320] = 255  # the path fills the left half
    jpeg = overlay_preview(png(frame), png(mask), 320)
    assert jpeg[:2] == b"\xff\xd8"  # JPEG magic
    preview = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert preview.shape == (180, 320, 3)  # scaled to the width, aspect kept
    blue, green, red = (preview[:, :150, c].astype(int) for c in range(3))
    want_red = round(128 * (1 - OVERLAY_ALPHA) + 255 * OVERLAY_ALPHA)
    want_other = round(128 * (1 - OVERLAY_ALPHA))
    assert (
        abs(red.mean() - want_red) < 4
        and abs(green.mean() - want_other) < 4
        and abs(blue.mean() - want_other) < 4
    )
    outside = preview[:, 170:].astype(int)
    assert np.abs(outside - 128).max() <= 4  # no mask, frame untouched (up to JPEG)
    assert len(jpeg) < len(png(frame)) + 20_000


def test_unreadable_inputs_are_one_input_error():
    with pytest.raises(InputError, match="frame"):
        overlay_preview(b"not a png", png(np.zeros((4, 4), np.uint8)), 2)
    with pytest.raises(InputError, match="mask"):
        overlay_preview(png(np.zeros((4, 4, 3), np.uint8)), b"", 2)


def test_red_blend_follows_the_probability():
    frame = np.full((2, 3, 3), 100, np.uint8)  # RGB
    prob = np.array([[0.0, 0.5, 1.0], [1.0, 0.5, 0.0]], np.float32)
    out = overlay_red(frame, prob)
    assert out.dtype == np.uint8 and out.shape == frame.shape
    assert (out[0, 0] == 100).all()
    alpha = OVERLAY_ALPHA
    assert tuple(out[0, 2]) == (
        round(100 * (1 - alpha) + 255 * alpha),
        round(100 * (1 - alpha)),
        round(100 * (1 - alpha)),
    )
    assert out[0, 1, 0] > 100 > out[0, 1, 1]
