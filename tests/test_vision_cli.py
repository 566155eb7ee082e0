"""``cableref calibrate`` and ``cableref pose`` through the real entry point (subprocess)."""

from __future__ import annotations

import glob
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from _vision_common import CHESS, board_pose, pose_error
from cableref.sim.render import render
from cableref.vision import Camera, Pattern

pytestmark = pytest.mark.cli

REPO = Path(__file__).resolve().parents[1]


def run(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    # the installed package (README test line), never the source tree: it has no _core there
    return subprocess.run(
        [sys.executable, "-m", "cableref", *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        cwd=REPO,
    )


def test_calibrate_cli_json_and_file(tmp_path: Path) -> None:
    views = sorted(glob.glob(str(CHESS / "left*.jpg")))[:6]
    out = tmp_path / "camera.toml"
    plot = tmp_path / "cal.png"
    r = run("calibrate", *views, "--pattern", "chessboard:9x6:25", "-o", str(out), "--json",
            "--fix-aspect-ratio", "--plot", str(plot))  # fmt: skip
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)  # exactly one JSON object
    for key in (
        "image_size",
        "camera_matrix",
        "dist_coeffs",
        "rms_px",
        "per_view_rms_px",
        "pattern",
    ):
        assert key in d
    assert d["image_size"] == [640, 480] and len(d["dist_coeffs"]) == 5
    assert d["outliers"] == {"left02.jpg": d["outliers"]["left02.jpg"]}
    cam = Camera.from_file(out)
    assert np.allclose(cam.camera_matrix, d["camera_matrix"]) and cam.rms_px == d["rms_px"]
    assert plot.exists()


@pytest.mark.slow
def test_pose_cli(tmp_path: Path) -> None:
    cam = Camera(
        camera_matrix=[[800.0, 0, 320.0], [0, 800.0, 240.0], [0, 0, 1]],
        dist_coeffs=[-0.05, 0, 0, 0, 0],
        image_size=(640, 480),
    )
    cam_file = tmp_path / "camera.toml"
    cam.to_toml(cam_file)
    pat = Pattern.parse("chessboard:9x6:20")
    T = board_pose(10, 20, 180, 0.45, np.array([4 * pat.square, 2.5 * pat.square, 0]))
    board = tmp_path / "board.png"
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(board), render(pat, cam, T, blur_px=0.6))
    cv2.imwrite(str(blank), np.full((480, 640), 140, np.uint8))
    r = run("pose", str(board), str(blank), "--camera", str(cam_file), "--pattern", str(pat),
            "--json")  # fmt: skip
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    first, second = d["images"]
    assert first["found"] is True and second["found"] is False
    dt, ang = pose_error(np.array(first["T_cw"]), T)
    assert dt < 0.2 and ang < 0.1
    assert first["reprojection_rms_px"] < 0.3
    # plain output works too; bad input: one clear line and exit code 2
    assert run("pose", str(blank), "--camera", str(cam_file), "--pattern", str(pat)).returncode == 0
    bad = run("pose", str(board), "--camera", str(cam_file), "--pattern", "chessboard:9x6:2O")
    assert bad.returncode == 2 and "chessboard:9x6:2O" in bad.stderr
    assert "Traceback" not in bad.stderr
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((240, 320), np.uint8))
    wrong = run("pose", str(small), "--camera", str(cam_file), "--pattern", str(pat))
    assert wrong.returncode == 2 and "320x240" in wrong.stderr and "Traceback" not in wrong.stderr
    notimg = run("pose", str(cam_file), "--camera", str(cam_file), "--pattern", str(pat))
    assert notimg.returncode == 2 and "not an image" in notimg.stderr
