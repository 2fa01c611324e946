"""Parameters: the declaration of one (:class:`ParamDef`), validation and persistence (pure but for the file).

Each package declares the parameters its code reads in its own ``params.py``, as PX4's module.yaml
sits in its module's folder: ``autopilot/control/params.py`` (the paper's controller, the envelope,
the outputs), ``autopilot/estimation/params.py``, ``autopilot/navigator/params.py``,
``autopilot/commander/params.py``, ``autopilot/logger/params.py`` and this module (the system-wide
ones: SYS_*, the sensor ids ground stations check). ``autopilot/parameters.py`` lists them, in the
order of the PARAM_VALUE index; a :class:`ParamStore` holds what it lists.

Names follow PX4 where PX4 has the parameter (MIS_TAKEOFF_ALT, COM_OF_LOSS_T,
MPC_*, CAL_*_ID, SYS_HITL) so ground stations find what they look for; the
paper's controller lives under ``TRI_``. Names are at most 16 characters
(PARAM_VALUE.param_id). Every value is checked on set: finite, in range,
integral for INT32 parameters, and the gain set it would produce must pass
the paper's gain check. A refused set leaves the old value.

Persistence: only values set by the user (differing from the default; not
a preset's values, which hold for one run) are written, as JSON, atomically (temporary file, fsync, rename), so a crash
never leaves a half-written file.
"""

from __future__ import annotations

import builtins
import contextlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterator, cast

from autopilot.control.gain_check import check_gains
from autopilot.system.storage import write_json_atomic

FLOAT, INT32 = "float", "int32"


@dataclass(frozen=True)
class ParamDef:
    """One parameter as its package declares it; PX4's parameter metadata has the same fields."""

    name: str
    default: float
    minimum: float
    maximum: float
    kind: str = FLOAT
    description: str = ""
    unit: str = ""  # PX4's unit names (m, m/s, deg, s, norm: a fraction, ...); "" where PX4 has none (enumerations)
    reboot: bool = False  # takes effect at the next start
    values: tuple | None = None  # the only values allowed (an enumeration with gaps), None: the range


# --- the system-wide parameters: what ground stations ask for (PX4 SITL values), failure injection
SYSTEM: tuple[ParamDef, ...] = (
    ParamDef("CAL_ACC0_ID", 1310988, 0, 2**31 - 1, INT32, "accelerometer 0 device id (SITL)"),
    ParamDef("CAL_GYRO0_ID", 1310988, 0, 2**31 - 1, INT32, "gyro 0 device id (SITL)"),
    ParamDef("CAL_MAG0_ID", 197388, 0, 2**31 - 1, INT32, "magnetometer 0 device id (SITL)"),
    ParamDef("SYS_HITL", 0, 0, 0, INT32, "hardware in the loop: 0 (this is SITL)"),
    ParamDef("SYS_FAILURE_EN", 0, 0, 1, INT32, "failure injection (MAV_CMD_INJECT_FAILURE): 0 refused, 1 enabled"),
    ParamDef(
        "SYS_FAIL_BAT_LVL",
        2,
        1,
        3,
        INT32,
        "battery 'wrong' failure: the warning level reported (1 low, 2 critical, 3 emergency)",
    ),
)
PARAMS = SYSTEM


# the gains the gain check takes as one set (declared in autopilot/control/params.py)
GAIN_PARAMS = {"TRI_KX": "k_x", "TRI_KV": "k_v", "TRI_KI": "k_i", "TRI_KR": "k_R", "TRI_KOMEGA": "k_Omega"}


class ParamError(ValueError):
    """A refused parameter set; the message says why."""


class _ReadLog(dict):
    """The values dict while :meth:`ParamStore.reads` records: every name looked up is noted."""

    def __init__(self, values: dict[str, float]):
        super().__init__(values)
        self.read: set[str] = set()

    def __getitem__(self, name: str) -> float:
        self.read.add(name)
        return super().__getitem__(name)


