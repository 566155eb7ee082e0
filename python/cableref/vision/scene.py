"""The scene sensor: the relative pose of the camera against a planar textured surface in view
(``pattern = "scene"``), with no printed pattern (paper sections 4.1 and 6: "a coordinate frame
can also be defined by using the features of the surrounding environment").

Recording a target stores a **reference view** (:class:`SceneReference`): the image, its
keypoints and descriptors (OpenCV's ORB, AKAZE or SIFT), corners to track, the camera, and the
plane in the reference camera frame (unit normal ``n``, pointing away from the camera, and
distance ``d``: ``n . X = d``). The reference defines the **scene frame** S, the pattern frame of a
scene: its z axis is ``n``, its x axis the reference camera's x axis projected onto the plane, its
origin where the reference camera's optical axis meets the plane. A plane faced squarely has its
scene frame parallel to the reference camera (``R_og`` of a scene on the ground is then the
camera's orientation at the target, in H_O). The features and corners are back-projected onto
the plane, so each has a point in S.

Measuring one frame:

1. detect and describe its features, match them to the reference's (nearest neighbours with
   Lowe's ratio test, which drops the ambiguous matches of a repeated texture);
2. fit the homography robustly (``findHomography`` with USAC_MAGSAC) on undistorted
   pixel coordinates (MAGSAC's threshold is a noise scale in pixels), then express it in
   normalised coordinates (``K^-1 H K``); too few matches or inliers, or a degenerate
   homography (near singular, mirrored), are "pattern lost" with the reason, never a pose;
3. decompose it (``decomposeHomographyMat``) and keep the physically valid solution (the
   reference points in front of the camera) whose plane normal is nearest the known ``n`` (and,
   when two are alike, the one nearest the last pose: continuity); the translation is metric since
   ``d`` is known: a first pose of S in the camera;
4. refine: the corners of the reference are predicted by that pose, tracked with sub-pixel
   Lucas-Kanade (near the prediction, with a small residual), and the pose is fitted to them
   (``solvePnPRefineLM``, robust to outliers); its covariance comes from the fit's residuals, as
   the board's does (:func:`cableref.vision.measurement.pose_measurement`).

Within a measurement window (the platform still) a frame is first tracked from the last pose
without features; it is kept when most corners track and the fit is good, else the frame goes
through the whole chain above.

The output is a :class:`~cableref.vision.measurement.PoseMeasurement` of S in the camera: the same
windows, filters, thresholds and strategies as a board's. The metric scale is ``d``: given by the
user (``scene:orb:400``) or measured when the target is recorded by a probe move of known length
(:func:`distance_from_probe`); an error in it changes the loop's gain, not where it converges
(the reference view itself is the fixed point).
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, cast, runtime_checkable

import cv2
import numpy as np
from numpy.typing import NDArray

from cableref.base.domain import SceneFeatures
from cableref.base.errors import VisionError
from cableref.vision._image import as_gray
from cableref.vision.camera_model import Camera
from cableref.vision.features import (
    descriptor_norm,
    detect_features,
    feature_detector,
    twin_fraction,
)
from cableref.vision.homography import (
    back_project,
    decompose_homography,
    distort,
    normalise_homography,
    scene_frame,
    undistort,
    view_overlap,
)
from cableref.vision.measurement import PoseMeasurement, pose_measurement
from cableref.vision.pattern import Corners, Pattern
from cableref.vision.tracking import track_plane_corners

F64 = NDArray[np.float64]

#: Lowe's ratio: a match is kept when its nearest neighbour is clearly nearer than the second.
RATIO = 0.8
#: The fewest ratio-tested matches, homography inliers and tracked corners for a pose.
MIN_MATCHES = 20
MIN_INLIERS = 20
MIN_TRACKED = 30
#: The least fraction of the matches that must agree on one plane: below it, the view shows
#: another place (or a repeated texture) and the consensus is not to be trusted.
MIN_INLIER_FRACTION = 0.25
#: A homography whose singular values spread more than this is degenerate for a rigid motion
#: before a plane (a view almost edge-on, a collapse of the matches onto a line).
MAX_CONDITION = 12.0
#: The least fraction of the reference view that the homography puts inside the frame: views
#: sharing less with the reference gave homographies 3-5 px off on real pairs (homogr's Brussels,
#: 40 %), as plain OpenCV's are.
MIN_OVERLAP = 0.45
#: Homography inlier threshold (px, in undistorted pixels).
INLIER_PX = 2.5
#: Corners tracked per reference, and their Lucas-Kanade window and pyramid levels.
MAX_TRACK = 500
LK_WINDOW = 21
LK_LEVELS = 3
#: Pyramid levels when tracking from the last pose (the platform still: sub-pixel motion; a
#: frame that does not track falls back to the whole chain).
TRACK_LEVELS = 0
#: Lucas-Kanade's window when tracking from the last pose (px): smaller than :data:`LK_WINDOW`,
#: the motion being sub-pixel (its cost is most of a tracked frame's).
TRACK_WINDOW = 15
#: A tracked pose (no feature match) is kept when its fit is within this (px RMS).
TRACK_RMS_PX = 0.5
#: A tracked corner farther than this from where the homography puts it is a wrong track (px).
PREDICT_MAX_PX = 8.0
#: A reference with more than this fraction of features that have a twin elsewhere in the view
#: (a repeated texture: tiles, bricks, a printed grid) is refused: it would match one period off.
MAX_TWIN_FRACTION = 0.2


def _to_pixels(K: F64, m: F64) -> F64:
    """Undistorted pixels ``(N, 2)`` of normalised coordinates ``m`` (the pinhole ``K``)."""
    return np.asarray(m @ K[:2, :2].T + K[:2, 2], dtype=np.float64)


def _b64(a: NDArray[Any]) -> str:
    buf = io.BytesIO()
    np.save(buf, a, allow_pickle=False)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _unb64(s: object, what: str) -> NDArray[Any]:
    if not isinstance(s, str):
        raise VisionError(f"scene reference: {what} is not a base64 string")
    try:
        return np.asarray(
            np.load(io.BytesIO(base64.b64decode(s, validate=True)), allow_pickle=False)
        )
    except (ValueError, OSError) as exc:
        raise VisionError(f"scene reference: {what} is unreadable ({exc})") from None


@dataclass(frozen=True)
class SceneReference:
    """The reference view of a scene target (see the module)."""

    features: SceneFeatures
    image: NDArray[np.uint8]
    keypoints: F64
    descriptors: NDArray[Any]
    track_points: F64
    normal: F64
    distance: float
    T_cs: F64
    #: How the distance was found: "probe" (with its length, m), or "given".
    scale_source: str = "given"
    probe_length_m: float = 0.0
    #: How the normal was found: "probe" (the probe move's homography), or "assumed" (facing the
    #: reference camera squarely, ``[0, 0, 1]``, or given to :func:`build_reference`).
    normal_source: str = "assumed"

    @property
    def _m(self) -> tuple[F64, F64, F64]:
        cached = self.__dict__.get("_m_cache")
        if cached is None:
            raise VisionError("scene reference: not bound to a camera")
        return cast(tuple[F64, F64, F64], cached)

    def bind(self, camera: Camera) -> SceneReference:
        """Attach the undistorted coordinates of its points for ``camera`` (once)."""
        w, h = camera.image_size
        gx, gy = np.meshgrid(np.linspace(0, w - 1, 32), np.linspace(0, h - 1, 18))
        grid = undistort(camera, np.c_[gx.ravel(), gy.ravel()])
        object.__setattr__(
            self,
            "_m_cache",
            (undistort(camera, self.keypoints), undistort(camera, self.track_points), grid),
        )
        return self

    def overlap(self, camera: Camera, H: F64) -> float:
        """:func:`~cableref.vision.homography.view_overlap` of a grid over the reference view."""
        return view_overlap(camera, self._m[2], H)

    @property
    def track_object(self) -> F64:
        return back_project(self._m[1], self.normal, self.distance, self.T_cs)

    def with_plane(self, normal: F64, distance: float, **kw: Any) -> SceneReference:
        """The same view with the plane ``n . X = d`` (after a probe move measured it)."""
        n = np.asarray(normal, dtype=np.float64)
        n = n / np.linalg.norm(n)
        ref = SceneReference(
            self.features,
            self.image,
            self.keypoints,
            self.descriptors,
            self.track_points,
            n,
            float(distance),
            scene_frame(n, float(distance)),
            **kw,
        )
        cached = self.__dict__.get("_m_cache")
        if cached is not None:
            object.__setattr__(ref, "_m_cache", cached)
        return ref

    def to_dict(self) -> dict[str, Any]:
        return {
            "features": self.features,
            "normal": self.normal.tolist(),
            "distance_m": self.distance,
            "T_cs": self.T_cs.tolist(),
            "scale_source": self.scale_source,
            "probe_length_m": self.probe_length_m,
            "normal_source": self.normal_source,
            "normal_tilt_deg": math.degrees(math.acos(max(-1.0, min(1.0, float(self.normal[2]))))),
            "n_keypoints": int(len(self.keypoints)),
            "n_track": int(len(self.track_points)),
            "image_png": base64.b64encode(cv2.imencode(".png", self.image)[1].tobytes()).decode(),
            "keypoints": _b64(self.keypoints.astype(np.float32)),
            "descriptors": _b64(self.descriptors),
            "track_points": _b64(self.track_points.astype(np.float32)),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> SceneReference:
        if not isinstance(d, Mapping):
            raise VisionError("scene reference: not a JSON object")
        try:
            feat = str(d["features"])
            if feat not in ("orb", "akaze", "sift"):
                raise VisionError(f"scene reference: features {feat!r} not one of orb, akaze, sift")
            png = base64.b64decode(str(d["image_png"]), validate=True)
            img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise VisionError("scene reference: image_png is not a PNG image")
            normal = np.asarray(d["normal"], dtype=np.float64).reshape(3)
            dist = float(d["distance_m"])
            kps = _unb64(d["keypoints"], "keypoints").astype(np.float64).reshape(-1, 2)
            desc = _unb64(d["descriptors"], "descriptors")
            track = _unb64(d["track_points"], "track_points").astype(np.float64).reshape(-1, 2)
        except (KeyError, TypeError, ValueError) as exc:
            raise VisionError(f"scene reference: missing or bad field ({exc})") from None
        if len(desc) != len(kps) or not (math.isfinite(dist) and dist > 0):
            raise VisionError("scene reference: keypoints, descriptors or distance inconsistent")
        return cls(
            cast(SceneFeatures, feat),
            np.asarray(img, np.uint8),
            kps,
            desc,
            track,
            normal / np.linalg.norm(normal),
            dist,
            scene_frame(normal, dist),
            str(d.get("scale_source", "given")),
            float(d.get("probe_length_m", 0.0)),
            str(d.get("normal_source", "assumed")),
        )


def build_reference(
    camera: Camera,
    image: object,
    features: SceneFeatures = "orb",
    *,
    normal: F64 | None = None,
    distance: float = 1.0,
) -> SceneReference:
    """A reference view of the scene in ``image`` (better: a mean of a few frames), with the
    plane ``n . X = d`` (default: faced squarely at 1 m, to be replaced by
    :meth:`SceneReference.with_plane` once a probe move has measured it).

    Refused (VisionError): too little texture (too few features or corners), and a repeated
    texture (more than :data:`MAX_TWIN_FRACTION` of the features have a twin in the view)."""
    gray = as_gray(image, "scene reference")
    camera.check_image(gray, "scene reference")
    kps, desc = detect_features(gray, features)
    if len(kps) < 4 * MIN_MATCHES:
        raise VisionError(
            f"scene reference: only {len(kps)} {features} features in view (need "
            f"{4 * MIN_MATCHES}): too little texture"
        )
    twins = twin_fraction(features, kps, desc)
    if twins > MAX_TWIN_FRACTION:
        raise VisionError(
            f"scene reference: the texture repeats ({twins:.0%} of its features have a twin "
            f"elsewhere in the view, at most {MAX_TWIN_FRACTION:.0%}): matches would be ambiguous "
            "(tiles, bricks, a grid); aim at a part without repetition or use a printed pattern"
        )
    corners = cv2.goodFeaturesToTrack(gray, MAX_TRACK, 0.01, 20, blockSize=7)
    if corners is None or len(corners) < 2 * MIN_TRACKED:
        n = 0 if corners is None else len(corners)
        raise VisionError(
            f"scene reference: only {n} corners to track (need {2 * MIN_TRACKED}): too little "
            "texture"
        )
    corners = cv2.cornerSubPix(
        gray,
        corners.astype(np.float32),
        (5, 5),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 30, 0.001),
    )
    nrm: F64 = np.array([0.0, 0.0, 1.0]) if normal is None else np.asarray(normal, np.float64)
    nrm = nrm / np.linalg.norm(nrm)
    ref = SceneReference(
        features,
        gray.copy(),
        kps,
        desc,
        corners.reshape(-1, 2).astype(np.float64),
        nrm,
        float(distance),
        scene_frame(nrm, float(distance)),
    )
    return ref.bind(camera)


@dataclass(frozen=True)
class Match:
    """The current view against the reference: the homography (normalised coordinates,
    reference to current), its inliers' reference coordinates ``m1``, and the counts."""

    H: F64
    m1: F64
    m2: F64
    n_matches: int
    n_inliers: int


