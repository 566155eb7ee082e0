"""The translated project, cached: what :func:`~cableref.plc.st.instance.translate` derives
from the parsed project for one FB (:class:`Translation`: the generated Python, its line map,
the memory layouts of the FB, its methods and the GVLs, the interfaces to bind), kept on disk in
``$XDG_CACHE_HOME/cableref/st-translated`` (``~/.cache/...`` without it), one entry per project
keyed by a hash of the canonical form of every file of the ``.plcproj`` (what XAE changes when
it re-saves a file without changing its code is left out, :func:`~cableref.plc.st.parse_cache.
canonical`), the FB, the constants overridden, the cableref and blark versions and the
translator's own source. A warm start (:func:`build_project`) neither imports nor runs blark: it
reads one entry, compiles the generated code and makes the memory. An entry is written to a
temporary file and renamed into place (concurrent starts are safe: the last rename wins, both
entries equal); a corrupt one is rebuilt; a directory another user can write is not used.
"""

from __future__ import annotations

import ctypes
import hashlib
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from cableref.plc.project import compiled_files
from cableref.plc.st import parse_cache
from cableref.plc.st.binding import check_binding
from cableref.plc.st.runtime import HELPERS
from cableref.plc.st.types import ItfT, StRuntimeError, StTranslationError, StType, ctype_of

#: Bumped whenever :class:`Translation` changes.
TRANSLATION_FORMAT = 1

#: Fields of a structure: (name, ST type).
Fields = list[tuple[str, StType]]


@dataclass
class Translation:
    """One FB of the project, translated: everything an instance is made from, no blark nodes."""

    fb: str
    source: str  # the generated Python
    filename: str  # its name in tracebacks: ``<st:FILE>``
    st_path: Path  # the FB's file
    line_map: dict[int, int]  # generated line -> ST line
    line_text: dict[int, str]  # ST line -> its statement
    vars_fields: Fields  # the FB's variables (not the interfaces)
    method_fields: dict[str, Fields]  # method (or ``prop__get``) -> its variables
    gvl_fields: dict[str, Fields]  # GVL -> its variables
    gvl_init: list[tuple[str, str]]  # (GVL, the Python of its initial values)
    prebound: dict[str, str]  # view name -> expression (fixed aggregates)
    interfaces: dict[str, ItfT]  # interface variable -> its interface


@dataclass(frozen=True)
class StartupCost:
    """How the FB was made: from the cache (``cached``) or by parsing and translating (a cold
    start: ``parsed_files`` files given to blark), in ``seconds``."""

    cached: bool
    seconds: float
    parsed_files: int = 0
    entry: Path | None = field(default=None)


class StInstance:
    """One translated FB with its GVLs: :meth:`cycle` is one call of the FB.

    ``vars``: the FB's variables (a ctypes structure: inputs, outputs, internals); ``gvl[name]``:
    the global variable lists (ctypes structures, the memory the ADS symbols serve);
    ``python_source``: the generated code; ``clock``: the task's time in ms (``TIME()``, the
    start of the current cycle) the timers read, advanced by ``cycle_ms`` at every cycle;
    ``startup``: how it was made (:class:`StartupCost`, from :func:`build_project`).
    """

    def __init__(
        self,
        impl: Callable[[], None],
        vars_: ctypes.Structure,
        gvl: dict[str, ctypes.Structure],
        translation: Translation,
        clock: list[int],
        cycle_ms: int = 1,
    ) -> None:
        self._impl = impl
        self.vars = vars_
        self.gvl = gvl
        self.python_source = translation.source
        self._t = translation
        self.clock = clock
        self.cycle_ms = int(cycle_ms)
        self.startup: StartupCost | None = None

    @property
    def gvl_declared(self) -> dict[str, Fields]:
        """The GVLs' variables with their declared types, as the project declares them: the
        symbols and data types the simulated PLC serves over ADS."""
        return self._t.gvl_fields

    def cycle(self) -> None:
        try:
            self._impl()
        except StRuntimeError:
            raise
        except Exception as exc:
            raise StRuntimeError(f"{self._locate(exc)}: {type(exc).__name__}: {exc}") from exc
        finally:
            self.clock[0] = (self.clock[0] + self.cycle_ms) & 0xFFFFFFFF

    def _locate(self, exc: BaseException) -> str:
        t = self._t
        for frame in reversed(traceback.extract_tb(exc.__traceback__)):
            if frame.filename == t.filename and frame.lineno is not None:
                line = t.line_map.get(frame.lineno)
                if line is not None:
                    text = t.line_text.get(line)
                    shown = f" (`{text}`)" if text else ""
                    return f"{t.st_path.name} line {line}{shown}"
        return t.st_path.name


