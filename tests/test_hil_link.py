"""The autopilot's end of the HIL link, in process (no sockets): pairing, time checks, re-sent steps,
new plant sessions and the plant-silent reports (autopilot/mavlink/hil_link.py, docs/sitl.md "Pairing").

The over-the-wire behaviour (hostile senders, plant restarts, loss) is in tests/test_hil_link_sitl.py."""

import time

import pytest

from trisitl_foundation.airframe import load_airframe
from trisitl_foundation.mavlink_io import mavlink

from autopilot.estimation.estimator import GroundTruthEstimator
from autopilot.flight_stack import FlightStack
from autopilot.mavlink.hil_link import LINK_LOST, NEW_SESSION_AFTER, PLANT_SENSORS, HilLink
from autopilot.mavlink.telemetry import Telemetry
from autopilot.system.params import ParamStore
from sitl_plant.bridge import PlantCore

PLANT = ("127.0.0.1", 4560)
STRANGER = ("127.0.0.1", 40000)


class FakeLink:
    """The plant UdpLink's surface HilLink uses: one queued datagram per poll, sends recorded."""

    def __init__(self):
        self.remote = PLANT
        self.queue = []
        self.sent = []
        self.mav = mavlink.MAVLink(None, 1, 1)
        self.latest_raw = {}

    def poll(self, now=None, limit=0):
        return self.queue.pop(0) if self.queue else []

    def send(self, msg, addr=None):
        buf = msg.pack(self.mav)
        self.sent.append(buf)
        return buf

    def send_bytes(self, buf, addr=None):
        self.sent.append(buf)


class Rig:
    def __init__(self):
        af = load_airframe(None)
        self.core = PlantCore(af)
        self.stack = FlightStack(af, ParamStore(af.mass), GroundTruthEstimator())
        self.fc = self.stack.commander
        self.telemetry = Telemetry(self.stack, 1)
        self.link = FakeLink()
        self.broadcasts = []
        self.logs = []
        self.after = []
        self.hil = HilLink(
            self.link,
            self.stack,
            af,
            None,
            self.after.append,
            self.broadcasts.append,
            self.telemetry.status.heartbeat,
            lambda: None,
            self.logs.append,
            self.telemetry.status.sys_status,
        )

    def datagram(self, addr=PLANT, dt_usec=0):
        """The plant's current step as HilLink receives it (``dt_usec``: its stamps moved)."""
        msgs = self.core.messages()
        for m in msgs:
            m.time_usec += dt_usec
        return [(m, addr) for m in msgs]

    def feed(self, datagram):
        self.link.queue.append(datagram)
        assert self.hil.service()

    def split(self, addr=PLANT):
        """The plant's current step as our plant sends it: the sample, then its truth alone."""
        msgs = [(m, addr) for m in self.core.messages()]
        truth = [x for x in msgs if x[0].get_type() == "HIL_STATE_QUATERNION"]
        return [x for x in msgs if x not in truth], truth

    def steps(self, n):
        for _ in range(n):
            self.feed(self.datagram())
            self.core.advance()

    def texts(self):
        return [e.text for e in self.fc.events.drain() if hasattr(e, "text")]


@pytest.fixture
def rig():
    return Rig()


def test_only_the_plant_is_heard_and_time_off_the_clock_is_refused(rig):
    rig.steps(10)
    t_ap, n_sent, n_after = rig.fc.time, len(rig.link.sent), len(rig.after)
    rig.feed(rig.datagram(STRANGER))  # someone else's HIL_SENSOR: not flown, not answered
    rig.feed(rig.datagram(dt_usec=1000 * 1_000_000))  # the plant's address, +1000 s: refused
    rig.feed(rig.datagram(dt_usec=-400_000))  # backward: refused
    assert (len(rig.link.sent), len(rig.after), rig.fc.time) == (n_sent, n_after, t_ap)
    assert (rig.hil.foreign, rig.hil.time_jumps, rig.hil.sessions) == (1, 2, 1)
    rig.steps(1)  # the next step of the plant's own clock flies
    assert rig.fc.time == pytest.approx(t_ap + 0.004) and len(rig.after) == n_after + 1
    assert any("HIL link: 0 resent, 0 time jumps, 1 foreign" in t for t in rig.texts())  # the first at once
    rig.hil._reported = (time.monotonic() - 11.0, rig.hil._reported[1])  # 11 s later: the rest
    rig.hil.silent()
    assert any("HIL link: 0 resent, 2 time jumps, 1 foreign" in t for t in rig.texts())


def test_a_re_sent_step_gets_the_same_answer_and_is_not_flown_twice(rig):
    rig.steps(5)
    dup = rig.datagram()  # the step after the last one flown ...
    rig.feed(dup)
    answer, n_after = rig.link.sent[-1], len(rig.after)
    rig.feed(rig.datagram())  # ... and the plant sends it again: our answer was lost
    assert rig.link.sent[-2:] == [answer, answer] and len(rig.after) == n_after
    assert rig.hil.repeats == 1 and rig.hil.time_jumps == 0


