"""Stored targets: the relative pose ``(c*, R_gp*)`` recorded once, kept safe on disk.

A target file is written atomically (temporary file in the same directory, flush, fsync, rename,
fsync of the directory): an existing target is never lost or half-written, even if the process
dies mid-write. Nothing recorded is lost:

- replacing a target needs ``force`` and keeps the old one as a dated backup
  (``home.json`` -> ``home.json.20250101T120000123456Z.bak``, not a target itself);
- the records of one name are serialised by a file lock (``DIR/.home.lock``): a second record of
  ``home`` while one runs is refused before it measures;
- a target that cannot be written is saved in the temporary folder instead and the
  :class:`StorageError` says where;
- a corrupt target file is listed as corrupt (:meth:`TargetStore.scan`) and can be deleted.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import sys
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from cableref.base.arrays import F64
from cableref.base.domain import Mounting
from cableref.base.errors import CablerefError, ConfigError, InputError, StorageError
from cableref.base.files import (
    atomic_write_bytes,
    atomic_write_text,
    keep_elsewhere,
    read_input_bytes,
)

#: Matched whole (``fullmatch``): ``$`` alone would accept a trailing newline (``home\n``).
#: A target is a few KB; a file far larger is not one (read bounded, not parsed whole).
MAX_TARGET_BYTES = 16_000_000
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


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

    @property
    def noise(self) -> tuple[F64, F64] | None:
        """The per-frame spread the target was recorded with (1 sigma: mm and deg, camera
        axes); None when its file carries none that is usable (an older target's)."""
        spread = self.spread if isinstance(self.spread, dict) else {}
        try:
            mm = np.asarray(spread["std_mm"], np.float64).reshape(3)
            deg = np.asarray(spread["std_deg"], np.float64).reshape(3)
        except (KeyError, TypeError, ValueError):
            return None
        if not (np.all(np.isfinite(mm)) and np.all(np.isfinite(deg))):
            return None
        return mm, deg

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "target") -> Target:
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: not a cableref target (a JSON object)")
        try:
            t = cls(**d)
        except TypeError as exc:
            raise ConfigError(f"{where}: not a cableref target ({exc})") from None
        try:
            c, R = np.asarray(t.c_m, dtype=float), np.asarray(t.R_gp, dtype=float)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: c_m and R_gp must be numbers") from None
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
    if not isinstance(name, str) or not NAME_RE.fullmatch(name):
        raise InputError(
            f"target name {name!r}: use 1 to 64 letters, digits, '_', '-' or '.', starting with a "
            "letter or digit"
        )
    return name


def _lock(fd: int) -> None:
    if sys.platform == "win32":
        import msvcrt

        msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
    else:
        import fcntl

        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


