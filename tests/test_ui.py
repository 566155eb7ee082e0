"""The live view without a browser: the target's ghost, the stop request, the token."""

from __future__ import annotations

import contextlib
import json
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from _procedure_common import FACADE, HOMING, ROOT, drifted, fast_cfg, record
from _records import events, records
from cableref.app.runtime import open_cell
from cableref.app.workflow import referencing_run
from cableref.base.errors import ProcedureError
from cableref.procedure.controller import MoveAfterStop, guarded, move_to
from cableref.procedure.log import Event
from cableref.procedure.records import CommandRecord, EndRecord, MeasureRecord
from cableref.procedure.run import RunStatus
from cableref.procedure.stop import StopRequest
from cableref.ui import LiveServer, LiveView, ghost_points


@pytest.mark.parametrize("cell", [HOMING, FACADE], ids=["camera_fixed", "camera_on_platform"])
def test_the_ghost_lies_on_the_detected_corners_at_the_target(cell: Path) -> None:
    cfg = fast_cfg(cell)
    rt = open_cell(cfg, fast=True)  # the true platform at the target pose of [sim]
    target = record(rt)
    m = rt.sensor.measure(rt.source.latest().gray)
    assert m is not None
    np.testing.assert_array_equal(m.object_points, rt.sensor.pattern.object_points)
    ghost = ghost_points(rt.sensor.camera, rt.sensor.pattern, target, cfg.mounting)
    assert ghost.shape == m.image_points.shape
    # one frame against a window's average: the camera's noise, well below a pixel
    assert np.max(np.linalg.norm(ghost - m.image_points, axis=1)) < 0.2

    # off the target, the ghost is off the corners: where the platform must go
    rt2, target2 = drifted(cfg)
    m2 = rt2.sensor.measure(rt2.source.latest().gray)
    assert m2 is not None
    ghost2 = ghost_points(rt2.sensor.camera, rt2.sensor.pattern, target2, cfg.mounting)
    assert np.median(np.linalg.norm(ghost2 - m2.image_points, axis=1)) > 2.0


@pytest.mark.slow
def test_a_stop_request_ends_the_run_halted_with_its_end_record(tmp_path: Path) -> None:
    rt, target = drifted(fast_cfg(tmp=tmp_path))
    stop = StopRequest()
    halts: list[int] = []
    inner_halt = rt.controller.halt

    def counting_halt() -> None:
        halts.append(1)
        inner_halt()

    rt.controller.halt = counting_halt  # type: ignore[method-assign]

    def progress(d: MeasureRecord | EndRecord) -> None:
        if isinstance(d, MeasureRecord) and d.iteration == 1:
            stop.request("pressed in a test")

    with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
        res = run.reference(rt, target, progress=progress, stop=stop)
    assert res.status == RunStatus.Halted and not res.converged
    assert res.iterations == 1 and "pressed in a test" in res.message
    assert halts  # the loop halted the controller itself too
    end = records(tmp_path / "run", EndRecord)
    assert len(end) == 1 and end[0].status.label == "halted"
    # no move after the request: the last command is the first correction
    assert len(records(tmp_path / "run", CommandRecord)) == 1


def test_the_procedure_refuses_a_move_after_a_stop_for_every_front_end(tmp_path: Path) -> None:
    # No live view: a stop requested after the loop's last check (here while the operator is
    # asked to confirm) still sends nothing, since the procedure drives the controller through
    # its HALT guard whenever it is given a stop request.
    rt, target = drifted(fast_cfg(tmp=tmp_path))
    stop = StopRequest()
    sent: list[object] = []
    inner_move = rt.controller.move_along

    def counting_move(traj: Any) -> None:
        sent.append(traj)
        inner_move(traj)

    rt.controller.move_along = counting_move  # type: ignore[method-assign]

    def confirm(step: Any, traj: Any) -> bool:
        stop.request("pressed while asked")
        return True

    with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
        res = run.reference(rt, target, stop=stop, confirm=confirm)
    assert res.status == RunStatus.Halted and "pressed while asked" in res.message
    assert sent == [] and res.iterations == 0
    end = records(tmp_path / "run", EndRecord)
    assert len(end) == 1 and end[0].status.label == "halted"
    # the guard itself: nothing moves after the request, whoever asks
    guarded_ctrl = guarded(rt.controller, stop)
    assert (
        guarded(guarded_ctrl, stop) is guarded_ctrl
        and guarded(rt.controller, None) is rt.controller
    )
    with pytest.raises(MoveAfterStop, match="no move after HALT"):
        move_to(guarded_ctrl, rt.controller.commanded_pose() + [0.001, 0, 0, 0, 0, 0])
    assert sent == []


