"""The PC <-> PLC interface over ADS: symbols, structure layouts, enums and fixed sizes.

This module is the Python mirror of the TwinCAT project in ``plc/CableRef/`` (the DUTs
``ST_CableRefCommand``, ``ST_CableRefStatus``, the enums, ``GVL_CableRef`` and the constants of
``GVL_CableRefParams``); ``tests/test_plc_interface.py`` parses the project with blark and checks
that both agree field by field (names, types, order, offsets) and that :data:`INTERFACE_VERSION`
is the PLC's. Every structure is packed (``{attribute 'pack_mode' := '1'}`` on the PLC,
``_pack_ = 1`` here) with every member at a multiple of its own size (the same layout on x64 and
ARM), little endian, and the structures the PC writes stay under 4 KB (one ADS request each).

See ``plc/README.md`` for the protocol (handshake, ring buffer, heartbeat, error ids).
"""

from __future__ import annotations

import ctypes
from enum import IntEnum

#: Largest number of cables the interface carries (arrays are sized for it).
MAX_CABLES = 12
#: ``GVL_CableRefParams.INTERFACE_VERSION``: bumped with every change of a declaration; the bridge
#: refuses a PLC whose ``GVL_CableRef.nInterfaceVersion`` differs.
INTERFACE_VERSION = 4
#: LREAL set-point values per command chunk: ``CHUNK_VALUES // n_cables`` samples per chunk
#: (60 samples with 8 cables, 40 with 12). Sample k, cable i sits at ``k * n_cables + i``.
CHUNK_VALUES = 480
#: Capacity of the PLC's set-point ring buffer, in samples (2.048 s at 1 ms).
RING_SAMPLES = 2048
#: A MOVE_CABLES move starts once this many samples (or all of them) are in the ring.
PREFILL_SAMPLES = 200
#: PLC cycle (s).
CYCLE_S = 0.001
#: The PLC halts with HEARTBEAT_LOST when the PC heartbeat has not changed for this long.
HEARTBEAT_TIMEOUT_MS = 200
#: A mailbox with head != tail for this long is reported as TORN_COMMAND.
TORN_TIMEOUT_MS = 20
#: The PLC frees a client's claim once its heartbeat has been silent this long (longer than the
#: bridge's default reconnect window, 3 s: an owner that reconnects in its window keeps it).
OWNER_TIMEOUT_MS = 5000
#: Bytes of ``client_name`` / ``owner_name`` (ASCII, NUL-padded).
CLIENT_NAME_BYTES = 32

#: Symbol names (TwinCAT: ``<GVL>.<variable>``).
GVL = "GVL_CableRef"
SYM_COMMAND = f"{GVL}.stCommand"
SYM_STATUS = f"{GVL}.stStatus"
SYM_PC_HEARTBEAT = f"{GVL}.stPcHeartbeat"
SYM_INTERFACE_VERSION = f"{GVL}.nInterfaceVersion"
SYMBOLS = (SYM_COMMAND, SYM_STATUS, SYM_PC_HEARTBEAT, SYM_INTERFACE_VERSION)

#: ADS error codes used by the bridge and the simulated PLC (Beckhoff ADS return codes).
ADSERR_DEVICE_INVALIDSIZE = 0x705
ADSERR_DEVICE_SYMBOLNOTFOUND = 0x710
ADSERR_CLIENT_SYNCTIMEOUT = 0x745
#: Not an ADS code: what a :class:`~cableref.base.errors.PlcError` carries when the PLC itself
#: reported the failure (its ``error_id`` is then set) or the bridge found it (timeouts, torn).
PLC_REPORTED = -1


class Command(IntEnum):
    """``E_CableRefCommand`` (UINT)."""

    NONE = 0
    MOVE_POSE = 1  # the PLC interpolates the septic move to target_pose in duration, runs its IK
    MOVE_CABLES = 2  # one chunk of streamed set-points (chunk_start = 0 starts a new move)
    HALT = 3  # stop now, hold the last set-point
    RESET = 4  # leave ERROR (acknowledge the error) -> IDLE
    CLAIM = 5  # take the claim: owner_id := client_id, while no other live client holds it
    RELEASE = 6  # give the claim up (halts a running move first)
    SET_POSE = 7  # re-reference: pose := target_pose, pose_valid := TRUE (while nothing moves)


