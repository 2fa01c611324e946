"""The MAVLink mission microservice, vehicle side, for the three mission types: MISSION,
FENCE and RALLY, each with its own store (persisted atomically), count, items and acks.

Upload: MISSION_COUNT -> MISSION_REQUEST_INT ... MISSION_ITEM_INT -> MISSION_ACK.
Download: MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT -> MISSION_ITEM_INT.
Clear: MISSION_CLEAR_ALL of one type, or of MAV_MISSION_TYPE_ALL (all three).
The legacy float forms (MISSION_ITEM, MISSION_REQUEST) are accepted and
answered in kind, as the spec allows. Every item is validated on arrival
(missions: ``autopilot/missions/mission.py``; fence and rally: ``autopilot/missions/fence_rally.py``);
a refused item, an out-of-sequence item, or an upload that times out ends
the transfer with a MISSION_ACK naming the reason (and a STATUSTEXT), and
the items already on the vehicle stay untouched and active. Only a
complete, valid upload replaces them.

One upload at a time (as PX4). A download request (MISSION_REQUEST_LIST)
during an upload: from the uploader, the upload is abandoned (its sender has
given it up) and the download served; from anyone else, refused with a
MISSION_ACK DENIED and a STATUSTEXT. Never a MISSION_COUNT followed by silence.

Timeouts run on the plant's clock, like everything in the autopilot:
re-request a missing item after RETRY_S; an upload whose sender stays silent
for TIMEOUT_S (PX4's 5 s) is abandoned, the old items kept, with a STATUSTEXT.
"""

from __future__ import annotations

import math
from typing import cast

from trisitl_foundation.mavlink_io import mavlink

from autopilot.commander import Commander
from autopilot.system.events import INFO, WARNING
from autopilot.missions.fence_rally import validate_fence, validate_fence_item, validate_rally, validate_rally_item
from autopilot.missions.mission import (
    FRAME_MISSION,
    MAX_ITEMS,
    GLOBAL_FRAMES,
    MissionItem,
    validate_item,
    validate_mission,
)

RETRY_S = 1.5  # MAVLink's suggested item timeout: the missing item is requested again
TIMEOUT_S = 5.0  # PX4's mission protocol timeout: an upload silent this long is abandoned
MISSION_TYPE = mavlink.MAV_MISSION_TYPE_MISSION
FENCE_TYPE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY_TYPE = mavlink.MAV_MISSION_TYPE_RALLY
ALL_TYPES = mavlink.MAV_MISSION_TYPE_ALL
TYPE_NAMES = {MISSION_TYPE: "Mission", FENCE_TYPE: "Fence", RALLY_TYPE: "Rally"}
# per type: (validate one item, validate the whole list)
VALIDATION = {
    MISSION_TYPE: (validate_item, validate_mission),
    FENCE_TYPE: (validate_fence_item, validate_fence),
    RALLY_TYPE: (validate_rally_item, validate_rally),
}


