"""The repository stands on its own: no file points outside it for facts.

The flight-model facts live in docs/flight-model.md, the MAVLink conventions
in docs/sitl.md, the wire costs in docs/performance.md. A reference to the
material the project was started from (a ``shared`` folder next to the
repository) would be a dead link for anyone who clones it.
"""

import re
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


# an absolute folder of one machine (a checkout, a temporary folder, a home), as a JSON string or in prose
MACHINE_PATH = re.compile(r"(?:^|[\s\"'`(=])/(?:work|tmp|root|home|Users)/")


def test_no_doc_names_a_machine_path():
    """The docs and the figures' JSON name folders by their role (``.``, ``$TMPDIR``, ``~``), never as they
    were on the machine that wrote them (``trisitl.bench.suite.portable`` writes the bench's JSON so)."""
    offenders = []
    for path in tracked_files():
        rel = path.relative_to(ROOT)
        if rel.parts[0] != "docs" and rel.name != "README.md":
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        offenders += [
            f"{rel}:{n}: {line.strip()}" for n, line in enumerate(text.splitlines(), 1) if MACHINE_PATH.search(line)
        ]
    assert not offenders, "\n".join(offenders)


def test_the_bench_json_is_written_without_machine_paths():
    import tempfile

    from trisitl.bench.suite import REPO, portable

    result = {"cache": f"{REPO}/trisitl_foundation/__pycache__/k", "runs": [f"{tempfile.gettempdir()}/x", 3]}
    assert portable(result) == {"cache": "./trisitl_foundation/__pycache__/k", "runs": ["$TMPDIR/x", 3]}
