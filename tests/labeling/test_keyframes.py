import cv2
import numpy as np

from ghost_tasks.config import KeyframeConfig
from ghost_tasks.keyframes import select_keyframes


def test_a_stop_folds_into_one_keyframe(tmp_path):
    rng = np.random.default_rng(0)
    texture = cv2.GaussianBlur(rng.integers(0, 255, (400, 1400), dtype=np.uint8), (5, 5), 0)
    offsets = [0, 8, 16, 24, 24, 24, 24, 24, 32, 40]  # moving, a 5-frame stop, moving again
    paths = []
    for index, offset in enumerate(offsets):
        path = tmp_path / f"{index:06d}.png"
        cv2.imwrite(str(path), texture[:, offset : offset + 640].copy())
        paths.append(path)
    keyframe_of = select_keyframes(paths, list(range(10, 20)), KeyframeConfig())
    assert keyframe_of.tolist() == [10, 11, 12, 13, 13, 13, 13, 13, 18, 19]
