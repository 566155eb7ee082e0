"""``cableref plc status`` and ``cableref plc reset``: the PLC of an ADS cell, from the shell.

A PLC that stopped on an error (its heartbeat watchdog, a rejected command) stays in ERROR and
refuses every move until it gets a RESET; a PLC whose streamed (``cables``) move was stopped
part-way does not know its pose (it has no forward kinematics) and refuses MOVE_POSE. A run that
finds either refuses before measuring and names ``cableref plc reset --cell FILE``, which
recovers both: RESET, then the pose re-referenced from the held cable set-points (the PC's
forward kinematics, sent with SET_POSE).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from cableref.cli._common import CellOpt, JsonOpt, console, print_json

plc_app = typer.Typer(
    help="The PLC of an ADS cell: its state, and recovery after an error or a stop.",
    no_args_is_help=True,
)


def _status_dict(controller: Any) -> dict[str, Any]:
    from cableref.app.runtime import plc_error_text
    from cableref.plc import Command, State
    from cableref.plc.interface import client_name

    st = controller.status()
    owner = (client_name(st.owner_name) or "unnamed") if st.owner_id else None
    return {
        "address": controller.address,
        "state": State(st.state).name,
        "error": plc_error_text(st.error_id) if st.error_id else None,
        "error_id": int(st.error_id),
        "error_seq": int(st.error_seq),
        "seq_ack": int(st.seq_ack),
        "move_seq": int(st.move_seq),
        "active_command": Command(st.active_command).name
        if st.active_command in iter(Command)
        else int(st.active_command),
        "boot_id": int(st.boot_id),
        "heartbeat": int(st.heartbeat),
        "n_cables": int(st.n_cables),
        "pose_valid": bool(st.pose_valid),
        "pose": [float(v) for v in st.pose],
        "ring_read": int(st.ring_read),
        "total_count": int(st.total_count),
        "owner": owner,
        "owner_id": int(st.owner_id),
        "owner_age_ms": int(st.owner_age),
    }


def _say(d: dict[str, Any], cell: Path) -> None:
    line = f"PLC at {d['address']}: {d['state']}"
    if d["error"]:
        line += f", error {d['error']} at command seq {d['error_seq']}"
    line += f"; last command seq {d['seq_ack']}, boot id {d['boot_id']}"
    if d["owner"] is not None:
        line += f"; claimed by {d['owner']!r} (client id {d['owner_id']:#010x})"
    else:
        line += "; not claimed"
    line += "; pose known" if d["pose_valid"] else "; pose UNKNOWN (a streamed move stopped)"
    console.print(line, markup=False, highlight=False, soft_wrap=True)
    if d["state"] == "ERROR" or not d["pose_valid"]:
        what = "clear it" if d["state"] == "ERROR" else "re-reference the pose"
        console.print(
            f"{what} with: cableref plc reset --cell {cell}",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )


@plc_app.command("status")
def status_cmd(cell: CellOpt, json_out: JsonOpt = False) -> None:
    """Show the PLC's state (IDLE, BUSY, DONE, ERROR), its error, its last command and the client
    that holds it. Only reads: it works while another client drives the PLC."""
    from cableref.app.cell import load_cell
    from cableref.app.runtime import connect_plc

    cfg = load_cell(cell)
    with connect_plc(cfg, claim=False) as controller:
        d = _status_dict(controller)
    if json_out:
        print_json(d)
    else:
        _say(d, cell)


@plc_app.command("reset")
def reset_cmd(cell: CellOpt, json_out: JsonOpt = False) -> None:
    """Recover the PLC from any state a stop leaves: RESET acknowledges its error (ERROR ->
    IDLE), and a PLC that does not know its pose (a streamed move stopped part-way) gets it back
    from the cable set-points it holds (forward kinematics, SET_POSE; nothing moves). Harmless
    when there is nothing to recover. A move that still runs is left alone (exit 2)."""
    from cableref.app.cell import load_cell
    from cableref.app.runtime import connect_plc
    from cableref.base.errors import PlcError

    cfg = load_cell(cell)
    with connect_plc(cfg) as controller:
        before = _status_dict(controller)
        if before["state"] == "BUSY":
            raise PlcError(
                f"the PLC at {controller.address} is running a move: wait for it to end, or "
                "halt it, then reset"
            )
        controller.reset()
        pose = None if before["pose_valid"] else controller.rereference()
        after = _status_dict(controller)
    if json_out:
        keep = ("state", "error", "error_seq", "pose_valid")
        print_json(
            {
                **after,
                "before": {k: before[k] for k in keep},
                "rereferenced": pose is not None,
            }
        )
        return
    was = before["state"] + (f" ({before['error']})" if before["error"] else "")
    line = f"PLC at {after['address']} reset: {was} -> {after['state']}"
    if pose is not None:
        shown = ", ".join(f"{v:.6g}" for v in pose)
        line += f"; pose re-referenced from the cable set-points: [{shown}]"
    console.print(line, markup=False, highlight=False, soft_wrap=True)


@plc_app.command("new-project")
def new_project_cmd(
    directory: Annotated[Path, typer.Argument(help="The project's directory (new, or empty).")],
    name: Annotated[
        str, typer.Option("--name", help="The project's name (a TwinCAT identifier).")
    ] = "CableRef",
    json_out: JsonOpt = False,
) -> None:
    """Write the TwinCAT project for one robot into DIRECTORY: the shipped CableRef project with
    every GUID fresh, named NAME (NAME.plcproj, its namespace NAME, its task NAMETask), so that
    two robots' projects sit in one TwinCAT solution. Add it in XAE with "Add Existing Item" on
    the PLC node (it accepts the .plcproj)."""
    from cableref.plc.newproject import new_project, task_name

    plcproj = new_project(name, directory)
    if json_out:
        print_json({"plcproj": str(plcproj), "name": name, "task": task_name(name)})
        return
    console.print(
        f"wrote the TwinCAT project {name} (task {task_name(name)}): {plcproj}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
