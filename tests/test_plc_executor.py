"""The Structured Text executor beyond the shipped bridge: properties (Get and Set), actions and
the standard FBs TON, TOF, R_TRIG, F_TRIG run as TwinCAT runs them; what it cannot run is a
start-up error naming the construct, its file and line; the binding check covers the outputs and
results of an interface's methods; a runtime error names the variable."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from cableref.plc.project import default_project, read_project
from cableref.plc.st import StRuntimeError, StTranslationError, build, load_sources

_POU = """<?xml version="1.0" encoding="utf-8"?>
<TcPlcObject Version="1.1.0.1" ProductVersion="3.1.4024.0">
  <POU Name="{name}" Id="{{0a6e3c1e-0000-4000-8000-000000000001}}" SpecialFunc="None">
    <Declaration><![CDATA[{decl}]]></Declaration>
    <Implementation>
      <ST><![CDATA[{body}]]></ST>
    </Implementation>
{members}  </POU>
</TcPlcObject>
"""

_PROPERTY = """    <Property Name="{name}" Id="{{0a6e3c1e-0000-4000-8000-000000000002}}">
      <Declaration><![CDATA[PROPERTY {name} : {type}]]></Declaration>
      <Get Name="Get" Id="{{0a6e3c1e-0000-4000-8000-000000000003}}">
        <Declaration><![CDATA[VAR
END_VAR
]]></Declaration>
        <Implementation>
          <ST><![CDATA[{get}]]></ST>
        </Implementation>
      </Get>
      <Set Name="Set" Id="{{0a6e3c1e-0000-4000-8000-000000000004}}">
        <Declaration><![CDATA[VAR
END_VAR
]]></Declaration>
        <Implementation>
          <ST><![CDATA[{set}]]></ST>
        </Implementation>
      </Set>
    </Property>
"""

_ACTION = """    <Action Name="{name}" Id="{{0a6e3c1e-0000-4000-8000-000000000005}}">
      <Implementation>
        <ST><![CDATA[{body}]]></ST>
      </Implementation>
    </Action>
"""

FB_T_DECL = """FUNCTION_BLOCK FB_T
VAR_INPUT
    bIn   : BOOL;
    nAt   : INT;
END_VAR
VAR
    fbOn   : TON;
    fbOff  : TOF;
    fbUp   : R_TRIG;
    fbDown : F_TRIG;
    bOn    : BOOL;
    bOff   : BOOL;
    tOn    : TIME;
    nUp    : UDINT;
    nDown  : UDINT;
    nScale : UDINT := 1;
    nValue : UDINT;
    nAct   : UDINT;
    aBuf   : ARRAY[0..3] OF UDINT;
