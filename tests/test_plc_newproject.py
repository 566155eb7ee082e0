"""``cableref plc new-project``: the shipped TwinCAT project with fresh GUIDs and its own name,
task and namespace; the task object carries what XAE 4024 writes; the project so made, and a
copy re-saved the way XAE saves (UTF-8 BOM, CRLF, LineIds, another ProductVersion), both parse
and run a move in the simulated PLC."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import cableref as cr
from cableref.plc import PlcErrorId, State
from cableref.plc.interface import CableRefCommand, Command
from cableref.plc.project import default_project
from cableref.plc.st import parse_cache
from test_plc_st import Bench

MSB = "{http://schemas.microsoft.com/developer/msbuild/2003}"
TASK_FIELDS = ("TaskFBGuid", "Fb_init", "Fb_exit", "CycleUpdate", "PostCycleUpdate")
GUID = re.compile(r"\{[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\}")


def _guids(root: Path) -> set[str]:
    """The project's own GUIDs: ids of objects, of the project, of the task."""
    out: set[str] = set()
    for f in root.rglob("*"):
        if f.is_file() and f.suffix != ".st":
            text = f.read_text(encoding="utf-8-sig")
            text = text.replace("{54dd0eac-a6d8-46f2-8c27-2f43c7e49861}", "")  # TwinCAT's own
            out |= set(GUID.findall(text.lower()))
    return out


def xae_resave(src: Path, dest: Path) -> None:
    """``src`` as XAE 4024 re-saves it: BOM, CRLF, a LineIds block per code part of a POU, its
    ProductVersion."""
    shutil.copytree(src, dest)
    for f in dest.rglob("*"):
        if not f.is_file():
            continue
        text = f.read_text(encoding="utf-8")
        text = text.replace('ProductVersion="3.1.4024.0"', 'ProductVersion="3.1.4024.12"')
        if f.suffix == ".TcPOU":
            name = re.search(r'<POU Name="([^"]+)"', text).group(1)  # type: ignore[union-attr]
            parts = [name] + [f"{name}.{m}" for m in re.findall(r'<Method Name="([^"]+)"', text)]
            ids = "".join(
                f'    <LineIds Name="{p}">\n      <LineId Id="{k + 3}" Count="0" />\n'
                "    </LineIds>\n"
                for k, p in enumerate(parts)
            )
            text = text.replace("  </POU>", ids + "  </POU>")
        f.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode("utf-8"))


def move_pose(bench: Bench) -> None:
    """One MOVE_POSE of 50 ms through the project's FB: it ends DONE at the target."""

    def fill(c: CableRefCommand) -> None:
        c.command = Command.MOVE_POSE
        c.target_pose[:] = [0.01, 0, 0, 0, 0, 0]
        c.duration = 0.05

    bench.send(fill)
    assert bench.st.state == State.BUSY, PlcErrorId(bench.st.error_id).name
    bench.run(60)
    assert bench.st.state == State.DONE and bench.st.pose_valid
    assert np.allclose(bench.st.pose[:], [0.01, 0, 0, 0, 0, 0], atol=1e-12)


@pytest.fixture(scope="module")
def made(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``cableref plc new-project --name Robot2 DIR``, through the real command."""
    dest = tmp_path_factory.mktemp("newproject") / "Robot2"
    res = subprocess.run(
        [sys.executable, "-m", "cableref", "plc", "new-project", "--name", "Robot2"]
        + [str(dest), "--json"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["task"] == "Robot2Task" and Path(out["plcproj"]) == dest / "Robot2.plcproj"
    return dest


@pytest.mark.cli
def test_new_project_has_fresh_guids_its_name_task_and_namespace(made: Path) -> None:
    shipped = default_project().parent
    assert not _guids(made) & _guids(shipped), "a GUID of the shipped project was kept"
    root = ET.parse(made / "Robot2.plcproj").getroot()
    assert root.findtext(f"{MSB}PropertyGroup/{MSB}Name") == "Robot2"
    assert root.findtext(f"{MSB}PropertyGroup/{MSB}DefaultNamespace") == "Robot2"
    assert root.find(f"{MSB}ProjectExtensions/{MSB}PlcProjectOptions") is not None
    included = {c.get("Include") for c in root.iter(f"{MSB}Compile")}
    assert "Robot2Task.TcTTO" in included and "PlcTask.TcTTO" not in included
    task = ET.parse(made / "Robot2Task.TcTTO").getroot().find("Task")
    assert task is not None and task.get("Name") == "Robot2Task"
    values = [task.findtext(k) for k in TASK_FIELDS]
    assert all(v and GUID.fullmatch(v) for v in values) and len(set(values)) == 5
    # the code is the shipped code
    for f in shipped.rglob("*.TcPOU"):
        ours = (made / f.relative_to(shipped)).read_text(encoding="utf-8")
        assert GUID.sub("", ours) == GUID.sub("", f.read_text(encoding="utf-8"))


def test_new_project_refuses_a_bad_name_or_a_full_directory(tmp_path: Path) -> None:
    from cableref.base.errors import InputError
    from cableref.plc.newproject import new_project

    with pytest.raises(InputError, match="not a TwinCAT identifier"):
        new_project("2robots", tmp_path / "a")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "x").write_text("")
    with pytest.raises(InputError, match="not an empty directory"):
        new_project("Robot2", tmp_path / "b")
    with pytest.raises(InputError, match="cannot write the project there"):
        new_project("Robot2", tmp_path / "b" / "x" / "c")  # under a file
    assert not (tmp_path / "a").exists()


@pytest.mark.slow
def test_made_and_xae_resaved_projects_parse_and_run(
    ipanema: cr.Robot, made: Path, tmp_path: Path
) -> None:
    resaved = tmp_path / "Robot2-xae"
    xae_resave(made, resaved)
    raw = (resaved / "POUs" / "FB_CableRefBridge.TcPOU").read_bytes()
    assert raw.startswith(b"\xef\xbb\xbf") and b"\r\n" in raw and b"<LineIds" in raw
    for project in (made / "Robot2.plcproj", resaved / "Robot2.plcproj"):
        before = parse_cache.STATS.parses
        move_pose(Bench(ipanema, project))
        # the code is unchanged: the shipped project's parse is reused, not parsed again
        assert parse_cache.STATS.parses == before
    # and blark itself reads the XAE form as it reads the plain one (small objects: cheap)
    for rel in ("POUs/MAIN.TcPOU", "DUTs/ST_CableRefHeartbeat.TcDUT"):
        plain = parse_cache._parse(made / rel)
        xae = parse_cache._parse(resaved / rel)
        assert [(p.identifier, [str(i) for i in p.items]) for p in xae] == [
            (p.identifier, [str(i) for i in p.items]) for p in plain
        ]
