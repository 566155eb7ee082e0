"""FolderSource, VideoCaptureSource (on a video file and on the loopback MJPEG URL), open_source."""

from __future__ import annotations

import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from _camera_fakes import read_seq, seq_image
from cableref.base.errors import CameraError
from cableref.camera import (
    EndOfStream,
    FolderSource,
    MjpegServer,
    MjpegSource,
    VideoCaptureSource,
    open_source,
)


def _write_session(folder: Path, n: int, ext: str = "png") -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(1, n + 1):  # unpadded names: natural order must still be 1, 2, ..., 10, 11
        assert cv2.imwrite(str(folder / f"frame{i}.{ext}"), seq_image(i))


def test_folder_source_replays_in_order_then_ends(tmp_path: Path) -> None:
    _write_session(tmp_path / "rec", 12)
    with FolderSource(str(tmp_path / "rec" / "*.png")) as src:
        assert len(src) == 12
        frames = [src.latest(timeout=0.0) for _ in range(12)]
        assert [read_seq(f.image) for f in frames] == list(range(1, 13))
        assert [f.seq for f in frames] == list(range(1, 13))
        assert frames[0].jpeg is None
        with pytest.raises(EndOfStream, match="end of recording after 12 frames"):
            src.latest(timeout=1.0)
        assert isinstance(EndOfStream("x"), CameraError)
        assert src.stats()["frames"] == 12


def test_folder_source_loops_with_increasing_seq(tmp_path: Path) -> None:
    _write_session(tmp_path, 3, "jpg")
    with FolderSource(tmp_path, loop=True) as src:  # a directory works too
        frames = [src.latest() for _ in range(7)]
    assert [read_seq(f.image) for f in frames] == [1, 2, 3, 1, 2, 3, 1]
    assert [f.seq for f in frames] == list(range(1, 8))
    assert frames[0].jpeg is not None and frames[0].jpeg[:2] == b"\xff\xd8"
    assert src.stats()["loops"] == 2
    with pytest.raises(CameraError, match="closed"):
        src.latest()


def test_folder_source_errors(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match=r"no image files match .*nothing-\*\.png"):
        FolderSource(str(tmp_path / "nothing-*.png"))
    (tmp_path / "a1.png").write_bytes(cv2.imencode(".png", seq_image(1))[1].tobytes())
    (tmp_path / "a2.png").write_text("this is not an image")
    src = FolderSource(str(tmp_path / "a*.png"))
    assert read_seq(src.latest().image) == 1
    with pytest.raises(CameraError, match=r"a2\.png.*not a decodable image"):
        src.latest()


def _has_ffmpeg() -> bool:
    info = cv2.getBuildInformation()
    return any("FFMPEG" in line and "YES" in line for line in info.splitlines())


needs_ffmpeg = pytest.mark.skipif(
    not _has_ffmpeg(), reason="OpenCV was built without the FFmpeg video backend"
)


@needs_ffmpeg
def test_video_capture_source_on_a_file_loops(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 100.0, (320, 240))
    assert writer.isOpened()
    for i in range(1, 21):
        writer.write(seq_image(i))
    writer.release()
    with VideoCaptureSource(str(path), timeout=2.0) as cam:
        seqs = []
        deadline = time.monotonic() + 5.0
        while time.monotonic() < deadline and len(seqs) < 40:
            frame = cam.latest(timeout=2.0)
            assert frame.image.shape == (240, 320, 3)
            seqs.append(read_seq(frame.image))
        stats = cam.stats()
    assert all(1 <= s <= 20 for s in seqs)
    assert any(b < a for a, b in zip(seqs, seqs[1:], strict=False)), "the file did not loop"
    assert stats["reopens"] >= 1
    assert 50.0 < stats["fps"] < 150.0  # paced at the file's 100 fps


@needs_ffmpeg
def test_video_capture_source_on_loopback_mjpeg_and_reopen() -> None:
    srv = MjpegServer(seq_image, fps=30.0).start()
    try:
        with VideoCaptureSource(srv.url, timeout=2.0) as cam:
            first = cam.latest(timeout=5.0)
            assert first.image.shape == (240, 320, 3)
            time.sleep(0.5)  # a slow consumer: the grab thread keeps reading
            frame = cam.latest(timeout=2.0)
            assert srv.stats()["frames"] - read_seq(frame.image) <= 3
            srv.drop_clients()
            time.sleep(0.3)
            again = cam.latest(timeout=5.0)
            assert again.seq > frame.seq
            assert srv.stats()["clients_total"] >= 2
    finally:
        srv.stop()


def test_video_capture_source_errors(tmp_path: Path) -> None:
    with pytest.raises(CameraError, match="no such file"):
        VideoCaptureSource(str(tmp_path / "missing.avi"))
    with VideoCaptureSource("rtsp://admin:hunter2@127.0.0.1:9/x", timeout=0.5) as cam:
        assert "hunter2" not in repr(cam)
        with pytest.raises(CameraError) as info:
            cam.latest(timeout=0.3)
        assert "hunter2" not in str(info.value) and "hunter2" not in str(cam.stats())


def test_open_source_picks_the_right_class(tmp_path: Path) -> None:
    _write_session(tmp_path, 2)
    src = open_source(str(tmp_path / "*.png"))
    assert isinstance(src, FolderSource)
    src.close()
    src = open_source(str(tmp_path))
    assert isinstance(src, FolderSource)
    src.close()
    with open_source("http://127.0.0.1:9/stream", timeout=0.5) as src:
        assert isinstance(src, MjpegSource)
    assert np.asarray(seq_image(1)).dtype == np.uint8


def test_probe_on_a_recorded_session(tmp_path: Path) -> None:
    from cableref.camera.probe import probe

    _write_session(tmp_path, 4)
    snap = tmp_path / "last.png"
    with FolderSource(str(tmp_path / "frame*.png")) as src:
        out = probe(src, seconds=2.0, snapshot=snap)
    assert out["frames"] == 4 and out["ended"] is True and out["timeouts"] == 0
    assert (out["width"], out["height"]) == (320, 240)
    assert read_seq(cv2.imread(str(snap))) == 4
    with pytest.raises(ValueError, match="--seconds"):  # an input error, not a device one
        probe(FolderSource(str(tmp_path / "frame*.png")), seconds=0.0)