@contextlib.contextmanager
def _file_lock(path: Path, what: str) -> Iterator[None]:
    """An exclusive, non-blocking lock on ``path`` (created), held for the block; released by
    the OS when the process dies, so a killed record never leaves a stale lock."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise StorageError(f"{path}: cannot create the lock file ({exc.strerror})") from None
    try:
        try:
            _lock(fd)
        except OSError:  # BlockingIOError on POSIX, PermissionError on Windows
            raise InputError(
                f"{what} by another process now ({path}); try again when it ends"
            ) from None
        yield
    finally:
        os.close(fd)


@dataclass
class Recording:
    """The claim on one target name while it is recorded (see :meth:`TargetStore.recording`)."""

    store: TargetStore
    name: str
    force: bool
    backup: bool = True
    saved: Path | None = None
    backed_up: Path | None = None

    def save(self, target: Target) -> Path:
        """Write ``target`` (its name must be this one's); the old one to a dated backup first."""
        if target.name != self.name:
            raise InputError(f"target name {target.name!r}: this recording is of {self.name!r}")
        p = self.store.path(self.name)
        text = json.dumps(target.to_dict(), indent=2, allow_nan=False) + "\n"
        try:
            if p.exists():
                if not self.force:
                    raise self.store.exists_error(self.name)
                if self.backup:
                    self.backed_up = self.store.backup(self.name)
            atomic_write_text(p, text)
        except OSError as exc:
            raise self.store.not_stored(target, p, exc) from None
        self.saved = p
        return p


class TargetStore:
    """Targets as ``DIR/NAME.json``."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)

    def path(self, name: str) -> Path:
        return self.dir / f"{check_name(name)}.json"

    def exists_error(self, name: str) -> InputError:
        return InputError(
            f"target {name!r} exists in {self.dir}: give --force to replace it (the old one is "
            "kept as a dated backup)"
        )

    @contextlib.contextmanager
    def recording(
        self, name: str, *, force: bool = False, backup: bool = True
    ) -> Iterator[Recording]:
        """Claim ``name`` for a record: refused at once (before anything is measured) when the
        target exists and ``force`` is not given, or when another process records it now."""
        p = self.path(name)
        if p.exists() and not force:
            raise self.exists_error(name)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StorageError(f"{self.dir}: cannot create the target folder ({exc})") from None
        with _file_lock(self.dir / f".{name}.lock", f"target {name!r} is being recorded"):
            yield Recording(self, name, force, backup)

    def save(self, target: Target, *, force: bool = False, backup: bool = True) -> Path:
        """Store ``target``; an existing one of that name needs ``force`` (and is kept as a dated
        backup unless ``backup`` is False)."""
        with self.recording(target.name, force=force, backup=backup) as rec:
            return rec.save(target)

    def backup(self, name: str) -> Path:
        """Copy ``NAME.json`` to ``NAME.json.<UTC stamp>.bak`` (atomically) and return its path."""
        p = self.path(name)
        stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ")
        b = p.with_name(f"{p.name}.{stamp}.bak")
        atomic_write_bytes(b, read_input_bytes(p, "target", max_bytes=MAX_TARGET_BYTES))
        return b

    def not_stored(self, target: Target, p: Path, exc: OSError) -> StorageError:
        """Save ``target`` in the temporary folder (or the working folder) instead of ``p``;
        the error says where it went."""
        text = json.dumps(target.to_dict(), indent=2, allow_nan=False) + "\n"
        said = keep_elsewhere(
            lambda q: atomic_write_text(q, text),
            p,
            f"target {target.name!r}",
            exc,
            name=f"cableref-target-{target.name}-{{stamp}}.json",
        )
        if "kept in" not in said:
            said += "; it is printed on stdout"
        return StorageError(said)

    def load(self, name: str) -> Target:
        p = self.path(name)
        if not os.path.lexists(p):
            have = ", ".join(self.names()) or "none"
            raise InputError(f"target {name!r} not found in {self.dir} (have: {have})")
        # A regular file of at most 16 MB: a FIFO named NAME.json is refused, never opened.
        data = read_input_bytes(p, "target", max_bytes=MAX_TARGET_BYTES)
        try:
            d = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
            why = "nested too deep" if isinstance(exc, RecursionError) else str(exc)
            raise ConfigError(f"{p}: unreadable target ({why})") from None
        return Target.from_dict(d, str(p))

    def names(self) -> list[str]:
        """Every stored name, readable or not (see :meth:`scan`)."""
        if not self.dir.is_dir():
            return []
        return sorted(p.stem for p in self.dir.glob("*.json") if NAME_RE.fullmatch(p.stem))

    def scan(self) -> list[tuple[str, Target | CablerefError]]:
        """Every stored target, or the error that makes it corrupt: one bad file does not hide
        the others."""
        out: list[tuple[str, Target | CablerefError]] = []
        for n in self.names():
            try:
                out.append((n, self.load(n)))
            except CablerefError as exc:
                out.append((n, exc))
        return out

    def delete(self, name: str) -> None:
        """Delete a target, corrupt or not."""
        p = self.path(name)
        try:
            p.unlink()
        except FileNotFoundError:
            raise InputError(f"target {name!r} not found in {self.dir}") from None
        except OSError as exc:
            raise StorageError(f"target {name!r}: cannot delete {p} ({exc.strerror})") from None
