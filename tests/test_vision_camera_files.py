"""Camera files of other tools: ROS camera_info, OpenCV's samples, Kalibr, malformed files."""

from __future__ import annotations

import gzip
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from _vision_common import CHARUCO, CHESS
from cableref.base.errors import ConfigError
from cableref.vision import Camera
from cableref.vision.camera_files import ros_yaml_text, square_mm, write_camera_file

FILES = Path(__file__).resolve().parent / "data" / "camera-files"


def test_ros_plumb_bob() -> None:
    cam = Camera.from_file(FILES / "ros_plumb_bob.yaml")
    assert cam.image_size == (640, 480)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (430.21554, 430.53169, 306.6396, 227.22819)
    assert cam.dist_coeffs.tolist() == [-0.337317, 0.093317, 0.001, -0.000208, 0.0]


def test_ros_rational_polynomial() -> None:
    cam = Camera.from_file(FILES / "ros_rational_polynomial.yaml")
    assert cam.image_size == (1280, 720) and cam.fx == 912.7
    # "2e-04" is a string to a YAML 1.1 reader: it must still come out as the number
    assert cam.dist_coeffs.tolist() == [0.21, -0.14, 2e-4, -3e-4, -0.023, 0.56, -0.2, -0.081]


def test_ros_equidistant_is_refused_clearly() -> None:
    with pytest.raises(ConfigError) as err:
        Camera.from_file(FILES / "ros_equidistant.yaml")
    msg = str(err.value)
    assert "ROS camera_info YAML" in msg and "'equidistant'" in msg and "fisheye" in msg


def test_kalibr_camchain_is_named() -> None:
    with pytest.raises(ConfigError, match="this looks like a Kalibr camchain .*not supported"):
        Camera.from_file(FILES / "kalibr-camchain.yaml")


def test_opencv_sample_square_size_units() -> None:
    """calibration.cpp writes square_size in the unit it was given: mm here, m in OpenCV's own
    left_intrinsics.yml. Both are a 25 mm board (issue 14: not chessboard:9x6:25000)."""
    mm = Camera.from_file(FILES / "opencv_sample_mm.yml")
    m = Camera.from_file(CHESS / "left_intrinsics.yml")
    assert mm.pattern == m.pattern == "chessboard:9x6:25"
    assert np.array_equal(mm.camera_matrix, m.camera_matrix)
    assert square_mm(50.0) == 50.0 and square_mm(0.0261) == pytest.approx(26.1)
    assert square_mm(1.0) is None  # calibration.cpp's default: unit unknown, not recorded


def test_opencv_tutorial_fisheye_is_refused() -> None:
    with pytest.raises(ConfigError, match="OpenCV calibration file: fisheye_model"):
        Camera.from_file(FILES / "opencv_tutorial_fisheye.yml")


