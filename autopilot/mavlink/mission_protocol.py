"""The MAVLink mission microservice, vehicle side (mission type MISSION).

Upload: MISSION_COUNT -> MISSION_REQUEST_INT ... MISSION_ITEM_INT -> MISSION_ACK.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT -> MISSION_ITEM_INT.
The legacy float forms (MISSION_ITEM, MISSION_REQUEST) are accepted and
answered in kind, as the spec allows. Every item is validated on arrival;
a refused item, an out-of-sequence item, or an upload that times out ends
the transfer with a MISSION_ACK naming the reason (and a STATUSTEXT), and
the mission already on the vehicle stays untouched and active. Only a
complete, valid upload replaces it (persisted atomically).

Timeouts run on the plant's clock, like everything in the autopilot:
re-request after RETRY_S, give up after MAX_RETRIES.
"""

from __future__ import annotations

import math

from trisitl.foundation.mavlink_io import mavlink

from autopilot.commander import Commander
from autopilot.events import WARNING
from autopilot.mission import MAX_ITEMS, GLOBAL_FRAMES, MissionItem, validate_item, validate_mission

RETRY_S = 1.5  # MAVLink's suggested item timeout
MAX_RETRIES = 5
MISSION_TYPE = mavlink.MAV_MISSION_TYPE_MISSION


