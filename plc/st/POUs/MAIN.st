// GENERATED from plc/CableRef/POUs/MAIN.TcPOU: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// The 1 ms task (PlcTask): the bridge between the ADS symbols and the drives.
PROGRAM MAIN
VAR
    fbBridge  : FB_CableRefBridge;
    fbCnc     : FB_CableRefCnc;           // the machine's CNC channel behind I_CableRefCnc
    aActual   : ARRAY[0..11] OF LREAL;    // link to the drives' actual positions (I/O), m
    aLimitMin : ARRAY[0..11] OF LREAL := [12(1.0)];   // the machine's cable limits, m
    aLimitMax : ARRAY[0..11] OF LREAL := [12(20.0)];
    nBootId   : UDINT;
    bInit     : BOOL := TRUE;
END_VAR
IF bInit THEN
    // any value that changes from one PLC start to the next (Tc2_System: 100 ns since 1601)
    nBootId := ULINT_TO_UDINT(F_GetSystemTime() / 10000);
    bInit := FALSE;
END_IF
fbBridge(ipCnc := fbCnc, nCables := 8, aLimitMin := aLimitMin, aLimitMax := aLimitMax,
         aActualLengths := aActual, nBootId := nBootId);
// fbBridge.aSetpoints go to the cable drives (NC axes / CoE set-points) while fbBridge.bEnable.
END_PROGRAM
