"""Stored targets: the relative pose ``(c*, R_gp*)`` recorded once, kept safe on disk.

A target file is written atomically (temporary file in the same directory, flush, fsync, rename,
fsync of the directory): an existing target is never lost or half-written, even if the process
dies mid-write.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from cableref.base.arrays import F64
from cableref.base.domain import Mounting
from cableref.base.errors import ConfigError, InputError
from cableref.base.files import atomic_write_text

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class Target:
    """A recorded relative pose and what it was recorded with."""

    name: str
    c_m: list[float]
    R_gp: list[list[float]]
    commanded_pose: list[float]
    mounting: Mounting
    pattern: str
    camera: dict[str, Any]
    spread: dict[str, Any]
    n_frames: int
    recorded_at: str = field(default_factory=lambda: datetime.now(UTC).isoformat())
    cell: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def c(self) -> F64:
        return np.array(self.c_m, dtype=np.float64)

    @property
    def R(self) -> F64:
        return np.array(self.R_gp, dtype=np.float64)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "target") -> Target:
        try:
            t = cls(**d)
        except TypeError as exc:
            raise ConfigError(f"{where}: not a cableref target ({exc})") from None
        c, R = np.asarray(t.c_m, dtype=float), np.asarray(t.R_gp, dtype=float)
        if (
            c.shape != (3,)
            or R.shape != (3, 3)
            or not (np.all(np.isfinite(c)) and np.all(np.isfinite(R)))
        ):
            raise ConfigError(f"{where}: c_m must be 3 finite numbers and R_gp a finite 3 x 3")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6:
            raise ConfigError(f"{where}: R_gp is not a rotation matrix")
        return t


def check_name(name: str) -> str:
    if not NAME_RE.match(name):
        raise InputError(
            f"target name {name!r}: use 1 to 64 letters, digits, '_', '-' or '.', starting with a "
            "letter or digit"
        )
    return name


class TargetStore:
    """Targets as ``DIR/NAME.json``."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)

    def path(self, name: str) -> Path:
        return self.dir / f"{check_name(name)}.json"

    def save(self, target: Target) -> Path:
        p = self.path(target.name)
        p.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(p, json.dumps(target.to_dict(), indent=2, allow_nan=False) + "\n")
        return p

    def load(self, name: str) -> Target:
        p = self.path(name)
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            have = ", ".join(self.names()) or "none"
            raise InputError(f"target {name!r} not found in {self.dir} (have: {have})") from None
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{p}: unreadable target ({exc})") from None
        return Target.from_dict(d, str(p))

    def names(self) -> list[str]:
        if not self.dir.is_dir():
            return []
        return sorted(p.stem for p in self.dir.glob("*.json") if NAME_RE.match(p.stem))

    def delete(self, name: str) -> None:
        p = self.path(name)
        try:
            p.unlink()
        except FileNotFoundError:
            raise InputError(f"target {name!r} not found in {self.dir}") from None
