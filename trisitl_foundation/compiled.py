"""The numeric kernels' compiler switch (docs/performance.md, "Compiled kernels").

Each equation of the hot path (the plant's wrench and integrator, the motors and the servo, the
controller, the resolvers, the envelope) is written once, as a plain Python function on floats,
tuples and flat vectors, and decorated with :func:`kernel`. With numba installed (a dependency) a
kernel is compiled by ``numba.njit`` and its machine code cached next to the source
(``__pycache__``; a read-only installation falls back to the user's cache), so only the very first
run of a fresh installation compiles (``trisitl run`` fills an incomplete cache before it starts
its processes). numba itself is imported at the first call of a kernel, not with this module: a
process that calls none (the launcher, an autopilot that never arms) never pays its import, and
:func:`in_background` lets a process load the kernels it will need while it waits.
``TRISITL_NO_COMPILE=1`` (or numba missing) leaves every kernel the plain Python function it is:
the same source runs interpreted, and flies the same flight to the last bit.

The kernels' state lives in flat vectors (:func:`vector`, :func:`matrix`): numpy arrays when compiled
(a numba call takes an array for a fraction of a microsecond), Python lists when interpreted (an
interpreted kernel indexes a list several times faster than an array).

Two of CPython's float operations are not what LLVM makes of the same source, and the kernels call
them through this module so that a compiled flight is bit-identical to an interpreted one:
:func:`hypot` (CPython's ``math.hypot`` is its own correctly rounded algorithm, not libm's) and
:func:`py_pow` (CPython's ``x ** y`` is libm's ``pow``, which LLVM would otherwise fold into
``x * x`` or ``sqrt(x)``: an ulp apart now and then).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import math
import os
import shutil
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar, cast

F = TypeVar("F", bound=Callable[..., Any])

ENV = "TRISITL_NO_COMPILE"  # "1": every kernel runs as plain Python

REASON = ""  # why the kernels are not compiled ("" when they are)
if os.environ.get(ENV, "").strip() not in ("", "0"):
    REASON = f"{ENV}={os.environ[ENV]}"
elif importlib.util.find_spec("numba") is None:
    REASON = "numba is not installed"
COMPILED = not REASON

# the sources of every kernel and of what they call (folders, or files): a change to any of them is a new
# cache; a kernel's own file numba checks itself (trisitl/batch.py, trisitl/rl/vector.py)
KERNEL_SOURCES = (
    "trisitl_foundation",
    "sitl_plant",
    "autopilot/control",
    "autopilot/motion_planning",
    "trisitl/rl/action_layers.py",
    "trisitl/rl/observation.py",
    "trisitl/rl/rewards.py",
)
_ROOT = Path(__file__).resolve().parents[1]


def sources_digest() -> str:
    """A digest of the kernels' source files: the name of their cache (numba checks only the file of
    the function it loads, not the files of the functions it calls)."""
    h = hashlib.sha1()
    for source in KERNEL_SOURCES:
        path = _ROOT / source
        for file in [path] if path.suffix == ".py" else sorted(path.glob("*.py")):
            h.update(file.name.encode())
            h.update(file.read_bytes())
    return h.hexdigest()[:16]


def _cache_dir() -> Path:
    """Where the machine code is kept: beside the sources when they are writable (a checkout, an
    installation by its owner), else the user's cache; a folder per :func:`sources_digest`, the
    folders of other digests removed."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    candidates = [Path(user)] if user else []
    candidates += [
        Path(__file__).resolve().parent / "__pycache__",
        Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "trisitl",
        Path(tempfile.gettempdir()) / f"trisitl-{os.getuid() if hasattr(os, 'getuid') else 'user'}",
    ]
    name = f"kernels-{sources_digest()}"
    for base in candidates:
        try:
            base.mkdir(parents=True, exist_ok=True)
            if not os.access(base, os.W_OK):
                continue
            for old in base.glob("kernels-*"):
                if old.name != name:
                    shutil.rmtree(old, ignore_errors=True)
            (base / name).mkdir(exist_ok=True)
            return base / name
        except OSError:
            continue
    return Path(tempfile.mkdtemp(prefix="trisitl-kernels-"))


