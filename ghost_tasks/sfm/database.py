"""The COLMAP feature database: opened and closed in one place."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ghost_tasks.config import SfmConfig


@contextmanager
def open_database(database: Path) -> Iterator:
    """A `pycolmap.Database`, closed however the block ends (COLMAP holds a SQLite lock)."""
    import pycolmap

    db = pycolmap.Database.open(database)
    try:
        yield db
    finally:
        db.close()


def num_images(database: Path) -> int:

    with open_database(database) as db:
        return db.num_images()


def all_names(database: Path) -> list[str]:

    with open_database(database) as db:
        return sorted(image.name for image in db.read_all_images())


def set_camera(database: Path, model_name: str, params, prior_focal: bool, config: SfmConfig) -> None:
    """Give the single camera its model, parameters and focal prior."""
    import pycolmap

    with open_database(database) as db:
        (camera,) = db.read_all_cameras()
        if params is None:
            focal = config.focal_length_factor * max(camera.width, camera.height)
            params = default_params(model_name, focal, camera.width, camera.height)
        new_camera = pycolmap.Camera(
            model=model_name, width=camera.width, height=camera.height, params=list(params)
        )
        new_camera.camera_id = camera.camera_id
        new_camera.has_prior_focal_length = prior_focal
        db.update_camera(new_camera)


def default_params(model_name: str, focal: float, width: int, height: int) -> tuple[float, ...]:
    from ghost_tasks.camera import MODEL_PARAMS

    values = {"f": focal, "fx": focal, "fy": focal, "cx": width / 2, "cy": height / 2}
    return tuple(values.get(name, 0.0) for name in MODEL_PARAMS[model_name])


def camera_size(database: Path) -> tuple[int, int]:

    with open_database(database) as db:
        (camera,) = db.read_all_cameras()
        return camera.width, camera.height
