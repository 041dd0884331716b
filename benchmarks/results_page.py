"""Write docs/results.md from benchmarks/results/*.json: each figure beside the command that made it.

    .venv/bin/python benchmarks/results_page.py            # regenerate docs/results.md
    .venv/bin/python benchmarks/results_page.py --check    # exit 1 when docs/results.md is stale
    .venv/bin/python benchmarks/results_page.py --results DIR --out FILE   # other data (tests)

One section per results file, in name order: the command that produced it (its "command" field,
a string or a list of strings; "command not recorded" without one), its date and notes when it
has them, the recorded settings, then compact tables drawn by its benchmark's renderer
(RENDERERS, chosen by the file's "benchmark" field, else by its name: label_stability.json and
label_stability_udacity5.json both go to label_stability). A file no renderer knows, or one a
renderer cannot read, still appears, with its top-level scalar fields. Benchmarks in
benchmarks/ without a results file are listed at the end, so a figure without a source shows.

Standard library only: it runs before the package is installed and in any CI step.
"""

from __future__ import annotations

import argparse
import difflib
import json
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
RESULTS = BENCHMARKS / "results"
OUT = ROOT / "docs" / "results.md"
COMMAND = ".venv/bin/python benchmarks/results_page.py"
NOT_BENCHMARKS = {"common.py", "results_page.py", "__init__.py"}

Lines = list[str]


# -- formatting ------------------------------------------------------------------------------------


