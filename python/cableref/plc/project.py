"""The TwinCAT 3 PLC project in ``plc/CableRef``: its objects, and the readable ``.st`` views.

The project's TwinCAT files (``.plcproj`` and one ``.TcPOU`` / ``.TcDUT`` / ``.TcGVL`` / ``.TcIO``
per object, TwinCAT 3.1's XML with the code in CDATA) are the source of truth: they are what
TwinCAT opens and saves. ``plc/st/`` holds a generated, read-only ``.st`` view of each object (the
declaration, the body and the methods in one file, in the layout blark parses) for review and
diffs; ``tests/test_plc_project.py`` fails when a view is stale. Regenerate them with

    python -m cableref.plc.project --write-views
"""

from __future__ import annotations

import argparse
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

from cableref.base.errors import ConfigError

_MSBUILD = "{http://schemas.microsoft.com/developer/msbuild/2003}"
#: Object files of a PLC project that carry Structured Text (the task object .TcTTO does not).
CODE_SUFFIXES = (".TcPOU", ".TcDUT", ".TcGVL", ".TcIO")
#: The closing keyword a view adds after a POU's body (TwinCAT stores none).
_POU_END = {
    "FUNCTION_BLOCK": "END_FUNCTION_BLOCK",
    "PROGRAM": "END_PROGRAM",
    "FUNCTION": "END_FUNCTION",
}


def repo_plc_dir() -> Path:
    """``plc/`` of the source checkout: the working directory's when it has one (the tool is run
    from the checkout's root), else the one beside an editable install."""
    here = Path.cwd() / "plc"
    if (here / "CableRef").is_dir():
        return here
    return Path(__file__).resolve().parents[3] / "plc"


def repo_project() -> Path:
    """The project an engineer adds to a TwinCAT solution: ``plc/CableRef/CableRef.plcproj``,
    the source of truth."""
    return repo_plc_dir() / "CableRef" / "CableRef.plcproj"


#: The copy of ``plc/CableRef`` inside the package, so that an installed wheel (``sim serve``,
#: ``demo --network``) runs the same Structured Text; written by ``--write-views``, checked in CI.
PACKAGED = Path(__file__).resolve().parents[1] / "data" / "twincat" / "CableRef"


def default_project() -> Path:
    """The project the simulated PLC runs: the package's copy of ``plc/CableRef``."""
    return PACKAGED / "CableRef.plcproj"


def checkout_copy(plcproj: Path) -> Path:
    """Where a checkout keeps the package's copy of its project ``plcproj``."""
    return plcproj.parent.parent.parent / "python" / "cableref" / "data" / "twincat" / "CableRef"


def expected_copies(repo: Path | None = None, dest: Path | None = None) -> dict[Path, bytes]:
    """The bytes every file of the package's copy (``dest``, default: the checkout's) must have:
    those of ``plc/CableRef``."""
    plcproj = repo or repo_project()
    src, dest = plcproj.parent, dest or checkout_copy(plcproj)
    return {dest / f.relative_to(src): f.read_bytes() for f in src.rglob("*") if f.is_file()}


@dataclass(frozen=True)
class PlcMethod:
    name: str
    declaration: str
    implementation: str | None  # None in an interface (.TcIO): declaration only


@dataclass(frozen=True)
class PlcProperty:
    """A property: its declaration (``PROPERTY name : TYPE``) and its Get and Set, each a
    declaration (its VAR block) and an implementation (None: the accessor is absent)."""

    name: str
    declaration: str
    get: tuple[str, str | None] | None
    set: tuple[str, str | None] | None


@dataclass(frozen=True)
class PlcAction:
    name: str
    implementation: str


@dataclass(frozen=True)
class PlcObject:
    """One TwinCAT object (a POU, DUT, GVL or interface) read from its XML file."""

    kind: str  # the XML element: POU, DUT, GVL, Itf
    name: str
    path: Path  # the object's file
    declaration: str
    implementation: str | None
    methods: tuple[PlcMethod, ...] = field(default=())
    properties: tuple[PlcProperty, ...] = field(default=())
    actions: tuple[PlcAction, ...] = field(default=())

    def st_view(self) -> str:
        """The object as one ``.st`` text (declaration, body, methods) in blark's layout."""
        parts = [self.declaration.rstrip("\n")]
        if self.kind == "POU":
            if self.implementation and self.implementation.strip():
                parts.append(self.implementation.rstrip("\n"))
            parts.append(_POU_END[_pou_keyword(self)])
        elif self.kind == "Itf":
            parts.append("END_INTERFACE")
        text = "\n".join(parts) + "\n"
        for m in self.methods:
            body = [m.declaration.rstrip("\n")]
            if m.implementation and m.implementation.strip():
                body.append(m.implementation.rstrip("\n"))
            body.append("END_METHOD")
            text += "\n" + "\n".join(body) + "\n"
        for p in self.properties:
            for kind, acc in (("Get", p.get), ("Set", p.set)):
                if acc is None:
                    continue
                body = [f"// {p.name}: {kind}", p.declaration.rstrip("\n")]
                body += [s.rstrip("\n") for s in acc if s and s.strip()]
                body.append("END_PROPERTY")
                text += "\n" + "\n".join(body) + "\n"
        for a in self.actions:
            body = [f"ACTION {a.name}:"]
            if a.implementation.strip():
                body.append(a.implementation.rstrip("\n"))
            body.append("END_ACTION")
            text += "\n" + "\n".join(body) + "\n"
        return text