class State(IntEnum):
    """``E_CableRefState`` (UINT)."""

    IDLE = 0
    BUSY = 1
    DONE = 2
    ERROR = 3


class PlcErrorId(IntEnum):
    """``E_CableRefError`` (UDINT): the PLC's ``error_id``."""

    NONE = 0
    TORN_COMMAND = 1  # head != tail stayed longer than TORN_TIMEOUT_MS: not latched
    HEARTBEAT_LOST = 2  # the PC heartbeat stopped: motion halted
    BAD_COMMAND = 3  # unknown command id
    BAD_SEQUENCE = 4  # head is not acknowledged sequence + 1
    BAD_CABLE_COUNT = 5  # n_cables differs from the PLC's
    CHUNK_GAP = 6  # chunk_start differs from ring_write, or a chunk without a move
    RING_OVERFLOW = 7  # the chunk does not fit in the ring
    UNDERRUN = 8  # the ring ran empty before the move's last sample
    LIMITS = 9  # a set-point outside the cable length limits
    BAD_POSE = 10  # MOVE_POSE target unreachable (IK) or bad duration
    BUSY = 11  # a new move while one is running
    NOT_READY = 12  # a move while in ERROR (send RESET first) or with an unknown pose
    HALTED = 13  # the move was stopped by HALT
    NOT_OWNER = 14  # a command of a client other than the live owner: refused, nothing changed


class CableRefCommand(ctypes.LittleEndianStructure):
    """``ST_CableRefCommand``: the command mailbox the PC writes in one request (3956 bytes)."""

    _pack_ = 1
    _fields_ = [
        ("head", ctypes.c_uint32),  # sequence number, written first
        ("command", ctypes.c_uint16),  # Command
        ("n_cables", ctypes.c_uint16),  # cables used by the PC; must match the PLC
        ("target_pose", ctypes.c_double * 6),  # [x, y, z, a, b, c], m and rad
        ("duration", ctypes.c_double),  # s (MOVE_POSE; informational for MOVE_CABLES)
        ("total_count", ctypes.c_uint32),  # samples of the whole MOVE_CABLES move
        ("chunk_start", ctypes.c_uint32),  # index of the chunk's first sample in the move
        ("chunk_count", ctypes.c_uint32),  # samples in this chunk
        ("client_id", ctypes.c_uint32),  # the sending client (!= 0): the PLC obeys its owner only
        ("client_name", ctypes.c_uint8 * CLIENT_NAME_BYTES),  # ASCII, NUL-padded; setpoints at 112
        ("setpoints", ctypes.c_double * CHUNK_VALUES),  # lengths, m, sample-major
        ("tail", ctypes.c_uint32),  # the same sequence number, written last
    ]


