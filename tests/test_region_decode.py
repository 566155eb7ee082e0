"""Region decodes: libjpeg-turbo's partial decompression against OpenCV's whole decode, frames that
hold only a region, the tracker reading it, and MjpegSource following the tracker's hint."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from _camera_fakes import ScriptedServer, part, wait_until
from cableref import _core
from cableref.base.errors import CameraError, InputError
from cableref.camera import Frame, MjpegServer, MjpegSource
from cableref.sim.render import render
from cableref.vision import Camera, Pattern, PoseSensor

pytestmark = pytest.mark.skipif(
    not _core.JPEG_REGION_DECODE, reason="built without libjpeg-turbo (decodes frames whole)"
)

CAM = Camera(
    camera_matrix=[[1000.0, 0, 639.5], [0, 1000.0, 359.5], [0, 0, 1]],
    dist_coeffs=[-0.1, 0.05, 0, 0, 0],
    image_size=(1280, 720),
)
PAT = Pattern.parse("chessboard:9x6:26.1")


def board_jpeg(i: int, seed: int = 0, quality: int = 90) -> bytes:
    """A rendered 1280 x 720 view of the board at 0.5 m, drifting by ``i`` steps of 0.2 mm."""
    rng = np.random.default_rng(seed + i)
    centre = np.array([4 * PAT.square, 2.5 * PAT.square, 0.0])
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.radians([15.0, -10.0, 170.0]))[0]
    T[:3, 3] = np.array([0.0002 * i, 0.0, 0.5]) - T[:3, :3] @ centre
    img = render(PAT, CAM, T, blur_px=0.8, noise_std=2.0, rng=rng)
    return cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, quality])[1].tobytes()


def whole(jpeg: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)


@pytest.fixture(scope="module")
def jpegs() -> list[bytes]:
    return [board_jpeg(i) for i in range(6)]


@pytest.mark.parametrize(
    "rect", [(370, 144, 900, 560), (0, 0, 1280, 720), (1, 700, 9, 720), (1270, 3, 1280, 4)]
)
def test_region_equals_opencv_whole_decode(jpegs: list[bytes], rect: tuple[int, ...]) -> None:
    ref = whole(jpegs[0])
    band, (x0, y0, x1, y1), size = _core.decode_gray_region(jpegs[0], rect)  # type: ignore[arg-type]
    assert size == (1280, 720) and band.shape == (y1 - y0, 1280)
    # rows exactly, columns widened to whole iMCUs (16 px for OpenCV's 4:2:0)
    assert (y0, y1) == (rect[1], rect[3])
    assert x0 <= rect[0] and x1 >= rect[2] and x0 % 8 == 0
    assert np.array_equal(band[:, x0:x1], ref[y0:y1, x0:x1])


def test_rectangles_are_clipped_and_bad_input_named(jpegs: list[bytes]) -> None:
    band, rect, _ = _core.decode_gray_region(jpegs[0], (-50, -50, 5000, 5000))
    assert rect == (0, 0, 1280, 720) and np.array_equal(band, whole(jpegs[0]))
    with pytest.raises(InputError, match=r"rect: .* holds no pixel"):
        _core.decode_gray_region(jpegs[0], (2000, 0, 3000, 10))
    with pytest.raises(InputError, match=r"rect: .* holds no pixel"):
        _core.decode_gray_region(jpegs[0], (100, 100, 100, 200))
    with pytest.raises(InputError, match=r"jpeg: not decodable \(Not a JPEG file"):
        _core.decode_gray_region(b"\x89PNG\r\n\x1a\n" + bytes(100), (0, 0, 10, 10))
    with pytest.raises(InputError, match=r"jpeg: not decodable"):
        _core.decode_gray_region(jpegs[0][:300], (0, 0, 10, 10))  # the header cut


def test_frame_of_a_region_reads_it_and_decodes_the_rest_when_asked(jpegs: list[bytes]) -> None:
    ref = whole(jpegs[1])
    band, rect, size = _core.decode_gray_region(jpegs[1], (400, 200, 800, 500))
    f = Frame.from_jpeg_region(band, rect, size, jpegs[1], seq=7, received=1.0)
    assert (f.width, f.height, f.region) == (1280, 720, rect)
    inside, origin = f.gray_within((420, 210, 700, 480))
    assert origin == (420, 210) and np.array_equal(inside, ref[210:480, 420:700])
    assert np.shares_memory(inside, band)  # read from the region, nothing decoded
    outside, origin = f.gray_within((100, 100, 700, 480))  # beyond the region: decoded whole
    assert origin == (100, 100) and np.array_equal(outside, ref[100:480, 100:700])
    assert np.array_equal(f.gray, ref)
    assert f.image.shape == (720, 1280, 3)
    with pytest.raises(CameraError, match="do not fit"):
        Frame.from_jpeg_region(band, (0, 0, 2000, 300), size, jpegs[1], 1, 0.0)
    with pytest.raises(CameraError, match="do not fit"):
        Frame.from_jpeg_region(band[:10], rect, size, jpegs[1], 1, 0.0)


def test_tracker_on_region_frames_gives_the_poses_of_whole_frames(jpegs: list[bytes]) -> None:
    on_whole, on_region = PoseSensor(CAM, PAT), PoseSensor(CAM, PAT)
    for k, jpeg in enumerate(jpegs):
        a = on_whole.measure(whole(jpeg))
        hint = on_region.region_hint()
        if hint is None:
            frame = Frame.from_jpeg_gray(whole(jpeg), jpeg, k, 0.0)
        else:
            assert (hint[2] - hint[0]) * (hint[3] - hint[1]) < 0.5 * 1280 * 720
            band, rect, size = _core.decode_gray_region(jpeg, hint)
            frame = Frame.from_jpeg_region(band, rect, size, jpeg, k, 0.0)
        b = on_region.measure(frame)
        assert a is not None and b is not None
        # the same pixels; cornerSubPix's float32 coordinates round differently in the part
        assert np.abs(a.T_cw[:3, 3] - b.T_cw[:3, 3]).max() < 1e-6  # m: 0.001 mm
        assert np.abs(a.T_cw[:3, :3] - b.T_cw[:3, :3]).max() < 1e-6  # 6e-5 deg
        if k > 0:
            assert not frame._gray, "the tracked frame was decoded whole"
    assert on_region.tracked_frames == on_whole.tracked_frames == len(jpegs) - 1


def test_a_board_that_left_the_region_is_found_in_the_whole_frame(jpegs: list[bytes]) -> None:
    s = PoseSensor(CAM, PAT)
    assert s.measure(whole(jpegs[0])) is not None
    hint = s.region_hint()
    assert hint is not None
    # a frame decoded around somewhere else (a stale hint): the sensor decodes it whole
    band, rect, size = _core.decode_gray_region(jpegs[1], (0, 0, 200, 150))
    m = s.measure(Frame.from_jpeg_region(band, rect, size, jpegs[1], 1, 0.0))
    assert m is not None and s.tracked_frames == 1


def test_mjpeg_source_decodes_the_hinted_region() -> None:
    frames = [board_jpeg(i, seed=5) for i in range(4)]
    with MjpegServer(lambda seq: frames[seq % 4], fps=60.0) as srv:
        with MjpegSource(srv.url) as src:
            first = src.latest(5.0)
            assert first.region is None and src.stats()["region_frames"] == 0
            src.set_region_hint((400, 200, 800, 500))
            f = src.latest(5.0)
            f = src.latest(5.0)  # decoded after the hint
            assert f.region is not None and f.region[1::2] == (200, 500)
            assert src.stats()["region_frames"] >= 1
            assert np.array_equal(f.gray, whole(f.jpeg or b""))
            src.set_region_hint(None)
            src.latest(5.0)
            assert src.latest(5.0).region is None
        with MjpegSource(srv.url, region_decode=False) as src:
            src.set_region_hint((400, 200, 800, 500))
            src.latest(5.0)
            assert src.latest(5.0).region is None and src.stats()["region_frames"] == 0


def test_corrupt_part_under_a_hint_is_dropped_and_the_next_passes() -> None:
    good = board_jpeg(0, seed=9)
    bad = b"\xff\xd8\xff\xe0" + bytes(200) + b"\xff\xd9"  # a JPEG's markers, no image

    def script(conn, index, stop):  # type: ignore[no-untyped-def]
        conn.sendall(
            b"HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary=frame\r\n\r\n"
        )
        while not stop.is_set():
            for body in (good, bad):
                conn.sendall(part(body))
                time.sleep(0.02)

    with ScriptedServer(script) as srv:
        with MjpegSource(srv.url) as src:
            src.set_region_hint((400, 200, 800, 500))
            wait_until(lambda: src.stats()["dropped_parts"] >= 2, 5.0)
            f = src.latest(5.0)
            assert f.width == 1280 and src.stats()["region_frames"] >= 1


def test_measure_window_passes_the_trackers_hint_to_the_camera() -> None:
    from cableref.base.clock import RealClock
    from cableref.procedure.measure import measure_window
    from cableref.ui.live import WatchedSensor

    frames = [board_jpeg(i, seed=3) for i in range(4)]
    seen: list[object] = []
    with MjpegServer(lambda seq: frames[seq % 4], fps=60.0) as srv:
        with MjpegSource(srv.url) as src:
            src.latest(5.0)
            sensor = WatchedSensor(PoseSensor(CAM, PAT), seen.append)  # as the live view wraps it
            m = measure_window(
                src,
                sensor,
                RealClock(),
                window_s=0.6,
                mounting="camera_fixed",
                max_reprojection_px=2.0,
            )
            assert m.estimate.n_frames >= 10 and len(seen) == m.estimate.n_total
            assert sensor.region_hint() == sensor.inner.region_hint() is not None
            assert src.stats()["region_frames"] >= 5  # the tracked frames came decoded alone
            assert sensor.inner.tracked_frames >= m.estimate.n_total - 2


@pytest.mark.parametrize(
    "params",
    [
        [cv2.IMWRITE_JPEG_PROGRESSIVE, 1],
        [cv2.IMWRITE_JPEG_RST_INTERVAL, 4],
        [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444],
        "grey",
    ],
    ids=["progressive", "restart-markers", "4:4:4", "grey"],
)
def test_other_jpeg_kinds_decode_the_same(params: object) -> None:
    img = cv2.imdecode(np.frombuffer(board_jpeg(2), np.uint8), cv2.IMREAD_COLOR)
    if params == "grey":
        jpeg = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))[1].tobytes()
    else:
        jpeg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90, *params])[1].tobytes()  # type: ignore[misc]
    band, (x0, y0, x1, y1), _ = _core.decode_gray_region(jpeg, (333, 77, 901, 611))
    assert np.array_equal(band[:, x0:x1], whole(jpeg)[y0:y1, x0:x1])


def test_a_frame_whose_rest_does_not_decode_is_a_missing_frame(jpegs: list[bytes]) -> None:
    s = PoseSensor(CAM, PAT)
    band, rect, size = _core.decode_gray_region(jpegs[0], (0, 0, 64, 64))  # no board in there
    broken = Frame.from_jpeg_region(band, rect, size, b"\xff\xd8 not the rest \xff\xd9", 1, 0.0)
    with pytest.raises(CameraError, match="frame 1: not a decodable image"):
        _ = broken.gray
    assert s.measure(broken) is None
    assert s.last_reason is not None and s.last_reason.startswith("frame not decodable: frame 1")
    assert s.measure(whole(jpegs[0])) is not None  # and the next frame measures