CACHE_DIR: Path | None = _cache_dir() if COMPILED else None
WARM_MARK = "complete"  # written into CACHE_DIR once every kernel is in it (trisitl.batch.warm_up)


def cache_is_warm() -> bool:
    """True when the cache holds every kernel for these sources (:func:`mark_warm` was called on it)."""
    return CACHE_DIR is not None and (CACHE_DIR / WARM_MARK).exists()


def mark_warm() -> None:
    """Say in the cache that it holds every kernel (after a call of each)."""
    if CACHE_DIR is not None:
        try:
            (CACHE_DIR / WARM_MARK).write_text(f"numba {_numba.__version__ if _numba else '?'}\n")
        except OSError:
            pass


# ------------------------------------------------------------------ the kernels, compiled lazily
# numba is imported at the first call of a kernel (or by load()), not with this module: a process
# that never calls one (the launcher, an autopilot that never arms) never pays its 0.3 s import.
# Until then a kernel is a stub that loads numba, makes every kernel a dispatcher, rebinds the stubs
# to their dispatchers in every module that holds them, and calls its own.
_numba: Any = None
_ready = False  # every kernel a dispatcher (or, numba failing to import, its plain function)
_lock = threading.RLock()
_stubs: dict[int, tuple[Callable, Callable]] = {}  # id(stub): (stub, plain function)
_jitables: list[Callable] = []  # registered with numba when it is loaded
_compiled: dict[Callable, Any] = {}  # plain function: its dispatcher (itself if numba failed to load)
_kernels: list[Any] = []  # every compiled dispatcher, for compile_report()
_compiling_said = False


def kernel(fn: F) -> F:
    """Compile ``fn`` with ``numba.njit(cache=True)`` (nothing when not :data:`COMPILED`): a kernel
    called from Python, on flat vectors and floats. Until numba is loaded (:func:`load`) it is a stub
    that loads it at its first call.

    ``error_model="python"``: a division by zero raises ZeroDivisionError as the interpreted
    source does; no fastmath: IEEE arithmetic in the source's order, no contraction into FMAs."""
    if not COMPILED:
        return fn
    with _lock:
        if _ready:
            return cast(F, _dispatcher(fn)) if COMPILED else fn

        def first_call(*args):
            load()
            return _compiled[fn](*args)

        functools.update_wrapper(first_call, fn)
        first_call.py_func = fn  # type: ignore[attr-defined]  # as a dispatcher has it
        _stubs[id(first_call)] = (first_call, fn)
        return cast(F, first_call)


def jitable(fn: F) -> F:
    """Make ``fn`` callable from kernels, compiled into them, and leave it the plain Python function
    for Python callers (a compiled call from Python costs more than these small functions)."""
    if COMPILED:
        with _lock:
            if _ready:
                _numba.extending.register_jitable(error_model="python")(fn)
            else:
                _jitables.append(fn)
    return fn


def load() -> bool:
    """Import numba and make every kernel a compiled dispatcher (the first call of a kernel does it);
    True when the kernels are compiled. Their machine code is loaded from the cache, or compiled,
    at each one's first call."""
    global _numba, _ready, COMPILED, REASON
    if _ready or not COMPILED:
        return COMPILED
    with _lock:
        if _ready or not COMPILED:
            return COMPILED
        try:
            import numba
        except Exception as exc:  # ImportError, or anything numba's import raises on this machine
            COMPILED, REASON = False, f"numba cannot be imported ({type(exc).__name__}: {exc})"
            print(f"trisitl: the numeric kernels run interpreted: {REASON}", file=sys.stderr)
            _rebind({i: fn for i, (_, fn) in _stubs.items()})
            _ready = True
            return False
        numba.config.CACHE_DIR = str(CACHE_DIR)  # type: ignore[attr-defined]  # (config's names are set at its import)
        _install_float_operations(numba)
        for fn in _jitables:
            numba.extending.register_jitable(error_model="python")(fn)
        _jitables.clear()
        _numba = numba
        _rebind({i: _dispatcher(fn) for i, (_, fn) in _stubs.items()})
        _ready = True
    return True


def _dispatcher(fn: Callable) -> Any:
    d = _numba.njit(cache=True, nogil=True, error_model="python")(fn)
    if _QuickLoad is not None:
        d._cache = _QuickLoad(fn)
    _compiled[fn] = d
    _kernels.append(d)
    return d


