"""Which core a SITL pair runs on: pinning the two processes of a pair to one CPU.

A pair in lockstep is serial: the plant waits while the autopilot answers,
the autopilot waits while the plant integrates. Alone on the machine it runs
fastest with a core each and both sides spinning (:class:`PeerWait`). When
there are more pairs than cores, every hand-over is a wake-up of a blocked
process, and a wake-up on another core costs an inter-processor interrupt
(tens to a hundred microseconds in a VM, as much as the step itself). Pinned
to one core, the two processes of a pair take turns on it: the hand-over is a
local wake-up, nothing migrates, and the pairs on the other cores are left
alone. ``trisitl run --count N`` pins vehicle i's pair to core
``instance % cores`` (``--pin auto``, the default, for N > 1; docs/sitl.md,
"Several vehicles"), and ``trisitl plant``/``trisitl autopilot`` take ``--cpu N``.

A process confined to one core never spins waiting for its peer
(:class:`trisitl_foundation.mavlink_io.PeerWait`): its peer is pinned with it,
so a spin would only keep the peer from answering.
"""

from __future__ import annotations

import os


def available() -> list[int]:
    """The CPUs this process may run on, in order (all of them where affinity is unknown)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return list(range(os.cpu_count() or 1))


def cpu_for(instance: int, cpus: list[int] | None = None) -> int:
    """The core of the pair of ``instance``: instances spread round the available cores."""
    cpus = available() if cpus is None else cpus
    return cpus[instance % len(cpus)]


def pin(cpu: int) -> None:
    """Run this process on ``cpu`` only. ValueError names a CPU this process may not use."""
    cpus = available()
    if cpu not in cpus:
        raise ValueError(f"--cpu {cpu}: not one of this machine's CPUs {cpus}")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {cpu})


def add_cpu_argument(p) -> None:
    p.add_argument(
        "--cpu",
        type=int,
        default=None,
        metavar="N",
        help="run on CPU N only (trisitl run --count pins both processes of a pair to one core: they take "
        "turns, so waits block instead of spinning; docs/performance.md)",
    )
