"""DCA1000EVM UDP protocol: config packets, their replies, and raw data packets (pure Python).

Sources (facts only, no code copied): TI DCA1000EVM Data Capture Card User's Guide SPRUIJ4A
section 5 (as reproduced in RadarML ``xwr`` 0.5.1 ``xwr/capture/{defines,types,api}.py``,
OpenRadar ``mmwave/dataloader/adc.py`` and ConnectedSystemsLab ``xwr_raw_ros``'s hard-coded
command bytes, which agree on everything below).

Config port (host 4096 <-> DCA 4096 by default), all fields little-endian:

* request ``u16 0xA55A | u16 command | u16 payload size | payload | u16 0xEEAA``
  (the bytes ``5A A5 .. AA EE`` on the wire; payload at most 504 bytes);
* reply, 8 bytes: ``u16 0xA55A | u16 command | u16 status | u16 0xEEAA``, status 0 = success.
  READ_FPGA_VERSION puts the version in the status field: bits 0-6 major, 7-13 minor, bit 14
  set in playback mode.  The DCA also sends unsolicited replies with command 0x0A
  (SYSTEM_ERROR / async status, e.g. after a stop).

The commands a capture needs (codes from the guide's table):

=====================  ====  ================================================================
SYSTEM_CONNECT         0x09  no payload ("system aliveness" ping)
READ_FPGA_VERSION      0x0E  no payload; the version in the reply's status
CONFIG_FPGA_GEN        0x03  6 x u8: log mode (1 raw), LVDS lanes (1 = 4 lanes, 2 = 2 lanes),
                             transfer (1 capture), capture (2 Ethernet stream), data format
                             (3 = 16-bit), LVDS timeout (30)
CONFIG_PACKET_DATA     0x0B  3 x u16: max packet size in bytes (1472, as the TI tools send),
                             inter-packet delay in 8 ns FPGA clocks (25 us -> 3125), 0
RECORD_START           0x05  no payload
RECORD_STOP            0x06  no payload
=====================  ====  ================================================================

(OpenRadar issue #17: its CONFIG_FPGA_GEN sent the CONFIG_PACKET_DATA payload; the payloads
here are built from named fields and checked by :func:`decode_request` in the tests.)

Data port (DCA 4098 -> host 4098): each UDP datagram is ``u32 sequence number`` (1 for the
first packet of a recording), ``u48 byte count`` (payload bytes sent *before* this packet),
then at most 1456 payload bytes (the FPGA's fixed size; the last packet of a recording may be
shorter).  Byte count, not sequence number, places the payload: it survives lost packets.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

HEADER = 0xA55A
FOOTER = 0xEEAA
REPLY_BYTES = 8
MAX_CONFIG_PAYLOAD = 504
DATA_HEADER_BYTES = 10  # u32 sequence number + u48 byte count
MAX_PAYLOAD_BYTES = 1456  # payload bytes per data packet (fixed by the FPGA)
FPGA_CLOCK_NS = 8  # inter-packet delay unit
DEFAULT_PACKET_DELAY_US = 25.0
DEFAULT_PACKET_SIZE = 1472  # CONFIG_PACKET_DATA "packet size" field the TI tools send
LVDS_TIMEOUT = 30

__all__ = [
    "Command",
    "ConfigReply",
    "DataPacket",
    "ProtocolError",
    "config_fpga_payload",
    "config_packet_payload",
    "decode_data_packet",
    "decode_reply",
    "decode_request",
    "encode_data_packet",
    "encode_reply",
    "encode_request",
    "fpga_version",
]


class ProtocolError(ValueError):
    """Bytes that are not a well-formed DCA1000 packet (one sentence naming the field)."""


class Command(IntEnum):
    """DCA1000 config command codes (SPRUIJ4A section 5, table of command codes)."""

    RESET_FPGA = 0x01
    RESET_AR_DEV = 0x02
    CONFIG_FPGA_GEN = 0x03
    CONFIG_EEPROM = 0x04
    RECORD_START = 0x05
    RECORD_STOP = 0x06
    PLAYBACK_START = 0x07
    PLAYBACK_STOP = 0x08
    SYSTEM_CONNECT = 0x09
    SYSTEM_ERROR = 0x0A  # async status the DCA sends on its own
    CONFIG_PACKET_DATA = 0x0B
    CONFIG_DATA_MODE_AR_DEV = 0x0C
    INIT_FPGA_PLAYBACK = 0x0D
    READ_FPGA_VERSION = 0x0E


_REQ_HEAD = struct.Struct("<HHH")
_REPLY = struct.Struct("<HHHH")
_U16 = struct.Struct("<H")


def encode_request(command: int, payload: bytes = b"") -> bytes:
    """One config request: ``A55A cmd size payload EEAA`` (little-endian u16 fields)."""
    if len(payload) > MAX_CONFIG_PAYLOAD:
        raise ProtocolError(f"config payload of {len(payload)} bytes > {MAX_CONFIG_PAYLOAD}")
    return _REQ_HEAD.pack(HEADER, int(command), len(payload)) + bytes(payload) + _U16.pack(FOOTER)


def decode_request(packet: bytes) -> tuple[int, bytes]:
    """``(command, payload)`` of a config request; :class:`ProtocolError` if malformed."""
    if len(packet) < 8:
        raise ProtocolError(f"config request of {len(packet)} bytes, shorter than 8")
    header, command, size = _REQ_HEAD.unpack_from(packet)
    if header != HEADER:
        raise ProtocolError(f"config request header 0x{header:04X}, expected 0x{HEADER:04X}")
    if len(packet) != 8 + size:
        raise ProtocolError(f"config request says {size} payload bytes, has {len(packet) - 8}")
    (footer,) = _U16.unpack_from(packet, 6 + size)
    if footer != FOOTER:
        raise ProtocolError(f"config request footer 0x{footer:04X}, expected 0x{FOOTER:04X}")
    return command, bytes(packet[6 : 6 + size])


@dataclass(frozen=True)
class ConfigReply:
    """An 8-byte config reply: the command it answers and its status (0 = success)."""

    command: int
    status: int

    @property
    def ok(self) -> bool:
        return self.status == 0


def encode_reply(command: int, status: int = 0) -> bytes:
    """The DCA's 8-byte reply ``A55A cmd status EEAA``."""
    return _REPLY.pack(HEADER, int(command), int(status), FOOTER)


