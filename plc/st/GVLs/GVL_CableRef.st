// GENERATED from plc/CableRef/GVLs/GVL_CableRef.TcGVL: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// The ADS symbols of the PC <-> PLC interface (access by handle: GVL_CableRef.<name>).
{attribute 'qualified_only'}
VAR_GLOBAL
    stCommand    : ST_CableRefCommand;  // written by the PC, one request per command
    stStatus     : ST_CableRefStatus;   // written by the PLC every cycle, read by the PC
    stPcHeartbeat : ST_CableRefHeartbeat; // written by the PC every 50 ms (the owner's counts)
    // read by the PC at connect: two layouts of the same size must not talk to each other
    nInterfaceVersion : UDINT := GVL_CableRefParams.INTERFACE_VERSION;
END_VAR
