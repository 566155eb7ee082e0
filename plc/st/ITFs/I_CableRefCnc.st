// GENERATED from plc/CableRef/ITFs/I_CableRefCnc.TcIO: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// What FB_CableRefBridge needs from the CNC for MOVE_POSE (on IPAnema 3 the TwinCAT CNC
// interpolates the septic move and runs the pulley IK). FB_CableRefCnc is the skeleton the
// machine's engineer fills in; the simulated PLC binds a Python implementation (cableref.Trajectory
// of the nominal robot).
INTERFACE I_CableRefCnc
END_INTERFACE

METHOD GetPose : BOOL               // at PLC start: TRUE when the CNC knows its pose (homed)
VAR_OUTPUT
    aPose      : ARRAY[0..5] OF LREAL;    // commanded pose [x, y, z, a, b, c], m and rad
    aSetpoints : ARRAY[0..11] OF LREAL;   // the cable set-points of that pose, m
END_VAR
END_METHOD

METHOD StartMove : E_CableRefError  // NONE, or LIMITS / BAD_POSE (nothing moves then)
VAR_INPUT
    aStart    : ARRAY[0..5] OF LREAL;
    aTarget   : ARRAY[0..5] OF LREAL;
    fDuration : LREAL;                    // s, > 0
END_VAR
VAR_OUTPUT
    nSamples  : UDINT;                    // cycles the move takes (Step calls)
END_VAR
END_METHOD

METHOD Step : BOOL                  // one cycle; FALSE with the move's last sample
VAR_OUTPUT
    aPose      : ARRAY[0..5] OF LREAL;
    aSetpoints : ARRAY[0..11] OF LREAL;
END_VAR
END_METHOD

METHOD Stop                         // stop at the current sample (the pose stays valid)
END_METHOD
