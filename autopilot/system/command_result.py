"""The outcome of a command to the flight stack; the shell maps it to MAV_RESULT."""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Result(enum.Enum):
    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily_rejected"
    DENIED = "denied"
    UNSUPPORTED = "unsupported"
    FAILED = "failed"


@dataclass(frozen=True)
class CommandResult:
    result: Result
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.result is Result.ACCEPTED


ACCEPTED = CommandResult(Result.ACCEPTED)


def denied(reason: str) -> CommandResult:
    return CommandResult(Result.DENIED, reason)


def rejected(reason: str) -> CommandResult:
    """Temporarily rejected: the same command may succeed later (no estimate yet, ...)."""
    return CommandResult(Result.TEMPORARILY_REJECTED, reason)
