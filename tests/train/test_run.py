"""A tiny CPU training run on the fixture store: loss falls, files land, resume and predict work."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from ghost_cli import main as ghost
from ghost_tasks.errors import InputError
from ghost_tasks.overlays import overlay_red
from ghost_tasks.train import ModelConfig, TrainConfig, predict_probabilities, train
from tests.train.conftest import synthetic_frame


def tiny_config(store: str, run_dir: Path, **changes) -> TrainConfig:
    config = TrainConfig(
        store=store,
        run_dir=str(run_dir),
        model=ModelConfig(pretrained=False),
        size=(256, 128),
        batch_size=2,
        epochs=3,
        max_steps=3,
        lr=1e-3,
        device="cpu",
        workers=0,
    )
    return dataclasses.replace(config, **changes)


def read_metrics(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def trained(store_uri, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("run")
    return tiny_config(store_uri, run_dir), train(tiny_config(store_uri, run_dir))


def test_loss_falls_and_files_are_written(trained):
    config, result = trained
    run_dir = Path(result.run_dir)
    metrics = read_metrics(run_dir)
    assert [m["epoch"] for m in metrics] == [1, 2, 3]
    for record in metrics:
        assert {"train_loss", "val_loss", "val_soft_iou", "images_per_s"} <= set(record)
        assert record["images_per_s"] > 0 and 0 <= record["val_soft_iou"] <= 1
        assert record["train_images"] == 6 and not record["val_is_train"]
    assert metrics[-1]["train_loss"] < metrics[0]["train_loss"]
    assert result.metrics == metrics[-1] and result.epochs_done == 3
    for path in (result.best_checkpoint, result.last_checkpoint):
        state = torch.load(path, weights_only=True)
        assert {"model", "optimizer", "epoch", "config", "best_val_loss"} <= set(state)
        assert TrainConfig.from_dict(state["config"]) == config
    assert torch.load(result.last_checkpoint, weights_only=True)["epoch"] == 3


def test_resume_continues_the_epoch_count(trained, tmp_path):
    config, result = trained
    run_dir = tmp_path / "resumed"
    run_dir.mkdir()
    for name in ("last.pt", "best.pt"):  # training replaces checkpoints, never rewrites them: links are safe
        os.link(Path(result.run_dir) / name, run_dir / name)
    (run_dir / "metrics.jsonl").write_bytes((Path(result.run_dir) / "metrics.jsonl").read_bytes())
    before = torch.load(run_dir / "last.pt", weights_only=True)
    with pytest.raises(InputError, match="already holds a run"):
        train(tiny_config(config.store, run_dir, epochs=4))
    resumed = train(tiny_config(config.store, run_dir, epochs=4, resume=True))
    assert [m["epoch"] for m in read_metrics(run_dir)] == [1, 2, 3, 4]
    after = torch.load(run_dir / "last.pt", weights_only=True)
    assert after["epoch"] == 4 and resumed.epochs_done == 4
    # The optimiser state came along: Adam's step count kept counting instead of restarting.
    steps = lambda s: next(iter(s["optimizer"]["state"].values()))["step"].item()  # noqa: E731
    assert steps(after) == steps(before) + 3


def test_finetune_from_init_checkpoint(trained, tmp_path):
    config, result = trained
    # workers=1 also covers the loader-process path (store opened lazily per worker).
    finetuned = train(
        tiny_config(
            config.store,
            tmp_path / "ft",
            init=result.best_checkpoint,
            epochs=1,
            max_steps=1,
            lr=1e-5,
            workers=1,
        )
    )
    assert read_metrics(Path(finetuned.run_dir))[0]["epoch"] == 1
    # the error names the arch to pass: a checkpoint from before the default changed still loads
    with pytest.raises(InputError, match=f"not segformer: pass --arch {config.model.arch}"):
        train(
            tiny_config(
                config.store,
                tmp_path / "ft2",
                init=result.best_checkpoint,
                model=ModelConfig(arch="segformer", pretrained=False),
            )
        )


def test_finetune_starts_from_the_init_weights(trained, tmp_path, monkeypatch):
    """The weights the first optimiser step sees are the --init checkpoint's, not a fresh init."""
    import ghost_tasks.train.loop as loop

    config, result = trained
    init = torch.load(result.best_checkpoint, weights_only=True)["model"]
    seen: list[dict[str, torch.Tensor]] = []
    real_step = loop.train_step

    def first_step_spy(model, *args, **kwargs):
        if not seen:
            seen.append({name: value.detach().clone() for name, value in model.state_dict().items()})
        return real_step(model, *args, **kwargs)

    monkeypatch.setattr(loop, "train_step", first_step_spy)
    train(
        tiny_config(
            config.store, tmp_path / "ft", init=result.best_checkpoint, epochs=1, max_steps=1, lr=1e-5
        )
    )
    assert seen and set(seen[0]) == set(init)
    assert all(torch.equal(seen[0][name], init[name]) for name in init)
    # The check can tell: a model built from scratch differs from the checkpoint.
    fresh = loop.build_model(ModelConfig(pretrained=False)).state_dict()
    assert not all(torch.equal(fresh[name], init[name]) for name in init if init[name].is_floating_point())


