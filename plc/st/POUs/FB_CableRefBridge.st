// GENERATED from plc/CableRef/POUs/FB_CableRefBridge.TcPOU: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// The PLC side of the cableref ADS bridge; call once per 1 ms task cycle (MAIN).
// - latches GVL_CableRef.stCommand only when head = tail and head <> seq_ack;
//   head <> tail for TORN_TIMEOUT_MS cycles is reported as TORN_COMMAND (never latched);
// - MOVE_CABLES chunks are copied into aRing; one set-point is consumed per cycle;
// - halts (holds the last set-point) and goes to ERROR when the PC heartbeat stops during a move;
// - obeys one client, the owner (stStatus.owner_id): the first command of a client claims a free
//   PLC; another client's commands are acknowledged as refused (ack_result NOT_OWNER) and change
//   nothing; the claim is freed by RELEASE or after OWNER_TIMEOUT_MS without the owner's heartbeat.
// The simulated PLC (cableref.plc.simplc) runs this very source, translated to Python at start-up.
FUNCTION_BLOCK FB_CableRefBridge
VAR_INPUT
    ipCnc          : I_CableRefCnc;                 // MOVE_POSE executor
    nCables        : UINT;                          // cables of this robot (<= MAX_CABLES)
    aLimitMin      : ARRAY[0..11] OF LREAL;         // cable length limits, m
    aLimitMax      : ARRAY[0..11] OF LREAL;
    aActualLengths : ARRAY[0..11] OF LREAL;         // from the drives, m
    nBootId        : UDINT;                         // set once at PLC start (e.g. from the RTC)
    bOperatorHalt  : BOOL;                          // TRUE: halt the move (the machine's stop)
END_VAR
VAR_OUTPUT
    aSetpoints     : ARRAY[0..11] OF LREAL;         // to the drives, m
    bEnable        : BOOL;                          // FALSE: hold (drives stop at aSetpoints)
    bNewSetpoint   : BOOL;                          // TRUE in a cycle that took a new set-point
END_VAR
VAR
    aRing          : ARRAY[0..2047, 0..11] OF LREAL;  // RING_SAMPLES x MAX_CABLES
    aPoseEnd       : ARRAY[0..5] OF LREAL;
    nLastPcBeat    : UDINT;
    nLastPcClient  : UDINT;                         // the client of the last heartbeat seen
    bBeat          : BOOL;                          // the owner's heartbeat changed this cycle
    nBeatAge       : UDINT;                         // cycles since the owner's last sign of life
    nTornAge       : UDINT;
    nTornReported  : UDINT;
    bStarted       : BOOL;
    bInitDone      : BOOL;
    bBusyPose      : BOOL;
    eErr           : E_CableRefError;
    nHead          : UDINT;
    nSlot          : UDINT;
    i              : UDINT;
    k              : UDINT;
    c              : UINT;
    fValue         : LREAL;
END_VAR
// --- first cycle: the CNC's pose and set-points are the commanded state
IF NOT bInitDone THEN
    bInitDone := TRUE;
    GVL_CableRef.stStatus.state := E_CableRefState.IDLE;
    GVL_CableRef.stStatus.pose_valid := ipCnc.GetPose(aPose => GVL_CableRef.stStatus.pose,
                                                      aSetpoints => aSetpoints);
END_IF
bNewSetpoint := FALSE;
IF bOperatorHalt THEN
    M_Stop();
END_IF

// --- heartbeats
GVL_CableRef.stStatus.heartbeat := GVL_CableRef.stStatus.heartbeat + 1;
GVL_CableRef.stStatus.boot_id := nBootId;
GVL_CableRef.stStatus.n_cables := nCables;
// only the owner's heartbeat counts: another client's keeps neither a move nor the claim alive
bBeat := FALSE;
IF GVL_CableRef.stPcHeartbeat.count <> nLastPcBeat
   OR GVL_CableRef.stPcHeartbeat.client_id <> nLastPcClient THEN
    nLastPcBeat := GVL_CableRef.stPcHeartbeat.count;
    nLastPcClient := GVL_CableRef.stPcHeartbeat.client_id;
    bBeat := GVL_CableRef.stStatus.owner_id <> 0 AND nLastPcClient = GVL_CableRef.stStatus.owner_id;
END_IF
IF bBeat THEN
    nBeatAge := 0;
ELSIF nBeatAge < 16#FFFFFFFF THEN
    nBeatAge := nBeatAge + 1;
END_IF
GVL_CableRef.stStatus.pc_heartbeat := nLastPcBeat;
IF GVL_CableRef.stStatus.state = E_CableRefState.BUSY
   AND nBeatAge > GVL_CableRefParams.HEARTBEAT_TIMEOUT_MS THEN
    M_Fail(eError := E_CableRefError.HEARTBEAT_LOST, nSeq := GVL_CableRef.stStatus.move_seq);
