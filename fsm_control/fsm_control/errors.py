"""Errors of the control core."""

from __future__ import annotations


class ControlError(Exception):
    """Base class of the control core's errors."""


class ConfigError(ControlError, ValueError):
    """A configuration value or combination is invalid; the message says which and why."""


class UnknownModeError(ConfigError):
    """A control mode that no registered law provides."""
