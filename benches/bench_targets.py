"""Every printed target beside plain OpenCV, on the same rendered frames: repeatability, accuracy
against the rendered truth, CPU.

For each camera (``default``: the cells' 1280 x 720 camera with their noise 1.5, blur 1.5 px and
JPEG 85; ``paper``: the paper preset's 640 x 480 camera, noise 6, blur 1.5 px, JPEG 40) and each
target of about one sheet (chessboard 9x6 of 26.1 mm, the same found by the sector-based
detector, an AprilTag 36h11 grid 4x3 of 50 mm tags, two ChArUco boards), ``--frames`` frames at a
fixed pose (500 mm, tilted 8 and -5 deg) and ``--frames`` at random poses (400 to 600 mm, tilts
up to 25 deg, any roll) are measured by

- ``cableref``: :class:`cableref.vision.PoseSensor` as the procedure uses it (tracking on: the
  fixed pose's frames are a stream);
- ``opencv``: the plain OpenCV path a user would write, in the same process: the classic or SB
  detector (``findChessboardCorners`` + ``cornerSubPix``, ``findChessboardCornersSB``) with
  the corners in the order returned, ``ArucoDetector`` with ``CORNER_REFINE_APRILTAG`` and
  ``GridBoard.matchImagePoints`` on the image as it comes, ``CharucoDetector.detectBoard``;
  then ``solvePnP`` ITERATIVE.

Printed per camera, target and method: frames found, wrong poses (more than 5 mm or 1 deg off:
a reversed corner order, a flip), at the fixed pose the spread (1 sigma, the mean over the three
components, mm and deg) and the bias (the mean error's largest component, mm), at random poses
the RMS error (mm: the largest component; deg: the rotation angle), and the CPU per frame (the
process's, all threads) at the fixed pose, also as a ratio to plain OpenCV's chessboard. One JSON
object on stdout, a table on stderr.

    python benches/bench_targets.py [--frames 50] [--cameras default,paper] [--targets SPEC,...]
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

from cableref.sim.camera_presets import PAPER_SIM, preset_camera
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor
from cableref.vision.pattern import CLASSIC_FLAGS, SB_FLAGS, SUBPIX_CRITERIA

TARGETS = (
    "chessboard:9x6:26.1,chessboard-sb:9x6:26.1,apriltag-grid:4x3:50:15,"
    "charuco:10x7:26.1:19:DICT_5X5_100,charuco:6x4:43.5:32:DICT_4X4_50"
)
DEFAULT_SIM = {"noise_std": 1.5, "blur_px": 1.5, "jpeg_quality": 85}
WRONG_MM, WRONG_DEG = 5.0, 1.0
Meter = Callable[[np.ndarray], np.ndarray | None]


def camera(name: str) -> tuple[Camera, dict[str, Any]]:
    if name == "paper":
        cam = preset_camera("paper")
        assert cam is not None
        return cam, {k: PAPER_SIM[k] for k in ("noise_std", "blur_px", "jpeg_quality")}
    k = np.array([[1100.0, 0.0, 640.0], [0.0, 1100.0, 360.0], [0.0, 0.0, 1.0]])
    return Camera(k, np.array([-0.08, 0.02, 0.0, 0.0, 0.0]), (1280, 720)), dict(DEFAULT_SIM)


def _rot(axis: int, deg: float) -> np.ndarray:
    v = np.zeros(3)
    v[axis] = np.radians(deg)
    return np.asarray(cv2.Rodrigues(v)[0])


def pose(pat: Pattern, tilt_x: float, tilt_y: float, roll: float, dist: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = _rot(0, tilt_x) @ _rot(1, tilt_y) @ _rot(2, roll)
    T[:3, 3] = np.array([0.0, 0.0, dist]) - T[:3, :3] @ np.array([*pat.centre, 0.0])
    return T


def _pnp(cam: Camera, obj: np.ndarray, img: np.ndarray) -> np.ndarray | None:
    ok, rvec, tvec = cv2.solvePnP(
        obj.astype(np.float64),
        img.reshape(-1, 2).astype(np.float64),
        cam.camera_matrix,
        cam.dist_coeffs,
        flags=cv2.SOLVEPNP_ITERATIVE,
    )
    if not ok:
        return None
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.reshape(3)
    return T


def plain_opencv(cam: Camera, pat: Pattern) -> Meter:
    """The plain OpenCV path for the pattern, in cableref's board frame."""
    size = (pat.cols, pat.rows)
    if pat.kind == "chessboard" and pat.detector == "sb":

        def sb(g: np.ndarray) -> np.ndarray | None:
            found, c = cv2.findChessboardCornersSB(g, size, flags=SB_FLAGS)
            return _pnp(cam, pat.object_points, c) if found else None

        return sb
    if pat.kind == "chessboard":
        win = [0]

        def classic(g: np.ndarray) -> np.ndarray | None:
            found, c = cv2.findChessboardCorners(g, size, flags=CLASSIC_FLAGS)
            if not found:
                return None
            if not win[0]:  # cableref's window from the spacing, for a like-for-like refinement
                from cableref.vision.pattern import auto_subpix_window

                win[0] = auto_subpix_window(c.reshape(pat.rows, pat.cols, 2))
            c = cv2.cornerSubPix(g, c, (win[0], win[0]), (-1, -1), SUBPIX_CRITERIA)
            return _pnp(cam, pat.object_points, c)

        return classic
    if pat.kind == "apriltag-grid":
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, pat.dictionary or ""))
        board = cv2.aruco.GridBoard(size, pat.square, float(pat.gap or 0.0), d)
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
        det = cv2.aruco.ArucoDetector(d, params)

        def tags(g: np.ndarray) -> np.ndarray | None:
            quads, ids, _r = det.detectMarkers(g)
            if ids is None or len(ids) < 2:
                return None
            obj, img = board.matchImagePoints(quads, ids)
            return _pnp(cam, obj.reshape(-1, 3), img)

        return tags
    board = pat.charuco_board
    cdet = cv2.aruco.CharucoDetector(board)
    shift = np.array([pat.square, pat.square, 0.0])

    def charuco(g: np.ndarray) -> np.ndarray | None:
        cc, ci, _mc, _mi = cdet.detectBoard(g)
        if cc is None or ci is None or len(cc) < 6:
            return None
        obj, img = board.matchImagePoints(cc, ci)
        return _pnp(cam, obj.reshape(-1, 3) - shift, img)

    return charuco


