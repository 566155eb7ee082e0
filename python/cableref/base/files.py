"""Files written so that nothing recorded is lost: a reader sees the old file or the new one,
never a torn mix, even if the process dies mid-write."""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cableref.base.errors import CablerefError, ConfigError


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
#: The largest image file read (a view, a recorded frame): far beyond any camera's frame.
MAX_IMAGE_BYTES = 256_000_000


def _kind(mode: int) -> str:
    """What a file that is no regular file is, in a user's words."""
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return "not a regular file"


def read_input_bytes(
    path: str | Path,
    what: str,
    *,
    max_bytes: int = MAX_INPUT_BYTES,
    error: type[CablerefError] = ConfigError,
) -> bytes:
    """The one checked entry for every file cableref reads (cells, robots, targets, camera
    files, images, run logs, recorded frames): the bytes of a *regular* file of at most
    ``max_bytes``, or one ``error`` naming the path and what is wrong.

    A FIFO, a socket, a device or a directory is refused by name and never opened for reading
    (opening a FIFO blocks until a writer comes, forever in a cron job): the path is checked
    with ``stat`` first, then opened non-blocking and checked again on the open file (a file
    swapped in between is refused too). At most ``max_bytes + 1`` bytes are read."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise error(f"{p}: {what} not found") from None
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{p}: {_kind(st.st_mode)}, not a {what}")
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise error(f"{p}: {_kind(mode)}, not a {what}")
        chunks: list[bytes] = []
        left = max_bytes + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
    except OSError as exc:
        raise error(f"{p}: cannot read {what} ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > max_bytes:
        raise error(f"{p}: {what} larger than {_size(max_bytes)}: not a {what}")
    return data


def _size(n: int) -> str:
    return f"{n // 1_000_000} MB" if n >= 1_000_000 else f"{n} bytes"


def decode_utf8(
    data: bytes, where: str, what: str, *, error: type[CablerefError] = ConfigError
) -> str:
    """``data`` as UTF-8 text, or one ``error`` naming ``where`` and the decoding error."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(
            f"{where}: {what} is not UTF-8 text ({exc.reason} at byte {exc.start})"
        ) from None


def read_input_text(
    path: str | Path,
    what: str,
    *,
    max_bytes: int = MAX_INPUT_BYTES,
    error: type[CablerefError] = ConfigError,
) -> str:
    """The UTF-8 text of an input file, through :func:`read_input_bytes` (a regular file, at
    most ``max_bytes``); a file that is not UTF-8 is refused with the decoding error named."""
    data = read_input_bytes(path, what, max_bytes=max_bytes, error=error)
    return decode_utf8(data, str(path), what, error=error)


def check_writable(
    path: str | Path,
    what: str,
    *,
    suffixes: tuple[str, ...] | None = None,
    error: type[CablerefError] = ConfigError,
) -> Path:
    """The one check of every output path, made *before* any capture or motion, so that a
    measurement is never taken only to be refused at the end: ``path`` is no directory, FIFO or
    device, its suffix is one of ``suffixes`` (when given, lower case with the dot; "" for
    none), its folder exists, and a file can be created in that folder (a trial file made and
    removed: this finds a read-only mount or a missing permission even for root, where
    ``os.access`` says yes). Returns the path; a failure is one ``error`` naming it."""
    p = Path(path)
    if suffixes is not None and p.suffix.lower() not in suffixes:
        allowed = ", ".join(s or "no suffix" for s in suffixes)
        raise error(f"{p}: {what} must end in {allowed}, got {p.suffix or 'no suffix'!r}")
    try:
        st = os.stat(p)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise error(f"{p}: cannot write {what} ({exc.strerror or exc})") from None
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise error(f"{p}: {_kind(st.st_mode)}, cannot write {what} there")
    folder = p.parent
    if not folder.is_dir():
        raise error(f"{p}: cannot write {what}: folder {folder} does not exist")
    try:
        fd, trial = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=folder)
    except OSError as exc:
        raise error(f"{p}: cannot write {what} in {folder} ({exc.strerror or exc})") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(trial)
    return p


def keep_elsewhere(
    write: Callable[[Path], object], path: Path, what: str, exc: OSError, *, name: str = ""
) -> str:
    """What could not be written to ``path`` (``exc``) written by ``write`` into the temporary
    folder or the working folder instead, under a stamped name (``name``, else one made from
    ``path``); returns the sentence that says where it went, for a ``StorageError``, so that
    nothing measured is lost."""
    from datetime import UTC, datetime

    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S%fZ")
    fname = name.format(stamp=stamp) if name else f"cableref-{path.stem}-{stamp}{path.suffix}"
    why = exc.strerror or str(exc)
    for folder in (Path(tempfile.gettempdir()), Path.cwd()):
        try:
            write(folder / fname)
        except OSError:
            continue
        return (
            f"{what} not stored: cannot write {path} ({why}); kept in {folder / fname} "
            f"(move it to {path} once there is room)"
        )
    return (
        f"{what} not stored: cannot write {path} ({why}), nor a copy in the temporary or "
        "working folder"
    )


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
