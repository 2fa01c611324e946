"""The battery: the plant's pack (sitl_plant/battery.py), the commander's estimate and failsafe
(autopilot/commander/battery.py), BATTERY_STATUS over the wire (docs/battery.md)."""

import copy
import dataclasses
import math
import time

import pytest

from trisitl_foundation.airframe import AirframeError, parse_airframe
from trisitl_foundation.hil import battery_reading
from trisitl.headless import SimulatedVehicle

import tomllib

from autopilot.commander import battery as warning
from autopilot.system.events import FailsafeEvent
from autopilot.system.modes import LandedState, Mode
from autopilot.system.params import ParamStore
from sitl_plant.actuators import ActuatorCommand
from sitl_plant.battery import RPM_TO_RAD_S, Battery, BatteryConfig, cell_ocv, endurance, shaft_power
from sitl_plant.bridge import battery_message
from sitl_plant.dynamics import Plant, PlantConfig
from conftest import GOOD_AIRFRAME_TOML
from flight_helpers import take_off

TRIM = (6078.0, 4301.0, 4301.0)  # rpm, the hover trim of docs/flight-model.md


@pytest.fixture(scope="module")
def pack(airframe):
    return airframe.battery


def trim_shaft_power(c_Q):
    return sum(c_Q * w**3 for w in TRIM) * 2.0 * math.pi / 60.0


def test_the_shipped_airframe_has_a_4s_3000_mah_pack(pack):
    assert (pack.cells, pack.capacity, pack.internal_resistance, pack.propulsion_efficiency, pack.avionics_current) == (
        4,
        3.0,
        0.025,
        0.75,
        0.5,
    )


def test_a_bad_battery_table_names_the_key():
    base = tomllib.loads(GOOD_AIRFRAME_TOML)
    good = {
        "cells": 4,
        "capacity_mah": 3000,
        "internal_resistance": 0.02,
        "propulsion_efficiency": 0.7,
        "avionics_current": 0.5,
    }
    assert parse_airframe({**base, "battery": good}, "x.toml").battery.capacity == 3.0
    assert parse_airframe(base, "x.toml").battery is None
    for key, bad in (("cells", 2.5), ("cells", 0), ("propulsion_efficiency", 1.2), ("capacity_mah", -1)):
        with pytest.raises(AirframeError, match=key):
            parse_airframe({**base, "battery": {**good, key: bad}}, "x.toml")


def test_hover_current_at_trim_is_the_shaft_power_over_the_efficiency_at_the_sagged_voltage(airframe, pack):
    """117.5 W of shaft power (tau omega = c_Q w^3 2pi/60 per rotor) / 0.75 = 156.7 W at the terminals of a
    full 16.8 V pack sagging through 25 mOhm: 9.97 A with the avionics' 0.5 A."""
    P = trim_shaft_power(airframe.c_Q)
    assert P == pytest.approx(117.52, abs=0.01)
    assert shaft_power(airframe.c_Q, TRIM[0]) == pytest.approx(airframe.c_Q * TRIM[0] ** 2 * TRIM[0] * RPM_TO_RAD_S)
    b = Battery(BatteryConfig(pack), airframe.c_Q, 0.004)
    b.step(*TRIM)
    i_p = b.current - pack.avionics_current
    assert b.voltage == pytest.approx(4 * 4.20 - 0.025 * b.current, rel=1e-12)
    assert b.voltage * i_p == pytest.approx(P / 0.75, rel=1e-12)  # the power delivered, exactly
    assert b.current == pytest.approx(9.967, abs=0.001)
    assert b.speed_scale == 1.0  # above 3.7 V a cell: the motors reach rotor_speed_max


