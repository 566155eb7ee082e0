// 1 ms task: the bridge between the ADS symbols and the drives.
PROGRAM MAIN
VAR
    fbBridge  : FB_CableRefBridge;
    fbCnc     : FB_CableRefCnc;      // site-specific: implements I_CableRefCnc on the CNC channel
    aActual   : ARRAY[0..11] OF LREAL;   // mapped from the drives (I/O)
    aLimitMin : ARRAY[0..11] OF LREAL := [12(1.0)];
    aLimitMax : ARRAY[0..11] OF LREAL := [12(20.0)];
    nBootId   : UDINT;
    bInit     : BOOL := TRUE;
    fbTime    : GETSYSTEMTIME;
END_VAR
IF bInit THEN
    fbTime(timeLoDW => nBootId);      // any value that changes from one PLC start to the next
    bInit := FALSE;
END_IF
fbBridge(ipCnc := fbCnc, nCables := 8, aLimitMin := aLimitMin, aLimitMax := aLimitMax,
         aActualLengths := aActual, nBootId := nBootId);
// fbBridge.aSetpoints and fbBridge.bEnable go to the cable drives (NC axes / CoE set-points).
END_PROGRAM