END_VAR
"""
FB_T_BODY = """fbOn(IN := bIn, PT := T#5MS, Q => bOn, ET => tOn);
fbOff(IN := bIn, PT := T#3MS);
bOff := fbOff.Q;
fbUp(CLK := bIn);
fbDown(CLK := bIn);
IF fbUp.Q THEN
    nUp := nUp + 1;
END_IF
IF fbDown.Q THEN
    nDown := nDown + 1;
END_IF
THIS^.Scaled := nUp;     // the Set of a property
nValue := Scaled;        // its Get
A_Count();
IF nAt >= 0 THEN
    aBuf[nAt] := 1;
END_IF"""


def _add_objects(project: Path, objects: dict[str, str]) -> None:
    """Write ``objects`` (file name under POUs/ -> XML) and list them in the .plcproj."""
    plcproj = next(project.glob("*.plcproj"))
    text = plcproj.read_text(encoding="utf-8")
    for fname, xml in objects.items():
        (project / "POUs" / fname).write_text(xml, encoding="utf-8")
        item = (
            f'    <Compile Include="POUs\\{fname}">\n'
            "      <SubType>Code</SubType>\n    </Compile>\n"
        )
        text = text.replace(
            '    <Compile Include="POUs\\MAIN.TcPOU">',
            item + '    <Compile Include="POUs\\MAIN.TcPOU">',
        )
    plcproj.write_text(text, encoding="utf-8")


def _fb_t() -> str:
    members = _PROPERTY.format(
        name="Scaled",
        type="UDINT",
        get="Scaled := nScale * nValue + 0 * nAct;",
        set="nScale := Scaled + 1;",
    ) + _ACTION.format(name="A_Count", body="nAct := nAct + 1;")
    return _POU.format(name="FB_T", decl=FB_T_DECL, body=FB_T_BODY, members=members)


@pytest.fixture(scope="module")
def project(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The shipped project with FB_T (a property, an action, the four standard FBs) added."""
    root = tmp_path_factory.mktemp("executor") / "CableRef"
    shutil.copytree(default_project().parent, root)
    _add_objects(root, {"FB_T.TcPOU": _fb_t()})
    return root / default_project().name


@pytest.mark.slow
def test_properties_actions_and_standard_fbs_run(project: Path) -> None:
    fb = build(load_sources(project), "FB_T", {})
    v = fb.vars
    v.nAt = -1
    trace = []
    # bIn: FALSE for 2 cycles, TRUE for 8, FALSE for 6
    for k, b in enumerate([False] * 2 + [True] * 8 + [False] * 6):
        v.bIn = b
        fb.cycle()
        trace.append((k, bool(v.bOn), int(v.tOn), bool(v.bOff), int(v.nUp), int(v.nDown)))
    on = [k for k, q, *_ in trace if q]
    # TON: IN rose at cycle 2 (t = 2 ms), Q from t = 7 ms (PT 5 ms) until IN fell (cycle 10)
    assert on == list(range(7, 10)), trace
    assert [et for k, _, et, *_ in trace if 2 <= k < 10] == [0, 1, 2, 3, 4, 5, 5, 5]
    # TOF: Q with IN, and 3 ms after it fell (cycles 10, 11, 12), then FALSE
    off = [k for k, _, _, q, *_ in trace if q]
    assert off == list(range(2, 13)), trace
    # one rising edge, one falling edge, each seen once; no falling edge at the first call
    assert [(t[4], t[5]) for t in trace][1:3] == [(0, 0), (1, 0)]
    assert trace[-1][4:] == (1, 1) and trace[10][5] == 1 and trace[9][5] == 0
    # the property's Set (nScale := nUp + 1) then its Get (nScale * nValue); the action
    assert v.nScale == 2 and v.nAct == 16


def test_runtime_index_error_names_the_array(project: Path) -> None:
    fb = build(load_sources(project), "FB_T", {})
    fb.vars.nAt = 7
    line = next(i for i, t in enumerate(_fb_t().splitlines(), 1) if "aBuf[nAt] := 1;" in t)
    with pytest.raises(
        StRuntimeError, match=rf"FB_T.TcPOU line {line}: aBuf index 7 outside \[0..3\]"
    ):
        fb.cycle()


def test_views_keep_properties_and_actions(project: Path) -> None:
    view = read_project(project)["FB_T"].st_view()
    assert "// Scaled: Get\nPROPERTY Scaled : UDINT" in view
    assert "// Scaled: Set\nPROPERTY Scaled : UDINT" in view and "nScale := Scaled + 1;" in view
    assert "ACTION A_Count:\nnAct := nAct + 1;\nEND_ACTION" in view


@pytest.mark.slow
def test_a_cnc_with_a_property_and_an_action_starts(tmp_path: Path) -> None:
    # the case of the bare KeyError: the engineer's FB_CableRefCnc grows a property and an action
    root = tmp_path / "CableRef"
    shutil.copytree(default_project().parent, root)
    cnc = root / "POUs" / "FB_CableRefCnc.TcPOU"
    text = cnc.read_text(encoding="utf-8")
    members = _PROPERTY.format(
        name="bIsHomed", type="BOOL", get="bIsHomed := bHomed;", set="bHomed := bIsHomed;"
    ) + _ACTION.format(name="A_Home", body="bHomed := TRUE;")
    cnc.write_text(text.replace("  </POU>", members + "  </POU>"), encoding="utf-8")
    src = load_sources(root / default_project().name)
    pou = src.pous["FB_CableRefCnc"]
    assert set(pou.properties["bIsHomed"]) == {"get", "set"} and "A_Home" in pou.actions
    fb = build(src, "FB_CableRefCnc", {})
    fb.cycle()


class _IgnoresOutputs:
    """A CNC stub whose methods return only their result (no ``=>`` outputs)."""

    def GetPose(self) -> bool:  # noqa: N802 - the ST name
        return True

    def StartMove(self, aStart: list[float], aTarget: list[float], fDuration: float) -> int:  # noqa: N802, N803
        return 0

    def Step(self) -> bool:  # noqa: N802
        return False

    def Stop(self) -> None:  # noqa: N802
        return None


class _Unannotated(_IgnoresOutputs):
    def GetPose(self):  # type: ignore[no-untyped-def]  # noqa: N802, ANN201
        return True


def test_the_binding_check_covers_outputs_and_results() -> None:
    src = load_sources(default_project())
    with pytest.raises(
        StTranslationError,
        match=re.escape(
            "ipCnc: _IgnoresOutputs.GetPose (I_CableRefCnc.GetPose) returns <class 'bool'>: "
            "it must return its result and the outputs aPose, aSetpoints, "
            "-> tuple[bool, list[float], list[float]]"
        ),
    ):
        build(src, "FB_CableRefBridge", {"ipCnc": _IgnoresOutputs()})
    with pytest.raises(StTranslationError, match="GetPose .* has no return annotation"):
        build(src, "FB_CableRefBridge", {"ipCnc": _Unannotated()})


@pytest.mark.slow
@pytest.mark.parametrize(
    ("decl", "body", "what"),
    [
        (
            "VAR\n    fbPulse : TP;\nEND_VAR\n",
            "fbPulse(IN := TRUE, PT := T#1MS);",
            "unknown type TP",
        ),
        (
            "VAR\n    fbOn : TON;\n    b : BOOL;\nEND_VAR\n",
            "b := fbOn(IN := TRUE);",
            "in an expression",
        ),
        (
            "VAR\n    n : UDINT;\nEND_VAR\n",
            "n := GVL_CableRefParams.NO_SUCH;",
            "GVL_CableRefParams has no constant NO_SUCH",
        ),
    ],
)
def test_what_it_cannot_run_is_a_startup_error_naming_it(
    tmp_path: Path, decl: str, body: str, what: str
) -> None:
    root = tmp_path / "CableRef"
    shutil.copytree(default_project().parent, root)
    xml = _POU.format(name="FB_U", decl="FUNCTION_BLOCK FB_U\n" + decl, body=body, members="")
    _add_objects(root, {"FB_U.TcPOU": xml})
    with pytest.raises(StTranslationError, match=rf"FB_U.TcPOU line \d+: .*{re.escape(what)}"):
        build(load_sources(root / default_project().name), "FB_U", {})
