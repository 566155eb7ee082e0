"""The TwinCAT 3 project in plc/CableRef: every object parses with blark, the project lists every
file, the task runs MAIN at 1 ms, the skeleton CNC implements the interface, and the generated
.st views in plc/st agree with the TwinCAT files (the source of truth)."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from blark.parse import parse as blark_parse

from cableref.plc import project
from cableref.plc.st import ItfT, load_sources, type_name
from cableref.plc.st.expressions import var_blocks

ROOT = Path(__file__).resolve().parents[1]
PLCPROJ = ROOT / "plc" / "CableRef" / "CableRef.plcproj"
PLC = PLCPROJ.parent.parent
MSB = "{http://schemas.microsoft.com/developer/msbuild/2003}"


def _all_plc_files() -> list[Path]:
    return sorted(
        p for p in PLC.rglob("*") if p.suffix in (*project.CODE_SUFFIXES, ".st", ".plcproj")
    )


def _parse_params() -> list[object]:
    # the project (every file) and the bridge FB take seconds each to parse: the slow lane
    return [
        pytest.param(p, marks=pytest.mark.slow)
        if p.suffix == ".plcproj" or p.stat().st_size > 8000
        else p
        for p in _all_plc_files()
    ]


@pytest.mark.parametrize("path", _parse_params(), ids=lambda p: p.relative_to(PLC).as_posix())
def test_every_plc_file_parses_with_blark(path: Path) -> None:
    results = list(blark_parse(path))
    assert results, f"{path}: blark found no code"
    for res in results:
        assert res.exception is None, f"{path} ({res.identifier}): {res.exception}"
        res.transform()


def test_project_lists_every_object_and_the_libraries() -> None:
    listed = {p.resolve() for p in project.compiled_files(PLCPROJ)}
    on_disk = {
        p.resolve()
        for p in PLCPROJ.parent.rglob("*")
        if p.suffix in (*project.CODE_SUFFIXES, ".TcTTO")
    }
    assert listed == on_disk
    root = ET.parse(PLCPROJ).getroot()
    libs = {r.get("Include") for r in root.iter(f"{MSB}PlaceholderReference")}
    assert {"Tc2_Standard", "Tc2_System"} <= libs  # F_GetSystemTime is Tc2_System's
    objects = project.read_project(PLCPROJ)
    ids = [o.path.read_text("utf-8") for o in objects.values()]
    assert all('Version="1.1.0.1"' in text for text in ids)
    main = objects["MAIN"].implementation or ""
    assert "F_GetSystemTime" in main and "GETSYSTEMTIME" not in main


def test_task_runs_main_every_millisecond() -> None:
    task = ET.parse(PLCPROJ.parent / "PlcTask.TcTTO").getroot().find("Task")
    assert task is not None
    assert task.findtext("CycleTime") == "1000"  # microseconds
    assert task.findtext("PouCall/Name") == "MAIN"
    # what XAE 4024 writes in every task object, each a GUID of its own
    guids = [task.findtext(k) for k in ("TaskFBGuid", "Fb_init", "Fb_exit", "CycleUpdate")]
    guids.append(task.findtext("PostCycleUpdate"))
    assert all(g and re.fullmatch(r"\{[0-9a-f-]{36}\}", g) for g in guids), guids
    assert len(set(guids)) == 5
    root = ET.parse(PLCPROJ).getroot()
    assert root.find(f"{MSB}ProjectExtensions/{MSB}PlcProjectOptions/{MSB}XmlArchive") is not None


@pytest.mark.slow
def test_cnc_skeleton_implements_the_interface() -> None:
    src = load_sources(PLCPROJ)
    itf = src.types["I_CableRefCnc"]
    assert isinstance(itf, ItfT)
    fb = src.pous["FB_CableRefCnc"]
    assert fb.decl.implements is not None and "I_CableRefCnc" in str(fb.decl.implements)
    assert set(fb.methods) == set(itf.methods)
    for name, meth in itf.methods.items():
        decl, body = fb.methods[name]
        blocks = var_blocks(src, decl.declarations, fb.path)
        ins = [(n, type_name(t)) for k, n, t, _ in blocks if k == "input"]
        outs = [(n, type_name(t)) for k, n, t, _ in blocks if k == "output"]
        assert ins == [(n, type_name(t)) for n, t in meth.inputs], name
        assert outs == [(n, type_name(t)) for n, t in meth.outputs], name
        assert body is not None and body.statements, f"{name}: the skeleton has a body"
    main_vars = src.pous["MAIN"].decl
    assert "FB_CableRefCnc" in str(main_vars)  # MAIN instantiates a type that exists


def test_st_views_agree_with_the_twincat_files() -> None:
    want = project.expected_views(PLCPROJ)
    on_disk = {p.resolve() for p in (PLC / "st").rglob("*.st")}
    assert {p.resolve() for p in want} == on_disk, "a view without an object, or the reverse"
    stale = [p for p, text in want.items() if p.read_text("utf-8") != text]
    assert not stale, f"stale views {stale}: run python -m cableref.plc.project --write-views"


def test_the_package_carries_the_same_project() -> None:
    # An installed wheel runs the simulated PLC from its own copy: it must be plc/CableRef's.
    copy = project.checkout_copy(PLCPROJ)
    want = project.expected_copies(PLCPROJ, copy)
    assert want, "plc/CableRef is empty"
    stale = [str(p) for p, data in want.items() if not p.exists() or p.read_bytes() != data]
    assert not stale, f"run python -m cableref.plc.project --write-views: {stale}"
    extra = {p for p in copy.rglob("*") if p.is_file()} - set(want)
    assert not extra, f"files in the package's copy that plc/CableRef lacks: {sorted(extra)}"


def test_the_installed_package_has_its_project() -> None:
    # What the simulated PLC runs, wherever the package is installed (a wheel, or editable).
    plcproj = project.default_project()
    assert plcproj.is_file()
    assert (plcproj.parent / "POUs" / "FB_CableRefBridge.TcPOU").read_bytes() == (
        PLCPROJ.parent / "POUs" / "FB_CableRefBridge.TcPOU"
    ).read_bytes()
