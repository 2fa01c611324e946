"""Every parameter name the code uses is declared (a package's ``params.py``, listed in
``autopilot/parameters.py``): a typo in ``params["MPC_XY_CRUSE"]`` fails here, not in flight with a KeyError.

The scan reads every module's syntax tree and takes each string that is a PX4-style name with the prefix of
a declared parameter (``TRI_``, ``MPC_``, ``COM_``, ...), wherever it stands, so every form of a read is
seen: ``params["X"]``, ``.get_int("X")``, ``.set("X", v)``, ``.definition("X")``, ``param_get("X")``,
``param_value("X")``, a constant (``OFFSET_PARAM = "X"``), a table of names (``BATTERY_THRESHOLDS``), a
monitor's ``timeout_param``, a preset's dict; keyword arguments too (``hovering(airframe, X=1)``,
``dict(X=1)``), and the fixed start of an f-string (``f"PWM_MAIN_DIS{n}"``: some declared name starts
with it). MAVLink message names (SYS_STATUS) and MAV_CMD suffixes (NAV_WAYPOINT) are not parameters.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

from pymavlink.dialects.v20 import common

from autopilot.parameters import DECLARING, declarations

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("autopilot", "trisitl", "sitl_plant", "gcs_scripts", "trisitl_foundation", "tests")
NAME = re.compile(r"[A-Z][A-Z0-9]*_[A-Z0-9_]+")
MAVLINK = {m.msgname for m in common.mavlink_map.values()} | {
    e.name.removeprefix("MAV_CMD_") for e in common.enums["MAV_CMD"].values()
}
DECLARED = {d.name for d in declarations()}
PREFIXES = tuple(sorted({name.split("_")[0] + "_" for name in DECLARED}))
DECLARATION_FILES = {Path(str(m.__file__)).resolve() for m in DECLARING}  # they declare, not use: not scanned


def names_used(source: str) -> list[tuple[int, str, bool]]:
    """(line, name, whole) of every parameter-like name in ``source``; ``whole`` False for an f-string's start."""
    found = []
    fstring_parts: set[int] = set()  # an f-string's constant parts: its start is taken, not each part
    tree = ast.parse(source)
    for node in ast.walk(tree):  # breadth first: an f-string before its parts
        if isinstance(node, ast.JoinedStr):
            fstring_parts.update(id(v) for v in node.values)
            if node.values and isinstance(node.values[0], ast.Constant):
                start = str(node.values[0].value)
                if start.startswith(PREFIXES) and NAME.fullmatch(start + "X"):
                    found.append((node.lineno, start, False))
            continue
        text = None
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in fstring_parts:
            text = node.value
        elif isinstance(node, ast.keyword) and node.arg is not None:
            text = node.arg
        if text and text.startswith(PREFIXES) and NAME.fullmatch(text) and text not in MAVLINK:
            found.append((node.lineno, text, True))
    return found


def undeclared(name: str, whole: bool) -> bool:
    return name not in DECLARED if whole else not any(d.startswith(name) for d in DECLARED)


def unknown(source: str) -> set[str]:
    return {name for _, name, whole in names_used(source) if undeclared(name, whole)}


def scan() -> tuple[dict[str, list[str]], set[str]]:
    """{undeclared name: places} over the repository's modules (but the declarations and this module's
    planted typos), and the names the scan saw."""
    bad: dict[str, list[str]] = {}
    seen: set[str] = set()
    for folder in FOLDERS:
        for path in sorted((ROOT / folder).rglob("*.py")):
            path = path.resolve()
            if path == Path(__file__).resolve() or path in DECLARATION_FILES or "__pycache__" in path.parts:
                continue
            source = path.read_text(encoding="utf-8")
            if not any(prefix in source for prefix in PREFIXES):  # no name can start with one: nothing to parse
                continue
            used = names_used(source)
            for line, name, whole in used:
                seen.add(name)
                if undeclared(name, whole):
                    bad.setdefault(name, []).append(f"{path.relative_to(ROOT)}:{line}")
    return bad, seen


def test_every_parameter_name_in_the_code_is_declared():
    bad, seen = scan()
    assert len(seen) > 80  # the scan sees the code's names (95 different ones when written)
    assert not bad, bad


def test_the_scan_sees_a_misspelt_name_in_every_form():
    source = """
speed = self.params["MPC_XY_CRUSE"] + p.get_int("NAV_DLL_AC") + v.params.set("GF_ACTON", 1)
OFFSET_PARAM = "CAL_BARO_OFF"
THRESHOLDS = {1: "BAT_LOW_THRS"}
link.param_get("SYS_FAILURE_ENA")
hovering(airframe, MPC_ACC_HORI=6.0)
p.get_int(f"PWM_MAIN_DISS{n}")
"""
    assert unknown(source) == {
        "MPC_XY_CRUSE",
        "NAV_DLL_AC",
        "GF_ACTON",
        "CAL_BARO_OFF",
        "BAT_LOW_THRS",
        "SYS_FAILURE_ENA",
        "MPC_ACC_HORI",
        "PWM_MAIN_DISS",
    }


def test_the_scan_passes_declared_names_and_mavlink_names():
    source = """
p["MPC_XY_CRUISE"], p.get_int(f"PWM_MAIN_DIS{n}"), hovering(airframe, MPC_ACC_HOR=6.0)
send("SYS_STATUS"); items = {"NAV_WAYPOINT": 16}; doc = "TRI_KX is a gain"
"""
    assert unknown(source) == set()
    assert {name for _, name, _ in names_used(source)} == {"MPC_XY_CRUISE", "PWM_MAIN_DIS", "MPC_ACC_HOR"}
