"""SENS_BAR_AUTOCAL (autopilot/estimation/baro_calibration.py): the barometer's offset calibrated against the GNSS
altitude as PX4's sensors module does it, once per start on the ground, stored in CAL_BARO0_OFF, and the
EKF told (as EKF2 resets its baro bias on a new calibration), on the in-process vehicle with the EKF and a
barometer that reads 115 Pa low (10.04 m high at 488 m)."""

import dataclasses
import math

import pytest

from sitl_plant.sensors import OFF
from trisitl_foundation.atmosphere import isa_altitude, isa_pressure
from trisitl.headless import SimulatedVehicle

from autopilot.estimation.baro_calibration import BaroCalibration
from autopilot.estimation.ekf import HGT_REF_BARO, HGT_REF_GPS, Ekf, EkfConfig
from autopilot.system.params import ParamStore
from flight_helpers import take_off
from trisitl_foundation.earth import MAG_FIELD_ZURICH_NED
from trisitl_foundation.geodesy import LocalFrame

BIAS_PA = -115.0  # the plant's baro offset (Pa): it reads this much below the true pressure, 10.04 m high
BIASED = dataclasses.replace(OFF, name="biased baro", baro_offset=BIAS_PA)  # ideal sensors but that offset


def _vehicle(airframe, autocal: int, height_reference: int = HGT_REF_GPS) -> SimulatedVehicle:
    return SimulatedVehicle(
        airframe,
        estimator="ekf",
        sensor_noise=BIASED,
        param_overrides={"SENS_BAR_AUTOCAL": autocal, "EKF2_HGT_REF": height_reference},
    )


def _errors(v: SimulatedVehicle) -> tuple[float, float]:
    """(the baro's altitude less the truth, the EKF's altitude less the truth), m."""
    truth = v.frame.to_geodetic(v.plant.px, v.plant.py, v.plant.pz)[2]
    m = v.stack.last_sample
    return v.stack.baro_reading(m)[1] - truth, v.commander.estimate.alt - truth


@pytest.mark.parametrize("height_reference", [HGT_REF_GPS, HGT_REF_BARO])
def test_the_offset_is_calibrated_on_the_ground_and_the_ekf_height_does_not_step(airframe, height_reference):
    v = _vehicle(airframe, 1, height_reference)
    worst = 0.0
    for _ in range(40):  # 8 s on the ground, the EKF's height error watched through the calibration
        v.run(0.2)
        if v.commander.estimate is not None:
            worst = max(worst, abs(_errors(v)[1]))
    assert v.stack.baro_cal.done
    assert v.params["CAL_BARO0_OFF"] == pytest.approx(BIAS_PA, abs=1.2)  # 0.1 m of altitude is 1.1 Pa here
    assert v.params["SENS_BAR_AUTOCAL"] == 1  # an enable, not a request: it stays
    baro_error, height_error = _errors(v)
    assert abs(baro_error) < 0.1 and worst < 0.05  # the baro on the GNSS altitude; the height never stepped
    take_off(v)  # and flies on it: at MIS_TAKEOFF_ALT the height is the truth's
    assert abs(_errors(v)[0]) < 0.1 and abs(_errors(v)[1]) < 0.05


def test_without_autocal_the_baro_keeps_its_offset(airframe):
    """Before: the baro reads 10.04 m high for the whole flight; the EKF's height is right all the same (its baro
    offset is taken from the first GPS height), so what the calibration changes is the baro's altitude."""
    v = _vehicle(airframe, 0)
    v.run(8.0)
    assert not v.stack.baro_cal.done and v.params["CAL_BARO0_OFF"] == 0.0
    baro_error, height_error = _errors(v)
    assert baro_error == pytest.approx(isa_altitude(isa_pressure(488.0) + BIAS_PA) - 488.0, abs=0.05)
    assert baro_error == pytest.approx(10.04, abs=0.01) and abs(height_error) < 0.05
    take_off(v)
    assert _errors(v)[0] == pytest.approx(10.04, abs=0.02) and abs(_errors(v)[1]) < 0.05


