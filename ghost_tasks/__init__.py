"""GHOST labeling steps: one module per pipeline step, pure and typed."""

__version__ = "0.1.0"
