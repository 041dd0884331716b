"""Prefect orchestration of ghost: dataset, relabel, train and evaluate flows (docs/orchestration.md).

Flows only compose ghost_tasks.pipeline steps and storage calls; importing this package
imports neither prefect nor pycolmap.
"""