END_IF
IF GVL_CableRef.stStatus.owner_id <> 0 AND nBeatAge > GVL_CableRefParams.OWNER_TIMEOUT_MS THEN
    M_Release();                                    // the owner is gone: the PLC is free again
END_IF
IF GVL_CableRef.stStatus.owner_id <> 0 THEN
    GVL_CableRef.stStatus.owner_age := nBeatAge;
ELSE
    GVL_CableRef.stStatus.owner_age := 0;
END_IF

// --- the mailbox: latch only a complete (head = tail), new (head <> seq_ack) command
nHead := GVL_CableRef.stCommand.head;
IF nHead <> GVL_CableRef.stCommand.tail THEN
    nTornAge := nTornAge + 1;
    IF nTornAge >= GVL_CableRefParams.TORN_TIMEOUT_MS AND nTornReported <> nHead THEN
        nTornReported := nHead;
        M_Fail(eError := E_CableRefError.TORN_COMMAND, nSeq := nHead);
    END_IF
ELSE
    nTornAge := 0;
    IF nHead <> GVL_CableRef.stStatus.seq_ack THEN
        eErr := M_Latch();
        GVL_CableRef.stStatus.seq_ack := nHead;
        GVL_CableRef.stStatus.ack_client := GVL_CableRef.stCommand.client_id;
        GVL_CableRef.stStatus.ack_result := eErr;
        IF eErr <> E_CableRefError.NOT_OWNER THEN   // refused: the owner's state is untouched
            nBeatAge := 0;                          // the owner's command is a sign of life too
            IF eErr <> E_CableRefError.NONE THEN
                M_Fail(eError := eErr, nSeq := nHead);
            END_IF
        END_IF
    END_IF
END_IF

// --- motion: one set-point per cycle
bEnable := GVL_CableRef.stStatus.state = E_CableRefState.BUSY;
IF GVL_CableRef.stStatus.state = E_CableRefState.BUSY THEN
    IF GVL_CableRef.stStatus.active_command = E_CableRefCommand.MOVE_POSE THEN
        IF NOT ipCnc.Step(aPose => GVL_CableRef.stStatus.pose, aSetpoints => aSetpoints) THEN
            GVL_CableRef.stStatus.state := E_CableRefState.DONE;
        END_IF
        bNewSetpoint := TRUE;
        GVL_CableRef.stStatus.ring_read := GVL_CableRef.stStatus.ring_read + 1;
    ELSE
        IF NOT bStarted AND GVL_CableRef.stStatus.ring_write >=
           MIN(GVL_CableRef.stStatus.total_count, GVL_CableRefParams.PREFILL_SAMPLES) THEN
            bStarted := TRUE;
            GVL_CableRef.stStatus.pose_valid := FALSE;
        END_IF
        IF bStarted THEN
            IF GVL_CableRef.stStatus.ring_read >= GVL_CableRef.stStatus.ring_write THEN
                M_Fail(eError := E_CableRefError.UNDERRUN, nSeq := GVL_CableRef.stStatus.move_seq);
            ELSE
                nSlot := GVL_CableRef.stStatus.ring_read MOD GVL_CableRefParams.RING_SAMPLES;
                FOR c := 0 TO nCables - 1 DO
                    aSetpoints[c] := aRing[nSlot, c];
                END_FOR
                bNewSetpoint := TRUE;
                GVL_CableRef.stStatus.ring_read := GVL_CableRef.stStatus.ring_read + 1;
                IF GVL_CableRef.stStatus.ring_read >= GVL_CableRef.stStatus.total_count THEN
                    GVL_CableRef.stStatus.pose := aPoseEnd;
                    GVL_CableRef.stStatus.pose_valid := TRUE;
                    GVL_CableRef.stStatus.state := E_CableRefState.DONE;
                END_IF
            END_IF
        END_IF
    END_IF
    GVL_CableRef.stStatus.move_time := UDINT_TO_LREAL(GVL_CableRef.stStatus.ring_read) * 0.001;
END_IF
FOR c := 0 TO nCables - 1 DO
    GVL_CableRef.stStatus.lengths_cmd[c] := aSetpoints[c];
    GVL_CableRef.stStatus.lengths_act[c] := aActualLengths[c];
END_FOR
END_FUNCTION_BLOCK

METHOD PRIVATE M_Fail
VAR_INPUT
    eError : E_CableRefError;
    nSeq   : UDINT;
