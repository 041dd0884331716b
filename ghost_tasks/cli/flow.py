"""`ghost flow dataset|relabel|train|evaluate`: the Prefect flows (flows/, docs/orchestration.md)."""

from __future__ import annotations


def register(subparsers) -> None:
    from flows.cli import register as register_flows
    from flows.cli import run

    parser = subparsers.add_parser("flow", help="run a Prefect flow: dataset, relabel, train, evaluate")
    register_flows(parser.add_subparsers(dest="flow_command", required=True))
    parser.set_defaults(func=run)