def test_a_hover_in_flight_draws_the_trim_current(airframe, hover_snapshot):
    v = copy.deepcopy(hover_snapshot)  # the session's take-off (conftest.py), on the default pack
    v.run(1.0)
    b = v.plant.battery
    w = v.plant.actuators.rotor_speeds
    P = sum(shaft_power(airframe.c_Q, x) for x in w) / 0.75
    assert b.voltage * (b.current - 0.5) == pytest.approx(P, rel=1e-9)
    assert sum(shaft_power(airframe.c_Q, x) for x in w) == pytest.approx(trim_shaft_power(airframe.c_Q), rel=0.01)
    assert v.commander.battery.voltage == pytest.approx(b.voltage, abs=0.004)  # mV per cell, 4 cells
    assert v.commander.battery.current == pytest.approx(b.current, abs=0.01)


def test_endurance_is_the_charge_over_a_current_that_rises_as_the_voltage_falls(airframe, pack):
    """Constant power: 9.97 A when full, more as the voltage falls, so the pack lasts less than
    capacity / full-pack current (18.1 min) and more than capacity / empty-pack current."""
    P = trim_shaft_power(airframe.c_Q)
    cfg = BatteryConfig(pack)
    t = endurance(cfg, P, dt=0.5)
    b = Battery(cfg, airframe.c_Q, 0.5)
    b.step(*TRIM)
    full = 3600 * pack.capacity / b.current
    b.soc = 0.0
    b.step(*TRIM)
    empty = 3600 * pack.capacity / b.current
    assert empty < t < full
    assert t / 60 == pytest.approx(16.6, abs=0.1)
    stepped = Battery(cfg, airframe.c_Q, 0.5)  # the model's own step at the trim speeds agrees
    n = 0
    while stepped.soc > 0.0:
        stepped.step(*TRIM)
        n += 1
    assert n * 0.5 == pytest.approx(t, abs=1.0)
    assert endurance(dataclasses.replace(cfg, drain=20.0), P, dt=0.025) == pytest.approx(t / 20, abs=0.1)
    assert endurance(dataclasses.replace(cfg, drain=0.0), P) == math.inf


def test_a_minimum_level_stops_the_draining(airframe, pack):
    b = Battery(BatteryConfig(pack, drain=1000.0, min_level=0.5), airframe.c_Q, 0.1)
    for _ in range(2000):
        b.step(*TRIM)
    assert b.soc == 0.5
    assert b.voltage == pytest.approx(4 * cell_ocv(0.5) - 0.025 * b.current)
    with pytest.raises(ValueError):
        BatteryConfig(pack, min_level=0.6, initial_level=0.5)


def test_a_sagging_battery_lowers_the_rotors_top_speed(airframe, pack):
    """Full throttle on a nearly empty pack: 3.61 V a cell open-circuit (14.44 V), 69 A at 9000 rpm through
    25 mOhm would leave 13.0 V; the motors settle where speed, current and sag agree: 13.2 V, 13.2 / 14.8
    of 9000 rpm (8040 rpm, 80 % of the thrust)."""
    wmax = airframe.actuators.rotor_speed_max
    full = Plant(airframe, PlantConfig(dt=0.004, ground=False, battery=BatteryConfig(pack)))
    tired = Plant(
        airframe, PlantConfig(dt=0.004, ground=False, battery=BatteryConfig(pack, drain=0.0, initial_level=0.05))
    )
    cmd = ActuatorCommand((wmax, wmax, wmax), 0.0)
    for _ in range(100):
        full.step(cmd)
        tired.step(cmd)
    assert full.actuators.w1 == pytest.approx(wmax, rel=1e-4)
    b = tired.battery
    assert b.voltage == pytest.approx(13.22, abs=0.02)
    assert tired.actuators.w1 == pytest.approx(wmax * b.voltage / 14.8, rel=1e-3)
    assert tired.actuators.w1 < 0.9 * wmax


