"""Every way a referencing run ends halts the controller and writes the log's end record (with how
the halt went) and the report: the exceptions from inside the loop (a lost PLC link, Ctrl-C, a
bug) in process, then Ctrl-C, SIGTERM, a second Ctrl-C, a killed PLC and an unreachable one
through the real command line, on the simulated cell and over ADS; the PLC's state from the
command line (`cableref plc status / reset`)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from _procedure_common import drifted, fast_cfg
from cableref.app.workflow import referencing_run
from cableref.base.errors import CameraError, PlcError
from cableref.plc.simplc import port_is_free
from cableref.procedure.log import Event
from cableref.procedure.records import EndRecord, Record, read_records
from cableref.robot.trajectory import Trajectory
from test_network import short_cell


class FailingMoves:
    """The simulated controller, whose ``move_along`` raises ``exc`` on the ``after``-th move;
    it counts the halts it gets."""

    def __init__(self, inner: object, exc: BaseException, after: int = 1) -> None:
        self._inner = inner
        self._exc = exc
        self._after = after
        self.moves = 0
        self.halts = 0

    def __getattr__(self, name: str) -> object:
        return getattr(self._inner, name)

    def move_along(self, trajectory: Trajectory) -> None:
        self.moves += 1
        if self.moves >= self._after:
            raise self._exc
        self._inner.move_along(trajectory)  # type: ignore[attr-defined]

    def halt(self) -> str:
        self.halts += 1
        return self._inner.halt()  # type: ignore[attr-defined, no-any-return]


@pytest.mark.parametrize(
    ("exc", "status"),
    [
        (PlcError("writing a command: the PLC went away"), "link_lost"),
        (CameraError("camera http://cam/stream.mjpg: the camera closed the stream"), "link_lost"),
        (KeyboardInterrupt(), "interrupted"),
        (RuntimeError("a bug"), "error"),
    ],
)
def test_an_exception_in_the_loop_halts_and_writes_the_end_record(
    tmp_path: Path, exc: BaseException, status: str
) -> None:
    rt, target = drifted(fast_cfg(tmp=tmp_path))
    failing = FailingMoves(rt.controller, exc, after=2)
    rt.controller = failing  # type: ignore[assignment]
    with pytest.raises(type(exc)), referencing_run(tmp_path / "run", rt.clock) as run:
        run.reference(rt, target)
    assert failing.moves == 2 and failing.halts == 1
    end = records(tmp_path / "run", Event.END)
    assert len(end) == 1 and end[0].status.label == status
    assert end[0].iterations == 1  # the first move ran, the second failed
    assert type(exc).__name__ in end[0].message
    assert end[0].halt == "not_needed"  # the failing move never started
    # and the report of the failed run was still written
    assert (tmp_path / "run" / "report.html").exists()


# --- the stop path through the real command line, in a subprocess ------------------------------
#
# Each run is a child process of the real CLI (`python -c "from cableref.cli import main; main()"`)
# started with SIGINT restored (a child of a non-interactive parent has it ignored, and Python
# then installs no handler). Signals are sent once the run has started moving, seen in its log.
# The ADS runs use the simulated cell behind `sim serve --cell` (port 48898: run serially).

CLI = "from cableref.cli import main; main()"


def _restore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def cli(args: list[str], cwd: Path, **kw: Any) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-c", CLI, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=cwd,
        preexec_fn=_restore_sigint,
        **kw,
    )


def cli_run(
    args: list[str], cwd: Path, timeout_s: float = 120.0
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", CLI, *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout_s,
        check=False,
    )


def wait_for(predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"not within {timeout_s} s: {what}")
        time.sleep(0.01)


def records(run_dir: Path, event: str) -> list[Any]:
    """The run's typed records of ``event`` (a torn last line of a live log is skipped)."""
    log = run_dir / "log.jsonl"
    if not log.exists():
        return []
    return [r for r in read_records(log) if isinstance(r, Record) and r.event == event]


def moving(run_dir: Path) -> bool:
    """The run has sent a move (its first ``command`` record is in the log)."""
    return bool(records(run_dir, Event.COMMAND))


