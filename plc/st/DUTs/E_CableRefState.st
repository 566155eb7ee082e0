// GENERATED from plc/CableRef/DUTs/E_CableRefState.TcDUT: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// State of the bridge FB (ST_CableRefStatus.state). Mirror: cableref.plc.interface.State
{attribute 'qualified_only'}
{attribute 'strict'}
TYPE E_CableRefState :
(
    IDLE  := 0,   // no move (after start, HALT or RESET)
    BUSY  := 1,   // a move runs (or waits for its prefill)
    DONE  := 2,   // the last move ended normally
    ERROR := 3    // halted on an error; only HALT and RESET are accepted
) UINT;
END_TYPE
