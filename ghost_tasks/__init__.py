"""GHOST labeling steps: one module per pipeline step, pure and typed."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ghost")  # pyproject.toml's, the one declaration (it feeds the label version)
except PackageNotFoundError:  # a source tree that was never installed: `make` installs it
    __version__ = "0+unknown"
