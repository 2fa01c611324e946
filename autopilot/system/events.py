"""What the flight stack tells the outside world, as an explicit queue.

The commander and navigator append events; the shell (the MAVLink node, or a
headless run) drains them once per sample and turns them into STATUSTEXT,
MISSION_ITEM_REACHED, HOME_POSITION or log lines. Nothing outside reads and
clears flags inside the flight stack.
"""

from __future__ import annotations

from dataclasses import dataclass

# MAV_SEVERITY
EMERGENCY, ALERT, CRITICAL, ERROR, WARNING, NOTICE, INFO, DEBUG = range(8)


@dataclass(frozen=True)
class StatusText:
    severity: int  # MAV_SEVERITY
    text: str


@dataclass(frozen=True)
class MissionItemReached:
    seq: int


@dataclass(frozen=True)
class FailsafeEvent:
    """A failsafe transition: ``kind`` "appeared", "acted" or "cleared"; the condition's name and
    its action (autopilot/commander/failsafe.py's Action name)."""

    kind: str
    name: str
    action: str


@dataclass(frozen=True)
class HomeChanged:
    pass


HOME_CHANGED = HomeChanged()


class EventQueue:
    """Append from inside the flight stack; ``drain`` from the shell."""

    __slots__ = ("_items",)

    def __init__(self):
        self._items: list = []

    def say(self, severity: int, text: str) -> None:
        self._items.append(StatusText(severity, text))

    def put(self, event) -> None:
        self._items.append(event)

    def __bool__(self) -> bool:
        return bool(self._items)

    def drain(self) -> list:
        items, self._items = self._items, []
        return items