class MissionProtocol:
    """Owns one upload at a time; ``reply(ctx, msg)`` and ``say(ctx, sev, text)`` are the shell's."""

    def __init__(self, fc: Commander, reply, say):
        self.fc = fc
        self.store = fc.mission.store
        self.stores = {MISSION_TYPE: fc.mission.store, FENCE_TYPE: fc.fence, RALLY_TYPE: fc.rally}
        self.reply = reply
        self.say = say
        self._upload: dict | None = (
            None  # dict: ctx, sysid, compid, type, count, items, next, t_request, t_heard, legacy
        )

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
        sysid, compid = (
            msg_or_ids if isinstance(msg_or_ids, tuple) else (msg_or_ids.get_srcSystem(), msg_or_ids.get_srcComponent())
        )
        self.reply(ctx, mavlink.MAVLink_mission_ack_message(sysid, compid, result, mission_type))

    def _type(self, ctx, msg) -> int | None:
        """The message's mission type, or None (refused with MISSION_ACK UNSUPPORTED) when not one of the three."""
        mt = getattr(msg, "mission_type", MISSION_TYPE)
        if mt in self.stores:
            return mt
        self.say(ctx, WARNING, f"Mission type {mt} not supported")
        self._ack(ctx, msg, mavlink.MAV_MISSION_UNSUPPORTED, mt)
        return None

    def _replaced(self, mission_type: int, items: list[MissionItem]) -> None:
        self.stores[mission_type].replace(items)
        if mission_type == MISSION_TYPE:
            self.fc.plans.mission_replaced()
        elif mission_type == FENCE_TYPE:
            self.fc.plans.fence_replaced()

    @staticmethod
    def _from(up, msg) -> bool:
        return (up["sysid"], up["compid"]) == (msg.get_srcSystem(), msg.get_srcComponent())

    def _request(self, up) -> None:
        cls = mavlink.MAVLink_mission_request_message if up["legacy"] else mavlink.MAVLink_mission_request_int_message
        self.reply(up["ctx"], cls(up["sysid"], up["compid"], up["next"], up["type"]))
        up["t_request"] = self.fc.time

    def _abort(self, result: int, reason: str) -> None:
        up, self._upload = cast(dict, self._upload), None  # an upload in progress is what is aborted
        name = TYPE_NAMES[up["type"]]
        self.say(up["ctx"], WARNING, f"{name} upload refused: {reason}; previous {name.lower()} kept")
        self._ack(up["ctx"], (up["sysid"], up["compid"]), result, up["type"])

    # ------------------------------------------------------------- upload
    def on_count(self, msg, ctx) -> None:
        mt = self._type(ctx, msg)
        if mt is None:
            return
        name = TYPE_NAMES[mt]
        up = self._upload
        if up is not None and not self._from(up, msg):
            self.say(ctx, WARNING, f"{name} upload refused: another upload is in progress")
            self._ack(ctx, msg, mavlink.MAV_MISSION_DENIED, mt)
            return
        if msg.count > MAX_ITEMS:
            self.say(ctx, WARNING, f"{name} upload refused: {msg.count} items, at most {MAX_ITEMS}")
            self._ack(ctx, msg, mavlink.MAV_MISSION_NO_SPACE, mt)
            return
        if msg.count == 0:
            self._upload = None
            self._replaced(mt, [])
            self._ack(ctx, msg, mavlink.MAV_MISSION_ACCEPTED, mt)
            return
        self._upload = {
            "ctx": ctx,
            "sysid": msg.get_srcSystem(),
            "compid": msg.get_srcComponent(),
            "type": mt,
            "count": msg.count,
            "items": [],
            "next": 0,
            "t_request": self.fc.time,
            "t_heard": self.fc.time,
            "legacy": False,
        }
        self._request(self._upload)

    def on_item(self, msg, ctx, legacy: bool) -> None:
        mt = self._type(ctx, msg)
        if mt is None:
            return
        up = self._upload
        if up is None or not self._from(up, msg) or up["type"] != mt:
            return  # a stray or duplicated item after the transfer ended: nothing to do
        up["t_heard"] = self.fc.time
        if msg.seq < up["next"]:
            return  # a duplicate (UDP): the request for the next one is already out
        if msg.seq > up["next"]:
            self._abort(mavlink.MAV_MISSION_INVALID_SEQUENCE, f"item {msg.seq} arrived, expected {up['next']}")
            return
        x, y = msg.x, msg.y  # kept as: global frames degE7, local frames metres
        if legacy and msg.frame in GLOBAL_FRAMES:  # float degrees -> degE7, as MISSION_ITEM_INT carries them
            x = int(round(x * 1e7)) if math.isfinite(x) else x
            y = int(round(y * 1e7)) if math.isfinite(y) else y
        elif not legacy and msg.frame not in GLOBAL_FRAMES and msg.frame != FRAME_MISSION:  # local: metres * 1e4
            x, y = x * 1e-4, y * 1e-4  # (MAV_FRAME_MISSION: param5 and param6 as they are, as PX4 reads them)
        item = MissionItem(
            msg.seq,
            msg.frame,
            msg.command,
            msg.current,
            msg.autocontinue,
            msg.param1,
            msg.param2,
            msg.param3,
            msg.param4,
            x,
            y,
            msg.z,
        )
        check_item, check_all = VALIDATION[mt]
        bad = check_item(item)
        if bad is not None:
            self._abort(bad[0], bad[1])
            return
        up["items"].append(item)
        up["next"] += 1
        up["legacy"] = legacy
        if up["next"] < up["count"]:
            self._request(up)
            return
        bad = check_all(up["items"])
        if bad is not None:
            self._abort(bad[0], bad[1])
            return
        self._upload = None
        self._replaced(mt, up["items"])
        self._ack(ctx, (up["sysid"], up["compid"]), mavlink.MAV_MISSION_ACCEPTED, mt)
        self.fc.say(INFO, f"{TYPE_NAMES[mt]} accepted: {len(up['items'])} items")

    def tick(self) -> None:
        """Re-request a missing item after RETRY_S; abandon an upload silent for TIMEOUT_S (plant clock)."""
        up = self._upload
        if up is None:
            return
        t = self.fc.time
        if t - up["t_heard"] >= TIMEOUT_S:
            self._abort(
                mavlink.MAV_MISSION_OPERATION_CANCELLED, f"no item {up['next']} for {TIMEOUT_S:g} s, upload abandoned"
            )
        elif t - up["t_request"] >= RETRY_S:
            self._request(up)

    # ----------------------------------------------------------- download
    def on_request_list(self, msg, ctx) -> None:
        mt = self._type(ctx, msg)
        if mt is None:
            return
        up = self._upload
        if up is not None:
            if not self._from(up, msg):
                self.say(ctx, WARNING, f"{TYPE_NAMES[mt]} download refused: an upload is in progress")
                self._ack(ctx, msg, mavlink.MAV_MISSION_DENIED, mt)
                return
            # the uploader asks for a download: it has given its upload up
            self._abort(mavlink.MAV_MISSION_OPERATION_CANCELLED, "a download was requested, upload abandoned")
        self.reply(
            ctx,
            mavlink.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), len(self.stores[mt].items), mt
            ),
        )

    def on_request(self, msg, ctx, legacy: bool) -> None:
        mt = self._type(ctx, msg)
        if mt is None:
            return
        store = self.stores[mt]
        items = store.items
        if not 0 <= msg.seq < len(items):
            self.say(ctx, WARNING, f"{TYPE_NAMES[mt]} download: no item {msg.seq}")
            self._ack(ctx, msg, mavlink.MAV_MISSION_INVALID_SEQUENCE, mt)
            return
        it = items[msg.seq]
        current = 1 if mt == MISSION_TYPE and msg.seq == store.current else 0
        if legacy:
            x, y = (it.x * 1e-7, it.y * 1e-7) if it.frame in GLOBAL_FRAMES else (it.x, it.y)
            out = mavlink.MAVLink_mission_item_message(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                it.seq,
                it.frame,
                it.command,
                current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                x,
                y,
                it.z,
                mt,
            )
        else:
            if it.frame in GLOBAL_FRAMES:
                x, y = int(it.x), int(it.y)
            elif it.frame == FRAME_MISSION:  # param5 and param6 as they are (an integer in MISSION_ITEM_INT)
                x, y = (int(round(v)) if math.isfinite(v) else 0 for v in (it.x, it.y))
            else:
                x, y = int(round(it.x * 1e4)), int(round(it.y * 1e4))
            out = mavlink.MAVLink_mission_item_int_message(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                it.seq,
                it.frame,
                it.command,
                current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                x,
                y,
                it.z,
                mt,
            )
        self.reply(ctx, out)

    # -------------------------------------------------------------- other
    def on_clear_all(self, msg, ctx) -> None:
        mt = getattr(msg, "mission_type", MISSION_TYPE)
        if mt == ALL_TYPES:
            types = list(self.stores)
        else:
            mt = self._type(ctx, msg)
            if mt is None:
                return
            types = [mt]
        up = self._upload
        if up is not None and up["type"] in types:
            self._upload = None
        for t in types:
            self._replaced(t, [])
        self._ack(ctx, msg, mavlink.MAV_MISSION_ACCEPTED, mt)

    def on_set_current(self, msg, ctx) -> None:
        r = self.fc.plans.set_mission_current(msg.seq)
        if not r.ok:
            self.say(ctx, WARNING, r.reason)
