"""``cableref plc new-project --name NAME DIR``: a copy of the shipped TwinCAT project for one
robot, with every GUID fresh, so that two of them sit in one TwinCAT solution (two robots on one
IPC) without colliding.

What changes from the shipped ``CableRef``: the ``.plcproj`` (``NAME.plcproj``, its ``<Name>`` and
``<DefaultNamespace>`` NAME, its project, application and type-system GUIDs), the task
(``NAMETask.TcTTO``, ``<Task Name="NAMETask">``, its ``Id`` and its ``TaskFBGuid``, ``Fb_init``,
``Fb_exit``, ``CycleUpdate``, ``PostCycleUpdate``) and the ``Id`` of every object, method,
property and action. The code does not change: the GVLs keep their names (``GVL_CableRef``: the
ADS symbols are per PLC runtime, port 851, 852, ..., and the PC side names them so), and the
simulated PLC reuses the shipped project's parse (its cache ignores GUIDs).
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import uuid
from pathlib import Path

from cableref.base.errors import ConfigError, InputError
from cableref.plc.project import default_project

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")
_GUID = r"\{[0-9a-fA-F]{8}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{4}-[0-9a-fA-F]{12}\}"
#: The elements whose GUID identifies this project or task (others, e.g. the XmlArchive's
#: ``OptionKey`` type id, are fixed ids of TwinCAT itself and stay).
_OWN_GUIDS = re.compile(
    r"(?P<head>(?:\bId=\"|<(?P<tag>ProjectGuid|Application|TypeSystem|Implicit_Task_Info|"
    r"Implicit_KindOfTask|Implicit_Jitter_Distribution|LibraryReferences|TaskFBGuid|Fb_init|"
    r"Fb_exit|CycleUpdate|PostCycleUpdate)>))(?P<guid>" + _GUID + ")"
)
_SHIPPED_NAME = "CableRef"
_SHIPPED_TASK = "PlcTask"


def task_name(name: str) -> str:
    return f"{name}Task"


def _fresh_guids(text: str, seen: dict[str, str]) -> str:
    def new(m: re.Match[str]) -> str:
        old = m.group("guid").lower()
        seen.setdefault(old, "{" + str(uuid.uuid4()) + "}")
        return m.group("head") + seen[old]

    return _OWN_GUIDS.sub(new, text)


def _rewrite(rel: Path, text: str, name: str, seen: dict[str, str]) -> tuple[Path, str]:
    """The new path and text of one file of the shipped project."""
    task = task_name(name)
    if rel.suffix == ".plcproj":
        rel = rel.with_name(f"{name}.plcproj")
        text = text.replace(f"<Name>{_SHIPPED_NAME}</Name>", f"<Name>{name}</Name>")
        text = text.replace(
            f"<DefaultNamespace>{_SHIPPED_NAME}</DefaultNamespace>",
            f"<DefaultNamespace>{name}</DefaultNamespace>",
        )
        text = text.replace(f'Include="{_SHIPPED_TASK}.TcTTO"', f'Include="{task}.TcTTO"')
    elif rel.suffix == ".TcTTO":
        rel = rel.with_name(f"{task}.TcTTO")
        text = text.replace(f'<Task Name="{_SHIPPED_TASK}"', f'<Task Name="{task}"')
    return rel, _fresh_guids(text, seen)


def new_project(name: str, dest: Path, template: Path | None = None) -> Path:
    """Write the project ``name`` into the directory ``dest`` (new, or empty); returns its
    ``.plcproj``. Written beside ``dest`` and renamed into place: never half a project."""
    if not _NAME.fullmatch(name):
        raise InputError(
            f"--name: {name!r} is not a TwinCAT identifier (a letter or _, then letters, "
            "digits or _, at most 64)"
        )
    if dest.exists() and (not dest.is_dir() or any(dest.iterdir())):
        raise InputError(f"{dest}: exists and is not an empty directory")
    plcproj = template or default_project()
    src = plcproj.parent
    if not plcproj.is_file():
        raise ConfigError(f"no TwinCAT project at {plcproj}")
    try:
        return _write(src, name, dest)
    except OSError as exc:
        raise InputError(f"{dest}: cannot write the project there ({exc.strerror or exc})") from exc


def _write(src: Path, name: str, dest: Path) -> Path:
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}-", dir=dest.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o777 & ~umask)  # mkdtemp's 0700 would stay after the rename
        seen: dict[str, str] = {}
        for f in sorted(src.rglob("*")):
            if not f.is_file():
                continue
            rel, text = _rewrite(f.relative_to(src), f.read_text(encoding="utf-8"), name, seen)
            out = tmp / rel
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(text.encode("utf-8"))
        if dest.exists():
            dest.rmdir()
        tmp.rename(dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest / f"{name}.plcproj"


__all__ = ["new_project", "task_name"]