@dataclass(frozen=True)
class PairHomography:
    """The scene sensor's match of an image against a reference image, in pixels:
    ``H`` (3 x 3, ``H[2, 2] = 1``) maps undistorted pixels of the reference to undistorted pixels
    of the image (plain pixels for a camera without distortion); ``reprojection_px`` is the RMS
    distance of the inliers from where ``H`` puts them (undistorted px)."""

    H: F64
    n_matches: int
    n_inliers: int
    reprojection_px: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "H": self.H.tolist(),
            "matches": self.n_matches,
            "inliers": self.n_inliers,
            "reprojection_px": self.reprojection_px,
        }


def pinhole_camera(width: int, height: int, hfov_deg: float = 60.0) -> Camera:
    """A camera without distortion, principal point at the image centre, square pixels and a
    horizontal field of view of ``hfov_deg``: the camera of an image with no calibration."""
    f = 0.5 * width / math.tan(math.radians(0.5 * hfov_deg))
    k = np.array([[f, 0.0, 0.5 * (width - 1)], [0.0, f, 0.5 * (height - 1)], [0.0, 0.0, 1.0]])
    return Camera(k, np.zeros(5), (int(width), int(height)))


def match_pair(
    camera: Camera, reference: object, image: object, features: SceneFeatures = "orb"
) -> PairHomography:
    """The scene sensor's match of ``image`` against ``reference`` (both of ``camera``'s size):
    the reference view is built from ``reference`` as recording a target builds it, then
    :meth:`SceneSensor.match` (the sensor's code path). A refusal is a VisionError, "pattern
    lost: ..." with the sensor's reason (or the reference view's own refusal)."""
    ref_gray = as_gray(reference)
    gray = as_gray(image)
    camera.check_image(ref_gray, "reference image")
    camera.check_image(gray)
    ref = build_reference(camera, ref_gray, features)
    sensor = SceneSensor(camera, Pattern.parse(f"scene:{features}"), ref)
    mt = sensor.match(gray)
    if mt is None:
        raise VisionError(f"pattern lost: {sensor.last_reason}")
    K = camera.camera_matrix
    H = K @ mt.H @ np.linalg.inv(K)
    H = H / H[2, 2]
    p1, p2 = _to_pixels(K, mt.m1), _to_pixels(K, mt.m2)
    q = np.c_[p1, np.ones(len(p1))] @ H.T
    r = np.linalg.norm(q[:, :2] / q[:, 2:3] - p2, axis=1)
    return PairHomography(H, mt.n_matches, mt.n_inliers, float(np.sqrt(np.mean(r**2))))


