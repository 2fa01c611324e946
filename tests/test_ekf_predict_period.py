"""EKF2_PREDICT_US (autopilot/estimation/ekf_core.py): the covariance prediction once per filter period (PX4's 10 ms),
over the IMU samples in it, while the nominal state is predicted at every sample. In-process: the whole vehicle
on the EKF and the plant's default sensor models, seeded (about 2 s)."""

import numpy as np
import pytest

from autopilot.estimation.ekf import Ekf, EkfConfig, ekf_from_params
from autopilot.system.params import ParamStore
from trisitl_foundation.airframe import load_airframe
from trisitl.headless import SimulatedVehicle


def hover(predict_us: int, seconds: float = 10.0):
    """A takeoff to the default 2.5 m and a hover; the vehicle, how many IMU samples each covariance
    prediction of the last ``seconds`` spanned (in order), and the number of IMU samples in them."""
    v = SimulatedVehicle(
        load_airframe(),
        estimator="ekf",
        sensor_noise="default",
        seed=3,
        param_overrides={"EKF2_PREDICT_US": predict_us},
    )
    v.run(2.0)
    assert v.commander.arm().ok and v.commander.nav_commands.takeoff().ok
    v.run(10.0)
    core = v.estimator.core
    spans = []
    propagate = core.propagate

    def counted():
        spans.append(core.pending[8])
        propagate()

    core.propagate = counted
    v.run(seconds)
    return v, spans, round(seconds / 0.004)


def test_the_parameter_sets_the_filter_period():
    params = ParamStore(1.0)
    assert params.get_int("EKF2_PREDICT_US") == 10000  # PX4's default
    assert ekf_from_params(params).cfg.predict_period == pytest.approx(0.01)
    params.set("EKF2_PREDICT_US", 4000)
    assert ekf_from_params(params).cfg.predict_period == pytest.approx(0.004)
    assert EkfConfig().predict_period == pytest.approx(0.01)


def test_one_prediction_per_period_and_the_same_estimate():
    """At 250 Hz, 10 ms is three samples: a third of the predictions of a filter predicting at every
    sample (4000 us), plus the ones the fusions ask for between (P read at a mag, baro or GPS update:
    25 + 25 + 10 a second). The flights agree: attitude within 0.05 deg, position within 5 mm, the
    covariance within 10 % on every state's sigma."""
    fast, fast_spans, samples = hover(4000)
    slow, spans, _ = hover(10000)
    assert len(fast_spans) == samples and set(fast_spans) == {1}  # every sample
    assert sum(spans) in (samples - 2, samples - 1, samples)  # every sample in one prediction (some still pending)
    assert max(spans) == 3  # never more than the period
    shorter = sum(1 for n in spans if n < 3)  # cut short by an update reading P
    assert shorter <= (25 + 25 + 10) * 10
    assert len(spans) <= samples / 3 + shorter + 1
    a, b = fast.estimator, slow.estimator
    assert np.max(np.abs(a.p - b.p)) < 0.005
    qa, qb = np.array(a.q), np.array(b.q)
    angle = 2.0 * np.degrees(np.arccos(min(1.0, abs(float(qa @ qb)))))
    assert angle < 0.05
    sa, sb = a.std(), b.std()
    assert np.all(np.abs(sb / sa - 1.0) < 0.10), sb / sa
    # and the vehicles flew the same hover: the truth within 5 mm of each other
    assert np.max(np.abs(np.array(fast.plant.state.position) - np.array(slow.plant.state.position))) < 0.005


def test_reading_P_makes_the_pending_prediction():
    """An update (or anyone reading P) between two periods gets the covariance of now: the samples so far,
    predicted as one step."""
    ekf = Ekf(EkfConfig(mag_field_ned=(0.2, 0.0, 0.4)))
    ekf.initialize(0.0, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 47.0, 8.0, 500.0)
    before = ekf.P.copy()
    ekf.update_imu(0.004, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
    ekf.flush()  # one sample of three: nothing made yet
    assert ekf.core.pending is not None and ekf.core.pending[8] == 1
    P = ekf.P  # made now, over the one sample
    assert ekf.core.pending is None
    assert np.all(np.diag(P)[3:6] > np.diag(before)[3:6])  # the velocity grew by the accelerometer's noise
    for k in (2, 3, 4):
        ekf.update_imu(0.004 * k, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
        ekf.flush()
    assert ekf.core.pending is None  # the third sample since: made at the flush
