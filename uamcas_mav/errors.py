"""One root error, with children that say whose fault it was (h11 / aiomqtt style)."""

from __future__ import annotations


class UamcasError(Exception):
    """Root of every error this package raises on purpose."""


class ConfigError(UamcasError):
    """A data file (island or scenario) is malformed: the user's file, named in the message."""

    def __init__(self, file: str, key: str, reason: str) -> None:
        self.file = file
        self.key = key
        self.reason = reason
        super().__init__(f"{file}: {key}: {reason}")


class EngineInputError(UamcasError):
    """The caller handed the engine something it must never send (local misuse, not wire noise)."""


class TimeWentBackwards(EngineInputError):
    """``step`` was called with a time earlier than the previous step."""


class IllegalTransition(UamcasError):
    """A phase change that the phase table does not allow: a bug in the engine, never input."""

    def __init__(self, source: str, target: str) -> None:
        self.source = source
        self.target = target
        super().__init__(f"illegal phase transition {source} -> {target}")
