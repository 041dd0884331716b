"""Every benchmark runs end to end on tiny inputs and writes the figures the docs quote.

The docs' numbers come from benchmarks/*.py; a benchmark that no longer runs, or writes a
results file without its figures, fails here rather than on the day someone measures. Inputs
are a few frames (SfM on 25 frames, training 1 step at 64x32), small enough for the suite.
"""

from __future__ import annotations

import importlib
import json
import math
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
NOT_BENCHMARKS = {"common", "results_page", "__init__"}  # the shared module and the page writer


def at(results, path: str):
    """results["a"]["b"][0]... for "a.b.0" (keys hold no dots)."""
    for key in path.split("."):
        results = results[int(key)] if isinstance(results, list) else results[key]
    return results


def positive(value) -> bool:
    return isinstance(value, int | float) and math.isfinite(value) and value > 0


def fraction(value) -> bool:
    return isinstance(value, int | float) and 0 <= value <= 1


# (benchmark, its tiny arguments, {figure path: check}); {json} and {work} are filled per test.
CASES = {
    "store_read": (
        ["--frames", "20", "--size", "160x96", "--shard-frames", "10", "--json", "{json}"],
        {"results.0.samples_per_s": positive, "results.0.read_amplification": positive},
    ),
    "train_throughput": (
        ["--frames", "8", "--steps", "1", "--warmup", "0", "--size", "64x32", "--frame-size", "96x48"]
        + ["--batch-size", "2", "--json", "{json}"],
        {"train_images_per_s": positive, "loader_images_per_s": positive},
    ),
    "label_speed": (
        ["--synth-frames", "25", "--synth-size", "320x180", "--json", "{json}"]
        + ["--variant", "release", "--variant", "every_frame:sfm.map_every=1"],
        {
            "synthetic.variants.release.ratio": positive,
            "synthetic.variants.release.runs.0.cpu_seconds_per_frame": positive,
            "synthetic.variants.release.runs.0.stages_s.extract": positive,
            "synthetic.variants.every_frame.overrides.sfm.map_every": lambda every: every == 1,
            "synthetic.bare_runs.0.seconds": positive,
        },
    ),
    "label_scaling": (
        ["--synth-frames", "25", "--synth-size", "320x180", "--kitti-units", "", "--workers", "1"]
        + ["--json", "{json}"],
        {
            "synthetic.0.cpu_seconds_per_frame": positive,
            "synthetic.0.peak_rss_bytes": positive,
            "frame_bytes_720p.udacity_dashcam_jpeg": positive,
        },
    ),
    "label_accuracy": (
        ["--only", "kitti", "--kitti-frames", "25", "--modes", "uncalibrated", "--json", "{json}"],
        {"kitti_03.uncalibrated.height_relative_error": lambda error: 0 <= error < 1},
    ),
    "label_sweep": (
        ["--clips", "middle", "--real", "", "--frames", "25", "--diagnose", "0", "--mappings", "2"]
        + ["--json", "{json}"],
        {
            "cases.middle.models.0": positive,
            "cases.middle.mappings.kept": lambda kept: kept in ("first mapping", "default initial pair"),
            "cases.middle.mappings.mappings.1.mapping": lambda name: name == "default initial pair",
            "cases.middle.yield": fraction,
            "cases.middle.diagnosis.true_rotations.mean_iou": fraction,
            "cases.middle.diagnosis.true_centres.mean_iou": fraction,
        },
    ),
    "label_stability": (
        ["--clips", "sweep_middle", "--runs", "2", "--frames", "25", "--work", "{work}", "--json", "{json}"],
        {"clips.0.runs_differing_from_first": lambda differ: differ == 0, "clips.0.seconds.max": positive},
    ),
    "sfm_levers": (
        ["--frames", "25", "--variants", "release", "--json", "{json}"],
        {"map_release.map_s": positive, "bare_map.map_s": positive},
    ),
    "learn_real": (
        ["--kitti-train", "60:120", "--kitti-test", "0:10", "--label-size", "621x188", "--skip-udacity"]
        + ["--skip-synth", "--synth-frames", "20", "--variants", "effnet_lite0_imagenet", "--size", "64x32"]
        + ["--epochs", "1", "--max-steps", "1", "--seeds", "0", "--threads", "1", "--work", "{work}"]
        + ["--json", "{json}"],
        {
            "labeled.kitti_03_train.counts.ok": positive,
            "runs.effnet_lite0_imagenet_no_synth/seed0.evaluation.soft_iou": fraction,
        },
    ),
}


def test_every_benchmark_has_a_smoke_case():
    assert sorted(CASES) == sorted(
        path.stem for path in BENCHMARKS.glob("*.py") if path.stem not in NOT_BENCHMARKS
    )


@pytest.mark.parametrize("name", sorted(CASES))
def test_benchmark_imports_as_a_module(name):
    """One import style works both ways: `python benchmarks/x.py` (below) and `import benchmarks.x`."""
    module = importlib.import_module(f"benchmarks.{name}")
    assert callable(module.main)


@pytest.mark.parametrize("name", sorted(CASES))
def test_benchmark_runs_on_tiny_inputs_and_writes_its_figures(name, tmp_path):
    arguments, figures = CASES[name]
    results_path = tmp_path / f"{name}.json"
    filled = [arg.format(json=results_path, work=tmp_path / "work") for arg in arguments]
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / f"{name}.py"), *filled],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    results = json.loads(results_path.read_text())
    # docs/results.md shows each figure beside the command that made it (benchmarks/results_page.py).
    # ... as a shell would run it again (label_scaling's smoke case passes an empty argument)
    assert results["command"] == shlex.join([str(BENCHMARKS / f"{name}.py"), *filled]), results["command"]
    assert results["date"].endswith("+00:00"), results["date"]
    for path, check in figures.items():
        assert check(at(results, path)), f"{name}: {path} = {at(results, path)!r}"


def test_label_speed_says_plainly_when_there_is_no_gpu(monkeypatch, capsys, tmp_path):
    """`--device cuda` where pycolmap has no CUDA: one line and exit 1, no CPU figures passed as GPU ones."""
    label_speed = importlib.import_module("benchmarks.label_speed")
    monkeypatch.setattr(label_speed, "cuda_available", lambda: False)
    results = tmp_path / "speed.json"
    arguments = ["--device", "cuda", "--synth-frames", "0", "--kitti-frames", "0", "--json", str(results)]
    monkeypatch.setattr(sys, "argv", ["label_speed.py", *arguments])
    with pytest.raises(SystemExit) as exited:
        label_speed.main()
    assert exited.value.code == 1
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and "no CUDA" in error and "nothing was measured" in error
    assert not results.exists()