def num(value, spec: str = ".3f") -> str:
    """A number as `spec`, "-" for a missing one (None, absent, not a number)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return "-"
    return format(value, spec)


def spread(values: dict | None, spec: str = ".3f") -> str:
    """A {min, median, max} (or {min, mean, max}) as "median [min, max]", one value when equal."""
    if not isinstance(values, dict):
        return num(values, spec)
    middle = values.get("median", values.get("mean"))
    low, high = values.get("min"), values.get("max")
    if middle is None:
        return "-"
    if low == high:
        return num(middle, spec)
    return f"{num(middle, spec)} [{num(low, spec)}, {num(high, spec)}]"


def cell(value) -> str:
    return str(value).replace("|", "\\|").replace("\n", " ")


def table(headers: list[str], rows: list[list]) -> Lines:
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    lines += ["| " + " | ".join(cell(value) for value in row) + " |" for row in rows]
    return lines + [""]


def scalar(value) -> bool:
    return value is None or isinstance(value, str | int | float | bool)


def short(value) -> str:
    """A scalar as a table cell: floats to 4 significant digits, the rest as JSON writes them."""
    if isinstance(value, float):
        return format(value, ".4g")
    if isinstance(value, str):
        return f"`{value}`" if value else '""'
    return json.dumps(value)


# -- the parts every section has -------------------------------------------------------------------


def commands_of(data: dict) -> list[str]:
    command = data.get("command")
    if isinstance(command, str) and command.strip():
        return [command]
    if isinstance(command, list) and command and all(isinstance(item, str) for item in command):
        return command
    return []


def preamble(data: dict) -> Lines:
    commands = commands_of(data)
    lines = []
    if commands:
        lines += ["Command" + ("s" if len(commands) > 1 else "") + ":", "", "```sh", *commands, "```", ""]
    else:
        lines += ["Command: command not recorded.", ""]
    if scalar(data.get("date")) and data.get("date") is not None:
        lines += [f"Date: {data['date']}.", ""]
    notes = data.get("notes")
    if isinstance(notes, str):
        notes = [notes]
    if isinstance(notes, list) and notes:
        lines += [f"- {note}" for note in notes] + [""]
    settings = data.get("settings")
    if isinstance(settings, dict) and settings:
        shown = ", ".join(f"{key} {short(value)}" for key, value in settings.items() if scalar(value))
        lines += [f"Settings: {shown}.", ""]
    return lines


# -- one renderer per known benchmark --------------------------------------------------------------


def render_label_stability(data: dict) -> Lines:
    """Per clip: runs, runs differing from run 1 (byte for byte), yield, IoU or drawn lanes, seconds."""
    rows = []
    for clip in data["clips"]:
        runs = clip["runs"]
        differing = clip.get("runs_differing_from_first", 0)
        stages = ", ".join(f"{stage} {n}" for stage, n in clip.get("stages_differing", {}).items() if n)
        differ = f"{differing} of {len(runs) - 1}" + (f" ({stages})" if stages else "")
        if "mean_iou" in clip:
            frames = runs[0].get("frames_with_truth", "-")
            lane = "-"
        else:
            frames = runs[0].get("ok", "-")
            lane = f"{spread(clip.get('in_lane'), '.0f')} of {runs[0].get('scored', '-')}"
        rows.append(
            [
                f"`{clip['clip']}`",
                "yes" if clip.get("tuned_on") else "no",
                len(runs),
                differ,
                frames,
                spread(clip.get("yield"), ".1%"),
                spread(clip.get("mean_iou")),
                spread(clip.get("p10_iou")),
                spread(clip.get("mean_iou_unlabeled_0")),
                lane,
                spread(clip.get("seconds"), ".0f"),
            ]
        )
    headers = [
        "clip",
        "tuned on",
        "runs",
        "runs differing from run 1",
        "frames scored",
        "yield",
        "mean IoU",
        "p10 IoU",
        "mean IoU, unlabeled as 0",
        "drawn frames in lane",
        "s per run",
    ]
    legend = [
        "Each value is the median over runs, [min, max] where they differ. Runs are compared with",
        "run 1 byte for byte, stage by stage (frames, models, heights, labels). IoU against truth",
        "masks (rendered or GT poses); real dashcam clips are scored against drawn ego lanes",
        "(frames scored: ok frames). Seconds are wall time on the machine of the run, not a",
        "speed figure unless the notes say the machine was idle.",
        "",
    ]
    return legend + table(headers, rows)


def tuned_on(case: dict) -> str:
    """A label_sweep case's "tuned on" cell: its own flag, else yes for the sweep's renders."""
    return "yes" if case.get("tuning", case.get("kind") == "synthetic") else "no"


def render_label_sweep(data: dict) -> Lines:
    """Per case: the labels' IoU and yield, then the mean IoU of each diagnosis the run made."""
    cases: dict = data["cases"]
    diagnoses: list[str] = []
    for case in cases.values():
        diagnoses += [name for name in case.get("diagnosis", {}) if name not in diagnoses]
    rows = [
        [
            f"`{name}`",
            tuned_on(case),
            num(case["mean_iou"]),
            num(case["p10_iou"]),
            f"{case['ok_frames']}/{case['frames_with_future']}",
            *(num(case.get("diagnosis", {}).get(diagnosis, {}).get("mean_iou")) for diagnosis in diagnoses),
        ]
        for name, case in cases.items()
    ]
    legend = [
        "Mean IoU against truth masks (rendered or GT poses). Each diagnosis draws the same labels",
        "again with one source of error removed (its name; benchmarks/label_sweep.py says what each",
        "replaces); its column is that mean IoU.",
        "",
    ]
    headers = ["case", "tuned on", "mean IoU", "p10 IoU", "ok / with a future", *diagnoses]
    return legend + table(headers, rows) + render_mapping_comparison(cases)


def render_mapping_comparison(cases: dict) -> Lines:
    """`--mappings`: per case each mapping's ok labels and IoU (unlabeled as 0), the one kept by
    most ok labels and the best by IoU; nothing when the run compared none."""
    compared = {name: case["mappings"] for name, case in cases.items() if "mappings" in case}
    if not compared:
        return []
    rows = [
        [
            f"`{name}`",
            tuned_on(cases[name]),
            "; ".join(
                f"{row['mapping']}: {row['ok']} ok, {num(row['mean_iou_unlabeled_as_0'])}"
                for row in comparison["mappings"]
            ),
            f"{comparison['kept']} ({num(comparison['kept_iou_unlabeled_as_0'])})",
            f"{comparison['best']} ({num(comparison['best_iou_unlabeled_as_0'])})",
            num(comparison["shortfall"], ".4f"),
        ]
        for name, comparison in compared.items()
    ]
    legend = [
        "",
        "Each case mapped several ways (`--mappings`: the first mapping, then the remaps a bent unit",
        "gets, from its features and matches), each scored by mean IoU counting unlabeled frames with a",
        "future as 0; the pipeline keeps the mapping with most ok labels. Shortfall: the best mapping's",
        "IoU minus the kept one's.",
        "",
    ]
    headers = ["case", "tuned on", "mappings: ok labels, IoU", "kept (most ok)", "best by IoU", "shortfall"]
    return legend + table(headers, rows)


