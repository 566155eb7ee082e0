// What FB_CableRefBridge needs from the CNC for MOVE_POSE (on IPAnema 3 the TwinCAT CNC
// interpolates the septic move and runs the pulley IK). The simulated PLC implements it with
// cableref.Trajectory of the nominal robot.
INTERFACE I_CableRefCnc
METHOD StartMove : BOOL              // FALSE: target unreachable or beyond the limits
VAR_INPUT
    aStart    : ARRAY[0..5] OF LREAL;
    aTarget   : ARRAY[0..5] OF LREAL;
    fDuration : LREAL;               // s
END_VAR
END_METHOD
METHOD Step : BOOL                   // one cycle; TRUE while the move runs
VAR_OUTPUT
    aPose      : ARRAY[0..5] OF LREAL;
    aSetpoints : ARRAY[0..11] OF LREAL;
END_VAR
END_METHOD
METHOD Stop                          // stop at the current sample
END_METHOD
END_INTERFACE
