"""cableref's ChArUco path beside OpenCV's own ``cv2.aruco.CharucoDetector``, on the same
rendered frames.

For each camera (``default``: the cells' 1280 x 720 camera with their noise 1.5, blur 1.5 px and
JPEG 85; ``paper``: the paper preset's 640 x 480 camera, noise 6, blur 1.5 px, JPEG 40) and each
board, ``--frames`` frames at a fixed pose (500 mm, tilted 8 and -5 deg) and ``--frames`` at
random poses (400 to 600 mm, tilts up to 25 deg, any roll) are measured by

- ``cableref``: :class:`cableref.vision.PoseSensor` (the board's pose as the procedure gets it);
- ``opencv``: ``CharucoDetector(board).detectBoard``, ``board.matchImagePoints``, ``solvePnP``
  (ITERATIVE), OpenCV's tutorial path, in cableref's board frame.

Printed per camera, board and method: frames found, wrong poses (more than 5 mm or 1 deg off),
and over the right ones the RMS position error (mm, largest component) and rotation error (deg)
against the truth; at the fixed pose also the spread (1 sigma, the mean of the components).
One JSON object on stdout, a table on stderr.

    python benches/bench_charuco.py [--frames 100] [--boards SPEC,...] [--cameras default,paper]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

import cv2
import numpy as np

from cableref.sim.camera_presets import PAPER_SIM, preset_camera
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor

BOARDS = "charuco:10x7:26.1:19:DICT_5X5_100,charuco:7x5:37.3:27:DICT_4X4_50"
DEFAULT_SIM = {"noise_std": 1.5, "blur_px": 1.5, "jpeg_quality": 85}
WRONG_MM, WRONG_DEG = 5.0, 1.0


def _camera(name: str) -> tuple[Camera, dict[str, Any]]:
    if name == "paper":
        cam = preset_camera("paper")
        assert cam is not None
        return cam, {k: PAPER_SIM[k] for k in ("noise_std", "blur_px", "jpeg_quality")}
    k = np.array([[1100.0, 0.0, 640.0], [0.0, 1100.0, 360.0], [0.0, 0.0, 1.0]])
    return Camera(k, np.array([-0.08, 0.02, 0.0, 0.0, 0.0]), (1280, 720)), dict(DEFAULT_SIM)


def _rot(axis: str, deg: float) -> np.ndarray:
    v = {"x": [1.0, 0, 0], "y": [0, 1.0, 0], "z": [0, 0, 1.0]}[axis]
    return np.asarray(cv2.Rodrigues(np.radians(deg) * np.array(v))[0])


def _pose(pat: Pattern, tilt_x: float, tilt_y: float, roll: float, dist: float) -> np.ndarray:
    nx, ny = pat.squares
    centre = np.array([(nx / 2 - 1) * pat.square, (ny / 2 - 1) * pat.square, 0.0])
    T = np.eye(4)
    T[:3, :3] = _rot("x", tilt_x) @ _rot("y", tilt_y) @ _rot("z", roll)
    T[:3, 3] = np.array([0.0, 0.0, dist]) - T[:3, :3] @ centre
    return T


class OpenCvCharuco:
    """OpenCV's own ChArUco path (tutorial): detectBoard, matchImagePoints, solvePnP."""

    def __init__(self, camera: Camera, pat: Pattern) -> None:
        self.camera = camera
        self.board = pat.charuco_board
        self.detector = cv2.aruco.CharucoDetector(self.board)
        self.shift = np.array([pat.square, pat.square, 0.0])

    def measure(self, gray: np.ndarray) -> np.ndarray | None:
        cc, ci, _mc, _mi = self.detector.detectBoard(gray)
        if cc is None or ci is None or len(cc) < 6:  # solvePnP ITERATIVE needs 6
            return None
        obj, img = self.board.matchImagePoints(cc, ci)
        obj = obj.reshape(-1, 3).astype(np.float64) - self.shift  # cableref's board frame
        ok, rvec, tvec = cv2.solvePnP(
            obj,
            img.reshape(-1, 2).astype(np.float64),
            self.camera.camera_matrix,
            self.camera.dist_coeffs,
            flags=cv2.SOLVEPNP_ITERATIVE,
        )
        if not ok:
            return None
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.reshape(3)
        return T


