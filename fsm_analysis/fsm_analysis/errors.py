"""Errors raised by the analysis package."""

from __future__ import annotations


class AnalysisError(Exception):
    """Base of every error the analysis package raises on purpose."""


class ScenarioError(AnalysisError):
    """A scenario file or experiment request is invalid."""


class SysIdError(AnalysisError):
    """System identification cannot run on the given data; the message says what is missing."""


class ClusterError(AnalysisError):
    """A compute cluster cannot be named, started or reached."""
