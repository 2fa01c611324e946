"""docs/architecture.md names every module of the packages, and names none that is gone.

A module is a ``.py`` file under ``trisitl_foundation/``, ``autopilot/``, ``sitl_plant/``,
``gcs_scripts/`` or ``trisitl/`` (subpackages included) other than a package's ``__init__.py``;
a subpackage without modules of its own (``trisitl_foundation/airframes/``) is named as its
folder. The doc names each by its path in backticks, as its "Modules" tables do. Pure file
reading: milliseconds.
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "architecture.md"
PACKAGES = ("trisitl_foundation", "autopilot", "sitl_plant", "gcs_scripts", "trisitl")


def _modules() -> list[str]:
    """Every module path (and every subpackage with no module but its __init__.py, as its folder)."""
    names = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            rel = path.relative_to(ROOT).as_posix()
            if path.name != "__init__.py":
                names.append(rel)
            elif not any(p.name != "__init__.py" for p in path.parent.glob("*.py")) and path.parent != ROOT / package:
                names.append(path.parent.relative_to(ROOT).as_posix() + "/")
    return names


def _named_in_doc() -> set[str]:
    """The backticked paths under the packages that the doc names."""
    text = DOC.read_text(encoding="utf-8")
    pattern = r"`((?:%s)/[A-Za-z0-9_/]*(?:\.py|/))`" % "|".join(PACKAGES)
    return set(re.findall(pattern, text))


def test_the_package_walk_finds_modules():
    modules = _modules()
    assert "autopilot/flight_stack.py" in modules and "trisitl_foundation/mavlink_io.py" in modules
    assert "trisitl_foundation/airframes/" in modules
    assert not any(m.endswith("__init__.py") for m in modules)


def test_every_module_is_named_in_the_architecture_doc():
    named = _named_in_doc()
    missing = [m for m in _modules() if m not in named]
    assert not missing, 'docs/architecture.md, "Modules": add a row (`path` | purpose) for:\n  ' + "\n  ".join(missing)


def test_every_module_the_doc_names_exists():
    gone = sorted(n for n in _named_in_doc() if not (ROOT / n).exists())
    assert not gone, "docs/architecture.md names modules that do not exist:\n  " + "\n  ".join(gone)