def render_label_speed(data: dict) -> Lines:
    """Per clip set: each variant's runs (stages, CPU, IoU, label digest), the bare recipe's runs,
    and each variant's ratio of medians to the bare recipe measured in the same process."""
    lines: Lines = []
    for name in ("synthetic", "kitti_03"):
        part = data.get(name)
        if not isinstance(part, dict):
            continue
        rows = []
        for variant, result in part["variants"].items():
            for index, run in enumerate(result["runs"], 1):
                stages = run.get("stages_s", {})
                counts = run.get("counts", {})
                rows.append(
                    [
                        f"`{variant}`",
                        index,
                        num(run["seconds"], ".1f"),
                        num(run.get("seconds_per_frame"), ".3f"),
                        num(run.get("cpu_seconds_per_frame"), ".3f"),
                        " / ".join(num(stages.get(stage), ".1f") for stage in SPEED_STAGES),
                        f"{counts.get('ok', '-')} ok of {run.get('frames', '-')}",
                        f"{num(run.get('mean_iou'))} ({num(run.get('p10_iou'))})",
                        f"`{run.get('label_digest', '-')}`",
                    ]
                )
        for index, bare in enumerate(part.get("bare_runs", []), 1):
            stages = bare.get("stages_s", {})
            rows.append(
                [
                    "bare recipe",
                    index,
                    num(bare["seconds"], ".1f"),
                    "-",
                    "-",
                    " / ".join(num(stages.get(stage), ".1f") for stage in SPEED_STAGES),
                    f"{bare.get('registered_largest_model', '-')} in the largest model",
                    "-",
                    "-",
                ]
            )
        lines += [
            f"**{name}**: `ghost label` (and its levers) against the bare paper recipe on the same frames.",
            "",
        ]
        lines += table(
            [
                "run of",
                "#",
                "s",
                "s/frame",
                "CPU s/frame",
                " / ".join(SPEED_STAGES) + " s",
                "statuses",
                "IoU (p10)",
                "labels",
            ],
            rows,
        )
        ratios = ", ".join(
            f"`{variant}` {num(result.get('ratio'), '.2f')}x" for variant, result in part["variants"].items()
        )
        lines += [f"Median seconds against the bare recipe's median: {ratios}.", ""]
    if not lines:
        raise KeyError("neither synthetic nor kitti_03")
    return lines


SPEED_STAGES = ("ingest", "extract", "match", "map", "register", "masks")


