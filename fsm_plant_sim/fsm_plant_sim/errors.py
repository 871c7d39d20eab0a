"""Errors of the plant simulator core."""

from __future__ import annotations


class PlantError(ValueError):
    """An invalid plant configuration or input."""