def _ekf_step(height_reference: int, reset: bool) -> tuple[float, int]:
    """An EKF at rest, ideal sensors; at 10 s the baro's altitude steps down 10.3 m (a calibration), told to the
    filter (``reset``) or not; the largest height error (m) from then to 30 s, and the baro fusions rejected."""
    frame = LocalFrame((47.397742, 8.545594, 488.0))
    ekf = Ekf(EkfConfig(height_reference=height_reference, gps_delay=0.0, mag_field_ned=MAG_FIELD_ZURICH_NED))
    lat, lon, alt = frame.to_geodetic(0.0, 0.0, 0.0)
    worst, dt = 0.0, 0.02
    for k in range(int(30.0 / dt)):
        t = k * dt
        if k == int(10.0 / dt) and reset:
            ekf.baro_reset()
        ekf.update_imu(t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
        ekf.update_mag(t, MAG_FIELD_ZURICH_NED)
        ekf.update_baro(t, 955.0, alt + (10.3 if t < 10.0 else 0.0))
        if k % 5 == 0:
            ekf.update_gps(t, lat, lon, alt, (0.0, 0.0, 0.0), 3, 0.3, 0.4)
        ekf.flush()
        if t >= 10.0:
            worst = max(worst, abs(ekf.p[2]))
    return worst, ekf.rejected["baro"]


def test_the_ekf_reset_is_what_keeps_the_step_out_of_the_height():
    for reference in (HGT_REF_GPS, HGT_REF_BARO):  # told: nothing moves, the baro fused on
        worst, rejected = _ekf_step(reference, reset=True)
        assert worst < 0.01 and rejected == 0
    for reference in (HGT_REF_GPS, HGT_REF_BARO):  # not told: the baro is lost
        worst, rejected = _ekf_step(reference, reset=False)
        assert worst < 0.01 and rejected > 400  # every fusion after the step (25 Hz for 20 s) fails the gate


def _cal(**params) -> tuple[BaroCalibration, ParamStore]:
    p = ParamStore(1.0, overrides=params)
    return BaroCalibration(p), p


def _feed(cal: BaroCalibration, seconds: float, alt_gnss=lambda t: 488.0, epv=0.4, on_ground=True, t0=0.0):
    """10 Hz: a baro reading 10.3 m high, a GNSS fix; the offset when the calibration finished, else None."""
    for k in range(int(seconds * 10)):
        t = t0 + k * 0.1
        cal.correct((isa_pressure(488.0) + BIAS_PA) * 0.01)
        done = cal.gnss(t, alt_gnss(t), epv, 3, on_ground)
        if done is not None:
            return done, t
    return None, None


def test_the_calibration_runs_once_on_a_steady_good_fix_on_the_ground():
    cal, p = _cal()
    offset, t = _feed(cal, 5.0)
    assert offset == pytest.approx(BIAS_PA, abs=0.01) and t == pytest.approx(2.0, abs=0.11)  # after the 2 s window
    assert p["CAL_BARO0_OFF"] == offset and _feed(cal, 5.0)[0] is None  # once per start
    assert cal.correct((isa_pressure(488.0) + BIAS_PA) * 0.01)[1] == pytest.approx(488.0, abs=0.01)
    for refused in ({"on_ground": False}, {"epv": 8.5}, {"epv": None}):
        assert _feed(_cal()[0], 10.0, **refused)[0] is None
    assert _feed(_cal(SENS_BAR_AUTOCAL=0)[0], 10.0)[0] is None
    assert _feed(_cal(SENS_BAR_AUTOCAL=2)[0], 10.0)[0] is None  # bit 1 alone: thrust compensation, not this
    # a GNSS altitude jumping 6 m every second is not steady: the window starts again each time
    assert _feed(_cal()[0], 10.0, alt_gnss=lambda t: 488.0 + 6.0 * (int(t) % 2))[0] is None
    # a stored offset is the starting point: the next start finds the rest
    cal, p = _cal(CAL_BARO0_OFF=-1000.0)
    assert _feed(cal, 5.0)[0] == pytest.approx(BIAS_PA, abs=0.01)
    assert math.isfinite(p["CAL_BARO0_OFF"])


def test_a_calibrated_offset_is_announced_to_every_link_and_a_param_set_answered_then_announced():
    """PX4's parameter manager sends the values that changed: a ground station's copy of CAL_BARO0_OFF follows
    the calibration, and a PARAM_SET's change goes to every link after the reply to its sender.
    ParamsProtocol.changed is what the node calls on every change."""
    from trisitl_foundation.mavlink_io import mavlink

    from autopilot.mavlink.params_protocol import ParamsProtocol

    broadcast, replies = [], []

    class Links:
        def route(self, *a, **k):
            pass

        def reply(self, peer, m):
            replies.append(m)

        def say_to(self, peer, sev, text):
            replies.append(text)

        def broadcast(self, m):
            broadcast.append(m)

    params = ParamStore(1.0)
    proto = ParamsProtocol(params, Links(), lambda t: None)
    params.subscribe(lambda name, value: proto.changed(name))
    cal = BaroCalibration(params)
    offset, _ = _feed(cal, 5.0)
    assert [(m.param_id, m.param_value) for m in broadcast] == [("CAL_BARO0_OFF", pytest.approx(offset))]
    broadcast.clear()
    proto.on_set(mavlink.MAVLink_param_set_message(1, 1, b"CAL_BARO0_OFF", 0.0, mavlink.MAV_PARAM_TYPE_REAL32), None)
    assert replies[-1].param_value == 0.0  # the PARAM_SET's own answer, to its sender
    assert [(m.param_id, m.param_value) for m in broadcast] == [("CAL_BARO0_OFF", 0.0)]  # then to every link