END_VAR
M_Stop();
GVL_CableRef.stStatus.state := E_CableRefState.ERROR;
GVL_CableRef.stStatus.error_id := eError;
GVL_CableRef.stStatus.error_seq := nSeq;
END_METHOD

METHOD PRIVATE M_Stop
IF GVL_CableRef.stStatus.state = E_CableRefState.BUSY THEN
    IF GVL_CableRef.stStatus.active_command = E_CableRefCommand.MOVE_POSE THEN
        ipCnc.Stop();                                   // the CNC keeps its pose valid
    ELSIF bStarted THEN
        GVL_CableRef.stStatus.pose_valid := FALSE;      // stopped along streamed lengths
    END_IF
    GVL_CableRef.stStatus.state := E_CableRefState.IDLE;
END_IF
bStarted := FALSE;
END_METHOD

METHOD PRIVATE M_Latch : E_CableRefError
VAR
    nStart   : UDINT;
    nCount   : UDINT;
    nSamples : UDINT;
    eCnc     : E_CableRefError;
END_VAR
// the owner first: a command of another client changes nothing, whatever it says
IF GVL_CableRef.stCommand.client_id = 0
   OR (GVL_CableRef.stStatus.owner_id <> 0
       AND GVL_CableRef.stCommand.client_id <> GVL_CableRef.stStatus.owner_id) THEN
    M_Latch := E_CableRefError.NOT_OWNER; RETURN;
END_IF
IF GVL_CableRef.stStatus.owner_id = 0 THEN          // a free PLC: the first command claims it
    GVL_CableRef.stStatus.owner_id := GVL_CableRef.stCommand.client_id;
    GVL_CableRef.stStatus.owner_name := GVL_CableRef.stCommand.client_name;
END_IF
IF GVL_CableRef.stCommand.head <> GVL_CableRef.stStatus.seq_ack + 1 THEN
    M_Latch := E_CableRefError.BAD_SEQUENCE; RETURN;
END_IF
CASE GVL_CableRef.stCommand.command OF
E_CableRefCommand.CLAIM:
    GVL_CableRef.stStatus.owner_name := GVL_CableRef.stCommand.client_name;
    M_Latch := E_CableRefError.NONE; RETURN;
E_CableRefCommand.RELEASE:
    M_Stop();                                       // nobody would watch the move any more
    M_Release();
    M_Latch := E_CableRefError.NONE; RETURN;
E_CableRefCommand.RESET:
    IF GVL_CableRef.stStatus.state = E_CableRefState.ERROR THEN
        GVL_CableRef.stStatus.state := E_CableRefState.IDLE;
        GVL_CableRef.stStatus.error_id := E_CableRefError.NONE;
        GVL_CableRef.stStatus.error_seq := 0;
    END_IF
    M_Latch := E_CableRefError.NONE; RETURN;
E_CableRefCommand.HALT:
    M_Stop();
    M_Latch := E_CableRefError.NONE; RETURN;
E_CableRefCommand.SET_POSE:
    M_Latch := M_SetPose(); RETURN;
E_CableRefCommand.MOVE_POSE, E_CableRefCommand.MOVE_CABLES:
    ;
ELSE
    M_Latch := E_CableRefError.BAD_COMMAND; RETURN;
END_CASE
IF GVL_CableRef.stCommand.n_cables <> nCables THEN
    M_Latch := E_CableRefError.BAD_CABLE_COUNT; RETURN;
END_IF
IF GVL_CableRef.stStatus.state = E_CableRefState.ERROR THEN
    M_Latch := E_CableRefError.NOT_READY; RETURN;
END_IF

IF GVL_CableRef.stCommand.command = E_CableRefCommand.MOVE_POSE THEN
    IF GVL_CableRef.stStatus.state = E_CableRefState.BUSY THEN
        M_Latch := E_CableRefError.BUSY; RETURN;
    ELSIF NOT GVL_CableRef.stStatus.pose_valid THEN
        M_Latch := E_CableRefError.NOT_READY; RETURN;
    ELSIF NOT (GVL_CableRef.stCommand.duration > 0) THEN      // also rejects NaN
        M_Latch := E_CableRefError.BAD_POSE; RETURN;
    END_IF
    eCnc := ipCnc.StartMove(aStart := GVL_CableRef.stStatus.pose,
                            aTarget := GVL_CableRef.stCommand.target_pose,
                            fDuration := GVL_CableRef.stCommand.duration, nSamples => nSamples);
    IF eCnc <> E_CableRefError.NONE THEN
        M_Latch := eCnc; RETURN;
    END_IF
    M_Begin();
    GVL_CableRef.stStatus.total_count := nSamples;
    GVL_CableRef.stStatus.ring_write := nSamples;
    M_Latch := E_CableRefError.NONE; RETURN;
