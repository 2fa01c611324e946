"""The numeric kernels' compiler switch (docs/performance.md, "Compiled kernels").

Each equation of the hot path (the plant's wrench and integrator, the motors and the servo, the
controller, the resolvers, the envelope) is written once, as a plain Python function on floats,
tuples and flat vectors, and decorated with :func:`kernel`. With numba installed (a dependency) a
kernel is compiled by ``numba.njit`` on its first call, and the machine code is cached next to the
source (``__pycache__``; a read-only installation falls back to numba's per-user cache), so only the
very first run of a fresh installation compiles. ``TRISITL_NO_COMPILE=1`` (or numba missing) leaves
every kernel the plain Python function it is: the same source runs interpreted, and flies the same
flight to the last bit.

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

import hashlib
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

ENV = "TRISITL_NO_COMPILE"  # "1": every kernel runs as plain Python

_numba: Any = None
REASON = ""  # why the kernels are not compiled ("" when they are)
if os.environ.get(ENV, "").strip() not in ("", "0"):
    REASON = f"{ENV}={os.environ[ENV]}"
else:
    try:
        import numba as _numba
    except Exception as exc:  # ImportError, or anything numba's import raises on this machine
        REASON = f"numba cannot be imported ({type(exc).__name__}: {exc})"
COMPILED = _numba is not None

# the sources of every kernel and of what they call: a change to any of them is a new cache
KERNEL_SOURCES = ("trisitl_foundation", "sitl_plant", "autopilot/control")
_ROOT = Path(__file__).resolve().parents[1]


def sources_digest() -> str:
    """A digest of the kernels' source files: the name of their cache (numba checks only the file of
    the function it loads, not the files of the functions it calls)."""
    h = hashlib.sha1()
    for folder in KERNEL_SOURCES:
        for path in sorted((_ROOT / folder).glob("*.py")):
            h.update(path.name.encode())
            h.update(path.read_bytes())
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


CACHE_DIR: Path | None = None
if COMPILED:
    CACHE_DIR = _cache_dir()
    _numba.config.CACHE_DIR = str(CACHE_DIR)

_kernels: list[Any] = []  # every compiled dispatcher, for compile_report()


def kernel(fn: F) -> F:
    """Compile ``fn`` with ``numba.njit(cache=True)`` (nothing when not :data:`COMPILED`): a kernel
    called from Python, on flat vectors and floats.

    ``error_model="python"``: a division by zero raises ZeroDivisionError as the interpreted
    source does; no fastmath: IEEE arithmetic in the source's order, no contraction into FMAs."""
    if not COMPILED:
        return fn
    dispatcher = _numba.njit(cache=True, nogil=True, error_model="python")(fn)
    _kernels.append(dispatcher)
    return dispatcher


def jitable(fn: F) -> F:
    """Make ``fn`` callable from kernels, compiled into them, and leave it the plain Python function
    for Python callers (a compiled call from Python costs more than these small functions)."""
    if COMPILED:
        _numba.extending.register_jitable(error_model="python")(fn)
    return fn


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


if COMPILED:
    import ctypes
    import ctypes.util

    import llvmlite.binding as _llvm

    # libm's pow under a name LLVM does not know as a library function (it would fold pow(x, 2.0) into x * x)
    _libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
    _llvm.add_symbol("trisitl_libm_pow", ctypes.cast(_libm.pow, ctypes.c_void_p).value)
    _libm_pow = _numba.types.ExternalFunction(
        "trisitl_libm_pow", _numba.types.float64(_numba.types.float64, _numba.types.float64)
    )

    def _compiled_pow(x, y):
        """CPython's float_pow for finite operands: libm's pow of |x|, negated for an odd integer y."""
        if y == 0.0 or x == 1.0:
            return 1.0
        if x < 0.0 and y == math.floor(y):
            r = _libm_pow(-x, y)
            return -r if 0.5 * y != math.floor(0.5 * y) else r
        return _libm_pow(x, y)

    _numba.extending.overload(hypot, jit_options={"error_model": "python"})(lambda x, y: _hypot)
    _numba.extending.overload(py_pow, jit_options={"error_model": "python"})(lambda x, y: _compiled_pow)


pmax = jitable(pmax)
pmin = jitable(pmin)


# ------------------------------------------------------------------ what compilation costs
def compile_report() -> dict:
    """How the kernels run here, and what compiling (or loading from the cache) cost in this process."""
    out: dict = {"compiled": COMPILED, "reason": REASON or None, "kernels": len(_kernels), "cache": str(CACHE_DIR)}
    if not COMPILED:
        return out
    out["numba"] = _numba.__version__
    hits = misses = 0
    for d in _kernels:
        stats = d.stats
        hits += sum(stats.cache_hits.values())
        misses += sum(stats.cache_misses.values())
    out["signatures_loaded_from_cache"] = hits
    out["signatures_compiled_here"] = misses
    return out


def warm_up(calls: Callable[[], None]) -> float:
    """Seconds that ``calls()`` (one call of each kernel an application needs) takes: the compile on a
    fresh installation, the cache load after that."""
    t0 = time.perf_counter()
    calls()
    return time.perf_counter() - t0
