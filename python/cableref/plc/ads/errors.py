"""The bridge's errors (:class:`AdsPlcError`, :class:`PlcWatchdogError`) and how a client and
an owner are named in them."""

from __future__ import annotations

import os
import socket

from cableref.base.errors import PlcError
from cableref.plc.interface import (
    CLIENT_NAME_BYTES,
    OWNER_TIMEOUT_MS,
    PLC_REPORTED,
    CableRefStatus,
    PlcErrorId,
    client_name,
)


class AdsPlcError(PlcError):
    """A :class:`PlcError` with what was being done, the ADS error code and the PLC error id.

    ``ads_code`` is the ADS return code (``-1`` when the failure was reported by the PLC logic or
    found by the bridge, e.g. a timeout of the handshake); ``plc_error_id`` is a
    :class:`~cableref.plc.interface.PlcErrorId` or 0.
    """

    def __init__(
        self, action: str, detail: str, ads_code: int = PLC_REPORTED, plc_error_id: int = 0
    ) -> None:
        self.action = action
        self.ads_code = ads_code
        self.plc_error_id = plc_error_id
        code = f"ADS error {ads_code}" if ads_code != PLC_REPORTED else "reported by the PLC"
        if plc_error_id:
            code += f", PLC error {error_name(plc_error_id)}"
        super().__init__(f"{action}: {detail} ({code})")


class PlcWatchdogError(AdsPlcError):
    """The PLC's heartbeat stood still: the PLC (or its task) is not running. Cleared only when
    the heartbeat moves again, not by the next successful read."""


def error_name(error_id: int) -> str:
    """A PLC error id by its name: ``HEARTBEAT_LOST (2)``."""
    try:
        return f"{PlcErrorId(error_id).name} ({error_id})"
    except ValueError:
        return f"unknown ({error_id})"


def ads_code(exc: BaseException) -> int:
    """The ADS return code of a pyads failure (``PLC_REPORTED`` for any other)."""
    code = getattr(exc, "err_code", None)
    return int(code) if isinstance(code, int) else PLC_REPORTED


def default_client_name() -> str:
    """``host pid N``: who holds a PLC, as another client's refusal names it."""
    suffix = f" pid {os.getpid()}"
    host = socket.gethostname().encode("ascii", "replace").decode("ascii") or "?"
    return host[: max(CLIENT_NAME_BYTES - len(suffix), 1)] + suffix


def owner_text(st: CableRefStatus) -> str:
    """The owner a status names: ``'host pid 4711' (client id 0x1a2b3c4d, heard 12 ms ago)``."""
    name = client_name(st.owner_name) or "unnamed"
    return f"{name!r} (client id {st.owner_id:#010x}, heard {st.owner_age} ms ago)"


def refusal(action: str, st: CableRefStatus) -> AdsPlcError:
    """The error of a client refused because ``st`` names another live owner."""
    return AdsPlcError(
        action,
        f"the PLC is driven by another client, {owner_text(st)}; this one is refused until "
        "that client closes, or its heartbeat has been silent for the PLC's "
        f"OWNER_TIMEOUT_MS ({OWNER_TIMEOUT_MS / 1000:g} s)",
        plc_error_id=PlcErrorId.NOT_OWNER,
    )