def test_predict_probabilities_and_pngs(trained, tmp_path):
    _, result = trained
    image, _ = synthetic_frame(3, 1, size=(300, 150))  # any size: output comes back at the input's
    probs = list(predict_probabilities(result.best_checkpoint, [image, image[:, ::-1].copy()], device="cpu"))
    assert len(probs) == 2 and probs[0].shape == (150, 300) and probs[0].dtype == np.float32
    assert 0 <= probs[0].min() and probs[0].max() <= 1

    source = tmp_path / "frame.jpg"
    cv2.imwrite(str(source), image[..., ::-1])
    assert (
        ghost(
            [
                "predict",
                str(source),
                "--checkpoint",
                result.best_checkpoint,
                "--out",
                str(tmp_path / "out"),
                "--overlay",
                "--device",
                "cpu",
            ]
        )
        == 0
    )
    png = cv2.imread(str(tmp_path / "out" / "frame.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint8 and png.shape == (150, 300)
    assert png.max() > png.min()  # not a constant mask
    overlay = cv2.imread(str(tmp_path / "out" / "frame.overlay.png"))[..., ::-1]
    assert overlay.shape == (150, 300, 3)
    decoded = cv2.imread(str(source))[..., ::-1]
    want = overlay_red(decoded, png / 255.0)  # red blended in proportion to p
    assert np.abs(overlay.astype(int) - want.astype(int)).max() <= 2
    assert overlay[..., 0].astype(int).sum() > decoded[..., 0].astype(int).sum()

    folder = tmp_path / "folder"
    folder.mkdir()
    for name in ("b.png", "a.jpg"):
        cv2.imwrite(str(folder / name), image[..., ::-1])
    (folder / "notes.txt").write_text("ignored")
    assert (
        ghost(
            [
                "predict",
                str(folder),
                "--checkpoint",
                result.best_checkpoint,
                "--out",
                str(tmp_path / "fout"),
                "--device",
                "cpu",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "fout").iterdir()) == ["a.png", "b.png"]


def test_predict_video_in_video_out(trained, tmp_path):
    _, result = trained
    video = tmp_path / "clip.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10, (320, 160))
    for i in range(3):
        writer.write(synthetic_frame(i, 0)[0][..., ::-1].copy())
    writer.release()
    assert (
        ghost(
            [
                "predict",
                str(video),
                "--checkpoint",
                result.last_checkpoint,
                "--out",
                str(tmp_path / "out"),
                "--overlay",
                "--device",
                "cpu",
            ]
        )
        == 0
    )
    assert sorted(p.name for p in (tmp_path / "out" / "clip").iterdir()) == [
        "000000.png",
        "000001.png",
        "000002.png",
    ]
    capture = cv2.VideoCapture(str(tmp_path / "out" / "clip.overlay.mp4"))
    assert capture.isOpened() and int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 3
    capture.release()


def test_cli_reports_user_mistakes_in_one_line(store_uri, tmp_path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    cases = [
        ["train", "--store", str(tmp_path / "nope"), "--run-dir", str(tmp_path / "r")],
        ["train", "--store", store_uri, "--run-dir", str(tmp_path / "r"), "--size", "1280x720"],
        ["train", "--store", store_uri, "--run-dir", str(tmp_path / "r"), "--label-version", "missing"],
        ["train", "--store", store_uri, "--run-dir", str(tmp_path / "r"), "--resume"],
        ["predict", str(tmp_path), "--checkpoint", str(bad), "--out", str(tmp_path / "o")],
    ]
    for argv in cases:
        assert ghost(argv) == 2, argv
        err = capsys.readouterr().err.strip()
        assert err.startswith("ghost: error:") and "\n" not in err, err


def test_unknown_statuses_are_refused(store_uri, tmp_path):
    with pytest.raises(InputError, match="statuses must be some of"):
        train(tiny_config(store_uri, tmp_path / "r", statuses=("ok", "moving")))


def test_statuses_reach_the_training_data(tmp_path):
    """statuses=("ok", "null") trains on the null frame too (an empty target): 11 images, not 10."""
    from tests.evaluate.conftest import write_straight_store

    store = write_straight_store(str(tmp_path / "store"), tmp_path / "colmap", with_model=False)
    run = train(
        tiny_config(
            store,
            tmp_path / "run",
            statuses=("ok", "null"),
            size=(160, 96),
            batch_size=11,
            epochs=1,
            max_steps=1,
        )
    )
    assert run.metrics["train_images"] == 11


def test_the_seed_decides_the_initial_weights(store_uri, tmp_path, monkeypatch):
    """Runs from scratch with one seed start from the same weights, so seeds name repeatable runs."""
    import ghost_tasks.train.loop as loop

    real_step = loop.train_step

    def weights_at_first_step(seed: int, run_dir: Path) -> dict[str, torch.Tensor]:
        seen: list[dict[str, torch.Tensor]] = []

        def spy(model, *args, **kwargs):
            if not seen:
                seen.append({name: value.detach().clone() for name, value in model.state_dict().items()})
            return real_step(model, *args, **kwargs)

        monkeypatch.setattr(loop, "train_step", spy)
        train(tiny_config(store_uri, run_dir, seed=seed, epochs=1, max_steps=1))
        return seen[0]

    same, again, other = (weights_at_first_step(seed, tmp_path / str(i)) for i, seed in enumerate((0, 0, 1)))
    floats = [name for name in same if same[name].is_floating_point()]
    assert all(torch.equal(same[name], again[name]) for name in floats)
    assert not all(torch.equal(same[name], other[name]) for name in floats)
