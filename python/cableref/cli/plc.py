"""``cableref plc status`` and ``cableref plc reset``: the PLC of an ADS cell, from the shell.

A PLC that stopped on an error (its heartbeat watchdog, a rejected command) stays in ERROR and
refuses every move until it gets a RESET; a run that finds it so refuses before measuring and
names ``cableref plc reset --cell FILE``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from cableref.cli._common import CellOpt, JsonOpt, console, print_json

plc_app = typer.Typer(
    help="The PLC of an ADS cell: its state, and RESET after an error.", no_args_is_help=True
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
    console.print(line, markup=False, highlight=False, soft_wrap=True)
    if d["state"] == "ERROR":
        console.print(
            f"clear it with: cableref plc reset --cell {cell}",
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
    """Send RESET: acknowledge the PLC's error (ERROR -> IDLE). Harmless when there is none."""
    from cableref.app.cell import load_cell
    from cableref.app.runtime import connect_plc

    cfg = load_cell(cell)
    with connect_plc(cfg) as controller:
        before = _status_dict(controller)
        controller.reset()
        after = _status_dict(controller)
    if json_out:
        print_json({**after, "before": {k: before[k] for k in ("state", "error", "error_seq")}})
        return
    was = before["state"] + (f" ({before['error']})" if before["error"] else "")
    console.print(
        f"PLC at {after['address']} reset: {was} -> {after['state']}",
        markup=False,
        highlight=False,
        soft_wrap=True,
    )