def render_learn_real(data: dict) -> Lines:
    """Per held-out clip: every variant's Soft IoU per seed beside its store's baselines; then the runs."""
    runs: dict = data["runs"]
    variants: dict = data.get("variants", {})
    diagnostics: dict = data.get("diagnostic_mean_mask_above_eps", {})
    by_variant: dict[str, list[tuple[str, dict]]] = {}
    for key, run in runs.items():
        by_variant.setdefault(key.split("/")[0], []).append((key.split("/")[-1], run))
    clips: list[str] = []
    for run in runs.values():
        clips += [clip for clip in run["evaluation"]["per_video"] if clip not in clips]
    lines: Lines = []
    if data.get("label_version"):
        lines += [f"Labels: `{data['label_version']}`.", ""]
    labeled = data.get("labeled")
    if isinstance(labeled, dict) and labeled:
        rows = [
            [
                f"`{video}`",
                entry.get("frames", "-"),
                entry.get("counts", {}).get("ok", "-"),
                num(entry.get("yield"), ".0%"),
            ]
            for video, entry in labeled.items()
        ]
        lines += ["Training videos, labeled by ghost:", ""]
        lines += table(["video", "frames", "ok", "yield"], rows)

    def baseline(run: dict, kind: str, clip: str):
        found = run["evaluation"].get("baselines", {}).get(kind, {})
        return (
            found.get("soft_iou")
            if clip == "all"
            else found.get("per_video", {}).get(clip, {}).get("soft_iou")
        )

    def baselines(items: list, kind: str, clip: str) -> str:
        """The baseline of each run's store: one value when the seeds share a store."""
        found = sorted({num(baseline(run, kind, clip)) for _, run in items})
        return " / ".join(found) if found else "-"

    for clip in [*clips, "all"]:
        rows = []
        for name, items in by_variant.items():
            variant = variants.get(name, {})
            scores = [
                run["evaluation"]["soft_iou"]
                if clip == "all"
                else run["evaluation"]["per_video"][clip]["soft_iou"]
                for _, run in items
            ]
            store = variant.get("store")
            constant = diagnostics.get(store, {}).get(clip) if store else None
            rows.append(
                [
                    f"`{name}`",
                    variant.get("arch", "-"),
                    {True: "ImageNet", False: "random"}.get(variant.get("pretrained"), "-"),
                    variant.get("size", "-"),
                    variant.get("epochs", "-"),
                    {True: "yes", False: "no"}.get(variant.get("synth"), "-"),
                    ", ".join(seed for seed, _ in items),
                    " / ".join(num(score) for score in scores),
                    f"{num(statistics.fmean(scores))} [{num(min(scores))}, {num(max(scores))}]",
                    baselines(items, "mean_mask", clip),
                    baselines(items, "straight_ribbon", clip),
                    num(constant),
                ]
            )
        frames = (data.get("truth_frames") or {}).get(clip, "")
        title = (
            f"**{clip}**" + (f" ({frames} frames)" if frames else "") + ", Soft IoU of the last checkpoint:"
        )
        lines += [title, ""]
        lines += table(
            [
                "variant",
                "arch",
                "init",
                "size",
                "epochs",
                "rendered clips trained on",
                "seeds",
                "per seed",
                "mean [min, max]",
                "mean mask",
                "straight ribbon",
                "loss-optimal constant",
            ],
            rows,
        )
    rows = []
    for key, run in runs.items():
        epochs = run.get("epochs") or [{}]
        rows.append(
            [
                f"`{key}`",
                f"`{run['command']}`" if isinstance(run.get("command"), str) else "command not recorded",
                num(run.get("train_seconds"), ".0f"),
                num(run.get("seconds_per_step"), ".2f"),
                num(epochs[-1].get("train_loss")),
                num(epochs[-1].get("val_soft_iou")),
            ]
        )
    lines += ["Runs (seconds on the machine of the run; the notes say whether it was shared):", ""]
    lines += table(
        ["run", "command", "train s", "s per step", "final train loss", "final val Soft IoU"], rows
    )
    return lines


def render_generic(data) -> Lines:
    """Any JSON: its top-level scalar fields, and what the other fields hold."""
    if not isinstance(data, dict):
        kind = type(data).__name__
        size = f" of {len(data)} items" if isinstance(data, list) else ""
        return [f"Top level: a JSON {kind}{size} (no renderer for it; see the file).", ""]
    skip = {"command", "date", "notes", "settings"}
    rows = [[f"`{key}`", short(value)] for key, value in data.items() if key not in skip and scalar(value)]
    nested = [
        f"`{key}` ({'list of ' + str(len(value)) if isinstance(value, list) else str(len(value)) + ' keys'})"
        for key, value in data.items()
        if key not in skip and not scalar(value)
    ]
    lines = table(["field", "value"], rows) if rows else ["No top-level scalar fields.", ""]
    if nested:
        lines += ["Also in the file: " + ", ".join(nested) + ".", ""]
    return lines


RENDERERS: dict[str, Callable[[dict], Lines]] = {
    "label_stability": render_label_stability,
    "label_speed": render_label_speed,
    "label_sweep": render_label_sweep,
    "learn_real": render_learn_real,
}