def test_ground_truth_flies_a_sample_with_its_truth_that_comes_after_it(rig):
    """Our plant sends the truth in a datagram of its own after the sample: the ground-truth estimator answers
    once it has come (a re-sent sample meanwhile is not answered), with the estimate of that very truth."""
    rig.hil.truth_first = True
    rig.steps(3)  # one datagram each (an old plant): flown at once
    for k in range(3):
        sample, truth = rig.split()
        n = len(rig.link.sent)
        rig.feed(sample)
        t = truth[0][0].time_usec * 1e-6
        if k == 0:  # the first truth alone is yet to come: flown at once, on the last truth
            assert len(rig.link.sent) == n + 1 and rig.fc.estimate.time == pytest.approx(t - 0.004)
            rig.feed(truth)
        else:
            assert len(rig.link.sent) == n  # waiting for its truth
            rig.feed(sample)  # the plant re-sends the step: still waiting, nothing answered twice
            assert len(rig.link.sent) == n and rig.hil.repeats == 0
            rig.feed(truth)
            assert len(rig.link.sent) == n + 1
            assert rig.fc.estimate.time == pytest.approx(t) and rig.fc.time == pytest.approx(t)  # flown with it
        rig.core.advance()
    # a plant that stops sending the truth: the next sample flies the one left waiting, then on at once
    sample, _ = rig.split()
    rig.feed(sample)
    rig.core.advance()
    n = len(rig.link.sent)
    rig.feed(rig.split()[0])
    assert len(rig.link.sent) == n + 2 and not rig.hil._truth_separate
    assert rig.hil.time_jumps == rig.hil.foreign == 0


def test_the_ekf_answers_the_sample_and_takes_the_truth_after(rig):
    rig.steps(2)
    sample, truth = rig.split()
    n = len(rig.link.sent)
    rig.feed(sample)
    assert len(rig.link.sent) == n + 1  # answered at once (truth_first is off)
    rig.feed(truth)  # the truth alone (decoded here: the rig's link decodes everything): taken, not foreign
    assert len(rig.link.sent) == n + 1 and rig.hil.foreign == 0 and rig.hil.truth() is truth[0][0]


def test_a_new_plant_session_disarms_resets_and_keeps_the_autopilot_clock(rig):
    rig.steps(20)
    assert rig.fc.arm().ok and rig.fc.home is not None
    rig.texts()
    t_ap = rig.fc.time
    rig.core = PlantCore(rig.core.af)  # a restarted plant: its clock starts again at EPOCH_USEC
    for _ in range(NEW_SESSION_AFTER - 1):
        rig.steps(1)
        assert rig.fc.armed and rig.fc.time == t_ap  # refused until the new clock has held
    rig.steps(1)
    assert rig.hil.sessions == 2 and not rig.fc.armed
    assert rig.fc.time == pytest.approx(t_ap + 0.004)  # our time goes on from where it was
    texts = rig.texts()
    assert any("Disarmed (simulator restarted)" in t for t in texts)
    assert any("Simulator restarted: disarmed, estimator and home reset" in t for t in texts)
    assert texts[-1] == "Home position set"  # again, from the new session's first estimate
    rig.steps(20)  # the new session flies on: home again, ready to arm
    assert rig.fc.time == pytest.approx(t_ap + 0.084) and rig.fc.home is not None
    answer = mavlink.MAVLink(None, 0, 0).parse_char(bytearray(rig.link.sent[-1]))
    assert answer.time_usec == rig.core.time_usec - rig.core.dt_us  # stamped with the plant's own clock
    assert rig.fc.arm().ok


def test_silent_plant_reports_on_the_wall_clock_and_arming_is_refused(rig):
    rig.steps(20)
    hil = rig.hil
    hil._last_sensor_wall = time.monotonic() - 3.0  # as if the plant had been silent for 3 s
    hil.silent()
    hb, status = rig.broadcasts[0], rig.broadcasts[-1]
    assert hb.get_type() == "HEARTBEAT" and hb.system_status == mavlink.MAV_STATE_CRITICAL
    assert status.get_type() == "SYS_STATUS"
    assert status.onboard_control_sensors_present & PLANT_SENSORS == PLANT_SENSORS
    assert status.onboard_control_sensors_health & PLANT_SENSORS == 0
    assert rig.link.sent[-1][7] == mavlink.MAVLINK_MSG_ID_HEARTBEAT  # greeted the plant (a restarted one)
    result = rig.fc.arm()
    assert not result.ok and LINK_LOST in result.reason
    assert any("Simulator silent" in t for t in rig.texts())
    rig.steps(1)  # the plant is back
    assert rig.fc.sensor_link_problem is None and any("Simulator back" in t for t in rig.texts())
    assert rig.fc.arm().ok


def test_a_locked_plant_ahead_of_us_is_followed_after_a_few_re_sends(rig):
    """Samples lost before the plant locked on to us (a backlog that overflowed our socket while we started):
    it waits ahead, re-sending one step; a few of those and its clock is the clock."""
    rig.steps(10)
    for _ in range(250):
        rig.core.advance()
    ahead = rig.core.time_usec
    n_sent = len(rig.link.sent)
    for k in range(NEW_SESSION_AFTER):
        rig.feed(rig.datagram())  # the same step each time
        assert len(rig.link.sent) == n_sent + (k == NEW_SESSION_AFTER - 1)
    answer = mavlink.MAVLink(None, 0, 0).parse_char(bytearray(rig.link.sent[-1]))
    assert answer.time_usec == ahead and rig.hil.sessions == 2
    assert any("Simulator clock jumped 1.0 s" in t for t in rig.texts())
