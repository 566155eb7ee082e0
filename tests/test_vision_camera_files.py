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
from cableref.vision.camera_ros import from_ros_ini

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


# ---- ROS files in every form ROS writes (issue 28) ------------------------------------------

ROS_FILES = FILES / "ros"


def test_ros_parsers_own_test_files() -> None:
    """camera_calibration_parsers' own INI test files and camera_info_manager's YAML, read as
    ROS's tests read them (camera mono_left, 640x480, 5 or 8 coefficients)."""
    five = Camera.from_file(ROS_FILES / "calib5.ini")
    eight = Camera.from_file(ROS_FILES / "calib8.ini")
    assert five.image_size == eight.image_size == (640, 480)
    assert (five.fx, five.fy, five.cx, five.cy) == (369.344588, 367.15433, 320.739078, 203.59245)
    assert five.dist_coeffs.tolist() == [0.189544, -0.018229, -0.00063, 0.000054, -0.000212]
    assert eight.dist_coeffs.size == 8 and eight.dist_coeffs[5] == 0.543582
    _, name = from_ros_ini((ROS_FILES / "calib5.ini").read_text(), Camera)
    assert name == "mono_left"
    yml = Camera.from_file(ROS_FILES / "test_calibration.yaml")
    assert yml.fx == 1168.68 and yml.dist_coeffs.tolist()[:2] == [-1.04482, 1.59252]


def _ost(name: str, k: str, d: str) -> str:
    """One camera of camera_calibration's ost.txt, in its layout ("%8f", blank lines)."""
    return (
        f"# oST version 5.0 parameters\n\n\n[image]\n\nwidth\n640\n\nheight\n480\n\n[{name}]\n\n"
        f"camera matrix\n{k}\n\ndistortion\n{d}\n\nrectification\n1.000000 0.000000 0.000000\n"
        "0.000000 1.000000 0.000000\n0.000000 0.000000 1.000000\n\nprojection\n"
        "534.141602 0.000000 318.174635 0.000000\n0.000000 535.602661 236.159328 0.000000\n"
        "0.000000 0.000000 1.000000 0.000000\n"
    )


K_OST = "542.780305 0.000000 320.435741\n0.000000 543.118664 236.983275\n0.000000 0.000000 1.000000"
D_OST = "-0.109533 0.148842 -0.000791 -0.002669 0.000000"


def test_ost_txt_mono_is_read_and_stereo_refused_by_name(tmp_path: Path) -> None:
    p = tmp_path / "ost.txt"
    p.write_text(_ost("narrow_stereo", K_OST, D_OST))
    cam = Camera.from_file(p)
    assert (cam.fx, cam.cy) == (542.780305, 236.983275) and cam.dist_coeffs[1] == 0.148842
    p.write_text(
        _ost("narrow_stereo/left", K_OST, D_OST) + _ost("narrow_stereo/right", K_OST, D_OST)
    )
    with pytest.raises(ConfigError, match=r"ROS camera_info INI: 2 cameras \(\[narrow_stereo/left\]"
                       r", \[narrow_stereo/right\]\): a stereo calibration"):  # fmt: skip
        Camera.from_file(p)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (("distortion\n", "distortion\n1 2 3\n"), r"\[mono_left\] distortion: expected 1 line"),
        (
            ("0.000054 -0.000212", "0.000054"),
            r"\[mono_left\] distortion: 4 coefficients; ROS's INI",
        ),
        (("projection\n", "projektion\n"), r"\[mono_left\]: missing key 'projection'"),
        (("[image]", "width\n5\n[image]"), r"line 1: 'width' before the first section"),
        (
            ("369.344588 0.000000", "369.344588"),
            r"\[mono_left\] camera matrix: line 1 has 2 numbers, not 3",
        ),
        (("\nwidth\n640", "\nwidth\nx640"), r"\[image\] width: expected a number, got 'x640'"),
        (("[image]\n\n#comment\nwidth\n640\n", "[image]\n"), r"\[image\]: missing key 'width'"),
    ],
)
def test_malformed_ini_names_section_and_key(
    tmp_path: Path, edit: tuple[str, str], match: str
) -> None:
    text = (ROS_FILES / "calib5.ini").read_text()
    assert edit[0] in text
    p = tmp_path / "camera.ini"
    p.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError, match="camera.ini: ROS camera_info INI: " + match):
        Camera.from_file(p)


