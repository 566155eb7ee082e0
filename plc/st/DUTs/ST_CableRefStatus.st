// GENERATED from plc/CableRef/DUTs/ST_CableRefStatus.TcDUT: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// The status, published by the PLC every cycle; the PC polls it (one read by handle).
// Mirror: cableref.plc.interface.CableRefStatus
// pack_mode 1 with every member at a multiple of its own size (see ST_CableRefCommand).
{attribute 'pack_mode' := '1'}
TYPE ST_CableRefStatus :
STRUCT
    seq_ack        : UDINT;                    // sequence of the last latched (processed) command
    state          : E_CableRefState;
    active_command : E_CableRefCommand;        // command of the current / last move
    error_id       : E_CableRefError;
    error_seq      : UDINT;                    // sequence of the command the error belongs to
    move_seq       : UDINT;                    // sequence of the command that started the move
    boot_id        : UDINT;                    // new value at every PLC start
    heartbeat      : UDINT;                    // PLC cycle counter (PLC heartbeat)
    pc_heartbeat   : UDINT;                    // last PC heartbeat seen
    ring_read      : UDINT;                    // set-points of the move consumed
    ring_write     : UDINT;                    // set-points of the move received
    total_count    : UDINT;                    // set-points of the move
    n_cables       : UINT;                     // cables of the PLC's robot
    pose_valid     : BOOL;                     // pose is the commanded pose
    reserved       : BYTE;
    owner_id       : UDINT;                    // the client that holds the claim, 0: none (only its commands are obeyed)
    owner_age      : UDINT;                    // cycles since the owner's last sign of life (heartbeat, command)
    ack_client     : UDINT;                    // client_id of the command seq_ack acknowledges
    ack_result     : E_CableRefError;          // its result: NONE, NOT_OWNER (refused, nothing changed) or an error
    owner_name     : ARRAY[0..31] OF BYTE;     // the owner's client_name, NUL-padded
    move_time      : LREAL;                    // s since the move started
    pose           : ARRAY[0..5] OF LREAL;     // r_d,CNC and R_OP_d,CNC as [x, y, z, a, b, c]
    lengths_cmd    : ARRAY[0..11] OF LREAL;    // last commanded cable set-points, m
    lengths_act    : ARRAY[0..11] OF LREAL;    // actual cable lengths from the drives, m
END_STRUCT
END_TYPE
