"""Errors raised by the vibration core.

Everything derives from `VibrationError` (a `ValueError`), so a caller that turns a bad
parameter into a diagnostic catches one type.
"""

from __future__ import annotations


class VibrationError(ValueError):
    """A vibration configuration, profile, recording or request is invalid."""


class ProfileError(VibrationError):
    """A PSD profile is malformed, unknown, or cannot be loaded from its file."""


class NyquistError(VibrationError):
    """A profile, tone or mount resonance does not fit below the Nyquist frequency of `dt`."""


class ReplayError(VibrationError):
    """A recorded acceleration file is missing, empty, non-monotonic or holds NaN/Inf."""


class ReplayExhaustedError(ReplayError):
    """A non-looping replay was asked for more samples than the recording holds."""