def _ros2_line_reader(text: str) -> dict[str, list[list[float]]]:
    """How ROS 2's INI reader takes a file: keys alone on a line, a matrix row per line."""
    lines = [s.strip() for s in text.splitlines()]
    lines = [s for s in lines if s and not s.startswith(("#", ";"))]
    shapes = {"width": 1, "height": 1, "camera matrix": 3, "distortion": 1, "rectification": 3,
              "projection": 3}  # fmt: skip
    out = {}
    for key, n in shapes.items():
        i = lines.index(key)
        out[key] = [[float(v) for v in row.split()] for row in lines[i + 1 : i + 1 + n]]
    out["section"] = [[float(len(lines))]] if lines[0] == "[image]" else []
    return out


@pytest.mark.parametrize("source", ["ros_plumb_bob.yaml", "ros_rational_polynomial.yaml"])
def test_ini_written_as_ros_reads_it_and_back(tmp_path: Path, source: str) -> None:
    cam = Camera.from_file(FILES / source)
    out = tmp_path / "cam.ini"
    assert write_camera_file(cam, out, camera_name="head_camera") == "ROS camera_info INI"
    text = out.read_text()
    assert "[head_camera]" in text and text.count("[") == 2
    ros = _ros2_line_reader(text)
    assert ros["section"] and ros["width"] == [[cam.image_size[0]]]
    assert [len(r) for r in ros["camera matrix"]] == [3, 3, 3]
    assert [len(r) for r in ros["projection"]] == [4, 4, 4]
    assert np.array_equal(np.array(ros["camera matrix"]), cam.camera_matrix)
    assert ros["distortion"] == [cam.dist_coeffs.tolist()]  # one line: ROS reads only that one
    back, name = from_ros_ini(text, Camera)
    assert name == "head_camera" and back.image_size == cam.image_size
    assert np.array_equal(back.camera_matrix, cam.camera_matrix)
    assert np.array_equal(back.dist_coeffs, cam.dist_coeffs)


def test_camera_name_is_written_and_checked_as_camera_info_manager_does(tmp_path: Path) -> None:
    cam = Camera.from_file(FILES / "ros_plumb_bob.yaml")
    out = tmp_path / "c.yaml"
    write_camera_file(cam, out, camera_name="flea3_0123")
    assert yaml.safe_load(out.read_text())["camera_name"] == "flea3_0123"
    for bad in ("narrow_stereo/left", "my cam", "", "cam-1"):
        with pytest.raises(ConfigError, match="is not a ROS camera name .*camera_info_manager"):
            write_camera_file(cam, tmp_path / "d.ini", camera_name=bad)
    assert not (tmp_path / "d.ini").exists()
    write_camera_file(cam, tmp_path / "c.toml", camera_name="any thing")  # not a ROS file
    for suffix, extra in ((".json", "reads it, but does not write it"), (".csv", "")):
        with pytest.raises(
            ConfigError, match=rf"unknown camera file type '{suffix}' to write.*{extra}"
        ):
            write_camera_file(cam, tmp_path / f"c{suffix}")


# rostopic echo (ROS 1, genpy's printer): "header: " with a space, padded nsecs, quoted
# strings, flow lists, do_rectify: False, and "---" after every message
ROS1_ECHO = """header: 
  seq: 4479
  stamp: 
    secs: 1584868041
    nsecs:         0
  frame_id: "left_camera_optical_frame"
height: 376
width: 672
distortion_model: "plumb_bob"
D: [-0.1721, 0.0263, 0.0003, -0.0004, 0.0]
K: [263.76385498046875, 0.0, 343.8626708984375, 0.0, 263.7638549804687, 185.25424194335938, 0.0, 0.0, 1.0]
R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
P: [263.76385498046875, 0.0, 343.8626708984375, 0.0, 0.0, 263.7638549804687, 185.25424194335938, 0.0, 0.0, 0.0, 1.0, 0.0]
binning_x: 0
binning_y: 0
roi: 
  x_offset: 0
  y_offset: 0
  height: 0
  width: 0
  do_rectify: False
---
"""  # noqa: W291, E501


