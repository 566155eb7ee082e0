"""The live view of a run: its state, built from the run log's records in a thread of its own,
and the annotated camera image.

The loop is never slowed by the view: the run log hands every record to :meth:`LiveView.feed`,
which only puts it on a queue; the camera and the pose sensor the loop uses are wrapped so that
the view keeps a reference to the newest frame and detection (no copy, no work). One worker
thread of the view applies the records to the state and, at a bounded rate and only while a
browser watches, draws and encodes the annotated image. The web server (:mod:`cableref.ui.server`)
runs in another thread and hands each client the newest state and image: a slow or closed browser
skips versions and frames, it never holds anything up.

Without a run (``cableref view``), the worker reads the camera itself and measures each frame
against the target, so the operator can jog the platform into the neighbourhood of the target
before starting.
"""

from __future__ import annotations

import dataclasses
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Mapping
from types import TracebackType
from typing import Any, Self

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.app.runtime import CellRuntime
from cableref.base.clock import Clock
from cableref.base.domain import Mounting
from cableref.camera.base import Frame, FrameSource, encode_jpeg
from cableref.procedure.controller import Controller, GuardedController
from cableref.procedure.log import RunLog
from cableref.procedure.records import (
    CommandRecord,
    DivergedRecord,
    EndRecord,
    MeasureRecord,
    MovedRecord,
    Record,
    StartRecord,
)
from cableref.procedure.result import halt_result
from cableref.procedure.stop import StopRequest
from cableref.procedure.targets import Target
from cableref.robot.rotation import euler_from_matrix, pose_error
from cableref.ui.overlay import (
    Overlay,
    axes_points,
    draw,
    ghost_points,
    project,
    target_pose_in_camera,
)
from cableref.vision import Camera, Pattern, PoseMeasurement, PoseSource, ReferenceRecorder
from cableref.vision.filters import procedure_pose

#: The largest width of the image sent to the browser (px); larger frames are scaled down.
MAX_WIDTH = 960
#: A measured frame younger than this (s) is drawn with its detection rather than a newer frame
#: not measured yet: during a window the image shows what the measurement saw (a frame behind).
MEASURED_FRESH_S = 0.5


#: How much lower the view's threads run than the loop (Linux's nice): they take the CPU the
#: measurement leaves, not the measurement's (a process shares one scheduling group).
VIEW_NICE = 10


def lower_thread_priority(by: int = VIEW_NICE) -> None:
    """Lower the calling thread's priority by ``by`` (on Linux, where a thread has a nice value
    of its own; elsewhere nothing). An unprivileged process may always lower it."""
    if sys.platform != "linux":
        return
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + by))
    except OSError:
        pass  # a sandbox without setpriority: the view runs at the loop's priority


@dataclasses.dataclass(frozen=True)
class Measured:
    """One frame the loop measured and its detection (None: the pattern was not found), made
    and read as one object: the image and the state's text come from the same detection."""

    frame: Frame
    detection: PoseMeasurement | None
    at: float  # time.monotonic() of the measurement


class WatchedSource:
    """A frame source that hands every frame the loop takes to ``on_frame`` too (a reference,
    no copy); everything else is the wrapped source's, forwarded member by member."""

    def __init__(self, inner: FrameSource, on_frame: Callable[[Frame], None]) -> None:
        self.inner = inner
        self._on_frame = on_frame

    def latest(self, timeout: float = 5.0) -> Frame:
        frame = self.inner.latest(timeout)
        self._on_frame(frame)
        return frame

    def stats(self) -> dict[str, Any]:
        return self.inner.stats()

    def set_region_hint(self, rect: tuple[int, int, int, int] | None) -> None:
        """The inner camera's region hint, when it decodes regions (else nothing to tell)."""
        set_hint = getattr(self.inner, "set_region_hint", None)  # a camera's option
        if callable(set_hint):
            set_hint(rect)

    def close(self) -> None:
        self.inner.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class WatchedSensor:
    """The same pose source, handing every measurement to ``on_measure`` too (the board's or
    the scene's: measuring is the inner sensor's). A wrapper by composition: every member of
    :class:`~cableref.vision.PoseSource` is forwarded explicitly to ``inner``."""

    def __init__(
        self, inner: PoseSource, on_measure: Callable[[PoseMeasurement | None], None]
    ) -> None:
        self.inner = inner
        self._on_measure = on_measure

    @property
    def camera(self) -> Camera:
        return self.inner.camera

    @property
    def pattern(self) -> Pattern:
        return self.inner.pattern

    @property
    def last_reason(self) -> str | None:
        return self.inner.last_reason

    @property
    def tracking(self) -> bool:
        return self.inner.tracking

    @property
    def needs_reference(self) -> bool:
        return self.inner.needs_reference

    def measure(self, image: object) -> PoseMeasurement | None:
        m = self.inner.measure(image)
        self._on_measure(m)
        return m

    def reset_tracking(self) -> None:
        self.inner.reset_tracking()

    def region_hint(self) -> tuple[int, int, int, int] | None:
        return self.inner.region_hint()

    def reference_recorder(self) -> ReferenceRecorder | None:
        return self.inner.reference_recorder()

    def with_reference(self, reference: Mapping[str, Any] | None) -> PoseSource:
        bound = self.inner.with_reference(reference)
        return self if bound is self.inner else WatchedSensor(bound, self._on_measure)


