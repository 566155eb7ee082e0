"""Frame, FrameSource, the newest-frame slot, redaction and the multipart parser (no network)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from _camera_fakes import BOUNDARY, jpeg_of, part, read_seq, seq_image
from cableref.base.errors import CablerefError, CameraError
from cableref.camera import (
    FolderSource,
    Frame,
    FrameSource,
    MjpegSource,
    MultipartParser,
    NewestFrameSlot,
    VideoCaptureSource,
    decode_image,
    encode_jpeg,
    redact_text,
    redact_url,
)


def test_seq_image_roundtrip_through_jpeg() -> None:
    for seq in (0, 1, 255, 1234, 65535):
        assert read_seq(decode_image(jpeg_of(seq))) == seq


def test_frame_is_bgr_with_cached_gray() -> None:
    img = seq_image(7)
    f = Frame(img, 1, 0.5)
    assert f.width == 320 and f.height == 240
    g = f.gray
    assert g.shape == (240, 320) and g.dtype == np.uint8
    assert f.gray is g
    r = repr(Frame(img, 3, 1.0, jpeg=b"x" * 10))
    assert "<10 bytes>" in r and "seq=3" in r and "[" not in r


def test_frame_rejects_bad_images() -> None:
    with pytest.raises(CameraError, match=r"Frame.image"):
        Frame(np.zeros((4, 4), np.uint8), 1, 0.0)
    with pytest.raises(CameraError, match=r"Frame.image"):
        Frame(np.zeros((4, 4, 3), np.float32), 1, 0.0)  # type: ignore[arg-type]
    with pytest.raises(CameraError, match=r"Frame.image"):
        Frame([1, 2, 3], 1, 0.0)  # type: ignore[arg-type]
    # A device failure, not bad input: no `except ValueError` may swallow a lost camera.
    assert issubclass(CameraError, CablerefError) and not issubclass(CameraError, ValueError)


def test_a_gray_decoded_frame_decodes_its_colour_image_on_demand() -> None:
    import cv2

    from cableref.camera.base import decode_gray_image

    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 255, (48, 64, 3), dtype=np.uint8)
    jpeg = encode_jpeg(bgr)
    gray = decode_gray_image(jpeg, "test")
    f = Frame.from_jpeg_gray(gray, jpeg, 4, 1.0, captured=0.5)
    assert f.gray is gray and f.width == 64 and f.height == 48
    assert f._bgr == []  # nothing decoded in colour yet
    want = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(f.image, want) and f.image is f.image  # decoded once, then cached
    assert f.captured == 0.5 and f.jpeg == jpeg and f.seq == 4
    with pytest.raises(AttributeError, match="immutable"):
        f.seq = 5  # type: ignore[misc]
    with pytest.raises(CameraError, match="truncated JPEG"):
        decode_gray_image(jpeg[: len(jpeg) // 2], "part")
    with pytest.raises(CameraError, match="from_jpeg_gray"):
        Frame.from_jpeg_gray(bgr, jpeg, 1, 0.0)


def test_mjpeg_frames_are_gray_decoded_and_equal_to_a_full_decode() -> None:
    import cv2

    from cableref.camera.server import MjpegServer

    with MjpegServer(lambda seq: jpeg_of(seq), fps=50) as srv, MjpegSource(srv.url) as src:
        f = src.latest(5.0)
        assert f._bgr == [] and f.jpeg is not None  # the reader decoded the luma only
        want = cv2.imdecode(np.frombuffer(f.jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
        assert np.array_equal(f.gray, want)
        assert np.array_equal(f.image, cv2.imdecode(np.frombuffer(f.jpeg, np.uint8), 1))
        assert read_seq(f.image) >= 1


def test_frame_from_gray_keeps_gray() -> None:
    gray = np.arange(12, dtype=np.uint8).reshape(3, 4)
    f = Frame.from_gray(gray, 5, 2.0)
    assert f.image.shape == (3, 4, 3)
    assert f.gray is gray
    with pytest.raises(CameraError, match="from_gray"):
        Frame.from_gray(np.zeros((3, 4, 3), np.uint8), 1, 0.0)


def test_sources_satisfy_the_protocol() -> None:
    for cls in (MjpegSource, VideoCaptureSource, FolderSource):
        for name in ("latest", "stats", "close", "__enter__", "__exit__"):
            assert callable(getattr(cls, name))

    class Virtual:
        """What a simulated camera on a virtual clock looks like: no threads, no sleeping."""

        def __init__(self) -> None:
            self.t = 0.0
            self.seq = 0

        def latest(self, timeout: float = 5.0) -> Frame:
            self.t += 1 / 30
            self.seq += 1
            return Frame(seq_image(self.seq), self.seq, self.t)

        def stats(self) -> dict[str, float]:
            return {"fps": 30.0, "frames": self.seq}

        def close(self) -> None:
            pass

        def __enter__(self) -> Virtual:
            return self

        def __exit__(self, *exc: object) -> None:
            self.close()

    assert isinstance(Virtual(), FrameSource)


def test_decode_rejects_junk_and_truncated_jpeg() -> None:
    with pytest.raises(CameraError, match="not a decodable image"):
        decode_image(np.random.default_rng(1).bytes(5000), "part")
    data = jpeg_of(3)
    with pytest.raises(CameraError, match="truncated JPEG"):
        decode_image(data[: len(data) // 2], "part")
    assert decode_image(data + b"\r\n").shape == (240, 320, 3)
    assert len(encode_jpeg(np.zeros((8, 8), np.uint8))) > 100


def test_slot_newest_only_and_timeout() -> None:
    slot = NewestFrameSlot("test")
    img = seq_image(1)
    with pytest.raises(CameraError, match=r"test: no new frame within 0.05 s \(why\)"):
        slot.wait_newer(0.05, "why")
    for _ in range(5):
        slot.publish(img)
    f = slot.wait_newer(0.0)
    assert f.seq == 5
    with pytest.raises(CameraError, match="no new frame"):
        slot.wait_newer(0.0)
    assert slot.counters()["superseded"] == 4

    def later() -> None:
        time.sleep(0.05)
        slot.publish(img)

    t = threading.Thread(target=later)
    t.start()
    assert slot.wait_newer(2.0).seq == 6
    t.join(timeout=2.0)
    slot.fail(CameraError("boom"))
    with pytest.raises(CameraError, match="boom"):
        slot.wait_newer(1.0)
    with pytest.raises(CameraError, match="timeout"):
        slot.wait_newer(float("nan"))


def test_redact_url() -> None:
    assert redact_url("http://admin:s3cret@cam:8080/v?x=1") == "http://***@cam:8080/v?x=1"
    red = redact_url("http://cam/video.cgi?user=admin&pwd=s3cret&res=hd")
    assert "s3cret" not in red and "admin" not in red and "res=hd" in red
    assert redact_url("http://cam/stream") == "http://cam/stream"
    line = 'GET /v.cgi?user=admin&pwd=s3cret&res=hd "rtsp://a:s3cret@cam/x"'
    red = redact_text(line)
    assert "s3cret" not in red and "admin" not in red and "res=hd" in red and "***@cam" in red


# -- the multipart parser --------------------------------------------------------------------


def _feed_all(parser: MultipartParser, data: bytes, chunk: int) -> list[bytes]:
    out = []
    for i in range(0, len(data), chunk):
        out += [body for body, _ in parser.feed(data[i : i + chunk])]
    return out


@pytest.mark.parametrize("chunk", [1, 7, 100, 4096, 1 << 20])
@pytest.mark.parametrize("content_length", [True, False])
def test_parser_splits_parts_in_any_chunking(chunk: int, content_length: bool) -> None:
    bodies = [jpeg_of(i) for i in range(4)]
    stream = b"".join(part(b, content_length) for b in bodies) + b"--frame\r\n"
    parser = MultipartParser("frame", 1_000_000)
    got = _feed_all(parser, stream, chunk)
    assert got == bodies
    assert parser.dropped == 0


@pytest.mark.parametrize("boundary", ["--frame", "frame", None])
def test_parser_boundary_with_or_without_dashes_or_sniffed(boundary: str | None) -> None:
    bodies = [jpeg_of(i) for i in range(3)]
    stream = b"".join(part(b) for b in bodies) + b"--frame\r\n"
    parser = MultipartParser(boundary, 1_000_000)
    assert _feed_all(parser, stream, 333) == bodies
    assert parser.boundary == b"--" + BOUNDARY


def test_parser_skips_junk_oversize_and_truncated_parts() -> None:
    a, b, c = jpeg_of(1), jpeg_of(2), jpeg_of(3)
    junk = np.random.default_rng(2).bytes(50_000).replace(b"--frame", b"")
    stream = (
        junk
        + part(a)
        + junk  # junk between parts
        + part(b"x" * 10, length=1_000_000_000)  # claims 1 GB
        + junk
        + part(b[: len(b) // 2], length=len(b))  # truncated: the next part starts early
        + part(c)
        + b"--frame\r\n"
    )
    parser = MultipartParser("frame", 200_000)
    got = _feed_all(parser, stream, 4096)
    assert got == [a, c]
    assert parser.dropped == 2
    assert parser.junk_bytes >= len(junk)
    assert len(parser._buf) < 200_000


def test_parser_drops_oversize_part_without_length() -> None:
    big = b"\xff\xd8" + b"\x00" * 300_000
    ok = jpeg_of(9)
    stream = part(big, content_length=False) + part(ok, content_length=False) + b"--frame\r\n"
    parser = MultipartParser("frame", 100_000)
    peak = 0
    got = []
    for i in range(0, len(stream), 8192):
        got += [body for body, _ in parser.feed(stream[i : i + 8192])]
        peak = max(peak, len(parser._buf))
    assert got == [ok]
    assert parser.dropped == 1
    assert peak < 100_000 + 2 * 8192


def test_parser_reads_part_headers() -> None:
    stream = (
        b"--frame\r\nContent-Type: image/jpeg\r\nX-Timestamp: 12.5\r\n"
        b"Content-Length: 4\r\n\r\nabcd\r\n--frame\r\n"
    )
    out = MultipartParser("frame", 1000).feed(stream)
    assert out == [
        (b"abcd", {"content-type": "image/jpeg", "x-timestamp": "12.5", "content-length": "4"})
    ]


def test_peek_shows_the_newest_frame_without_taking_it() -> None:
    slot = NewestFrameSlot("test")
    assert slot.peek() is None
    f1 = slot.publish(seq_image(1))
    assert slot.peek() is f1
    assert slot.wait_newer(1.0) is f1  # peeking took nothing from the consumer
    f2 = slot.publish(seq_image(2))
    assert slot.peek() is f2 and slot.peek() is f2
    assert slot.wait_newer(1.0) is f2


def test_a_live_view_shows_the_cameras_newest_frame_while_the_loop_reads_none() -> None:
    from cableref.camera.server import MjpegServer
    from cableref.ui import LiveView

    with MjpegServer(lambda seq: jpeg_of(seq), fps=50) as srv, MjpegSource(srv.url) as src:
        taken = src.latest(5.0)  # the loop's last frame, before a move
        time.sleep(0.3)  # the move: the loop reads nothing, the camera goes on
        newest = src.peek()
        assert newest is not None and newest.seq > taken.seq
        view = LiveView()
        view._frame, view._peek = taken, src.peek
        view.viewer(+1)
        view._draw()
        _jpeg, drawn = view.image()
        assert drawn is not None and drawn[0] >= newest.seq  # the page shows the camera now
        after = src.latest(5.0)  # and the loop's next frame is not held back by the view
        assert after.seq >= newest.seq
