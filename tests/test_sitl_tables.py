"""docs/sitl.md's tables of what the vehicle answers are the code's: every message a handler is routed
for, every command of the dispatch and every message builder (with its default rates) has its row.
Reads source and docs only (no sockets)."""

import re
from pathlib import Path

from trisitl_foundation.airframe import load_airframe
from trisitl_foundation.mavlink_io import mavlink

from autopilot.estimation.estimator import GroundTruthEstimator
from autopilot.flight_stack import FlightStack
from autopilot.mavlink.commands import COMMANDS
from autopilot.mavlink.mission_protocol import MissionProtocol
from autopilot.mavlink.telemetry import DEFAULT_RATES, Telemetry
from autopilot.system.params import ParamStore

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## Every MAVLink message and command the vehicle answers"


def _tables() -> dict[str, list[list[str]]]:
    """The section's tables by their bold title: rows of cells (header and rule left out)."""
    text = (ROOT / "docs" / "sitl.md").read_text()
    body = text[text.index(SECTION) :]
    body = body[: body.index("\n## ", 1)] if "\n## " in body[1:] else body
    tables, title = {}, None
    for line in body.splitlines():
        m = re.match(r"\*\*(.+?)\*\*", line)
        if m:
            title = m.group(1)
            tables[title] = []
        elif line.startswith("| ") and title is not None and not line.startswith("| ---"):
            tables[title].append([c.strip() for c in line.strip().strip("|").split("|")])
    for rows in tables.values():
        del rows[:1]  # the header
    return tables


def _names(cell: str) -> set[str]:
    return set(re.findall(r"\b[A-Z][A-Z0-9_]{2,}\b", cell))


def test_every_routed_message_has_a_row():
    routed = set()
    for path in (ROOT / "autopilot" / "mavlink").glob("*.py"):
        routed |= set(re.findall(r'route\("([A-Z0-9_]+)"', path.read_text()))
    routed |= set(MissionProtocol.handlers(MissionProtocol.__new__(MissionProtocol)))
    assert {"COMMAND_LONG", "PARAM_SET", "TIMESYNC", "MISSION_COUNT"} <= routed
    documented = set().union(*(_names(row[0]) for row in _tables()["Messages received"]))
    assert routed - documented == set()


def test_every_command_has_a_row():
    names = {
        v: k[len("MAV_CMD_") :] for k, v in vars(mavlink).items() if k.startswith("MAV_CMD_") and isinstance(v, int)
    }
    documented = set().union(*(_names(row[0]) for row in _tables()["Commands"]))
    assert {names[c] for c in COMMANDS} - documented == set()


def test_every_message_built_has_a_row_with_its_default_rates():
    af = load_airframe()
    builders = Telemetry(FlightStack(af, ParamStore(af.mass), GroundTruthEstimator()), 1).builders
    rows = {}
    for row in _tables()["Streams"]:
        for name in _names(row[0]):
            rows[name] = row
    assert set(builders) - set(rows) == set()

    def rate(cell: str) -> float:
        m = re.match(r"[0-9.]+", cell)
        return float(m.group()) if m else 0.0

    for name in builders:
        assert (rate(rows[name][1]), rate(rows[name][2])) == (
            DEFAULT_RATES["gcs"].get(name, 0),
            DEFAULT_RATES["api"].get(name, 0),
        ), name
