"""Errors of the node runtime."""

from __future__ import annotations


class NodeRuntimeError(Exception):
    """A node cannot be set up as asked; the message says why."""
