"""Every parameter the code reads by name is defined (autopilot/system/params.py): a typo in
``params["MPC_XY_CRUSE"]`` fails here, not in flight with a KeyError."""

from __future__ import annotations

import re
from pathlib import Path

from autopilot.system.params import ParamStore

ROOT = Path(__file__).resolve().parents[1]
# params["X"], p["X"], .get_int("X"), .set("X", ...), .definition("X"), param_get("X"), ... on PX4-style names
READ = re.compile(
    r"""(?:\bparams\[|\bp\[|get_int\(|params\.set\(|definition\(|param_get\(|param_set\()\s*["']([A-Z][A-Z0-9]*_[A-Z0-9_]+)["']"""
)
PACKAGES = ("autopilot", "trisitl", "sitl_plant", "gcs_scripts")


def names_read() -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            for n, line in enumerate(path.read_text().splitlines(), 1):
                for name in READ.findall(line):
                    found.setdefault(name, []).append(f"{path.relative_to(ROOT)}:{n}")
    return found


def test_every_parameter_read_by_name_is_defined():
    defined = set(ParamStore(1.0).names())
    found = names_read()
    assert len(found) > 60  # the scan sees the code's reads (76 names when written)
    unknown = {name: places for name, places in found.items() if name not in defined}
    assert not unknown, unknown


def test_the_scan_sees_a_misspelt_read():
    line = 'speed = self.params["MPC_XY_CRUSE"] + p.get_int("NAV_DLL_ACT") + v.params.set("GF_ACTON", 1)'
    assert READ.findall(line) == ["MPC_XY_CRUSE", "NAV_DLL_ACT", "GF_ACTON"]
