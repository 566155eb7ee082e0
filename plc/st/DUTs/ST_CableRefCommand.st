// GENERATED from plc/CableRef/DUTs/ST_CableRefCommand.TcDUT: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// The command mailbox, written by the PC in ONE ADS write (3956 bytes < 4 KB).
// Mirror: cableref.plc.interface.CableRefCommand. The PLC latches it only when head = tail
// and head <> stStatus.seq_ack (a new, complete command).
// pack_mode 1 (no padding) with every member at a multiple of its own size: the same layout on
// x64 and on ARM controllers, where an unaligned LREAL is slow or faults.
{attribute 'pack_mode' := '1'}
TYPE ST_CableRefCommand :
STRUCT
    head        : UDINT;                    // sequence number (= seq_ack + 1), first bytes
    command     : E_CableRefCommand;
    n_cables    : UINT;                     // cables the PC plans with; must match the PLC
    target_pose : ARRAY[0..5] OF LREAL;     // [x, y, z, a, b, c] in m and rad, R = Rz(c) Ry(b) Rx(a)
    duration    : LREAL;                    // s; MOVE_POSE: move time T
    total_count : UDINT;                    // MOVE_CABLES: set-points of the whole move
    chunk_start : UDINT;                    // MOVE_CABLES: index of the chunk's first set-point
    chunk_count : UDINT;                    // MOVE_CABLES: set-points in this chunk
    client_id   : UDINT;                    // the sending client (<> 0, random per connection); see stStatus.owner_id
    client_name : ARRAY[0..31] OF BYTE;     // who it is, ASCII, NUL-padded ("host pid 4711"); puts setpoints at byte 112
    setpoints   : ARRAY[0..479] OF LREAL;   // CHUNK_VALUES lengths in m, sample k cable i at k * n_cables + i
    tail        : UDINT;                    // the same sequence number, last bytes
END_STRUCT
END_TYPE
