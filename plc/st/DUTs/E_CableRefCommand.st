// GENERATED from plc/CableRef/DUTs/E_CableRefCommand.TcDUT: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// Command ids of the mailbox (ST_CableRefCommand.command). Mirror: cableref.plc.interface.Command
{attribute 'qualified_only'}
{attribute 'strict'}
TYPE E_CableRefCommand :
(
    NONE        := 0,   // nothing (a zeroed mailbox)
    MOVE_POSE   := 1,   // septic move to target_pose in duration; the CNC interpolates, runs IK
    MOVE_CABLES := 2,   // one chunk of streamed set-points; chunk_start = 0 starts a new move
    HALT        := 3,   // stop now, hold the last set-point -> IDLE
    RESET       := 4,   // acknowledge an error: ERROR -> IDLE
    CLAIM       := 5,   // take the claim (owner_id := client_id) while no other live client holds it
    RELEASE     := 6,   // give the claim up (halts a running move first)
    SET_POSE    := 7    // re-reference: pose := target_pose (the PC's FK of the held set-points)
) UINT;
END_TYPE
