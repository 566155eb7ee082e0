// GENERATED from plc/CableRef/DUTs/E_CableRefError.TcDUT: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// Error ids (ST_CableRefStatus.error_id). Mirror: cableref.plc.interface.PlcErrorId
{attribute 'qualified_only'}
{attribute 'strict'}
TYPE E_CableRefError :
(
    NONE            := 0,
    TORN_COMMAND    := 1,   // head <> tail for longer than TORN_TIMEOUT_MS: not latched
    HEARTBEAT_LOST  := 2,   // the PC heartbeat stopped during a move: halted
    BAD_COMMAND     := 3,   // unknown command id or bad chunk count
    BAD_SEQUENCE    := 4,   // head <> seq_ack + 1
    BAD_CABLE_COUNT := 5,   // n_cables differs from the PLC's
    CHUNK_GAP       := 6,   // chunk_start <> ring_write, or a chunk without a running move
    RING_OVERFLOW   := 7,   // the chunk does not fit in the ring buffer
    UNDERRUN        := 8,   // the ring ran empty before the last set-point
    LIMITS          := 9,   // a set-point outside the cable length limits
    BAD_POSE        := 10,  // MOVE_POSE target unreachable or duration <= 0
    BUSY            := 11,  // a new move while one runs
    NOT_READY       := 12,  // a move while in ERROR, or MOVE_POSE with an unknown pose
    HALTED          := 13,  // reserved: the move was stopped by HALT
    NOT_OWNER       := 14   // a command of a client other than the live owner: refused, nothing changes
) UDINT;
END_TYPE