def benchmark_of(stem: str, data) -> str | None:
    """The renderer's name for a file: its "benchmark" field, else the longest known name it starts with."""
    if isinstance(data, dict) and data.get("benchmark") in RENDERERS:
        return data["benchmark"]
    known = [name for name in RENDERERS if stem == name or stem.startswith(name + "_")]
    return max(known, key=len) if known else None


def section(path: Path) -> Lines:
    lines = [f"## {path.stem}", "", f"From `{path.name}`.", ""]
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        return lines + [f"Could not be read: {type(error).__name__}: {error}.", ""]
    if isinstance(data, dict):
        lines += preamble(data)
    else:
        lines += ["Command: command not recorded.", ""]
    name = benchmark_of(path.stem, data)
    if name is None:
        return lines + render_generic(data)
    try:
        return lines + RENDERERS[name](data)
    except (KeyError, TypeError, ValueError, AttributeError, IndexError, ZeroDivisionError) as error:
        problem = f"{type(error).__name__}: {error}"
        note = f"The {name} renderer could not read this file ({problem}); its top-level fields:"
        return lines + [note, ""] + render_generic(data)


def render_page(results: Path, benchmarks: Path = BENCHMARKS) -> str:
    paths = sorted(results.glob("*.json"))
    lines = [
        f"<!-- Generated by `{COMMAND}` from benchmarks/results/*.json: do not edit, rerun it. -->",
        "",
        "# Benchmark results",
        "",
        f"This page is generated by `{COMMAND}` from the result files in",
        "`benchmarks/results/`: one section per file, each with the command that produced it. Do not",
        "edit it by hand; `--check` fails when it is stale (`tests/test_results_page.py`). What each",
        "benchmark measures and why is in docs/labeling.md and docs/training.md; earlier figures are",
        "in the git history of those pages and of `benchmarks/results/`. Commands are as the",
        "benchmark recorded them (`sys.argv`: run them from the repository root with",
        "`.venv/bin/python`); `<work>` stands for the scratch folder of the run.",
        "",
    ]
    if paths:
        lines += [f"- [{path.stem}](#{path.stem})" for path in paths] + [""]
    for path in paths:
        lines += section(path)
    have = [path.stem for path in paths]
    missing = [
        script
        for script in sorted(benchmarks.glob("*.py"))
        if script.name not in NOT_BENCHMARKS
        and not any(s == script.stem or s.startswith(script.stem + "_") for s in have)
    ]
    if missing:
        lines += [
            "## Benchmarks without a results file here",
            "",
            "Their figures have no source on this page yet; each writes `benchmarks/results/<name>.json`.",
            "",
        ]
        lines += table(
            ["benchmark", "command"],
            [[f"`{script.stem}`", f"`.venv/bin/python benchmarks/{script.name}`"] for script in missing],
        )
    while lines and lines[-1] == "":
        lines.pop()
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=RESULTS, help="folder of *.json results")
    parser.add_argument("--out", type=Path, default=OUT, help="the page to write or check")
    parser.add_argument(
        "--benchmarks",
        type=Path,
        default=BENCHMARKS,
        help="folder of the benchmark scripts (listed when unmeasured)",
    )
    parser.add_argument(
        "--check", action="store_true", help="exit 1 if --out differs from what would be written"
    )
    args = parser.parse_args(argv)
    page = render_page(args.results, args.benchmarks)
    if args.check:
        current = args.out.read_text() if args.out.exists() else ""
        if current != page:
            changed = sum(
                1
                for line in difflib.unified_diff(current.splitlines(), page.splitlines(), n=0)
                if line[:1] in "+-" and line[:3] not in ("+++", "---")
            )
            print(
                f"{args.out} is stale ({changed} lines differ from {args.results}/*.json): run {COMMAND}",
                file=sys.stderr,
            )
            return 1
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(page)
    files = len(list(args.results.glob("*.json")))
    print(f"wrote {args.out} ({len(page.splitlines())} lines, {files} results files)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
