"""AdsLib's output kept off the terminal even when another thread's line lands inside one of
AdsLib's (it writes a line in pieces): the seen case of the PLC killed mid-move."""

from __future__ import annotations

import os

from cableref.plc.adslib_output import _Fd2Capture


def _pump(chunks: list[bytes]) -> bytes:
    r, w = os.pipe()
    out_r, out_w = os.pipe()
    for c in chunks:
        os.write(w, c)
    os.close(w)
    _Fd2Capture()._pump(r, out_w)  # reads to EOF, closes r
    os.close(out_w)
    got = b""
    while chunk := os.read(out_r, 65536):
        got += chunk
    os.close(out_r)
    return got


def test_adslib_lines_are_dropped_and_ours_pass() -> None:
    got = _pump([b"2026-12-20T09:00:14+0000 Warning: Socket(): connect failed\n", b"ours\n"])
    assert got == b"ours\n"


def test_a_line_spliced_after_adslibs_stamp_passes_and_adslibs_rest_is_dropped() -> None:
    got = _pump(
        [
            b"2026-12-20T09:00:14+0000 ",  # AdsLib's stamp ...
            b"camera http://x/stream.mjpg: the camera closed the stream\n",  # ... our line ...
            b"Error: read frame failed with error: Connection reset by peer\n",  # ... its rest
            b"error: the PLC link is lost\n",
        ]
    )
    assert got == (
        b"camera http://x/stream.mjpg: the camera closed the stream\nerror: the PLC link is lost\n"
    )


def test_a_level_word_of_ours_is_not_taken_for_adslib() -> None:
    # "Error: ..." at a line's start is AdsLib's only right after its orphaned stamp
    assert _pump([b"Error: not AdsLib's\n"]) == b"Error: not AdsLib's\n"