class CablerefCharuco:
    def __init__(self, camera: Camera, pat: Pattern) -> None:
        # every frame from scratch, as OpenCV's path (no tracking, no region of interest)
        self.sensor = PoseSensor(camera, pat, tracking=False, roi_tracking=False)

    def measure(self, gray: np.ndarray) -> np.ndarray | None:
        m = self.sensor.measure(gray)
        return None if m is None else np.asarray(m.T_cw)


def _errors(T: np.ndarray, T_true: np.ndarray) -> tuple[np.ndarray, float]:
    dR = T[:3, :3] @ T_true[:3, :3].T
    return (T[:3, 3] - T_true[:3, 3]) * 1000.0, float(
        np.degrees(np.linalg.norm(cv2.Rodrigues(dR)[0]))
    )


def run_case(cam_name: str, spec: str, frames: int, seed: int) -> list[dict[str, Any]]:
    cam, sim = _camera(cam_name)
    pat = Pattern.parse(spec)
    rng = np.random.default_rng(seed)
    fixed = _pose(pat, 8.0, -5.0, 3.0, 0.5)
    scenes: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {"fixed": [], "random": []}
    for _ in range(frames):
        img = render(pat, cam, fixed, rng=rng, texels_per_square=24, **sim)
        scenes["fixed"].append((img, fixed))
    for _ in range(frames):
        T = _pose(
            pat,
            float(rng.uniform(-25, 25)),
            float(rng.uniform(-25, 25)),
            float(rng.uniform(-180, 180)),
            float(rng.uniform(0.4, 0.6)),
        )
        scenes["random"].append((render(pat, cam, T, rng=rng, texels_per_square=24, **sim), T))
    rows = []
    for method, make in (("cableref", CablerefCharuco), ("opencv", OpenCvCharuco)):
        for scene, items in scenes.items():
            meter = make(cam, pat)
            dts, angs, poses = [], [], []
            found = wrong = 0
            t0 = time.perf_counter()
            for img, T_true in items:
                T = meter.measure(img)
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
            ms = (time.perf_counter() - t0) / len(items) * 1000.0
            row: dict[str, Any] = {
                "camera": cam_name,
                "board": spec,
                "method": method,
                "poses": scene,
                "frames": len(items),
                "found": found,
                "wrong": wrong,
                "ms_per_frame": ms,
            }
            if dts:
                d = np.array(dts)
                row["rms_mm"] = float(np.sqrt(np.mean(np.max(np.abs(d), axis=1) ** 2)))
                row["rms_deg"] = float(np.sqrt(np.mean(np.square(angs))))
                if scene == "fixed" and len(poses) > 2:
                    p = np.array(poses)
                    row["std_mm"] = float(np.mean(np.std(p[:, :3], axis=0)))
                    row["std_deg"] = float(np.degrees(np.mean(np.std(p[:, 3:], axis=0))))
            rows.append(row)
    return rows


def _num(row: dict[str, Any], key: str, digits: int) -> str:
    return f"{row[key]:.{digits}f}" if key in row else ""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--boards", default=BOARDS)
    ap.add_argument("--cameras", default="default,paper")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    for cam_name in args.cameras.split(","):
        for spec in args.boards.split(","):
            rows += run_case(cam_name, spec, args.frames, args.seed)
    print(
        "| camera | board | method | poses | found | wrong | RMS mm | RMS deg | std mm | std deg |"
        "\n|---|---|---|---|---|---|---|---|---|---|",
        file=sys.stderr,
    )
    for r in rows:
        print(
            f"| {r['camera']} | {r['board']} | {r['method']} | {r['poses']} | "
            f"{r['found']}/{r['frames']} | {r['wrong']} | {_num(r, 'rms_mm', 3)} | "
            f"{_num(r, 'rms_deg', 4)} | {_num(r, 'std_mm', 3)} | {_num(r, 'std_deg', 4)} |",
            file=sys.stderr,
        )
    print(json.dumps({"frames": args.frames, "seed": args.seed, "rows": rows}))


if __name__ == "__main__":
    main()
