// GENERATED from plc/CableRef/GVLs/GVL_CableRefParams.TcGVL: do not edit (edit the TwinCAT file, then run
// python -m cableref.plc.project --write-views).
// Fixed sizes and timeouts of the interface. Mirror: constants of cableref.plc.interface
{attribute 'qualified_only'}
VAR_GLOBAL CONSTANT
    // Bump whenever a declaration of the interface changes (DUTs, GVL_CableRef, these constants);
    // the PC refuses a PLC whose GVL_CableRef.nInterfaceVersion differs from its own.
    INTERFACE_VERSION    : UDINT := 4;
    MAX_CABLES           : UINT := 12;    // array size of every per-cable field
    CHUNK_VALUES         : UDINT := 480;  // LREAL set-points per mailbox chunk
    RING_SAMPLES         : UDINT := 2048; // ring buffer capacity in set-points (2.048 s)
    PREFILL_SAMPLES      : UDINT := 200;  // MOVE_CABLES starts with this many (or all) buffered
    HEARTBEAT_TIMEOUT_MS : UDINT := 200;  // PC heartbeat silence that halts a move
    TORN_TIMEOUT_MS      : UDINT := 20;   // head <> tail this long is reported as TORN_COMMAND
    OWNER_TIMEOUT_MS     : UDINT := 5000; // owner silence that frees its claim (> the PC's reconnect window)
END_VAR