def test_the_estimate_from_the_voltage_alone(airframe):
    p = ParamStore(airframe.mass)
    e = warning.BatteryEstimate()
    e.update(4 * 3.825, 10.0, None, p, armed=False)  # halfway from 3.6 to 4.05 V a cell
    assert e.remaining == pytest.approx(0.5)
    e.update(4 * 3.62, 10.0, None, p, armed=False)
    assert e.remaining == pytest.approx(0.02 / 0.45) and e.warning == warning.EMERGENCY
    m = battery_message(Battery(BatteryConfig(airframe.battery), airframe.c_Q, 0.004))
    v, i, remaining, consumed = battery_reading(m)
    assert (v, i, remaining, consumed) == (pytest.approx(16.8 - 0.0125, abs=0.004), 0.5, 1.0, 0.0)


def hovering_without_a_battery(airframe, **params):
    return take_off(SimulatedVehicle(airframe, plant_config=PlantConfig(dt=0.004), param_overrides=params))


def test_warnings_only_by_default_and_latched_in_the_air(airframe):
    """COM_LOW_BAT_ACT 0 (PX4's default): each level says so once, the vehicle keeps holding; a
    recovering reading (the load gone) does not clear a level in the air."""
    v = hovering_without_a_battery(airframe)
    said = len(v.texts())
    for remaining in (0.14, 0.06, 0.04, 0.5):
        v.commander.battery_report(15.0, 10.0, remaining)
        v.run(0.1)
    assert v.texts()[said:] == [
        "Low battery level, return advised",
        "Critical battery level, landing advised",
        "Emergency battery level, land now",
    ]
    assert v.commander.mode is Mode.HOLD and v.commander.battery.warning == warning.EMERGENCY


def test_a_drained_battery_returns_at_critical_and_lands_at_emergency(airframe):
    """COM_LOW_BAT_ACT 3, a pack at 22 % drained 20 times faster: low during the climb (a warning),
    critical in the hold (Return), emergency on the way (Land); landed, it may not arm again."""
    cfg = PlantConfig(dt=0.004, battery=BatteryConfig(airframe.battery, drain=20.0, initial_level=0.22))
    v = take_off(SimulatedVehicle(airframe, plant_config=cfg, param_overrides={"COM_LOW_BAT_ACT": 3}))
    modes = []
    v.run(15.0, lambda s: modes.append(s.commander.mode) if not modes or modes[-1] is not s.commander.mode else None)
    texts = v.texts()
    battery_texts = [t for t in texts if "battery" in t.lower()]
    assert battery_texts == [
        "Low battery level, return advised",
        "Failsafe: battery critical, returning",
        "Failsafe: battery emergency, landing",
    ]
    assert modes[:3] == [Mode.HOLD, Mode.RTL, Mode.LAND]
    acted = [(e.name, e.action) for _, e in v.events if isinstance(e, FailsafeEvent) and e.kind == "acted"]
    assert acted == [("battery low", "WARN"), ("battery critical", "RTL"), ("battery emergency", "LAND")]
    low = next(t for t, s, text in v.statustexts() if text.startswith("Low battery"))
    assert low < 1.0 + 6.2  # during the climb: 0.22 - 0.15 is 3.4 s at 20 x 10.3 A on 3 Ah
    assert v.plant.on_ground and not v.commander.armed and v.commander.landed is LandedState.ON_GROUND
    result = v.commander.arm()
    assert not result.ok and "battery critically low" in result.reason


@pytest.mark.sitl
def test_battery_status_over_the_wire(tmp_path):
    """The plant's pack at the ground station: BATTERY_STATUS (voltage per cell, current, remaining,
    charge state) and SYS_STATUS's battery fields, at a rate set with SET_MESSAGE_INTERVAL."""
    from gcs_scripts.vehicle import mavlink
    from sitl_helpers import SitlPair

    with SitlPair(tmp_path, extra_args=["--battery-capacity", "5000"]) as pair:
        v = pair.vehicle
        ack = v.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, 100_000)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        got = []
        t_end = time.monotonic() + 20
        while len(got) < 5 and time.monotonic() < t_end:
            m = v.recv("BATTERY_STATUS", 1.0)
            if m is not None:
                got.append(m)
        assert len(got) == 5
        m = got[-1]
        cells = [c for c in m.voltages if c != 65535]
        assert len(cells) == 4 and all(4190 <= c <= 4200 for c in cells)  # full, 0.5 A of avionics: 3 mV of sag
        assert m.current_battery == 50 and m.battery_remaining == 100
        assert m.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
        st = v.wait("SYS_STATUS")
        assert st.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        assert st.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        assert 16760 <= st.voltage_battery <= 16800 and st.current_battery == 50 and st.battery_remaining == 100