class ParamStore:
    """All parameters of one vehicle, in a fixed order (the PARAM_VALUE index): the declarations
    ``autopilot/parameters.py`` assembles.

    Whoever builds something from parameters subscribes (:meth:`subscribe`) and learns of every
    change, whoever made it (a ground station, the vehicle itself, a file); :meth:`reads` tells a
    builder which parameters it read, so it rebuilds exactly when one of those changes."""

    def __init__(
        self,
        mass: float,
        path: Path | None = None,
        overrides: dict[str, float] | None = None,
        on_change: Callable[[str, float], None] | None = None,
    ):
        from autopilot.parameters import declarations  # (it imports the declaring packages, which import this)

        self.defs = list(declarations())
        self.index = {d.name: i for i, d in enumerate(self.defs)}
        self.values = {d.name: float(d.default) for d in self.defs}
        self.user: dict[str, float] = {}  # what set() or the file gave: what is persisted
        self._gain_check_key = None
        self._gain_check = None
        self.mass = mass
        self.path = Path(path) if path is not None else None
        self._listeners: list[Callable[[str, float], None]] = [on_change] if on_change is not None else []
        self.load_warnings: list[str] = []
        if self.path is not None and self.path.exists():
            self._load()
        for name, value in (overrides or {}).items():  # a preset: this run only, not persisted
            self.values[name] = self.validate(name, value)

    # ---------------------------------------------------------------- access
    def __len__(self) -> int:
        return len(self.defs)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def get_int(self, name: str) -> int:
        return int(self.values[name])

    def definition(self, name: str) -> ParamDef:
        return self.defs[self.index[name]]

    def names(self) -> list[str]:
        return [d.name for d in self.defs]

    def gains(self, **replace) -> dict[str, float]:
        g = {key: self.values[name] for name, key in GAIN_PARAMS.items()}
        g.update(replace)
        return g

    # ------------------------------------------------------------ validation
    def validate(self, name: str, value) -> float:
        if name not in self.index:
            raise ParamError(f"unknown parameter {name}")
        d = self.definition(name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParamError(f"{name}: {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ParamError(f"{name}: {v} is not finite")
        if d.kind == INT32 and v != int(v):
            raise ParamError(f"{name}: {v} is not an integer")
        if not (d.minimum <= v <= d.maximum):
            if d.minimum == d.maximum:  # a fixed value (SYS_HITL, the outputs wired to the rotors and servo)
                raise ParamError(f"{name}: {v:g} refused, fixed at {d.minimum:g}: {d.description}")
            raise ParamError(f"{name}: {v:g} out of range [{d.minimum:g}, {d.maximum:g}]")
        if d.values is not None and v not in d.values:
            raise ParamError(f"{name}: {v:g} is not one of {', '.join(str(x) for x in d.values)}")
        if name in GAIN_PARAMS:
            r = check_gains(mass=self.mass, refine=False, **self.gains(**{GAIN_PARAMS[name]: v}))  # type: ignore[arg-type]  # gains() has the five gains only
            if not r.ok:
                raise ParamError(f"{name}={v:g} rejected by the gain check: {r.reason}")
        return v

    def set(self, name: str, value) -> float:
        """Validate and set; persist; returns the stored value. Raises ParamError."""
        v = self.validate(name, value)
        changed = v != self.values[name]
        self.values[name] = v
        if self.user.get(name) != v:
            self.user[name] = v
            self.save()
        if changed:
            for listener in tuple(self._listeners):
                listener(name, v)
        return v

    def subscribe(self, listener: Callable[[str, float], None]) -> None:
        """``listener(name, value)`` after every change of a value, in the order subscribed."""
        self._listeners.append(listener)

    @contextlib.contextmanager
    def reads(self) -> Iterator[builtins.set[str]]:  # (set: the method above, in this class)
        """``with params.reads() as used:`` the names read inside the block (``[]`` and
        :meth:`get_int`), filled when the block ends. Costs nothing outside such a block."""
        used: set[str] = set()
        values, log = self.values, _ReadLog(self.values)
        self.values = log
        try:
            yield used
        finally:
            self.values = values
            values.update(log)  # a set() inside the block lands in the real dict
            used |= log.read

    def gain_check(self):
        """The gain check of the current gains (cached: it runs a numerical search). Its verdict and
        reasons, what arming and loading ask: a grid point that certifies the gains ends the search
        (``refine=False``; gains that fail still get the refined search and its best margin)."""
        key = tuple(self.gains().values())
        if self._gain_check_key != key:
            self._gain_check_key, self._gain_check = key, check_gains(mass=self.mass, refine=False, **self.gains())
        return self._gain_check

    # ----------------------------------------------------------- persistence
    def _load(self) -> None:
        try:
            data = json.loads(cast(Path, self.path).read_text())  # loaded only with a path
            if not isinstance(data, dict):
                raise ValueError("not a JSON object")
        except (OSError, ValueError) as exc:
            self.load_warnings.append(f"{self.path}: unreadable ({exc}); using defaults")
            return
        for name, value in data.items():
            try:
                if name in GAIN_PARAMS:  # checked below as a set
                    d = self.definition(name)
                    v = float(value)
                    if not (math.isfinite(v) and d.minimum <= v <= d.maximum):
                        raise ParamError(f"{name}: {value!r} out of range")
                    self.values[name] = v
                else:
                    self.values[name] = self.validate(name, value)
                self.user[name] = self.values[name]
            except (ParamError, TypeError, ValueError) as exc:
                self.load_warnings.append(f"{self.path}: ignored {name}: {exc}")
        if not self.gain_check().ok:
            self.load_warnings.append(f"{self.path}: stored gains fail the gain check; using the defaults")
            for name in GAIN_PARAMS:
                self.values[name] = float(self.definition(name).default)
                self.user.pop(name, None)

    def save(self) -> None:
        if self.path is None:
            return
        changed = {name: v for name, v in self.user.items() if v != float(self.definition(name).default)}
        write_json_atomic(self.path, changed)