def _round(values: Any, nd: int = 4) -> list[float]:
    return [round(float(v), nd) for v in values]


class LiveView:
    """The state of one run (or of a camera watched without a run) for the web page.

    ``attach(runtime, target, log)`` (the :class:`~cableref.app.workflow.RunWatcher` protocol)
    wires it to a run; ``watch(...)`` to a camera without a run. :meth:`halt` is what the HALT
    button does: request the loop's stop and halt the controller at once.
    """

    def __init__(self, *, title: str = "cableref", fps: float = 8.0) -> None:
        self.title = title
        self.fps = float(fps)
        self._stop = StopRequest()
        self._lock = threading.Lock()
        self._events: queue.SimpleQueue[Record] = queue.SimpleQueue()
        self._closed = threading.Event()
        self._worker: threading.Thread | None = None
        self.controller: Controller | None = None
        self.clock: Clock | None = None
        self.camera: Any = None
        self.pattern: Any = None
        self.mounting: Mounting = "camera_fixed"
        self.target: Target | None = None
        self.R_og: NDArray[np.float64] | None = None
        self._own_source: FrameSource | None = None  # watch(): the worker reads the camera
        self._own_sensor: PoseSource | None = None
        self._ghost: NDArray[np.float64] | None = None
        self._ghost_axes: NDArray[np.float64] | None = None
        self._frame: Frame | None = None
        self._measured: Measured | None = None  # one reference, replaced whole (no torn reads)
        self._reported: Measured | None = None  # the one the state's pattern_found says
        # the run's camera, when it can hand out its newest frame without taking it (a real
        # camera's reader thread): the view shows it while the loop reads none (during moves)
        self._peek: Callable[[], Frame | None] | None = None
        self._jpeg = b""
        self._jpeg_seq = 0
        self._drawn: tuple[int, bool] | None = None  # the drawn frame's seq, with its detection
        self._viewers = 0  # open image streams
        self._state: dict[str, Any] = {
            "title": title,
            "mode": "idle",
            "state": "waiting",
            "status": None,
            "message": "",
            "iteration": None,
            "moves": 0,
            "last_correction": "",
            "error": None,
            "thresholds": None,
            "target": None,
            "rows": [],
            "phases": [],
            "t_now": 0.0,
            "halt_requested": False,
            "pattern_found": None,
            "image_seq": 0,
        }
        self._version = 0
        self._t0: float | None = None
        self._move_ends: float | None = None
        self.halts = 0  # how often halt() reached the controller (for tests and the log)
        self._wakers: list[Callable[[str], None]] = []

    # ---- wiring --------------------------------------------------------------------------

    @property
    def stop(self) -> StopRequest:
        return self._stop

    def attach(self, rt: CellRuntime, target: Target, log: RunLog) -> CellRuntime:
        """Watch the run of ``rt`` (a ``CellRuntime``) to ``target``: its log's records, and
        the frames and detections of the loop. Returns the runtime for the procedure."""
        self._setup(rt, target)
        with self._lock:
            self._state["mode"] = "run"
            self._touch()
        log.listeners.append(self.feed)
        peek = getattr(rt.source, "peek", None)
        self._peek = peek if callable(peek) else None
        return dataclasses.replace(
            rt,
            controller=GuardedController(rt.controller, self._stop),
            source=WatchedSource(rt.source, self._on_frame),
            sensor=WatchedSensor(rt.sensor, self._on_measure),
        )

    def watch(self, rt: CellRuntime, target: Target | None) -> None:
        """Watch ``rt``'s camera without a run: the view reads and measures the frames itself."""
        self._setup(rt, target)
        self._own_source = rt.source
        self._own_sensor = rt.sensor
        if target is not None and rt.sensor.needs_reference:
            # a scene is measured against the target's reference view
            self._own_sensor = rt.sensor.with_reference(target.extra.get("scene"))
        with self._lock:
            self._state["mode"] = "view"
            self._state["state"] = "viewing"
            self._touch()

    def _setup(self, rt: CellRuntime, target: Target | None) -> None:
        cfg = rt.config
        self.controller = rt.controller
        self.clock = rt.clock
        self.camera = rt.sensor.camera
        self.pattern = rt.sensor.pattern
        self.mounting = cfg.mounting
        self.R_og = np.asarray(rt.R_og, dtype=np.float64)
        self.target = target
        proc = cfg.procedure
        with self._lock:
            self._state["thresholds"] = {
                "mm": float(proc.threshold_position_mm),
                "deg": float(proc.threshold_angle_deg),
            }
            if target is not None:
                self._ghost = ghost_points(self.camera, self.pattern, target, self.mounting)
                self._ghost_axes = axes_points(
                    self.camera, self.pattern, target_pose_in_camera(target, self.mounting)
                )
                self._state["target"] = {
                    "name": target.name,
                    "c_mm": _round(target.c * 1000.0, 3),
                    "euler_deg": _round(np.degrees(euler_from_matrix(target.R)), 4),
                }
            self._touch()

    def start(self) -> None:
        """Start the worker thread (idempotent)."""
        if self._worker is None:
            self._worker = threading.Thread(target=self._work, name="cableref-ui", daemon=True)
            self._worker.start()

    def close(self) -> None:
        self._closed.set()
        self._wake("state")
        self._wake("image")
        if self._worker is not None:
            self._worker.join(timeout=5.0)

    @property
    def closed(self) -> bool:
        return self._closed.is_set()

    # ---- what the loop's thread calls: no work, only references ---------------------------

    def feed(self, rec: Record) -> None:
        """A run log record (a RunLog listener): queued for the worker."""
        self._events.put(rec)

    def _on_frame(self, frame: Frame) -> None:
        self._frame = frame

    def _on_measure(self, m: PoseMeasurement | None) -> None:
        frame = self._frame
        if frame is not None:
            self._measured = Measured(frame, m, time.monotonic())

    # ---- what the web server calls ----------------------------------------------------------

    def snapshot(self) -> tuple[int, dict[str, Any]]:
        """The state's version and a copy of it (JSON-able)."""
        with self._lock:
            return self._version, dict(self._state)

    def version(self) -> int:
        with self._lock:
            return self._version

    def jpeg(self) -> tuple[int, bytes]:
        with self._lock:
            return self._jpeg_seq, self._jpeg

    def image(self) -> tuple[bytes, tuple[int, bool] | None]:
        """The current image and, read with it, its camera frame's ``seq`` and whether that
        frame's detection is drawn on it (None before the first image)."""
        with self._lock:
            return self._jpeg, self._drawn

    def viewer(self, delta: int) -> None:
        with self._lock:
            self._viewers += delta

    def halt(self, reason: str = "HALT from the live view") -> dict[str, Any]:
        """Halt the controller at once and ask the loop to end with status ``halted``."""
        first = self._stop.request(reason)
        error = None
        if self.controller is not None:
            try:
                self._stop.record_halt(halt_result(self.controller.halt()))
                self.halts += 1
            except Exception as exc:  # noqa: BLE001 - reported to the page, the stop stays
                error = f"{type(exc).__name__}: {exc}"
        with self._lock:
            self._state["halt_requested"] = True
            if self._state["status"] is None and self._state["mode"] == "run":
                self._state["state"] = "halting"
            elif self._state["mode"] != "run":
                self._state["state"] = "halted"
                self._state["message"] = reason
            self._touch()
        return {"halted": True, "first": first, "error": error}

    # ---- the worker ---------------------------------------------------------------------------

    def _touch(self) -> None:
        """Mark the state changed (call with the lock held) and wake the streams."""
        self._version += 1
        self._wake("state")

    def on_change(self, wake: Callable[[str], None]) -> None:
        """Call ``wake("state")`` or ``wake("image")`` (at once, from whichever thread makes the
        change; it must not block) whenever the state or the image changes, and both when the
        view closes: the web server's streams wait for it instead of polling (no wake-ups of
        the process while nothing changes, an event stream not woken by images)."""
        self._wakers.append(wake)

    def _wake(self, what: str) -> None:
        for wake in self._wakers:
            try:
                wake(what)
            except Exception:  # noqa: BLE001 - a server gone (its loop closed): nothing to wake
                pass

    def _work(self) -> None:
        lower_thread_priority()
        period = 1.0 / self.fps if self.fps > 0 else 0.25
        next_draw = 0.0
        while not self._closed.is_set():
            try:
                rec = self._events.get(timeout=min(period, 0.1))
                self._apply(rec)
                while True:  # everything queued, before drawing
                    self._apply(self._events.get_nowait())
            except queue.Empty:
                pass
            except Exception:  # noqa: BLE001 - the view must not die on one odd record
                pass
            self._tick()
            self._report_detection()
            now = time.monotonic()
            if now >= next_draw:
                next_draw = now + period
                try:
                    self._draw()
                except Exception:  # noqa: BLE001 - a frame lost, the view goes on
                    pass

    def _rel(self, t: float | None) -> float:
        t = 0.0 if t is None else float(t)
        if self._t0 is None:
            self._t0 = t
        return t - self._t0

    def _apply(self, rec: Record) -> None:
        with self._lock:
            st = self._state
            if isinstance(rec, StartRecord):
                self._t0 = float(rec.t or 0.0)
                st["state"] = "measuring"
                st["iteration"] = 0
            elif isinstance(rec, MeasureRecord):
                it = rec.iteration
                err = self._error_entry(list(rec.dc_o_mm), list(rec.euler_et_deg))
                st["error"] = err
                st["iteration"] = it
                st["state"] = "deciding"
                st["rows"] = [
                    *st["rows"],
                    {
                        "iteration": it,
                        "t_s": round(self._rel(rec.t_end), 3),
                        "dc_o_mm": _round(list(rec.dc_o_mm)),
                        "euler_et_deg": _round(list(rec.euler_et_deg), 5),
                        "n_frames": rec.n_frames,
                        "p": err["p"],
                        "a": err["a"],
                        "correction": rec.step_text,
                    },
                ]
            elif isinstance(rec, CommandRecord):
                t = self._rel(rec.t)
                dur = rec.duration_s
                st["state"] = "moving"
                st["phases"] = [*st["phases"], [round(t, 3), round(t + dur, 3)]]
                self._move_ends = float(rec.t or 0.0) + dur
                st["last_correction"] = rec.step_text
            elif isinstance(rec, MovedRecord):
                st["moves"] = rec.iteration
                st["state"] = "measuring"
                self._move_ends = None
            elif isinstance(rec, DivergedRecord):
                st["state"] = "returning"
                st["message"] = rec.message
            elif isinstance(rec, EndRecord):
                st["status"] = rec.status.label
                st["state"] = "converged" if rec.converged else "stopped"
                st["message"] = rec.message
                st["moves"] = rec.iterations
                self._move_ends = None
            else:
                return
            if rec.t is not None:
                st["t_now"] = round(self._rel(rec.t), 3)
            self._touch()

    def _error_entry(self, dc_o_mm: Any, euler_et_deg: Any) -> dict[str, Any]:
        thr = self._state["thresholds"] or {"mm": 1.0, "deg": 1.0}
        p = max(abs(float(v)) for v in dc_o_mm) / thr["mm"]
        a = max(abs(float(v)) for v in euler_et_deg) / thr["deg"]
        return {
            "dc_o_mm": _round(dc_o_mm),
            "euler_et_deg": _round(euler_et_deg, 5),
            "p": round(p, 3),
            "a": round(a, 3),
        }

    def _tick(self) -> None:
        """Moving turns into settling once the move's time is over (on the run's clock)."""
        if self._move_ends is None or self.clock is None:
            return
        if self.clock.now() >= self._move_ends:
            with self._lock:
                if self._state["state"] == "moving":
                    self._state["state"] = "settling"
                    self._touch()
            self._move_ends = None

    def _report_detection(self) -> None:
        """The state's ``pattern_found``: the detection of the last measured frame, whether a
        browser watches the image or not."""
        measured = self._measured
        if measured is None or measured is self._reported:
            return
        self._reported = measured
        found = measured.detection is not None
        with self._lock:
            if self._state["pattern_found"] != found:
                self._state["pattern_found"] = found
                self._touch()

    def _frame_to_draw(self) -> tuple[Frame | None, PoseMeasurement | None]:
        """The frame to show and its detection: the last measured frame while the loop measures
        (a frame not measured yet would show no corners though they are found), else the
        newest frame there is (during a move, the camera's own newest) without one."""
        measured = self._measured
        if measured is not None and time.monotonic() - measured.at < MEASURED_FRESH_S:
            return measured.frame, measured.detection
        frame = self._frame
        if self._peek is not None:
            newest = self._peek()
            if newest is not None and (frame is None or newest.seq > frame.seq):
                frame = newest  # the loop reads no frame now (a move): the camera's newest
        if measured is not None and frame is not None and frame.seq == measured.frame.seq:
            return frame, measured.detection
        return frame, None

    def _draw(self) -> None:
        with self._lock:
            viewers = self._viewers
        if viewers <= 0 and self._jpeg_seq > 0:
            return
        if self._own_source is not None:
            self._read_own()
        frame, det = self._frame_to_draw()
        if frame is None or (self._drawn is not None and self._drawn[0] == frame.seq):
            return
        # The gray image the sensor measured (no second decode of the JPEG), scaled down first
        # and drawn on at the size sent: little work in the loop's process.
        img = frame.gray
        h, w = img.shape[:2]
        k = 1.0
        if w > MAX_WIDTH:
            k = MAX_WIDTH / w
            size = (MAX_WIDTH, round(h * k))
            img = np.asarray(cv2.resize(img, size, interpolation=cv2.INTER_LINEAR), dtype=np.uint8)
        img = np.asarray(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR), dtype=np.uint8)

        def scaled(p: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
            return None if p is None else (np.asarray(p, dtype=np.float64) + 0.5) * k - 0.5

        ov = Overlay(
            detected=scaled(det.image_points) if det is not None else None,
            axes=scaled(axes_points(self.camera, self.pattern, det.T_cw))
            if det is not None
            else None,
            ghost=scaled(self._ghost),
            ghost_axes=scaled(self._ghost_axes),
            grid=(self.pattern.cols, self.pattern.rows) if self.pattern is not None else None,
        )
        img = draw(img, ov)
        jpeg = encode_jpeg(np.ascontiguousarray(img), quality=80)
        with self._lock:
            self._jpeg = jpeg
            self._jpeg_seq += 1
            self._drawn = (frame.seq, det is not None)
            if self._state["image_seq"] == 0:
                self._state["image_seq"] = self._jpeg_seq  # the page's placeholder can go
                self._touch()
            self._wake("image")

    def _read_own(self) -> None:
        """watch(): take the newest frame and measure it against the target."""
        assert self._own_source is not None and self._own_sensor is not None
        try:
            frame = self._own_source.latest(timeout=0.5)
        except Exception as exc:  # noqa: BLE001 - shown on the page, the view goes on
            with self._lock:
                self._state["message"] = f"camera: {exc}"
                self._touch()
            return
        self._frame = frame
        try:
            m = self._own_sensor.measure(frame.gray)
        except Exception:  # noqa: BLE001
            m = None
        self._measured = Measured(frame, m, time.monotonic())
        self._report_detection()
        if m is None or self.target is None or self.R_og is None:
            return
        c, R_gp = procedure_pose(m.T_cw, self.mounting)
        err = pose_error(self.R_og, R_gp, self.target.R, c, self.target.c)
        dc = [v * 1000.0 for v in err.dc_o]
        e = [math.degrees(v) for v in err.euler_et]
        with self._lock:
            self._state["error"] = self._error_entry(dc, e)
            self._touch()


__all__ = ["LiveView", "WatchedSensor", "WatchedSource", "lower_thread_priority", "project"]
