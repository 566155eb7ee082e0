"""The ADS bridge to the TwinCAT PLC, one module per job: the settings (``settings``), the link
and its reconnects (``link``), the heartbeat (``heartbeat``), commands and their
acknowledgement (``commands``), set-point streaming (``streaming``), and the procedure's
``Controller`` that composes them (``controller``: :class:`AdsController`)."""

from cableref.plc.ads.controller import AdsController
from cableref.plc.ads.errors import AdsPlcError, PlcWatchdogError
from cableref.plc.ads.settings import AdsSettings

__all__ = ["AdsController", "AdsPlcError", "AdsSettings", "PlcWatchdogError"]