def ours(cam: Camera, pat: Pattern) -> Meter:
    sensor = PoseSensor(cam, pat)

    def meter(g: np.ndarray) -> np.ndarray | None:
        m = sensor.measure(g)
        return None if m is None else np.asarray(m.T_cw)

    return meter


def _errors(T: np.ndarray, T_true: np.ndarray) -> tuple[np.ndarray, float]:
    dR = T[:3, :3] @ T_true[:3, :3].T
    ang = float(np.degrees(np.linalg.norm(cv2.Rodrigues(dR)[0])))
    return (T[:3, 3] - T_true[:3, 3]) * 1000.0, ang


def measure(meter: Meter, items: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, Any]:
    dts, angs, poses = [], [], []
    found = wrong = 0
    cpu = []
    for img, T_true in items:
        c0 = time.process_time()
        T = meter(img)
        cpu.append(time.process_time() - c0)
        if T is None:
            continue
        found += 1
        dt, ang = _errors(T, T_true)
        if np.max(np.abs(dt)) > WRONG_MM or ang > WRONG_DEG:
            wrong += 1
            continue
        dts.append(dt)
        angs.append(ang)
        poses.append(np.r_[T[:3, 3] * 1000.0, cv2.Rodrigues(T[:3, :3])[0].reshape(3)])
    row: dict[str, Any] = {"found": found, "wrong": wrong, "cpu_ms": 1000.0 * float(np.mean(cpu))}
    if dts:
        d = np.array(dts)
        row["rms_mm"] = float(np.sqrt(np.mean(np.max(np.abs(d), axis=1) ** 2)))
        row["rms_deg"] = float(np.sqrt(np.mean(np.square(angs))))
        row["bias_mm"] = float(np.max(np.abs(d.mean(axis=0))))
        if len(poses) > 2:
            p = np.array(poses)
            row["std_mm"] = float(np.mean(np.std(p[:, :3], axis=0)))
            row["std_deg"] = float(np.degrees(np.mean(np.std(p[:, 3:], axis=0))))
    return row


