"""The repository stands on its own: no file points outside it for facts.

The flight-model facts live in docs/flight-model.md, the MAVLink conventions
in docs/sitl.md, the wire costs in docs/performance.md. A reference to the
material the project was started from (a ``shared`` folder next to the
repository) would be a dead link for anyone who clones it.
"""

import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# spelled in pieces so that this file does not match itself
FORBIDDEN = tuple("shared" + tail for tail in ("/docs", "/paper")) + ("../" + "shared/",)


def tracked_files() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip("not a git checkout")
    return [ROOT / name for name in out.decode().split("\0") if name]


def test_no_tracked_text_file_cites_the_shared_folder():
    offenders = []
    for path in tracked_files():
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue  # binary (figures) or removed in the work tree
        for n, line in enumerate(text.splitlines(), 1):
            if any(s in line for s in FORBIDDEN):
                offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not offenders, "cite the project's own docs instead:\n" + "\n".join(offenders)


def test_the_flight_model_doc_is_there():
    assert (ROOT / "docs" / "flight-model.md").is_file()