def decode_reply(packet: bytes) -> ConfigReply:
    """Parse an 8-byte reply; :class:`ProtocolError` if it is not one."""
    if len(packet) != REPLY_BYTES:
        raise ProtocolError(f"config reply of {len(packet)} bytes, expected {REPLY_BYTES}")
    header, command, status, footer = _REPLY.unpack(packet)
    if header != HEADER or footer != FOOTER:
        raise ProtocolError(
            f"config reply framed 0x{header:04X}..0x{footer:04X}, expected 0xA55A..0xEEAA"
        )
    return ConfigReply(command, status)


def fpga_version(status: int) -> tuple[int, int, bool]:
    """``(major, minor, playback mode)`` from a READ_FPGA_VERSION reply's status field."""
    return status & 0x7F, (status >> 7) & 0x7F, bool(status & 0x4000)


def config_fpga_payload(lanes: int) -> bytes:
    """CONFIG_FPGA_GEN payload: raw log mode, ``lanes`` (4 or 2) LVDS lanes, capture mode,
    Ethernet streaming, 16-bit samples, LVDS timeout 30."""
    if lanes not in (2, 4):
        raise ValueError(f"the DCA1000 supports 2 or 4 LVDS lanes, got {lanes}")
    lvds_mode = 1 if lanes == 4 else 2
    return bytes((1, lvds_mode, 1, 2, 3, LVDS_TIMEOUT))


def config_packet_payload(
    delay_us: float = DEFAULT_PACKET_DELAY_US, packet_size: int = DEFAULT_PACKET_SIZE
) -> bytes:
    """CONFIG_PACKET_DATA payload: packet size (bytes), inter-packet delay (``delay_us``, 5 to
    500 us, sent in 8 ns clocks), 0."""
    if not 5.0 <= delay_us <= 500.0:
        raise ValueError(f"the DCA1000 packet delay must be 5 to 500 us, got {delay_us}")
    clocks = int(round(delay_us * 1000.0 / FPGA_CLOCK_NS))
    return struct.pack("<HHH", packet_size, clocks, 0)


# --- data packets -----------------------------------------------------------------------------


@dataclass(frozen=True)
class DataPacket:
    """One raw data datagram: sequence number, byte count before it, payload."""

    sequence: int
    byte_count: int
    payload: bytes | bytearray | memoryview


def encode_data_packet(
    sequence: int, byte_count: int, payload: bytes | bytearray | memoryview
) -> bytes:
    """A data datagram: u32 sequence, u48 byte count (little-endian), payload."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(f"data payload of {len(payload)} bytes > {MAX_PAYLOAD_BYTES}")
    return (
        struct.pack("<I", sequence & 0xFFFFFFFF)
        + (byte_count & 0xFFFF_FFFF_FFFF).to_bytes(6, "little")
        + bytes(payload)
    )


def decode_data_packet(packet: bytes | bytearray | memoryview) -> DataPacket:
    """Parse a data datagram (the payload is a zero-copy memoryview of ``packet``)."""
    if len(packet) <= DATA_HEADER_BYTES:
        raise ProtocolError(f"data packet of {len(packet)} bytes has no payload")
    view = memoryview(packet)
    sequence = int.from_bytes(view[:4], "little")
    byte_count = int.from_bytes(view[4:10], "little")
    return DataPacket(sequence, byte_count, view[DATA_HEADER_BYTES:])
