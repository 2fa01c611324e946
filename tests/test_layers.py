"""The layers of docs/architecture.md, read from every module's imports (ast), by top-level folder.

Three floors, each a set of top-level folders:

- the foundations (``trisitl_foundation``) import no other folder of the repository;
- the three processes (``autopilot``, ``sitl_plant``, ``gcs_scripts``) import the foundations only,
  never each other;
- the applications (``trisitl``: CLI, launcher, harness, campaigns, view, benchmarks) import anything.

An import counts when its first dotted name is a top-level folder of the repository; an arrow from
one floor to a floor above it, or between two folders of the processes' floor, is a violation.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOORS = (("trisitl_foundation",), ("autopilot", "sitl_plant", "gcs_scripts"), ("trisitl",))
# a folder on a floor may import its own folder and every folder on the floors below; on the
# processes' floor the folders are independent (the autopilot never sees the plant)
INDEPENDENT = {1}


def _floor(folder: str) -> int | None:
    for level, folders in enumerate(FLOORS):
        if folder in folders:
            return level
    return None


BLOCKS = (ast.stmt, ast.excepthandler, ast.match_case)  # what holds statements: an import is one


def _statements(node: ast.AST):
    """Every statement under ``node``, at any depth (in functions, classes, if, try, with, match...): the
    statement lists only, not the expressions (which hold no statement)."""
    for field in node._fields:
        value = getattr(node, field, None)
        if isinstance(value, list):
            for item in value:
                if isinstance(item, BLOCKS):
                    if isinstance(item, ast.stmt):
                        yield item
                    yield from _statements(item)


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), str(path))
    found = []
    for node in _statements(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
    return found


def _violations() -> list[str]:
    bad = []
    for path in sorted(ROOT.glob("*/**/*.py")):
        rel = path.relative_to(ROOT)
        own = _floor(rel.parts[0])
        if own is None or "__pycache__" in rel.parts:
            continue
        for line, module in _imports(path):
            top = module.split(".")[0]
            floor = _floor(top)
            if floor is None or top == rel.parts[0]:
                continue
            if floor > own or (floor == own and own in INDEPENDENT):
                bad.append(f"{rel}:{line}: {rel.parts[0]} imports {module}")
    return bad


def test_every_top_level_package_is_on_a_floor():
    """A new top-level package must be placed on a floor (or the check would silently skip it)."""
    packages = {p.parent.name for p in ROOT.glob("*/__init__.py")}
    assert packages == {f for floor in FLOORS for f in floor}


def test_layers_hold():
    assert _violations() == []


def test_checker_sees_a_violation(tmp_path, monkeypatch):
    """The check itself works: planted imports running sideways and back up are caught."""
    for name in ("autopilot", "sitl_plant", "trisitl", "trisitl_foundation"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text("")
    (tmp_path / "autopilot" / "bad.py").write_text("from sitl_plant.dynamics import Plant\nimport trisitl.cli\n")
    (tmp_path / "trisitl_foundation" / "bad.py").write_text("import autopilot.estimation.ekf\n")
    (tmp_path / "trisitl" / "good.py").write_text("import autopilot.flight_stack\nimport trisitl_foundation.hil\n")
    monkeypatch.setattr(__import__(__name__), "ROOT", tmp_path)
    assert sorted(_violations()) == [
        "autopilot/bad.py:1: autopilot imports sitl_plant.dynamics",
        "autopilot/bad.py:2: autopilot imports trisitl.cli",
        "trisitl_foundation/bad.py:1: trisitl_foundation imports autopilot.estimation.ekf",
    ]