def _struct(name: str, fields: Fields) -> type[ctypes.Structure]:
    return type(name, (ctypes.Structure,), {"_fields_": [(n, ctype_of(t)) for n, t in fields]})


def instantiate(tr: Translation, bindings: Mapping[str, object], cycle_ms: int = 1) -> StInstance:
    """An instance of the translated FB, its interface variables bound to ``bindings`` (each
    checked against its interface first: StTranslationError)."""
    for var, itf in tr.interfaces.items():
        if var not in bindings:
            raise StTranslationError(f"{tr.fb}.{var}: {itf.name} needs a Python implementation")
        check_binding(itf, bindings[var], var)
    ns: dict[str, Any] = dict(HELPERS)
    clock = [0]
    ns["_clock"] = clock
    gvl: dict[str, ctypes.Structure] = {}
    for gname, gfields in tr.gvl_fields.items():
        gvl[gname] = _struct(gname, gfields)()
        ns[f"G_{gname}"] = gvl[gname]
    for mname, mfields in tr.method_fields.items():
        ns[f"_M_{mname}"] = _struct(f"{tr.fb}_{mname}", mfields)
    exec(compile(tr.source, tr.filename, "exec"), ns)  # noqa: S102 - generated from the ST
    for gname, code in tr.gvl_init:
        exec(compile(code, f"<st:{gname}>", "exec"), ns)  # noqa: S102 - generated from the ST
    v = _struct(f"{tr.fb}_vars", tr.vars_fields)()
    for name, expr in tr.prebound.items():  # inner views first: insertion order
        ns[name] = eval(expr, ns, {"v": v})  # noqa: S307 - generated from the parsed ST
    impl = ns["Impl"](v, dict(bindings))
    return StInstance(impl, v, gvl, tr, clock, cycle_ms)


def cache_dir() -> Path:
    return parse_cache.cache_dir().parent / "st-translated"


def _version(dist: str) -> str:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return "unknown"


def cache_key(plcproj: Path, fb: str, constants: Mapping[str, bool | int | float]) -> str:
    """The entry of ``fb`` of ``plcproj`` with ``constants``; StTranslationError for a file of
    the project that cannot be read."""
    h = hashlib.sha256()
    for part in (
        f"format {TRANSLATION_FORMAT}",
        _version("cableref"),
        _version("blark"),
        fb,
        repr(sorted((k, repr(v)) for k, v in constants.items())),
    ):
        h.update(part.encode() + b"\0")
    # the translator's own code: a changed translator never runs an old translation
    for src in sorted(Path(__file__).parent.glob("*.py")):
        h.update(src.read_bytes())
    try:
        files = [plcproj, *compiled_files(plcproj)]
        for f in files:
            h.update(f.name.encode() + b"\0" + parse_cache.canonical(f.read_bytes()) + b"\0")
    except OSError as exc:
        raise StTranslationError(f"{plcproj}: cannot read the project ({exc})") from exc
    return h.hexdigest()


def build_project(
    plcproj: Path,
    fb: str,
    bindings: Mapping[str, object],
    constants: Mapping[str, bool | int | float] | None = None,
    cycle_ms: int = 1,
) -> StInstance:
    """:func:`~cableref.plc.st.instance.build` of ``fb`` of ``plcproj``, through the cache of
    translated projects; the instance's ``startup`` says what it cost."""
    t0 = time.perf_counter()
    constants = dict(constants or {})
    key = cache_key(plcproj, fb, constants)
    entry = cache_dir() / f"{key}.pickle"
    tr = parse_cache.read_pickle(entry, Translation)
    from_cache = tr is not None
    parsed = 0
    if tr is None:
        from cableref.plc.st.instance import translate  # blark: only for a cold start
        from cableref.plc.st.sources import load_sources

        before = parse_cache.STATS.parses
        tr = translate(load_sources(plcproj), fb, constants)
        parsed = parse_cache.STATS.parses - before
        parse_cache.write_pickle(entry, tr)
    inst = instantiate(tr, bindings, cycle_ms)
    inst.startup = StartupCost(
        cached=from_cache,
        seconds=time.perf_counter() - t0,
        parsed_files=parsed,
        entry=entry,
    )
    return inst
