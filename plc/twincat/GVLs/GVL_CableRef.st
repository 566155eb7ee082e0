// The ADS symbols of the PC <-> PLC interface (access by handle: GVL_CableRef.<name>).
{attribute 'qualified_only'}
VAR_GLOBAL
    stCommand    : ST_CableRefCommand;  // written by the PC, one request per command
    stStatus     : ST_CableRefStatus;   // written by the PLC every cycle, read by the PC
    nPcHeartbeat : UDINT;               // written by the PC every 50 ms (any change counts)
END_VAR