def test_a_stop_during_a_measurement_window_ends_it_at_the_next_frame(tmp_path: Path) -> None:
    # HALT pressed 0.5 s into a 2.5 s window: the run ends there, not at the window's end
    rt, target = drifted(fast_cfg(tmp=tmp_path))
    stop = StopRequest()
    inner = rt.sensor.measure
    seen: dict[str, float] = {}

    def measuring(image: object) -> Any:
        if "first" not in seen:
            seen["first"] = rt.clock.now()
        if not stop.requested and rt.clock.now() - seen["first"] > 0.5:
            stop.request("pressed during the window")
            seen["pressed"] = rt.clock.now()
        if stop.requested:
            seen["after"] = seen.get("after", 0) + 1
        return inner(image)

    rt.sensor.measure = measuring  # type: ignore[method-assign]
    with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
        res = run.reference(rt, target, stop=stop)
    assert res.status == RunStatus.Halted and "pressed during the window" in res.message
    assert res.iterations == 0
    assert rt.clock.now() - seen["pressed"] < 0.1  # a frame or two, not the 2 s left
    assert seen["after"] == 1  # the frame measured when the request came, no other
    assert [e for e in events(tmp_path / "run") if e in (Event.MEASURE, Event.COMMAND)] == []
    assert [r.status.label for r in records(tmp_path / "run", EndRecord)] == ["halted"]


class CountingController:
    def __init__(self) -> None:
        self.halts = 0

    def halt(self) -> None:
        self.halts += 1


def test_loopback_by_default_needs_no_token() -> None:
    view = LiveView()
    with LiveServer(view, port=0, linger_s=0.0) as srv:
        srv.start()
        assert srv.token is None and srv.url.startswith("http://127.0.0.1:")
        r = httpx.get(srv.url + "api/state", timeout=10.0)
        assert r.status_code == 200 and r.json()["state"] == "waiting"
        page = httpx.get(srv.url, timeout=10.0)
        assert page.status_code == 200 and "HALT" in page.text
        js = httpx.get(srv.url + "static/live.js", timeout=10.0)
        assert js.status_code == 200 and "EventSource" in js.text


def test_a_foreign_host_header_is_refused_against_dns_rebinding() -> None:
    # A page of evil.example whose name is rebound to 127.0.0.1 sends Host: evil.example: it
    # must read nothing and press nothing, though loopback needs no token.
    view = LiveView()
    ctl = CountingController()
    view.controller = ctl  # type: ignore[assignment]
    with LiveServer(view, port=0, linger_s=0.0) as srv:
        srv.start()
        base = f"http://127.0.0.1:{srv.port}/"
        evil = {"Host": f"evil.example:{srv.port}"}
        for path in ("", "api/state", "events", "stream.mjpg", "snapshot.jpg"):
            r = httpx.get(base + path, headers=evil, timeout=10.0)
            assert r.status_code == 421 and "evil.example" in r.text, path
        r = httpx.post(base + "api/halt", headers={**evil, "X-Cableref-Halt": "1"}, timeout=10.0)
        assert r.status_code == 421 and ctl.halts == 0 and not view.stop.requested
        # the names and addresses it is reached by are served
        for host in (f"localhost:{srv.port}", f"127.0.0.1:{srv.port}", "LOCALHOST"):
            r = httpx.get(base + "api/state", headers={"Host": host}, timeout=10.0)
            assert r.status_code == 200, host


