"""Files written so that nothing recorded is lost: a reader sees the old file or the new one,
never a torn mix, even if the process dies mid-write."""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Any

from cableref.base.errors import ConfigError


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Temporary file in the same folder, flush, fsync, ``os.replace``, fsync of the folder."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # make the rename durable too (best effort)
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


#: The largest input file (robot, cell, camera, target) read: real ones are a few KB. Checked
#: before parsing, so that a huge file (a 48 MB TOML array took 2.4 GB to parse) is refused at
#: once instead of exhausting memory.
MAX_INPUT_BYTES = 1_000_000


def read_input_text(path: str | Path, what: str, *, max_bytes: int = MAX_INPUT_BYTES) -> str:
    """The text of an input file, refused with one ``ConfigError`` when it is missing,
    unreadable, not UTF-8 or larger than ``max_bytes`` (checked before reading it whole: at most
    ``max_bytes + 1`` bytes are read, so a FIFO or ``/dev/zero`` is bounded too)."""
    p = Path(path)
    try:
        with p.open("rb") as f:
            data = f.read(max_bytes + 1)
    except FileNotFoundError as exc:
        raise ConfigError(f"{p}: {what} not found") from exc
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what} ({exc.strerror or exc})") from exc
    if len(data) > max_bytes:
        raise ConfigError(f"{p}: {what} larger than {max_bytes // 1_000_000} MB: not a {what}")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: {what} is not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from exc


def loads_toml(text: str, where: str) -> dict[str, Any]:
    """``tomllib.loads`` with every failure as one ``ConfigError`` naming ``where``: a syntax
    error, and a nesting too deep for the parser (``RecursionError`` in tomllib)."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ConfigError(f"{where}: invalid TOML: nested too deep") from None