def run_case(cam_name: str, spec: str, frames: int, seed: int) -> list[dict[str, Any]]:
    cam, sim = camera(cam_name)
    pat = Pattern.parse(spec)
    rng = np.random.default_rng(seed)
    fixed = pose(pat, 8.0, -5.0, 3.0, 0.5)
    # texels per square (as benches/bench_charuco.py), or per tag cell: about one per subsample
    # of the 2 x 2 supersampling at 500 mm (coarser texels bias a tag's edges, which need not
    # fall on a texel's boundary)
    k = 24 if pat.kind != "apriltag-grid" else round(pat.texel_unit / (0.5 / cam.fx / 2))
    stream = [(render(pat, cam, fixed, rng=rng, texels_per_square=k, **sim), fixed)]
    stream += [
        (render(pat, cam, fixed, rng=rng, texels_per_square=k, **sim), fixed)
        for _ in range(frames - 1)
    ]
    randoms = []
    for _ in range(frames):
        T = pose(
            pat,
            float(rng.uniform(-25, 25)),
            float(rng.uniform(-25, 25)),
            float(rng.uniform(-180, 180)),
            float(rng.uniform(0.4, 0.6)),
        )
        randoms.append((render(pat, cam, T, rng=rng, texels_per_square=k, **sim), T))
    rows = []
    for method, make in (("cableref", ours), ("opencv", plain_opencv)):
        fx = measure(make(cam, pat), stream)
        rnd = measure(make(cam, pat), randoms)  # a fresh meter: every frame a new view
        rows.append(
            {
                "camera": cam_name,
                "target": spec,
                "method": method,
                "frames": frames,
                "fixed": fx,
                "random": rnd,
            }
        )
    return rows


def _f(d: dict[str, Any], key: str, digits: int) -> str:
    return f"{d[key]:.{digits}f}" if key in d else ""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--frames", type=int, default=50)
    ap.add_argument("--cameras", default="default,paper")
    ap.add_argument("--targets", default=TARGETS)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    rows: list[dict[str, Any]] = []
    for cam_name in a.cameras.split(","):
        for spec in a.targets.split(","):
            rows += run_case(cam_name, spec, a.frames, a.seed)
    base = {
        r["camera"]: r["fixed"]["cpu_ms"]
        for r in rows
        if r["method"] == "opencv" and r["target"].startswith("chessboard:")
    }
    print(
        "| camera | target | method | fixed: found, wrong | sigma mm | sigma deg | bias mm "
        "| random: found, wrong | RMS mm / deg | CPU ms (x plain chessboard) |\n"
        "|---|---|---|---|---|---|---|---|---|---|",
        file=sys.stderr,
    )
    for r in rows:
        fx, rn = r["fixed"], r["random"]
        ratio = fx["cpu_ms"] / base[r["camera"]] if r["camera"] in base else float("nan")
        r["cpu_vs_plain_chessboard"] = ratio
        print(
            f"| {r['camera']} | {r['target']} | {r['method']} | {fx['found']}/{r['frames']}, "
            f"{fx['wrong']} | {_f(fx, 'std_mm', 4)} | {_f(fx, 'std_deg', 4)} | "
            f"{_f(fx, 'bias_mm', 3)} | {rn['found']}/{r['frames']}, {rn['wrong']} | "
            f"{_f(rn, 'rms_mm', 3)} / {_f(rn, 'rms_deg', 3)} | {fx['cpu_ms']:.1f} ({ratio:.2f}x) |",
            file=sys.stderr,
        )
    out = {
        "frames": a.frames,
        "seed": a.seed,
        "opencv": cv2.__version__,
        "machine": platform.machine(),
        "rows": rows,
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