@runtime_checkable
class ReferenceRecorder(Protocol):
    """What recording a reference view needs of a sensor that measures against one (a scene):
    :func:`cableref.procedure.scene.record_scene_reference` builds the view from frames of
    ``camera`` with ``features``, has the sensor :meth:`use` it, and measures the plane by a probe
    move through :meth:`tracked_homography` (unless ``pattern.distance`` gives it)."""

    @property
    def camera(self) -> Camera: ...

    @property
    def pattern(self) -> Pattern: ...

    @property
    def features(self) -> SceneFeatures:
        """The local features of the reference view (orb, akaze, sift)."""
        ...

    @property
    def last_reason(self) -> str | None: ...

    def use(self, reference: SceneReference) -> None:
        """Measure against ``reference`` from now on."""
        ...

    def tracked_homography(self, image: object) -> Match | None:
        """The homography from the reference view to ``image``, or None (``last_reason``)."""
        ...


class SceneSensor:
    """The pose of the scene frame S in the camera, against a :class:`SceneReference` (a
    :class:`~cableref.vision.sensor.PoseSource`).

    Built from a ``scene`` pattern; :meth:`with_reference` binds it to a target's reference.
    Without one, :meth:`measure` raises VisionError. ``last_reason`` says why the last frame gave
    no pose. ``tracking`` (default on): a frame is first tracked from the last pose, without
    features (:meth:`measure`); off, every frame is matched afresh."""

    def __init__(
        self,
        camera: Camera,
        pattern: Pattern | str,
        reference: SceneReference | None = None,
        *,
        tracking: bool = True,
    ) -> None:
        self.camera = camera
        self.pattern = Pattern.parse(pattern) if isinstance(pattern, str) else pattern
        if self.pattern.kind != "scene":
            raise VisionError(f"pattern {self.pattern}: a SceneSensor needs a 'scene' pattern")
        self.tracking = tracking
        self.features: SceneFeatures = self.pattern.features or "orb"
        self._detector = feature_detector(self.features)
        self._matcher = cv2.BFMatcher(descriptor_norm(self.features))
        self.reference = None if reference is None else reference.bind(camera)
        self._last_T: F64 | None = None
        self.last_corners: Corners | None = None
        #: Why the last :meth:`measure` found no pose (None after a pose).
        self.last_reason: str | None = None

    @property
    def needs_reference(self) -> bool:
        """True: a scene is measured against the reference view recorded with its target."""
        return True

    def reference_recorder(self) -> SceneSensor:
        """This sensor: recording a target's reference view builds it, :meth:`use` s it and
        measures the plane through :meth:`tracked_homography`."""
        return self

    def with_reference(self, reference: Mapping[str, Any] | None) -> SceneSensor:
        if reference is None:
            raise VisionError(
                "scene target: it has no reference view (extra.scene); record it again with "
                "pattern 'scene'"
            )
        ref = SceneReference.from_dict(reference)
        if ref.image.shape[::-1] != tuple(self.camera.image_size):
            raise VisionError("scene target: its reference view is not of this camera's size")
        return SceneSensor(self.camera, self.pattern, ref, tracking=self.tracking)

    def reset_tracking(self) -> None:
        """Forget the last pose: the next frame is matched afresh."""
        self._last_T = None

    def region_hint(self) -> tuple[int, int, int, int] | None:
        """None: the features and corners are searched in the whole frame."""
        return None

    def use(self, reference: SceneReference) -> None:
        """Measure against ``reference`` from now on."""
        self.reference = (
            reference.bind(self.camera) if "_m_cache" not in reference.__dict__ else reference
        )
        self._last_T = None

    def _lost(self, reason: str) -> None:
        self.last_reason = reason
        self.last_corners = None

    def match(self, gray: NDArray[np.uint8]) -> Match | None:
        """Features matched and the homography fitted, or None (``last_reason`` says why)."""
        ref = self._ref()
        kps, desc = detect_features(gray, self.features, self._detector)
        if len(kps) < MIN_MATCHES:
            self._lost(f"only {len(kps)} features in view (need {MIN_MATCHES}): too little texture")
            return None
        knn = self._matcher.knnMatch(ref.descriptors, desc, k=2)
        pairs = [
            (m[0].queryIdx, m[0].trainIdx)
            for m in knn
            if len(m) == 2 and m[0].distance < RATIO * m[1].distance
        ]
        if len(pairs) < MIN_MATCHES:
            self._lost(
                f"only {len(pairs)} distinctive matches with the reference view (need "
                f"{MIN_MATCHES}): the view shows another place, or too little of the scene"
            )
            return None
        qi = np.array([p[0] for p in pairs])
        ti = np.array([p[1] for p in pairs])
        m1 = ref._m[0][qi]
        m2 = undistort(self.camera, kps[ti])
        # MAGSAC's threshold is a noise scale tuned for pixels: on normalised coordinates with
        # INLIER_PX / f it keeps a fraction of the true inliers of a real pair (25 of 208 where
        # pixels keep 140). Fit in undistorted pixels, then H_n = K^-1 H_px K.
        K = self.camera.camera_matrix
        H_px, mask = cv2.findHomography(
            _to_pixels(K, m1),
            _to_pixels(K, m2),
            cv2.USAC_MAGSAC,
            INLIER_PX,
            maxIters=2000,
            confidence=0.999,
        )
        H = None if H_px is None else np.linalg.inv(K) @ H_px @ K
        if H is None or mask is None:
            self._lost(f"no homography fits the {len(pairs)} matches with the reference view")
            return None
        inl = mask.reshape(-1).astype(bool)
        n_in = int(inl.sum())
        if n_in < MIN_INLIERS or n_in < MIN_INLIER_FRACTION * len(pairs):
            self._lost(
                f"only {n_in} of {len(pairs)} matches agree on one plane (need {MIN_INLIERS} and "
                f"{MIN_INLIER_FRACTION:.0%}): the view matches the wrong place or a repeated "
                "texture"
            )
            return None
        Hn = normalise_homography(np.asarray(H, dtype=np.float64), m1[inl])
        if np.linalg.det(Hn) <= 0:
            self._lost("degenerate homography: it mirrors the view")
            return None
        sv = np.linalg.svd(Hn, compute_uv=False)
        if sv[0] / sv[2] > MAX_CONDITION:
            self._lost(
                f"degenerate homography: singular values {sv.round(3).tolist()} spread more than "
                f"{MAX_CONDITION:g} (the plane seen almost edge-on, or the matches on a line)"
            )
            return None
        shared = ref.overlap(self.camera, Hn)
        if shared < MIN_OVERLAP:
            self._lost(
                f"the view shares only {shared:.0%} of the reference view (need "
                f"{MIN_OVERLAP:.0%}): too little of the scene in the frame to trust the plane"
            )
            return None
        return Match(Hn, m1[inl], m2[inl], len(pairs), n_in)

    def _ref(self) -> SceneReference:
        if self.reference is None:
            raise VisionError(
                "scene sensor: no reference view (record a target with pattern 'scene' first)"
            )
        return self.reference

    def _lk_track(
        self,
        gray: NDArray[np.uint8],
        predicted: F64,
        near_px: float | None = PREDICT_MAX_PX,
        *,
        H: F64 | None = None,
        levels: int = LK_LEVELS,
        window: int = LK_WINDOW,
    ) -> tuple[F64, NDArray[np.bool_]]:
        """:func:`~cableref.vision.tracking.track_plane_corners` of the reference's corners."""
        ref = self._ref()
        return track_plane_corners(
            self.camera,
            ref.image,
            ref.track_points,
            gray,
            predicted,
            near_px=near_px,
            H=H,
            levels=levels,
            window=window,
        )

    def tracked_homography(self, image: object) -> Match | None:
        """The homography of the current view refined on the tracked corners (least squares on
        the good tracks), for a probe move before the plane is known; None when lost."""
        gray = as_gray(image)
        self.camera.check_image(gray)
        mt = self.match(gray)
        if mt is None:
            return None
        ref = self._ref()
        m1 = ref._m[1]
        pred_m = np.c_[m1, np.ones(len(m1))] @ mt.H.T
        pred = distort(self.camera, pred_m[:, :2] / pred_m[:, 2:3])
        cur, ok = self._lk_track(gray, pred, H=mt.H)
        if int(ok.sum()) < MIN_TRACKED:
            self._lost(f"only {int(ok.sum())} corners tracked (need {MIN_TRACKED})")
            return None
        m2 = undistort(self.camera, cur[ok])
        H, _ = cv2.findHomography(m1[ok], m2, 0)
        if H is None:
            self._lost("no homography fits the tracked corners")
            return None
        Hn = normalise_homography(np.asarray(H, dtype=np.float64), m1[ok])
        self.last_reason = None
        return Match(Hn, m1[ok], m2, mt.n_matches, int(ok.sum()))

    def detect(self, image: object) -> Corners | None:
        """The reference corners tracked in ``image`` with their scene points (for overlays)."""
        self.measure(image)
        return self.last_corners

    def measure(self, image: object) -> PoseMeasurement | None:
        gray = as_gray(image)
        self.camera.check_image(gray)
        ref = self._ref()
        if self.tracking and self._last_T is not None:
            # Tracking: the corners from the last pose, no features; kept only when most of
            # them track and the pose explains them (else the full match below decides).
            pm = self._refine(gray, self._last_T, strict=True)
            if pm is not None:
                return pm
        mt = self.match(gray)
        if mt is None:
            self._last_T = None
            return None
        last = self._last_T
        T_cs = ref.T_cs
        prior_R = None if last is None else (last @ np.linalg.inv(T_cs))[:3, :3]
        try:
            dec = decompose_homography(mt.H, mt.m1, normal=ref.normal, R_prior=prior_R)
        except VisionError as exc:
            self._lost(str(exc))
            return None
        T_cr = np.eye(4)
        T_cr[:3, :3] = dec.R
        T_cr[:3, 3] = dec.t_over_d * ref.distance
        pm = self._refine(gray, T_cr @ T_cs, strict=False)
        if pm is None:
            self._last_T = None
        return pm

    def _refine(self, gray: NDArray[np.uint8], T0: F64, *, strict: bool) -> PoseMeasurement | None:
        """Track the reference corners from where the pose ``T0`` puts them and fit the pose to
        them (robustly); ``strict`` (tracking without a homography): at least 60 % of the
        corners tracked and a fit within :data:`TRACK_RMS_PX`, else None without a reason."""
        ref = self._ref()
        obj = ref.track_object
        rvec0 = cv2.Rodrigues(T0[:3, :3])[0].reshape(3, 1)
        tvec0 = T0[:3, 3].copy().reshape(3, 1)
        k, d = self.camera.camera_matrix, self.camera.dist_coeffs
        pred, _ = cv2.projectPoints(obj, rvec0, tvec0, k, d)
        T_cr = T0 @ np.linalg.inv(ref.T_cs)
        H = T_cr[:3, :3] + np.outer(T_cr[:3, 3], ref.normal) / ref.distance
        cur, ok = self._lk_track(
            gray,
            pred.reshape(-1, 2).astype(np.float64),
            None if strict else PREDICT_MAX_PX,
            H=H,
            levels=TRACK_LEVELS if strict else LK_LEVELS,
            window=TRACK_WINDOW if strict else LK_WINDOW,
        )
        n_ok = int(ok.sum())
        if n_ok < (max(MIN_TRACKED, 0.6 * len(ok)) if strict else MIN_TRACKED):
            if not strict:
                self._lost(
                    f"only {n_ok} of {len(ok)} reference corners tracked (need {MIN_TRACKED})"
                )
            return None
        ids = np.flatnonzero(ok).astype(np.int64)  # which reference corners
        o, p = obj[ok], cur[ok]
        rvec, tvec = cv2.solvePnPRefineLM(o, p, k, d, rvec0, tvec0)
        for _ in range(3):  # drop the tracks the pose does not explain, refit
            proj, _ = cv2.projectPoints(o, rvec, tvec, k, d)
            r = np.linalg.norm(proj.reshape(-1, 2) - p, axis=1)
            keep = r <= max(4.0 * 1.4826 * float(np.median(r)), 0.3)
            if keep.all() or int(keep.sum()) < MIN_TRACKED:
                break
            o, p, ids = o[keep], p[keep], ids[keep]
            rvec, tvec = cv2.solvePnPRefineLM(o, p, k, d, rvec, tvec)
        pm = pose_measurement(
            self.camera,
            o,
            p,
            np.asarray(rvec, dtype=np.float64).reshape(3),
            np.asarray(tvec, dtype=np.float64).reshape(3),
        )
        if strict and (len(o) < 0.5 * len(ok) or pm.reprojection_rms_px > TRACK_RMS_PX):
            return None
        if pm.T_cw[2, 3] <= 0:
            self._lost("the fitted pose puts the scene behind the camera")
            return None
        self._last_T = pm.T_cw
        self.last_reason = None
        self.last_corners = Corners(p, o, ids)
        return pm
