"""The parameter declarations: each package's ``params.py`` declares what its code reads, and
``autopilot/parameters.py`` assembles them; every parameter is declared exactly once, with the metadata
PX4's parameter files have (a description, a unit where the value has one), and a consistent range."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from autopilot import parameters
from autopilot.system.params import FLOAT, INT32, ParamStore

ROOT = Path(__file__).resolve().parents[1]
# PX4's unit names as these parameters use them ("norm": a fraction of a whole); "1/s", "1/s^2", "1/s^3"
# and "m s": the paper's gains per unit mass or inertia and the integrator's bound
UNITS = {"m", "m/s", "m/s^2", "m/s^3", "deg", "deg/s", "s", "ms", "us", "Hz", "V", "Pa", "norm"}
UNITS |= {"1/s", "1/s^2", "1/s^3", "m s", "gauss"}
# noise densities and random walks (the EKF's IMU)
UNITS |= {"rad/s/sqrt(Hz)", "m/s^2/sqrt(Hz)", "rad/s^2/sqrt(Hz)", "m/s^3/sqrt(Hz)"}


def test_every_declaration_file_is_listed_and_every_listed_module_is_one():
    files = {p.relative_to(ROOT).as_posix() for p in (ROOT / "autopilot").rglob("params.py")}
    listed = {Path(str(m.__file__)).resolve().relative_to(ROOT).as_posix() for m in parameters.DECLARING}
    assert files == listed


def test_every_parameter_is_declared_once_and_listed_once():
    declared = [d.name for m in parameters.DECLARING for d in m.PARAMS]
    assert len(declared) == len(set(declared))
    listed = [d.name for d in parameters.declarations()]
    assert sorted(listed) == sorted(declared)
    owners = [[m for m in parameters.DECLARING if set(group) <= set(m.PARAMS)] for group in parameters.GROUPS]
    assert all(len(o) == 1 for o in owners)  # every group is one module's


def test_the_store_holds_the_declarations_in_their_order():
    store = ParamStore(1.0)
    assert store.defs == list(parameters.declarations())
    assert store.names()[:2] == ["TRI_KX", "TRI_KV"]
    # the EKF's noise came last: the indices before it are those ground stations knew before it
    noise = [d.name for d in parameters.estimation.NOISE]
    assert store.names()[-len(noise) - 1 :] == ["PWM_MAIN_FAIL8", *noise]


def test_a_group_left_out_or_listed_twice_is_refused(monkeypatch):
    for groups in (parameters.GROUPS[:-1], (*parameters.GROUPS, parameters.control.ENVELOPE)):
        monkeypatch.setattr(parameters, "GROUPS", groups)
        parameters.declarations.cache_clear()
        with pytest.raises(RuntimeError, match="GROUPS and the declaring modules"):
            parameters.declarations()
    monkeypatch.undo()
    parameters.declarations.cache_clear()
    assert len(parameters.declarations()) == len(ParamStore(1.0))


def _problems(d) -> list[str]:
    bad = []
    if len(d.name) > 16:
        bad.append("name longer than PARAM_VALUE.param_id's 16 characters")
    if not d.description.strip():
        bad.append("no description")
    if d.kind not in (FLOAT, INT32):
        bad.append(f"kind {d.kind!r}")
    if d.kind == FLOAT and d.unit not in UNITS:  # a float has a unit
        bad.append(f"unit {d.unit!r}")
    if d.kind == INT32 and d.unit not in UNITS | {""}:  # an integer may be an enumeration, bitmask, id, count
        bad.append(f"unit {d.unit!r}")
    if d.kind == INT32 and not all(float(x) == int(x) for x in (d.default, d.minimum, d.maximum)):
        bad.append("an INT32 with a fractional default or bound")
    if not (math.isfinite(d.default) and d.minimum <= d.default <= d.maximum):
        bad.append(f"default {d.default} outside [{d.minimum}, {d.maximum}]")
    if d.values is not None and d.default not in d.values:
        bad.append(f"default {d.default} not one of {d.values}")
    return bad


def test_every_declaration_is_complete_and_consistent():
    bad = {d.name: p for d in parameters.declarations() if (p := _problems(d))}
    assert not bad, bad


def test_the_check_sees_an_incomplete_declaration():
    d = parameters.declarations()[0]
    assert _problems(d) == []
    assert _problems(dataclasses.replace(d, description="", unit="")) == ["no description", "unit ''"]
    assert _problems(dataclasses.replace(d, name="XYZ_A_VERY_LONG_NAME", default=1e3)) == [
        "name longer than PARAM_VALUE.param_id's 16 characters",
        "default 1000.0 outside [0.01, 100.0]",
    ]
