"""blark's parse of one TwinCAT object file, cached.

blark's Earley parser takes seconds per POU (about 10 s for the shipped bridge FB), so what it
derives from a file (the transformed items of each part, with their comments) is kept twice:
in this process (each unchanged file is parsed once per process) and on disk, in
``$XDG_CACHE_HOME/cableref/st-parse`` (``~/.cache/...`` without it), one entry per file keyed by
a hash of the file's canonical form (:func:`canonical`: what XAE changes when it re-saves a file
without changing its code is left out: the UTF-8 BOM, CRLF line ends, the ``LineIds`` blocks,
object GUIDs, the ``ProductVersion``), its suffix, the cableref and blark versions and the
entry format. So a project made by ``cableref plc new-project`` (fresh GUIDs) or re-saved by
XAE reuses the parse of the shipped one. A file not in the cache is parsed one part at a time
(declaration, body, each method, property accessor, action), each part cached in
``st-parse-parts`` by its own code and line numbers: an edit of one method parses that method.
An entry is written to a temporary file and renamed into place (concurrent starts are safe);
one that cannot be read (corrupt, truncated, from an incompatible version) is ignored and
rebuilt. A cache directory that cannot be written only costs the next start its parse.

The entries are pickles: the cache directory is trusted as the user's own (as ``~/.cache``
is); one that another user can write is not used.
"""

from __future__ import annotations

import hashlib
import logging
import os
import pickle
import re
import stat
import tempfile
import threading
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, TypeVar

from cableref.plc.st.types import Node, StTranslationError

_log = logging.getLogger(__name__)

#: Bumped whenever :class:`ParsedPart` or what goes into it changes.
CACHE_FORMAT = 3

_LINE_IDS = re.compile(rb"[ \t]*<LineIds\b[^>]*>.*?</LineIds>[ \t]*\n", re.S)
_EMPTY_LINE_IDS = re.compile(rb"[ \t]*<LineIds\b[^>]*/>[ \t]*\n")
_GUID = re.compile(rb'Id="\{[0-9A-Fa-f-]{36}\}"')
_PRODUCT_VERSION = re.compile(rb'\sProductVersion="[^"]*"')


