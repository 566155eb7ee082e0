"""The simulated cell behind the real I/O path: ADS (simulated PLC) and MJPEG over HTTP.

:func:`serve_cell` puts a :class:`~cableref.sim.cell.SimCell` (built on a
:class:`~cableref.base.clock.RealClock`) behind

- a :class:`~cableref.plc.simplc.SimulatedPlc` for the cell's *nominal* robot, started at the
  controller's commanded pose, whose 1 ms consumer drives the cell's true plant through
  :class:`CellPlant` (the true platform follows every set-point; its pose goes into the cell's
  pose history, which the simulated camera renders from);
- an :class:`~cableref.camera.server.MjpegServer` fed by the cell's
  :class:`~cableref.sim.cell.SimCamera` (frames at ``[sim] fps``, showing the scene
  ``[sim] delay_s`` earlier).

:func:`connect` is the client side, the same objects a real cell uses: an
:class:`~cableref.plc.AdsController` and an :class:`~cableref.camera.mjpeg.MjpegSource`::

    cell = SimCell(cfg, RealClock())
    cell.place_true(target)
    with serve_cell(cell) as net:
        controller, camera = net.connect(mode="pose")
        ...

The simulated PLC listens on TCP port 48898 (fixed by AdsLib): one served cell at a time.
"""

from __future__ import annotations

import threading
import time
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cableref.base.arrays import F64
from cableref.base.errors import CameraError, InputError
from cableref.camera.mjpeg import MjpegSource
from cableref.camera.server import MjpegServer
from cableref.plc.ads import AdsController
from cableref.plc.simplc import SimulatedPlc
from cableref.robot import Robot
from cableref.sim.cell import PoseHistory, SimCell


class LockedPoseHistory(PoseHistory):
    """A :class:`PoseHistory` shared by threads (the PLC cycle adds, the camera reads).

    A time earlier than the newest entry (two threads that read the clock in one order and add
    in the other) is clamped to it instead of raising.
    """

    def __init__(self, other: PoseHistory) -> None:
        self.t = list(other.t)
        self.poses = list(other.poses)
        self.vibration = other.vibration
        self.moved = list(other.moved)
        self.ring = other.ring
        self._lock = threading.Lock()

    def add(self, t: float, pose: ArrayLike) -> None:
        with self._lock:
            super().add(max(t, self.t[-1]), pose)

    def at(self, t: float) -> F64:
        with self._lock:
            return super().at(t)


class CellPlant:
    """The :class:`~cableref.plc.simplc.Plant` of a served cell: every 1 ms set-point goes to the
    cell's true plant (forward kinematics of the true robot, about 10 us); the true pose goes into
    the pose history at most every ``history_dt`` seconds while the platform moves, and once more
    when it stops (checked when the PLC publishes its status, once per batch of cycles).

    Methods hold :attr:`lock`; take it to change the true plant from another thread.
    """

    def __init__(self, cell: SimCell, *, history_dt: float = 0.005) -> None:
        self.cell = cell
        self.plant = cell.plant
        self.history_dt = float(history_dt)
        self.lock = threading.RLock()
        self.count = 0
        self._count_hist = 0  # set-points consumed when the history was last updated
        self._count_seen = 0  # ... when the PLC last published
        self._t_hist = -np.inf

    def command_lengths(self, lengths: F64) -> None:
        with self.lock:
            self.plant.command_lengths(lengths)
            self.count += 1

    def actual_lengths(self) -> F64:
        with self.lock:
            n = self.count
            if n != self._count_hist:
                now = self.cell.clock.now()
                if n == self._count_seen or now - self._t_hist >= self.history_dt:
                    self.cell.history.add(now, self.plant.pose)
                    self._count_hist, self._t_hist = n, now
            self._count_seen = n
            return self.plant.actual_lengths()


