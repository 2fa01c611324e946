"""PROTOCOL_VERSION (id 300), which pymavlink 2.4.50's common dialect lacks.

QGroundControl asks for it at connect (MAV_CMD_REQUEST_MESSAGE 300) and, when
no answer comes, falls back to MAVLink 1 for what it sends. Importing this
module registers the message in the dialect (``mavlink.mavlink_map``) so that
it is packed and decoded like any other: fields as in the MAVLink standard
(version, min_version, max_version uint16; spec_version_hash and
library_version_hash uint8[8]), CRC extra 217.
"""

from __future__ import annotations

import struct

from trisitl_foundation.mavlink_io import mavlink

MAVLINK_MSG_ID_PROTOCOL_VERSION = 300


class MAVLink_protocol_version_message(mavlink.MAVLink_message):
    id = MAVLINK_MSG_ID_PROTOCOL_VERSION
    msgname = "PROTOCOL_VERSION"
    fieldnames = ["version", "min_version", "max_version", "spec_version_hash", "library_version_hash"]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict = {}
    fieldenums_by_name: dict = {}
    fieldunits_by_name: dict = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(
        self,
        version: int,
        min_version: int,
        max_version: int,
        spec_version_hash=(0,) * 8,
        library_version_hash=(0,) * 8,
    ):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = None
        self._instance_offset = -1
        self.version, self.min_version, self.max_version = version, min_version, max_version
        self.spec_version_hash = list(spec_version_hash)
        self.library_version_hash = list(library_version_hash)

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        return self._pack(
            mav,
            self.crc_extra,
            self.unpacker.pack(
                self.version, self.min_version, self.max_version, *self.spec_version_hash, *self.library_version_hash
            ),
            force_mavlink1=force_mavlink1,
        )


if not hasattr(mavlink, "MAVLINK_MSG_ID_PROTOCOL_VERSION"):  # a newer pymavlink may have it: keep its own
    mavlink.MAVLINK_MSG_ID_PROTOCOL_VERSION = MAVLINK_MSG_ID_PROTOCOL_VERSION
    mavlink.MAVLink_protocol_version_message = MAVLink_protocol_version_message
    mavlink.mavlink_map[MAVLINK_MSG_ID_PROTOCOL_VERSION] = MAVLink_protocol_version_message
