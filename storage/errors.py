"""Errors that are the user's to fix: the command line prints them in one line, without a traceback.

They live in storage, the lowest layer, so that every layer above (steps, flows, the command
line) can raise and catch the same classes without storage importing anything above it.
"""


class GhostError(Exception):
    """A bad input or setting, reported to the user as one line."""


class InputError(GhostError):
    """An input (video, folder, store, file) that cannot be used, with the reason."""


class StorageFull(GhostError):
    """A disk (store or scratch) has no room: says where and how many bytes were needed."""