class CableRefStatus(ctypes.LittleEndianStructure):
    """``ST_CableRefStatus``: what the PLC publishes every cycle (the PC reads it)."""

    _pack_ = 1
    _fields_ = [
        ("seq_ack", ctypes.c_uint32),  # last latched (processed) command sequence
        ("state", ctypes.c_uint16),  # State
        ("active_command", ctypes.c_uint16),  # Command of the current / last move
        ("error_id", ctypes.c_uint32),  # PlcErrorId
        ("error_seq", ctypes.c_uint32),  # sequence of the command the error belongs to
        ("move_seq", ctypes.c_uint32),  # sequence of the command that started the move
        ("boot_id", ctypes.c_uint32),  # changes at every PLC start: lost state detection
        ("heartbeat", ctypes.c_uint32),  # PLC cycle counter
        ("pc_heartbeat", ctypes.c_uint32),  # last PC heartbeat value seen
        ("ring_read", ctypes.c_uint32),  # samples of the move consumed
        ("ring_write", ctypes.c_uint32),  # samples of the move received
        ("total_count", ctypes.c_uint32),  # samples of the move
        ("n_cables", ctypes.c_uint16),  # cables of the PLC's robot
        ("pose_valid", ctypes.c_uint8),  # BOOL: pose below is the commanded pose
        ("reserved", ctypes.c_uint8),
        ("owner_id", ctypes.c_uint32),  # the client holding the claim, 0: none
        ("owner_age", ctypes.c_uint32),  # cycles since the owner's last heartbeat or command
        ("ack_client", ctypes.c_uint32),  # client_id of the command seq_ack acknowledges
        ("ack_result", ctypes.c_uint32),  # PlcErrorId: NONE, NOT_OWNER (refused) or an error
        ("owner_name", ctypes.c_uint8 * CLIENT_NAME_BYTES),  # the owner's client_name
        ("move_time", ctypes.c_double),  # s since the move started
        ("pose", ctypes.c_double * 6),  # commanded pose r_d,CNC and R_OP_d,CNC: [x,y,z,a,b,c]
        ("lengths_cmd", ctypes.c_double * MAX_CABLES),  # last commanded set-points, m
        ("lengths_act", ctypes.c_double * MAX_CABLES),  # actual cable lengths (drives), m
    ]


class CableRefHeartbeat(ctypes.LittleEndianStructure):
    """``ST_CableRefHeartbeat``: the PC heartbeat (one request every 50 ms); only the owner's
    counts on the PLC."""

    _pack_ = 1
    _fields_ = [
        ("client_id", ctypes.c_uint32),  # the writing client
        ("count", ctypes.c_uint32),  # changes at every write
    ]


def client_name(raw: ctypes.Array[ctypes.c_uint8]) -> str:
    """A ``client_name`` / ``owner_name`` as text (up to the first NUL)."""
    return bytes(raw).split(b"\0", 1)[0].decode("ascii", "replace")


#: ST elementary types and their ctypes / sizes (for the ST-vs-Python agreement test).
ST_TYPES: dict[str, type] = {
    "BOOL": ctypes.c_uint8,
    "USINT": ctypes.c_uint8,
    "BYTE": ctypes.c_uint8,
    "UINT": ctypes.c_uint16,
    "WORD": ctypes.c_uint16,
    "UDINT": ctypes.c_uint32,
    "DWORD": ctypes.c_uint32,
    "LREAL": ctypes.c_double,
    "E_CableRefCommand": ctypes.c_uint16,
    "E_CableRefState": ctypes.c_uint16,
    "E_CableRefError": ctypes.c_uint32,
}

#: The PC-written structures and their symbol; each must fit one 4 KB request.
PC_WRITTEN = {SYM_COMMAND: CableRefCommand, SYM_PC_HEARTBEAT: CableRefHeartbeat}
#: Room in one ADS write request for data (4096 - AMS/TCP header 38 - write header 12).
MAX_WRITE_BYTES = 4096 - 38 - 12

assert ctypes.sizeof(CableRefCommand) <= MAX_WRITE_BYTES


def samples_per_chunk(n_cables: int) -> int:
    """Set-point samples in one command chunk for ``n_cables`` cables."""
    if not 1 <= n_cables <= MAX_CABLES:
        raise ValueError(f"n_cables: must be in 1..{MAX_CABLES}, got {n_cables}")
    return CHUNK_VALUES // n_cables


__all__ = [
    "CHUNK_VALUES",
    "CLIENT_NAME_BYTES",
    "CYCLE_S",
    "HEARTBEAT_TIMEOUT_MS",
    "INTERFACE_VERSION",
    "MAX_CABLES",
    "OWNER_TIMEOUT_MS",
    "PREFILL_SAMPLES",
    "RING_SAMPLES",
    "SYMBOLS",
    "SYM_COMMAND",
    "SYM_INTERFACE_VERSION",
    "SYM_PC_HEARTBEAT",
    "SYM_STATUS",
    "TORN_TIMEOUT_MS",
    "CableRefCommand",
    "CableRefHeartbeat",
    "CableRefStatus",
    "Command",
    "PlcErrorId",
    "State",
    "client_name",
    "samples_per_chunk",
]
