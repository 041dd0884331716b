"""`ghost store info|verify|gc`: look after a shard store (docs/store.md)."""

from __future__ import annotations

import argparse


def _info(args: argparse.Namespace) -> int:
    import storage
    from storage.maintenance import info

    summary = info(storage.open_store(args.store))
    print(f"store     {summary['uri']}")
    print(f"videos    {summary['videos']}")
    print(f"frames    {summary['frames']}")
    print(
        f"size      {_size(summary['bytes'])} in {summary['files']} files"
        f" ({summary['orphan_files']} orphan files, {_size(summary['orphan_bytes'])}; see `ghost store gc`)"
    )
    if not summary["label_versions"]:
        print("labels    none")
    for version in summary["label_versions"]:
        state = "complete" if version["complete"] else "partial"
        latest = "  (latest)" if version["version"] == summary["latest_version"] else ""
        statuses = ", ".join(f"{name} {count}" for name, count in sorted(version["statuses"].items()))
        print(
            f"labels    {version['version']}  {state}, {version['videos']} videos, {version['frames']} "
            "frames,"
            f" yield {version['yield']:.1%} [{statuses}]  created {version['created_at']}{latest}"
        )
    return 0


def _verify(args: argparse.Namespace) -> int:
    import storage
    from storage.maintenance import verify

    store = storage.open_store(args.store)
    problems = verify(store)
    for problem in problems:
        print(f"problem: {problem}")
    print(f"{store.uri}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
    return 1 if problems else 0


def _gc(args: argparse.Namespace) -> int:
    import storage
    from storage.maintenance import gc

    store = storage.open_store(args.store)
    removed = gc(store, older_than_s=args.older_than)
    for path in removed:
        print(f"removed {path}")
    print(f"{store.uri}: removed {len(removed)} file(s) older than {args.older_than:g} s")
    return 0


def _size(count: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if count < 1024 or unit == "GiB":
            return f"{count:.0f} {unit}" if unit == "B" else f"{count:.1f} {unit}"
        count /= 1024
    return f"{count} B"


def register(subparsers: argparse._SubParsersAction) -> None:
    from ghost_cli.arguments import add_store_argument
    from storage.names import GC_GRACE_S

    parser = subparsers.add_parser("store", help="inspect, verify and clean a shard store")
    commands = parser.add_subparsers(dest="store_command", required=True)
    for name, handler, text in (
        ("info", _info, "videos, frames, label versions, yield and size"),
        ("verify", _verify, "check every committed shard (exit 1 on problems)"),
        ("gc", _gc, "remove temp files and unreferenced shards left by crashed writers"),
    ):
        command = commands.add_parser(name, help=text, description=text)
        add_store_argument(command)
        command.set_defaults(func=handler)
        if name == "gc":
            command.add_argument(
                "--older-than",
                type=float,
                default=GC_GRACE_S,
                metavar="SECONDS",
                help=f"only remove files older than this (default {GC_GRACE_S:g}: "
                "spares writers still running)",
            )
