"""The PLC side: the ADS interface (``interface``), the bridge :class:`AdsController`, and the
simulated PLC :class:`SimulatedPlc` (pyads test server + 1 ms consumer) with its :class:`Plant`.
"""

from cableref.plc.bridge import AdsController, AdsPlcError
from cableref.plc.interface import Command, PlcErrorId, State
from cableref.plc.simplc import Plant, RecordingPlant, SimulatedPlc

__all__ = [
    "AdsController",
    "AdsPlcError",
    "Command",
    "Plant",
    "PlcErrorId",
    "RecordingPlant",
    "SimulatedPlc",
    "State",
]