def finish(proc: subprocess.Popen[str], timeout_s: float = 60.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate(timeout=10.0)
        raise AssertionError(f"the CLI did not exit within {timeout_s} s; stderr: {err}") from None
    return proc.returncode, out, err


def expected_halts(run_dir: Path) -> tuple[str, ...]:
    """What the end record may say about the halt. A move that the end record was written
    during (after its ``command`` record, before that time plus its duration) was running at the
    halt: the halt stopped it. After a ``moved`` record the platform was at rest. Otherwise (the
    settle after the move, or the moment before it began), either."""
    commands = records(run_dir, Event.COMMAND)
    end = records(run_dir, Event.END)[0]
    if not commands or len(records(run_dir, Event.MOVED)) >= len(commands):
        return ("not_needed",)
    last = commands[-1]
    # the record is written just before the move is handed over: a stop within a few
    # milliseconds of it may come before the move began
    if last.t + 0.1 < end.t < last.t + last.duration_s:
        return ("acknowledged",)
    return ("acknowledged", "not_needed")


def check_stopped_run(
    run_dir: Path, status: str, halts: tuple[str, ...] | None = None
) -> EndRecord:
    end = records(run_dir, Event.END)
    assert len(end) == 1, f"end records: {end}"
    assert end[0].status.label == status, end[0]
    assert end[0].halt in (halts or expected_halts(run_dir)), end[0]
    assert (run_dir / "report.html").exists() and (run_dir / "summary.json").exists()
    return end[0]


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.cli
@pytest.mark.slow
def test_cli_signal_on_the_simulated_cell_halts_and_writes_the_record(
    tmp_path: Path, signum: int, code: int
) -> None:
    cell = short_cell(tmp_path, "homing")
    run_dir = tmp_path / "run"
    proc = cli(
        ["demo", "homing", "--real-time", "--cell", str(cell), "--out", str(run_dir)], tmp_path
    )
    try:
        wait_for(lambda: moving(run_dir) or proc.poll() is not None, 120.0, "a move")
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.15)  # into the move (0.33 s) its command record announced
        proc.send_signal(signum)
    finally:
        rc, _out, err = finish(proc)
    assert rc == code, err
    check_stopped_run(run_dir, "interrupted")
    assert "Traceback" not in err and "Aborted" not in err


# --- over ADS: `sim serve --cell` in one process, the CLI in another -----------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def ads_cell(
    tmp_path: Path, camera_port: int, mode: str = "pose", base: Path | None = None
) -> Path:
    """The short homing cell (``base``, with its data directory, else a new one) as seen by a
    client of `sim serve --cell`: controller ads."""
    text = (base or short_cell(tmp_path, "homing")).read_text(encoding="utf-8")
    text = text.replace('controller = "sim"', 'controller = "ads"')
    text = text.replace('source = "sim"', f'source = "http://127.0.0.1:{camera_port}/stream.mjpg"')
    text += (
        '\n[ads]\nams_net_id = "127.0.0.1.1.1"\nams_port = 851\nip_address = "127.0.0.1"\n'
        f'mode = "{mode}"\n'
    )
    p = tmp_path / f"ads-{mode}.toml"
    p.write_text(text, encoding="utf-8")
    return p


def wait_port_free(timeout_s: float = 60.0) -> None:
    """Port 48898 is fixed (AdsLib): wait for another test's server to go."""

    wait_for(lambda: port_is_free("127.0.0.1", 48898), timeout_s, "ADS port 48898 free")


