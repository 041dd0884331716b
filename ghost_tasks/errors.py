"""The user errors of the steps: storage's classes (the lowest layer defines them once)."""

from storage.errors import GhostError, InputError, StorageFull

__all__ = ["GhostError", "InputError", "StorageFull"]