def _rebind(new: dict[int, Any]) -> None:
    """Every module-level name bound to a stub bound to its replacement instead (the stub itself then
    forwards to it too)."""
    for i, (_, fn) in _stubs.items():
        _compiled[fn] = new[i]
    for module in list(sys.modules.values()):
        try:
            names = vars(module)
        except TypeError:  # no __dict__
            continue
        for name, value in list(names.items()):
            if id(value) in new and _stubs[id(value)][0] is value:
                names[name] = new[id(value)]


_QuickLoad: Any = None  # numba's FunctionCache, loading without its full refresh (set by _install_float_operations)


def _say_compiling() -> None:
    global _compiling_said
    if not _compiling_said:
        _compiling_said = True
        print(
            f"trisitl: compiling the numeric kernels into {CACHE_DIR} (once for these sources; "
            "tens of seconds; docs/performance.md, 'Compiled kernels')",
            file=sys.stderr,
            flush=True,
        )


def vector(n: int, values=None):
    """A flat state or parameter vector of ``n`` floats (zeros, or ``values``)."""
    if COMPILED:
        import numpy as np

        return np.zeros(n) if values is None else np.array(values, dtype=np.float64)
    return [0.0] * n if values is None else [float(v) for v in values]


def matrix(rows: int, n: int):
    """``rows`` vectors of ``n`` floats stacked (a batch): ``m[i]`` is row ``i``, a vector itself."""
    if COMPILED:
        import numpy as np

        return np.zeros((rows, n))
    return [[0.0] * n for _ in range(rows)]


def as_floats(v) -> list[float]:
    """A vector's values as Python floats."""
    return v.tolist() if hasattr(v, "tolist") else list(v)


# ------------------------------------------------------------------ CPython's float operations
def pmax(a, b):
    """Python's ``max(a, b)`` on floats (the first unless the second is greater: NaN and -0.0 as Python
    has them), for kernels."""
    return b if b > a else a


def pmin(a, b):
    """Python's ``min(a, b)`` on floats, for kernels."""
    return b if b < a else a


_DBL_MIN = 2.2250738585072014e-308
_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp-Dekker splitting


def _hypot(x, y):
    """CPython's ``math.hypot(x, y)`` (Modules/mathmodule.c, vector_norm): lossless scaling, exact
    squares (Veltkamp-Dekker), compensated summation and a differential correction of the root."""
    x = abs(x)
    y = abs(y)
    m = y if y > x else x
    if math.isinf(m):
        return m
    if x != x or y != y:
        return math.nan
    if m == 0.0:
        return m
    e = math.frexp(m)[1]
    s = 1.0
    if e < -1023:  # 2**-e would overflow: the coordinates made normal first
        x, y, m, s = x / _DBL_MIN, y / _DBL_MIN, m / _DBL_MIN, _DBL_MIN
        e = math.frexp(m)[1]
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x * scale, y * scale):
        t = v * _SPLIT
        hi = t - (t - v)
        lo = v - hi
        ph = v * v
        pl = ((hi * hi - ph) + 2.0 * hi * lo) + lo * lo  # v * v = ph + pl exactly
        sh = csum + ph
        frac2 += (csum - sh) + ph
        csum = sh
        frac1 += pl
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    t = h * _SPLIT
    hi = t - (t - h)
    lo = h - hi
    ph = -h * h
    pl = (((-hi * hi - ph) - hi * lo) - lo * hi) - lo * lo  # -h * h = ph + pl exactly
    sh = csum + ph
    frac2 += (csum - sh) + ph
    csum = sh
    frac1 += pl
    d = csum - 1.0 + (frac1 + frac2)
    h += d / (2.0 * h)
    return s * (h / scale)


def hypot(x: float, y: float) -> float:
    """CPython's ``math.hypot(x, y)``; inside a kernel, its algorithm compiled (:func:`_hypot`)."""
    return math.hypot(x, y)


def py_pow(x: float, y: float) -> float:
    """CPython's ``x ** y`` on floats; inside a kernel, libm's ``pow`` as CPython calls it."""
    return x**y