def _ros2_echo(d: list[float], flow: bool = False) -> str:
    """ros2 topic echo (rosidl_runtime_py's printer): block lists, unquoted strings."""
    k = [645.4923095703125, 0.0, 653.0325927734375, 0.0, 644.4183349609375, 352.2890930175781,
         0.0, 0.0, 1.0]  # fmt: skip

    def arr(name: str, v: list[float]) -> str:
        if flow:
            return f"{name}: [{', '.join(repr(x) for x in v)}]\n"
        return f"{name}:\n" + "".join(f"- {x!r}\n" for x in v)

    return (
        "header:\n  stamp:\n    sec: 1761121262\n    nanosec: 603631592\n"
        "  frame_id: camera_color_optical_frame\nheight: 720\nwidth: 1280\n"
        "distortion_model: plumb_bob\n" + arr("d", d) + arr("k", k)
        + arr("r", [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0])
        + arr("p", [*k[:3], 0.0, *k[3:6], 0.0, *k[6:], 0.0])
        + "binning_x: 0\nbinning_y: 0\nroi:\n  x_offset: 0\n  y_offset: 0\n  height: 0\n"
        "  width: 0\n  do_rectify: false\n---\n"
    )  # fmt: skip


D2 = [-0.05555006489157677, 0.06587371975183487, 5.665919161401689e-05, 0.0014403886161744595,
      -0.02127622440457344]  # fmt: skip


def test_camera_info_dumps_of_rostopic_and_ros2_topic_echo(tmp_path: Path) -> None:
    p = tmp_path / "info.yaml"
    p.write_text(ROS1_ECHO + ROS1_ECHO.replace("seq: 4479", "seq: 4480"))  # two messages
    one = Camera.from_file(p)
    assert one.image_size == (672, 376) and one.fx == 263.76385498046875
    assert one.dist_coeffs.tolist() == [-0.1721, 0.0263, 0.0003, -0.0004, 0.0]
    for flow in (False, True):
        p.write_text(_ros2_echo(D2, flow) * 3)
        two = Camera.from_file(p)
        assert two.image_size == (1280, 720) and two.dist_coeffs.tolist() == D2
        assert two.cy == 352.2890930175781
    # a SetCameraInfo request (rosservice call, or its echo) holds one under camera_info
    p.write_text(
        "camera_info:\n" + "".join("  " + ln + "\n" for ln in _ros2_echo(D2).splitlines()[:-1])
    )
    assert Camera.from_file(p).dist_coeffs.tolist() == D2


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (_ros2_echo(D2) + _ros2_echo([0.1, 0, 0, 0, 0]),
         r"message 2 of 2 describes another camera than message 1"),
        (_ros2_echo(D2).replace("d:\n" + "".join(f"- {x!r}\n" for x in D2),
                                "d: '<sequence type: double, length: 5>'\n"),
         r"ROS CameraInfo message: d: '<sequence type: double, length: 5>': the message was "
         r"printed without its arrays \(--no-arr"),
        (ROS1_ECHO.replace('"plumb_bob"', '"Inverse Brown Conrady"'),
         r"distortion_model 'Inverse Brown Conrady' \(a librealsense model name"),
        (ROS1_ECHO.replace('"plumb_bob"', "''").replace(
            "D: [-0.1721, 0.0263, 0.0003, -0.0004, 0.0]", "D: []"),
         r"distortion_model is empty: the publisher did not say"),
        (ROS1_ECHO + "foo: 1\n", r"2 YAML documents \('---' between them\), not all of them"),
    ],
)  # fmt: skip
def test_dumps_refused_by_name(tmp_path: Path, text: str, match: str) -> None:
    p = tmp_path / "info.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        Camera.from_file(p)