def test_the_streams_are_bounded_with_a_clear_refusal() -> None:
    from cableref.ui.server import MAX_EVENT_CLIENTS, MAX_STREAM_CLIENTS

    view = LiveView()
    with (
        LiveServer(view, port=0, linger_s=0.0) as srv,
        httpx.Client(timeout=10.0) as client,
        contextlib.ExitStack() as open_streams,
    ):
        srv.start()
        base = f"http://127.0.0.1:{srv.port}/"

        def hold(path: str) -> httpx.Response:
            return open_streams.enter_context(client.stream("GET", base + path))

        pages = [hold("events") for _ in range(MAX_EVENT_CLIENTS)]
        assert all(r.status_code == 200 for r in pages)
        extra = httpx.get(base + "events", timeout=10.0)
        assert extra.status_code == 503 and "event streams" in extra.text
        cams = [hold("stream.mjpg") for _ in range(MAX_STREAM_CLIENTS)]
        assert all(r.status_code == 200 for r in cams)
        extra = httpx.get(base + "stream.mjpg", timeout=10.0)
        assert extra.status_code == 503 and "camera streams" in extra.text
        # the page itself and the state are still served, and a page closed gives its slot back
        assert httpx.get(base + "api/state", timeout=10.0).status_code == 200
        pages[0].close()
        deadline = time.monotonic() + 10.0
        while True:
            with httpx.stream("GET", base + "events", timeout=10.0) as again:
                if again.status_code == 200:
                    break
            assert time.monotonic() < deadline, "the closed page's slot never came back"
            time.sleep(0.1)


def test_another_address_needs_the_token_and_refuses_without_it() -> None:
    view = LiveView()
    ctl = CountingController()
    view.controller = ctl  # type: ignore[assignment]
    with LiveServer(view, host="0.0.0.0", port=0, linger_s=0.0) as srv:
        srv.start()
        assert srv.token is not None and len(srv.token) >= 16
        assert f"?token={srv.token}" in srv.url
        base = f"http://127.0.0.1:{srv.port}/"
        halt_headers = {"X-Cableref-Halt": "1"}
        for path in ("", "api/state", "events", "stream.mjpg", "snapshot.jpg"):
            r = httpx.get(base + path, timeout=10.0)
            assert r.status_code == 401, path
        # the package's own files hold nothing of the run: the page loads them by plain URLs
        for path in ("static/live.js", "static/live.css", "static/favicon.svg", "favicon.ico"):
            assert httpx.get(base + path, timeout=10.0).status_code == 200, path
        wrong = httpx.get(base + "api/state?token=not-the-token", timeout=10.0)
        assert wrong.status_code == 401
        r = httpx.post(base + "api/halt", headers=halt_headers, timeout=10.0)
        assert r.status_code == 401
        r = httpx.post(base + "api/halt?token=nope", headers=halt_headers, timeout=10.0)
        assert r.status_code == 401
        assert ctl.halts == 0 and not view.stop.requested  # nothing changed
        assert httpx.get(base + "api/state", timeout=10.0).status_code == 401

        ok = httpx.get(base + f"api/state?token={srv.token}", timeout=10.0)
        assert ok.status_code == 200 and not ok.json()["halt_requested"]
        bearer = httpx.get(
            base + "api/state", headers={"Authorization": f"Bearer {srv.token}"}, timeout=10.0
        )
        assert bearer.status_code == 200
        # HALT is a POST with the token (a GET is no HALT)
        assert httpx.get(base + f"api/halt?token={srv.token}", timeout=10.0).status_code == 405
        r = httpx.post(
            base + "api/halt",
            headers={**halt_headers, "X-Cableref-Token": srv.token},
            timeout=10.0,
        )
        assert r.status_code == 200 and r.json()["halted"]
        assert ctl.halts == 1 and view.stop.requested


