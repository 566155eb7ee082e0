"""AMS/TCP and ADS as on the wire (Beckhoff's ADS specification, public): the frame and AMS
header layouts, the command ids, the index groups the simulated PLC serves and the return codes
it answers with. Little endian throughout."""

from __future__ import annotations

import struct
from dataclasses import dataclass

#: AMS/TCP header: reserved (0 for an AMS packet, 0x1000 port connect), length of the rest.
TCP_HEADER = struct.Struct("<HI")
#: AMS header: target net id and port, source net id and port, command, state flags, data
#: length, error code, invoke id (32 bytes).
AMS_HEADER = struct.Struct("<6sH6sHHHIII")
#: A frame's largest AMS part this server takes (TwinCAT's limit is larger; an ADS request of the
#: interface is under 4 KB).
MAX_FRAME = 1 << 20

# ADS commands
CMD_READ_DEVICE_INFO = 1
CMD_READ = 2
CMD_WRITE = 3
CMD_READ_STATE = 4
CMD_WRITE_CONTROL = 5
CMD_ADD_NOTIFICATION = 6
CMD_DEL_NOTIFICATION = 7
CMD_NOTIFICATION = 8
CMD_READ_WRITE = 9

# state flags
SF_REQUEST = 0x0004  # ADS command over TCP
SF_RESPONSE = 0x0001

# AMS/TCP reserved values of a frame that is not an AMS packet (the router's port service)
TCP_PORT_CONNECT = 0x1000
TCP_PORT_CLOSE = 0x0001

# index groups
IG_PLC_DATA = 0x4040  # the GVLs' data, as TwinCAT 3 places it
IG_SYM_HNDBYNAME = 0xF003
IG_SYM_VALBYNAME = 0xF004
IG_SYM_VALBYHND = 0xF005
IG_SYM_RELEASEHND = 0xF006
IG_SYM_INFOBYNAME = 0xF007
IG_SYM_VERSION = 0xF008
IG_SYM_INFOBYNAMEEX = 0xF009
IG_SYM_UPLOAD = 0xF00B
IG_SYM_UPLOADINFO = 0xF00C
IG_SYM_DT_UPLOAD = 0xF00E
IG_SYM_UPLOADINFO2 = 0xF00F
IG_SUMUP_READ = 0xF080
IG_SUMUP_WRITE = 0xF081
IG_SUMUP_READWRITE = 0xF082
IG_SUMUP_READEX = 0xF083
IG_SUMUP_READEX2 = 0xF084
IG_SUMUP_ADDDEVNOTE = 0xF085
IG_SUMUP_DELDEVNOTE = 0xF086

# ADS states
ADSSTATE_RUN = 5
ADSSTATE_STOP = 6

# transmission modes of a device notification
TRANS_SERVERCYCLE = 3
TRANS_SERVERONCHA = 4
TRANS_SERVERCYCLE2 = 5
TRANS_SERVERONCHA2 = 6

# return codes
ERR_TARGET_PORT_NOT_FOUND = 0x6
ERR_TARGET_MACHINE_NOT_FOUND = 0x7
ERR_DEVICE_ERROR = 0x700
ERR_SRV_NOT_SUPP = 0x701
ERR_INVALID_GRP = 0x702
ERR_INVALID_OFFSET = 0x703
ERR_INVALID_SIZE = 0x705
ERR_INVALID_DATA = 0x706
ERR_INVALID_PARM = 0x70B
ERR_SYMBOL_NOT_FOUND = 0x710
ERR_TRANSMODE_NOT_SUPP = 0x713
ERR_NOTIFY_HANDLE_INVALID = 0x714

# ADS data type ids (ADST_*)
ADST_VOID = 0
ADST_INT16 = 2
ADST_INT32 = 3
ADST_REAL32 = 4
ADST_REAL64 = 5
ADST_INT8 = 16
ADST_UINT8 = 17
ADST_UINT16 = 18
ADST_UINT32 = 19
ADST_INT64 = 20
ADST_UINT64 = 21
ADST_BIT = 33
ADST_BIGTYPE = 65


class AdsFault(Exception):
    """An ADS request refused with return code ``code``."""

    def __init__(self, code: int) -> None:
        super().__init__(f"ADS error 0x{code:x}")
        self.code = code


def parse_net_id(text: str) -> bytes:
    """``"127.0.0.1.1.1"`` as its 6 bytes (ValueError when malformed)."""
    parts = text.split(".")
    if len(parts) != 6 or not all(p.isdigit() and int(p) < 256 for p in parts):
        raise ValueError(f"not an AMS net id: {text!r}")
    return bytes(int(p) for p in parts)


def format_net_id(raw: bytes) -> str:
    return ".".join(str(b) for b in raw)


@dataclass(frozen=True)
class AmsHeader:
    target_net_id: bytes
    target_port: int
    source_net_id: bytes
    source_port: int
    command: int
    state_flags: int
    length: int
    error: int
    invoke_id: int

    @classmethod
    def unpack(cls, raw: bytes | memoryview) -> AmsHeader:
        return cls(*AMS_HEADER.unpack_from(raw))


def frame(
    target: tuple[bytes, int],
    source: tuple[bytes, int],
    command: int,
    state_flags: int,
    invoke_id: int,
    data: bytes,
    error: int = 0,
) -> bytes:
    """One AMS/TCP frame: the TCP header, the AMS header and ``data``."""
    head = AMS_HEADER.pack(
        target[0],
        target[1],
        source[0],
        source[1],
        command,
        state_flags,
        len(data),
        error,
        invoke_id,
    )
    return TCP_HEADER.pack(0, AMS_HEADER.size + len(data)) + head + data


def response(request: AmsHeader, data: bytes, error: int = 0) -> bytes:
    """The answer to ``request``: addresses swapped, the response flag set."""
    return frame(
        (request.source_net_id, request.source_port),
        (request.target_net_id, request.target_port),
        request.command,
        request.state_flags | SF_RESPONSE,
        request.invoke_id,
        data,
        error,
    )


__all__ = ["AMS_HEADER", "TCP_HEADER", "AdsFault", "AmsHeader", "frame", "response"]
