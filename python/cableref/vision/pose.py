"""The PnP pose sensor: one grayscale image in, the pattern's pose in the camera frame out."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.errors import CameraError, VisionError
from cableref.vision._image import as_gray, is_gray_frame
from cableref.vision.camera_model import Camera
from cableref.vision.measurement import PoseMeasurement, pose_measurement
from cableref.vision.pattern import Corners, Detector, Pattern, auto_subpix_window
from cableref.vision.scene import ReferenceRecorder
from cableref.vision.tracking import Track, max_rms_px, start_track, track_corners
from cableref.vision.tracking import region as tracking_region

PnPMethod = Literal["iterative", "ippe"]


def solve_pose(
    camera: Camera,
    corners: Corners,
    method: PnPMethod = "iterative",
    guess: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> PoseMeasurement:
    """PnP on detected corners: ITERATIVE (LM), or IPPE refined by solvePnPRefineLM.

    ``guess``: ``(rvec, tvec)`` near the answer (the previous frame's), where ITERATIVE starts
    its Levenberg-Marquardt instead of from a homography: the same minimum, fewer steps."""
    obj = corners.object_points
    img = corners.image_points
    k, d = camera.camera_matrix, camera.dist_coeffs
    if method == "iterative" and guess is not None:
        ok, rvec, tvec = cv2.solvePnP(
            obj,
            img,
            k,
            d,
            guess[0].copy(),
            guess[1].copy(),
            useExtrinsicGuess=True,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
    elif method == "iterative":
        ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_ITERATIVE)
    elif method == "ippe":
        ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE)
        if ok:
            rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, d, rvec, tvec)
    else:
        raise VisionError(f"PnP method {method!r} is not 'iterative' or 'ippe'")
    if not ok:
        raise VisionError("solvePnP failed on the detected corners")
    rv = np.asarray(rvec, dtype=np.float64).reshape(3)
    return pose_measurement(camera, obj, img, rv, np.asarray(tvec, dtype=np.float64).reshape(3))


class PoseSensor:
    """A calibrated camera and a printed pattern (chessboard, ChArUco or AprilTag grid):
    ``measure(gray)`` gives the pattern's pose or None; a
    :class:`~cableref.vision.sensor.PoseSource`.

    ``method``: ``"iterative"`` (solvePnP ITERATIVE, default) or ``"ippe"`` (IPPE then
    solvePnPRefineLM). ``detector`` and ``subpix_window`` are passed to :meth:`Pattern.detect`.
    ``tracking`` (default on): a chessboard seen in the previous frame is found again by refining
    that frame's corners in place (:mod:`cableref.vision.tracking`), without a full detection;
    a frame that fails any of its checks (fast motion, occlusion, the board leaving the image, a
    worse reprojection) is detected afresh. ``roi_tracking`` makes the full detection search
    first in a region around the last corners (falls back to the whole image); with
    ``tracking``, an AprilTag grid is tracked that way (its own corners in every frame, found
    in the board's neighbourhood); the SB chessboard detector is not tracked.
    """

    def __init__(
        self,
        camera: Camera,
        pattern: Pattern | str,
        *,
        method: PnPMethod = "iterative",
        detector: Detector | None = None,
        subpix_window: int | None = None,
        roi_tracking: bool = False,
        tracking: bool = True,
    ) -> None:
        if method not in ("iterative", "ippe"):
            raise VisionError(f"PnP method {method!r} is not 'iterative' or 'ippe'")
        self.camera = camera
        self.pattern = Pattern.parse(pattern) if isinstance(pattern, str) else pattern
        self.method: PnPMethod = method
        self.detector = detector
        self.subpix_window = subpix_window
        self.roi_tracking = roi_tracking
        self._last_roi: tuple[int, int, int, int] | None = None
        self.tracking = tracking
        self._track: Track | None = None
        #: frames measured by tracking and by a full detection (for benchmarks and tests)
        self.tracked_frames = 0
        self.full_detections = 0
        #: Why the last :meth:`measure` found no pose (None after a pose): the "pattern lost"
        #: reason a measurement window reports.
        self.last_reason: str | None = None

    @property
    def needs_reference(self) -> bool:
        """A printed pattern defines its own frame: no reference view (a scene needs one)."""
        return False

    def reference_recorder(self) -> ReferenceRecorder | None:
        """None: a board target records no reference view."""
        return None

    def with_reference(self, reference: Mapping[str, Any] | None) -> PoseSensor:
        """The sensor that measures against a target's reference (its ``extra["scene"]``): a
        printed pattern needs none, so this sensor itself (a scene sensor needs one)."""
        return self

    @property
    def _corner_tracking(self) -> bool:
        """Whether a frame may be measured by refining the last frame's corners in place: the
        classic chessboard detector's own refinement (cornerSubPix), so a tracked frame gives
        what a full detection would."""
        det = self.detector or self.pattern.detector or "classic"
        return self.tracking and self.pattern.kind == "chessboard" and det == "classic"

    @property
    def _roi(self) -> bool:
        # A tag grid is tracked by finding it in the last frame's neighbourhood (the detector's
        # cost grows with the pixels it reads), with its own corners: cornerSubPix is biased on
        # a tag's corners. The SB detector is not tracked: cornerSubPix would swap its corners
        # for the classic detector's, and in a region it found them with twice the spread
        # (benches/bench_targets.py).
        return self.roi_tracking or (self.tracking and self.pattern.kind == "apriltag-grid")

    def detect(self, image: object) -> Corners | None:
        gray = as_gray(image)
        self.camera.check_image(gray)
        if self._roi and self._last_roi is not None:
            x0, y0, x1, y1 = self._last_roi
            sub = gray[y0:y1, x0:x1]
            c = self._detect_in(sub, (x0, y0))
            if c is not None:
                self._remember(c, gray.shape)
                return c
        c = self._detect_in(gray, (0, 0))
        if self._roi:
            if c is None:
                self._last_roi = None
            else:
                self._remember(c, gray.shape)
        return c

    def _detect_in(self, gray: NDArray[np.uint8], origin: tuple[int, int]) -> Corners | None:
        """The pattern in ``gray``, a part of the image whose top-left pixel is at ``origin``,
        with the corners in the image's pixels."""
        camera = self.camera if origin == (0, 0) else _shifted(self.camera, origin)
        c = self.pattern.detect(
            gray, detector=self.detector, subpix_window=self.subpix_window, camera=camera
        )
        if c is None or origin == (0, 0):
            return c
        shift = np.array(origin, dtype=np.float64)
        return Corners(c.image_points + shift, c.object_points, c.ids)

    def _remember(self, c: Corners, shape: tuple[int, ...]) -> None:
        h, w = shape[:2]
        lo = c.image_points.min(axis=0)
        hi = c.image_points.max(axis=0)
        pad = 0.35 * float(np.max(hi - lo)) + 20.0
        x0, y0 = (max(0, int(v - pad)) for v in lo)
        x1, y1 = int(min(w, hi[0] + pad + 1)), int(min(h, hi[1] + pad + 1))
        self._last_roi = (x0, y0, x1, y1)

    def measure(self, image: object) -> PoseMeasurement | None:
        """The pattern's pose in one image, or None when the pattern is not found.

        ``image``: an array, or a camera frame (anything with ``gray``, ``width``, ``height``
        and ``gray_within``, as :class:`cableref.camera.Frame`): a tracked frame then reads only
        the board's neighbourhood (:meth:`region_hint`), which a region-decoded frame holds
        without decoding the rest."""
        frame = image if is_gray_frame(image) else None
        if frame is not None and self._track is not None:
            self.camera.check_size(frame.width, frame.height, "frame")
            rect = tracking_region(self._track, frame.width, frame.height)
            sub, origin = frame.gray_within(rect)
            m = self._measure_tracked(sub, origin)
            if m is not None:
                self.last_reason = None
                return m
            self._track = None
        try:
            gray = as_gray(frame.gray if frame is not None else image)
        except CameraError as exc:
            # a region-decoded frame whose rest does not decode: a missing frame, as when the
            # reader drops a broken part, not the end of the measurement
            self._track = None
            self.last_reason = f"frame not decodable: {exc}"
            return None
        self.camera.check_image(gray)
        if self._track is not None:
            m = self._measure_tracked(gray)
            if m is not None:
                self.last_reason = None
                return m
            self._track = None
        self.full_detections += 1
        corners = self.detect(gray)
        if corners is None:
            self.last_reason = f"no {self.pattern.kind} found in the image"
            return None
        self.last_reason = None
        m = solve_pose(self.camera, corners, self.method)
        if self._corner_tracking:
            window = 0
            if self.pattern.kind == "chessboard":
                grid = corners.image_points.reshape(self.pattern.rows, self.pattern.cols, 2)
                window = self.subpix_window or auto_subpix_window(grid)
            self._track = start_track(
                gray, self.pattern, corners, m.rvec, m.tvec, window, m.reprojection_rms_px
            )
        return m

    def reset_tracking(self) -> None:
        """Forget the last frame: the next one is detected afresh."""
        self._track = None

    def region_hint(self) -> tuple[int, int, int, int] | None:
        """The rectangle ``(x0, y0, x1, y1)`` that tracking the next frame reads, or None when
        the next frame needs a full detection (what a camera that decodes regions is told)."""
        if self._track is None:
            return None
        w, h = self.camera.image_size
        return tracking_region(self._track, w, h)

    def _measure_tracked(
        self, gray: NDArray[np.uint8], origin: tuple[int, int] = (0, 0)
    ) -> PoseMeasurement | None:
        track = self._track
        assert track is not None
        corners = track_corners(gray, self.pattern, track, origin)
        if corners is None:
            return None
        m = solve_pose(self.camera, corners, self.method, guess=(track.rvec, track.tvec))
        if m.reprojection_rms_px > max_rms_px(track):
            return None
        track.corners, track.rvec, track.tvec = corners, m.rvec, m.tvec
        self.tracked_frames += 1
        return m


def _shifted(camera: Camera, origin: tuple[int, int]) -> Camera:
    """The camera of a part of its image whose top-left pixel is at ``origin`` (the principal
    point moved; the same distortion), for a detector that undistorts."""
    k = camera.camera_matrix.copy()
    k[0, 2] -= origin[0]
    k[1, 2] -= origin[1]
    return Camera(camera_matrix=k, dist_coeffs=camera.dist_coeffs, image_size=camera.image_size)


__all__ = ["PnPMethod", "PoseMeasurement", "PoseSensor", "solve_pose"]
