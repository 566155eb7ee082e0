"""The PLC side: the ADS interface (``interface``), the bridge :class:`AdsController` and its
:class:`AdsSettings` (``ads``), the Structured Text runner (``st``), and the simulated PLC
:class:`SimulatedPlc` (its AMS/TCP server + 1 ms consumer) with its :class:`Plant`.
"""

from cableref.plc.ads import AdsController, AdsPlcError, AdsSettings
from cableref.plc.interface import Command, PlcErrorId, State
from cableref.plc.simplc import Plant, RecordingPlant, SimulatedPlc

__all__ = [
    "AdsController",
    "AdsPlcError",
    "AdsSettings",
    "Command",
    "Plant",
    "PlcErrorId",
    "RecordingPlant",
    "SimulatedPlc",
    "State",
]
