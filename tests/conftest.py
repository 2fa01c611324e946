import math
import os
import re
import sys
from pathlib import Path

import pytest

from trisitl_foundation.airframe import load_airframe


def _cache_bytecode() -> None:
    """Compile each module once per run, not once per process, where the environment turns bytecode off.

    With PYTHONDONTWRITEBYTECODE set (a common container default) every process compiles every source
    it imports: here each xdist worker re-compiles and assertion-rewrites about 250 modules to collect
    (4 s of its 7 s), and each of the few hundred autopilot, plant and pytest processes the suite starts
    compiles the flight stack again. The suite then writes its bytecode outside the checkout (into
    PYTHONPYCACHEPREFIX, or the user's cache when that is unset), so the tree stays as clean as the
    setting asked, and passes the same to every process it starts. Bytecode is checked against its
    source's time stamp as always: an edited module is compiled again."""
    if not os.environ.get("PYTHONDONTWRITEBYTECODE"):
        return
    prefix = os.environ.get("PYTHONPYCACHEPREFIX") or str(
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "trisitl" / "pycache"
    )
    del os.environ["PYTHONDONTWRITEBYTECODE"]
    os.environ["PYTHONPYCACHEPREFIX"] = prefix
    sys.dont_write_bytecode, sys.pycache_prefix = False, prefix


_cache_bytecode()

SITL_MODULE = re.compile(r"^pytestmark = pytest\.mark\.sitl\b", re.MULTILINE)  # every test of the module is sitl


def pytest_ignore_collect(collection_path, config):
    """The fast suite (``-m "not sitl"``) does not import a module whose every test is sitl (its module-level
    pytestmark) only to deselect them all: 15 modules and their imports (MAVSDK's among them), 0.5 s of
    each run's collection. Any other selection collects them as usual."""
    if (
        config.getoption("markexpr") == "not sitl"
        and collection_path.suffix == ".py"
        and collection_path.name.startswith("test_")
        and SITL_MODULE.search(collection_path.read_text())
    ):
        return True
    return None


