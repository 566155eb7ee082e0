""":func:`load_sources`: every object of a ``.plcproj``, parsed by blark (one file at a time,
through :mod:`cableref.plc.st.parse_cache`), and the type model of its DUTs and GVLs: enums,
packed structures as ``ctypes`` structures, global variables and constants."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TypeAlias

from blark import transform as tf

from cableref.plc.project import CODE_SUFFIXES, compiled_files
from cableref.plc.st.expressions import const_eval, spec_type, var_blocks
from cableref.plc.st.parse_cache import parse_file
from cableref.plc.st.types import (
    EnumT,
    ItfMethod,
    ItfT,
    Node,
    Pou,
    Sources,
    StructT,
    StTranslationError,
    StType,
    int_literal,
    struct_ctype,
    unsupported,
)

#: A declaration outside the POUs: its object's name, file and node (a DUT or a GVL).
_Decl: TypeAlias = tuple[str, Path, Node]


def load_sources(plcproj: Path) -> Sources:
    """Parse every object of ``plcproj`` with blark; StTranslationError on a parse failure or an
    object the executor cannot place (named, with its file and line)."""
    pous: dict[str, Pou] = {}
    decls: list[_Decl] = []
    comments: dict[str, list[str]] = {}
    paths: dict[str, Path] = {}
    for path in compiled_files(plcproj):
        if path.suffix not in CODE_SUFFIXES:
            continue  # the task object (.TcTTO) carries no code
        for part in parse_file(path):
            name, _, section = part.identifier.partition("/")
            top, _, sub = name.partition(".")
            paths.setdefault(top, path)
            comments.setdefault(top, []).extend(part.comments)
            for item in part.items:
                if not _add_to_pou(pous, top, sub, section, path, item):
                    decls.append((top, path, item))
    src = Sources(pous, {}, {}, {}, paths, comments)
    for step in (_build_enums, _build_structures, _build_gvls):
        with guarded(plcproj):
            step(src, decls)
    with guarded(plcproj):
        _build_interfaces(src)
    return src


@contextmanager
def guarded(path: Path) -> Iterator[None]:
    """A lookup the translator did not foresee (a KeyError, an AttributeError of an unexpected
    node) is still a start-up StTranslationError naming the file, not a traceback."""
    try:
        yield
    except StTranslationError:
        raise
    except (KeyError, AttributeError, TypeError, ValueError, IndexError) as exc:
        raise StTranslationError(
            f"{path.name}: the simulated PLC cannot translate it ({type(exc).__name__}: {exc})"
        ) from exc


def _owner(pous: dict[str, Pou], top: str, item: Node, path: Path) -> Pou:
    pou = pous.get(top)
    if pou is None:
        raise unsupported(item, path, f"a part of {top} before its declaration")
    return pou


def _add_to_pou(
    pous: dict[str, Pou], top: str, sub: str, section: str, path: Path, item: Node
) -> bool:
    """Put a POU's declaration, method, property accessor, action or body in place (``sub``:
    ``M_Method``, ``prop.get``, ``A_Action`` or empty; ``section``: ``declaration``,
    ``implementation`` or empty for an action); False for anything else (DUTs, GVLs)."""
    if isinstance(item, tf.FunctionBlock | tf.Program | tf.Interface | tf.Function):
        pous[top] = Pou(top, path, item, None)
        return True
    if not isinstance(item, tf.Method | tf.Property | tf.Action | tf.StatementList):
        return False
    pou = _owner(pous, top, item, path)
    prop, _, accessor = sub.rpartition(".")
    if isinstance(item, tf.Method):
        pou.methods[sub] = (item, pou.methods.get(sub, (None, None))[1])
    elif isinstance(item, tf.Property):
        if accessor.lower() not in ("get", "set"):
            raise unsupported(item, path, f"property part {sub!r} (neither Get nor Set)")
        pou.properties.setdefault(prop, {})[accessor.lower()] = (item, None)
    elif isinstance(item, tf.Action):
        pou.actions[str(item.name)] = item.body
    elif not sub:
        pou.body = item
    elif sub in pou.methods:
        pou.methods[sub] = (pou.methods[sub][0], item)
    elif accessor.lower() in ("get", "set") and prop in pou.properties:
        acc = pou.properties[prop]
        acc[accessor.lower()] = (acc[accessor.lower()][0], item)
    elif section == "" and "." not in sub:
        pou.actions[sub] = item  # an <Action>: its implementation only
    else:
        raise unsupported(item, path, f"the body of {top}.{sub}, which is not declared")
    return True


def _data_types(decls: list[_Decl]) -> list[_Decl]:
    return [(n, p, d) for n, p, d in decls if isinstance(d, tf.DataTypeDeclaration)]


def _build_enums(src: Sources, decls: list[_Decl]) -> None:
    # enums first: structures use them
    for _name, path, d in _data_types(decls):
        dd = d.declaration
        if not isinstance(dd, tf.EnumeratedTypeDeclaration):
            continue
        spec = dd.init.spec
        values = []
        nxt = 0
        for v in spec.values or []:
            if v.value is not None:
                if not isinstance(v.value, tf.Integer):
                    raise unsupported(v, path, "enum values must be integer literals")
                nxt = int_literal(v.value)
            values.append((str(v.name), nxt))
            nxt += 1
        base = str(spec.type_name) if spec.type_name else "INT"
        src.types[str(dd.name)] = EnumT(str(dd.name), base, tuple(values))


def _build_structures(src: Sources, decls: list[_Decl]) -> None:
    for name, path, d in _data_types(decls):
        dd = d.declaration
        if isinstance(dd, tf.EnumeratedTypeDeclaration):
            continue
        if not isinstance(dd, tf.StructureTypeDeclaration):
            raise unsupported(dd, path)
        if dd.extends is not None:
            raise unsupported(dd, path, "EXTENDS")
        packed = any("'pack_mode' := '1'" in c for c in src.comments.get(name, []))
        fields: list[tuple[str, StType]] = []
        for el in dd.declarations:
            t = spec_type(src, el.init, path)
            if getattr(el.init, "value", None) is not None:
                raise unsupported(el, path, "initial values in structures")
            for dv in el.variables:
                fields.append((str(dv.variable.name), t))
        st = StructT(str(dd.name), fields, packed)
        st.ctype = struct_ctype(st)
        src.types[st.name] = st


def _build_gvls(src: Sources, decls: list[_Decl]) -> None:
    for name, path, d in decls:
        if isinstance(d, tf.DataTypeDeclaration):
            continue
        if not isinstance(d, tf.GlobalVariableDeclarations):
            raise unsupported(d, path)
        const = d.attrs is not None and "constant" in str(d.attrs).lower()
        for gv in d.items:
            t = spec_type(src, gv.init, path)
            value = getattr(gv.init, "value", None)
            for var in gv.spec.variables:
                if const:
                    v = const_eval(src, value, t, path)
                    src.constants.setdefault(name, {})[str(var)] = (t, v)
                else:
                    src.gvl_vars.setdefault(name, []).append((str(var), t, value))


def _build_interfaces(src: Sources) -> None:
    itfs = [pou for pou in src.pous.values() if pou.is_interface]
    for pou in itfs:
        src.types[pou.name] = ItfT(pou.name, {})
    for pou in itfs:
        itf = src.types[pou.name]
        assert isinstance(itf, ItfT)
        for pname, acc in pou.properties.items():
            decl = next(d for d, _ in acc.values())
            raise unsupported(decl, pou.path, f"the interface property {pou.name}.{pname}")
        for mname, (m, _) in pou.methods.items():
            blocks = var_blocks(src, m.declarations, pou.path)
            ret = spec_type(src, m.return_type, pou.path) if m.return_type else None
            itf.methods[mname] = ItfMethod(
                mname,
                [(n, t) for k, n, t, _ in blocks if k == "input"],
                [(n, t) for k, n, t, _ in blocks if k == "output"],
                ret,
            )