def _cli(*args: str, cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "cableref", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # Ctrl-C reaches the child even when this test runs from a non-interactive shell
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )


def _url(proc: subprocess.Popen[str], timeout_s: float = 120.0) -> str:
    """The live view's URL, from the command's stderr (a bounded wait)."""
    found: queue.Queue[str] = queue.Queue()

    def read() -> None:
        assert proc.stderr is not None
        for line in iter(proc.stderr.readline, ""):
            m = re.search(r"live view: (http://\S+)", line)
            if m:
                found.put(m.group(1))

    threading.Thread(target=read, daemon=True).start()
    try:
        return found.get(timeout=timeout_s)
    except queue.Empty:
        proc.kill()
        pytest.fail("no live view URL printed")


@pytest.mark.cli
@pytest.mark.slow
def test_view_and_home_with_the_live_view_through_the_cli(tmp_path: Path) -> None:
    cell = tmp_path / "cell.toml"
    text = HOMING.read_text().replace('"../robots/', f'"{ROOT}/examples/robots/')
    cell.write_text(text.replace("window_s = 2.5", "window_s = 1.0"))
    rec = subprocess.run(
        [sys.executable, "-m", "cableref", "target", "record", "home", "--cell", str(cell)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert rec.returncode == 0, rec.stderr

    # cableref view: the camera, the ghost of home and the error against it, no run
    view = _cli("view", "--cell", str(cell), "--seconds", "60", cwd=tmp_path)
    try:
        url = _url(view)
        assert url.startswith("http://127.0.0.1:")
        deadline = time.monotonic() + 60
        st: dict[str, Any] = {}
        while time.monotonic() < deadline:
            st = httpx.get(url + "api/state", timeout=10.0).json()
            if st["error"] is not None:
                break
            time.sleep(0.2)
        assert st["mode"] == "view" and st["state"] == "viewing"
        assert st["target"]["name"] == "home" and st["error"] is not None
        assert st["error"]["p"] > 1.0  # the cell is perturbed: far from home
        snap = httpx.get(url + "snapshot.jpg", timeout=30.0)
        assert snap.status_code == 200 and snap.content[:2] == b"\xff\xd8"
    finally:
        view.send_signal(signal.SIGINT)
        view.wait(timeout=60)

    # cableref home --ui: the same run as without it
    home = _cli("home", "--cell", str(cell), "--ui", "--quiet", cwd=tmp_path)
    url = _url(home)
    assert url.startswith("http://127.0.0.1:")
    assert home.wait(timeout=300) == 0


def test_the_end_record_says_how_the_views_own_halt_went(tmp_path: Path) -> None:
    # A PLC answers the view's HALT during a move "acknowledged", and the loop's halt after it
    # "not_needed" (nothing moves any more): the end record must say the first.
    rt, target = drifted(fast_cfg(tmp=tmp_path))
    answers: list[str] = []
    inner_halt = rt.controller.halt

    def plc_like_halt() -> str:
        inner_halt()
        answers.append("acknowledged" if not answers else "not_needed")
        return answers[-1]

    rt.controller.halt = plc_like_halt  # type: ignore[method-assign,assignment]
    view = LiveView()
    view.start()
    try:
        with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
            watched = view.attach(rt, target, run.log)

            def progress(d: MeasureRecord | EndRecord) -> None:
                if isinstance(d, MeasureRecord) and d.iteration == 1:
                    view.halt("pressed during a move")

            res = run.reference(watched, target, progress=progress, stop=view.stop)
    finally:
        view.close()
    assert res.status == RunStatus.Halted and answers == ["acknowledged", "not_needed"]
    assert res.halt == "acknowledged"
    assert [e.halt for e in records(tmp_path / "run", EndRecord)] == ["acknowledged"]
    # the stop request keeps a halt that stopped something over a later "not needed"
    stop = StopRequest()
    assert stop.halt is None
    stop.record_halt("not_needed")
    stop.record_halt("timed_out")
    stop.record_halt("not_needed")
    assert stop.halt == "timed_out"


@pytest.mark.slow
def test_the_view_follows_the_log_and_nothing_moves_after_its_halt(tmp_path: Path) -> None:
    rt, target = drifted(fast_cfg(tmp=tmp_path))
    view = LiveView()
    view.start()
    try:
        with referencing_run(tmp_path / "run", rt.clock, report=False) as run:
            watched = view.attach(rt, target, run.log)
            assert watched.controller is not rt.controller  # guarded
            moves_before = rt.sim.controller.moves  # type: ignore[union-attr]

            def progress(d: MeasureRecord | EndRecord) -> None:
                if isinstance(d, MeasureRecord) and d.iteration == 2:
                    view.halt("pressed in a test")

            res = run.reference(watched, target, progress=progress, stop=view.stop)
        assert res.status == RunStatus.Halted and res.iterations == 2 and view.halts == 1
        assert rt.sim.controller.moves == moves_before + 2  # type: ignore[union-attr]
        with pytest.raises(ProcedureError, match="no move after HALT"):
            move_to(watched.controller, watched.controller.commanded_pose() + 0.001)
        assert rt.sim.controller.moves == moves_before + 2  # type: ignore[union-attr]

        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and view.snapshot()[1]["status"] is None:
            time.sleep(0.05)
        st = view.snapshot()[1]
        assert st["status"] == "halted" and st["state"] == "stopped"
        assert [r["iteration"] for r in st["rows"]] == [0, 1, 2]
        assert len(st["phases"]) == 2 and st["moves"] == 2
        assert st["halt_requested"] and "pressed in a test" in st["message"]
        assert st["error"]["p"] == st["rows"][-1]["p"]
    finally:
        view.close()


PAIRS = 3  # windows without and with viewers, alternating


def _thread_cpu_s() -> dict[str, float]:
    """CPU seconds each thread of this process has used (Linux's /proc), by thread name."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for th in threading.enumerate():
        try:
            fields = Path(f"/proc/self/task/{th.native_id}/stat").read_text().rsplit(")", 1)[1]
        except OSError:
            continue
        utime, stime = fields.split()[11:13]
        out[th.name] = (int(utime) + int(stime)) / tick
    return out


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="reads threads' CPU in /proc")
def test_fifty_viewers_leave_the_measurements_frame_rate_alone(tmp_path: Path) -> None:
    """issue 25: 50 viewers (25 pages, 25 camera streams; the bounds refuse 30 of them) during
    real-time measurement windows. The frame rate with them stays within 20 % of the rate
    without them, measured in alternating 1 s windows: the viewers cost this process about 5 %
    of a core (drawing at 8 fps, streams woken only by changes) and its threads run below the
    loop's priority, so that on the shared 2-core machine the mean ratio came out 1.00-1.05
    (pairs of windows of 10-16 frames at a load average of 20), while one window's count alone
    moves by 20-30 % with the machine's load; the 25-45 % drop of issue 25 fails it. The
    threads serving them use under 15 % of a core."""
    from cableref.procedure.log import RunLog
    from cableref.procedure.measure import measure_window
    from cableref.ui.server import MAX_EVENT_CLIENTS, MAX_STREAM_CLIENTS

    cfg = fast_cfg(HOMING, window_s=1.0, min_frames=1)  # a loaded machine: few frames
    rt = open_cell(cfg, fast=False)  # the wall clock: the camera renders at its frame rate
    target = record(rt)  # one window (the virtual clock would render more frames than that)
    view = LiveView()
    watched = view.attach(rt, target, RunLog(tmp_path / "log.jsonl"))

    def frames() -> int:
        n = [0]
        measure_window(watched.source, watched.sensor, watched.clock, window_s=1.0, min_frames=1,
                       mounting=cfg.mounting, on_frame=lambda k: n.__setitem__(0, k))  # fmt: skip
        return n[0]

    with LiveServer(view, port=0, linger_s=0.0) as srv:
        srv.start()
        viewers = subprocess.Popen(
            [sys.executable, str(Path(__file__).parent / "_viewers.py"), "127.0.0.1",
             str(srv.port), "25", "25"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
            start_new_session=True,  # browsers are not in the run's session (scheduling group)
        )  # fmt: skip
        assert viewers.stdin is not None and viewers.stdout is not None

        def say(cmd: str) -> dict[str, int]:
            viewers.stdin.write(cmd + "\n")  # type: ignore[union-attr]
            viewers.stdin.flush()  # type: ignore[union-attr]
            return dict(json.loads(viewers.stdout.readline()))  # type: ignore[union-attr]

        alone: list[int] = []
        watched_by_50: list[int] = []
        serving_cpu = 0.0
        try:
            for _ in range(PAIRS):
                alone.append(frames())
                opened = say("open")
                assert opened == {
                    "accepted": MAX_EVENT_CLIENTS + MAX_STREAM_CLIENTS,
                    "refused": 50 - MAX_EVENT_CLIENTS - MAX_STREAM_CLIENTS,
                }
                before = _thread_cpu_s()
                watched_by_50.append(frames())
                after = _thread_cpu_s()
                serving_cpu += sum(
                    after[k] - before.get(k, 0.0) for k in ("cableref-ui", "cableref-ui-http")
                )
                assert say("close")["bytes"] > 0  # they were sent images and states
        finally:
            viewers.stdin.close()
            viewers.wait(timeout=30)
    print("frames per 1 s window alone", alone, "with 50 viewers", watched_by_50,
          f"serving threads' CPU {serving_cpu / PAIRS:.3f} s per window")  # fmt: skip
    assert np.mean(watched_by_50) >= 0.8 * np.mean(alone), (alone, watched_by_50)
    assert serving_cpu / PAIRS < 0.15, serving_cpu  # per 1 s window


def test_the_state_says_the_detection_of_the_last_measured_frame_watched_or_not() -> None:
    """issue 28: at the first measurement the state said "not found" while the image showed the
    corners (the frame and its detection were read apart, from two threads). They are one
    object now; the state follows it whether a browser watches or not, and the image served
    says which frame it shows and whether that frame's detection is drawn on it."""
    from cableref.camera.base import Frame

    view = LiveView(fps=50.0)
    frames = [Frame.from_gray(np.full((72, 128), 90, np.uint8), seq, float(seq)) for seq in (1, 2)]
    view._on_frame(frames[0])
    view._on_measure(None)  # the pattern not found in frame 1
    view._report_detection()
    assert view.snapshot()[1]["pattern_found"] is False
    view._on_frame(frames[1])  # frame 2 taken, not measured yet: frame 1 is still what is drawn
    assert view._frame_to_draw() == (frames[0], None)
    view.start()
    try:
        view.viewer(+1)
        deadline = time.monotonic() + 10
        while view.image()[1] is None and time.monotonic() < deadline:
            time.sleep(0.02)
        jpeg, drawn = view.image()
        assert jpeg[:2] == b"\xff\xd8" and drawn == (1, False)
        assert view.snapshot()[1]["image_seq"] >= 1  # the page's placeholder goes
    finally:
        view.close()


def test_a_stream_is_woken_by_a_change_not_by_a_poll() -> None:
    """The event stream sleeps until the state changes (at most 1 s, to see the view closing):
    a change reaches the page at once, not at the next poll."""
    view = LiveView()
    with LiveServer(view, port=0, linger_s=0.0) as srv, httpx.Client(timeout=10.0) as client:
        srv.start()
        with client.stream("GET", f"http://127.0.0.1:{srv.port}/events") as events:
            lines = events.iter_lines()
            assert '"state": "waiting"' in next(line for line in lines if line)
            time.sleep(0.3)  # the stream is asleep now
            t0 = time.monotonic()
            view.halt("pressed in a test")  # no run: the view's own state says halted
            line = next(line for line in lines if line.startswith("data:"))
            assert '"state": "halted"' in line
            assert time.monotonic() - t0 < 0.8  # the fallback wake-up is 1 s later