def test_the_plant_options_make_the_battery_and_pass_through_trisitl_run(airframe):
    import argparse

    from sitl_plant.bridge import add_arguments, battery_config
    from trisitl import launcher

    p = argparse.ArgumentParser()
    add_arguments(p)
    cfg = battery_config(
        airframe,
        p.parse_args(
            ["--battery-capacity", "5000", "--battery-cells", "6", "--battery-drain", "20", "--battery-min-pct", "50"]
        ),
    )
    assert (cfg.spec.capacity, cfg.spec.cells, cfg.drain, cfg.min_level) == (5.0, 6, 20.0, 0.5)
    assert cfg.spec.internal_resistance == airframe.battery.internal_resistance  # the rest: the airframe's
    assert battery_config(airframe, p.parse_args([])) == BatteryConfig(airframe.battery)
    assert battery_config(airframe, p.parse_args(["--no-battery"])) is None
    plant, _ = launcher.commands(launcher.build_args(["--battery-drain", "20", "--battery-min-pct", "50"]))
    assert battery_config(airframe, p.parse_args(plant[plant.index("plant") + 1 :])) == BatteryConfig(
        airframe.battery, 20.0, 0.5
    )


def test_the_user_may_leave_a_battery_landing_and_the_next_level_lands_again(airframe):
    v = hovering_without_a_battery(airframe, COM_LOW_BAT_ACT=2)
    v.commander.battery_report(15.0, 10.0, 0.06)
    v.run(0.1)
    assert v.commander.mode is Mode.LAND and v.commander.failsafe == "battery critical"
    assert v.commander.set_mode(Mode.HOLD).ok
    v.run(0.5)
    assert v.commander.mode is Mode.HOLD  # the critical level does not take it back
    v.commander.battery_report(15.0, 10.0, 0.04)
    v.run(0.1)
    assert v.commander.mode is Mode.LAND and "Failsafe: battery emergency, landing" in v.texts()


@pytest.mark.sitl
def test_a_drained_battery_lands_the_vehicle_over_the_wire(tmp_path):
    """`trisitl run --battery-drain 40 --param COM_LOW_BAT_ACT=2`: the pack hovers 25 s; low warns,
    critical lands, the ground station hears each level and may not arm again."""
    from gcs_scripts.vehicle import mavlink
    from sitl_helpers import SitlPair

    with SitlPair(tmp_path, params={"COM_LOW_BAT_ACT": 2}, extra_args=["--battery-drain", "40"]) as pair:
        v = pair.vehicle
        v.wait_healthy(timeout=60)
        v.arm()
        v.takeoff()
        v.wait_landed_state(mavlink.MAV_LANDED_STATE_IN_AIR, timeout=30)
        v.wait("STATUSTEXT", lambda m: m.text.startswith("Failsafe: battery critical"), timeout=120)
        v.wait_mode("LAND", timeout=10)
        v.wait_disarmed(timeout=120)
        texts = [t for t in v.statustexts if "battery" in t.lower()]
        assert texts[:2] == ["Low battery level, return advised", "Failsafe: battery critical, landing"], texts
        b = v.wait("BATTERY_STATUS", timeout=30)
        assert b.charge_state in (mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL, mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY)
        ack = v.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, check=False)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        v.pump(0.5)
        assert any(t.startswith("Arming denied: battery critically low") for t in v.statustexts)