@pytest.mark.cli
def test_cli_refuses_a_bad_camera_name_before_calibrating(tmp_path: Path) -> None:
    views = [str(p) for p in sorted(CHESS.glob("left0*.jpg"))]
    out = tmp_path / "c.ini"
    r = subprocess.run(
        [sys.executable, "-m", "cableref", "calibrate", *views, "--pattern", "chessboard:9x6:25",
         "-o", str(out), "--camera-name", "left/cam"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "is not a ROS camera name" in " ".join(r.stderr.split())
    assert "Traceback" not in r.stderr and "calibrated" not in r.stdout
    assert not out.exists()


def test_camera_info_as_csv_of_rostopic_and_ros2_topic_echo(tmp_path: Path) -> None:
    k = [645.4923095703125, 0.0, 653.0325927734375, 0.0, 644.4183349609375, 352.2890930175781,
         0.0, 0.0, 1.0]  # fmt: skip
    r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    pr = [*k[:3], 0.0, *k[3:6], 0.0, *k[6:], 0.0]
    # rostopic echo -p: a header of field names, a row per message
    head = ["%time", "field.header.seq", "field.header.stamp", "field.header.frame_id",
            "field.height", "field.width", "field.distortion_model"]  # fmt: skip
    head += [f"field.D{i}" for i in range(5)] + [f"field.K{i}" for i in range(9)]
    head += [f"field.R{i}" for i in range(9)] + [f"field.P{i}" for i in range(12)]
    head += ["field.binning_x", "field.binning_y", "field.roi.x_offset", "field.roi.y_offset",
             "field.roi.height", "field.roi.width", "field.roi.do_rectify"]  # fmt: skip
    row = ["1761121262603631592", "7", "1761121262603631592", "camera_color_optical_frame",
           "720", "1280", "plumb_bob", *map(repr, D2 + k + r + pr), "0", "0", "0", "0", "0", "0",
           "False"]  # fmt: skip
    assert len(row) == len(head)
    p = tmp_path / "info.csv"
    p.write_text(",".join(head) + "\n" + ",".join(row) + "\n" + ",".join(row) + "\n")
    one = Camera.from_file(p)
    assert one.image_size == (1280, 720) and one.dist_coeffs.tolist() == D2 and one.fx == k[0]
    # ros2 topic echo --csv: the values alone, in the message's order (sec, nanosec, ...)
    ros2 = ["1761121262", "603631592", *row[3:]]
    (tmp_path / "info.txt").write_text(",".join(ros2) + "\n")
    two = Camera.from_file(tmp_path / "info.txt")
    assert two.image_size == (1280, 720) and two.dist_coeffs.tolist() == D2 and two.cy == k[5]
    other = ros2.copy()
    other[6] = "0.5"
    (tmp_path / "info.txt").write_text(",".join(ros2) + "\n" + ",".join(other) + "\n")
    with pytest.raises(ConfigError, match="ROS CameraInfo CSV: 2 messages of different cameras"):
        Camera.from_file(tmp_path / "info.txt")


def test_ros_recordings_and_archives_are_refused_by_name(tmp_path: Path) -> None:
    import io
    import tarfile

    bag = tmp_path / "run.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 8)
    with pytest.raises(ConfigError, match=r"run.bag: a ROS 1 bag, not a camera file; print its "
                       r"CameraInfo with rostopic echo -b FILE"):  # fmt: skip
        Camera.from_file(bag)
    db3 = tmp_path / "run_0.db3"
    db3.write_bytes(b"SQLite format 3\x00" + bytes(100))
    with pytest.raises(ConfigError, match="a ROS 2 bag, not a camera file; .*ros2 bag play"):
        Camera.from_file(db3)
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        data = (FILES / "ros_plumb_bob.yaml").read_bytes()
        info = tarfile.TarInfo("ost.yaml")
        info.size = len(data)
        tar.addfile(info, io.BytesIO(data))
    arch = tmp_path / "calibrationdata.gz"  # named neither .tar.gz nor .tgz: found by content
    arch.write_bytes(buf.getvalue())
    with pytest.raises(ConfigError, match=r"an archive \(camera_calibration's calibrationdata"):
        Camera.from_file(arch)
