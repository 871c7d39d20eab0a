"""Errors raised by the analysis package."""

from __future__ import annotations


class AnalysisError(Exception):
    """Base of every error the analysis package raises on purpose."""


class BagError(AnalysisError):
    """A bag cannot be written, read or recovered (missing, foreign, corrupt, misused)."""


class IncompleteBagError(BagError):
    """A bag file lacks its MCAP summary/footer (recorder killed): `fsm-bag recover` fixes it."""


class ScenarioError(AnalysisError):
    """A scenario file or experiment request is invalid."""


class SysIdError(AnalysisError):
    """System identification cannot run on the given data; the message says what is missing."""
