"""Errors raised by the contract's converters."""

from __future__ import annotations


class ContractError(ValueError):
    """A value or message violates the topic contract."""


class ShapeError(ContractError):
    """An array has the wrong number of elements for its topic."""


class NonFiniteError(ContractError):
    """A value is NaN or infinite where the contract requires a finite number."""


class StampError(ContractError):
    """A header stamp is invalid (negative, nanoseconds out of range) or not monotonic."""


class MessageTypeError(ContractError):
    """A message is not of the type the topic carries."""


class FrameError(ContractError):
    """A message in another frame than the topic's contract (a wrong topic wired in)."""