END_IF

// MOVE_CABLES: one chunk
nStart := GVL_CableRef.stCommand.chunk_start;
nCount := GVL_CableRef.stCommand.chunk_count;
IF nCount < 1 OR nCount * nCables > GVL_CableRefParams.CHUNK_VALUES THEN
    M_Latch := E_CableRefError.BAD_COMMAND; RETURN;
END_IF
IF nStart = 0 THEN
    IF GVL_CableRef.stStatus.state = E_CableRefState.BUSY THEN
        M_Latch := E_CableRefError.BUSY; RETURN;
    ELSIF GVL_CableRef.stCommand.total_count < nCount THEN
        M_Latch := E_CableRefError.BAD_COMMAND; RETURN;
    END_IF
ELSIF GVL_CableRef.stStatus.state <> E_CableRefState.BUSY
      OR GVL_CableRef.stStatus.active_command <> E_CableRefCommand.MOVE_CABLES
      OR nStart <> GVL_CableRef.stStatus.ring_write THEN
    M_Latch := E_CableRefError.CHUNK_GAP; RETURN;
ELSIF nStart + nCount > GVL_CableRef.stStatus.total_count THEN
    M_Latch := E_CableRefError.BAD_COMMAND; RETURN;
ELSIF GVL_CableRef.stStatus.ring_write + nCount - GVL_CableRef.stStatus.ring_read
      > GVL_CableRefParams.RING_SAMPLES THEN
    M_Latch := E_CableRefError.RING_OVERFLOW; RETURN;
END_IF
FOR k := 0 TO nCount * nCables - 1 DO
    fValue := GVL_CableRef.stCommand.setpoints[k];
    c := UDINT_TO_UINT(k MOD nCables);
    IF NOT (fValue >= aLimitMin[c] AND fValue <= aLimitMax[c]) THEN   // also rejects NaN
        M_Latch := E_CableRefError.LIMITS; RETURN;
    END_IF
END_FOR
IF nStart = 0 THEN
    M_Begin();
    GVL_CableRef.stStatus.total_count := GVL_CableRef.stCommand.total_count;
    aPoseEnd := GVL_CableRef.stCommand.target_pose;
END_IF
FOR i := 0 TO nCount - 1 DO
    nSlot := (GVL_CableRef.stStatus.ring_write + i) MOD GVL_CableRefParams.RING_SAMPLES;
    FOR c := 0 TO nCables - 1 DO
        aRing[nSlot, c] := GVL_CableRef.stCommand.setpoints[i * nCables + c];
    END_FOR
END_FOR
GVL_CableRef.stStatus.ring_write := GVL_CableRef.stStatus.ring_write + nCount;
M_Latch := E_CableRefError.NONE;
END_METHOD

METHOD PRIVATE M_Release
VAR
    n : UINT;
END_VAR
GVL_CableRef.stStatus.owner_id := 0;
FOR n := 0 TO 31 DO
    GVL_CableRef.stStatus.owner_name[n] := 0;
END_FOR
END_METHOD

METHOD PRIVATE M_Begin
GVL_CableRef.stStatus.state := E_CableRefState.BUSY;
GVL_CableRef.stStatus.active_command := GVL_CableRef.stCommand.command;
GVL_CableRef.stStatus.move_seq := GVL_CableRef.stCommand.head;
GVL_CableRef.stStatus.ring_read := 0;
GVL_CableRef.stStatus.ring_write := 0;
GVL_CableRef.stStatus.move_time := 0;
bStarted := FALSE;
END_METHOD

METHOD PRIVATE M_SetPose : E_CableRefError
VAR
    n : UINT;
END_VAR
// SET_POSE: the PC re-references the commanded pose (after a MOVE_CABLES move stopped part-way
// the PLC, which has no FK, does not know it; the PC sends the FK of the held set-points).
// Accepted while nothing moves; nothing moves.
IF GVL_CableRef.stStatus.state = E_CableRefState.BUSY THEN
    M_SetPose := E_CableRefError.BUSY; RETURN;
ELSIF GVL_CableRef.stStatus.state = E_CableRefState.ERROR THEN
    M_SetPose := E_CableRefError.NOT_READY; RETURN;
END_IF
FOR n := 0 TO 5 DO
    IF NOT (ABS(GVL_CableRef.stCommand.target_pose[n]) < 1000.0) THEN   // also rejects NaN
        M_SetPose := E_CableRefError.BAD_POSE; RETURN;
    END_IF
END_FOR
GVL_CableRef.stStatus.pose := GVL_CableRef.stCommand.target_pose;
GVL_CableRef.stStatus.pose_valid := TRUE;
M_SetPose := E_CableRefError.NONE;
END_METHOD