class MissionProtocol:
    """Owns one upload at a time; ``reply(ctx, msg)`` and ``say(ctx, sev, text)`` are the shell's."""

    def __init__(self, fc: Commander, reply, say):
        self.fc = fc
        self.store = fc.mission.store
        self.reply = reply
        self.say = say
        self._upload = None  # dict: ctx, sysid, compid, count, items, next, t_request, retries, legacy

    def handlers(self) -> dict:
        """The messages this protocol answers: type -> ``handler(msg, ctx)``."""
        return {
            "MISSION_COUNT": self.on_count,
            "MISSION_ITEM_INT": lambda m, c: self.on_item(m, c, legacy=False),
            "MISSION_ITEM": lambda m, c: self.on_item(m, c, legacy=True),
            "MISSION_REQUEST_LIST": self.on_request_list,
            "MISSION_REQUEST_INT": lambda m, c: self.on_request(m, c, legacy=False),
            "MISSION_REQUEST": lambda m, c: self.on_request(m, c, legacy=True),
            "MISSION_CLEAR_ALL": self.on_clear_all,
            "MISSION_SET_CURRENT": self.on_set_current,
        }

    # ------------------------------------------------------------ helpers
    def _ack(self, ctx, msg_or_ids, result: int, mission_type: int = MISSION_TYPE) -> None:
        sysid, compid = msg_or_ids if isinstance(msg_or_ids, tuple) else (msg_or_ids.get_srcSystem(),
                                                                           msg_or_ids.get_srcComponent())
        self.reply(ctx, mavlink.MAVLink_mission_ack_message(sysid, compid, result, mission_type))

    def _refuse_type(self, ctx, msg) -> bool:
        mt = getattr(msg, "mission_type", MISSION_TYPE)
        if mt == MISSION_TYPE:
            return False
        self.say(ctx, WARNING, f"Mission type {mt} (fence/rally) not supported")
        self._ack(ctx, msg, mavlink.MAV_MISSION_UNSUPPORTED, mt)
        return True

    def _request(self, up) -> None:
        cls = mavlink.MAVLink_mission_request_message if up["legacy"] else mavlink.MAVLink_mission_request_int_message
        self.reply(up["ctx"], cls(up["sysid"], up["compid"], up["next"], MISSION_TYPE))
        up["t_request"] = self.fc.time

    def _abort(self, result: int, reason: str) -> None:
        up, self._upload = self._upload, None
        self.say(up["ctx"], WARNING, f"Mission upload refused: {reason}; previous mission kept")
        self._ack(up["ctx"], (up["sysid"], up["compid"]), result)

    # ------------------------------------------------------------- upload
    def on_count(self, msg, ctx) -> None:
        if self._refuse_type(ctx, msg):
            return
        up = self._upload
        if up is not None and (up["sysid"], up["compid"]) != (msg.get_srcSystem(), msg.get_srcComponent()):
            self.say(ctx, WARNING, "Mission upload refused: another upload is in progress")
            self._ack(ctx, msg, mavlink.MAV_MISSION_DENIED)
            return
        if msg.count > MAX_ITEMS:
            self.say(ctx, WARNING, f"Mission upload refused: {msg.count} items, at most {MAX_ITEMS}")
            self._ack(ctx, msg, mavlink.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self._upload = None
            self.store.replace([])
            self.fc.mission_replaced()
            self._ack(ctx, msg, mavlink.MAV_MISSION_ACCEPTED)
            return
        self._upload = {"ctx": ctx, "sysid": msg.get_srcSystem(), "compid": msg.get_srcComponent(),
                        "count": msg.count, "items": [], "next": 0, "t_request": self.fc.time, "retries": 0,
                        "legacy": False}
        self._request(self._upload)

    def on_item(self, msg, ctx, legacy: bool) -> None:
        if self._refuse_type(ctx, msg):
            return
        up = self._upload
        if up is None or (up["sysid"], up["compid"]) != (msg.get_srcSystem(), msg.get_srcComponent()):
            return  # a stray or duplicated item after the transfer ended: nothing to do
        if msg.seq < up["next"]:
            return  # a duplicate (UDP): the request for the next one is already out
        if msg.seq > up["next"]:
            self._abort(mavlink.MAV_MISSION_INVALID_SEQUENCE, f"item {msg.seq} arrived, expected {up['next']}")
            return
        x, y = msg.x, msg.y  # kept as: global frames degE7, local frames metres
        if legacy and msg.frame in GLOBAL_FRAMES:  # float degrees -> degE7, as MISSION_ITEM_INT carries them
            x = int(round(x * 1e7)) if math.isfinite(x) else x
            y = int(round(y * 1e7)) if math.isfinite(y) else y
        elif not legacy and msg.frame not in GLOBAL_FRAMES:  # MISSION_ITEM_INT local x/y: metres * 1e4
            x, y = x * 1e-4, y * 1e-4
        item = MissionItem(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                           msg.param3, msg.param4, x, y, msg.z)
        bad = validate_item(item)
        if bad is not None:
            self._abort(bad[0], bad[1])
            return
        up["items"].append(item)
        up["next"] += 1
        up["retries"] = 0
        up["legacy"] = legacy
        if up["next"] < up["count"]:
            self._request(up)
            return
        bad = validate_mission(up["items"])
        if bad is not None:
            self._abort(bad[0], bad[1])
            return
        self._upload = None
        self.store.replace(up["items"])
        self.fc.mission_replaced()
        self._ack(ctx, (up["sysid"], up["compid"]), mavlink.MAV_MISSION_ACCEPTED)
        self.fc.say(6, f"Mission accepted: {len(up['items'])} items")

    def tick(self) -> None:
        """Re-request a missing item; give up after MAX_RETRIES (on the plant clock)."""
        up = self._upload
        if up is None or self.fc.time - up["t_request"] < RETRY_S:
            return
        if up["retries"] >= MAX_RETRIES:
            self._abort(mavlink.MAV_MISSION_OPERATION_CANCELLED, f"timed out waiting for item {up['next']}")
            return
        up["retries"] += 1
        self._request(up)

    # ----------------------------------------------------------- download
    def on_request_list(self, msg, ctx) -> None:
        if self._refuse_type(ctx, msg):
            return
        self.reply(ctx, mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                              len(self.store.items), MISSION_TYPE))

    def on_request(self, msg, ctx, legacy: bool) -> None:
        if self._refuse_type(ctx, msg):
            return
        items = self.store.items
        if not 0 <= msg.seq < len(items):
            self.say(ctx, WARNING, f"Mission download: no item {msg.seq}")
            self._ack(ctx, msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = items[msg.seq]
        current = 1 if msg.seq == self.store.current else 0
        if legacy:
            x, y = (it.x * 1e-7, it.y * 1e-7) if it.frame in GLOBAL_FRAMES else (it.x, it.y)
            out = mavlink.MAVLink_mission_item_message(msg.get_srcSystem(), msg.get_srcComponent(), it.seq, it.frame,
                                                       it.command, current, it.autocontinue, it.param1, it.param2,
                                                       it.param3, it.param4, x, y, it.z, MISSION_TYPE)
        else:
            x, y = (int(it.x), int(it.y)) if it.frame in GLOBAL_FRAMES else (int(round(it.x * 1e4)),
                                                                               int(round(it.y * 1e4)))
            out = mavlink.MAVLink_mission_item_int_message(msg.get_srcSystem(), msg.get_srcComponent(), it.seq,
                                                           it.frame, it.command, current, it.autocontinue,
                                                           it.param1, it.param2, it.param3, it.param4, x, y, it.z,
                                                           MISSION_TYPE)
        self.reply(ctx, out)

    # -------------------------------------------------------------- other
    def on_clear_all(self, msg, ctx) -> None:
        if self._refuse_type(ctx, msg):
            return
        self._upload = None
        self.store.replace([])
        self.fc.mission_replaced()
        self._ack(ctx, msg, mavlink.MAV_MISSION_ACCEPTED)

    def on_set_current(self, msg, ctx) -> None:
        r = self.fc.set_mission_current(msg.seq)
        if not r.ok:
            self.say(ctx, WARNING, r.reason)