def _pou_keyword(obj: PlcObject) -> str:
    for line in obj.declaration.splitlines():
        word = line.strip().split(" ", 1)[0] if line.strip() else ""
        if word in _POU_END:
            return word
    raise ConfigError(f"{obj.path}: no FUNCTION_BLOCK, PROGRAM or FUNCTION header")


def _cdata(elem: ET.Element | None) -> str | None:
    return None if elem is None else (elem.text or "")


def read_object(path: Path) -> PlcObject:
    """Read one ``.TcPOU`` / ``.TcDUT`` / ``.TcGVL`` / ``.TcIO`` file."""
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"{path}: not a readable TwinCAT object ({exc})") from exc
    if root.tag != "TcPlcObject" or len(root) != 1:
        raise ConfigError(f"{path}: expected one object inside <TcPlcObject>")
    obj = root[0]
    name = obj.get("Name")
    decl = _cdata(obj.find("Declaration"))
    if name is None or decl is None:
        raise ConfigError(f"{path}: <{obj.tag}> without Name or <Declaration>")
    methods = tuple(
        PlcMethod(
            m.get("Name", ""),
            _cdata(m.find("Declaration")) or "",
            _cdata(m.find("Implementation/ST")),
        )
        for m in obj.findall("Method")
    )
    properties = tuple(
        PlcProperty(
            p.get("Name", ""),
            _cdata(p.find("Declaration")) or "",
            _accessor(p.find("Get")),
            _accessor(p.find("Set")),
        )
        for p in obj.findall("Property")
    )
    actions = tuple(
        PlcAction(a.get("Name", ""), _cdata(a.find("Implementation/ST")) or "")
        for a in obj.findall("Action")
    )
    unknown = sorted(
        {c.tag for c in obj}
        - {"Declaration", "Implementation", "Method", "Property", "Action", "LineIds"}
        - _KNOWN_CHILDREN.get(obj.tag, set())
    )
    if unknown:
        raise ConfigError(f"{path}: <{obj.tag}> has parts the views do not show: {unknown}")
    return PlcObject(
        obj.tag,
        name,
        path,
        decl,
        _cdata(obj.find("Implementation/ST")),
        methods,
        properties,
        actions,
    )


#: Children of an object that carry no code of their own.
_KNOWN_CHILDREN: dict[str, set[str]] = {"POU": {"ObjectProperties"}, "Itf": set(), "DUT": set()}


def _accessor(elem: ET.Element | None) -> tuple[str, str | None] | None:
    """A property's Get or Set: (its declaration, its implementation)."""
    if elem is None:
        return None
    return _cdata(elem.find("Declaration")) or "", _cdata(elem.find("Implementation/ST"))


def compiled_files(plcproj: Path) -> list[Path]:
    """The files of the project's ``<Compile Include=...>`` items, in the project's order."""
    try:
        root = ET.parse(plcproj).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"{plcproj}: not a readable .plcproj ({exc})") from exc
    items = [c.get("Include", "") for c in root.iter(f"{_MSBUILD}Compile")]
    return [plcproj.parent / Path(*i.split("\\")) for i in items]


def read_project(plcproj: Path | None = None) -> dict[str, PlcObject]:
    """Every code object of the project by name (``.TcTTO`` task objects are left out)."""
    plcproj = plcproj or default_project()
    objects = {}
    for path in compiled_files(plcproj):
        if path.suffix in CODE_SUFFIXES:
            obj = read_object(path)
            objects[obj.name] = obj
    return objects


def view_path(obj: PlcObject, views: Path, plcproj: Path) -> Path:
    """Where the view of ``obj`` lives: the object's folder under ``views``, ``NAME.st``."""
    rel = obj.path.parent.relative_to(plcproj.parent)
    return views / rel / f"{obj.name}.st"


def view_header(obj: PlcObject, plcproj: Path) -> str:
    rel = obj.path.relative_to(plcproj.parent.parent).as_posix()
    return (
        f"// GENERATED from plc/{rel}: do not edit (edit the TwinCAT file, then run\n"
        "// python -m cableref.plc.project --write-views).\n"
    )


def expected_views(plcproj: Path | None = None, views: Path | None = None) -> dict[Path, str]:
    """The text every view file must have."""
    plcproj = plcproj or repo_project()
    views = views or plcproj.parent.parent / "st"
    return {
        view_path(o, views, plcproj): view_header(o, plcproj) + o.st_view()
        for o in read_project(plcproj).values()
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m cableref.plc.project", description=__doc__)
    ap.add_argument("--project", type=Path, default=None, help="the .plcproj (default: shipped)")
    ap.add_argument(
        "--write-views",
        action="store_true",
        help="rewrite plc/st/ and the package's copy from the project",
    )
    args = ap.parse_args(argv)
    want = {p: t.encode("utf-8") for p, t in expected_views(args.project).items()}
    if args.project is None:
        want.update(expected_copies())
    stale = [p for p, data in want.items() if not p.exists() or p.read_bytes() != data]
    if args.write_views:
        for p in stale:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(want[p])
            print(f"wrote {p}")
        return 0
    for p in stale:
        print(f"stale: {p}")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