class NetworkCell:
    """A served cell: the simulated PLC (:attr:`plc`) and the camera server (:attr:`camera_server`).

    Use :func:`serve_cell`. :attr:`address` are the ``AdsController`` keyword arguments,
    :attr:`camera_url` the MJPEG stream.
    """

    def __init__(
        self,
        cell: SimCell,
        *,
        ip_address: str = "127.0.0.1",
        camera_host: str | None = None,
        camera_port: int = 0,
        heartbeat_timeout_s: float = 0.5,
        history_dt: float = 0.005,
        first_frame_timeout_s: float = 30.0,
        ams_net_id: str = "127.0.0.1.1.1",
        ams_port: int = 851,
    ) -> None:
        if cell.clock.virtual:
            raise InputError(
                "serve_cell: the cell runs on a virtual clock; build it with RealClock() "
                "(the PLC cycle and the camera run in real time)"
            )
        self.cell = cell
        if not isinstance(cell.history, LockedPoseHistory):
            cell.history = LockedPoseHistory(cell.history)
            cell.controller.history = cell.history
        self.plant = CellPlant(cell, history_dt=history_dt)
        self.plc = SimulatedPlc(
            cell.nominal,
            self.plant,
            ip_address=ip_address,
            ams_net_id=ams_net_id,
            ams_port=ams_port,
            initial_pose=cell.controller.commanded_pose(),
            heartbeat_timeout_s=heartbeat_timeout_s,
        )
        self.camera_server = MjpegServer(
            cell.camera,
            fps=None,
            host=camera_host or ip_address,
            port=camera_port,
            stamps=cell.config.sim.capture_stamps,
        )
        self.first_frame_timeout_s = float(first_frame_timeout_s)
        self._started = False

    # --- lifecycle
    def start(self) -> NetworkCell:
        if self._started:
            return self
        self.plc.start()
        try:
            try:
                self.camera_server.start()
            except OSError as exc:
                port = self.camera_server.port  # the one asked for (not bound)
                raise InputError(
                    f"--camera-port: cannot serve the camera on port {port} ({exc.strerror}; "
                    "another `sim serve`?): give another port, or 0 for a free one"
                ) from None
            self._wait_first_frame()
        except BaseException:
            self.camera_server.stop()
            self.plc.stop()
            raise
        self._started = True
        return self

    def _wait_first_frame(self) -> None:
        # The first frame of a SimCamera renders the pattern's texture (about a second): wait
        # for it here, so that a client's first measurement window is not spent waiting.
        deadline = time.monotonic() + self.first_frame_timeout_s
        while self.camera_server.stats()["frames"] < 1:
            if time.monotonic() > deadline:
                raise CameraError(
                    f"serve_cell: the simulated camera gave no frame within "
                    f"{self.first_frame_timeout_s:g} s ({self.camera_server.stats()['last_error']})"
                )
            time.sleep(0.01)

    def stop(self) -> None:
        """Stop the camera server and the PLC (bounded joins); idempotent."""
        if not self._started:
            return
        self._started = False
        try:
            self.camera_server.stop()
        finally:
            self.plc.stop()

    def __enter__(self) -> NetworkCell:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # --- addresses
    @property
    def address(self) -> dict[str, Any]:
        """Keyword arguments for :class:`~cableref.plc.AdsController` (and ``[ads]``)."""
        return self.plc.address

    @property
    def camera_url(self) -> str:
        return self.camera_server.url

    @property
    def robot(self) -> Robot:
        return self.cell.nominal

    def info(self) -> dict[str, Any]:
        """What a client needs, as JSON-able values (``sim serve --json`` prints it)."""
        return {
            "cell": str(self.cell.config.path),
            "robot": self.cell.nominal.name,
            "mounting": self.cell.config.mounting,
            "ip_address": self.plc.ip_address,
            "tcp_port": self.plc.port,
            "ams_net_id": self.plc.ams_net_id,
            "ams_port": self.plc.ams_port,
            "boot_id": self.plc.boot_id,
            "camera_url": self.camera_url,
            "fps": self.cell.camera.fps,
            "delay_s": self.cell.camera.delay,
        }

    # --- the ground truth and the set-up (thread-safe against the PLC cycle)
    @property
    def true_pose(self) -> F64:
        with self.plant.lock:
            return self.cell.true_pose

    def drift(self, drift_m: ArrayLike, drift_rad: ArrayLike) -> None:
        """:meth:`SimCell.drift` under the plant's lock (call it while no move runs)."""
        with self.plant.lock:
            self.cell.drift(drift_m, drift_rad)

    # --- the client side
    def connect(
        self, *, mode: str = "pose", first_frame_timeout_s: float = 10.0, **kw: Any
    ) -> tuple[AdsController, MjpegSource]:
        """An ``AdsController`` and an ``MjpegSource`` connected to this cell, once the source
        has received a frame (it is consumed); close both."""
        controller, source = connect(self.robot, self.address, self.camera_url, mode=mode, **kw)
        try:
            source.latest(timeout=first_frame_timeout_s)
        except BaseException:
            source.close()
            controller.close()
            raise
        return controller, source

    def __repr__(self) -> str:
        return f"NetworkCell({self.plc!r}, camera {self.camera_server.base_url})"


def serve_cell(cell: SimCell, **kw: Any) -> NetworkCell:
    """Serve ``cell`` over ADS and MJPEG (a context manager; see :class:`NetworkCell`)."""
    return NetworkCell(cell, **kw)


def connect(
    robot: Robot,
    address: dict[str, Any],
    camera_url: str,
    *,
    mode: str = "pose",
    camera_timeout_s: float = 5.0,
    **controller_kw: Any,
) -> tuple[AdsController, MjpegSource]:
    """The real I/O path to a (served or real) cell: ``(AdsController, MjpegSource)``."""
    controller = AdsController.connect(robot, **address, mode=mode, **controller_kw)
    try:
        source = MjpegSource(camera_url, timeout=camera_timeout_s)
    except BaseException:
        controller.close()
        raise
    return controller, source


__all__ = ["CellPlant", "LockedPoseHistory", "NetworkCell", "connect", "serve_cell"]
