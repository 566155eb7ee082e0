// GENERATED from plc/CableRef/POUs/FB_CableRefCnc.TcPOU: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// The machine's CNC behind I_CableRefCnc: a SKELETON, to be written for each machine (see
// plc/README.md, "What you write for your machine"). As shipped it compiles and refuses every
// MOVE_POSE (BAD_POSE), so nothing moves until the CNC calls below are filled in; MOVE_CABLES
// (streamed set-points) does not use it.
FUNCTION_BLOCK FB_CableRefCnc IMPLEMENTS I_CableRefCnc
VAR
    aPose      : ARRAY[0..5] OF LREAL;    // the CNC's commanded pose [x, y, z, a, b, c]
    aSetpoints : ARRAY[0..11] OF LREAL;   // its cable set-points (pulley IK of aPose), m
    bHomed     : BOOL;                    // TRUE once the machine's homing gave a pose
    bMoving    : BOOL;
END_VAR
END_FUNCTION_BLOCK

METHOD GetPose : BOOL
VAR_OUTPUT
    aPose      : ARRAY[0..5] OF LREAL;
    aSetpoints : ARRAY[0..11] OF LREAL;
END_VAR
// Called once at PLC start. Return the CNC channel's current commanded pose (its actual position
// in the machine frame, Euler triplet R = Rz(c) Ry(b) Rx(a)) and the cable set-points of that
// pose, with TRUE; FALSE while the machine is not homed (MOVE_POSE is then NOT_READY).
aPose := THIS^.aPose;
aSetpoints := THIS^.aSetpoints;
GetPose := bHomed;
END_METHOD

METHOD StartMove : E_CableRefError
VAR_INPUT
    aStart    : ARRAY[0..5] OF LREAL;
    aTarget   : ARRAY[0..5] OF LREAL;
    fDuration : LREAL;
END_VAR
VAR_OUTPUT
    nSamples  : UDINT;
END_VAR
// Plan the septic move aStart -> aTarget in fDuration s on the CNC channel (line + rotation
// geodesic, pulley IK per sample), check every sample against the cable limits, and arm it.
// Return NONE with nSamples = the 1 ms cycles it takes (fDuration * 1000 + 1), LIMITS when a
// sample leaves the limits, BAD_POSE when aTarget is unreachable. Nothing may move yet.
nSamples := 0;
StartMove := E_CableRefError.BAD_POSE;  // the skeleton refuses: write the CNC call here
END_METHOD

METHOD Step : BOOL
VAR_OUTPUT
    aPose      : ARRAY[0..5] OF LREAL;
    aSetpoints : ARRAY[0..11] OF LREAL;
END_VAR
// Called once per 1 ms cycle while the move runs: advance the CNC by one sample and output its
// commanded pose and cable set-points. Return FALSE with the move's last sample (then the bridge
// reports DONE), TRUE before.
aPose := THIS^.aPose;
aSetpoints := THIS^.aSetpoints;
Step := FALSE;
END_METHOD

METHOD Stop
// Stop the CNC at the current sample (HALT, heartbeat loss, an error): hold the set-points; the
// pose of the last Step stays the commanded pose.
bMoving := FALSE;
END_METHOD
