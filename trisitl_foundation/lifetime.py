"""A process that stops when another is gone (``--exit-with PID``).

``trisitl run`` passes its own process id to the plant and the autopilot it
starts, and a test harness passes its own to ``trisitl run``: a launcher or a
test run that is killed outright (SIGKILL, an OOM kill, a CI job's timeout)
leaves no vehicle flying on at full speed, holding its ports and a core. The
watch is a daemon thread that looks twice a second and, when the process is
gone, sends this process SIGTERM: the process's own handler stops it cleanly
(logs closed), from its main thread. Nothing of it touches a step.
"""

from __future__ import annotations

import os
import signal
import threading
import time

WATCH_PERIOD_S = 0.5


def process_alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, exited but not yet reaped, counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:  # no such process, or no /proc: ask the kernel
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


def add_exit_with_argument(p, what: str = "this process") -> None:
    p.add_argument(
        "--exit-with",
        type=int,
        default=None,
        metavar="PID",
        help=f"stop {what} when process PID is gone (trisitl run passes its own to the plant and the "
        "autopilot, test harnesses theirs to trisitl run: a killed launcher leaves no vehicle behind)",
    )


def exit_with(pid: int | None, period: float = WATCH_PERIOD_S) -> threading.Thread | None:
    """Watch ``pid`` (None: nothing) and SIGTERM this process once it is gone."""
    if pid is None:
        return None

    def watch():
        while process_alive(pid):
            time.sleep(period)
        os.kill(os.getpid(), signal.SIGTERM)

    thread = threading.Thread(target=watch, name=f"exit-with-{pid}", daemon=True)
    thread.start()
    return thread
