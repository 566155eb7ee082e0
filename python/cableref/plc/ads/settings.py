""":class:`AdsSettings`: where the PLC is and how the bridge talks to it, checked when made.

The ``[ads]`` table of a cell file is an :class:`AdsSettings` (:meth:`AdsSettings.from_table`,
with the keys of :data:`CELL_KEYS`); code makes one directly. Every default and every bound is
written here once; an invalid value is a :class:`ConfigError` naming the field
(``ads.timeout_s: must be > 0, got -1``). Making one does no I/O.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from cableref.base.domain import ADS_MODES, AdsMode
from cableref.base.errors import ConfigError

#: The largest ``timeout_s`` accepted (s).
TIMEOUT_MAX_S = 600.0
#: The keys a cell's ``[ads]`` table may set (``local_ams_net_id``: on Linux, this PC's AMS net
#: id, the one the PLC's route names); the other fields keep their defaults in a cell.
CELL_KEYS = ("ams_net_id", "ams_port", "ip_address", "mode", "timeout_s", "local_ams_net_id")
_AMS_NET_ID = re.compile(r"^\d{1,3}(\.\d{1,3}){5}$")
_SECTION = "ads"


@dataclass(frozen=True)
class AdsSettings:
    """The ADS address of a PLC runtime and the bridge's timing.

    ``ams_net_id`` / ``ams_port``: the PLC runtime's AMS address (851 = first PLC runtime);
    ``ip_address``: its IP (default: the first four parts of the net id, :attr:`ip`). ``mode``:
    ``"pose"`` (MOVE_POSE: the PLC interpolates the pose) or ``"cables"`` (the bridge streams
    1 ms cable set-points). ``timeout_s``: bound of every handshake wait and of the first
    connection; ``ads_timeout_s``: AdsLib's per-request timeout; ``heartbeat_period_s``: PC
    heartbeat period (the PLC halts after ``HEARTBEAT_TIMEOUT_MS`` of silence);
    ``plc_watchdog_s``: the bridge reports a PLC whose heartbeat stands still this long;
    ``reconnect_window_s``: how long the reconnect recipe tries before giving up, counted from
    the first failure of an outage; ``pose_tolerance``: how far (m, rad) a trajectory's start
    may be from the commanded pose; ``local_ams_net_id``: on Linux, the AMS net id of this PC
    (``pyads.set_local_address``; it must match the route entered on the PLC, see
    ``plc/README.md``).
    """

    ams_net_id: str = "127.0.0.1.1.1"
    ams_port: int = 851
    ip_address: str | None = None
    mode: AdsMode = "pose"
    timeout_s: float = 2.0
    ads_timeout_s: float = 0.5
    heartbeat_period_s: float = 0.05
    plc_watchdog_s: float = 1.0
    reconnect_window_s: float = 3.0
    pose_tolerance: float = 1e-6
    local_ams_net_id: str | None = None

    def __post_init__(self) -> None:
        _net_id("ams_net_id", self.ams_net_id)
        if self.local_ams_net_id is not None:
            _net_id("local_ams_net_id", self.local_ams_net_id)
        if self.ip_address is not None:
            _string("ip_address", self.ip_address)
            if not self.ip_address:
                raise ConfigError(f"{_SECTION}.ip_address: must not be empty")
        port = self.ams_port
        if isinstance(port, bool) or not isinstance(port, int) or not 1 <= port <= 65535:
            raise ConfigError(f"{_SECTION}.ams_port: must be an integer in 1..65535, got {port!r}")
        if self.mode not in ADS_MODES:
            raise ConfigError(
                f"{_SECTION}.mode: must be one of {', '.join(ADS_MODES)}, got {self.mode!r}"
            )
        for name in ("timeout_s", "ads_timeout_s", "heartbeat_period_s", "plc_watchdog_s"):
            self._set(name, _number(name, getattr(self, name), positive=True))
        if self.timeout_s > TIMEOUT_MAX_S:
            raise ConfigError(
                f"{_SECTION}.timeout_s: must be <= {TIMEOUT_MAX_S:g}, got {self.timeout_s:g}"
            )
        self._set("reconnect_window_s", _number("reconnect_window_s", self.reconnect_window_s))
        self._set("pose_tolerance", _number("pose_tolerance", self.pose_tolerance))

    def _set(self, name: str, value: float) -> None:
        object.__setattr__(self, name, value)  # a checked float in place of an int: frozen

    @property
    def ip(self) -> str:
        """The PLC's IP address: ``ip_address``, else the first four parts of the net id."""
        return self.ip_address or ".".join(self.ams_net_id.split(".")[:4])

    @property
    def address(self) -> str:
        """``IP (AMS net id:port)``, as messages name the PLC."""
        return f"{self.ip} (AMS {self.ams_net_id}:{self.ams_port})"

    def replace(self, **changes: Any) -> AdsSettings:
        """A copy with ``changes`` (checked as any settings); unknown fields are a ConfigError."""
        _known(changes, tuple(f.name for f in dataclasses.fields(self)))
        return dataclasses.replace(self, **changes)

    @classmethod
    def from_table(cls, table: object, keys: tuple[str, ...] = CELL_KEYS) -> AdsSettings:
        """The settings of a cell's ``[ads]`` table (only ``keys`` may appear in it)."""
        if not isinstance(table, Mapping):
            raise ConfigError(f"{_SECTION}: must be a table")
        _known(table, keys)
        return cls(**dict(table))

    def table(self, keys: tuple[str, ...] = CELL_KEYS) -> dict[str, Any]:
        """The ``[ads]`` table of these settings: ``keys`` whose value is not None."""
        return {k: getattr(self, k) for k in keys if getattr(self, k) is not None}


def _known(d: Mapping[str, Any], allowed: tuple[str, ...]) -> None:
    for k in d:
        if k not in allowed:
            raise ConfigError(
                f"{_SECTION}.{k}: unknown key (allowed: {', '.join(sorted(allowed))})"
            )


def _string(name: str, v: object) -> str:
    if not isinstance(v, str):
        raise ConfigError(f"{_SECTION}.{name}: must be a string, got {v!r}")
    return v


def _net_id(name: str, v: object) -> None:
    if not _AMS_NET_ID.match(_string(name, v)):
        raise ConfigError(f"{_SECTION}.{name}: six numbers with dots (a.b.c.d.1.1), got {v!r}")


def _number(name: str, v: object, *, positive: bool = False) -> float:
    """A finite number, ``>= 0`` (``> 0`` with ``positive``)."""
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{_SECTION}.{name}: must be a finite number, got {v!r}")
    if positive and v <= 0:
        raise ConfigError(f"{_SECTION}.{name}: must be > 0, got {v}")
    if v < 0:
        raise ConfigError(f"{_SECTION}.{name}: must be >= 0, got {v}")
    return float(v)


__all__ = ["CELL_KEYS", "TIMEOUT_MAX_S", "AdsSettings"]
