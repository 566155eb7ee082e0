"""AMS/TCP and ADS served by the simulated PLC as a TwinCAT 3.1 runtime answers them: the wire
format (:mod:`.protocol`), the symbol table (:mod:`.symbols`), the ADS device on the PLC's memory
(:mod:`.device`) and the router on port 48898 (:mod:`.server`). pyads stays the PC-side client."""

from cableref.plc.ams.device import AdsDevice
from cableref.plc.ams.protocol import AdsFault
from cableref.plc.ams.server import AmsServer
from cableref.plc.ams.symbols import SymbolTable

__all__ = ["AdsDevice", "AdsFault", "AmsServer", "SymbolTable"]
