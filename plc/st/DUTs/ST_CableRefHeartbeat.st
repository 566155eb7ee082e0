// GENERATED from plc/CableRef/DUTs/ST_CableRefHeartbeat.TcDUT: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// The PC heartbeat, written by the PC every 50 ms in one request (8 bytes).
// Mirror: cableref.plc.interface.CableRefHeartbeat. Only the owner's (client_id = stStatus.owner_id)
// counts: another client's heartbeat neither keeps a move alive nor the claim.
{attribute 'pack_mode' := '1'}
TYPE ST_CableRefHeartbeat :
STRUCT
    client_id : UDINT;                      // the writing client (ST_CableRefCommand.client_id)
    count     : UDINT;                      // changes at every write (any change counts)
END_STRUCT
END_TYPE