def test_opencv_xml_json_and_gzip(tmp_path: Path) -> None:
    ref = Camera.from_file(CHARUCO / "tutorial_camera_charuco.yml")
    for name in ("cam.xml", "cam.json", "cam.yml.gz"):
        fs = cv2.FileStorage(str(tmp_path / name), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", 640)
        fs.write("image_height", 480)
        fs.write("camera_matrix", ref.camera_matrix)
        fs.write("distortion_coefficients", ref.dist_coeffs.reshape(1, -1))
        fs.release()
        cam = Camera.from_file(tmp_path / name)
        assert np.array_equal(cam.camera_matrix, ref.camera_matrix), name
        assert np.array_equal(cam.dist_coeffs, ref.dist_coeffs), name


@pytest.mark.parametrize("source", ["ros_plumb_bob.yaml", "ros_rational_polynomial.yaml"])
def test_ros_round_trip(tmp_path: Path, source: str) -> None:
    cam = Camera.from_file(FILES / source)
    out = tmp_path / "camera.yaml"
    assert write_camera_file(cam, out) == "ROS camera_info YAML"
    back = Camera.from_file(out)
    assert np.array_equal(back.camera_matrix, cam.camera_matrix)
    assert np.array_equal(back.dist_coeffs, cam.dist_coeffs)
    assert back.image_size == cam.image_size
    # what ROS's own (yaml-cpp / PyYAML) readers get: plain numbers, the model named
    d = yaml.safe_load(out.read_text())
    assert all(isinstance(v, float) for v in d["distortion_coefficients"]["data"])
    assert d["distortion_model"] == ("plumb_bob" if "plumb" in source else "rational_polynomial")
    assert len(d["projection_matrix"]["data"]) == 12


def test_calibration_round_trip_through_ros(tmp_path: Path) -> None:
    cam = Camera.from_file(CHESS / "left_intrinsics.yml")
    (tmp_path / "c.yaml").write_text(ros_yaml_text(cam, "left"))
    back = Camera.from_file(tmp_path / "c.yaml")
    assert np.array_equal(back.camera_matrix, cam.camera_matrix)
    assert np.array_equal(back.dist_coeffs, cam.dist_coeffs)


def test_ros_cannot_hold_thin_prism(tmp_path: Path) -> None:
    cam = Camera(np.diag([500.0, 500.0, 1.0]), np.zeros(12), (640, 480))
    with pytest.raises(ConfigError, match="no model with 12 coefficients"):
        write_camera_file(cam, tmp_path / "c.yaml")


ROS_OK = (FILES / "ros_plumb_bob.yaml").read_text()


def _edit(old: str, new: str) -> str:
    assert old in ROS_OK
    return ROS_OK.replace(old, new)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        # issue 14: a camera_matrix without OpenCV's dt made FileNode.mat() assert
        (_edit("  rows: 3\n  cols: 3\n  data: [ 430", "  rows: 3\n  cols: 4\n  data: [ 430"),
         r"ROS camera_info YAML: camera_matrix: rows x cols is 3x4 = 12 but data has 9"),
        (_edit("image_width: 640\n", ""), r"ROS camera_info YAML: missing key 'image_width'"),
        (_edit("image_height: 480", "image_height: -480"), r"image_height: expected a positive"),
        (_edit("data: [-0.337317, 0.093317", "data: [-0.337317, abc"),
         r"distortion_coefficients.data\[1\]: expected a number, got 'abc'"),
        (_edit("data: [-0.337317, 0.093317, 0.001, -0.000208, 0.000000]", "data: [1, 2, 3]"),
         r"distortion_coefficients: rows x cols is 1x5 = 5 but data has 3"),
        (_edit("  cols: 5\n  data: [-0.337317, 0.093317, 0.001, -0.000208, 0.000000]",
               "  cols: 3\n  data: [1, 2, 3]"),
         r"distortion_coefficients: plumb_bob has 5 coefficients, got 3"),
        (_edit("plumb_bob", "pinhole_radtan"), r"distortion_model 'pinhole_radtan' is not supp"),
        (_edit("430.21554", "-430.21554"), r"camera_matrix: expected \[\[fx, 0, cx\]"),
        (_edit("camera_matrix:\n  rows: 3\n  cols: 3\n  data:", "camera_matrix: 5\n  dat:"),
         r"not valid YAML"),
        (_edit("camera_matrix:\n  rows: 3\n  cols: 3\n  data:", "camera_matrix:\n  dat:"),
         r"ROS camera_info YAML: camera_matrix: missing key 'data'"),
        (ROS_OK + "  - [1, 2\n", r"not valid YAML at line \d+"),
        ("", r"empty"),
        ("- 1\n- 2\n", r"a YAML list, not a mapping"),
        ("foo: 1\nbar: [2]\n", r"not a camera file cableref knows \(top-level keys: foo, bar\)"),
        ("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
         "   data: [1, 0, 0, 0, 1]\nimage_width: 4\nimage_height: 3\n",
         r"OpenCV calibration file: camera_matrix: rows x cols is 3x3 = 9 but data has 5"),
        ("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n"
         "   data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n",
         r"OpenCV calibration file: missing key 'image_width' and 'image_height'"),
    ],
)  # fmt: skip
def test_malformed_files_name_format_and_key(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "camera.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        Camera.from_file(p)


def test_malformed_toml_binary_and_gzip(tmp_path: Path) -> None:
    p = tmp_path / "camera.toml"
    p.write_text('image_size = [640, 480]\ncamera_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n'
                 'dist_coeffs = ["a"]\n')  # fmt: skip
    with pytest.raises(ConfigError, match="dist_coeffs: not a list of numbers"):
        Camera.from_file(p)
    p.write_text("image_size = 5\ncamera_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n")
    with pytest.raises(ConfigError, match="image_size: expected"):
        Camera.from_file(p)
    b = tmp_path / "camera.yml"
    b.write_bytes(b"\x00\xff\xfe binary")
    with pytest.raises(ConfigError, match="not a text file"):
        Camera.from_file(b)
    g = tmp_path / "camera.yml.gz"
    g.write_bytes(gzip.compress(b"x")[:-6])
    with pytest.raises(ConfigError, match="broken gzip"):
        Camera.from_file(g)
    x = tmp_path / "camera.xml"
    x.write_text("<?xml version='1.0'?><opencv_storage><camera_matrix>")
    with pytest.raises(ConfigError, match="camera.xml: "):
        Camera.from_file(x)


@pytest.mark.cli
def test_cli_names_the_format_without_traceback(tmp_path: Path) -> None:
    """issue 14: `cableref pose --camera` on a bad file: one line, exit 2, no OpenCV text."""
    p = tmp_path / "camera.yaml"
    p.write_text(_edit("  rows: 3\n  cols: 3\n  data: [ 430", "  rows: 3\n  cols: 3\n  data: [ x"))
    r = subprocess.run(
        [sys.executable, "-m", "cableref", "pose", str(CHESS / "left01.jpg"), "--camera", str(p),
         "--pattern", "chessboard:9x6:25"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    text = " ".join(r.stderr.split())  # rich wraps the line at the terminal width
    assert "ROS camera_info YAML: camera_matrix.data[0]: expected a number" in text
    assert "Traceback" not in r.stderr and "-215" not in r.stderr