class Served:
    """`sim serve --cell CELL --perturbed` in a subprocess, until stopped."""

    def __init__(self, tmp_path: Path, cell: Path, camera_port: int) -> None:
        wait_port_free()
        self.proc = cli(
            [
                "sim",
                "serve",
                "--cell",
                str(cell),
                "--perturbed",
                "--camera-port",
                str(camera_port),
                "--seconds",
                "300",
                "--json",
            ],
            tmp_path,
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline()  # printed once ADS and the camera serve
        assert line, self.proc.communicate(timeout=10)[1]
        self.info = json.loads(line)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.communicate(timeout=20.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate(timeout=10.0)


def plc_status(cell: Path, cwd: Path) -> dict[str, Any]:
    res = cli_run(["plc", "status", "--cell", str(cell), "--json"], cwd)
    assert res.returncode == 0, res.stderr
    return dict(json.loads(res.stdout))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short homing cell with its home target recorded on the simulated cell (the same
    scene `sim serve --cell` shows before the perturbation), once for the module: the runs
    only read the target (``ads_cell(..., base=recorded)`` shares its data directory)."""
    tmp = tmp_path_factory.mktemp("recorded")
    cell = short_cell(tmp, "homing")
    res = cli_run(["target", "record", "home", "--cell", str(cell)], tmp)
    assert res.returncode == 0, res.stderr
    return cell


@pytest.mark.parametrize(
    ("mode", "signals", "code"),
    [
        ("pose", (signal.SIGINT,), 130),
        ("cables", (signal.SIGTERM,), 143),
        ("pose", (signal.SIGINT, signal.SIGINT), 130),  # the second one while it halts
    ],
)
@pytest.mark.ads
@pytest.mark.cli
@pytest.mark.slow
def test_cli_signal_over_ads_sends_halt_and_writes_the_record(
    tmp_path: Path, recorded: Path, mode: str, signals: tuple[int, ...], code: int
) -> None:
    port = free_port()
    cell = ads_cell(tmp_path, port, mode, base=recorded)
    served = Served(tmp_path, recorded, port)
    try:
        before = plc_status(cell, tmp_path)
        run_dir = tmp_path / "run"
        proc = cli(["home", "--cell", str(cell), "--out", str(run_dir)], tmp_path)
        try:
            wait_for(lambda: moving(run_dir) or proc.poll() is not None, 120.0, "a move")
            assert proc.poll() is None, proc.communicate()
            # the command record is written before the move is sent: give the sending a moment
            # (not needed for correctness, only so that the halt usually has a move to stop)
            time.sleep(0.15)
            for s in signals:
                proc.send_signal(s)
                time.sleep(0.02)
        finally:
            rc, _out, err = finish(proc)
        assert rc == code, err
        # which of the two it must be is decided below from the PLC's own count
        end = check_stopped_run(run_dir, "interrupted", ("acknowledged", "not_needed"))
        assert "Traceback" not in err and "Socket()" not in err
        # the PLC holds: IDLE after a HALT, DONE after a finished move, never stopped by its
        # heartbeat watchdog (ERROR, HEARTBEAT_LOST), also once the watchdog's time has passed
        time.sleep(0.6)
        after = plc_status(cell, tmp_path)
        assert after["state"] in ("IDLE", "DONE") and after["error_id"] == 0, after
        assert after["owner"] is None, after  # the run released its claim on the way out
        if end.halt == "acknowledged":
            assert after["state"] == "IDLE"
        if not after["pose_valid"]:  # a cables move stopped part-way: one command recovers it
            said = cli_run(["plc", "status", "--cell", str(cell)], tmp_path)
            assert f"re-reference the pose with: cableref plc reset --cell {cell}" in said.stderr
            reset = cli_run(["plc", "reset", "--cell", str(cell), "--json"], tmp_path)
            assert reset.returncode == 0, reset.stderr
            assert json.loads(reset.stdout)["pose_valid"]
            assert plc_status(cell, tmp_path)["pose_valid"]
        if mode == "pose":  # the PLC latched one command per move sent, the HALT, the CLAIM
            commands = records(run_dir, Event.COMMAND)  # at connect and the RELEASE at close
            halted = 1 if end.halt == "acknowledged" else 0
            sent = after["seq_ack"] - before["seq_ack"] - halted - 2
            assert sent in (len(commands), len(commands) - 1)  # the last one may not have gone
            last = commands[-1]
            if sent == len(commands) and end.t < last.t + last.duration_s:
                assert end.halt == "acknowledged"  # it was running when the run stopped
        print(f"{mode}: halt {end.halt}, PLC {after['state']}")
    finally:
        served.stop()


@pytest.mark.ads
@pytest.mark.cli
@pytest.mark.slow
def test_cli_plc_killed_mid_move_is_link_lost_in_one_line(tmp_path: Path, recorded: Path) -> None:
    port = free_port()
    cell = ads_cell(tmp_path, port, "pose", base=recorded)
    served = Served(tmp_path, recorded, port)
    try:
        run_dir = tmp_path / "run"
        proc = cli(["home", "--cell", str(cell), "--out", str(run_dir), "--quiet"], tmp_path)
        seen: list[tuple[float, str]] = []  # stderr lines as they come, with their time

        def pump() -> None:
            assert proc.stderr is not None
            for ln in proc.stderr:
                seen.append((time.monotonic(), ln))

        reader = threading.Thread(target=pump, daemon=True)
        reader.start()
        try:
            wait_for(lambda: moving(run_dir) or proc.poll() is not None, 120.0, "a move")
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.15)  # the move is sent after its command record (see above)
            served.proc.send_signal(signal.SIGKILL)
            t_kill = time.monotonic()
            rc = proc.wait(timeout=60.0)
            reader.join(timeout=10.0)
            # measured, not asserted (the reconnect window is 3 s): see the report of issue 18
            t_exit = time.monotonic() - t_kill
            t_end = records(run_dir, Event.END)[0].t - t_kill  # the same monotonic clock
            print(f"SIGKILL of the PLC: end record after {t_end:.2f} s, exit after {t_exit:.2f} s")
        finally:
            if proc.poll() is None:
                proc.kill()
        err = "".join(ln for _, ln in seen)
        assert rc == 2, err
        # the error line is said with the end record, not again once the report is written
        # (a second or so later): it is the last line, and comes at the end record's time
        t_line = [ts for ts, ln in seen if ln.startswith("error: ")]
        assert len(t_line) == 1 and seen[-1][1].startswith("error: "), err
        print(f"the error line {t_line[0] - t_kill - t_end:+.2f} s after the end record")
        assert t_line[0] - t_kill - t_end < 0.5, err
        # The camera died with the process too and says so once per kind of error (its own
        # warnings); of the PLC, one line: no AdsLib output, no traceback.
        lines = [ln for ln in err.strip().splitlines() if not ln.startswith("camera http://")]
        assert len(lines) == 1 and lines[0].startswith("error: "), err
        assert "link to the PLC at 127.0.0.1" in lines[0] and "lost" in lines[0]
        # timed_out: the HALT could not go (not_needed: the PLC died before the move went out)
        end = check_stopped_run(run_dir, "link_lost", ("timed_out", "not_needed"))
        print(f"halt: {end.halt}")
    finally:
        served.stop()


@pytest.mark.parametrize("command", [["plc", "status"], ["target", "record", "home"]])
@pytest.mark.ads
@pytest.mark.cli
@pytest.mark.slow
def test_cli_unreachable_plc_is_one_line(tmp_path: Path, command: list[str]) -> None:
    wait_port_free()
    cell = ads_cell(tmp_path, free_port())
    res = cli_run([*command, "--cell", str(cell)], tmp_path)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("error: connecting to the PLC at 127.0.0.1"), lines


def _signal_in_a_move(
    proc: subprocess.Popen[str], observer: Any, signum: int, margin: int = 150
) -> bool:
    """Send ``signum`` once the PLC (seen through ``observer``, an ``AdsController`` that only
    reads) runs a move with at least ``margin`` set-points to go; True when it was sent so
    (else it is sent when the process has exited or after the wait, and False)."""
    from cableref.plc import State

    def in_move() -> bool:
        st = observer.status()
        return bool(st.state == State.BUSY and st.total_count - st.ring_read >= margin)

    moving = False

    def seen() -> bool:
        nonlocal moving
        moving = in_move()
        return moving or proc.poll() is not None

    try:
        wait_for(seen, 120.0, "a move on the PLC")
    finally:
        if proc.poll() is None:
            proc.send_signal(signum)
    return moving


@pytest.mark.ads
@pytest.mark.cli
@pytest.mark.slow
def test_cli_signal_during_the_rog_probe_moves_halts_and_writes_the_record(
    tmp_path: Path, recorded: Path
) -> None:
    """`home --estimate-rog` over ADS, Ctrl-C during a probe move (before the loop): the PLC's
    HALT, the end record (phase rog_estimate) and the report, exit 130."""
    from cableref.app.cell import load_cell
    from cableref.plc import AdsController

    port = free_port()
    cell = ads_cell(tmp_path, port, "pose", base=recorded)
    served = Served(tmp_path, recorded, port)
    try:
        run_dir = tmp_path / "run"
        robot = load_cell(cell).robot
        with AdsController.connect(robot, claim=False) as observer:
            proc = cli(
                ["home", "--cell", str(cell), "--estimate-rog", "--out", str(run_dir)], tmp_path
            )
            try:
                assert _signal_in_a_move(proc, observer, signal.SIGINT), proc.communicate()
            finally:
                rc, _out, err = finish(proc)
            assert rc == 130, err
            assert "Traceback" not in err
            end = check_stopped_run(run_dir, "interrupted", ("acknowledged",))
            assert end.phase == "rog_estimate" and end.iterations == 0, end
            assert not records(run_dir, Event.COMMAND)  # the loop never started
            st = observer.status()
            # halted in the probe move (IDLE, not DONE), not by the heartbeat watchdog; released
            assert st.state == 0 and st.error_id == 0 and st.owner_id == 0
            assert st.ring_read < st.total_count
    finally:
        served.stop()


@pytest.mark.ads
@pytest.mark.cli
@pytest.mark.slow
def test_cli_signal_during_the_demo_perturbation_halts_and_writes_the_record(
    tmp_path: Path,
) -> None:
    """`demo facade --network`: SIGTERM while the perturbation moves the platform (before the
    loop): the HALT, the end record (phase perturbation) and the report, exit 143."""
    from cableref.app.cell import load_cell
    from cableref.plc import AdsController

    wait_port_free()
    cell = short_cell(tmp_path, "facade")
    run_dir = tmp_path / "run"
    proc = cli(
        ["demo", "facade", "--network", "--cell", str(cell), "--out", str(run_dir)], tmp_path
    )
    try:
        # the demo's own simulated PLC serves once the network record is written
        wait_for(
            lambda: bool(records(run_dir, Event.NETWORK)) or proc.poll() is not None,
            120.0,
            "the demo's network",
        )
        assert proc.poll() is None, proc.communicate()
        with AdsController.connect(load_cell(cell).robot, claim=False) as observer:
            assert _signal_in_a_move(proc, observer, signal.SIGTERM, margin=100)
    finally:
        rc, _out, err = finish(proc)
    assert rc == 143, err
    assert "Traceback" not in err
    assert records(run_dir, Event.TARGET) and not records(run_dir, Event.PERTURBED)
    end = check_stopped_run(run_dir, "interrupted", ("acknowledged",))
    assert end.phase == "perturbation" and end.iterations == 0, end


@pytest.mark.ads
@pytest.mark.cli
@pytest.mark.slow
def test_cli_plc_in_error_is_refused_before_measuring_then_reset(tmp_path: Path) -> None:
    from cableref.app.cell import load_cell
    from cableref.plc import AdsController, PlcErrorId, SimulatedPlc
    from cableref.plc.interface import CableRefCommand, Command

    cell = ads_cell(tmp_path, free_port())
    cfg = load_cell(cell)
    wait_port_free()
    with SimulatedPlc(cfg.robot) as plc:
        with AdsController.connect(cfg.robot, **plc.address) as ctrl:

            def gap(c: CableRefCommand) -> None:  # a chunk without a move: CHUNK_GAP
                c.command = Command.MOVE_CABLES
                c.total_count = 100
                c.chunk_start = 60
                c.chunk_count = 10

            with pytest.raises(PlcError, match="CHUNK_GAP"):
                ctrl._send(gap, "a bad chunk")
        st = plc_status(cell, tmp_path)
        assert st["state"] == "ERROR" and st["error_id"] == PlcErrorId.CHUNK_GAP
        said = cli_run(["plc", "status", "--cell", str(cell)], tmp_path)
        assert f"cableref plc reset --cell {cell}" in said.stderr
        # a run refuses before measuring, naming the command
        run_dir = tmp_path / "run"
        res = cli_run(["target", "record", "home", "--cell", str(cell)], tmp_path)
        assert res.returncode == 2
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and "is in ERROR (CHUNK_GAP" in lines[0], res.stderr
        assert f"`cableref plc reset --cell {cell}`" in lines[0]
        assert "recording" not in res.stderr and not run_dir.exists()
        reset = cli_run(["plc", "reset", "--cell", str(cell), "--json"], tmp_path)
        assert reset.returncode == 0, reset.stderr
        out = json.loads(reset.stdout)
        assert out["before"]["state"] == "ERROR" and out["state"] == "IDLE"
        assert plc.status().state == 0
        assert [c.command for c in plc.latched[-3:]] == [
            Command.CLAIM,
            Command.RESET,
            Command.RELEASE,
        ]


# --- the pieces, in process ---------------------------------------------------------------------


class SignalledHalt(FailingMoves):
    """The first move raises ``Interrupted`` (a Ctrl-C); the halt gets a second Ctrl-C."""

    def halt(self) -> str:
        os.kill(os.getpid(), signal.SIGINT)  # delivered at once: the handler runs before return
        time.sleep(0.01)
        return super().halt()


def test_a_second_ctrl_c_during_the_halt_does_not_skip_it(tmp_path: Path) -> None:
    from cableref.base import signals

    saved = {s: signal.getsignal(s) for s in signals.STOP_SIGNALS}
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        signals.stop_signals()
        rt, target = drifted(fast_cfg(tmp=tmp_path))
        n_deferred = len(signals.deferred)
        failing = SignalledHalt(rt.controller, signals.Interrupted(signal.SIGINT), after=1)
        rt.controller = failing  # type: ignore[assignment]
        with (
            pytest.raises(signals.Interrupted) as info,
            referencing_run(tmp_path / "run", rt.clock) as run,
        ):
            run.reference(rt, target)
        assert info.value.exit_code == 130
        assert failing.halts == 1
        assert signals.deferred[n_deferred:] == [signal.SIGINT]  # noted, not raised
        end = records(tmp_path / "run", Event.END)
        assert len(end) == 1 and end[0].status.label == "interrupted"
        assert (tmp_path / "run" / "report.html").exists()
        # the shield is down again: the CLI's handler is back
        assert signal.getsignal(signal.SIGINT) is signals._raise_interrupted
    finally:
        for s, h in saved.items():
            signal.signal(s, h)


def test_adslib_lines_on_fd_2_are_captured_and_the_rest_forwarded(
    capfd: pytest.CaptureFixture[str],
) -> None:
    from cableref.plc.adslib_output import CAPTURE

    n = CAPTURE.adslib_lines
    CAPTURE.acquire()
    try:
        # what AdsLib writes from C, and what the program writes itself, both on fd 2
        os.write(2, b"2026-01-01T00:00:00+0000 Warning: Socket(): connect failed\n")
        os.write(2, b"iter  1  a progress line\n")
        sys.stderr.write("a warning of the program\n")
        sys.stderr.flush()
        wait_for(lambda: CAPTURE.adslib_lines > n, 5.0, "the AdsLib line read")
    finally:
        CAPTURE.release()
    assert not CAPTURE.active
    err = capfd.readouterr().err
    assert "Socket()" not in err
    assert "iter  1  a progress line\n" in err and "a warning of the program\n" in err
    os.write(2, b"after the capture\n")  # fd 2 is the original again
    assert "after the capture" in capfd.readouterr().err


@pytest.mark.ads
def test_ads_halt_says_how_it_went(tmp_path: Path) -> None:
    import numpy as np

    import cableref as cr
    from cableref.app.cell import load_cell
    from cableref.plc import AdsController, SimulatedPlc
    from cableref.plc.interface import Command

    robot = load_cell(short_cell(tmp_path, "homing")).robot
    wait_port_free()
    plc = SimulatedPlc(robot).start()
    try:
        ctrl = AdsController.connect(robot, **plc.address, mode="pose", reconnect_window_s=1.0)
        with ctrl:
            assert ctrl.halt() == "not_needed"  # at rest: nothing sent
            assert [c.command for c in plc.latched] == [Command.CLAIM]  # at connect
            start = ctrl.commanded_pose()
            far = start + np.array([0.05, 0, 0, 0, 0, 0])
            ctrl.move_along(cr.Trajectory(robot, start, far, duration=2.0))
            assert ctrl.halt() == "acknowledged"
            assert plc.latched[-1].command == Command.HALT and ctrl.is_idle()
            here = ctrl.commanded_pose()
            ctrl.move_along(cr.Trajectory(robot, here, start, duration=2.0))
            plc.stop()  # the PLC is gone mid-move
            t0 = time.monotonic()
            with pytest.raises(PlcError, match="lost and not back within 1 s"):
                ctrl.wait_idle(10.0)
            t_lost = time.monotonic() - t0
            # the halt does not wait another window, and the link stays dead: every request
            # fails at once with the same error (measured below, not asserted)
            t0 = time.monotonic()
            assert ctrl.halt() == "timed_out"
            with pytest.raises(PlcError, match="reading the PLC status: link to the PLC"):
                ctrl.status()
            print(
                f"link loss reported after {t_lost:.2f} s; halt and status after it took "
                f"{time.monotonic() - t0:.3f} s"
            )
    finally:
        plc.stop()