def canonical(data: bytes) -> bytes:
    """A TwinCAT object file without what does not change its code: the BOM, CR of CRLF, the
    ``LineIds`` blocks (XAE writes them after the code, at the end of each object: the lines
    before them, which the parse's line numbers count, stay the same), the ``Id`` GUIDs and the
    ``ProductVersion``."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    data = data.replace(b"\r\n", b"\n")
    data = _LINE_IDS.sub(b"", data)
    data = _EMPTY_LINE_IDS.sub(b"", data)
    data = _GUID.sub(b'Id=""', data)
    return _PRODUCT_VERSION.sub(b"", data)


@dataclass(frozen=True)
class ParsedPart:
    """One part of an object file as blark identifies it (``FB_X/declaration``,
    ``FB_X.M_Method/implementation``): its comments and pragmas, and its transformed items."""

    identifier: str
    comments: tuple[str, ...]
    items: tuple[Node, ...]


@dataclass
class CacheStats:
    """What :func:`parse_file` did in this process: answered from memory, from disk, or parsed."""

    memory_hits: int = 0
    disk_hits: int = 0
    parses: int = 0  # files not in the cache (their parts may be)
    part_parses: int = 0  # parts given to blark


STATS = CacheStats()
_MEMORY: dict[str, tuple[ParsedPart, ...]] = {}
_LOCK = threading.Lock()


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "unknown"


def cache_dir() -> Path:
    """Where the parses are kept on disk."""
    base = os.environ.get("XDG_CACHE_HOME") or ""
    root = Path(base) if os.path.isabs(base) else Path.home() / ".cache"
    return root / "cableref" / "st-parse"


def parts_dir() -> Path:
    """Where the parses of single parts are kept (beside the files' entries)."""
    return cache_dir().parent / "st-parse-parts"


def cache_key(path: Path, data: bytes) -> str:
    """The entry of a file: its bytes and suffix, the cableref and blark versions, the format."""
    h = hashlib.sha256()
    for part in (f"format {CACHE_FORMAT}", _version("cableref"), _version("blark"), path.suffix):
        h.update(part.encode() + b"\0")
    h.update(canonical(data))
    return h.hexdigest()


def clear_memory() -> None:
    """Forget the parses of this process (the disk cache stays)."""
    with _LOCK:
        _MEMORY.clear()


def parse_file(path: Path) -> tuple[ParsedPart, ...]:
    """The parts of one ``.TcPOU`` / ``.TcDUT`` / ``.TcGVL`` / ``.TcIO`` file, from the cache
    when the file is unchanged; StTranslationError when blark cannot parse it."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise StTranslationError(f"{path}: cannot read it ({exc})") from exc
    key = cache_key(path, data)
    with _LOCK:
        parts = _MEMORY.get(key)
        if parts is not None:
            STATS.memory_hits += 1
            return parts
    entry = cache_dir() / f"{key}.pickle"
    parts = _read_entry(entry)
    if parts is not None:
        STATS.disk_hits += 1
    else:
        parts = _parse(path)
        STATS.parses += 1
        _write_entry(entry, parts)
    with _LOCK:
        _MEMORY[key] = parts
    return parts


def _parse(path: Path) -> tuple[ParsedPart, ...]:
    """blark's parse of the file, one part (declaration, body, method, property accessor,
    action) at a time: each part is cached by its own code and line numbers, so a file with one
    method changed (a mutation test, an edit) parses that method only."""
    from blark.input import BlarkCompositeSourceItem, load_file_by_name  # a warm start: no blark

    def leaves(item: Any) -> list[Any]:
        if isinstance(item, BlarkCompositeSourceItem):
            return [leaf for part in item.parts for leaf in leaves(part)]
        return [item]

    parts: list[ParsedPart] = []
    for item in load_file_by_name(path):
        for leaf in leaves(item):
            parts.extend(_parse_part(path, leaf))
    return tuple(parts)


def _part_key(path: Path, leaf: Any) -> str:
    code, line_map = leaf.get_code_and_line_map()
    h = hashlib.sha256()
    for part in (f"part format {CACHE_FORMAT}", _version("cableref"), _version("blark")):
        h.update(part.encode() + b"\0")
    for part in (path.name, str(leaf.identifier), str(leaf.grammar_rule), code):
        h.update(part.encode() + b"\0")
    h.update(repr(sorted((line_map or {}).items())).encode())
    return h.hexdigest()


def _parse_part(path: Path, leaf: Any) -> tuple[ParsedPart, ...]:
    from blark.parse import parse_item

    entry = parts_dir() / f"{_part_key(path, leaf)}.pickle"
    cached = _read_entry(entry)
    if cached is not None:
        return cached
    out = []
    for res in parse_item(leaf):
        if res.exception is not None:
            name = Path(res.filename).name if res.filename else path.name
            raise StTranslationError(f"{name}: blark cannot parse it: {res.exception}")
        items = tuple(res.transform().items)
        comments = tuple(str(c) for c in res.comments)
        out.append(ParsedPart(res.identifier or "", comments, items))
    STATS.part_parses += 1
    _write_entry(entry, tuple(out))
    return tuple(out)


def _trusted(directory: Path) -> bool:
    """The cache directory is this user's and no one else may write it."""
    try:
        st = directory.stat()
    except OSError:
        return False
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return False
    return not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)


T = TypeVar("T")


def read_pickle(entry: Path, kind: type[T]) -> T | None:
    """The object pickled in ``entry`` when it is a ``kind`` and the directory is trusted;
    None for a missing, corrupt or foreign entry (it is then rebuilt)."""
    if not _trusted(entry.parent):
        return None
    try:
        with entry.open("rb") as f:
            obj = pickle.load(f)  # noqa: S301 - the user's own cache directory
    except FileNotFoundError:
        return None
    except Exception as exc:  # noqa: BLE001 - a corrupt entry is rebuilt, whatever is wrong
        _log.debug("ignoring the corrupt cache entry %s (%s)", entry, exc)
        return None
    if not isinstance(obj, kind):
        _log.debug("ignoring the cache entry %s: not a %s", entry, kind.__name__)
        return None
    return obj


def _read_entry(entry: Path) -> tuple[ParsedPart, ...] | None:
    parts = read_pickle(entry, tuple)
    if parts is None or not all(isinstance(p, ParsedPart) for p in parts):
        return None
    return parts


def write_pickle(entry: Path, obj: object) -> None:
    """Pickle ``obj`` into ``entry``: a temporary file renamed into place (never half an
    entry, whoever starts at the same time); a directory that cannot be written is skipped."""
    _write_entry(entry, obj)


def _write_entry(entry: Path, parts: object) -> None:
    try:
        entry.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=entry.parent, prefix=entry.stem[:16], suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                pickle.dump(parts, f, protocol=pickle.HIGHEST_PROTOCOL)
            os.replace(tmp, entry)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except (OSError, pickle.PicklingError, RecursionError, TypeError, AttributeError) as exc:
        _log.debug("parse cache entry %s not written (%s)", entry, exc)
