"""Errors of the bag package."""

from __future__ import annotations


class BagError(Exception):
    """A bag cannot be written, read or recovered (missing, foreign, corrupt, misused)."""


class IncompleteBagError(BagError):
    """A bag file lacks its MCAP summary/footer (recorder killed): `fsm-bag recover` fixes it."""