def pytest_xdist_auto_num_workers(config):
    """``-n auto`` with the SITL tests: half as many workers again as cores (3 on 2 cores). Much of their
    time is SITL pairs paced by the wall clock (``--speed 1`` and ``4``, the clients' own timers), when a
    worker's core idles; the extra worker fills it (2 cores: 6 min 24 s instead of 7 min 51 s). The fast
    suite (``-m "not sitl"``) computes all the time: one worker a core. PYTEST_XDIST_AUTO_NUM_WORKERS,
    when set, decides as xdist documents."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1
    return cores if config.getoption("markexpr") == "not sitl" else cores + max(1, cores // 2)


def pytest_sessionstart(session):
    """A kernel cache that is not complete (trisitl_foundation/compiled.py: a fresh clone, edited kernel
    sources) filled once before any test, as ``trisitl run`` fills it: the xdist workers and the SITL
    pairs then load the kernels instead of each compiling them at its first step (seconds each). A
    complete cache is left to them. In the controlling process only."""
    if not hasattr(session.config, "workerinput"):
        from trisitl_foundation import compiled

        if compiled.COMPILED and not compiled.cache_is_warm():  # as trisitl run: a complete cache is loaded
            from trisitl.batch import warm_up

            warm_up()


STRICT_SKIPS = "TRISITL_STRICT_SKIPS"  # set by .ci/run: where every extra is installed, a skip is a failure


def pytest_collection_modifyitems(session, config, items):
    """The tests that fly the real processes (``sitl``, seconds to a minute each) run first, the in-process
    ones (milliseconds to seconds) after them: pytest-xdist's workers then end together, the short tests
    filling the gaps, instead of one worker finishing a long flight alone at the end."""
    items.sort(key=lambda item: item.get_closest_marker("sitl") is None)


def _strict(report) -> None:
    """A skipped report made a failure, with its reason, under TRISITL_STRICT_SKIPS=1."""
    if report.skipped and os.environ.get(STRICT_SKIPS) == "1" and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        report.outcome = "failed"
        report.longrepr = f"skipped under {STRICT_SKIPS}=1 (CI runs every test): {reason}"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """With TRISITL_STRICT_SKIPS=1 (CI installs every test extra and chromium) a skipped test fails with
    its reason: a client that stopped importing, a port that was never free, a browser that is gone
    must not pass as "skipped". Without it (a developer's machine lacking an extra) skips stay skips."""
    _strict((yield).get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    """The same for a module skipped whole (``pytest.importorskip`` or ``skip(allow_module_level=True)``)."""
    _strict((yield).get_result())


@pytest.fixture(scope="session")
def airframe():
    return load_airframe()


class PaperFlights:
    """``trisitl.paper.run_case`` flown once per distinct call for the session: a flight is a pure
    function of the call's arguments (airframe, case, k_i, settings), so the same call gets the same
    log, flown the first time. The logs are shared: read them, never change them."""

    def __init__(self):
        from trisitl.paper import PaperSettings, run_case

        self._fly, self._default = run_case, PaperSettings()  # the real one (a test may route the CLI's here)
        self._flown = []  # ((airframe, kind, k_i, settings), log)

    def run_case(self, airframe, kind, k_i, settings=None):
        key = (airframe, kind, k_i, self._default if settings is None else settings)
        for flown, log in self._flown:
            if flown == key:
                return log
        log = self._fly(*key)
        self._flown.append((key, log))
        return log


@pytest.fixture(scope="session")
def paper_flights():
    """The paper's cases flown once for the session (tests/test_closed_loop.py's, and trisitl paper's
    in tests/test_paper_cli.py)."""
    return PaperFlights()


@pytest.fixture(scope="session")
def hover_snapshot(airframe):
    """The default vehicle (SimulatedVehicle: ground truth, default parameters, the battery)
    armed, taken off and holding at MIS_TAKEOFF_ALT (flight_helpers.take_off), flown once
    for the session. Never fly it: take a copy.deepcopy (a ground-truth flight continues
    from a copy exactly as the original would)."""
    from flight_helpers import take_off
    from trisitl.headless import SimulatedVehicle

    return take_off(SimulatedVehicle(airframe))


@pytest.fixture(scope="session")
def ekf_hover_snapshot(airframe):
    """As ``hover_snapshot`` on the EKF and the plant's sensor models (default noise, seed 1) with failure
    injection enabled (SYS_FAILURE_EN 1), after 2 s on the ground for the filter to settle. Never fly
    it: take a copy.deepcopy (a seeded flight continues from a copy exactly as the original would)."""
    from flight_helpers import take_off
    from trisitl.headless import SimulatedVehicle

    return take_off(
        SimulatedVehicle(
            airframe, param_overrides={"SYS_FAILURE_EN": 1}, estimator="ekf", sensor_noise="default", seed=1
        ),
        settle=2.0,
    )


# Numbers derived by hand in docs/flight-model.md (frames, exact torque model,
# hover trim), not taken from this code.
NOTES_K = 2.9250e-9 / 1.4865e-7  # c_Q / c_T = 0.019677 m
NOTES_TAIL_TRIM = math.atan(NOTES_K / 0.35)  # 0.05616 rad
NOTES_DELTA = 0.02806  # thrust tilt at hover, rad
NOTES_LATERAL_SS = 9.81 * math.sin(NOTES_DELTA) / 5.6  # 0.04915 m: k_x e_y = g sin(delta)

# A complete, valid airframe file (the paper's vehicle), for tests that edit one
GOOD_AIRFRAME_TOML = """
mass = 1.12
g = 9.81
c_T = 1.4865e-7
c_Q = 2.9250e-9
J = [[0.0095, 0, 0], [0, 0.0095, 0], [0, 0, 0.0186]]
l1 = 0.35
l2 = 0.35
l3 = 0.35
[actuators]
rotor_speed_min = 1000.0
rotor_speed_max = 9000.0
motor_time_constant = 0.03
servo_angle_max = 0.6981
servo_rate_max = 13.09
"""
