"""The telemetry streams' schedule (autopilot/mavlink/telemetry.py ``Streams``): each stream in its own phase of
its interval, on the plant clock. ``due`` keeps a heap of the next times; these tests hold it to the plain
definition, a look at every stream at every step."""

from __future__ import annotations

import math

from autopilot.mavlink.telemetry import DEFAULT_RATES, Streams, stream_phase


class ScanEveryStream:
    """The definition: at each step every stream is looked at; a due stream's next time is one interval on,
    or, when it is behind (a start, a gap), the first time after ``t`` in its own phase."""

    def __init__(self, rates_hz):
        self.interval = {name: 1.0 / hz for name, hz in rates_hz.items()}
        self.next_due = {name: stream_phase(name, iv) for name, iv in self.interval.items()}

    def set_interval(self, name, interval_s):
        if interval_s is None:
            self.interval.pop(name, None)
        else:
            self.interval[name] = interval_s
        self.next_due[name] = 0.0

    def due(self, t):
        out = []
        for name, iv in self.interval.items():
            if t + 1e-9 >= self.next_due[name]:
                out.append(name)
                nd = self.next_due[name] + iv
                if nd <= t:
                    nd += (math.floor((t - nd) / iv) + 1) * iv
                self.next_due[name] = nd
        return out


def test_the_schedule_is_a_look_at_every_stream_every_step():
    """Every link's default streams over 12 simulated s at 250 Hz, with a gap of 0.5 s (a plant that paused),
    a stream stopped, one changed, one added and one set back to its default on the way: the same streams at
    the same steps, in the same order."""
    for rates in DEFAULT_RATES.values():
        s, ref = Streams(rates), ScanEveryStream(rates)
        changes = {
            500: ("ATTITUDE", 50_000),
            900: ("HEARTBEAT", -1),
            1300: ("HIGHRES_IMU", 10_000),
            1700: ("ATTITUDE", 0),
            2100: ("HEARTBEAT", 0),
        }
        sent = 0
        for k in range(3000):
            if k in changes:
                name, us = changes[k]
                s.set_interval(name, us)
                default = 1.0 / rates[name] if name in rates else None
                ref.set_interval(
                    name, None if us < 0 or (us == 0 and default is None) else default if us == 0 else us * 1e-6
                )
            if 1000 <= k < 1125:  # no samples for 0.5 s: each stream resumes in its phase, once
                continue
            t = k * 0.004
            got = s.due(t)
            assert got == ref.due(t), (k, t)
            sent += len(got)
        # the schedule did send: about 83 or 153 messages a simulated second (GCS, API link), the view link's
        # HEARTBEAT and what the changes add (ATTITUDE for 4.8 s, HIGHRES_IMU for 6.8 s)
        assert sent > (700 if rates == {"HEARTBEAT": 1} else 1000)


def test_a_stream_keeps_its_rate_and_phase():
    """At 250 Hz a 50 Hz stream is due every fifth step, a 4 Hz one at its CRC-32 phase and every 0.25 s."""
    s = Streams({"ATTITUDE": 50.0, "GLOBAL_POSITION_INT": 4.0})
    steps = {"ATTITUDE": [], "GLOBAL_POSITION_INT": []}
    for k in range(500):
        for name in s.due(k * 0.004):
            steps[name].append(k)
    assert len(steps["ATTITUDE"]) == 100 and {b - a for a, b in zip(steps["ATTITUDE"], steps["ATTITUDE"][1:])} == {5}
    g = steps["GLOBAL_POSITION_INT"]
    assert len(g) == 8 and {b - a for a, b in zip(g, g[1:])} == {62, 63}
    phase = stream_phase("GLOBAL_POSITION_INT", 0.25)
    assert g[0] == math.ceil(phase / 0.004 - 1e-9 / 0.004)
