"""Exceptions of the user-error contract, in a module that imports nothing heavy (the command
line catches them around every command, ``--version`` included)."""

from __future__ import annotations

__all__ = ["ConfigError", "StoreError"]


class ConfigError(ValueError):
    """A user's configuration mistake; the message is one line naming the key."""


class StoreError(ValueError):
    """A run directory that cannot be used as asked (locked, tampered, unwritable); the
    message is one line naming the directory."""