def _install_float_operations(numba: Any) -> None:
    """CPython's float operations inside kernels (:func:`hypot`, :func:`py_pow`), and the cache's loader."""
    global _QuickLoad
    import ctypes

    import llvmlite.binding as llvm

    # libm's pow under a name LLVM does not know as a library function (it would fold pow(x, 2.0) into
    # x * x); the libm this process already has (CPython's float_pow calls it), found without
    # ctypes.util.find_library, which runs a subprocess
    libm = None
    for name in ("libm.so.6", None, "libm.dylib", "ucrtbase"):
        try:
            libm = ctypes.CDLL(name)
            libm.pow  # noqa: B018  # (an AttributeError when this library has none)
            break
        except (OSError, AttributeError):
            libm = None
    if libm is None:
        import ctypes.util

        libm = ctypes.CDLL(ctypes.util.find_library("m"))
    llvm.add_symbol("trisitl_libm_pow", ctypes.cast(libm.pow, ctypes.c_void_p).value)
    f64 = numba.types.float64
    libm_pow = numba.types.ExternalFunction("trisitl_libm_pow", f64(f64, f64))

    def compiled_pow(x, y):
        """CPython's float_pow for finite operands: libm's pow of |x|, negated for an odd integer y."""
        if y == 0.0 or x == 1.0:
            return 1.0
        if x < 0.0 and y == math.floor(y):
            r = libm_pow(-x, y)
            return -r if 0.5 * y != math.floor(0.5 * y) else r
        return libm_pow(x, y)

    numba.extending.overload(hypot, jit_options={"error_model": "python"})(lambda x, y: _hypot)
    numba.extending.overload(py_pow, jit_options={"error_model": "python"})(lambda x, y: compiled_pow)

    from numba.core.caching import FunctionCache

    if hasattr(FunctionCache, "_load_overload") and hasattr(FunctionCache, "_guard_against_spurious_io_errors"):
        from numba.core.runtime import rtsys

        class QuickLoad(FunctionCache):
            """numba's cache of one function, loading its machine code without first refreshing the
            whole target (which imports every lowering numba has, scipy.linalg and cffi among them:
            0.4 s a process) - loaded code needs only the runtime it links against. A miss (a
            kernel not in the cache) says once that the kernels are being compiled; the compiler
            refreshes the target itself."""

            def load_overload(self, sig, target_context):
                rtsys.initialize(target_context)
                with self._guard_against_spurious_io_errors():
                    cres = self._load_overload(sig, target_context)
                    if cres is None:
                        _say_compiling()
                    return cres
                return None  # an I/O error swallowed: compiled

        _QuickLoad = QuickLoad


pmax = jitable(pmax)
pmin = jitable(pmin)


# ------------------------------------------------------------------ what compilation costs
def compile_report() -> dict:
    """How the kernels run here, and what compiling (or loading from the cache) cost in this process."""
    out: dict = {
        "compiled": COMPILED,
        "reason": REASON or None,
        "kernels": len(_kernels) if _ready else len(_stubs),
        "numba_loaded": _numba is not None,
        "cache": str(CACHE_DIR),
        "cache_complete": cache_is_warm(),
    }
    if not COMPILED:
        return out
    out["numba"] = _numba.__version__ if _numba is not None else None
    hits = misses = 0
    for d in _kernels:
        stats = d.stats
        hits += sum(stats.cache_hits.values())
        misses += sum(stats.cache_misses.values())
    out["signatures_loaded_from_cache"] = hits
    out["signatures_compiled_here"] = misses
    return out


def in_background(calls: Callable[[], None]) -> threading.Thread | None:
    """Run ``calls()`` (one call of each kernel a process is about to need, on scratch vectors) in a
    daemon thread, when the kernels are compiled and not yet loaded: numba's import and the cache's
    load then happen while the process waits (a plant waiting for its autopilot), not at its first
    step, which finds them loaded (or waits for the thread to finish). The thread, or None."""
    if not COMPILED or _ready:
        return None

    def run() -> None:
        try:
            calls()
        except Exception:  # the same call in the process's own step raises it where it is seen
            pass

    t = threading.Thread(target=run, name="trisitl-kernels", daemon=True)
    t.start()
    return t
