"""Atomic JSON files: write to a temporary file in the same folder, fsync,
rename, fsync the folder. A crash (``kill -9`` at any moment of a write) or a
full disk never leaves a half-written parameter, mission, fence, rally or
signing file: the old one stays until the new one is complete. What a killed
write leaves behind is its temporary file (``.NAME-XXXXXXXX``), which
:func:`remove_stale_temps` clears at the next start."""

from __future__ import annotations

import json
import os
import re
import tempfile
from pathlib import Path

# mkstemp(prefix=".NAME-") names: the prefix, then 8 random characters
_TEMP_NAME = re.compile(r"^\.(?P<name>.+\.json)-[A-Za-z0-9_]{8}$")


def write_json_atomic(path: Path, data) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=1, sort_keys=True)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)  # the rename itself reaches the disk (a power cut, not only a killed process)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def stale_temps(folder: Path) -> list[Path]:
    """The temporary files of writes that never finished (the process was killed between create and rename)."""
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return []
    return sorted(Path(e.path) for e in entries if _TEMP_NAME.match(e.name) and e.is_file(follow_symlinks=False))


def remove_stale_temps(folder: Path) -> list[Path]:
    """Remove what :func:`stale_temps` finds (at start, before anything is written); the paths removed."""
    removed = []
    for p in stale_temps(folder):
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed
